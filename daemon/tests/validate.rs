//! The daemon's acceptance checks on gain sets: caps, and sampled-data stability at the
//! robot's pose, cross-checked against the time-scaling identity of the sampled loop.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use common::{centre_pose, model};
use trocar_daemon::config::LimitsSection;
use trocar_daemon::validate::{Refusal, Stability, check_caps, require_stable, sampled_stability};
use trocar_mechanism::{GainSet, Mechanism, Reference};

fn radius(mech: &Arc<Mechanism>, g: &GainSet, q: &[f64], rate: f64) -> f64 {
    let r = Reference::fixed(nalgebra::Vector3::new(0.45, 0.0, 0.15));
    match sampled_stability(mech, g, q, &r, rate, true).unwrap() {
        Stability::Checked { radius, rate_hz } => {
            assert_eq!(rate_hz, rate);
            radius
        }
        Stability::NotChecked(why) => panic!("not checked: {why}"),
    }
}

#[test]
fn paper_gains_are_refused_at_1khz_and_accepted_at_8khz() {
    let model = model();
    let q = centre_pose(&model);
    for (mech, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("prismatic_extension", "paper_relaxed_rcm"),
    ] {
        let mech_name = if gains == "paper_relaxed_rcm" {
            "relaxed_rcm"
        } else {
            mech
        };
        let m = Arc::new(Mechanism::preset(mech_name, model.clone()).unwrap());
        let g = GainSet::preset(&m, gains).unwrap();
        let r1 = radius(&m, &g, &q, 1000.0);
        let r8 = radius(&m, &g, &q, 8000.0);
        eprintln!(
            "{mech_name}/{gains}: sampled spectral radius {r1:.6} at 1 kHz, {r8:.6} at 8 kHz"
        );
        let limits = LimitsSection::default();
        let reference = Reference::fixed(nalgebra::Vector3::new(0.45, 0.0, 0.15));
        assert!(r1 > 1.0, "{mech_name}: {r1} at 1 kHz");
        let e = require_stable(&m, &g, &q, &reference, 1000.0, &limits).unwrap_err();
        assert!(matches!(e, Refusal::Unstable { .. }), "{e}");
        assert!(e.to_string().contains("1000 Hz"), "{e}");
        assert!(r8 < 1.0, "{mech_name}: {r8} at 8 kHz");
        assert!(require_stable(&m, &g, &q, &reference, 8000.0, &limits).is_ok());
    }
}

#[test]
fn sampled_loop_is_invariant_under_time_scaling() {
    // (16 k, 4 c) sampled at 4 T is (k, c) sampled at T with time running 4 times faster:
    // the same discrete closed loop, hence the same spectral radius.
    let model = model();
    let q = centre_pose(&model);
    let m = Arc::new(Mechanism::preset("prismatic_extension", model.clone()).unwrap());
    let g = GainSet::preset(&m, "paper_pe_w20").unwrap();
    let k: Vec<f64> = g.k().iter().map(|k| 16.0 * k).collect();
    let c: Vec<f64> = g.c().iter().map(|c| 4.0 * c).collect();
    let fast = GainSet::from_values(&m, &k, &c, "scaled").unwrap();
    let a = radius(&m, &g, &q, 1000.0);
    let b = radius(&m, &fast, &q, 4000.0);
    assert!((a - b).abs() < 1e-9 * a.max(1.0), "{a} vs {b}");
    // No springs and dampers: a free double integrator, radius exactly 1 (marginal).
    let zero = GainSet::from_values(&m, &[0.0; 8], &[0.0; 8], "zero").unwrap();
    assert!((radius(&m, &zero, &q, 1000.0) - 1.0).abs() < 1e-6);
}

#[test]
fn caps_name_the_spring_and_the_key_and_non_square_is_not_checked() {
    let model = model();
    let m = Arc::new(Mechanism::preset("prismatic_extension", model.clone()).unwrap());
    let g = GainSet::preset(&m, "paper_pe_w20").unwrap();
    let mut limits = LimitsSection::default();
    assert!(check_caps(&m, &g, &limits).is_ok());
    limits.k_max_linear = 4000.0;
    let e = check_caps(&m, &g, &limits).unwrap_err().to_string();
    assert!(
        e.contains("gains.rcm_y") && e.contains("limits.k_max_linear"),
        "{e}"
    );
    limits.k_max_linear = 1e9;
    limits.c_max_angular = 1.0;
    let e = check_caps(&m, &g, &limits).unwrap_err().to_string();
    assert!(e.contains("gains.j4") && e.contains("c_max_angular"), "{e}");

    let cart = Arc::new(Mechanism::preset("cartesian_impedance", model.clone()).unwrap());
    let cg = GainSet::default_for(&cart).unwrap();
    let q = centre_pose(&model);
    let r = Reference::fixed(nalgebra::Vector3::new(0.45, 0.0, 0.15));
    match sampled_stability(&cart, &cg, &q, &r, 1000.0, true).unwrap() {
        Stability::NotChecked(why) => assert!(why.contains("3 spring-dampers for 7"), "{why}"),
        s => panic!("{s:?}"),
    }
    match sampled_stability(&m, &g, &q, &r, 1000.0, false).unwrap() {
        Stability::NotChecked(why) => assert!(why.contains("disabled"), "{why}"),
        s => panic!("{s:?}"),
    }
}

