//! The controller's low-pass on the measured joint velocity (`Law::velocity_filter_hz`,
//! `trocar_mechanism::velocity_filter`) in the implemented-loop model
//! (`trocar_synthesis::discrete`), checked against what it is not computed from:
//! * one mass under a damper with the implicit law and an exact prediction: the loop's
//!   eigenvalues are those of the 3x3 recursion written out by hand (velocity, filter state,
//!   torque in flight), and the filter off gives the design note's `1 - r`;
//! * the real `Controller` (nonlinear, implicit law, disturbance estimate, filter on)
//!   driving a linear ZOH plant of a Panda pose from an initial velocity under a constant
//!   external force follows `phi^k s_0 + Σ phi^j bw F`;
//! * the paper's Table 1 and 2 gains stay certified with the filter at 1 kHz (T, 2T,
//!   inertia grid), and the radius against the cut-off is printed.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use nalgebra::{Complex, DMatrix, DVector};
use trocar_mechanism::velocity_filter::filter_gain;
use trocar_mechanism::{Controller, GainSet, Law, LawKind, Reference};
use trocar_synthesis::discrete::loop_eigenvalues;
use trocar_synthesis::*;

mod common;
use common::{LinearPlant, assert_certified, loop_pose, loop_poses, model_start, setup, tip};

/// The cut-off `config/trocard-1khz.toml` runs, Hz.
const DAEMON_DEFAULT_HZ: f64 = trocar_mechanism::velocity_filter::FRANKA_ENCODER_CUTOFF_HZ;

fn with_filter(spec: LoopSpec, velocity_filter_hz: f64) -> LoopSpec {
    LoopSpec {
        velocity_filter_hz,
        ..spec
    }
}

fn sorted(mut e: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    e.sort_by(|a, b| (a.re, a.im).partial_cmp(&(b.re, b.im)).unwrap());
    e
}

#[test]
fn one_mass_eigenvalues_are_the_hand_written_recursion() {
    let (m, t) = (2.0, 1e-3);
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
    let a = 4.2;
    let c = a * m / t;
    let r = a / (1.0 + a);
    for fc in [0.0, 20.0, 50.0, 100.0, 300.0] {
        let spec = LoopSpec {
            observer_s: 0.0,
            ..with_filter(LoopSpec::daemon(LawKind::Implicit, 1.0 / t), fc)
        };
        let lm = loop_matrices(&lp, &[0.0], &[c], 1.0, &spec).unwrap();
        // Drop the position integrator (exactly 1: no spring).
        let mut got = loop_eigenvalues(&lm.phi).unwrap();
        let one = Complex::new(1.0, 0.0);
        got.sort_by(|x, y| (x - one).norm().total_cmp(&(y - one).norm()));
        assert!((got[0] - one).norm() < 1e-9, "{fc} Hz: {:?}", got[0]);
        let got = sorted(got[1..].to_vec());
        // By hand, in velocity units (u = T τ_{k-1} / m): the plant v+ = v + u; the filter
        // f+ = v_m = α v + (1 - α) f; the implicit damper at the exact prediction
        // u+ = -r (v_m + u).
        let expected = if fc > 0.0 {
            let al = filter_gain(fc, t);
            let h = DMatrix::from_row_slice(
                3,
                3,
                &[
                    1.0,
                    0.0,
                    1.0,
                    al,
                    1.0 - al,
                    0.0,
                    -r * al,
                    -r * (1.0 - al),
                    -r,
                ],
            );
            sorted(loop_eigenvalues(&h).unwrap())
        } else {
            sorted(vec![Complex::new(0.0, 0.0), Complex::new(1.0 - r, 0.0)])
        };
        assert_eq!(got.len(), expected.len(), "{fc} Hz: {got:?}");
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).norm() < 1e-7, "{fc} Hz: {got:?} vs {expected:?}");
        }
        let radius = got.iter().map(|z| z.norm()).fold(0.0, f64::max);
        println!("one mass, a = {a}, filter {fc} Hz: radius {radius:.6}");
        if fc > 0.0 {
            // The lag slows the damper's decay (1 - r without the filter).
            assert!(radius > 1.0 - r && radius < 1.0, "{fc} Hz: {radius}");
        }
    }
}

