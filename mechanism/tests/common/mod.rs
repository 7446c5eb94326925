//! Shared helpers of the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::sync::Arc;

use trocar_dynamics::Model;
use trocar_mechanism::pose::task;
use trocar_mechanism::{Mechanism, PoseSolution, PoseSolver};

/// The Panda carrying the instrument.
pub fn panda() -> Arc<Model> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/panda_instrument.urdf"
    );
    Arc::new(Model::from_urdf_file(path).unwrap())
}

/// Preset compiled on the Panda.
pub fn mechanism(name: &str) -> Arc<Mechanism> {
    Arc::new(Mechanism::preset(name, panda()).unwrap())
}

/// The paper's centre pose solved for `mech`.
pub fn centre_pose(mech: &Arc<Mechanism>) -> PoseSolution {
    let mut solver = PoseSolver::new(mech.clone());
    solver
        .solve("centre", &task::centre_tip(), &task::PANDA_CENTRE_SEED)
        .unwrap()
}

/// Deterministic pseudo-random numbers in [-1, 1).
pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}
