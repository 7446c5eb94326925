//! The in-process replay against the real daemon: a 3 s run of the shipped 1 kHz
//! configuration (the implicit law, one sample of delay) on `deploy/sim.toml`'s plant,
//! lockstep paced at real time, with a mechanism swap; `trocarctl experiment --replay`
//! of its watch report, sampled at 1 kHz, gives the daemon's per-segment figures (the
//! replay models the daemon's loop, start and swap), and its continuous-time replay is
//! within 5 % of them.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::Duration;

use trocar_e2e::{Rig, bins, serial, workspace};
use trocar_procs::Proc;
use trocar_protocol::Lifecycle;

const LONG: Duration = Duration::from_secs(60);

#[test]
fn the_sampled_replay_gives_the_daemons_figures_per_segment() {
    let _g = serial();
    let rig = Rig::new("replay").unwrap();
    let ws = workspace();
    let mut cmd = Command::new(&bins().daemon);
    cmd.arg("--config")
        .arg(ws.join("config/trocard-1khz.toml"))
        .args(["--prefix", &rig.prefix]);
    let mut daemon = Proc::spawn("trocard", cmd, rig.path("trocard.log")).unwrap();
    let (report, series) = (rig.path("report.json"), rig.path("series.csv"));
    let watch = rig
        .ctl_command(
            &ws,
            &[
                "watch",
                "--json",
                "--idle",
                "2",
                "--series",
                series.to_str().unwrap(),
            ],
        )
        .stdout(std::fs::File::create(&report).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut cmd = Command::new(&bins().sim);
    cmd.arg("--config")
        .arg(ws.join("deploy/sim.toml"))
        .args(["--prefix", &rig.prefix, "--rate", "1000", "--duration", "3"])
        .args(["--pace", "1"]);
    let mut sim = Proc::spawn("trocar-sim", cmd, rig.path("sim.log")).unwrap();
    rig.wait_status(LONG, "running past 1 s", |s| {
        s.lifecycle == Lifecycle::Running.as_u8() && s.plant_seq >= 1000
    })
    .unwrap();
    let (code, out, err) = rig
        .ctl(&[
            "mechanism",
            "swap",
            "virtual_instrument",
            "--gains",
            "paper_vi_w20",
        ])
        .unwrap();
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(sim.wait_exit(LONG).unwrap(), Some(0));
    let watch = watch.wait_with_output().unwrap();
    assert!(watch.status.success());
    daemon.stop(Duration::from_secs(10));

    let out_dir = rig.path("replay");
    let run = Command::new(&bins().ctl)
        .current_dir(&ws)
        .args([
            "experiment",
            "--replay",
            report.to_str().unwrap(),
            "--daemon-series",
            series.to_str().unwrap(),
            "--control-rate",
            "1000",
            "--plant-config",
            "deploy/sim.toml",
            "--out",
            out_dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("replay.json")).unwrap())
            .unwrap();
    let figures = |who: &str| r[who]["figures"].as_array().unwrap().clone();
    let (daemon_f, sampled_f, cont_f) =
        (figures("daemon"), figures("sampled"), figures("continuous"));
    // The swap landed where the daemon applied it, in both segments' windows.
    assert_eq!(daemon_f.len(), 2, "{out}");
    let applied = r["sampled"]["applied_at"].as_array().unwrap();
    let start = r["continuous"]["schedule"]["segment"][1]["start_s"]
        .as_f64()
        .unwrap();
    assert!((applied[1].as_f64().unwrap() - start).abs() < 1e-9);
    for i in 0..2 {
        let n = |f: &serde_json::Value| f["samples"].as_u64().unwrap();
        assert_eq!(n(&daemon_f[i]), n(&sampled_f[i]), "{out}");
        assert!(n(&daemon_f[i]) > 300, "{out}");
        for key in ["tip_rms", "tip_max", "rcm_rms", "rcm_max"] {
            let v = |f: &serde_json::Value| f[key].as_f64().unwrap();
            let (d, s, c) = (v(&daemon_f[i]), v(&sampled_f[i]), v(&cont_f[i]));
            // The daemon and its in-process model: the same to well under a per cent.
            assert!(
                (d / s - 1.0).abs() < 0.005,
                "window {i} {key}: daemon {d:e}, replay {s:e}\n{out}"
            );
            // Against continuous time: the sampled loop's own difference, within the 5 %
            // the 1 kHz loop is held to (1.4 % at most in a quiet run).
            assert!(
                (d / c - 1.0).abs() < 0.05,
                "window {i} {key}: daemon {d:e}, continuous {c:e}\n{out}"
            );
        }
    }
}
