//! Closed-loop reference simulation of a virtual-mechanism controller on the rigid-body
//! plant, in-process: the paper's eight-curve experiment (Larby & Forni §6), its metrics,
//! CSV/JSON outputs and PNG figures.
//!
//! * [`trajectory`]: reference `r(t)` (the eight curve, holds, smooth ramp-in);
//! * [`config`]: run settings (continuous or sampled controller, delay, sub-step, windows);
//! * [`run`]: the simulation loop and its geometry helpers;
//! * [`metrics`], [`series`]: what a run measures and records;
//! * [`periods`]: the same figures per period of the reference (drift over long runs);
//! * [`plot`]: PNG figures in the layout of the paper's figures;
//! * [`stability`]: lowest stable control rate by simulation;
//! * [`certify`]: the implemented discrete loop's spectral radius along the eight (both
//!   laws), against the period, and its margin map;
//! * [`output`]: the files written to an output directory;
//! * [`paper`]: the paper's four cases and the comparison table;
//! * [`plant`]: the plant a run drives (`trocar_sim_plant`'s effects, presets);
//! * [`robustness`]: the paper's cases on a grid of plant errors;
//! * [`schedule`], [`replay`]: a daemon run's mechanism segments in plant time, their
//!   aligned figure windows, and the in-process replay of the run (continuous or sampled).

pub mod certify;
pub mod config;
pub mod error;
pub mod metrics;
pub mod output;
pub mod paper;
pub mod periods;
pub mod plant;
pub mod plot;
pub mod replay;
pub mod robustness;
pub mod run;
pub mod schedule;
pub mod series;
pub mod stability;
pub mod trajectory;

pub use config::{ControlMode, DivergenceLimits, ExperimentConfig};
pub use error::ExperimentError;
pub use metrics::{Metric, RunSummary};
pub use periods::{PeriodBook, PeriodFigures};
pub use run::{RunResult, run};
pub use series::{Sample, TimeSeries};
pub use trajectory::Trajectory;
