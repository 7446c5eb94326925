//! Virtual-mechanism controllers (Larby & Forni, *A Generalized Approach to Impedance Control
//! Design for Robotic Minimally Invasive Surgery*, §2–4): springs, dampers, inerters and
//! virtual joints attached to a robot at operation-space coordinates, realised as
//! `u = -J_c^T F_c`.
//!
//! Life cycle: a [`MechanismConfig`] (TOML, `docs/mechanism.md`) is validated against a
//! robot [`trocar_dynamics::Model`] into an immutable [`Mechanism`]; a [`GainSet`] is
//! validated against the mechanism; a [`Controller`] owns the preallocated buffers and the
//! dynamic-extension state and runs [`Controller::tick`] without allocating.
//! [`PoseSolver`] finds relaxed poses and linearises the closed loop for gain synthesis.
//!
//! Extended coordinates are `q_e = [q; q_c]`: robot joints (model order), then virtual
//! joints (slider `q_p`, m; or virtual instrument `[rot1, rot2, rad; insertion, m]`).

pub mod components;
pub mod config;
pub mod controller;
pub mod error;
pub mod extension;
pub mod gains;
pub mod implicit;
pub mod kinematics;
pub mod law;
pub mod linalg;
pub mod mechanism;
pub mod model_section;
pub mod pose;
pub mod posture;
pub mod presets;
pub mod reference_blend;
pub mod safe_hold;
pub mod task;
pub mod velocity_filter;

pub use components::{Damper, DamperState, Inerter, Spring, SpringState, VirtualBody};
pub use config::{GainsConfig, MechanismConfig, ReferenceSource};
pub use controller::{Controller, TickOutput};
pub use error::{ComponentError, ConfigError, PoseError, Problem, TickError, TickInput};
pub use gains::GainSet;
pub use kinematics::{Evaluator, Reference};
pub use law::{Law, LawError, LawKind};
pub use linalg::ConditionWorkspace;
pub use mechanism::{CoordinateUnit, ExtensionKind, MAX_EXT, MAX_JOINTS, MAX_SPRINGS, Mechanism};
pub use model_section::{FrictionModel, JointValues, ModelSection, ModelSectionError};
pub use pose::{Linearization, PoseOptions, PoseSolution, PoseSolver};
pub use posture::{PerJoint, PostureConfig, PostureTarget};
pub use presets::{gain_preset, gain_preset_names, preset, preset_names};
pub use reference_blend::{BlendedReference, ReferencePath, smoothstep5};
pub use velocity_filter::VelocityFilter;
