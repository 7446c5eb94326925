//! Presets and gain files: every shipped file builds, embedded copies equal the files, gain
//! tables equal the paper's, and every validation error names the file and the entry.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;

use std::path::PathBuf;

use trocar_mechanism::{
    ComponentError, ConfigError, GainSet, GainsConfig, Mechanism, MechanismConfig, Problem,
};

/// An invalid text, the location its error must name, and a check of the problem.
type Case = (String, &'static str, fn(&Problem) -> bool);

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config")
}

#[test]
fn shipped_files_build_and_match_embedded_presets() {
    let robot = common::panda();
    for name in trocar_mechanism::preset_names() {
        let path = config_dir().join(format!("mechanisms/{name}.toml"));
        let from_file = MechanismConfig::from_file(&path).unwrap();
        assert_eq!(from_file, trocar_mechanism::preset(name).unwrap(), "{name}");
        let mech = Mechanism::from_file(&path, robot.clone()).unwrap();
        assert_eq!(mech.name(), name);
        let g = GainSet::default_for(&mech).unwrap();
        assert_eq!(g.k().len(), mech.n_springs());
    }
    let mut gain_files = 0;
    for entry in std::fs::read_dir(config_dir().join("gains")).unwrap() {
        let path = entry.unwrap().path();
        let cfg = GainsConfig::from_file(&path).unwrap();
        let mech = Mechanism::preset(&cfg.mechanism, robot.clone()).unwrap();
        GainSet::from_file(&mech, &path).unwrap();
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        assert_eq!(trocar_mechanism::gain_preset(&stem).unwrap(), cfg, "{stem}");
        gain_files += 1;
    }
    assert_eq!(gain_files, trocar_mechanism::gain_preset_names().count());
    for name in trocar_mechanism::preset_names() {
        assert!(
            config_dir()
                .join(format!("mechanisms/{name}.toml"))
                .exists()
        );
    }
    assert_eq!(
        std::fs::read_dir(config_dir().join("mechanisms"))
            .unwrap()
            .count(),
        trocar_mechanism::preset_names().count()
    );
}

#[test]
fn paper_tables_in_order() {
    let robot = common::panda();
    let pe = Mechanism::preset("prismatic_extension", robot.clone()).unwrap();
    assert_eq!(pe.n_springs(), 8);
    assert_eq!(pe.n_extended(), 8, "n_c = n_e for the synthesis");
    let g = GainSet::preset(&pe, "paper_pe_w20").unwrap();
    assert_eq!(
        g.k(),
        &[2500.0, 3180.0, 1940.0, 0.131, 0.148, 3470.0, 4230.0, 1930.0]
    );
    assert_eq!(
        g.c(),
        &[401.0, 572.0, 277.0, 0.56, 1.2, 810.0, 984.0, 359.0]
    );
    let vi = Mechanism::preset("virtual_instrument", robot.clone()).unwrap();
    assert_eq!(vi.n_springs(), 10);
    assert_eq!(vi.n_extended(), 10);
    let g = GainSet::preset(&vi, "paper_vi_w20").unwrap();
    assert_eq!(
        g.k(),
        &[
            1420.0, 1780.0, 1150.0, 0.152, 0.156, 428.0, 1470.0, 0.0515, 884.0, 2860.0
        ]
    );
    assert_eq!(
        g.c(),
        &[
            250.0, 349.0, 172.0, 0.782, 1.25, 45.9, 306.0, 0.0913, 89.8, 727.0
        ]
    );
    let g = GainSet::preset(&vi, "paper_vi_w100").unwrap();
    assert_eq!(
        g.k(),
        &[
            7720.0, 9930.0, 7230.0, 0.149, 0.157, 3000.0, 10500.0, 0.0513, 5060.0, 15200.0
        ]
    );
    assert_eq!(
        g.c(),
        &[
            557.0, 779.0, 432.0, 0.809, 1.41, 119.0, 817.0, 0.0871, 197.0, 1570.0
        ]
    );
    let rr = Mechanism::preset("relaxed_rcm", robot.clone()).unwrap();
    let g = GainSet::preset(&rr, "paper_relaxed_rcm").unwrap();
    assert_eq!(
        g.k(),
        &[2500.0, 3180.0, 1940.0, 0.131, 0.148, 3470.0, 4230.0, 1930.0]
    );
    assert!((g.c()[5] - 0.05 * 810.0).abs() < 1e-12 && (g.c()[6] - 0.05 * 984.0).abs() < 1e-12);
    assert_eq!(
        rr.spring(5),
        trocar_mechanism::Spring::Deadzone {
            rest: 0.0,
            width: 0.015
        }
    );
    assert_eq!(
        rr.spring(6),
        trocar_mechanism::Spring::Deadzone {
            rest: 0.0,
            width: 0.015
        }
    );
    assert_eq!(rr.spring(7), trocar_mechanism::Spring::Linear { rest: 0.0 });
    let names: Vec<&str> = (0..10).map(|i| vi.spring_name(i)).collect();
    assert_eq!(
        names,
        [
            "tip_x",
            "tip_y",
            "tip_z",
            "j2",
            "j4",
            "vtip_x",
            "vtip_y",
            "vcentre_z",
            "vbase_x",
            "vbase_y"
        ]
    );
}

