//! The unactuated Panda + instrument under gravity, integrated with RK4 (ABA as the
//! dynamics) over 2 s at 0.1 ms, conserves kinetic + potential energy.
#![allow(clippy::unwrap_used)]

mod common;

use trocar_dynamics::*;

#[test]
fn rk4_energy_drift_is_below_1e_minus_6() {
    let model = common::panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let mut q = vec![0.3, -0.6, 0.4, -1.8, -0.5, 1.4, 0.7];
    let mut v = vec![0.8, -0.5, 0.9, 0.6, -1.0, 0.7, 1.2];
    let tau = vec![0.0; n];
    let dt = 1e-4;
    let steps = 20_000;
    let energy = |data: &mut Data, q: &[f64], v: &[f64]| {
        kinetic_energy(&model, data, q, v) + potential_energy(&model, data, q)
    };
    let e0 = energy(&mut data, &q, &v);
    let mut ke_max: f64 = kinetic_energy(&model, &mut data, &q, &v);
    let mut drift: f64 = 0.0;
    let (mut k1q, mut k1v, mut k2q, mut k2v, mut k3q, mut k3v, mut k4q, mut k4v) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    );
    let (mut qs, mut vs) = (vec![0.0; n], vec![0.0; n]);
    for _ in 0..steps {
        k1q.copy_from_slice(&v);
        k1v.copy_from_slice(aba(&model, &mut data, &q, &v, &tau).as_slice());
        for i in 0..n {
            qs[i] = q[i] + 0.5 * dt * k1q[i];
            vs[i] = v[i] + 0.5 * dt * k1v[i];
        }
        k2q.copy_from_slice(&vs);
        k2v.copy_from_slice(aba(&model, &mut data, &qs, &vs, &tau).as_slice());
        for i in 0..n {
            qs[i] = q[i] + 0.5 * dt * k2q[i];
            vs[i] = v[i] + 0.5 * dt * k2v[i];
        }
        k3q.copy_from_slice(&vs);
        k3v.copy_from_slice(aba(&model, &mut data, &qs, &vs, &tau).as_slice());
        for i in 0..n {
            qs[i] = q[i] + dt * k3q[i];
            vs[i] = v[i] + dt * k3v[i];
        }
        k4q.copy_from_slice(&vs);
        k4v.copy_from_slice(aba(&model, &mut data, &qs, &vs, &tau).as_slice());
        for i in 0..n {
            q[i] += dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
            v[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        }
        let e = energy(&mut data, &q, &v);
        drift = drift.max((e - e0).abs());
        ke_max = ke_max.max(kinetic_energy(&model, &mut data, &q, &v));
    }
    // Relative to the largest kinetic energy seen (the potential energy has an arbitrary
    // zero); the arm must actually have moved and exchanged energy.
    let rel = drift / ke_max;
    println!("energy drift {drift:.3e} J, max kinetic energy {ke_max:.3} J, relative {rel:.3e}");
    assert!(ke_max > 1.0);
    assert!(rel < 1e-6, "relative energy drift {rel:e}");
}
