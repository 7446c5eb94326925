//! Closed loop with the real processes: `trocar-sim` (lockstep, 8 kHz) and `trocard` with
//! the Prismatic Extension and the paper's Table 1 gains on the eight curve, explicit law
//! (its coordinates in telemetry are at the measured state, so the reference can be
//! recovered from them exactly; the implicit law at 1 kHz: `rate_1khz.rs`).
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use trocar_e2e::{Rig, Robot, SimOpts, TelemetryLog, serial};
use trocar_mechanism::task::eight;
use trocar_protocol::{Lifecycle, Telemetry};

const RATE: f64 = 8000.0;
/// Plant time of the run, s: the 1 s blend, 1 s to settle, then at least 1.5 s judged.
const DURATION: f64 = 4.5;

#[test]
fn tracks_the_eight_curve_and_keeps_the_shaft_at_the_rcm() {
    let _g = serial();
    let rig = Rig::new("closed_loop").unwrap();
    let cfg = rig
        .daemon_config(
            "trocard.toml",
            RATE,
            "[controller]\nlaw = \"explicit\"\n[reference]\nkind = \"eight\"\ntransition_s = 1.0\n",
        )
        .unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let mut sim = rig
        .start_sim(&SimOpts::lockstep(RATE, DURATION), "sim.log")
        .unwrap();
    log.drain_while_running(&mut sim, Duration::from_secs(120))
        .unwrap();
    assert_eq!(
        sim.wait_exit(Duration::from_secs(5)).unwrap(),
        Some(0),
        "{}",
        sim.log_text()
    );

    // The plant: every step answered by the daemon, nothing late, rejected or stale.
    let s = rig.clean_sim_summary("sim.log").unwrap();
    let steps = s["steps"].as_u64().unwrap();
    assert_eq!(steps, (DURATION * RATE) as u64);
    assert_eq!(s["answered"].as_u64(), Some(steps));

    // Telemetry: the daemon answered every sample in order (one tick per plant step).
    let t = &log.samples;
    assert!(
        t.len() as u64 >= steps * 9 / 10,
        "{} samples of {steps}",
        t.len()
    );
    for w in t.windows(2) {
        if w[1].tick == w[0].tick + 1 {
            assert_eq!(
                w[1].plant_seq,
                w[0].plant_seq + 1,
                "sequence gap at tick {}",
                w[1].tick
            );
        }
    }
    let first_run = t
        .iter()
        .find(|x| x.lifecycle == Lifecycle::Running.as_u8())
        .expect("the daemon never ran");
    // The reference started at the first running tick, blends over 1 s, then is the
    // paper's curve: FK(q) - (tip - reference) must equal eq. 13 at t - t0.
    let period = 1.0 / RATE;
    let t0 = first_run.plant_seq as f64 * period;
    let mut robot = Robot::new();
    let (mut sq, mut n, mut max_tip, mut max_rcm) = (0.0, 0u64, 0.0f64, 0.0f64);
    let mut max_ref_dev = 0.0f64;
    for x in t
        .iter()
        .filter(|x| x.lifecycle == Lifecycle::Running.as_u8())
    {
        let tau = x.plant_seq as f64 * period - t0;
        if tau < 2.0 {
            continue;
        }
        let q = x.q().unwrap();
        let z = x.z_c().unwrap();
        let e = nalgebra::Vector3::new(z[0], z[1], z[2]);
        let reference = robot.tip(q) - e;
        max_ref_dev = max_ref_dev.max((reference - eight(tau).position).norm());
        sq += e.norm_squared();
        n += 1;
        max_tip = max_tip.max(e.norm());
        max_rcm = max_rcm.max(robot.rcm_distance(q));
        assert!(!x.has(Telemetry::FLAG_NON_FINITE));
    }
    assert!(
        n as f64 >= 1.5 * RATE,
        "{n} running samples after the transition"
    );
    let rms = (sq / n as f64).sqrt();
    eprintln!(
        "closed loop: tip error RMS {:.3} mm, max {:.3} mm; RCM distance max {:.3} mm; reference deviation {:.2e} m",
        rms * 1e3,
        max_tip * 1e3,
        max_rcm * 1e3,
        max_ref_dev
    );
    assert!(
        max_ref_dev < 1e-9,
        "reference differs from eq. 13 by {max_ref_dev} m"
    );
    // Tracking: errors small against the curve's 50 mm / 25 mm amplitudes.
    assert!(rms < 5e-3, "tip error RMS {rms} m");
    assert!(max_rcm < 5e-3, "RCM distance {max_rcm} m");
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(20)).unwrap(),
        Some(0),
        "{}",
        daemon.log_text()
    );
}
