//! Closed-loop tracking of the paper's eight curve in the continuous idealisation, checked
//! against bounds from the physics and against the paper's qualitative claims (§6).
#![allow(clippy::unwrap_used)]

mod common;

use trocar_experiment::ControlMode;

/// Simulated window: long enough to leave the 0.5 s settling window and cover a quarter
/// of the eight's fast (5 s) axis, where the reference acceleration peaks.
const DURATION: f64 = 2.5;

/// PE with Table 1 follows the eight. Bound: the tracking error is set by the robot's
/// inertia against the tip springs, `|e| ≈ m_app |r̈| / k` with `|r̈|max = 0.05 (2π/5)² =
/// 0.079 m/s²`, `k >= 1940 N/m` and an apparent mass at the tip well below 10 kg:
/// `|e| < 0.41 mm`; the weak J2/J4 springs (0.13 N·m/rad) and exact gravity compensation
/// add nothing of that order. The RCM springs (`k >= 1930 N/m`) give the same bound for the
/// shaft's distance from the RCM.
#[test]
fn prismatic_extension_tracks_the_eight_and_holds_the_rcm() {
    let r = common::run_case(
        "prismatic_extension",
        "paper_pe_w20",
        &common::config(DURATION, ControlMode::Continuous),
    );
    let s = &r.summary;
    assert!(s.stable, "{:?}", s.instability);
    assert!((s.simulated_time - DURATION).abs() < 1e-9);
    assert!(
        s.tip_error.rms_settled < 0.41e-3,
        "tip error RMS after settling {} m",
        s.tip_error.rms_settled
    );
    assert!(
        s.tip_error.max_settled < 1e-3,
        "{}",
        s.tip_error.max_settled
    );
    assert!(
        s.rcm_distance.max_settled < 1e-3,
        "RCM distance {}",
        s.rcm_distance.max_settled
    );
    // The start pose is the centre pose: at rest, every spring relaxed.
    assert!(s.energy.initial_total < 1e-12, "{}", s.energy.initial_total);
    // The weak joint springs barely hold J2/J4 (design note §3): they do move.
    let j4 = s.coordinates.iter().find(|c| c.name == "j4").unwrap();
    assert!(j4.max_abs > 1e-3, "J4 excursion {}", j4.max_abs);
    // Gravity is compensated exactly, so the torque without gravity after settling is only
    // what moves the arm along the slow eight: far below the effort limits.
    assert!(s.max_torque[1] < 2.0, "{:?}", s.max_torque);
    assert!(s.condition.samples > 0 && s.condition.min >= 1.0);
}

/// The relaxed RCM (paper §6, Fig. 9): the tip follows better than with the rigid RCM,
/// because the slider may move inside the slack square (the mechanism's deadzone
/// half-widths); the shaft's crossing of the RCM plane stays in the square plus a margin
/// for the outer springs' give: a lateral force of a few N on the outer stiffness
/// (3470 N/m) moves it about 1 mm, so 3 mm.
#[test]
fn relaxed_rcm_tracks_better_than_the_rigid_rcm_and_stays_in_the_square() {
    let cfg = common::config(DURATION, ControlMode::Continuous);
    let pe = common::run_case("prismatic_extension", "paper_pe_w20", &cfg);
    let rel = common::run_case("relaxed_rcm", "paper_relaxed_rcm", &cfg);
    assert!(pe.summary.stable && rel.summary.stable);
    assert!(
        rel.summary.tip_error.rms_settled < pe.summary.tip_error.rms_settled,
        "relaxed {} m vs rigid {} m",
        rel.summary.tip_error.rms_settled,
        pe.summary.tip_error.rms_settled
    );
    // The relaxation is used: the shaft leaves the RCM by far more than with the rigid RCM.
    assert!(rel.summary.rcm_distance.max > 10.0 * pe.summary.rcm_distance.max);
    let (m, _) = common::case("relaxed_rcm", "paper_relaxed_rcm");
    let hw = trocar_experiment::output::relaxed_rcm_half_widths(&m).unwrap();
    let [ox, oy] = rel.summary.shaft_offset_max_settled;
    assert!(
        ox < hw[0] + 0.003 && oy < hw[1] + 0.003,
        "offset ({ox}, {oy}) m, slack ±{hw:?} m"
    );
    for (name, w) in [("rcm_x", hw[0]), ("rcm_y", hw[1])] {
        let c = rel
            .summary
            .coordinates
            .iter()
            .find(|c| c.name == name)
            .unwrap();
        assert!(c.max_abs < w + 0.003, "{name}: {}", c.max_abs);
    }
}

/// Raising W1 from 20 to 100 raises the Virtual Instrument's gains and lowers the tip error
/// (paper §6).
#[test]
fn virtual_instrument_w100_tracks_better_than_w20() {
    let cfg = common::config(DURATION, ControlMode::Continuous);
    let w20 = common::run_case("virtual_instrument", "paper_vi_w20", &cfg);
    let w100 = common::run_case("virtual_instrument", "paper_vi_w100", &cfg);
    assert!(w20.summary.stable && w100.summary.stable);
    assert!(
        w100.summary.tip_error.rms_settled < 0.5 * w20.summary.tip_error.rms_settled,
        "W1=100 {} m vs W1=20 {} m",
        w100.summary.tip_error.rms_settled,
        w20.summary.tip_error.rms_settled
    );
    assert!(w100.summary.rcm_distance.max_settled < w20.summary.rcm_distance.max_settled);
}
