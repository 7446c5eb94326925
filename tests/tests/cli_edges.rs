//! What a new user meets first, with the real binaries: `trocarctl watch` from outside the
//! repository and its miss count over the watched window, a closed output pipe, options
//! after a position, `gains get` of the shipped 1 kHz gain sets, gain-set names that do
//! not depend on the command that sent them, errors as JSON with `--json`, a clear refusal
//! for a user without access, and a SIGHUP that does not report a `--prefix` override as
//! a change.
#![allow(clippy::unwrap_used)]

use std::io::Read;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::Stdio;
use std::time::Duration;

use trocar_e2e::{Rig, SimOpts, serial, workspace};
use trocar_protocol::Lifecycle;

const LONG: Duration = Duration::from_secs(60);
const JOINT_HOLD: &str = "[controller]\nmechanism = \"joint_hold\"\n";

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

#[test]
fn watch_runs_outside_the_repository_and_counts_misses_of_its_window() {
    let _g = serial();
    let rig = Rig::new("edge_watch").unwrap();
    let cfg = rig.daemon_config("trocard.toml", 1000.0, "").unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    // A plant that dies while the controller runs: the daemon counts a miss.
    let opts = SimOpts {
        duration_s: None,
        ..SimOpts::lockstep(1000.0, 1.0)
    };
    let mut sim = rig.start_sim(&opts, "sim1.log").unwrap();
    rig.wait_status(LONG, "running", |s| {
        s.lifecycle == Lifecycle::Running.as_u8() && s.plant_seq > 500
    })
    .unwrap();
    sim.kill9();
    let held = rig
        .wait_status(LONG, "in safe hold with a miss", |s| {
            s.lifecycle == Lifecycle::SafeHold.as_u8() && s.misses > 0
        })
        .unwrap();
    // Watch a second, healthy run from a directory without the repository's files.
    let elsewhere = tempfile::tempdir().unwrap();
    let watch = rig
        .ctl_command(elsewhere.path(), &["watch", "--json", "--idle", "1.5"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut sim2 = rig
        .start_sim(&SimOpts::lockstep(1000.0, 1.5), "sim2.log")
        .unwrap();
    assert_eq!(
        sim2.wait_exit(LONG).unwrap(),
        Some(0),
        "{}",
        sim2.log_text()
    );
    let out = watch.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "watch failed outside the repository: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = json(&stdout);
    assert!(r["samples"].as_u64().unwrap() > 1000, "{r}");
    assert_eq!(
        r["daemon_misses"].as_u64(),
        Some(0),
        "misses of the window: {r}"
    );
    assert!(
        r["daemon_misses_total"].as_u64().unwrap() >= held.misses,
        "lifetime misses: {r}"
    );
    // The built-in model gave the shaft's distance from the RCM.
    let seg = r["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["running_samples"].as_u64().unwrap_or(0) > 0)
        .unwrap_or_else(|| panic!("no running segment: {r}"));
    let d = seg["rcm_distance_max_m"].as_f64().unwrap();
    assert!(d.is_finite() && d < 0.01, "{seg}");
    // The end of the bounded run is the plant's end, not a missing sample.
    let end = std::time::Instant::now() + LONG;
    let status = loop {
        let (_, status, _) = rig.ctl(&["status"]).unwrap();
        if status.contains("safe_hold") || std::time::Instant::now() >= end {
            break status;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.contains("the plant ended its run"), "{status}");
    assert!(!status.contains("no plant sample"), "{status}");
    let after = rig.client.status(Duration::from_secs(5)).unwrap().unwrap();
    assert_eq!(
        after.misses, held.misses,
        "the plant's end counted as a miss"
    );
    let log = daemon.log_text();
    assert!(
        log.contains("running -> safe_hold: the plant ended its run"),
        "{log}"
    );
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(LONG).unwrap(), Some(0));
}

#[test]
fn status_into_a_closed_pipe_ends_quietly() {
    let _g = serial();
    let rig = Rig::new("edge_pipe").unwrap();
    let cfg = rig
        .daemon_config("trocard.toml", 1000.0, JOINT_HOLD)
        .unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    rig.wait_status(LONG, "published", |_| true).unwrap();
    for args in [&["status"][..], &["status", "--json"][..]] {
        // `trocarctl status | head -0`: the reader is gone before anything is written.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let mut child = rig
            .ctl_command(&workspace(), args)
            .stdout(writer)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let st = child.wait().unwrap();
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(
            st.signal() == Some(libc::SIGPIPE) || st.success(),
            "{args:?}: {st:?} {err}"
        );
    }
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(LONG).unwrap(), Some(0));
}

/// `[gains] name = { k = .., c = .. }` of a gain file, by spring name.
fn gains_of(text: &str) -> Vec<(String, f64, f64)> {
    let t: toml::Table = toml::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"));
    let mut v: Vec<(String, f64, f64)> = t["gains"]
        .as_table()
        .unwrap()
        .iter()
        .map(|(name, g)| {
            let num = |k: &str| g[k].as_float().or(g[k].as_integer().map(|i| i as f64));
            (name.clone(), num("k").unwrap(), num("c").unwrap())
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn large_gain_sets_are_read_back_and_named_after_their_file() {
    let _g = serial();
    let rig = Rig::new("edge_gains").unwrap();
    let file = workspace().join("config/gains/synth_vi_w100_1khz.toml");
    let file_text = std::fs::read_to_string(&file).unwrap();
    let description = toml::from_str::<toml::Table>(&file_text).unwrap()["description"]
        .as_str()
        .unwrap()
        .to_string();
    assert_ne!(description, "synth_vi_w100_1khz");
    let cfg = rig
        .daemon_config(
            "trocard.toml",
            1000.0,
            "[controller]\nmechanism = \"virtual_instrument\"\ngains = \"synth_vi_w100_1khz\"\n",
        )
        .unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let opts = SimOpts {
        duration_s: None,
        ..SimOpts::lockstep(1000.0, 1.0)
    };
    let _sim = rig.start_sim(&opts, "sim.log").unwrap();
    rig.wait_status(LONG, "running", |s| {
        s.lifecycle == Lifecycle::Running.as_u8()
    })
    .unwrap();

    // `gains get` of a 10-spring set: longer than the old 512-byte answer, read whole.
    let (code, text, err) = rig.ctl(&["gains", "get"]).unwrap();
    assert_eq!(code, 0, "{text}{err}");
    assert!(text.len() > 512, "{} bytes", text.len());
    let got = gains_of(&text);
    let want = gains_of(&file_text);
    assert_eq!(got.len(), want.len(), "{text}");
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g.0, w.0);
        assert!(
            (g.1 - w.1).abs() <= 1e-12 * w.1.abs().max(1.0),
            "{g:?} {w:?}"
        );
        assert!(
            (g.2 - w.2).abs() <= 1e-12 * w.2.abs().max(1.0),
            "{g:?} {w:?}"
        );
    }
    let (code, text, _) = rig.ctl(&["gains", "get", "--json"]).unwrap();
    assert_eq!(code, 0);
    assert!(json(&text)["gains"].as_object().unwrap().len() == want.len());

    // The same file sent two ways gets the same, whole name: its stem.
    let path = file.display().to_string();
    for args in [
        &["gains", "set", path.as_str()][..],
        &[
            "mechanism",
            "swap",
            "virtual_instrument",
            "--gains",
            path.as_str(),
        ][..],
    ] {
        let before = rig.client.status(Duration::from_secs(5)).unwrap().unwrap();
        let (code, out, err) = rig.ctl(args).unwrap();
        assert_eq!(code, 0, "{args:?}: {out}{err}");
        let st = rig
            .wait_status(LONG, "the new gain set", |s| {
                s.gain_set_id > before.gain_set_id
            })
            .unwrap();
        assert_eq!(
            st.gain_set_name().unwrap(),
            "synth_vi_w100_1khz",
            "{args:?}"
        );
    }
    // Options after a position.
    let (code, out, err) = rig
        .ctl(&["reference", "point", "0.45,0.0,0.16", "--json"])
        .unwrap();
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(json(&out)["accepted"], true, "{out}");
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(LONG).unwrap(), Some(0));
}

#[test]
fn client_side_errors_honour_json() {
    let rig = Rig::new("edge_json").unwrap();
    // No daemon under this prefix.
    let out = std::process::Command::new(&trocar_e2e::bins().ctl)
        .args([
            "status",
            "--json",
            "--timeout",
            "0.3",
            "--prefix",
            &rig.prefix,
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v = json(&String::from_utf8_lossy(&out.stdout));
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("no status from a daemon"),
        "{v}"
    );
    // Bad input, refused before anything is sent.
    for (args, needle) in [
        (&["reference", "point", "0.4,0.1", "--json"][..], "X,Y,Z"),
        (
            &["gains", "set", "/nonexistent/g.toml", "--json"][..],
            "/nonexistent/g.toml",
        ),
    ] {
        let (code, out, err) = rig.ctl(args).unwrap();
        assert_eq!(code, 1, "{args:?}: {out}{err}");
        let v = json(&out);
        assert!(
            v["error"].as_str().unwrap().contains(needle),
            "{args:?}: {v}"
        );
    }
    // Without --json the error stays text on stderr.
    let (code, out, err) = rig.ctl(&["reference", "point", "0.4,0.1"]).unwrap();
    assert_eq!(code, 1);
    assert!(out.is_empty() && err.contains("X,Y,Z"), "{out}{err}");
}

#[test]
fn a_user_without_access_is_told_so() {
    let _g = serial();
    // SAFETY: geteuid(2) cannot fail.
    let euid = unsafe { libc::geteuid() };
    assert_eq!(
        euid, 0,
        "this test starts trocarctl as another user (nobody) and needs root"
    );
    let rig = Rig::new("edge_access").unwrap();
    let cfg = rig
        .daemon_config("trocard.toml", 1000.0, JOINT_HOLD)
        .unwrap();
    let mut daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    rig.wait_status(LONG, "published", |_| true).unwrap();
    let out = rig
        .ctl_command(std::path::Path::new("/"), &["status"])
        .uid(65534)
        .gid(65534)
        .env_remove("HOME")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("permission denied on the daemon's services (owner only)")
            && err.contains("belongs to uid 0"),
        "{err}"
    );
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(LONG).unwrap(), Some(0));
}

#[test]
fn sighup_keeps_a_prefix_given_on_the_command_line() {
    let _g = serial();
    let rig = Rig::new("edge_hup").unwrap();
    let model = workspace().join("models/panda_instrument.urdf");
    let cfg = rig.path("trocard.toml");
    std::fs::write(
        &cfg,
        format!(
            "prefix = \"somewhere/else\"\nrate_hz = 1000.0\nmodel = {:?}\n{JOINT_HOLD}",
            model.display().to_string()
        ),
    )
    .unwrap();
    let mut cmd = std::process::Command::new(&trocar_e2e::bins().daemon);
    cmd.arg("--config")
        .arg(&cfg)
        .args(["--prefix", &rig.prefix]);
    let mut daemon = trocar_e2e::Proc::spawn("trocard", cmd, rig.path("trocard.log")).unwrap();
    rig.wait_status(LONG, "published", |_| true).unwrap();
    daemon.signal(libc::SIGHUP);
    let end = std::time::Instant::now() + LONG;
    while !daemon.log_text().contains("SIGHUP reload") {
        assert!(std::time::Instant::now() < end, "{}", daemon.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
    let log = daemon.log_text();
    assert!(!log.contains("`prefix` changed"), "{log}");
    assert!(log.contains("nothing changed"), "{log}");
    // A real change of a restart-only key is still reported.
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, text.replace("rate_hz = 1000.0", "rate_hz = 2000.0")).unwrap();
    daemon.signal(libc::SIGHUP);
    while !daemon.log_text().contains("`rate_hz` changed") {
        assert!(std::time::Instant::now() < end, "{}", daemon.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!daemon.log_text().contains("`prefix` changed"));
    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(LONG).unwrap(), Some(0));
}
