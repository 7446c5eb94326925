//! The replay of a daemon schedule against the plain experiment run, and its swap handling
//! against physics: a single-segment schedule starting at rest on the relaxed pose with no
//! blend is the plain run (same plant, law, reference), sample for sample; a swap blends
//! the torque without a jump.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use trocar_experiment::plant::PlantSpec;
use trocar_experiment::replay::{ReplayGravity, ReplaySettings, replay};
use trocar_experiment::run::{default_seed, run_on};
use trocar_experiment::schedule::{Schedule, ScheduledSegment};
use trocar_experiment::{ControlMode, ExperimentConfig, Trajectory};

fn single(mech: &str, gains: &str, end_s: f64) -> Schedule {
    Schedule {
        end_s,
        segments: vec![ScheduledSegment {
            mechanism: mech.into(),
            gains: gains.into(),
            start_s: 0.0,
        }],
    }
}

/// The plain experiment's start pose (the relaxed pose of `m`) on `plant`.
fn start_pose(
    m: &std::sync::Arc<trocar_mechanism::Mechanism>,
    g: &trocar_mechanism::GainSet,
    plant: &PlantSpec,
) -> Vec<f64> {
    let cfg = ExperimentConfig {
        duration: 0.1,
        record: false,
        ..ExperimentConfig::default()
    };
    run_on(m, g, &cfg, plant, &default_seed(), &mut |_| {})
        .unwrap()
        .summary
        .start_q
}

/// One segment from t = 0 with no blend, the reference's transition equal to the plain
/// run's ramp-in and figures at every sub-step: the tip RMS/max and RCM max equal the plain
/// continuous run's (which computes gravity inside the mechanism instead of beside it, and
/// its own reference from `r(0)` instead of the measured tip: both the same numbers up to
/// rounding and the pose solver's tolerance).
#[test]
fn a_single_segment_replay_is_the_plain_continuous_run() {
    let model = common::panda();
    for (mech, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
    ] {
        let (m, g) = common::case(mech, gains);
        let plant = PlantSpec::rigid(&model, true, true);
        let cfg = ExperimentConfig {
            duration: 1.5,
            record: false,
            trajectory: Trajectory::paper_eight().with_ramp(Some(1.0)),
            ..ExperimentConfig::default()
        };
        let plain = run_on(&m, &g, &cfg, &plant, &default_seed(), &mut |_| {})
            .unwrap()
            .summary;
        assert!(plain.stable);
        let settings = ReplaySettings {
            ramp_s: 0.0,
            window_after_s: 0.0,
            figure_interval: cfg.max_substep,
            transition_s: 1.0,
            ..ReplaySettings::default()
        };
        let r = replay(
            &model,
            &plant,
            &plain.start_q,
            &single(mech, gains, 1.5),
            Path::new("."),
            &settings,
        )
        .unwrap();
        assert!(r.instability.is_none(), "{:?}", r.instability);
        let f = &r.figures[0];
        assert_eq!(f.samples, 15_001);
        let rel = |a: f64, b: f64| (a / b - 1.0).abs();
        for (what, a, b) in [
            ("tip RMS", f.tip_rms, plain.tip_error.rms),
            ("tip max", f.tip_max, plain.tip_error.max),
            ("RCM max", f.rcm_max, plain.rcm_distance.max),
        ] {
            assert!(
                rel(a, b) < 1e-6,
                "{mech} {what}: replay {a:e} m, plain run {b:e} m"
            );
        }
        // Not trivially so: the robot does follow the eight with errors of its own size.
        assert!(f.tip_rms > 1e-5 && f.tip_rms < 1e-3, "{}", f.tip_rms);
    }
}

