//! Disturbance scripts: parsing, validation, windows and profiles.
#![allow(clippy::unwrap_used)]

use trocar_dynamics::Model;
use trocar_sim_plant::disturbance::{DisturbanceError, Disturbances, Profile};

const URDF: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);

fn model() -> Model {
    Model::from_urdf_file(URDF).unwrap()
}

const SCRIPT: &str = r#"
[[disturbance]]
frame = "instrument_tip"
start = 0.1
duration = 0.2
force = [0.0, 0.0, -5.0]

[[disturbance]]
frame = "instrument_base"
start = 0.2
duration = 0.4
torque = [0.0, 1.0, 0.0]
profile = "half_sine"
"#;

#[test]
fn windows_and_profiles() {
    let m = model();
    let specs = Disturbances::parse_specs(SCRIPT, "<test>").unwrap();
    assert_eq!(specs.len(), 2);
    assert_eq!(specs[1].profile, Profile::HalfSine);
    let mut d = Disturbances::new(&m, &specs).unwrap();
    assert!(d.at(0.05).is_empty());
    let w = d.at(0.15).to_vec();
    assert_eq!(w.len(), 1);
    assert_eq!(w[0].frame, m.frame_id("instrument_tip").unwrap());
    assert_eq!(w[0].force.z, -5.0);
    // Both overlap at 0.25; the half sine is at sin(pi * 0.05 / 0.4).
    let w = d.at(0.25).to_vec();
    assert_eq!(w.len(), 2);
    let expect = (std::f64::consts::PI * 0.05 / 0.4).sin();
    assert!((w[1].torque.y - expect).abs() < 1e-12);
    // Peak of the half sine at the middle of its window; the window is half-open.
    assert!((d.at(0.4)[0].torque.y - 1.0).abs() < 1e-12);
    assert!(d.at(0.6 + 1e-9).is_empty());
}

#[test]
fn midpoint_sampling_delivers_the_scripted_impulse() {
    let m = model();
    let specs = Disturbances::parse_specs(SCRIPT, "<test>").unwrap();
    let mut d = Disturbances::new(&m, &specs[..1]).unwrap();
    let dt = 1e-3;
    let impulse: f64 = (0..1000)
        .map(|k| {
            d.at((k as f64 + 0.5) * dt)
                .iter()
                .map(|w| w.force.z * dt)
                .sum::<f64>()
        })
        .sum();
    assert!(
        (impulse - (-5.0 * 0.2)).abs() < 1e-9,
        "impulse {impulse} N·s"
    );
}

#[test]
fn errors_name_the_entry_and_field() {
    let m = model();
    let bad_frame = SCRIPT.replace("instrument_base", "no_such_link");
    let specs = Disturbances::parse_specs(&bad_frame, "<test>").unwrap();
    assert_eq!(
        Disturbances::new(&m, &specs).unwrap_err(),
        DisturbanceError::UnknownFrame {
            index: 1,
            frame: "no_such_link".into()
        }
    );
    let bad_duration = SCRIPT.replace("duration = 0.2", "duration = -1.0");
    let specs = Disturbances::parse_specs(&bad_duration, "<test>").unwrap();
    let e = Disturbances::new(&m, &specs).unwrap_err().to_string();
    assert!(e.contains("disturbance 0") && e.contains("duration"), "{e}");
    let typo = SCRIPT.replace("force =", "forse =");
    let e = Disturbances::parse_specs(&typo, "script.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("script.toml") && e.contains("forse"), "{e}");
}
