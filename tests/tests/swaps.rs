//! Live swaps with the real processes: a gain set, then the Virtual Instrument, then the
//! relaxed RCM, swapped in mid-run with `trocarctl`; no plant step goes unanswered, the
//! controller torque changes by at most the rate limit per tick across every swap, and the
//! tracking is still good afterwards. At 1 kHz, the robot's rate, with one sample of delay
//! (the daemon's default implicit law).
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use trocar_e2e::{Rig, Robot, SimOpts, TelemetryLog, ctl_draining, serial, workspace};
use trocar_protocol::{Lifecycle, Telemetry};

const RATE: f64 = 1000.0;

#[test]
fn gain_and_mechanism_swaps_mid_run_keep_every_tick_and_the_rate_limit() {
    let _g = serial();
    let rig = Rig::new("swaps").unwrap();
    let cfg = rig.daemon_config("trocard.toml", RATE, "").unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    // The plant runs until the last swap has been running long enough (below), then ends
    // on SIGTERM: a fixed length raced the daemon's checks of each swap, which take wall
    // time while the lockstep plant runs on.
    let opts = SimOpts {
        duration_s: None,
        ..SimOpts::lockstep(RATE, 1.0)
    };
    let mut sim = rig.start_sim(&opts, "sim.log").unwrap();
    let active = Lifecycle::Running.as_u8();
    log.drain_until(Duration::from_secs(60), "running for 1.5 s", |t| {
        t.lifecycle == active && t.plant_seq as f64 > 1.5 * RATE
    })
    .unwrap();

    // Same mechanism, 20 % more damping everywhere.
    let gains = rig.path("pe_damped.toml");
    let mut text = String::from("mechanism = \"prismatic_extension\"\n[gains]\n");
    for (name, k, c) in [
        ("tip_x", 2500.0, 401.0),
        ("tip_y", 3180.0, 572.0),
        ("tip_z", 1940.0, 277.0),
        ("j2", 0.131, 0.56),
        ("j4", 0.148, 1.2),
        ("rcm_x", 3470.0, 810.0),
        ("rcm_y", 4230.0, 984.0),
        ("rcm_z", 1930.0, 359.0),
    ] {
        text.push_str(&format!("{name} = {{ k = {k:?}, c = {:?} }}\n", c * 1.2));
    }
    std::fs::write(&gains, text).unwrap();
    let (code, out, err) =
        ctl_draining(&rig, &mut log, &["gains", "set", gains.to_str().unwrap()]).unwrap();
    assert_eq!(code, 0, "gains set: {out}{err}");
    assert!(out.contains("spectral radius"), "{out}");
    let seq_gains = log.samples.last().unwrap().plant_seq;

    // Long enough for the settling window below (0.45 s) plus over half a second.
    log.drain_until(Duration::from_secs(60), "1 s more", |t| {
        t.plant_seq > seq_gains + RATE as u64
    })
    .unwrap();
    let (code, out, err) =
        ctl_draining(&rig, &mut log, &["mechanism", "swap", "virtual_instrument"]).unwrap();
    assert_eq!(code, 0, "swap to VI: {out}{err}");
    let seq_vi = log.samples.last().unwrap().plant_seq;

    log.drain_until(Duration::from_secs(60), "1.5 s more", |t| {
        t.plant_seq > seq_vi + 3 * RATE as u64 / 2
    })
    .unwrap();
    let file = workspace().join("config/mechanisms/relaxed_rcm.toml");
    let gfile = workspace().join("config/gains/paper_relaxed_rcm.toml");
    let (code, out, err) = ctl_draining(
        &rig,
        &mut log,
        &[
            "mechanism",
            "swap",
            file.to_str().unwrap(),
            "--gains",
            gfile.to_str().unwrap(),
        ],
    )
    .unwrap();
    assert_eq!(code, 0, "swap to relaxed RCM: {out}{err}");
    let seq_rcm = log.samples.last().unwrap().plant_seq;

    // The relaxed RCM in, then its settling window and 1 s more.
    log.drain_until(Duration::from_secs(60), "the relaxed RCM swapped in", |t| {
        t.mechanism_id == 3
    })
    .unwrap();
    let seq_in = log
        .samples
        .iter()
        .find(|t| t.mechanism_id == 3)
        .unwrap()
        .plant_seq;
    let settle = (0.45 * RATE) as u64;
    log.drain_until(Duration::from_secs(60), "the relaxed RCM settled", |t| {
        t.plant_seq > seq_in.max(seq_rcm) + settle + RATE as u64
    })
    .unwrap();
    sim.signal(libc::SIGTERM);
    assert_eq!(sim.wait_exit(Duration::from_secs(5)).unwrap(), Some(0));
    log.drain().unwrap();
    let s = rig.clean_sim_summary("sim.log").unwrap();
    assert_eq!(s["end"], "signal", "{s}");
    let steps = s["steps"].as_u64().unwrap();
    assert_eq!(s["answered"].as_u64(), Some(steps), "{s}");

    let t = &log.samples;
    let mut robot = Robot::new();
    let dt = 1.0 / RATE;
    let (mut pairs, mut swapped, mut worst) = (0u64, 0u32, 0.0f64);
    let mut ids = vec![(t[0].mechanism_id, t[0].gain_set_id)];
    for w in t.windows(2) {
        if w[1].has(Telemetry::FLAG_SWAPPED) {
            swapped += 1;
        }
        if *ids.last().unwrap() != (w[1].mechanism_id, w[1].gain_set_id) {
            ids.push((w[1].mechanism_id, w[1].gain_set_id));
        }
        if w[1].tick != w[0].tick + 1 {
            continue;
        }
        assert_eq!(
            w[1].plant_seq,
            w[0].plant_seq + 1,
            "sequence gap at tick {}",
            w[1].tick
        );
        let (g0, g1) = (
            robot.gravity(w[0].q().unwrap()),
            robot.gravity(w[1].q().unwrap()),
        );
        for j in 0..7 {
            let c0 = w[0].tau[j] - g0[j];
            let c1 = w[1].tau[j] - g1[j];
            worst = worst.max((c1 - c0).abs());
        }
        pairs += 1;
    }
    eprintln!(
        "swaps: {pairs} tick pairs checked, largest controller-torque step {worst:.4} N·m (limit {:.4}), ids {ids:?}",
        1000.0 * dt
    );
    assert!(pairs as f64 >= 0.9 * steps as f64);
    assert!(
        worst <= 1000.0 * dt + 1e-9,
        "torque step {worst} N·m exceeds the rate limit"
    );
    assert!(swapped >= 3, "FLAG_SWAPPED on {swapped} ticks");
    // Initial controller, then gains (same mechanism), then VI, then relaxed RCM.
    let m: Vec<u64> = ids.iter().map(|x| x.0).filter(|x| *x != 0).collect();
    let g: Vec<u64> = ids.iter().map(|x| x.1).filter(|x| *x != 0).collect();
    assert_eq!(m, vec![1, 1, 2, 3], "{ids:?}");
    assert_eq!(g, vec![1, 2, 3, 4], "{ids:?}");

    // Still tracking after each swap (after its ramp and 0.25 s of settling).
    for (from, to, tip_max_rms, rcm_max) in [
        (seq_gains + settle, seq_vi, 5e-3, 5e-3),
        (seq_vi + settle, seq_rcm, 5e-3, 5e-3),
        // The relaxed RCM lets the shaft wander 30 mm around the RCM.
        (seq_rcm + settle, u64::MAX, 5e-3, 45e-3),
    ] {
        let (mut sq, mut n, mut rcm) = (0.0, 0u64, 0.0f64);
        for x in t.iter().filter(|x| {
            x.plant_seq >= from && x.plant_seq < to && x.lifecycle == Lifecycle::Running.as_u8()
        }) {
            let z = x.z_c().unwrap();
            sq += z[0] * z[0] + z[1] * z[1] + z[2] * z[2];
            n += 1;
            rcm = rcm.max(robot.rcm_distance(x.q().unwrap()));
        }
        assert!(n as f64 > 0.5 * RATE, "{n} samples in [{from}, {to})");
        let rms = (sq / n as f64).sqrt();
        eprintln!(
            "  from seq {from}: tip RMS {:.3} mm, RCM distance max {:.3} mm",
            rms * 1e3,
            rcm * 1e3
        );
        assert!(rms < tip_max_rms, "tip RMS {rms} m from seq {from}");
        assert!(rcm < rcm_max, "RCM distance {rcm} m from seq {from}");
    }
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(20)).unwrap(),
        Some(0),
        "{}",
        daemon.log_text()
    );
}
