//! The shipped configuration files: `config/trocard.toml` passes the daemon's own
//! validation, `deploy/sim.toml` starts the plant at the solved centre pose, and the
//! systemd units carry the settings `docs/daemon.md` promises.
#![allow(clippy::unwrap_used)]

use std::process::Command;

use trocar_e2e::{bins, centre_pose, workspace};

#[test]
fn shipped_daemon_config_is_valid() {
    let out = Command::new(&bins().daemon)
        .arg("--config")
        .arg(workspace().join("config/trocard.toml"))
        .arg("--check")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("prismatic_extension") && text.contains("8000 Hz"),
        "{text}"
    );
    // A broken copy is refused with the key named.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let cfg = std::fs::read_to_string(workspace().join("config/trocard.toml")).unwrap();
    std::fs::write(
        &bad,
        cfg.replace("ramp_s = 0.2", "ramp_s = -1.0").replace(
            "../models/panda_instrument.urdf",
            &workspace()
                .join("models/panda_instrument.urdf")
                .display()
                .to_string(),
        ),
    )
    .unwrap();
    let out = Command::new(&bins().daemon)
        .arg("--config")
        .arg(&bad)
        .arg("--check")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("limits.ramp_s"));
}

#[test]
fn deploy_sim_config_starts_at_the_centre_pose() {
    let text = std::fs::read_to_string(workspace().join("deploy/sim.toml")).unwrap();
    let line = text.lines().find(|l| l.starts_with("q0 = [")).unwrap();
    let inner = line.trim_start_matches("q0 = [").trim_end_matches(']');
    let q0: Vec<f64> = inner
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect();
    let solved = centre_pose();
    assert_eq!(q0.len(), solved.len());
    for (a, b) in q0.iter().zip(&solved) {
        assert!((a - b).abs() < 1e-12, "{q0:?} vs {solved:?}");
    }
    assert!(text.contains("rate_hz = 8000.0"));
}

#[test]
fn units_are_notify_with_watchdog_and_rt_limits() {
    let d = std::fs::read_to_string(workspace().join("deploy/trocard.service")).unwrap();
    for needle in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "CPUAffinity=",
        "LimitRTPRIO=",
        "LimitMEMLOCK=infinity",
        "ExecReload=/bin/kill -HUP $MAINPID",
    ] {
        assert!(d.contains(needle), "trocard.service lacks {needle}");
    }
    let s = std::fs::read_to_string(workspace().join("deploy/trocar-sim.service")).unwrap();
    for needle in [
        "Restart=on-failure",
        "CPUAffinity=",
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
    ] {
        assert!(s.contains(needle), "trocar-sim.service lacks {needle}");
    }
}
