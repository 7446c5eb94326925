//! Failures of either process, with the real binaries: a `kill -9`ed plant (the daemon
//! holds safely and resumes when a new plant starts), a `kill -9`ed daemon (a realtime
//! plant faults within its miss threshold and accepts a restarted daemon), and SIGTERM
//! (the daemon ramps to hold and exits cleanly).
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use trocar_e2e::{Rig, SimOpts, TelemetryLog, serial};
use trocar_protocol::{EventKind, Lifecycle, Telemetry};

const LONG: Duration = Duration::from_secs(60);

/// Joint hold at 1 kHz: the default gains are stable at 1 kHz (the paper's are not).
const JOINT_HOLD: &str = "[controller]\nmechanism = \"joint_hold\"\n";

#[test]
fn killed_plant_daemon_holds_then_resumes_with_a_new_plant() {
    let _g = serial();
    let rig = Rig::new("plant_kill").unwrap();
    let cfg = rig.daemon_config("trocard.toml", 1000.0, "").unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let opts = SimOpts {
        duration_s: None,
        ..SimOpts::lockstep(1000.0, 1.0)
    };
    let mut sim = rig.start_sim(&opts, "sim1.log").unwrap();
    let active = Lifecycle::Running.as_u8();
    log.drain_until(LONG, "running", |t| {
        t.lifecycle == active && t.plant_seq > 1000
    })
    .unwrap();
    let (m, g) = {
        let last = log.samples.last().unwrap();
        (last.mechanism_id, last.gain_set_id)
    };
    sim.kill9();
    // The daemon notices the silence and holds (status: safe hold).
    rig.wait_status(LONG, "in safe hold after the plant died", |s| {
        s.lifecycle == Lifecycle::SafeHold.as_u8()
    })
    .unwrap();
    let (_, out, _) = rig.ctl(&["status"]).unwrap();
    assert!(
        out.contains("safe_hold") && out.contains("no plant sample"),
        "{out}"
    );
    // A new plant (seq restarts at 0): the daemon answers it, first with the hold torque.
    log.drain().unwrap();
    let before = log.samples.len();
    let mut sim2 = rig
        .start_sim(&SimOpts::lockstep(1000.0, 2.0), "sim2.log")
        .unwrap();
    log.drain_while_running(&mut sim2, Duration::from_secs(120))
        .unwrap();
    let s = rig.sim_summary("sim2.log").unwrap();
    assert_eq!(s["misses"].as_u64(), Some(0), "{s}");
    assert_eq!(s["answered"].as_u64(), s["steps"].as_u64(), "{s}");
    let new: Vec<&Telemetry> = log.samples[before..].iter().collect();
    assert!(!new.is_empty());
    let first = new.first().unwrap();
    assert_ne!(
        first.lifecycle, active,
        "answered a restarted plant with the controller at once"
    );
    assert_eq!(first.plant_seq, 0);
    assert!(
        first.has(Telemetry::FLAG_STALE_STATE),
        "restart not judged out of order"
    );
    let resumed = new
        .iter()
        .find(|t| t.lifecycle == active)
        .expect("never resumed");
    assert!(
        resumed.plant_seq >= 10,
        "resumed at seq {}",
        resumed.plant_seq
    );
    // Same controller (no swap), tracking again at the end.
    let last = new.last().unwrap();
    assert_eq!((last.mechanism_id, last.gain_set_id), (m, g));
    assert_eq!(last.lifecycle, active);
    let z = last.z_c().unwrap();
    assert!((z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt() < 0.01);
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(20)).unwrap(),
        Some(0),
        "{}",
        daemon.log_text()
    );
}

