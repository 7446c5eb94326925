//! The implicit law's disturbance estimate (`Law::disturbance_observer_s`) in the
//! implemented-loop model (`trocar_synthesis::discrete`), checked against what it is not
//! computed from:
//! * one mass with an exact model: the estimate's error obeys `e+ = (1 - β) e` whatever the
//!   law does, so the loop's eigenvalues are those without the estimate plus `1 - β`;
//! * the real `Controller` (nonlinear, implicit law with the estimate) driving a linear ZOH
//!   plant of a Panda pose under a constant external force follows `phi^k s_0 + Σ phi^j bw F`;
//! * a constant force at the tip and base is rejected by the prediction in steady state: the
//!   estimate equals the generalised force `J_d^T F`, the prediction error is zero, and the
//!   static displacement is the continuous-time one, `(J^T K J)^-1 J^T F` (without the
//!   estimate it is not);
//! * the paper's Table 1 and 2 gains stay certified with it at 1 kHz (T, 2T, inertia grid).
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use nalgebra::{Complex, DMatrix, DVector};
use trocar_mechanism::{Controller, GainSet, Law, LawKind, Reference};
use trocar_synthesis::*;

mod common;
use common::{LinearPlant, assert_certified, loop_pose, loop_poses, model_start, setup, tip};

fn with_observer(spec: LoopSpec, observer_s: f64) -> LoopSpec {
    LoopSpec { observer_s, ..spec }
}

fn sorted_moduli(phi: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let mut e = eigenvalues(phi).unwrap();
    e.sort_by(|a, b| (a.re, a.im).partial_cmp(&(b.re, b.im)).unwrap());
    e
}

#[test]
fn one_mass_estimate_error_decays_by_one_minus_beta() {
    let (m, t, tau_o) = (2.0, 1e-3, 5e-3);
    let pose = LinearizedPose {
        name: "mass".into(),
        m_e: DMatrix::from_element(1, 1, m),
        j_c: DMatrix::from_element(1, 1, 1.0),
        j_d: DMatrix::from_element(1, 1, 1.0),
    };
    let lp = LoopPose {
        pose: &pose,
        n_robot: 1,
        joint_damping: &[],
    };
    let base = LoopSpec::daemon(LawKind::Implicit, 1.0 / t);
    let (k, c) = (5.0e4, 4.2 * m / t);
    let off = loop_matrices(&lp, &[k], &[c], 1.0, &with_observer(base, 0.0)).unwrap();
    let on = loop_matrices(&lp, &[k], &[c], 1.0, &with_observer(base, tau_o)).unwrap();
    assert_eq!(off.observer_at, None);
    assert_eq!(on.observer_at, Some(3));
    assert_eq!(on.phi.nrows(), off.phi.nrows() + 1);
    let beta = t / (tau_o + t);
    let mut expected = sorted_moduli(&off.phi);
    expected.push(Complex::new(1.0 - beta, 0.0));
    expected.sort_by(|a, b| (a.re, a.im).partial_cmp(&(b.re, b.im)).unwrap());
    let got = sorted_moduli(&on.phi);
    for (g, e) in got.iter().zip(&expected) {
        assert!((g - e).norm() < 1e-7, "eigenvalues {got:?} vs {expected:?}");
    }
    // With an inertia-model error the estimate couples to the loop; still stable here.
    let rho = LoopSpec {
        inertia_scale: 1.5,
        ..with_observer(base, tau_o)
    };
    let r = loop_radius(&loop_matrices(&lp, &[k], &[c], 1.0, &rho).unwrap()).unwrap();
    assert!(r.radius < 1.0, "{r:?}");
}

