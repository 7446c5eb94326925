//! Best-of-batches timing of the same cases as `benches/dynamics.rs`: on a shared, loaded
//! machine the fastest batch mean is far less sensitive to preemption than criterion's
//! mean/median. `cargo bench -p trocar-dynamics --bench best_of`.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;
use std::time::Instant;

use nalgebra::Matrix6xX;
use trocar_dynamics::*;

const PANDA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);

/// Prints the smallest mean time per call over `batches` batches of `calls` calls (one
/// call only when run as a test, i.e. without `--bench`).
fn best_of(name: &str, mut f: impl FnMut()) {
    let timing = std::env::args().any(|a| a == "--bench");
    let (batches, calls) = if timing { (400, 2000) } else { (1, 1) };
    let mut best = f64::INFINITY;
    for _ in 0..batches {
        let t = Instant::now();
        for _ in 0..calls {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / calls as f64);
    }
    println!("{name:<36} {best:8.1} ns");
}

fn main() {
    let model = Model::from_urdf_file(PANDA).unwrap();
    let mut data = Data::new(&model);
    // Same fixed random state as benches/dynamics.rs.
    let q = [0.412, -0.731, 0.258, -2.107, 0.523, 1.634, -0.377];
    let v = [0.81, -0.35, 0.62, 0.17, -0.94, 0.48, 1.21];
    let a = [1.3, -0.7, 2.1, -1.6, 0.4, 2.7, -0.9];
    let tip = model.frame_id("instrument_tip").unwrap();
    let mut jac = Matrix6xX::zeros(model.nv());
    best_of("forward_kinematics", || {
        forward_kinematics(&model, &mut data, black_box(&q))
    });
    best_of("fk+frame_jacobian(instrument_tip)", || {
        forward_kinematics(&model, &mut data, black_box(&q));
        frame_jacobian(&model, &data, tip, &mut jac);
        black_box(&jac);
    });
    best_of("rnea", || {
        black_box(rnea(&model, &mut data, black_box(&q), &v, &a)[0]);
    });
    best_of("gravity_torques", || {
        black_box(gravity_torques(&model, &mut data, black_box(&q))[0]);
    });
    best_of("coriolis_vector", || {
        black_box(coriolis_vector(&model, &mut data, black_box(&q), &v)[0]);
    });
    best_of("crba", || {
        black_box(crba(&model, &mut data, black_box(&q))[(0, 0)]);
    });
    best_of("aba", || {
        black_box(aba(&model, &mut data, black_box(&q), &v, &a)[0]);
    });
    best_of("coriolis_matrix", || {
        black_box(coriolis_matrix(&model, &mut data, black_box(&q), &v)[(0, 0)]);
    });
}
