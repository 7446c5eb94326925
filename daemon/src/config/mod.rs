//! The daemon configuration (`trocard.toml`): schema, defaults and validation.
//!
//! Every value is checked once at load time (and again on `SIGHUP` reload); an error names
//! the key (`limits.ramp_s`), the value and what is allowed. Relative paths are resolved
//! against the directory of the configuration file. The schema is documented in
//! `docs/daemon.md`. The checks of the values are in [`check`] (`DaemonConfig::validate`).

mod check;

use std::path::{Path, PathBuf};

use serde::Deserialize;
use trocar_mechanism::{Law, LawKind, ModelSection};

use crate::rt::RtSettings;
use crate::step::{MonitorSection, TankSection};

/// A configuration value that cannot be used (shared with `trocar-sim`).
pub use trocar_protocol::ConfigError;

fn invalid(key: &'static str, message: impl Into<String>) -> ConfigError {
    ConfigError::invalid(key, message)
}

/// How the RT thread waits for the next joint state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WaitStrategy {
    /// Busy-poll the subscriber (lowest latency, one core at 100 %; never with SCHED_FIFO).
    Spin,
    /// Block on the plant's `joint_state_ready` event (woken by the plant's notifier).
    #[default]
    Event,
    /// Sleep until shortly before the next expected sample, then poll.
    Predictive,
}

impl WaitStrategy {
    /// Name as written in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Event => "event",
            Self::Predictive => "predictive",
        }
    }
}

/// A reference trajectory for the instrument tip, world frame (the command schema's
/// [`trocar_protocol::ReferenceTarget`]: `Eight`, `Hold`, `Point([x, y, z])`, m).
pub type ReferenceConfig = trocar_protocol::ReferenceTarget;

/// Kind of reference as written in `[reference] kind` (and in commands).
pub use trocar_protocol::ReferenceKind;

/// The mechanism preset a configuration that names none runs.
pub const DEFAULT_MECHANISM: &str = "prismatic_extension";

/// `[controller]`: what runs at start-up.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Mechanism preset name (`prismatic_extension`, `virtual_instrument`, `relaxed_rcm`, ...);
    /// without it and without `mechanism_file`, [`DEFAULT_MECHANISM`].
    pub mechanism: Option<String>,
    /// Mechanism definition file (instead of `mechanism`).
    pub mechanism_file: Option<PathBuf>,
    /// Gain preset name; default: the mechanism's `default_gains`.
    pub gains: Option<String>,
    /// Gain set file (instead of `gains`).
    pub gains_file: Option<PathBuf>,
    /// Command torques as soon as the plant is seen (false: start disarmed, holding).
    pub arm_on_start: bool,
    /// Control law (`trocar_mechanism::law`): `implicit` (backward Euler at the one-step
    /// prediction, compensating the one sample of delay between a state and its answer's
    /// period) or `explicit` (the paper's law at the measured state, a continuous-time
    /// design).
    pub law: LawKind,
    /// Scale of the implicit law's model of the robot inertia `M(q)` (> 0; 1: the URDF's;
    /// under-estimating, e.g. 0.8, is the safe side).
    pub inertia_scale: f64,
    /// Time constant of the implicit law's disturbance estimate, s (>= 0; 0: off;
    /// `trocar_mechanism::Law::disturbance_observer_s`, default 0.01).
    pub disturbance_observer_s: f64,
    /// Cut-off of the first-order low-pass on the measured joint velocity every controller
    /// is given, Hz (>= 0; 0: off; [`DEFAULT_VELOCITY_FILTER_HZ`] by default;
    /// `trocar_mechanism::velocity_filter`). The gate certifies the loop with it.
    pub velocity_filter_hz: f64,
}

/// Default of `[controller] velocity_filter_hz`, Hz: off
/// (`trocar_mechanism::velocity_filter::DEFAULT_CUTOFF_HZ`; `config/trocard-1khz.toml` sets
/// 30 Hz for a differenced encoder: the trade-off in `docs/daemon.md`).
pub const DEFAULT_VELOCITY_FILTER_HZ: f64 = trocar_mechanism::velocity_filter::DEFAULT_CUTOFF_HZ;

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            mechanism: None,
            mechanism_file: None,
            gains: None,
            gains_file: None,
            arm_on_start: true,
            law: LawKind::Implicit,
            inertia_scale: 1.0,
            disturbance_observer_s: Law::implicit(1).disturbance_observer_s,
            velocity_filter_hz: DEFAULT_VELOCITY_FILTER_HZ,
        }
    }
}