/// The real controller with the estimate on, on a linear ZOH plant of PE design pose 4
/// with a constant force at the exogenous points from the start, against the model.
#[test]
fn linear_model_with_estimate_matches_the_controller() {
    let (mech, poses) = setup("prismatic_extension");
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let nq = mech.n_joints();
    let pose = &poses[4];
    let lp = loop_pose(pose, nq);
    let t = 1e-3;
    let tau_o = 5e-3;
    let spec = with_observer(LoopSpec::daemon(LawKind::Implicit, 1000.0), tau_o);
    let lm = loop_matrices(&lp, g.k(), g.c(), 1.0, &spec).unwrap();
    let est = lm.estimate.clone().unwrap();

    let law = Law {
        predict_coriolis: false,
        predict_friction: false,
        disturbance_observer_s: tau_o,
        ..Law::implicit(1).at_rate(1000.0)
    };
    let mut ctl = Controller::with_law(mech.clone(), &g, law).unwrap();
    let q_star: Vec<f64> = pose.solution.q_e.as_slice()[..nq].to_vec();
    let r = Reference::fixed(tip(&mech, &q_star));
    ctl.activate(&q_star, &vec![0.0; nq], &r).unwrap();
    // A small constant force (N) at the exogenous points (tip and base), on the plant only.
    let pd = pose.linearized.j_d.nrows();
    let fd = DVector::from_fn(pd, |i, _| 1e-3 * (1.0 + 0.3 * i as f64).cos());
    let jdr = pose.linearized.j_d.view((0, 0), (pd, nq)).into_owned();
    let f_gen = jdr.transpose() * &fd;
    let (dq, dv) = (DVector::<f64>::zeros(nq), DVector::<f64>::zeros(nq));
    let (mut s, flight) = model_start(&ctl, &mech, pose, &dq, &dv, lm.phi.nrows());
    let mut plant = LinearPlant::new(pose, nq, dq, dv, flight);
    let (mut q_seq, mut s_seq, mut d_seq, mut sd_seq) = (vec![], vec![], vec![], vec![]);
    for _ in 0..400 {
        q_seq.push(plant.dq.clone());
        s_seq.push(s.rows(0, nq).into_owned());
        plant.step(&mut ctl, &r, t, Some(&f_gen));
        d_seq.push(DVector::from_column_slice(ctl.disturbance_estimate()));
        sd_seq.push(&est * &s);
        s = &lm.phi * &s + &lm.bw * &fd;
    }
    let peak = q_seq.iter().map(|x| x.amax()).fold(0.0, f64::max);
    assert!(peak > 0.0);
    for k in 0..q_seq.len() {
        let err = (&q_seq[k] - &s_seq[k]).amax();
        assert!(
            err < 2e-3 * peak,
            "step {k}: controller {:?} vs model {:?}",
            q_seq[k].as_slice(),
            s_seq[k].as_slice()
        );
    }
    // The estimate itself: controller against model, and near the true force at the end.
    let dpeak = f_gen.amax();
    for k in 0..d_seq.len() {
        let err = (&d_seq[k] - &sd_seq[k]).amax();
        assert!(
            err < 2e-2 * dpeak,
            "step {k}: estimate {:?} vs model {:?}",
            d_seq[k].as_slice(),
            sd_seq[k].as_slice()
        );
    }
    let last = d_seq.last().unwrap();
    assert!(
        (last - &f_gen).amax() < 0.05 * dpeak,
        "after 0.4 s: estimate {:?} vs J_d^T F {:?}",
        last.as_slice(),
        f_gen.as_slice()
    );
}

/// Steady state of the loop under a constant force: the estimate is `J_d^T F`, the
/// prediction error vanishes and the displacement is the continuous-time static one.
#[test]
fn constant_force_is_rejected_by_the_prediction() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
    ] {
        let (mech, poses) = setup(name);
        let g = GainSet::preset(&mech, gains).unwrap();
        let nq = mech.n_joints();
        for pose in poses.iter().step_by(4) {
            let p = &pose.linearized;
            let lp = loop_pose(pose, nq);
            let ne = p.m_e.nrows();
            let pd = p.j_d.nrows();
            let fd = DVector::from_fn(pd, |i, _| (0.7 * i as f64 + 0.2).sin());
            let mut de = DVector::zeros(ne);
            de.rows_mut(0, nq)
                .copy_from(&(p.j_d.view((0, 0), (pd, nq)).transpose() * &fd));
            // Continuous time: J^T K J x = d (the virtual joints are free to settle).
            let kk = DMatrix::from_diagonal(&DVector::from_column_slice(g.k()));
            let stiff = p.j_c.transpose() * kk * &p.j_c;
            let x_cont = stiff.lu().solve(&de).unwrap();
            let steady = |observer_s: f64| {
                let spec = with_observer(LoopSpec::daemon(LawKind::Implicit, 1000.0), observer_s);
                let lm = loop_matrices(&lp, g.k(), g.c(), 1.0, &spec).unwrap();
                assert_eq!(lm.free_modes, 0, "{name} {}", p.name);
                let n = lm.phi.nrows();
                let s = (DMatrix::identity(n, n) - &lm.phi)
                    .lu()
                    .solve(&(&lm.bw * &fd))
                    .unwrap();
                (lm, s)
            };
            let (lm, s) = steady(5e-3);
            let est = lm.estimate.clone().unwrap();
            let nx = ne - nq;
            let mut x = DVector::zeros(ne);
            x.rows_mut(0, nq).copy_from(&s.rows(0, nq));
            x.rows_mut(nq, nx).copy_from(&s.rows(2 * nq, nx));
            let scale = x_cont.amax();
            assert!(
                (&x - &x_cont).amax() < 1e-6 * scale,
                "{name} {}: with the estimate {:?} vs continuous {:?}",
                p.name,
                x.as_slice(),
                x_cont.as_slice()
            );
            let d = &est * &s;
            let f = de.rows(0, nq).into_owned();
            assert!(
                (&d - &f).amax() < 1e-6 * f.amax(),
                "{name}: d̂ {d:?} vs {f:?}"
            );
            // Prediction error: the measured velocity (at rest) minus the one predicted from
            // the torque in flight and the estimate, `v + T M^-1 (τ_{k-1} + d̂)`.
            let v = s.rows(nq, nq).into_owned();
            let tau = s.rows(2 * nq + 2 * nx, nq).into_owned();
            let m = p.m_e.view((0, 0), (nq, nq)).into_owned();
            let vh = &v + m.clone().lu().solve(&(&tau + &d)).unwrap() * 1e-3;
            let err = (&v - &vh).amax();
            let without = (m.lu().solve(&tau).unwrap() * 1e-3).amax();
            assert!(
                err < 1e-9 * without,
                "{name}: prediction error {err} (without the estimate {without})"
            );
            // Without it the sampled loop is measurably softer than continuous time.
            let (_, s0) = steady(0.0);
            let mut x0 = DVector::zeros(ne);
            x0.rows_mut(0, nq).copy_from(&s0.rows(0, nq));
            x0.rows_mut(nq, nx).copy_from(&s0.rows(2 * nq, nx));
            let off = (&x0 - &x_cont).norm() / x_cont.norm();
            println!(
                "{name} {}: static displacement error without the estimate {:.1} %",
                p.name,
                100.0 * off
            );
            assert!(off > 0.01, "{name} {}: {off}", p.name);
        }
    }
}

