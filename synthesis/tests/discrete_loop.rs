//! The implemented-loop model (`trocar_synthesis::discrete`) on the paper's task:
//! * the paper's Table 1 and Table 2 gains at 1 kHz with one sample of delay diverge with
//!   the explicit law and are stable with the implicit one at all nine design poses, also
//!   with the inertia model wrong by 0.5x-2x; one extra unmodelled sample of delay makes
//!   them unstable (as the robustness experiment finds on the nonlinear plant);
//! * the linear model is the controller: a small perturbation run through the real
//!   `Controller` (implicit law) against a ZOH simulation of the linearised plant follows
//!   `phi^k s_0` of the model.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};
use trocar_mechanism::{Controller, GainSet, Law, LawKind, Reference};
use trocar_synthesis::*;

mod common;
use common::{LinearPlant, loop_pose, loop_poses, model_start, setup, tip};

#[test]
fn paper_gains_at_1khz_explicit_diverges_implicit_is_stable_with_margins() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("virtual_instrument", "paper_vi_w100"),
    ] {
        let (mech, poses) = setup(name);
        let g = GainSet::preset(&mech, gains).unwrap();
        let lps = loop_poses(&poses, mech.n_joints());
        let explicit = LoopSpec::daemon(LawKind::Explicit, 1000.0);
        let (re, _) = worst_loop_radius(&lps, g.k(), g.c(), &explicit).unwrap();
        assert!(re > 1.5, "{gains}: explicit at 1 kHz, radius {re}");
        // The law without its disturbance estimate (the design note's claims; with it:
        // `disturbance_observer.rs`).
        let implicit = LoopSpec {
            observer_s: 0.0,
            ..LoopSpec::daemon(LawKind::Implicit, 1000.0)
        };
        let (ri, _) = worst_loop_radius(&lps, g.k(), g.c(), &implicit).unwrap();
        assert!(ri < 1.0, "{gains}: implicit at 1 kHz, radius {ri}");
        let scales = [0.1, 0.5, 1.0, 2.0, 2.5];
        let map = margin_map(&lps, g.k(), g.c(), &implicit, &scales, &[0, 1]).unwrap();
        println!("{gains}: radius over inertia model {scales:?} x extra delay [0, 1]: {map:?}");
        for (i, row) in map.iter().enumerate().take(4) {
            assert!(
                row[0] < 1.0,
                "{gains}: inertia model x{}: radius {}",
                scales[i],
                row[0]
            );
        }
        // One extra sample the law does not compensate: unstable with the model exact.
        assert!(
            map[2][1] >= 1.0,
            "{gains}: extra delay: radius {}",
            map[2][1]
        );
        // Over-estimating inertia is the unsafe side: the stiff VI (W1 = 100) tolerates up
        // to 2x, the PE 2.5x (design note §2, an independent check).
        match gains {
            "paper_pe_w20" => assert!(map[4][0] < 1.0, "PE x2.5: {}", map[4][0]),
            "paper_vi_w100" => assert!(map[4][0] >= 1.0, "VI100 x2.5: {}", map[4][0]),
            _ => {}
        }
        // A lost packet doubles one period: the loop at 2T (500 Hz) stays stable.
        let slow = LoopSpec {
            period_s: 2e-3,
            ..implicit
        };
        let (r2, _) = worst_loop_radius(&lps, g.k(), g.c(), &slow).unwrap();
        assert!(r2 < 1.0, "{gains}: at 2T, radius {r2}");
        // The predictor matters: without it the implicit gain fails at a 1.5x inertia error
        // (design note §2).
        let no_prediction = LoopSpec {
            law_delay: 0,
            inertia_scale: 1.5,
            ..implicit
        };
        if name == "prismatic_extension" {
            let (rn, _) = worst_loop_radius(&lps, g.k(), g.c(), &no_prediction).unwrap();
            assert!(
                rn >= 1.0,
                "{gains}: no prediction, inertia x1.5: radius {rn}"
            );
        }
        // The certificate is not vacuous: far beyond the note's margins it fails.
        let far = LoopSpec {
            inertia_scale: 4.0,
            ..implicit
        };
        let (rf, _) = worst_loop_radius(&lps, g.k(), g.c(), &far).unwrap();
        assert!(
            rf >= 1.0,
            "{gains}: inertia model x4 should be unstable, radius {rf}"
        );
    }
}