impl ControllerSection {
    /// The control law every controller of the daemon runs at `rate_hz` (Hz): one sample of
    /// delay (the answer to state `k` is held over `[t_(k+1), t_(k+2))`, as on a Franka and
    /// with the plant's `delay = "one_sample"`), the configured inertia scale, disturbance
    /// estimate (the implicit law's; the explicit law has none) and velocity filter.
    pub fn law_at(&self, rate_hz: f64) -> Law {
        Law {
            inertia_scale: self.inertia_scale,
            disturbance_observer_s: self.disturbance_observer_s,
            velocity_filter_hz: self.velocity_filter_hz,
            ..Law::of_kind(self.law)
        }
        .at_rate(rate_hz)
    }
}

/// `[reference]`: the tip reference and how the daemon moves between references.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceSection {
    /// The trajectory at start-up: `eight`, `hold` or `point`.
    pub kind: ReferenceKind,
    /// Target of `kind = "point"`, m, world frame.
    pub position: Option<[f64; 3]>,
    /// Blend time from the current reference (or tip) to a new trajectory, s (> 0).
    pub transition_s: f64,
    /// Largest mean speed of a blend to a point, m/s (> 0): far points take longer.
    pub max_speed: f64,
    /// Lower corner of the task region, m, world frame: point references must lie in the
    /// box `[region_min, region_max]`, and the stability check runs at its corners as well
    /// as along the eight curve. Default: the eight curve's box widened to the paper's
    /// 3 x 3 design grid.
    pub region_min: [f64; 3],
    /// Upper corner of the task region, m, world frame.
    pub region_max: [f64; 3],
}

impl Default for ReferenceSection {
    fn default() -> Self {
        Self {
            kind: ReferenceKind::Eight,
            position: None,
            transition_s: 1.0,
            max_speed: 0.05,
            region_min: [0.40, -0.05, 0.125],
            region_max: [0.50, 0.05, 0.175],
        }
    }
}

impl ReferenceSection {
    /// The task region (valid after [`DaemonConfig::validate`]).
    pub fn region(&self) -> crate::validate::TaskRegion {
        crate::validate::TaskRegion {
            min: self.region_min,
            max: self.region_max,
        }
    }

    /// The configured trajectory (valid after [`DaemonConfig::validate`]).
    pub fn trajectory(&self) -> ReferenceConfig {
        match (self.kind, self.position) {
            (ReferenceKind::Point, Some(p)) => ReferenceConfig::Point(p),
            (ReferenceKind::Hold, _) => ReferenceConfig::Hold,
            _ => ReferenceConfig::Eight,
        }
    }
}

/// `[limits]`: what the daemon enforces on every gain set and torque.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSection {
    /// Largest rate of change of the controller torque, N·m/s (Franka: 1000).
    pub rate_limit: f64,
    /// Time over which a new gain set or mechanism is blended in, s.
    pub ramp_s: f64,
    /// Cap on the stiffness of a length coordinate, N/m.
    pub k_max_linear: f64,
    /// Cap on the stiffness of an angle coordinate, N·m/rad.
    pub k_max_angular: f64,
    /// Cap on the damping of a length coordinate, N·s/m.
    pub c_max_linear: f64,
    /// Cap on the damping of an angle coordinate, N·m·s/rad.
    pub c_max_angular: f64,
    /// Kept for old configuration files: must be `true`. The discrete stability check of
    /// every gain set and mechanism cannot be turned off.
    pub sampled_stability_check: bool,
    /// A gain set is accepted only if the spectral radius of the implemented discrete loop
    /// is below this at every checked pose (<= 1; the default 1 accepts exactly the stable
    /// ones).
    pub max_spectral_radius: f64,
}

