//! Behaviour of the RT step against an in-process plant (no IPC): hold before a
//! controller, bumpless start and swaps under the rate limit, safe hold on out-of-order,
//! faulted or non-finite samples and recovery, plant-fault recovery requests, disarm/arm
//! and the stop ramp.
#![allow(clippy::unwrap_used)]

mod common;

use common::{Plant, Rig, centre_pose, model, step_config};
use trocar_daemon::config::ReferenceConfig;
use trocar_daemon::lifecycle::{HoldReason, Lifecycle};
use trocar_daemon::shared::{RtCommand, RtReport, SwapKind};
use trocar_dynamics::Data;
use trocar_protocol::{JointState, Telemetry, TorqueCommand};

const RATE: f64 = 8000.0;

fn gravity(model: &trocar_dynamics::Model, data: &mut Data, q: &[f64]) -> Vec<f64> {
    trocar_dynamics::gravity_torques(model, data, q)
        .iter()
        .copied()
        .collect()
}

fn reports(rig: &mut Rig) -> Vec<RtReport> {
    let mut v = Vec::new();
    while let Ok(r) = rig.ctl.reports.pop() {
        v.push(r);
    }
    v
}

/// Runs `n` closed-loop ticks; returns the largest per-tick change of the controller part
/// `tau - g(q)` (N·m) and whether every tick was answered in order.
fn run(rig: &mut Rig, plant: &mut Plant, data: &mut Data, n: usize) -> f64 {
    let mut worst: f64 = 0.0;
    let mut last: Option<Vec<f64>> = None;
    for _ in 0..n {
        let s = plant.state();
        let tau = rig.tick(&s);
        let g = gravity(&plant.model, data, &plant.q);
        let c: Vec<f64> = tau.iter().zip(&g).map(|(t, g)| t - g).collect();
        if let Some(l) = &last {
            for (a, b) in c.iter().zip(l) {
                worst = worst.max((a - b).abs());
            }
        }
        last = Some(c);
        plant.step(&tau);
    }
    worst
}

#[test]
fn holds_gravity_until_a_controller_arrives_then_starts_without_a_bump() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut data = Data::new(&model);
    let mut plant = Plant::new(model.clone(), &q0, RATE);
    let mut rig = Rig::new(model.clone(), step_config(RATE, ReferenceConfig::Eight));
    // No controller: the hold torque g(q) - D qd (at rest: exactly g(q)).
    let tau = rig.tick(&plant.state());
    let g = gravity(&model, &mut data, &q0);
    for (t, g) in tau.iter().zip(&g) {
        assert!((t - g).abs() < 1e-12, "{t} vs {g}");
    }
    assert_eq!(rig.step.lifecycle(), Lifecycle::WaitingForPlant);
    assert_eq!(rig.step.hold_reason(), HoldReason::NoController);
    plant.step(&tau);
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );
    let worst = run(&mut rig, &mut plant, &mut data, 4000);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    assert!(
        worst <= 1000.0 / RATE + 1e-9,
        "controller torque step {worst}"
    );
    let r = reports(&mut rig);
    assert!(r.iter().any(|x| matches!(
        x,
        RtReport::Swapped {
            mechanism_id: 1,
            gain_set_id: 1,
            ..
        }
    )));
    assert!(r.iter().any(|x| matches!(
        x,
        RtReport::Lifecycle {
            to: Lifecycle::Running,
            ..
        }
    )));
    // Tracking the reference (which started at the tip): small spring coordinates.
    let z = rig.tel.z_c().unwrap();
    let e = (z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt();
    assert!(e < 5e-3, "tip error {e}");
}

