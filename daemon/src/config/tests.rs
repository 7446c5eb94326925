//! The configuration's parsing, defaults and the errors that name the key.
#![allow(clippy::unwrap_used)]

use super::*;

fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
    DaemonConfig::from_toml_str(text, Path::new("t.toml"), Path::new("/etc/trocar"))
}

#[test]
fn minimal_config_takes_defaults_and_resolves_paths() {
    let c = parse("model = \"robot.urdf\"").unwrap();
    assert_eq!(c.urdf(), Path::new("/etc/trocar/robot.urdf"));
    assert!(c.model.is_empty());
    assert_eq!(c.rate_hz, 1000.0);
    assert_eq!(c.limits.ramp_s, 0.2);
    assert_eq!(c.limits.rate_limit, 1000.0);
    assert_eq!(c.reference.trajectory(), ReferenceConfig::Eight);
    assert_eq!(c.timing.wait, WaitStrategy::Event);
    assert_eq!(c.period_ns(), 1_000_000);
    assert_eq!(c.controller.mechanism, None);
}

#[test]
fn a_mechanism_file_alone_is_not_taken_for_two_mechanisms() {
    let c = parse("model = \"r.urdf\"\n[controller]\nmechanism_file = \"m.toml\"\n").unwrap();
    c.validate().unwrap();
    assert_eq!(c.controller.mechanism, None);
    assert_eq!(
        c.controller.mechanism_file.as_deref(),
        Some(Path::new("/etc/trocar/m.toml"))
    );
}

#[test]
fn reference_kinds_parse() {
    let c = parse(
        "model = \"r\"\n[reference]\nkind = \"point\"\nposition = [0.45, 0.0, 0.15]\ntransition_s = 2.0",
    )
    .unwrap();
    assert_eq!(
        c.reference.trajectory(),
        ReferenceConfig::Point([0.45, 0.0, 0.15])
    );
    assert_eq!(c.reference.transition_s, 2.0);
    let c = parse("model = \"r\"\n[reference]\nkind = \"hold\"").unwrap();
    assert_eq!(c.reference.trajectory(), ReferenceConfig::Hold);
    assert!(parse("model = \"r\"\n[reference]\nkind = \"point\"").is_err());
}

#[test]
fn errors_name_the_key() {
    let cases = [
        ("rate_hz = -5.0", "rate_hz"),
        ("prefix = \"a b\"", "prefix"),
        ("[limits]\nramp_s = 0.0", "limits.ramp_s"),
        ("[limits]\nk_max_linear = nan", "limits.k_max_linear"),
        (
            "[limits]\nmax_spectral_radius = 1.5",
            "limits.max_spectral_radius",
        ),
        ("[hold]\ndamping = [1.0, -2.0]", "hold.damping"),
        (
            "[hold]\ngravity_compensation = false",
            "hold.gravity_compensation",
        ),
        (
            "[limits]\nsampled_stability_check = false",
            "limits.sampled_stability_check",
        ),
        (
            "[controller]\ninertia_scale = -0.8",
            "controller.inertia_scale",
        ),
        (
            "[controller]\ndisturbance_observer_s = -0.01",
            "controller.disturbance_observer_s",
        ),
        ("[timing]\nrecover_after = 0", "timing.recover_after"),
        (
            "[timing]\nwait = \"predictive\"\npredictive_margin_us = 5000.0",
            "timing.predictive_margin_us",
        ),
        ("[rt]\nfifo_priority = 0", "rt.fifo_priority"),
        (
            "[controller]\nmechanism = \"a\"\nmechanism_file = \"b.toml\"",
            "controller.mechanism",
        ),
        (
            "[controller]\ngains = \"a\"\ngains_file = \"b\"",
            "controller.gains",
        ),
        (
            "[reference]\nkind = \"point\"\nposition = [0.0, inf, 0.0]",
            "reference.position",
        ),
        (
            "[reference]\nkind = \"point\"\nposition = [5.0, 5.0, 5.0]",
            "reference.position",
        ),
        (
            "[reference]\nregion_min = [0.5, 0.0, 0.0]\nregion_max = [0.4, 1.0, 1.0]",
            "reference.region_min",
        ),
        (
            "[reference]\nregion_min = [0.42, -0.05, 0.1]",
            "reference.region_min",
        ),
    ];
    for (extra, key) in cases {
        let e = parse(&format!("model = \"r\"\n{extra}")).unwrap_err();
        assert!(
            e.to_string().contains(&format!("`{key}`")),
            "{extra:?}: {e} does not name {key}"
        );
    }
}

