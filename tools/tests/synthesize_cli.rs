//! `trocarctl synthesize` and `trocarctl gains check`: output layout, written file, and
//! error exits, on one-pose tasks (cheap solves).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn trocarctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trocarctl"))
        .args(args)
        .current_dir(ROOT)
        .env("RUST_BACKTRACE", "0")
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Scratch directory unique to this test binary and test name.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("trocar-synth-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The paper task's header with one tip (the centre pose) and optional extra lines.
fn one_pose_task(dir: &Path, extra: &str) -> PathBuf {
    let body = format!(
        "name = \"one_pose\"\n\
         rcm = [0.4, 0.0, 0.35]\n\
         centre = [0.45, 0.0, 0.15]\n\
         seed = [2.03, 0.5235987755982988, -1.92, -2.0943951023931953, -0.64, 1.0, -0.92]\n\
         {extra}\n\
         tips = [[0.45, 0.0, 0.15]]\n"
    );
    let p = dir.join("task.toml");
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn malformed_task_file_names_file_and_key() {
    let dir = scratch("malformed");
    let task = dir.join("bad.toml");
    std::fs::write(&task, "name = \"x\"\nrcm = [0.4, 0.0]\ncentre = 3\n").unwrap();
    let out_file = dir.join("out.toml");
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("bad.toml"), "{err}");
    assert!(err.contains("rcm") || err.contains("centre"), "{err}");
    assert!(!out_file.exists());
    // Missing file.
    let out = trocarctl(&[
        "gains",
        "check",
        "config/gains/paper_pe_w20.toml",
        "--mechanism",
        "prismatic_extension",
        "--task",
        "config/tasks/does_not_exist.toml",
    ]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("does_not_exist.toml"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn singular_pose_is_named_with_its_condition_number() {
    let dir = scratch("singular");
    let task = one_pose_task(&dir, "max_condition = 1.5");
    let out_file = dir.join("out.toml");
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    // The centre pose is solved first and is the one reported.
    let err = text(&out.stderr);
    assert!(err.contains("pose 'centre'"), "{err}");
    assert!(err.contains("singular") && err.contains("cond = "), "{err}");
    assert!(err.contains("limit 1.5e0"), "{err}");
    assert!(!out_file.exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn infeasible_requests_are_refused_clearly() {
    let dir = scratch("infeasible");
    let task = one_pose_task(&dir, "");
    let out_file = dir.join("out.toml");
    let task_s = task.to_str().unwrap();
    let out_s = out_file.to_str().unwrap();
    // Minimising gamma without a bound.
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--minimize-gamma",
        "--out",
        out_s,
    ]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--max-gain"));
    // A rate far too low for gamma = 1: the sampling design gives up with the reason.
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--control-rate",
        "5",
        "--out",
        out_s,
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("no gains written"), "{err}");
    assert!(err.contains("no certified gains at 5 Hz"), "{err}");
    assert!(!out_file.exists());
    // Bad rate.
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--control-rate=0",
        "--out",
        out_s,
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("--control-rate 0: must be a positive"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn synthesis_writes_a_loadable_certified_file_and_prints_the_table() {
    let dir = scratch("ok");
    let task = one_pose_task(&dir, "");
    let out_file = dir.join("pe_1khz.toml");
    let args = [
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task.to_str().unwrap(),
        "--control-rate",
        "1000",
        "--out",
        out_file.to_str().unwrap(),
    ];
    let out = trocarctl(&args);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", text(&out.stderr));
    // Tables 1-2 layout: one row per spring-damper, numbered 1..8, k and c columns.
    let header = stdout.lines().find(|l| l.contains("spring")).unwrap();
    assert!(header.contains(" k ") && header.contains(" c "), "{header}");
    for (i, name) in ["tip_x", "j2", "rcm_z"]
        .iter()
        .zip([1, 4, 8])
        .map(|(n, i)| (i, n))
    {
        let row = stdout
            .lines()
            .find(|l| l.split_whitespace().nth(1) == Some(name))
            .unwrap();
        assert_eq!(row.split_whitespace().next().unwrap(), i.to_string());
        let k: f64 = row.split_whitespace().nth(2).unwrap().parse().unwrap();
        let c: f64 = row.split_whitespace().nth(3).unwrap().parse().unwrap();
        assert!(k > 0.0 && c > 0.0, "{row}");
    }
    assert!(stdout.contains("solver: Solved") || stdout.contains("solver: AlmostSolved"));
    assert!(stdout.contains("iterations") && stdout.contains("s solver time"));
    assert!(stdout.contains("H-inf") && stdout.contains("tip0"));
    assert!(stdout.contains("certificate: all checks passed"));
    assert!(stdout.contains("sampling design:"));
    // The file: header with the command, loads and passes `gains check` at 1 kHz.
    let file = std::fs::read_to_string(&out_file).unwrap();
    assert!(
        file.starts_with("# Produced by: trocarctl synthesize --mechanism prismatic_extension")
    );
    assert!(file.contains("--control-rate 1000"));
    let out = trocarctl(&[
        "gains",
        "check",
        out_file.to_str().unwrap(),
        "--mechanism",
        "prismatic_extension",
        "--task",
        task.to_str().unwrap(),
        "--control-rate",
        "1000",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["certified"], Value::Bool(true));
    let rate = v["lowest_stable_rate_hz"].as_f64().unwrap();
    assert!(rate < 1000.0, "lowest stable rate {rate}");
    let rho = v["certificate"]["poses"][0]["sampled_radius"]
        .as_f64()
        .unwrap();
    assert!(rho < 1.0);
    std::fs::remove_dir_all(&dir).ok();
}
