//! Shared helpers of the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::sync::Arc;

use trocar_dynamics::Model;
use trocar_experiment::run::{RunResult, default_seed, run};
use trocar_experiment::{ControlMode, ExperimentConfig};
use trocar_mechanism::{GainSet, Mechanism};

/// The Panda carrying the instrument.
pub fn panda() -> Arc<Model> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/panda_instrument.urdf"
    );
    Arc::new(Model::from_urdf_file(path).unwrap())
}

/// Mechanism preset `mech` with gain preset `gains`.
pub fn case(mech: &str, gains: &str) -> (Arc<Mechanism>, GainSet) {
    let m = Arc::new(Mechanism::preset(mech, panda()).unwrap());
    let g = GainSet::preset(&m, gains).unwrap();
    (m, g)
}

/// Default settings over `duration` s with `control`, no time series.
pub fn config(duration: f64, control: ControlMode) -> ExperimentConfig {
    ExperimentConfig {
        duration,
        control,
        record: false,
        ..ExperimentConfig::default()
    }
}

/// Run a preset case.
pub fn run_case(mech: &str, gains: &str, cfg: &ExperimentConfig) -> RunResult {
    let (m, g) = case(mech, gains);
    run(&m, &g, cfg, &default_seed(), &mut |_| {}).unwrap()
}