#[test]
fn mechanism_swap_mid_run_skips_no_tick_and_respects_the_rate_limit() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut data = Data::new(&model);
    let mut plant = Plant::new(model.clone(), &q0, RATE);
    let mut rig = Rig::new(model.clone(), step_config(RATE, ReferenceConfig::Eight));
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );
    run(&mut rig, &mut plant, &mut data, 8000);
    reports(&mut rig);
    rig.send(
        "virtual_instrument",
        "paper_vi_w20",
        SwapKind::Mechanism,
        2,
        2,
    );
    let tick0 = rig.step.ticks();
    let worst = run(&mut rig, &mut plant, &mut data, 4000);
    assert_eq!(rig.step.ticks(), tick0 + 4000);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    assert_eq!(rig.step.active_ids(), (2, 2));
    assert!(
        worst <= 1000.0 / RATE + 1e-9,
        "controller torque step {worst}"
    );
    let swaps = reports(&mut rig)
        .into_iter()
        .filter(|x| matches!(x, RtReport::Swapped { .. }))
        .count();
    assert_eq!(swaps, 1);
    let z = rig.tel.z_c().unwrap();
    assert!((z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt() < 5e-3);
}

#[test]
fn out_of_order_and_non_finite_samples_hold_then_recover() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut data = Data::new(&model);
    let mut plant = Plant::new(model.clone(), &q0, RATE);
    let mut cfg = step_config(RATE, ReferenceConfig::Hold);
    cfg.recover_after = 5;
    let mut rig = Rig::new(model.clone(), cfg);
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );
    run(&mut rig, &mut plant, &mut data, 2000);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);

    // A sample from the past: immediate hold, answered (same seq), flagged stale.
    let mut old = plant.state();
    old.seq -= 3;
    old.t_ns -= 1;
    rig.tick(&old);
    assert_eq!(rig.step.lifecycle(), Lifecycle::SafeHold);
    assert_eq!(rig.step.hold_reason(), HoldReason::OutOfOrder);
    assert!(rig.tel.has(Telemetry::FLAG_STALE_STATE));
    // Fresh samples again: recover after recover_after of them.
    for i in 0..5 {
        let s = plant.state();
        let tau = rig.tick(&s);
        plant.step(&tau);
        if i < 4 {
            assert_eq!(rig.step.lifecycle(), Lifecycle::SafeHold, "sample {i}");
        }
    }
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);

    // Non-finite joint state: finite hold answer.
    let mut bad = plant.state();
    bad.q[2] = f64::NAN;
    let tau = rig.tick(&bad);
    assert!(tau.iter().all(|t| t.is_finite()));
    assert_eq!(rig.step.hold_reason(), HoldReason::BadState);
    plant.step(&tau);
    run(&mut rig, &mut plant, &mut data, 10);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);

    // Wrong period (a 1 kHz plant talking to an 8 kHz daemon).
    let mut slow = plant.state();
    slow.period_ns = 1_000_000;
    rig.tick(&slow);
    assert_eq!(rig.step.hold_reason(), HoldReason::RateMismatch);

    // Malformed samples are not answered at all.
    let mut m = plant.state();
    m.n = 9;
    let mut cmd = TorqueCommand::zeroed();
    let mut tel = Telemetry::zeroed();
    assert!(!rig.step.tick(&m, m.t_ns, &mut cmd, &mut tel));
    assert_eq!(rig.step.invalid_samples(), 1);
}

