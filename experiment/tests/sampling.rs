//! The paper's Table 1 gains are continuous-time designs: with a digital controller at
//! 1 kHz (zero-order hold, one sample of state-to-torque delay, as the daemon runs) the
//! loop diverges, and it recovers at a higher rate. The divergence must end the run with an
//! "unstable" result, not a panic or an error.
#![allow(clippy::unwrap_used)]

mod common;

use trocar_experiment::ControlMode;
use trocar_experiment::stability::check_rate;

const DURATION: f64 = 1.5;

#[test]
fn paper_pe_gains_diverge_at_1khz_with_hold_and_delay() {
    let r = common::run_case(
        "prismatic_extension",
        "paper_pe_w20",
        &common::config(DURATION, ControlMode::sampled(1000.0)),
    );
    let s = &r.summary;
    assert!(!s.stable);
    let why = s.instability.as_ref().unwrap();
    assert!(why.t < DURATION, "{why:?}");
    assert!(s.simulated_time <= why.t + 1e-9);
    // Metrics up to the detection are still reported.
    assert!(s.tip_error.max.is_finite());
}

/// A damper `c` on an apparent mass `m` sampled with one sample of delay is stable only for
/// `c T / m < 1`; the fastest robot-side dampers here need a period well below 1 ms. At
/// 8 kHz the loop is stable, and it tracks as in the continuous idealisation.
#[test]
fn paper_pe_gains_are_stable_when_sampled_fast_enough() {
    let (m, g) = common::case("prismatic_extension", "paper_pe_w20");
    let cfg = common::config(DURATION, ControlMode::Continuous);
    let seed = trocar_experiment::run::default_seed();
    let fast = check_rate(&m, &g, &cfg, &seed, 8000.0, true).unwrap();
    assert!(fast.stable, "{:?}", fast.instability);
    let slow = check_rate(&m, &g, &cfg, &seed, 1000.0, true).unwrap();
    assert!(!slow.stable);
    let sampled = common::run_case(
        "prismatic_extension",
        "paper_pe_w20",
        &common::config(DURATION, ControlMode::sampled(8000.0)),
    );
    let cont = common::run_case("prismatic_extension", "paper_pe_w20", &cfg);
    let (a, b) = (
        sampled.summary.tip_error.rms_settled,
        cont.summary.tip_error.rms_settled,
    );
    assert!(
        (a - b).abs() < 0.05 * b,
        "sampled {a} m vs continuous {b} m"
    );
}

/// The delay, not the hold alone, is what costs stability: at 4 kHz the loop is stable
/// without the delay and diverges with it.
#[test]
fn one_sample_of_delay_destabilises_the_4khz_loop() {
    let (m, g) = common::case("prismatic_extension", "paper_pe_w20");
    let cfg = common::config(DURATION, ControlMode::Continuous);
    let seed = trocar_experiment::run::default_seed();
    let no_delay = check_rate(&m, &g, &cfg, &seed, 4000.0, false).unwrap();
    assert!(no_delay.stable, "{:?}", no_delay.instability);
    let delayed = check_rate(&m, &g, &cfg, &seed, 4000.0, true).unwrap();
    assert!(!delayed.stable);
}