/// The real controller with the filter (and the estimate) on, on a linear ZOH plant of PE
/// design pose 4, started moving and pushed by a constant force, against the model.
#[test]
fn linear_model_with_filter_matches_the_controller() {
    let (mech, poses) = setup("prismatic_extension");
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let nq = mech.n_joints();
    let pose = &poses[4];
    let lp = loop_pose(pose, nq);
    let t = 1e-3;
    let fc = 60.0;
    let spec = with_filter(LoopSpec::daemon(LawKind::Implicit, 1000.0), fc);
    assert!(spec.observes() && spec.filters_velocity());
    let lm = loop_matrices(&lp, g.k(), g.c(), 1.0, &spec).unwrap();
    let at = lm.velocity_filter_at.unwrap();
    assert_eq!(
        lm.phi.nrows(),
        loop_matrices(&lp, g.k(), g.c(), 1.0, &with_filter(spec, 0.0))
            .unwrap()
            .phi
            .nrows()
            + nq
    );

    let law = Law {
        predict_coriolis: false,
        predict_friction: false,
        velocity_filter_hz: fc,
        ..Law::implicit(1).at_rate(1000.0)
    };
    let mut ctl = Controller::with_law(mech.clone(), &g, law).unwrap();
    let m = pose.linearized.m_e.view((0, 0), (nq, nq)).into_owned();
    let q_star: Vec<f64> = pose.solution.q_e.as_slice()[..nq].to_vec();
    let r = Reference::fixed(tip(&mech, &q_star));
    let dq = DVector::<f64>::zeros(nq);
    let dv = DVector::from_fn(nq, |i, _| 1e-3 * (0.9 * i as f64 + 0.4).sin());
    let v0: Vec<f64> = dv.iter().copied().collect();
    ctl.activate(&q_star, &v0, &r).unwrap();
    assert_eq!(ctl.filtered_velocity(), &v0[..]);
    let pd = pose.linearized.j_d.nrows();
    let fd = DVector::from_fn(pd, |i, _| 1e-3 * (1.0 + 0.3 * i as f64).cos());
    let jdr = pose.linearized.j_d.view((0, 0), (pd, nq)).into_owned();
    let f_gen = jdr.transpose() * &fd;
    let (mut s, flight) = model_start(&ctl, &mech, pose, &dq, &dv, lm.phi.nrows());
    // The filter starts at the activation velocity; the estimate at zero (the model keeps
    // `w = d̂ - β M v_m / T`, and the first tick has no prediction to judge).
    s.rows_mut(at, nq).copy_from(&dv);
    let beta = t / (law.disturbance_observer_s + t);
    let w0 = -(&m * &dv) * (beta / t);
    s.rows_mut(lm.observer_at.unwrap(), nq).copy_from(&w0);
    let mut plant = LinearPlant::new(pose, nq, dq, dv, flight);
    let (mut q_seq, mut s_seq, mut vf_seq, mut svf_seq) = (vec![], vec![], vec![], vec![]);
    for _ in 0..300 {
        q_seq.push(plant.dq.clone());
        s_seq.push(s.rows(0, nq).into_owned());
        plant.step(&mut ctl, &r, t, Some(&f_gen));
        vf_seq.push(DVector::from_column_slice(ctl.filtered_velocity()));
        s = &lm.phi * &s + &lm.bw * &fd;
        svf_seq.push(s.rows(at, nq).into_owned());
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
    // The same run in the model without the filter is measurably another loop.
    let off = loop_matrices(&lp, g.k(), g.c(), 1.0, &with_filter(spec, 0.0)).unwrap();
    let (mut s0, _) = model_start(
        &ctl0(&mech, &g, &law, &q_star, &v0, &r),
        &mech,
        pose,
        &DVector::zeros(nq),
        &DVector::from_column_slice(&v0),
        off.phi.nrows(),
    );
    s0.rows_mut(off.observer_at.unwrap(), nq).copy_from(&w0);
    let mut apart = 0.0f64;
    for k in 0..q_seq.len() {
        apart = apart.max((&q_seq[k] - s0.rows(0, nq)).amax());
        s0 = &off.phi * &s0 + &off.bw * &fd;
    }
    // (1.2 % of the peak here, six times the tolerance above.)
    assert!(
        apart > 5e-3 * peak,
        "without the filter: {apart} vs peak {peak}"
    );
    let vpeak = vf_seq.iter().map(|x| x.amax()).fold(0.0, f64::max);
    for k in 0..vf_seq.len() {
        let err = (&vf_seq[k] - &svf_seq[k]).amax();
        assert!(
            err < 2e-3 * vpeak,
            "step {k}: filtered velocity {:?} vs model {:?}",
            vf_seq[k].as_slice(),
            svf_seq[k].as_slice()
        );
    }
}

/// A freshly activated controller running `law` without the velocity filter.
fn ctl0(
    mech: &std::sync::Arc<trocar_mechanism::Mechanism>,
    g: &GainSet,
    law: &Law,
    q: &[f64],
    v: &[f64],
    r: &Reference,
) -> Controller {
    let law = Law {
        velocity_filter_hz: 0.0,
        ..*law
    };
    let mut c = Controller::with_law(mech.clone(), g, law).unwrap();
    c.activate(q, v, r).unwrap();
    c
}

#[test]
fn paper_gains_stay_certified_with_the_filter() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("virtual_instrument", "paper_vi_w100"),
        ("relaxed_rcm", "paper_relaxed_rcm"),
    ] {
        let (mech, poses) = setup(name);
        let g = GainSet::preset(&mech, gains).unwrap();
        let lps = loop_poses(&poses, mech.n_joints());
        let mut line = format!("{gains}: radius at 1 kHz against the cut-off:");
        for fc in [0.0, 30.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0] {
            let spec = with_filter(LoopSpec::daemon(LawKind::Implicit, 1000.0), fc);
            let (r, _) = worst_loop_radius(&lps, g.k(), g.c(), &spec).unwrap();
            line.push_str(&format!(" {fc} Hz {r:.6};"));
        }
        println!("{line}");
        let spec = with_filter(
            LoopSpec::daemon(LawKind::Implicit, 1000.0),
            DAEMON_DEFAULT_HZ,
        );
        let what = format!("{gains}, filter {DAEMON_DEFAULT_HZ} Hz");
        assert_certified(&lps, g.k(), g.c(), &spec, &what);
    }
}