#[test]
fn faulted_plant_is_asked_to_recover_and_the_loop_restarts_bumplessly() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut data = Data::new(&model);
    let mut plant = Plant::new(model.clone(), &q0, RATE);
    let mut rig = Rig::new(model.clone(), step_config(RATE, ReferenceConfig::Eight));
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );
    run(&mut rig, &mut plant, &mut data, 2000);
    let mut s = plant.state();
    s.flags |= JointState::FLAG_FAULT;
    rig.tick(&s);
    assert!(rig.cmd.has(TorqueCommand::FLAG_RECOVER));
    assert_eq!(rig.step.hold_reason(), HoldReason::PlantFault);
    assert!(
        reports(&mut rig)
            .iter()
            .any(|r| matches!(r, RtReport::RecoverSent { .. }))
    );
    plant.step(rig.cmd.tau().unwrap());
    let worst = run(&mut rig, &mut plant, &mut data, 2000);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    assert!(worst <= 1000.0 / RATE + 1e-9);
    // Without auto recovery: only after clear_fault.
    let mut cfg = step_config(RATE, ReferenceConfig::Eight);
    cfg.auto_recover = false;
    let mut rig = Rig::new(model.clone(), cfg);
    let mut s = plant.state();
    s.flags |= JointState::FLAG_FAULT;
    rig.tick(&s);
    assert!(!rig.cmd.has(TorqueCommand::FLAG_RECOVER));
    rig.ctl.commands.push(RtCommand::ClearFault).unwrap();
    s.seq += 1;
    s.t_ns += 1;
    rig.tick(&s);
    assert!(rig.cmd.has(TorqueCommand::FLAG_RECOVER));
}

#[test]
fn disarm_arm_and_stop_ramp_between_controller_and_hold() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut data = Data::new(&model);
    let mut plant = Plant::new(model.clone(), &q0, RATE);
    let mut rig = Rig::new(model.clone(), step_config(RATE, ReferenceConfig::Eight));
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );
    run(&mut rig, &mut plant, &mut data, 3000);
    rig.ctl.commands.push(RtCommand::Disarm).unwrap();
    let worst = run(&mut rig, &mut plant, &mut data, 3000);
    assert!(worst <= 1000.0 / RATE + 1e-9);
    assert_eq!(rig.step.lifecycle(), Lifecycle::SafeHold);
    assert_eq!(rig.step.hold_reason(), HoldReason::Disarmed);
    // Disarmed, after the ramp: exactly the hold torque g(q) − K (q̂ − q_h) − D v̂ about one
    // fixed pose q_h (the same on two ticks while the arm moves), near the arm, at the state
    // 1.5 periods ahead (q̂ = q + L q̇, v̂ = q̇ + L Δq̇ / T, L = 1.5 T).
    let d = [20.0, 20.0, 20.0, 20.0, 3.0, 3.0, 1.0];
    let k = [200.0, 200.0, 200.0, 200.0, 20.0, 20.0, 5.0];
    let lead = 1.5 / RATE;
    let mut qd_prev = plant.qd.clone();
    let tau = rig.tick(&plant.state());
    plant.step(&tau);
    let mut poses = Vec::new();
    for _ in 0..2 {
        let s = plant.state();
        let tau = rig.tick(&s);
        let g = gravity(&model, &mut data, &plant.q);
        let q_h: Vec<f64> = (0..7)
            .map(|j| {
                let v = plant.qd[j] + lead * (plant.qd[j] - qd_prev[j]) * RATE;
                plant.q[j] + lead * plant.qd[j] + (tau[j] - g[j] + d[j] * v) / k[j]
            })
            .collect();
        qd_prev = plant.qd.clone();
        for (j, (h, q)) in q_h.iter().zip(&plant.q).enumerate() {
            assert!((h - q).abs() <= 0.1, "joint {j}: far from the pose");
        }
        poses.push(q_h);
        plant.step(&tau);
    }
    for (j, (a, b)) in poses[0].iter().zip(&poses[1]).enumerate() {
        assert!(
            (a - b).abs() < 1e-9,
            "joint {j}: the hold pose moved: {a} vs {b}"
        );
    }
    rig.ctl.commands.push(RtCommand::Arm).unwrap();
    run(&mut rig, &mut plant, &mut data, 2000);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    rig.ctl.commands.push(RtCommand::Stop).unwrap();
    let mut n = 0;
    while !rig.step.stopped() {
        let s = plant.state();
        let tau = rig.tick(&s);
        assert_eq!(rig.step.lifecycle(), Lifecycle::Stopping);
        plant.step(&tau);
        n += 1;
        assert!(n < 10_000);
    }
    // The ramp lasts ramp_s = 0.2 s of plant time.
    let ramp = (0.2 * RATE) as usize;
    assert!((ramp + 1..=ramp + 2).contains(&n), "{n} ticks");
    assert!(
        reports(&mut rig)
            .iter()
            .any(|r| matches!(r, RtReport::Stopped { .. }))
    );
}

