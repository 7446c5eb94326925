//! Energy: the closed loop of a robot and a passive virtual mechanism only loses energy when
//! the reference is fixed, and the bookkeeping `E(t) − E(0) = ∫(P_ref − P_dampers) dt − W_joints`
//! holds up to a discretisation error that vanishes with the plant sub-step.
#![allow(clippy::unwrap_used)]

mod common;

use trocar_experiment::{ControlMode, ExperimentConfig, Trajectory};

/// Step response: start on the centre pose, reference held 5 mm / 3 mm / −5 mm away, so
/// the tip springs start loaded (`E(0) = Σ k_i e_i² / 2`).
fn hold_config(substep: f64) -> ExperimentConfig {
    let r0 = Trajectory::paper_eight().at(0.0).position;
    let offset = nalgebra::Vector3::new(0.005, 0.003, -0.005);
    ExperimentConfig {
        duration: 1.0,
        max_substep: substep,
        trajectory: Trajectory::hold(r0 + offset),
        start_tip: Some(r0.into()),
        record: false,
        ..ExperimentConfig::default()
    }
}

#[test]
fn with_a_fixed_reference_the_total_energy_does_not_increase() {
    for (mech, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w100"),
    ] {
        let coarse = common::run_case(mech, gains, &hold_config(1e-4)).summary;
        let fine = common::run_case(mech, gains, &hold_config(5e-5)).summary;
        assert!(coarse.stable && fine.stable);
        let e = &coarse.energy;
        // Only the tip springs are loaded at the start: E(0) = sum k e^2 / 2.
        let k = match mech {
            "prismatic_extension" => [2500.0, 3180.0, 1940.0],
            _ => [7720.0, 9930.0, 7230.0],
        };
        let e0 =
            0.5 * (k[0] * 0.005f64.powi(2) + k[1] * 0.003f64.powi(2) + k[2] * 0.005f64.powi(2));
        assert!(
            (e.initial_total - e0).abs() < 1e-9 * e0,
            "{mech}: E(0) {} vs {e0}",
            e.initial_total
        );
        // Most of it is dissipated within a second by the dampers.
        assert!(e.final_total < 1e-2 * e.initial_total, "{mech}: {e:?}");
        assert_eq!(e.reference_work, 0.0);
        // Non-increasing up to integration error: any increase between ticks is tiny and
        // shrinks with the sub-step (a physical energy source would not).
        assert!(
            e.max_step_increase < 1e-7 * e.initial_total,
            "{mech}: {e:?}"
        );
        let fe = &fine.energy;
        assert!(
            fe.max_step_increase <= 0.0 || fe.max_step_increase < 0.5 * e.max_step_increase,
            "{mech}: step increase {} at h/2 vs {} at h",
            fe.max_step_increase,
            e.max_step_increase
        );
        // Balance: dampers + joint damping account for the loss.
        let loss = e.initial_total - e.final_total;
        let accounted = e.dissipated_dampers + e.dissipated_joints;
        assert!(
            (loss - accounted).abs() < 1e-3 * loss,
            "{mech}: lost {loss}, accounted {accounted}"
        );
    }
}

/// Along the eight the moving reference does work on the springs and dampers. The balance
/// residual is first order in the sub-step (the controller holds its torque over a
/// sub-step and integrates its extension by a linearly-implicit Euler step), so halving the
/// sub-step halves it, while the tracking metrics have converged.
#[test]
fn energy_balance_along_the_eight_converges_with_the_substep() {
    let cfg = |h: f64| ExperimentConfig {
        duration: 1.0,
        max_substep: h,
        control: ControlMode::Continuous,
        record: false,
        ..ExperimentConfig::default()
    };
    let a = common::run_case("prismatic_extension", "paper_pe_w20", &cfg(1e-4)).summary;
    let b = common::run_case("prismatic_extension", "paper_pe_w20", &cfg(5e-5)).summary;
    let (ra, rb) = (
        a.energy.balance_residual_max_abs,
        b.energy.balance_residual_max_abs,
    );
    assert!(a.energy.reference_work > 0.0);
    assert!(ra < 1e-2 * a.energy.reference_work, "{:?}", a.energy);
    let ratio = ra / rb;
    assert!(
        (1.6..2.6).contains(&ratio),
        "residual {ra} J at h, {rb} J at h/2"
    );
    let rel = |x: f64, y: f64| (x - y).abs() / y;
    assert!(rel(a.tip_error.rms_settled, b.tip_error.rms_settled) < 0.02);
    assert!(rel(a.rcm_distance.max, b.rcm_distance.max) < 0.02);
}