impl Default for LimitsSection {
    fn default() -> Self {
        Self {
            rate_limit: 1000.0,
            ramp_s: 0.2,
            k_max_linear: 20_000.0,
            k_max_angular: 500.0,
            c_max_linear: 3_000.0,
            c_max_angular: 100.0,
            sampled_stability_check: true,
            max_spectral_radius: 1.0,
        }
    }
}

/// `[hold]`: the safe-hold torque `τ = g(q) − K sat(q̂ − q_h) − D v̂` used while not
/// running: a joint spring-damper about the pose `q_h` where the hold began, at the state
/// `(q̂, v̂)` extrapolated by the measured acceleration to the middle of the period the
/// answer acts over (docs/daemon.md, "Sources").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoldSection {
    /// Joint damping `D`, N·m·s/rad, one per joint (or one value for all), >= 0.
    pub damping: Vec<f64>,
    /// Joint stiffness `K` about the pose where the hold began, N·m/rad, one per joint (or
    /// one value for all), >= 0 (0: a pure damping brake).
    pub stiffness: Vec<f64>,
    /// Largest spring deflection, rad (> 0): farther from the hold pose the pose is dragged
    /// along (the spring torque stays at `K · max_offset`, and what the drag takes is lost:
    /// passive).
    pub max_offset: f64,
    /// Add gravity compensation `g(q)`. Must be true unless the robot compensates gravity
    /// itself (`plant.compensates_gravity`): a hold without it lets the arm fall.
    pub gravity_compensation: bool,
}

impl Default for HoldSection {
    fn default() -> Self {
        use trocar_mechanism::safe_hold;
        Self {
            damping: safe_hold::DEFAULT_DAMPING.to_vec(),
            stiffness: safe_hold::DEFAULT_STIFFNESS.to_vec(),
            max_offset: safe_hold::DEFAULT_MAX_OFFSET,
            gravity_compensation: true,
        }
    }
}

/// `[timing]`: waiting for samples and judging them.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingSection {
    /// How the RT thread waits.
    pub wait: WaitStrategy,
    /// No new sample for this long: safe hold (plant lost), ms.
    pub stale_after_ms: f64,
    /// A sample older than this when read, or stamped this far ahead (by
    /// `CLOCK_MONOTONIC`), is stale, ms.
    pub max_state_age_ms: f64,
    /// Fresh, in-order samples needed to leave safe hold.
    pub recover_after: u32,
    /// Samples skipped at once (seq jump) beyond which the loop re-initialises.
    pub max_seq_gap: u64,
    /// Predictive: wake this long before the expected sample, then poll, µs.
    pub predictive_margin_us: f64,
    /// Consecutive controller errors (non-finite output, singular extension) that fault.
    pub fault_after_errors: u32,
}

impl Default for TimingSection {
    fn default() -> Self {
        Self {
            wait: WaitStrategy::Event,
            stale_after_ms: 50.0,
            max_state_age_ms: 20.0,
            recover_after: 10,
            max_seq_gap: 50,
            predictive_margin_us: 150.0,
            fault_after_errors: 10,
        }
    }
}

/// `[plant]`: how the daemon treats the plant's own safety state.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSection {
    /// Ask a faulted plant to recover (`FLAG_RECOVER`) once the daemon is ready to command
    /// it again; false: only on an explicit `clear_fault` command.
    pub auto_recover: bool,
    /// The robot adds its own gravity compensation to the torques it is sent (libfranka's
    /// torque interface does). false (trocar's simulator, whose commands carry gravity):
    /// the daemon sends `g(q)` with every torque, and refuses a mechanism or a hold without
    /// gravity compensation, under which the arm would fall. true: the daemon never adds
    /// `g(q)`, whatever the mechanism says.
    pub compensates_gravity: bool,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            auto_recover: true,
            compensates_gravity: false,
        }
    }
}

