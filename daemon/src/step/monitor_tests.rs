//! Tests of [`super`] (monitor.rs).
#![allow(clippy::unwrap_used)]

use super::*;
use std::f64::consts::PI;

#[test]
fn overrides_apply_per_mechanism_and_bad_values_name_their_key() {
    let text = r#"
        joint_speed = 1.5
        [mechanism.relaxed_rcm]
        rcm_distance_m = 0.04
        [mechanism.cartesian_impedance]
        rcm_distance_m = inf
    "#;
    let s: MonitorSection = toml::from_str(text).unwrap();
    s.validate().unwrap();
    assert_eq!(s.bounds_for("relaxed_rcm").rcm_distance_m, 0.04);
    assert_eq!(s.bounds_for("relaxed_rcm").joint_speed, 1.5);
    assert!(
        s.bounds_for("cartesian_impedance")
            .rcm_distance_m
            .is_infinite()
    );
    assert_eq!(s.bounds_for("prismatic_extension").rcm_distance_m, 0.025);
    let bad: MonitorSection = toml::from_str("[mechanism.pe]\nstored_energy_j = -1.0\n").unwrap();
    let e = bad.validate().unwrap_err();
    assert_eq!(e.key, "mechanism.pe.stored_energy_j", "{e}");
    let bad: MonitorSection = toml::from_str("safety_fraction = 1.5\n").unwrap();
    assert_eq!(bad.validate().unwrap_err().key, "safety_fraction");
    assert!(toml::from_str::<MonitorSection>("joint_sped = 1.0\n").is_err());
}

#[test]
fn paid_window_is_the_sum_of_the_last_positive_defects() {
    // Brute force: the sum of the positive defects of the last `m` ticks, recomputed
    // from the whole history, for window lengths below, at and above the history and
    // across the ring's wrap-around.
    let mut w = Window::new();
    let mut history = Vec::new();
    for k in 0..3000usize {
        let d = 1e-4 * (k as f64 * 0.37).sin() + 2e-5 * (k as f64 * 1.3).cos();
        let d = if k == 1500 { f64::NAN } else { d };
        history.push(if d.is_finite() { d.max(0.0) } else { 0.0 });
        let m = [1usize, 10, 20, 1024][k % 4];
        let got = w.push(d, m).0;
        let want: f64 = history.iter().rev().take(m).sum();
        assert!(
            (got - want).abs() < 1e-15,
            "tick {k}, window {m}: {got} vs {want}"
        );
    }
    w.clear();
    assert_eq!(w.push(3e-3, 10), (3e-3, 1), "a cleared window starts empty");
    assert_eq!(w.push(-1.0, 10), (3e-3, 2), "energy returned is not paid");
}

#[test]
fn paid_energy_keys_are_checked_and_overridable() {
    let s: MonitorSection =
        toml::from_str("[mechanism.relaxed_rcm]\npaid_energy_j = 0.01\npaid_window_s = 0.02\n")
            .unwrap();
    s.validate().unwrap();
    let b = s.bounds_for("relaxed_rcm");
    assert_eq!((b.paid_energy_j, b.paid_window_s), (0.01, 0.02));
    let d = s.bounds_for("virtual_instrument");
    assert_eq!((d.paid_energy_j, d.paid_window_s), (f64::INFINITY, 0.01));
    for (text, key) in [
        ("paid_energy_j = 0.0\n", "paid_energy_j"),
        ("paid_energy_j = nan\n", "paid_energy_j"),
        ("paid_window_s = 0.5\n", "paid_window_s"),
        (
            "[mechanism.pe]\npaid_window_s = -0.01\n",
            "mechanism.pe.paid_window_s",
        ),
    ] {
        let bad: MonitorSection = toml::from_str(text).unwrap();
        assert_eq!(bad.validate().unwrap_err().key, key, "{text}");
    }
    let off: MonitorSection = toml::from_str("paid_energy_j = inf\n").unwrap();
    off.validate().unwrap();
}

/// A monitor watching a mechanism without virtual joints nor RCM, default bounds but
/// `section`'s acceleration keys.
fn accel_monitor(section: MonitorSection) -> (Monitor, Model) {
    let model = Model::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/panda_instrument.urdf"
    ))
    .unwrap();
    let mut m = Monitor::new(section);
    let watch = Watch {
        n_ext: 0,
        ext_linear: [true; MAX_EXTENSION],
        ext_lower: [f64::NEG_INFINITY; MAX_EXTENSION],
        ext_upper: [f64::INFINITY; MAX_EXTENSION],
        rcm: None,
    };
    m.select(1, "prismatic_extension", &watch);
    (m, model)
}

