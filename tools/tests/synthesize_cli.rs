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
    // A rate far too low for gamma = 1 with the explicit law: the sampling design gives
    // up with the reason.
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--control-rate",
        "5",
        "--law",
        "explicit",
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
    let header = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("z_c"))
        .unwrap();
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
    // The implicit law's certificate is the implemented loop's.
    let l = &v["loop_certificate"];
    assert!(l["worst_radius"].as_f64().unwrap() < 1.0, "{l}");
    assert!(l["worst_radius_2t"].as_f64().unwrap() < 1.0, "{l}");
    assert_eq!(l["failures"].as_array().unwrap().len(), 0, "{l}");
    assert_eq!(l["margin_map"].as_array().unwrap().len(), 7, "{l}");
    assert!(v["certificate"]["poses"][0]["sampled_radius"].is_null());
    // The same set with the explicit law: the explicit sampled check runs as well.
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
        "--law",
        "explicit",
    ]);
    let stdout = text(&out.stdout);
    assert!(stdout.contains("explicit law, 1000 Hz"), "{stdout}");
    assert!(stdout.contains("margin map"), "{stdout}");
    assert!(stdout.contains("rho(T)"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn gains_check_reports_the_implemented_loop_and_refuses_a_diverging_set() {
    let dir = scratch("check");
    let task = one_pose_task(&dir, "");
    let check = |gains: &str, law: &str| {
        trocarctl(&[
            "gains",
            "check",
            gains,
            "--mechanism",
            "prismatic_extension",
            "--task",
            task.to_str().unwrap(),
            "--control-rate",
            "1000",
            "--law",
            law,
        ])
    };
    // The paper's Table 1 at 1 kHz: certified with the implicit law, refused with the
    // explicit one (radius > 1), the pose and the radius named.
    let out = check("config/gains/paper_pe_w20.toml", "implicit");
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", text(&out.stderr));
    for what in [
        "implemented loop: implicit law, 1000 Hz",
        "L2 discrete",
        "inertia model grid",
        "margin map",
        "2 samples",
        "implemented loop: certified",
    ] {
        assert!(stdout.contains(what), "missing '{what}':\n{stdout}");
    }
    let out = check("config/gains/paper_pe_w20.toml", "explicit");
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("failed certification"), "{err}");
    assert!(err.contains("unstable at tip0 at 1000 Hz: radius"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `--velocity-filter HZ` puts the daemon's velocity low-pass into the certified loop: the
/// JSON report carries it, a cut-off too low for the gains is refused, and a bad cut-off
/// or one without a rate is refused, naming the flag.
#[test]
fn gains_check_models_the_velocity_filter() {
    let dir = scratch("filter");
    let task = one_pose_task(&dir, "");
    let check = |extra: &[&str]| {
        let mut args = vec![
            "gains",
            "check",
            "config/gains/paper_pe_w20.toml",
            "--mechanism",
            "prismatic_extension",
            "--task",
            task.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        trocarctl(&args)
    };
    let report = |extra: &[&str]| {
        let out = check(extra);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["loop_certificate"].clone()
    };
    let plain = report(&["--control-rate", "1000"]);
    let filtered = report(&["--control-rate", "1000", "--velocity-filter", "30"]);
    assert_eq!(plain["spec"]["velocity_filter_hz"].as_f64(), Some(0.0));
    assert_eq!(filtered["spec"]["velocity_filter_hz"].as_f64(), Some(30.0));
    let desc = filtered["description"].as_str().unwrap();
    assert!(desc.contains("velocity low-pass 30 Hz"), "{desc}");
    let (a, b) = (
        plain["worst_radius"].as_f64().unwrap(),
        filtered["worst_radius"].as_f64().unwrap(),
    );
    assert!(a < 1.0 && b < 1.0, "{a} {b}");
    // A low-pass too slow for the set's damping (10 Hz: 16 ms of lag) is refused, the pose
    // and the radius named; without it the same set is certified.
    let out = check(&["--control-rate", "1000", "--velocity-filter", "10"]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("failed certification"), "{err}");
    assert!(err.contains("at 1000 Hz: radius 1.0"), "{err}");
    let out = check(&["--control-rate", "1000", "--velocity-filter", "-5"]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("--velocity-filter -5"), "{err}");
    let out = check(&["--velocity-filter", "30"]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("--control-rate"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn objectives_and_a_sweep_from_the_command_line() {
    let dir = scratch("sweep");
    let task = one_pose_task(&dir, "");
    let task_s = task.to_str().unwrap();
    // Closest to the paper's Table 1.
    let out_file = dir.join("closest.toml");
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--objective",
        "closest",
        "--target",
        "paper_pe_w20",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", text(&out.stderr));
    assert!(
        stdout.contains("objective: closest to paper_pe_w20"),
        "{stdout}"
    );
    let file = std::fs::read_to_string(&out_file).unwrap();
    assert!(file.contains("# Solver: structured"), "{file}");
    assert!(file.contains("clarabel 0.11.1"), "{file}");
    // Missing target, missing budget: named.
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--objective",
        "closest",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert!(
        text(&out.stderr).contains("--target"),
        "{}",
        text(&out.stderr)
    );
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--objective",
        "stiffest",
        "--spring-bound",
        "nope=1,2",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    let err = text(&out.stderr);
    assert!(
        err.contains("no spring 'nope'") && err.contains("tip_x"),
        "{err}"
    );
    // A sweep over W1 at 1 kHz: one file per weight, table, CSV, plot.
    let sweep = dir.join("sweep");
    let out = trocarctl(&[
        "synthesize",
        "--mechanism",
        "prismatic_extension",
        "--task",
        task_s,
        "--w1",
        "10,40",
        "--control-rate",
        "1000",
        "--out",
        sweep.to_str().unwrap(),
    ]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", text(&out.stderr));
    for f in [
        "prismatic_extension_w1_10.toml",
        "prismatic_extension_w1_40.toml",
        "sweep.md",
        "sweep.csv",
        "sweep.png",
    ] {
        assert!(sweep.join(f).is_file(), "{f} missing:\n{stdout}");
    }
    let csv = std::fs::read_to_string(sweep.join("sweep.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "{csv}");
    // Heavier W1, stiffer tip springs (column k_tip_x).
    let col = rows[0].split(',').position(|h| h == "k_tip_x").unwrap();
    let k: Vec<f64> = rows[1..]
        .iter()
        .map(|r| r.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert!(k[1] > k[0], "{csv}");
    std::fs::remove_dir_all(&dir).ok();
}