/// The daemon's timing at 1 kHz: the plant applies the answer to state `k` over the period
/// after the next state (one sample of delay, as a Franka). With the implicit law (the
/// default) the paper's Table 1 gains start under the 1000 N·m/s rate limit and track the
/// eight; the same gains with the explicit law do not (the safety stage limits the torque
/// on most ticks and the tip leaves the curve).
#[test]
fn implicit_law_at_1khz_with_one_sample_of_delay_tracks_the_eight() {
    use trocar_mechanism::task::eight;
    const RATE_1K: f64 = 1000.0;
    let model = model();
    let q0 = centre_pose(&model);
    let mut results = Vec::new();
    for law in [
        trocar_mechanism::Law::default(),
        trocar_mechanism::Law::EXPLICIT,
    ] {
        let mut data = Data::new(&model);
        let mut plant = Plant::new(model.clone(), &q0, RATE_1K);
        let mut rig = Rig::new(model.clone(), step_config(RATE_1K, ReferenceConfig::Eight));
        let p = common::prepared_with_law(
            &model,
            "prismatic_extension",
            "paper_pe_w20",
            law.at_rate(RATE_1K),
            SwapKind::Mechanism,
            1,
            1,
        );
        rig.ctl.preparer.send(p).ok().unwrap();
        let mut in_flight = gravity(&model, &mut data, &q0);
        let (mut t0, mut rate_start, mut sq, mut n, mut limited) = (None, 0.0f64, 0.0, 0, 0);
        let mut prev: Option<Vec<f64>> = None;
        for _ in 0..4000 {
            let s = plant.state();
            let tau = rig.tick(&s);
            let running = rig.step.lifecycle() == Lifecycle::Running;
            if running && t0.is_none() {
                t0 = Some(rig.step.time());
            }
            if let Some(t0) = t0 {
                let tau_s = rig.step.time() - t0;
                let raw = rig.tel.tau_raw().unwrap().to_vec();
                if let Some(p) = &prev
                    && tau_s <= 0.05
                {
                    for (a, b) in raw.iter().zip(p) {
                        rate_start = rate_start.max((a - b).abs() * RATE_1K);
                    }
                }
                prev = Some(raw);
                if rig.tel.has(Telemetry::FLAG_SAFETY_LIMITED) {
                    limited += 1;
                }
                if tau_s >= 2.0 {
                    let tip = common::frame_position(&model, &mut data, "instrument_tip", &plant.q);
                    sq += (tip - eight(tau_s).position).norm_squared();
                    n += 1;
                }
            }
            // One sample of delay: this period runs on the previous answer.
            plant.step(&in_flight);
            in_flight = tau;
        }
        let rms = (sq / n.max(1) as f64).sqrt();
        eprintln!(
            "1 kHz, one sample of delay, PE paper_pe_w20, {} law, 4 s: tip RMS {:.4} mm over \
             t >= 2 s ({n} ticks), torque rate max in the first 50 ms {rate_start:.1} N·m/s, \
             {limited} rate-limited ticks",
            law.kind.name(),
            rms * 1e3
        );
        results.push((rms, rate_start, limited));
    }
    let (rms, rate_start, limited) = results[0];
    assert!(rms < 0.5e-3, "implicit: tip RMS {rms} m");
    assert!(
        rate_start < 1000.0,
        "implicit: start rate {rate_start} N·m/s"
    );
    assert_eq!(limited, 0, "implicit: rate-limited ticks");
    let (rms_e, _, limited_e) = results[1];
    assert!(
        limited_e > 100 || rms_e > 10.0 * rms,
        "explicit: tip RMS {rms_e} m, {limited_e} limited ticks"
    );
}
