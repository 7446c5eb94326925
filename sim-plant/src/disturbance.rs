//! Scripted external disturbances: a wrench at a named frame over a time window.
//!
//! TOML form (in `sim.toml` or a separate file), times in plant seconds:
//!
//! ```toml
//! [[disturbance]]
//! frame = "instrument_tip"
//! start = 1.0              # s
//! duration = 0.5           # s
//! force = [0.0, 0.0, -5.0] # N, world-aligned, at the frame origin
//! torque = [0.0, 0.0, 0.0] # N·m, world-aligned (optional)
//! profile = "constant"     # or "half_sine": scaled by sin(pi (t - start) / duration)
//! ```

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trocar_dynamics::{FrameId, Model};

use crate::plant::Wrench;

/// Time profile of a disturbance within its window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// Full amplitude over `[start, start + duration)`.
    #[default]
    Constant,
    /// Amplitude `sin(π (t − start) / duration)`: a smooth pulse.
    HalfSine,
}

/// One disturbance as written in TOML.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// Frame (URDF link or joint name) at whose origin the wrench acts.
    pub frame: String,
    /// Window start, s of plant time.
    pub start: f64,
    /// Window length, s (> 0).
    pub duration: f64,
    /// Force, world-aligned, N.
    #[serde(default)]
    pub force: [f64; 3],
    /// Moment, world-aligned, N·m.
    #[serde(default)]
    pub torque: [f64; 3],
    /// Time profile.
    #[serde(default)]
    pub profile: Profile,
}

/// A disturbance list is malformed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DisturbanceError {
    /// The TOML could not be read or parsed.
    #[error("{source_name}: {message}")]
    Parse {
        /// File name or `<string>`.
        source_name: String,
        /// Reader or parser message.
        message: String,
    },
    /// A disturbance names a frame the model lacks.
    #[error("disturbance {index}: frame {frame:?} is not in the model")]
    UnknownFrame {
        /// Index in the list.
        index: usize,
        /// Name given.
        frame: String,
    },
    /// A number is out of range.
    #[error("disturbance {index}: {field} = {value} is invalid ({rule})")]
    Value {
        /// Index in the list.
        index: usize,
        /// Field name.
        field: &'static str,
        /// Value given.
        value: f64,
        /// What is required.
        rule: &'static str,
    },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct DisturbanceFile {
    #[serde(default)]
    disturbance: Vec<DisturbanceSpec>,
}

#[derive(Debug, Clone)]
struct Resolved {
    frame: FrameId,
    start: f64,
    end: f64,
    force: Vector3<f64>,
    torque: Vector3<f64>,
    profile: Profile,
}

/// A resolved disturbance script; [`Disturbances::at`] evaluates it without allocating.
#[derive(Debug, Clone, Default)]
pub struct Disturbances {
    items: Vec<Resolved>,
    active: Vec<Wrench>,
}

impl Disturbances {
    /// No disturbances.
    pub fn none() -> Self {
        Self::default()
    }

    /// Resolves `specs` against `model` (frame names, finite values, `duration > 0`).
    pub fn new(model: &Model, specs: &[DisturbanceSpec]) -> Result<Self, DisturbanceError> {
        let mut items = Vec::with_capacity(specs.len());
        for (index, s) in specs.iter().enumerate() {
            let frame = model
                .frame_id(&s.frame)
                .ok_or_else(|| DisturbanceError::UnknownFrame {
                    index,
                    frame: s.frame.clone(),
                })?;
            let bad = |field, value, rule| DisturbanceError::Value {
                index,
                field,
                value,
                rule,
            };
            if !s.start.is_finite() {
                return Err(bad("start", s.start, "finite"));
            }
            if !(s.duration.is_finite() && s.duration > 0.0) {
                return Err(bad("duration", s.duration, "positive and finite"));
            }
            for (field, v) in [("force", s.force), ("torque", s.torque)] {
                if let Some(&x) = v.iter().find(|x| !x.is_finite()) {
                    return Err(bad(field, x, "finite"));
                }
            }
            items.push(Resolved {
                frame,
                start: s.start,
                end: s.start + s.duration,
                force: Vector3::from(s.force),
                torque: Vector3::from(s.torque),
                profile: s.profile,
            });
        }
        let active = Vec::with_capacity(items.len());
        Ok(Self { items, active })
    }

    /// Parses the `[[disturbance]]` array of a TOML document (`source_name` names it in errors).
    pub fn parse_specs(
        text: &str,
        source_name: &str,
    ) -> Result<Vec<DisturbanceSpec>, DisturbanceError> {
        toml::from_str::<DisturbanceFile>(text)
            .map(|f| f.disturbance)
            .map_err(|e| DisturbanceError::Parse {
                source_name: source_name.to_owned(),
                message: e.to_string(),
            })
    }

    /// Reads the `[[disturbance]]` array of a TOML file.
    pub fn read_specs(path: &Path) -> Result<Vec<DisturbanceSpec>, DisturbanceError> {
        let text = std::fs::read_to_string(path).map_err(|e| DisturbanceError::Parse {
            source_name: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse_specs(&text, &path.display().to_string())
    }

    /// Number of scripted disturbances.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The wrenches active at plant time `t` (s), scaled by their profiles; no allocation.
    /// The simulator evaluates it at the middle of each step.
    pub fn at(&mut self, t: f64) -> &[Wrench] {
        self.active.clear();
        for d in &self.items {
            if t < d.start || t >= d.end {
                continue;
            }
            let scale = match d.profile {
                Profile::Constant => 1.0,
                Profile::HalfSine => {
                    (std::f64::consts::PI * (t - d.start) / (d.end - d.start)).sin()
                }
            };
            self.active.push(Wrench {
                frame: d.frame,
                force: d.force * scale,
                torque: d.torque * scale,
            });
        }
        &self.active
    }
}