/// The whole daemon configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Service-name prefix shared with the plant and the tools.
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Control rate the gains are checked for, Hz; the plant's period must match it.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// The controller's model: the robot URDF (relative to this file) as `model = "x.urdf"`,
    /// or a `[model]` section with `urdf` and what the URDF cannot say (armature, friction;
    /// `trocar_mechanism::model_section`).
    #[serde(deserialize_with = "model_key")]
    pub model: ModelSection,
    /// `[controller]`.
    #[serde(default)]
    pub controller: ControllerSection,
    /// `[reference]`.
    #[serde(default)]
    pub reference: ReferenceSection,
    /// `[limits]`.
    #[serde(default)]
    pub limits: LimitsSection,
    /// `[hold]`.
    #[serde(default)]
    pub hold: HoldSection,
    /// `[timing]`.
    #[serde(default)]
    pub timing: TimingSection,
    /// `[plant]`.
    #[serde(default)]
    pub plant: PlantSection,
    /// `[rt]`.
    #[serde(default)]
    pub rt: RtSettings,
    /// `[tank]`: the passivity tank.
    #[serde(default)]
    pub tank: TankSection,
    /// `[monitor]`: the divergence monitor.
    #[serde(default)]
    pub monitor: MonitorSection,
}

/// `model = "x.urdf"` or a `[model]` table (with `urdf`).
fn model_key<'de, D: serde::Deserializer<'de>>(d: D) -> Result<ModelSection, D::Error> {
    use serde::de::Error;
    match toml::Value::deserialize(d)? {
        toml::Value::String(p) => Ok(ModelSection::urdf_only(p)),
        toml::Value::Table(t) => ModelSection::deserialize(t)
            .map_err(|e| D::Error::custom(format!("`model`: {}", e.message()))),
        other => Err(D::Error::custom(format!(
            "`model` must be a URDF path or a [model] section with `urdf`, not a {}",
            other.type_str()
        ))),
    }
}

fn default_prefix() -> String {
    trocar_protocol::ServiceNames::DEFAULT_PREFIX.to_owned()
}

fn default_rate() -> f64 {
    1000.0
}

impl DaemonConfig {
    /// The control law of every controller: [`ControllerSection::law_at`] the daemon's rate
    /// with the friction settings of the `[model]` section.
    pub fn law(&self) -> Law {
        self.model.law(self.controller.law_at(self.rate_hz))
    }

    /// The URDF path of the controller's model (checked present by [`Self::validate`]).
    pub fn urdf(&self) -> &Path {
        self.model.urdf.as_deref().unwrap_or(Path::new(""))
    }
}

impl DaemonConfig {
    /// Reads, parses and validates `path`; relative paths are taken from its directory.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = ConfigError::read_text(path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_str(&text, path, dir)
    }

    /// Parses and validates TOML `text` (named `path` in errors); relative paths are taken
    /// from `dir`.
    pub fn from_toml_str(text: &str, path: &Path, dir: &Path) -> Result<Self, ConfigError> {
        let mut cfg: Self =
            toml::from_str(text).map_err(|e| ConfigError::parse(path, e.to_string()))?;
        for p in [
            cfg.model.urdf.as_mut(),
            cfg.controller.mechanism_file.as_mut(),
            cfg.controller.gains_file.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Control period `1 / rate_hz`, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Control period rounded to ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// Whether the daemon adds `g(q)` to the torques it sends (false when the robot
    /// compensates gravity itself).
    pub fn sends_gravity(&self) -> bool {
        !self.plant.compensates_gravity
    }

    /// Hold damping expanded to `n` joints, or an error naming `hold.damping`.
    pub fn hold_damping(&self, n: usize) -> Result<Vec<f64>, ConfigError> {
        per_joint("hold.damping", &self.hold.damping, n)
    }

    /// Hold stiffness expanded to `n` joints, or an error naming `hold.stiffness`.
    pub fn hold_stiffness(&self, n: usize) -> Result<Vec<f64>, ConfigError> {
        per_joint("hold.stiffness", &self.hold.stiffness, n)
    }
}

/// One value for all `n` joints or one per joint, or an error naming `key`.
fn per_joint(key: &'static str, values: &[f64], n: usize) -> Result<Vec<f64>, ConfigError> {
    match values.len() {
        1 => Ok(vec![values[0]; n]),
        len if len == n => Ok(values.to_vec()),
        len => Err(invalid(
            key,
            format!("{len} values given, the model has {n} joints (give 1 or {n})"),
        )),
    }
}

#[cfg(test)]
mod tests;
