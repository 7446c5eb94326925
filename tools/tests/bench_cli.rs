//! `trocarctl bench` runs a short session against the real `trocar-sim` and `trocard` and
//! writes a well-formed report. No timing is asserted: only that every figure exists.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

const CTL: &str = env!("CARGO_BIN_EXE_trocarctl");

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// `trocar-sim` and `trocard`: `TROCAR_BIN_DIR`, else beside `trocarctl`, else built once
/// into `<target>/bench-bins` (a separate target directory: the running `cargo test` holds
/// the lock of its own).
fn binaries() -> (PathBuf, PathBuf) {
    let has = |d: &Path| d.join("trocar-sim").is_file() && d.join("trocard").is_file();
    if let Some(d) = std::env::var_os("TROCAR_BIN_DIR").map(PathBuf::from)
        && has(&d)
    {
        return (d.join("trocar-sim"), d.join("trocard"));
    }
    let here = Path::new(CTL).parent().unwrap().to_path_buf();
    if has(&here) {
        return (here.join("trocar-sim"), here.join("trocard"));
    }
    let target = here.parent().unwrap().join("bench-bins");
    let st = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(workspace())
        .args([
            "build",
            "-j",
            "2",
            "-p",
            "trocar-sim-plant",
            "-p",
            "trocar-daemon",
            "--bins",
        ])
        .env("CARGO_TARGET_DIR", &target)
        .status()
        .unwrap();
    assert!(st.success(), "building trocar-sim and trocard failed");
    let d = target.join("debug");
    (d.join("trocar-sim"), d.join("trocard"))
}

#[test]
fn a_short_bench_session_writes_a_complete_report_and_histogram() {
    let (sim, daemon) = binaries();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let ws = workspace();
    let o = Command::new(CTL)
        .current_dir(&ws)
        .args([
            "bench",
            "--ticks",
            "300",
            "--warmup",
            "300",
            "--strategies",
            "event,predictive",
        ])
        // A controller that is stable at the simulator's default pose and at 1 kHz.
        .args([
            "--rate",
            "1000",
            "--mechanism",
            "joint_hold",
            "--gains",
            "joint_hold_default",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--sim-bin")
        .arg(&sim)
        .arg("--daemon-bin")
        .arg(&daemon)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    let runs = j["runs"].as_array().unwrap();
    let kinds: Vec<(String, String)> = runs
        .iter()
        .map(|r| {
            (
                r["kind"].as_str().unwrap().to_owned(),
                r["strategy"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    for s in ["event", "predictive"] {
        for k in ["baseline", "trocard"] {
            assert!(
                kinds.contains(&(k.to_owned(), s.to_owned())),
                "{k}/{s} missing: {kinds:?}\n{stderr}"
            );
        }
    }
    for r in runs {
        assert!(r["steps"].as_u64().unwrap() > 0, "{r}");
        for key in ["latency_us", "compute_us", "period_jitter_us", "wake_us"] {
            let d = &r[key];
            assert!(
                d.is_object(),
                "{key} of {}/{}: {d}",
                r["kind"],
                r["strategy"]
            );
            let v: Vec<f64> = ["min", "p50", "p90", "p99", "p999", "max"]
                .iter()
                .map(|q| d[*q].as_f64().unwrap())
                .collect();
            assert!(v.windows(2).all(|w| w[0] <= w[1]), "{key}: {v:?}");
        }
        assert!(r["plant_summary"].is_object(), "{r}");
    }
    assert_eq!(
        j["overhead"].as_array().unwrap().len(),
        2,
        "{}",
        j["overhead"]
    );
    let png = std::fs::read(out.join("latency_hist.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(stdout.contains("closed loop state->torque"), "{stdout}");
}
