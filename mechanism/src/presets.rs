//! Mechanism and gain presets shipped in `config/mechanisms/` and `config/gains/`, embedded
//! in the library so they work without files.

use crate::config::{GainsConfig, MechanismConfig};
use crate::error::{ConfigError, Problem};

/// Embedded mechanism presets: `(name, TOML text)`.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "prismatic_extension",
        include_str!("../../config/mechanisms/prismatic_extension.toml"),
    ),
    (
        "virtual_instrument",
        include_str!("../../config/mechanisms/virtual_instrument.toml"),
    ),
    (
        "relaxed_rcm",
        include_str!("../../config/mechanisms/relaxed_rcm.toml"),
    ),
    (
        "relaxed_rcm_disk",
        include_str!("../../config/mechanisms/relaxed_rcm_disk.toml"),
    ),
    (
        "cartesian_impedance",
        include_str!("../../config/mechanisms/cartesian_impedance.toml"),
    ),
    (
        "joint_hold",
        include_str!("../../config/mechanisms/joint_hold.toml"),
    ),
];

/// Embedded gain presets: `(name, TOML text)`.
pub const GAIN_PRESETS: &[(&str, &str)] = &[
    (
        "paper_pe_w20",
        include_str!("../../config/gains/paper_pe_w20.toml"),
    ),
    (
        "paper_vi_w20",
        include_str!("../../config/gains/paper_vi_w20.toml"),
    ),
    (
        "paper_vi_w100",
        include_str!("../../config/gains/paper_vi_w100.toml"),
    ),
    (
        "paper_relaxed_rcm",
        include_str!("../../config/gains/paper_relaxed_rcm.toml"),
    ),
    (
        "paper_relaxed_rcm_disk",
        include_str!("../../config/gains/paper_relaxed_rcm_disk.toml"),
    ),
    (
        "synth_pe_w20",
        include_str!("../../config/gains/synth_pe_w20.toml"),
    ),
    (
        "synth_pe_w20_1khz",
        include_str!("../../config/gains/synth_pe_w20_1khz.toml"),
    ),
    (
        "synth_vi_w20",
        include_str!("../../config/gains/synth_vi_w20.toml"),
    ),
    (
        "synth_vi_w20_1khz",
        include_str!("../../config/gains/synth_vi_w20_1khz.toml"),
    ),
    (
        "synth_vi_w100",
        include_str!("../../config/gains/synth_vi_w100.toml"),
    ),
    (
        "synth_vi_w100_1khz",
        include_str!("../../config/gains/synth_vi_w100_1khz.toml"),
    ),
    (
        "cartesian_impedance_default",
        include_str!("../../config/gains/cartesian_impedance_default.toml"),
    ),
    (
        "joint_hold_default",
        include_str!("../../config/gains/joint_hold_default.toml"),
    ),
];

fn lookup<'a>(table: &'a [(&'a str, &'a str)], name: &str) -> Result<&'a str, ConfigError> {
    table
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| {
            ConfigError::new(
                &format!("preset:{name}"),
                "name",
                Problem::UnknownPreset {
                    name: name.to_string(),
                    known: table.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "),
                },
            )
        })
}

/// Parsed mechanism preset `name` (e.g. `"prismatic_extension"`).
pub fn preset(name: &str) -> Result<MechanismConfig, ConfigError> {
    MechanismConfig::from_toml_str(lookup(PRESETS, name)?, &format!("preset:{name}"))
}

/// Parsed gain preset `name` (e.g. `"paper_pe_w20"`).
pub fn gain_preset(name: &str) -> Result<GainsConfig, ConfigError> {
    GainsConfig::from_toml_str(lookup(GAIN_PRESETS, name)?, &format!("preset:{name}"))
}

/// Names of the mechanism presets.
pub fn preset_names() -> impl Iterator<Item = &'static str> {
    PRESETS.iter().map(|(n, _)| *n)
}

/// Names of the gain presets.
pub fn gain_preset_names() -> impl Iterator<Item = &'static str> {
    GAIN_PRESETS.iter().map(|(n, _)| *n)
}
