//! Timing of the per-tick algorithms on the project's Panda + instrument model at a fixed
//! random state: `cargo bench -p trocar-dynamics`.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Matrix6xX;
use trocar_dynamics::*;

const PANDA: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);

fn bench(c: &mut Criterion) {
    let model = Model::from_urdf_file(PANDA).unwrap();
    let mut data = Data::new(&model);
    let q = [0.412, -0.731, 0.258, -2.107, 0.523, 1.634, -0.377];
    let v = [0.81, -0.35, 0.62, 0.17, -0.94, 0.48, 1.21];
    let a = [1.3, -0.7, 2.1, -1.6, 0.4, 2.7, -0.9];
    let tip = model.frame_id("instrument_tip").unwrap();
    let mut jac = Matrix6xX::zeros(model.nv());

    c.bench_function("forward_kinematics", |b| {
        b.iter(|| forward_kinematics(&model, &mut data, black_box(&q)))
    });
    c.bench_function("fk+frame_jacobian(instrument_tip)", |b| {
        b.iter(|| {
            forward_kinematics(&model, &mut data, black_box(&q));
            frame_jacobian(&model, &data, tip, &mut jac);
            black_box(&jac);
        })
    });
    c.bench_function("rnea", |b| {
        b.iter(|| black_box(rnea(&model, &mut data, black_box(&q), &v, &a)[0]))
    });
    c.bench_function("gravity_torques", |b| {
        b.iter(|| black_box(gravity_torques(&model, &mut data, black_box(&q))[0]))
    });
    c.bench_function("coriolis_vector", |b| {
        b.iter(|| black_box(coriolis_vector(&model, &mut data, black_box(&q), &v)[0]))
    });
    c.bench_function("crba", |b| {
        b.iter(|| black_box(crba(&model, &mut data, black_box(&q))[(0, 0)]))
    });
    c.bench_function("aba", |b| {
        b.iter(|| black_box(aba(&model, &mut data, black_box(&q), &v, &a)[0]))
    });
    c.bench_function("coriolis_matrix", |b| {
        b.iter(|| black_box(coriolis_matrix(&model, &mut data, black_box(&q), &v)[(0, 0)]))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