fn observed<'a>(q: &'a [f64], qd: &'a [f64], dt: f64, check: bool) -> Observed<'a> {
    Observed {
        q,
        qd,
        ext_q: &[],
        ext_qd: &[],
        stored: 0.0,
        limited: false,
        defect: 0.0,
        dt,
        check_acceleration: check,
    }
}

#[test]
fn joint_acceleration_is_the_windowed_rms_of_the_largest_joint_and_breaches_by_name() {
    // Brute force: the RMS over the last 5 ticks of max_i |Δv̄_i| / T, v̄ the velocity
    // smoothed as (q̇_k + 2 q̇_(k-1) + q̇_(k-2)) / 4, recomputed from the whole velocity
    // history, against the monitor's breach value, for a 160 Hz oscillation
    // of joint 3 growing 20x per 100 ms beside a slow motion of joint 1. The first breach
    // must come at the first tick whose brute-force RMS exceeds 8 rad/s².
    let section = MonitorSection::default();
    assert_eq!(section.bounds.joint_acceleration, 8.0);
    assert_eq!(section.bounds.acceleration_window_s, 0.005);
    let (mut m, model) = accel_monitor(section);
    let mut data = Data::new(&model);
    let t = 1e-3;
    let q = [0.0; 7];
    let mut history: Vec<[f64; 7]> = Vec::new();
    let mut expected = None;
    let mut got = None;
    for k in 0..400usize {
        let time = k as f64 * t;
        let mut qd = [0.0; 7];
        qd[0] = 0.3 * (2.0 * time).sin();
        qd[2] = 1e-4 * (20f64.ln() / 0.1 * time).exp() * (2.0 * PI * 160.0 * time).sin();
        history.push(qd);
        let b = m.check(&observed(&q, &qd, t, true), &model, &mut data);
        if history.len() >= 4 {
            let smooth = |k: usize, i: usize| {
                (history[k][i] + 2.0 * history[k - 1][i] + history[k - 2][i]) / 4.0
            };
            let acc: Vec<f64> = (3..history.len())
                .map(|k| {
                    (0..7).fold(0.0f64, |a, i| {
                        a.max((smooth(k, i) - smooth(k - 1, i)).abs() / t)
                    })
                })
                .collect();
            let last: Vec<f64> = acc.iter().rev().take(5).copied().collect();
            let rms = (last.iter().map(|a| a * a).sum::<f64>() / last.len() as f64).sqrt();
            if expected.is_none() && rms > 8.0 {
                expected = Some((k, rms));
            }
        }
        if let Some(b) = b {
            got = Some((k, b));
            break;
        }
    }
    let (ke, rms) = expected.expect("the oscillation never reached the bound");
    let (kg, b) = got.expect("no breach");
    assert_eq!(kg, ke, "breach tick");
    assert_eq!(b.bound, MonitorBound::JointAcceleration);
    assert_eq!(b.index, 2, "the oscillating joint");
    assert!((b.value - rms).abs() < 1e-9 * rms, "{} vs {rms}", b.value);
    assert_eq!(b.limit, 8.0);
}

#[test]
fn joint_acceleration_skips_blends_with_the_hold_and_restarts_after_them() {
    // A velocity step of 1 rad/s in one tick (1000 rad/s² raw, 250 rad/s² through the
    // three-sample smoothing on its first tick) during a blend with the hold is not judged,
    // nor is the step from the blend's last velocity to the first one after it (judging
    // starts after three checked ticks); the same step in steady running is.
    let (mut m, model) = accel_monitor(MonitorSection::default());
    let mut data = Data::new(&model);
    let q = [0.0; 7];
    let (slow, fast) = ([0.0; 7], [1.0; 7]);
    assert!(
        m.check(&observed(&q, &slow, 1e-3, false), &model, &mut data)
            .is_none()
    );
    assert!(
        m.check(&observed(&q, &fast, 1e-3, false), &model, &mut data)
            .is_none()
    );
    for _ in 0..4 {
        assert!(
            m.check(&observed(&q, &slow, 1e-3, true), &model, &mut data)
                .is_none()
        );
    }
    let b = m
        .check(&observed(&q, &fast, 1e-3, true), &model, &mut data)
        .expect("a step in running is judged");
    assert_eq!(b.bound, MonitorBound::JointAcceleration);
    // RMS over the two ticks judged since the blend: sqrt((0 + 250²) / 2).
    assert!((b.value - 250.0 / 2f64.sqrt()).abs() < 1e-6, "{}", b.value);
}