/// The sampled replay at 1 kHz (one sample of delay, the implicit law with its disturbance
/// estimate and its own gravity, as the daemon runs it) stays close to the
/// continuous replay of the same schedule on the rigid plant, as the in-process sampled
/// runs do (`examples/wall_observer.rs`), and the schedule's swaps are applied at the
/// scheduled plant times in both.
#[test]
fn a_swap_is_applied_at_its_plant_time_continuous_and_sampled() {
    let model = common::panda();
    let (m, g) = common::case("prismatic_extension", "paper_pe_w20");
    let plant = PlantSpec::rigid(&model, true, true);
    let q0 = start_pose(&m, &g, &plant);
    let schedule = Schedule {
        end_s: 2.0,
        segments: vec![
            ScheduledSegment {
                mechanism: "prismatic_extension".into(),
                gains: "paper_pe_w20".into(),
                start_s: 0.01,
            },
            ScheduledSegment {
                mechanism: "virtual_instrument".into(),
                gains: "paper_vi_w20".into(),
                start_s: 1.003,
            },
        ],
    };
    let cont = replay(
        &model,
        &plant,
        &q0,
        &schedule,
        Path::new("."),
        &ReplaySettings::default(),
    )
    .unwrap();
    let sampled = replay(
        &model,
        &plant,
        &q0,
        &schedule,
        Path::new("."),
        &ReplaySettings {
            control: ControlMode::sampled(1000.0),
            rate_limit: Some(1000.0),
            ..ReplaySettings::default()
        },
    )
    .unwrap();
    for r in [&cont, &sampled] {
        assert!(r.instability.is_none(), "{:?}", r.instability);
        assert_eq!(r.applied_at.len(), 2);
        assert!((r.applied_at[0] - 0.01).abs() < 1e-9, "{:?}", r.applied_at);
        assert!((r.applied_at[1] - 1.003).abs() < 1e-9, "{:?}", r.applied_at);
        // Windows: 0.21..1.003 and 1.203..2.0, figures every 1 ms.
        assert_eq!(r.figures[0].samples, 793);
        assert_eq!(r.figures[1].samples, 798);
    }
    for (a, b) in cont.figures.iter().zip(&sampled.figures) {
        let change = b.tip_rms / a.tip_rms - 1.0;
        assert!(
            change.abs() < 0.1,
            "window {:?}: continuous {:e} m, sampled {:e} m",
            a.window,
            a.tip_rms,
            b.tip_rms
        );
    }
}

/// In continuous time the controller's own `g(q)` and the daemon's `g(q)` beside it are the
/// same torque (both of the state at the sub-step), so the gravity source changes nothing
/// there; sampled with one sample of delay they differ (`g(q)` of the measured state acts a
/// period late), and the daemon's rule is the law's own.
#[test]
fn law_gravity_is_the_same_torque_in_continuous_time_only() {
    let model = common::panda();
    let (m, g) = common::case("relaxed_rcm", "paper_relaxed_rcm");
    let plant = PlantSpec::rigid(&model, true, true);
    let q0 = start_pose(&m, &g, &plant);
    let schedule = single("relaxed_rcm", "paper_relaxed_rcm", 1.0);
    let run = |control, gravity| {
        let r = replay(
            &model,
            &plant,
            &q0,
            &schedule,
            Path::new("."),
            &ReplaySettings {
                control,
                gravity,
                ..ReplaySettings::default()
            },
        )
        .unwrap();
        assert!(r.instability.is_none(), "{:?}", r.instability);
        r.figures[0]
    };
    let (a, b) = (
        run(ControlMode::Continuous, ReplayGravity::Measured),
        run(ControlMode::Continuous, ReplayGravity::Law),
    );
    assert!(
        (a.tip_rms / b.tip_rms - 1.0).abs() < 1e-9 && (a.rcm_max / b.rcm_max - 1.0).abs() < 1e-9,
        "{a:?} vs {b:?}"
    );
    let (c, d, e) = (
        run(ControlMode::sampled(1000.0), ReplayGravity::Measured),
        run(ControlMode::sampled(1000.0), ReplayGravity::Law),
        run(ControlMode::sampled(1000.0), ReplayGravity::AsDaemon),
    );
    assert!(
        (c.tip_rms / d.tip_rms - 1.0).abs() > 1e-6,
        "sampled: {c:?} vs {d:?}"
    );
    assert_eq!(
        (d.tip_rms, d.rcm_max),
        (e.tip_rms, e.rcm_max),
        "the daemon's rule for the implicit law"
    );
}