#[test]
fn law_defaults_to_implicit_and_explicit_is_selectable() {
    let c = parse("model = \"r\"\nrate_hz = 1000.0").unwrap();
    let law = c.controller.law_at(c.rate_hz);
    assert_eq!(law.kind, LawKind::Implicit);
    assert_eq!(law.delay_samples, 1);
    assert_eq!(law.inertia_scale, 1.0);
    assert_eq!(
        law.disturbance_observer_s,
        trocar_mechanism::Law::implicit(1).disturbance_observer_s
    );
    assert!((law.nominal_period_s - 1e-3).abs() < 1e-15);
    let c = parse(
        "model = \"r\"\nrate_hz = 500.0\n[controller]\nlaw = \"explicit\"\ninertia_scale = 0.8",
    )
    .unwrap();
    let law = c.controller.law_at(c.rate_hz);
    assert_eq!(law.kind, LawKind::Explicit);
    assert_eq!(law.inertia_scale, 0.8);
    assert!((law.nominal_period_s - 2e-3).abs() < 1e-15);
    let e = parse("model = \"r\"\n[controller]\nlaw = \"euler\"").unwrap_err();
    assert!(e.to_string().contains("euler"), "{e}");
}

#[test]
fn gravity_off_needs_a_robot_that_compensates_it() {
    let c = parse("model = \"r\"").unwrap();
    assert!(c.sends_gravity());
    let c = parse(
        "model = \"r\"\n[hold]\ngravity_compensation = false\n[plant]\ncompensates_gravity = true",
    )
    .unwrap();
    assert!(!c.sends_gravity());
}

#[test]
fn unknown_keys_are_named_by_the_parser() {
    let e = parse("model = \"r\"\n[limits]\nramp = 0.1").unwrap_err();
    assert!(e.to_string().contains("ramp"), "{e}");
    let e = parse("modle = \"r\"").unwrap_err();
    assert!(e.to_string().contains("modle"), "{e}");
}

#[test]
fn spin_with_fifo_is_refused_with_the_reason() {
    let e = parse("model = \"r\"\n[timing]\nwait = \"spin\"\n[rt]\nfifo_priority = 80")
        .unwrap_err()
        .to_string();
    assert!(e.contains("timing.wait") && e.contains("throttling"), "{e}");
    // Spin alone, or FIFO with a sleeping strategy, is fine.
    parse("model = \"r\"\n[timing]\nwait = \"spin\"").unwrap();
    parse("model = \"r\"\n[timing]\nwait = \"predictive\"\n[rt]\nfifo_priority = 80").unwrap();
}

#[test]
fn hold_damping_expands_or_names_the_mismatch() {
    let c = parse("model = \"r\"\n[hold]\ndamping = [2.0]").unwrap();
    assert_eq!(c.hold_damping(3).unwrap(), vec![2.0; 3]);
    let c = parse("model = \"r\"\n[hold]\ndamping = [1.0, 2.0]").unwrap();
    assert!(
        c.hold_damping(7)
            .unwrap_err()
            .to_string()
            .contains("hold.damping")
    );
}

#[test]
fn model_section_beside_the_urdf() {
    let c = parse(
        "[model]\nurdf = \"robot.urdf\"\narmature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\n\
         [model.friction]\ncoulomb = 0.3\nsmoothing_velocity = 0.2\ncompensation = 0.5",
    )
    .unwrap();
    assert_eq!(c.urdf(), Path::new("/etc/trocar/robot.urdf"));
    let law = c.law();
    assert_eq!(law.friction_velocity, 0.2);
    assert_eq!(law.friction_compensation, 0.5);
    for (text, key) in [
        ("[model]\narmature = 0.1", "model.urdf"),
        ("[model]\nurdf = \"r\"\narmature = -0.1", "model.armature"),
        (
            "[model]\nurdf = \"r\"\n[model.friction]\nviscous = nan",
            "model.friction.viscous",
        ),
        (
            "[model]\nurdf = \"r\"\n[model.friction]\ncompensation = 0.5\n\
             [controller]\nlaw = \"explicit\"",
            "model.friction.compensation",
        ),
    ] {
        let e = parse(text).unwrap_err();
        assert!(e.to_string().contains(&format!("`{key}`")), "{text}: {e}");
    }
    let e = parse("[model]\nurdf = \"r\"\nrotor = 0.1").unwrap_err();
    assert!(e.to_string().contains("rotor"), "{e}");
    let e = parse("model = 3").unwrap_err();
    assert!(e.to_string().contains("URDF path"), "{e}");
}

#[test]
fn velocity_filter_defaults_off_is_configurable_and_checked() {
    let c = parse("model = \"r\"").unwrap();
    assert_eq!(c.controller.velocity_filter_hz, DEFAULT_VELOCITY_FILTER_HZ);
    assert_eq!(
        c.controller.law_at(c.rate_hz).velocity_filter_hz,
        DEFAULT_VELOCITY_FILTER_HZ
    );
    assert_eq!(DEFAULT_VELOCITY_FILTER_HZ, 0.0);
    let on = parse("model = \"r\"\n[controller]\nvelocity_filter_hz = 30.0").unwrap();
    assert_eq!(on.law().velocity_filter_hz, 30.0);
    for bad in ["-5.0", "nan", "inf"] {
        let e = parse(&format!(
            "model = \"r\"\n[controller]\nvelocity_filter_hz = {bad}"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("controller.velocity_filter_hz"), "{bad}: {e}");
    }
}