#[test]
#[ignore = "prints figures"]
fn print_lowest_stable_rates() {
    use trocar_synthesis::{LinearizedPose, RateSearch, lowest_stable_rate};
    let model = model();
    let q = centre_pose(&model);
    for (mech_name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("virtual_instrument", "paper_vi_w100"),
        ("relaxed_rcm", "paper_relaxed_rcm"),
        ("joint_hold", "joint_hold_default"),
    ] {
        let m = Arc::new(Mechanism::preset(mech_name, model.clone()).unwrap());
        let g = GainSet::preset(&m, gains).unwrap();
        let mut ctl = trocar_mechanism::Controller::new(m.clone(), &g).unwrap();
        let r = Reference::fixed(nalgebra::Vector3::new(0.45, 0.0, 0.15));
        ctl.activate(&q, &[0.0; 7], &r).unwrap();
        let mut qe = q.clone();
        qe.extend_from_slice(ctl.extension_state().0);
        let lin = trocar_mechanism::PoseSolver::new(m.clone())
            .linearize(&qe)
            .unwrap();
        let pose = LinearizedPose {
            name: "c".into(),
            m_e: lin.m_e,
            j_c: lin.j_c,
            j_d: lin.j_d,
        };
        let f = lowest_stable_rate(
            &[pose],
            g.k(),
            g.c(),
            &RateSearch {
                min_hz: 100.0,
                max_hz: 1e6,
                ..RateSearch::default()
            },
        )
        .unwrap();
        let rs: Vec<String> = [1000.0, 2000.0, 4000.0, 8000.0, 10000.0, 20000.0]
            .iter()
            .map(|f| format!("{f}: {:.4}", radius(&m, &g, &q, *f)))
            .collect();
        eprintln!(
            "{mech_name}/{gains}: lowest stable rate {f:?} Hz; {}",
            rs.join(", ")
        );
    }
}

#[test]
#[ignore = "prints figures"]
fn print_lowest_stable_rates_along_the_eight() {
    use trocar_synthesis::{LinearizedPose, RateSearch, lowest_stable_rate};
    let model = model();
    for (mech_name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
        ("relaxed_rcm", "paper_relaxed_rcm"),
    ] {
        let m = Arc::new(Mechanism::preset(mech_name, model.clone()).unwrap());
        let g = GainSet::preset(&m, gains).unwrap();
        let mut solver = trocar_mechanism::PoseSolver::new(m.clone());
        let start = solver
            .solve(
                "c",
                &trocar_mechanism::pose::task::centre_tip(),
                &trocar_mechanism::pose::task::PANDA_CENTRE_SEED,
            )
            .unwrap();
        let targets: Vec<(String, nalgebra::Vector3<f64>)> = (0..10)
            .map(|i| {
                let t = i as f64;
                (
                    format!("t={t}"),
                    nalgebra::Vector3::new(
                        0.45 + 0.05 * (std::f64::consts::TAU * t / 5.0).sin(),
                        0.0,
                        0.15 + 0.025 * (std::f64::consts::TAU * t / 10.0).sin(),
                    ),
                )
            })
            .collect();
        let sols = solver.continue_along(&start, &targets, 10).unwrap();
        let mut worst: f64 = 0.0;
        for s in &sols {
            let lin = solver.linearize(s.q_e.as_slice()).unwrap();
            let pose = LinearizedPose {
                name: "c".into(),
                m_e: lin.m_e,
                j_c: lin.j_c,
                j_d: lin.j_d,
            };
            let f = lowest_stable_rate(
                &[pose],
                g.k(),
                g.c(),
                &RateSearch {
                    min_hz: 100.0,
                    max_hz: 1e6,
                    ..RateSearch::default()
                },
            )
            .unwrap()
            .unwrap();
            worst = worst.max(f);
        }
        eprintln!(
            "{mech_name}/{gains}: lowest stable rate along the eight (10 poses): {worst:.0} Hz"
        );
    }
}

#[test]
#[ignore = "prints figures"]
fn print_centre_pose() {
    let q = centre_pose(&model());
    let s: Vec<String> = q.iter().map(|x| format!("{x:.15}")).collect();
    eprintln!("centre pose q0 = [{}]", s.join(", "));
}