/// BASE with a parameters table inserted after the top-level keys.
fn with_params(table: &str) -> String {
    BASE.replacen("name = \"m\"\n", &format!("name = \"m\"\n{table}"), 1)
}

fn mech_err(text: &str) -> ConfigError {
    Mechanism::from_toml_str(text, "user/mech.toml", common::panda()).unwrap_err()
}

const BASE: &str = r#"
name = "m"
[extension]
kind = "slider"
inertance = 0.1
[[spring_damper]]
name = "tip_x"
coordinate = { kind = "difference", from = "reference", to = "tip", component = "x" }
[[spring_damper]]
name = "rcm_x"
coordinate = { kind = "difference", from = "rcm", to = "slider_end", component = "x" }
"#;

#[test]
fn mechanism_errors_name_file_and_entry() {
    // sanity: the base text is valid
    Mechanism::from_toml_str(BASE, "user/mech.toml", common::panda()).unwrap();
    let cases: Vec<Case> = vec![
        (BASE.replace("to = \"tip\"", "to = \"tipp\""), "spring_damper 'tip_x'", |p| matches!(p, Problem::UnknownPoint(n) if n == "tipp")),
        (
            BASE.replace("component = \"x\" }\n[[spring_damper]]\nname = \"rcm_x\"", "frame = \"panda_link99\", component = \"x\" }\n[[spring_damper]]\nname = \"rcm_x\""),
            "spring_damper 'tip_x'",
            |p| matches!(p, Problem::UnknownExpressionFrame(n) if n == "panda_link99"),
        ),
        (
            BASE.replace("from = \"reference\"", "from = { frame = \"nope\", offset = [0, 0, 0] }"),
            "spring_damper 'tip_x'",
            |p| matches!(p, Problem::UnknownFrame { name, .. } if name == "nope"),
        ),
        (
            format!("{BASE}[[spring_damper]]\nname = \"j9\"\ncoordinate = {{ kind = \"joint\", joint = \"panda_joint9\", offset = 0.0 }}\n"),
            "spring_damper 'j9'",
            |p| matches!(p, Problem::UnknownJoint { name, .. } if name == "panda_joint9"),
        ),
        (
            format!("{BASE}[[spring_damper]]\nname = \"j2\"\ncoordinate = {{ kind = \"joint\", joint = \"panda_joint2\" }}\n"),
            "spring_damper 'j2'",
            |p| matches!(p, Problem::Invalid(m) if m.contains("rest_angles")),
        ),
        (BASE.replace("name = \"rcm_x\"", "name = \"tip_x\""), "spring_damper 'tip_x'", |p| matches!(p, Problem::DuplicateName(_))),
        (BASE.replace("inertance = 0.1", "inertance = 0.0"), "extension.inertance", |p| {
            matches!(p, Problem::Component(ComponentError::NotPositive { field: "inertance", .. }))
        }),
        (BASE.replace("inertance = 0.1", "inertance = nan"), "extension.inertance", |p| {
            matches!(p, Problem::Component(ComponentError::NonFinite { .. }))
        }),
        (
            BASE.replace(
                "to = \"slider_end\", component = \"x\" }",
                "to = \"slider_end\", component = \"x\" }\nspring = { kind = \"deadzone\", width = -0.01 }",
            ),
            "spring_damper 'rcm_x': spring",
            |p| matches!(p, Problem::Component(ComponentError::NegativeWidth(_))),
        ),
        (
            BASE.replace("to = \"slider_end\", component = \"x\" }", "to = \"slider_end\", component = \"x\" }\ndamper = { kind = \"saturating\", max_force = -1.0 }"),
            "spring_damper 'rcm_x': damper",
            |p| matches!(p, Problem::Component(ComponentError::NotPositive { field: "max_force", .. })),
        ),
        (
            BASE.replace("kind = \"slider\"\ninertance = 0.1", "kind = \"none\""),
            "spring_damper 'rcm_x': coordinate.to",
            |p| matches!(p, Problem::NeedsExtension { needs: "slider", .. }),
        ),
        (
            BASE.replace("to = \"slider_end\"", "to = \"base\""),
            "extension",
            |p| matches!(p, Problem::Invalid(m) if m.contains("free")),
        ),
        (
            BASE.replace("kind = \"slider\"\ninertance = 0.1", "kind = \"virtual_instrument\"\nmass = 0.1\ninertia = [0.01, 0.01, 0.05]"),
            "extension",
            |p| matches!(p, Problem::Component(ComponentError::InertiaTriangle(_))),
        ),
        (with_params("[parameters]\ntip_frame = \"panda_link7\"\n"), "parameters.tip_frame", |p| matches!(p, Problem::Invalid(_))),
        (with_params("[parameters]\nreference = \"fixed\"\n"), "parameters.reference_position", |p| matches!(p, Problem::Invalid(_))),
        (with_params("[parameters]\nrcm = [0.4, nan, 0.3]\n"), "parameters.rcm", |p| matches!(p, Problem::Invalid(_))),
        (
            with_params("[parameters.rest_angles]\npanda_joint2 = \"pi/x\"\n"),
            "parameters.rest_angles.panda_joint2",
            |p| matches!(p, Problem::Invalid(_)),
        ),
    ];
    for (text, location, check) in cases {
        let e = mech_err(&text);
        assert_eq!(e.source_name, "user/mech.toml");
        assert!(
            e.location.starts_with(location),
            "location '{}' should start with '{location}': {e}",
            e.location
        );
        assert!(check(&e.problem), "unexpected problem: {e}");
        let msg = e.to_string();
        assert!(msg.starts_with("user/mech.toml: "), "{msg}");
    }
    // Syntax / schema errors carry the file name.
    let e = mech_err("name = \"m\"\n[[spring_damper]]\nname = 3\n");
    assert!(matches!(*e.problem, Problem::Parse(_)) && e.source_name == "user/mech.toml");
}