#[test]
fn a_differenced_encoder_alone_does_not_trip_the_acceleration_bound() {
    // Slow motions of every joint (below 0.4 rad/s, 1.2 rad/s²) measured as a 1e-5 rad
    // encoder differenced at 1 kHz (the `franka` preset's sensors): the raw difference's
    // windowed RMS exceeds 8 rad/s² (brute force, below), the monitor's smoothed one stays
    // under it for 3 s.
    let (mut m, model) = accel_monitor(MonitorSection::default());
    let mut data = Data::new(&model);
    let (t, res) = (1e-3, 1e-5);
    let quantised = |k: usize| -> [f64; 7] {
        let time = k as f64 * t;
        let mut q = [0.0; 7];
        for (i, x) in q.iter_mut().enumerate() {
            let w = 1.0 + 0.37 * i as f64;
            let exact = 0.3 / w * (w * time + 0.5 * i as f64).sin();
            *x = (exact / res).round() * res;
        }
        q
    };
    let (mut raw, mut raw_rms_max, mut largest) = (Vec::new(), 0.0f64, 0.0f64);
    let mut prev_qd: Option<[f64; 7]> = None;
    for k in 1..3000usize {
        let (a, b) = (quantised(k - 1), quantised(k));
        let mut qd = [0.0; 7];
        for i in 0..7 {
            qd[i] = (b[i] - a[i]) / t;
        }
        if let Some(p) = prev_qd {
            raw.push((0..7).fold(0.0f64, |x, i| x.max((qd[i] - p[i]).abs() / t)));
            let last: Vec<f64> = raw.iter().rev().take(5).copied().collect();
            let rms = (last.iter().map(|a| a * a).sum::<f64>() / last.len() as f64).sqrt();
            raw_rms_max = raw_rms_max.max(rms);
        }
        prev_qd = Some(qd);
        let b = m.check(&observed(&b, &qd, t, true), &model, &mut data);
        assert!(b.is_none(), "tick {k}: {b:?}");
        if k > 10 {
            largest = largest.max(m.last_acceleration());
        }
    }
    assert!(raw_rms_max > 8.0, "raw difference: {raw_rms_max}");
    assert!(largest > 0.5 && largest < 8.0, "smoothed: {largest}");
    println!(
        "differenced 10 µrad encoder: windowed RMS raw {raw_rms_max:.2}, smoothed {largest:.2} rad/s²"
    );
}

#[test]
fn joint_acceleration_is_off_by_default_for_the_joint_hold_only() {
    let s = MonitorSection::default();
    assert!(s.bounds_for(JOINT_HOLD).joint_acceleration.is_infinite());
    assert_eq!(s.bounds_for("virtual_instrument").joint_acceleration, 8.0);
    // Another mechanism's table keeps the built-in entry; the hold's own table replaces it.
    let other: MonitorSection = toml::from_str("[mechanism.pe]\njoint_speed = 1.0\n").unwrap();
    assert!(
        other
            .bounds_for(JOINT_HOLD)
            .joint_acceleration
            .is_infinite()
    );
    assert_eq!(other.bounds_for("pe").joint_acceleration, 8.0);
    let own: MonitorSection =
        toml::from_str("[mechanism.joint_hold]\njoint_speed = 1.0\n").unwrap();
    assert_eq!(own.bounds_for(JOINT_HOLD).joint_acceleration, 8.0);
    assert_eq!(own.bounds_for(JOINT_HOLD).joint_speed, 1.0);
}

#[test]
fn joint_acceleration_keys_are_checked_and_overridable() {
    let s: MonitorSection = toml::from_str(
        "joint_acceleration = 12.0\n[mechanism.pe]\njoint_acceleration = inf\nacceleration_window_s = 0.02\n",
    )
    .unwrap();
    s.validate().unwrap();
    assert_eq!(s.bounds_for("vi").joint_acceleration, 12.0);
    let pe = s.bounds_for("pe");
    assert!(pe.joint_acceleration.is_infinite());
    assert_eq!(pe.acceleration_window_s, 0.02);
    for (text, key) in [
        ("joint_acceleration = -1.0\n", "joint_acceleration"),
        ("joint_acceleration = nan\n", "joint_acceleration"),
        ("acceleration_window_s = 0.0\n", "acceleration_window_s"),
        (
            "[mechanism.vi]\nacceleration_window_s = 0.2\n",
            "mechanism.vi.acceleration_window_s",
        ),
    ] {
        let bad: MonitorSection = toml::from_str(text).unwrap();
        assert_eq!(bad.validate().unwrap_err().key, key, "{text}");
    }
}