/// The force response with the estimate: without it the implicit law at 1 kHz renders the
/// springs softer in the light directions (`discrete_loop.rs`: a discrete L2 gain above the
/// continuous one); with it the discrete L2 gain from the tip and base forces to their
/// weighted displacement is the continuous `gamma` within 0.1 % at every design pose (the
/// peak is the static compliance, which the estimate makes exact).
#[test]
fn force_response_matches_continuous_time_with_the_estimate() {
    let (mech, poses) = setup("prismatic_extension");
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let nq = mech.n_joints();
    let spec = LoopSpec::daemon(LawKind::Implicit, 1000.0);
    assert!(spec.observes(), "the default law runs the estimate");
    let w1 = DMatrix::from_diagonal_element(6, 6, 20.0);
    let w2 = DMatrix::zeros(6, 6);
    for pose in &poses {
        let lp = loop_pose(pose, nq);
        let model = PoseModel::new(lp.pose, f64::INFINITY, None).unwrap();
        let (a, b, c) = (
            model.closed_loop(g.k(), g.c()),
            model.bw(),
            model.ce(&w1, &w2),
        );
        let gc = hinf_norm(&a, &b, &c).unwrap().upper;
        let lm = loop_matrices(&lp, g.k(), g.c(), 20.0, &spec).unwrap();
        let (gd, _) = loop_l2_gain(&lm, spec.period_s, 1e-5).unwrap();
        let off = loop_matrices(&lp, g.k(), g.c(), 20.0, &with_observer(spec, 0.0)).unwrap();
        let (g0, _) = loop_l2_gain(&off, spec.period_s, 1e-5).unwrap();
        println!(
            "pose {}: discrete L2 gain {gd:.6} with the estimate, {g0:.6} without, continuous {gc:.6}",
            lp.pose.name
        );
        assert!(
            (gd - gc).abs() < 1e-3 * gc,
            "{}: {gd} vs {gc}",
            lp.pose.name
        );
        assert!(g0 > 1.01 * gc, "{}: without {g0} vs {gc}", lp.pose.name);
    }
}

/// Inertia-model margins of the default law (estimate at its default time constant) over
/// the paper's design poses: stable from 0.2x to 2x the true inertia for every set. The
/// law without the estimate tolerates 0.1x-2.5x (PE), so the estimate costs the far ends
/// (`discrete_loop.rs` keeps those claims for the law without it).
#[test]
fn default_law_inertia_margins() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("virtual_instrument", "paper_vi_w100"),
    ] {
        let (mech, poses) = setup(name);
        let g = GainSet::preset(&mech, gains).unwrap();
        let lps = loop_poses(&poses, mech.n_joints());
        let spec = LoopSpec::daemon(LawKind::Implicit, 1000.0);
        let scales = [0.1, 0.2, 0.5, 1.0, 1.5, 2.0, 2.5];
        let map = margin_map(&lps, g.k(), g.c(), &spec, &scales, &[0]).unwrap();
        println!("{gains}, default law: radius over inertia model {scales:?}: {map:?}");
        for (i, row) in map.iter().enumerate().skip(1).take(5) {
            assert!(row[0] < 1.0, "{gains}: x{}: {}", scales[i], row[0]);
        }
        // 10x under-estimated: the estimate's loop is unstable there, the law alone is not.
        assert!(map[0][0] >= 1.0, "{gains}: x0.1: {}", map[0][0]);
    }
}

#[test]
fn paper_gains_stay_certified_with_the_estimate() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("virtual_instrument", "paper_vi_w100"),
        ("relaxed_rcm", "paper_relaxed_rcm"),
    ] {
        let (mech, poses) = setup(name);
        let g = GainSet::preset(&mech, gains).unwrap();
        let lps = loop_poses(&poses, mech.n_joints());
        for tau_o in [2e-3, 5e-3, 2e-2] {
            let spec = with_observer(LoopSpec::daemon(LawKind::Implicit, 1000.0), tau_o);
            let what = format!("{gains}, estimate {tau_o} s");
            assert_certified(&lps, g.k(), g.c(), &spec, &what);
        }
    }
}