/// Force-to-displacement response (forces at the tip and base, their W1-weighted
/// displacement): the loop model with the explicit law sampled at 100 kHz without delay
/// converges to the continuous model (the plumbing of plant, disturbance and output is
/// right); the implicit law at 1 kHz is stable with a finite discrete L2 gain, larger than
/// the continuous one: it renders the springs softer in the light directions, where
/// `T W Λ^-1` is large (`(I + T W Λ^-1)^-1 K` at rest), which is measured and reported.
#[test]
fn force_response_against_continuous_time() {
    let (mech, poses) = setup("prismatic_extension");
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let lps = loop_poses(&poses, mech.n_joints());
    // Without the disturbance estimate (with it the gain is the continuous one:
    // `disturbance_observer.rs`).
    let spec = LoopSpec {
        observer_s: 0.0,
        ..LoopSpec::daemon(LawKind::Implicit, 1000.0)
    };
    let explicit_fast = LoopSpec {
        law: LawKind::Explicit,
        period_s: 1e-5,
        law_delay: 0,
        plant_delay: 0,
        ..spec
    };
    let w1 = DMatrix::from_diagonal_element(6, 6, 20.0);
    let w2 = DMatrix::zeros(6, 6);
    for lp in &lps {
        let model = PoseModel::new(lp.pose, f64::INFINITY, None).unwrap();
        let (a, b, c) = (
            model.closed_loop(g.k(), g.c()),
            model.bw(),
            model.ce(&w1, &w2),
        );
        let fast = loop_matrices(lp, g.k(), g.c(), 20.0, &explicit_fast).unwrap();
        for f in [0.01, 0.25, 1.0, 10.0, 100.0] {
            let w = 2.0 * std::f64::consts::PI * f;
            let sc = sigma_max_at(&a, &b, &c, w).unwrap();
            let sf = loop_sigma_at(&fast, w * explicit_fast.period_s).unwrap();
            assert!(
                (sf - sc).abs() < 1e-3 * sc,
                "pose {}, {f} Hz: explicit at 100 kHz {sf} vs continuous {sc}",
                lp.pose.name
            );
        }
        let lm = loop_matrices(lp, g.k(), g.c(), 20.0, &spec).unwrap();
        let (gd, _) = loop_l2_gain(&lm, spec.period_s, 1e-5).unwrap();
        let gc = hinf_norm(&a, &b, &c).unwrap().upper;
        println!(
            "pose {}: discrete L2 gain {gd:.4}, continuous {gc:.4}",
            lp.pose.name
        );
        assert!(gd.is_finite() && gd > gc && gd < 1.0, "{gd} vs {gc}");
    }
}

/// The model is the implemented loop: drive the real controller (implicit law, one sample
/// of delay) with a linear ZOH plant of the pose and compare with `phi^k s_0`.
#[test]
fn linear_model_matches_the_controller() {
    let (mech, poses) = setup("prismatic_extension");
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let nq = mech.n_joints();
    let pose = &poses[4];
    let lp = loop_pose(pose, nq);
    let t = 1e-3;
    let spec = LoopSpec::daemon(LawKind::Implicit, 1000.0);
    let lm = loop_matrices(&lp, g.k(), g.c(), 1.0, &spec).unwrap();

    // Nonlinear controller on a linear plant, tiny perturbation of the equilibrium.
    let law = Law {
        predict_coriolis: false,
        predict_friction: false,
        ..Law::implicit(1).at_rate(1000.0)
    };
    let mut ctl = Controller::with_law(mech.clone(), &g, law).unwrap();
    let q_star: Vec<f64> = pose.solution.q_e.as_slice()[..nq].to_vec();
    let r = Reference::fixed(tip(&mech, &q_star));
    ctl.activate(&q_star, &vec![0.0; nq], &r).unwrap();
    let eps = 1e-6;
    let dq = DVector::from_fn(nq, |i, _| eps * ((i as f64) * 0.7).sin());
    let dv = DVector::zeros(nq);
    // Gravity: the controller compensates it; the linear plant has none, so the torque in
    // flight is taken without its gravity feed-forward.
    let (mut s, flight) = model_start(&ctl, &mech, pose, &dq, &dv, lm.phi.nrows());
    let mut plant = LinearPlant::new(pose, nq, dq, dv, flight);
    let mut q_seq = Vec::new();
    let mut s_seq = Vec::new();
    for _ in 0..300 {
        q_seq.push(plant.dq.clone());
        s_seq.push(s.rows(0, nq).into_owned());
        plant.step(&mut ctl, &r, t, None);
        s = &lm.phi * &s;
    }
    let peak = q_seq.iter().map(|x| x.amax()).fold(0.0, f64::max);
    for k in 0..q_seq.len() {
        let err = (&q_seq[k] - &s_seq[k]).amax();
        assert!(
            err < 2e-3 * peak,
            "step {k}: controller {:?} vs model {:?}",
            q_seq[k].as_slice(),
            s_seq[k].as_slice()
        );
    }
    assert!(
        q_seq[299].amax() < 1.01 * peak,
        "the perturbation stays bounded by its start"
    );
}
