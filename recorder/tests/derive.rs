//! Derived RCM distance against an independent minimisation over the shaft line.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use nalgebra::Vector3;
use trocar_dynamics::{Data, Model, forward_kinematics};
use trocar_protocol::Telemetry;
use trocar_recorder::derive::Deriver;

fn urdf() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/panda_instrument.urdf")
}

/// `min_s |a + s (b − a) − p|` by a coarse scan and ternary search (no closed form).
fn line_distance_by_search(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let f = |s: f64| (a + (b - a) * s - p).norm();
    let mut best = (f64::INFINITY, 0.0);
    for i in -2000..=2000 {
        let s = i as f64 * 0.01;
        if f(s) < best.0 {
            best = (f(s), s);
        }
    }
    let (mut lo, mut hi) = (best.1 - 0.01, best.1 + 0.01);
    for _ in 0..200 {
        let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
        if f(m1) < f(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    f(0.5 * (lo + hi))
}

#[test]
fn rcm_distance_matches_a_search_along_the_shaft_at_several_poses() {
    let model = Model::from_urdf_file(urdf()).unwrap();
    let mut data = Data::new(&model);
    let mut d = Deriver::new(Some(&urdf()), Some("prismatic_extension")).unwrap();
    assert_eq!(d.joint_names().len(), model.nv());
    let rcm = Vector3::new(0.4, 0.0, 0.35); // parameters.rcm of the preset
    let tip = model.frame_id("instrument_tip").unwrap();
    let base = model.frame_id("instrument_base").unwrap();
    for (i, q) in [
        [0.0, 0.52, 0.0, -2.09, 0.0, 2.6, 0.0],
        [0.3, 0.2, -0.4, -1.5, 0.7, 1.9, 0.5],
        [-0.8, 0.9, 0.6, -2.4, -0.5, 2.9, -1.2],
    ]
    .iter()
    .enumerate()
    {
        forward_kinematics(&model, &mut data, q);
        let a = data.frame_placement(base).translation.vector;
        let b = data.frame_placement(tip).translation.vector;
        let expected = line_distance_by_search(&rcm, &a, &b);
        let mut t = Telemetry::zeroed();
        t.set_joints(q, &[0.0; 7], &[0.0; 7], &[0.0; 7]).unwrap();
        let got = d.derive(&t).rcm_distance_m.unwrap();
        assert!(
            (got - expected).abs() < 1e-9,
            "pose {i}: {got} vs {expected}"
        );
    }
    // Wrong joint count: not derivable rather than wrong.
    let mut t = Telemetry::zeroed();
    t.set_joints(&[0.0; 3], &[0.0; 3], &[0.0; 3], &[0.0; 3])
        .unwrap();
    assert_eq!(d.derive(&t).rcm_distance_m, None);
}

#[test]
fn unknown_mechanisms_and_models_are_reported_by_name() {
    let e = Deriver::new(None, Some("no_such_mechanism"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no_such_mechanism"), "{e}");
    let e = Deriver::new(Some(Path::new("/nonexistent.urdf")), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent.urdf"), "{e}");
}