#[test]
fn killed_daemon_realtime_plant_faults_then_accepts_a_restarted_daemon() {
    let _g = serial();
    let rig = Rig::new("daemon_kill").unwrap();
    let cfg = rig
        .daemon_config("trocard.toml", 1000.0, JOINT_HOLD)
        .unwrap();
    let events = rig.client.events_subscriber().unwrap();
    let opts = SimOpts {
        mode: "realtime",
        rate_hz: 1000.0,
        duration_s: None,
        extra: vec!["--max-misses=20".into()],
    };
    let mut sim = rig.start_sim(&opts, "sim.log").unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard1.log").unwrap();
    rig.wait_status(LONG, "active", |s| {
        s.lifecycle == Lifecycle::Running.as_u8()
    })
    .unwrap();
    while events.receive().unwrap().is_some() {}
    daemon.kill9();
    // The plant faults (brake) after 20 missed commands.
    let end = std::time::Instant::now() + LONG;
    let mut fault = None;
    while fault.is_none() && std::time::Instant::now() < end {
        while let Some(e) = events.receive().unwrap() {
            if e.kind() == Ok(EventKind::Fault) {
                fault = Some(*e);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let fault = fault.expect("the plant did not fault after the daemon died");
    assert!(
        fault.message().unwrap().contains("missed"),
        "{:?}",
        fault.message()
    );
    // A restarted daemon asks the plant to recover and runs again.
    let mut daemon2 = rig.start_daemon(&cfg, "trocard2.log").unwrap();
    let mut cleared = false;
    let end = std::time::Instant::now() + LONG;
    while !cleared && std::time::Instant::now() < end {
        while let Some(e) = events.receive().unwrap() {
            if e.kind() == Ok(EventKind::FaultCleared) {
                cleared = true;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        cleared,
        "no fault_cleared event; daemon log:\n{}",
        daemon2.log_text()
    );
    let st = rig
        .wait_status(LONG, "active after the restart", |s| {
            s.lifecycle == Lifecycle::Running.as_u8()
        })
        .unwrap();
    assert!(st.tick > 0);
    daemon2.signal(libc::SIGTERM);
    assert_eq!(
        daemon2.wait_exit(Duration::from_secs(20)).unwrap(),
        Some(0),
        "{}",
        daemon2.log_text()
    );
    sim.signal(libc::SIGTERM);
    assert_eq!(sim.wait_exit(Duration::from_secs(20)).unwrap(), Some(0));
    let s = rig.sim_summary("sim.log").unwrap();
    assert!(s["faults"].as_u64().unwrap() >= 1, "{s}");
    assert!(s["recoveries"].as_u64().unwrap() >= 1, "{s}");
}

#[test]
fn sigterm_ramps_to_hold_and_exits_cleanly() {
    let _g = serial();
    let rig = Rig::new("sigterm").unwrap();
    let cfg = rig
        .daemon_config("trocard.toml", 1000.0, JOINT_HOLD)
        .unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let opts = SimOpts {
        duration_s: None,
        extra: vec!["--max-timeouts=0".into(), "--timeout=0.05".into()],
        ..SimOpts::lockstep(1000.0, 1.0)
    };
    let _sim = rig.start_sim(&opts, "sim.log").unwrap();
    let active = Lifecycle::Running.as_u8();
    log.drain_until(LONG, "running", |t| {
        t.lifecycle == active && t.plant_seq > 500
    })
    .unwrap();
    daemon.signal(libc::SIGTERM);
    let code = loop {
        log.drain().unwrap();
        if !daemon.running() {
            break daemon.wait_exit(Duration::from_secs(1)).ok().flatten();
        }
        std::thread::sleep(Duration::from_micros(300));
    };
    log.drain().unwrap();
    let text = daemon.log_text();
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("stopped cleanly"), "{text}");
    // The last answers came from the stop ramp (stopping) and it ended on the hold torque.
    let last = log.samples.last().unwrap();
    assert_eq!(last.lifecycle, Lifecycle::Stopping.as_u8());
    let ramp: Vec<&Telemetry> = log
        .samples
        .iter()
        .filter(|t| t.lifecycle == Lifecycle::Stopping.as_u8())
        .collect();
    // 0.2 s ramp at 1 kHz.
    assert!(ramp.len() >= 190, "{} ramp ticks", ramp.len());
    assert_eq!(last.tau_raw().unwrap().len(), 7);
    // The daemon is gone: `status` says so and exits non-zero within its timeout.
    let out = std::process::Command::new(&trocar_e2e::bins().ctl)
        .args(["status", "--prefix", &rig.prefix, "--timeout", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("no status from a daemon"), "{err}");
}