#[test]
fn gain_errors_name_file_and_entry() {
    let mech = Mechanism::preset("prismatic_extension", common::panda()).unwrap();
    let good = std::fs::read_to_string(config_dir().join("gains/paper_pe_w20.toml")).unwrap();
    GainSet::from_toml_str(&mech, &good, "g.toml").unwrap();
    let cases: Vec<Case> = vec![
        (
            good.replace("k = 2500.0", "k = -2500.0"),
            "gains.tip_x",
            |p| matches!(p, Problem::Component(ComponentError::NegativeStiffness(k)) if *k == -2500.0),
        ),
        (good.replace("c = 401.0", "c = -1.0"), "gains.tip_x", |p| {
            matches!(p, Problem::Component(ComponentError::NegativeDamping(_)))
        }),
        (good.replace("k = 3180.0", "k = nan"), "gains.tip_y", |p| {
            matches!(
                p,
                Problem::Component(ComponentError::NonFinite { field: "k", .. })
            )
        }),
        (good.replace("c = 984.0", "c = inf"), "gains.rcm_y", |p| {
            matches!(
                p,
                Problem::Component(ComponentError::NonFinite { field: "c", .. })
            )
        }),
        (
            good.replace("tip_z ", "tip_w "),
            "gains.tip_w",
            |p| matches!(p, Problem::UnknownSpring { name, .. } if name == "tip_w"),
        ),
        (
            good.lines()
                .filter(|l| !l.starts_with("rcm_z"))
                .collect::<Vec<_>>()
                .join("\n"),
            "gains.rcm_z",
            |p| {
                matches!(
                    p,
                    Problem::MissingGain {
                        got: 7,
                        expected: 8,
                        ..
                    }
                )
            },
        ),
        (
            good.replace(
                "mechanism = \"prismatic_extension\"",
                "mechanism = \"virtual_instrument\"",
            ),
            "mechanism",
            |p| matches!(p, Problem::WrongMechanism { .. }),
        ),
    ];
    for (text, location, check) in cases {
        let e = GainSet::from_toml_str(&mech, &text, "user/gains.toml").unwrap_err();
        assert_eq!(e.source_name, "user/gains.toml");
        assert_eq!(e.location, location, "{e}");
        assert!(check(&e.problem), "unexpected problem: {e}");
    }
    // Extra entry (more gains than springs) is an unknown spring.
    let extra = format!("{good}extra = {{ k = 1.0, c = 1.0 }}\n");
    let e = GainSet::from_toml_str(&mech, &extra, "user/gains.toml").unwrap_err();
    assert!(matches!(*e.problem, Problem::UnknownSpring { .. }));
    // Programmatic gains: wrong count.
    let e = GainSet::from_values(&mech, &[1.0; 7], &[1.0; 8], "synthesis").unwrap_err();
    assert!(matches!(
        *e.problem,
        Problem::GainCount {
            got: 7,
            expected: 8,
            ..
        }
    ));
    // k on a damper-only element.
    let disk = Mechanism::preset("relaxed_rcm_disk", common::panda()).unwrap();
    let mut k = GainSet::default_for(&disk).unwrap().k().to_vec();
    let c = GainSet::default_for(&disk).unwrap().c().to_vec();
    let i = disk.spring_index("rcm_x").unwrap();
    k[i] = 10.0;
    let e = GainSet::from_values(&disk, &k, &c, "synthesis").unwrap_err();
    assert_eq!(e.location, "gains.rcm_x");
    assert!(matches!(
        *e.problem,
        Problem::Component(ComponentError::GainForAbsentPart { field: "k", .. })
    ));
    // Round trip through the writer.
    let g = GainSet::preset(&mech, "paper_pe_w20").unwrap();
    let text = g.to_toml_string(&mech, "round trip");
    assert_eq!(
        GainSet::from_toml_str(&mech, &text, "rt").unwrap().k(),
        g.k()
    );
    // Unknown preset names list the known ones.
    let e = GainSet::preset(&mech, "nope").unwrap_err();
    assert!(e.to_string().contains("paper_pe_w20"));
}
