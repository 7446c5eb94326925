//! `trocarctl model`: outputs against the library, and error exits.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Output};

use nalgebra::Matrix6xX;
use serde_json::Value;
use trocar_dynamics::{Data, Model};

const PANDA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);
const Q: [f64; 7] = [0.31, -0.72, 0.45, -2.1, 0.27, 1.63, -0.58];
const QD: [f64; 7] = [0.4, -0.3, 0.8, 0.1, -0.6, 0.9, 0.2];
const QDD: [f64; 7] = [1.1, -0.4, 0.3, 2.2, -1.5, 0.7, 0.9];

fn trocarctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trocarctl"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn csv(x: &[f64]) -> String {
    x.iter()
        .map(|v| format!("{v}"))
        .collect::<Vec<_>>()
        .join(",")
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn rows_of(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vec_of).collect()
}

fn assert_close(a: &[f64], b: &[f64]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-15 * y.abs().max(1.0), "{x} vs {y}");
    }
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let out = trocarctl(args);
    assert!(!out.status.success(), "expected failure for {args:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "stderr of {args:?} lacks '{n}':\n{err}");
    }
}

#[test]
fn dynamics_json_matches_library() {
    let (q, qd, qdd) = (csv(&Q), csv(&QD), csv(&QDD));
    let out = trocarctl(&[
        "model",
        "dynamics",
        "--urdf",
        PANDA,
        "--q",
        &q,
        "--qd",
        &qd,
        "--qdd",
        &qdd,
        "--frame",
        "instrument_tip",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        stdout.trim().lines().count(),
        1,
        "one JSON object on one line"
    );
    let json: Value = serde_json::from_str(&stdout).unwrap();

    let model = Model::from_urdf_file(PANDA).unwrap();
    let mut data = Data::new(&model);
    let names: Vec<String> = json["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, model.joint_names());
    let m = trocar_dynamics::crba(&model, &mut data, &Q).clone();
    let rows = rows_of(&json["mass_matrix"]);
    assert_eq!(rows.len(), 7);
    for (i, row) in rows.iter().enumerate() {
        assert_close(row, m.row(i).iter().copied().collect::<Vec<_>>().as_slice());
    }
    assert_close(
        &vec_of(&json["gravity"]),
        trocar_dynamics::gravity_torques(&model, &mut data, &Q).as_slice(),
    );
    assert_close(
        &vec_of(&json["coriolis"]),
        trocar_dynamics::coriolis_vector(&model, &mut data, &Q, &QD).as_slice(),
    );
    assert_close(
        &vec_of(&json["tau"]),
        trocar_dynamics::rnea(&model, &mut data, &Q, &QD, &QDD).as_slice(),
    );

    let f = model.frame_id("instrument_tip").unwrap();
    trocar_dynamics::forward_kinematics(&model, &mut data, &Q);
    let pose = data.frame_placement(f);
    let p = pose.translation.vector;
    assert_close(&vec_of(&json["frame"]["position"]), &[p.x, p.y, p.z]);
    let r = pose.rotation.to_rotation_matrix().into_inner();
    for (i, row) in rows_of(&json["frame"]["rotation"]).iter().enumerate() {
        assert_close(row, &[r[(i, 0)], r[(i, 1)], r[(i, 2)]]);
    }
    let mut jac = Matrix6xX::zeros(7);
    trocar_dynamics::frame_jacobian(&model, &data, f, &mut jac);
    let jrows = rows_of(&json["frame"]["jacobian"]);
    assert_eq!(jrows.len(), 6);
    for (i, row) in jrows.iter().enumerate() {
        assert_close(
            row,
            jac.row(i).iter().copied().collect::<Vec<_>>().as_slice(),
        );
    }
}

#[test]
fn dynamics_without_qd_and_qdd() {
    let out = trocarctl(&[
        "model",
        "dynamics",
        "--urdf",
        PANDA,
        "--q",
        &csv(&Q),
        "--json",
    ]);
    assert!(out.status.success());
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(vec_of(&json["coriolis"]).iter().all(|&c| c == 0.0));
    assert!(json.get("tau").is_none() && json.get("frame").is_none());
    // Negative first value is accepted as a value, not a flag.
    let out = trocarctl(&[
        "model",
        "dynamics",
        "--urdf",
        PANDA,
        "--q",
        "-0.5,0,0,-1,0,1,0",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn info_json_lists_joints_links_frames() {
    let out = trocarctl(&["model", "info", "--urdf", PANDA, "--json"]);
    assert!(out.status.success());
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let model = Model::from_urdf_file(PANDA).unwrap();
    assert_eq!(json["nq"], 7);
    assert_eq!(json["nv"], 7);
    assert_eq!(json["name"], "panda_instrument");
    assert_eq!(json["total_mass"].as_f64().unwrap(), model.total_mass());
    let j4 = &json["joints"][3];
    assert_eq!(j4["name"], "panda_joint4");
    assert_eq!(j4["type"], "revolute");
    assert_eq!(vec_of(&j4["axis"]), vec![0.0, 0.0, 1.0]);
    assert_eq!(
        (j4["lower"].as_f64(), j4["upper"].as_f64()),
        (Some(-3.0718), Some(-0.0698))
    );
    assert_eq!(
        (
            j4["effort"].as_f64(),
            j4["velocity"].as_f64(),
            j4["damping"].as_f64()
        ),
        (Some(87.0), Some(2.175), Some(0.003))
    );
    let links = json["links"].as_array().unwrap();
    let instrument = links.iter().find(|l| l["name"] == "instrument").unwrap();
    assert_eq!(
        (instrument["mass"].as_f64(), instrument["body"].as_u64()),
        (Some(0.3), Some(7))
    );
    assert_eq!(links.len(), 12);
    let frames: Vec<&str> = json["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(frames, model.frame_names());
}

#[test]
fn info_table_is_human_readable() {
    let out = trocarctl(&["model", "info", "--urdf", PANDA]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("nq = 7, nv = 7"));
    assert!(
        text.lines()
            .any(|l| l.contains("panda_joint4") && l.contains("revolute") && l.contains("-3.0718"))
    );
    assert!(
        text.lines()
            .any(|l| l.contains("instrument ") && l.contains("0.3"))
    );
    assert!(text.contains("instrument_tip"));
}

#[test]
fn bad_input_fails_with_a_clear_message() {
    let q = csv(&Q);
    fails_with(
        &[
            "model", "dynamics", "--urdf", PANDA, "--q", "0.1,0.2", "--json",
        ],
        &["--q", "'0.1,0.2'", "2 values", "7 joints"],
    );
    fails_with(
        &[
            "model", "dynamics", "--urdf", PANDA, "--q", &q, "--qd", "1,2,3", "--json",
        ],
        &["--qd", "3 values"],
    );
    fails_with(
        &[
            "model",
            "dynamics",
            "--urdf",
            PANDA,
            "--q",
            "0,0,x,0,0,0,0",
            "--json",
        ],
        &["--q", "element 3 'x'", "not a finite number"],
    );
    fails_with(
        &[
            "model",
            "dynamics",
            "--urdf",
            PANDA,
            "--q",
            &q,
            "--qdd",
            "0,0,0,0,0,0,nan",
        ],
        &["--qdd", "'nan'"],
    );
    fails_with(
        &[
            "model", "dynamics", "--urdf", PANDA, "--q", &q, "--frame", "nope", "--json",
        ],
        &[
            "--frame 'nope'",
            "available",
            "instrument_tip",
            "panda_link0",
        ],
    );
    fails_with(
        &["model", "info", "--urdf", "/nonexistent/robot.urdf"],
        &["--urdf", "/nonexistent/robot.urdf", "cannot read"],
    );
}
