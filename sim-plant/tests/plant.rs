//! The integrator against physics: energy conservation and fourth-order convergence, effort
//! clamping against ABA, damping against the analytic dissipation rate, external wrenches
//! against finite differences of the kinematics, and the work/energy balance.
#![allow(clippy::unwrap_used)]

use std::f64::consts::{FRAC_PI_3, FRAC_PI_6};

use nalgebra::{Matrix6xX, Vector3};
use trocar_dynamics::{self as dynamics, Data, Model};
use trocar_sim_plant::plant::{Plant, PlantConfig, PlantError, Wrench};

const URDF: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);
/// The generic test pose of `config/sim.toml` (π/6 and −2π/3 written exactly).
const Q0: [f64; 7] = [0.0, FRAC_PI_6, 0.0, -2.0 * FRAC_PI_3, 0.0, 2.6, 0.0];
const QD0: [f64; 7] = [0.3, -0.2, 0.4, 0.1, -0.5, 0.3, 0.6];

fn model() -> Model {
    Model::from_urdf_file(URDF).unwrap()
}

/// The Panda model with every joint's URDF damping set to `d` N·m·s/rad.
fn damped_model(d: f64) -> Model {
    let xml = std::fs::read_to_string(URDF).unwrap();
    assert!(xml.contains("damping=\"0.003\""));
    Model::from_urdf_str(&xml.replace("damping=\"0.003\"", &format!("damping=\"{d}\""))).unwrap()
}

fn conservative(substeps: usize) -> PlantConfig {
    PlantConfig {
        substeps,
        joint_damping: false,
        ..PlantConfig::default()
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Free swinging under gravity for 1 s at 1 kHz with `substeps`; returns (|ΔE|, q, qd).
fn free_swing(substeps: usize) -> (f64, Vec<f64>, Vec<f64>) {
    let mut p = Plant::new(model(), conservative(substeps)).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    let e0 = p.total_energy();
    let zero = [0.0; 7];
    for _ in 0..1000 {
        p.step(&zero, 1e-3, &[]).unwrap();
    }
    let e1 = p.total_energy();
    (e1 - e0, p.q().to_vec(), p.qd().to_vec())
}

#[test]
fn free_swing_conserves_energy_and_converges_at_fourth_order() {
    let (de4, q4, _) = free_swing(4);
    let (_, q2, _) = free_swing(2);
    let (_, q1, _) = free_swing(1);
    let (_, q_ref, _) = free_swing(32);
    let mut p = Plant::new(model(), conservative(4)).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    let scale = p.kinetic_energy() + p.model().total_mass() * 9.81 * 1.0;
    // The arm falls freely for 1 s: the total energy must stay put (RK4, h = 0.25 ms).
    assert!(
        de4.abs() < 1e-8 * scale,
        "energy drift {de4} J (scale {scale} J)"
    );
    // Halving h cuts the global error by about 2^4 = 16 for a fourth-order method.
    let e1 = max_abs_diff(&q1, &q_ref);
    let e2 = max_abs_diff(&q2, &q_ref);
    let e4 = max_abs_diff(&q4, &q_ref);
    assert!(e1 > 0.0 && e2 > 0.0 && e4 > 0.0);
    assert!(
        e1 / e2 > 10.0,
        "e(h)/e(h/2) = {} (errors {e1}, {e2})",
        e1 / e2
    );
    assert!(
        e2 / e4 > 10.0,
        "e(h/2)/e(h/4) = {} (errors {e2}, {e4})",
        e2 / e4
    );
}

#[test]
fn effort_is_clamped_and_the_clamped_torque_drives_aba() {
    let m = model();
    let limits: Vec<f64> = m.effort_limits().iter().copied().collect();
    assert_eq!(limits, vec![87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]);
    let tau: [f64; 7] = [1000.0, -1000.0, 1000.0, -1000.0, 500.0, -500.0, 100.0];
    let clamped: Vec<f64> = tau
        .iter()
        .zip(&limits)
        .map(|(t, l)| t.signum() * l)
        .collect();
    let mut data = Data::new(&m);
    let qdd = dynamics::aba(&m, &mut data, &Q0, &[0.0; 7], &clamped).clone();

    let mut p = Plant::new(m, conservative(1)).unwrap();
    p.reset(&Q0, &[0.0; 7]).unwrap();
    let dt = 1e-6;
    let report = p.step(&tau, dt, &[]).unwrap();
    assert!(report.effort_clamped);
    assert_eq!(p.applied_torque(), clamped.as_slice());
    for i in 0..7 {
        let a = p.qd()[i] / dt;
        assert!(
            (a - qdd[i]).abs() <= 1e-5 * qdd[i].abs().max(1.0),
            "joint {i}: plant {a}, aba {}",
            qdd[i]
        );
    }
    // Within the limits nothing is clamped.
    let report = p.step(&[1.0; 7], dt, &[]).unwrap();
    assert!(!report.effort_clamped);
    assert_eq!(p.applied_torque(), &[1.0; 7]);
}

#[test]
fn damping_dissipates_at_the_rate_qd_d_qd() {
    let d = 0.8;
    let mut m = damped_model(d);
    m.set_gravity(Vector3::zeros());
    let mut p = Plant::new(m, PlantConfig::default()).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    let e0 = p.total_energy();
    // Initial rate dE/dt = -Σ d qd² (Newton on the damped Lagrangian system).
    let rate: f64 = -QD0.iter().map(|v| d * v * v).sum::<f64>();
    let dt = 1e-5;
    p.step(&[0.0; 7], dt, &[]).unwrap();
    let measured = (p.total_energy() - e0) / dt;
    assert!(
        (measured - rate).abs() < 1e-3 * rate.abs(),
        "dE/dt = {measured} W, expected {rate} W"
    );
    // Over 2 s the energy decreases at every step, and the loss equals the dissipated work.
    let mut prev = p.total_energy();
    for _ in 0..2000 {
        p.step(&[0.0; 7], 1e-3, &[]).unwrap();
        let e = p.total_energy();
        assert!(e < prev, "energy rose from {prev} to {e} J");
        prev = e;
    }
    assert!(prev < 0.5 * e0, "only {} of {e0} J dissipated", e0 - prev);
    let balance = (e0 - prev) - p.work_dissipated();
    assert!(
        balance.abs() < 1e-8 * e0,
        "E0 - E = W_diss off by {balance} J"
    );
}

#[test]
fn urdf_damping_is_applied_only_when_enabled() {
    let mut on = Plant::new(damped_model(0.8), PlantConfig::default()).unwrap();
    let mut off = Plant::new(damped_model(0.8), conservative(4)).unwrap();
    for p in [&mut on, &mut off] {
        p.reset(&Q0, &QD0).unwrap();
        p.step(&[0.0; 7], 1e-3, &[]).unwrap();
    }
    assert!(on.work_dissipated() > 0.0);
    assert_eq!(off.work_dissipated(), 0.0);
}

/// Tip position and rotation at `q`.
fn tip_pose(m: &Model, data: &mut Data, q: &[f64]) -> nalgebra::Isometry3<f64> {
    let tip = m.frame_id("instrument_tip").unwrap();
    dynamics::forward_kinematics(m, data, q);
    *data.frame_placement(tip)
}

#[test]
fn tip_wrench_gives_jacobian_transpose_torque() {
    let m = model();
    let tip = m.frame_id("instrument_tip").unwrap();
    let mut data = Data::new(&m);
    let force = Vector3::new(3.0, -2.0, 5.0);
    let moment = Vector3::new(0.4, 0.7, -0.3);
    let qs = [Q0, [0.3, -0.4, 0.5, -1.2, 0.6, 1.9, -0.8]];
    for q in qs {
        let mut p = Plant::new(m.clone(), PlantConfig::default()).unwrap();
        p.reset(&q, &[0.0; 7]).unwrap();
        let wrench = Wrench {
            frame: tip,
            force,
            torque: moment,
        };
        let mut tau = [0.0; 7];
        p.external_torque(&[wrench], &mut tau).unwrap();

        // (a) Jᵀ w with the dynamics crate's frame Jacobian.
        dynamics::forward_kinematics(&m, &mut data, &q);
        let mut jac = Matrix6xX::zeros(7);
        dynamics::frame_jacobian(&m, &data, tip, &mut jac);
        // (b) virtual work by central differences: τ_i = F·∂p/∂q_i + m·ω_i.
        let h = 1e-6;
        for i in 0..7 {
            let jt = force.dot(&jac.fixed_view::<3, 1>(0, i))
                + moment.dot(&jac.fixed_view::<3, 1>(3, i));
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let (xp, xm) = (tip_pose(&m, &mut data, &qp), tip_pose(&m, &mut data, &qm));
            let dp = (xp.translation.vector - xm.translation.vector) / (2.0 * h);
            let omega = (xp.rotation * xm.rotation.inverse()).scaled_axis() / (2.0 * h);
            let fd = force.dot(&dp) + moment.dot(&omega);
            assert!(
                (tau[i] - jt).abs() < 1e-9,
                "joint {i}: plant {}, J^T w {jt}",
                tau[i]
            );
            assert!(
                (tau[i] - fd).abs() < 1e-6,
                "joint {i}: plant {}, virtual work {fd}",
                tau[i]
            );
        }
    }
}

#[test]
fn tip_force_accelerates_like_the_equivalent_joint_torque() {
    let mut m = model();
    m.set_gravity(Vector3::zeros());
    let tip = m.frame_id("instrument_tip").unwrap();
    let mut data = Data::new(&m);
    dynamics::forward_kinematics(&m, &mut data, &Q0);
    let mut jac = Matrix6xX::zeros(7);
    dynamics::frame_jacobian(&m, &data, tip, &mut jac);
    let force = Vector3::new(0.0, 4.0, -6.0);
    let tau_eq: Vec<f64> = (0..7)
        .map(|i| force.dot(&jac.fixed_view::<3, 1>(0, i)))
        .collect();
    let qdd = dynamics::aba(&m, &mut data, &Q0, &[0.0; 7], &tau_eq).clone();

    let mut p = Plant::new(m, PlantConfig::default()).unwrap();
    p.reset(&Q0, &[0.0; 7]).unwrap();
    let dt = 1e-6;
    let w = Wrench {
        frame: tip,
        force,
        torque: Vector3::zeros(),
    };
    p.step(&[0.0; 7], dt, &[w]).unwrap();
    for i in 0..7 {
        let a = p.qd()[i] / dt;
        assert!(
            (a - qdd[i]).abs() <= 1e-5 * qdd[i].abs().max(1.0),
            "joint {i}: plant {a}, aba(J^T F) {}",
            qdd[i]
        );
    }
}

#[test]
fn energy_balance_with_actuators_disturbance_and_damping() {
    let m = damped_model(0.2);
    let tip = m.frame_id("instrument_tip").unwrap();
    let mut p = Plant::new(m, PlantConfig::default()).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    let e0 = p.total_energy();
    let w = Wrench {
        frame: tip,
        force: Vector3::new(2.0, -1.0, 3.0),
        torque: Vector3::new(0.0, 0.1, 0.0),
    };
    for k in 0..1500 {
        let s = (k as f64 * 1e-3 * 3.0).sin();
        let tau = [5.0 * s, 20.0, -3.0, 10.0 * s, 1.0, 2.0, -0.5 * s];
        p.step(&tau, 1e-3, &[w]).unwrap();
    }
    let de = p.total_energy() - e0;
    let w_net = p.work_actuators() + p.work_external() - p.work_dissipated();
    assert!(p.work_external().abs() > 1e-3 && p.work_dissipated() > 1e-3);
    assert!(
        (de - w_net).abs() < 1e-6 * (1.0 + de.abs()),
        "ΔE = {de} J but W_act + W_ext - W_diss = {w_net} J"
    );
}

#[test]
fn gravity_compensated_brake_holds_and_damps() {
    let m = model();
    let mut p = Plant::new(m, PlantConfig::default()).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    p.set_brake(Some(&[10.0; 7])).unwrap();
    assert!(p.brake_engaged());
    let ke0 = p.kinetic_energy();
    for _ in 0..2000 {
        let g = p.gravity_torques().to_vec();
        p.step(&g, 1e-3, &[]).unwrap();
    }
    let ke = p.kinetic_energy();
    assert!(
        ke < 1e-4 * ke0,
        "kinetic energy {ke} J of {ke0} J left after 2 s of braking"
    );
    // The brake torque obeys the effort limits even for a huge damping.
    p.reset(&Q0, &[0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0]).unwrap();
    p.set_brake(Some(&[1000.0; 7])).unwrap();
    p.step(&[0.0; 7], 1e-6, &[]).unwrap();
    assert!(
        (p.applied_torque()[4] + 12.0).abs() < 1e-12,
        "{:?}",
        p.applied_torque()
    );
    p.set_brake(None).unwrap();
    assert!(!p.brake_engaged());
}

#[test]
fn bad_inputs_are_errors_and_leave_the_state_alone() {
    let mut p = Plant::new(model(), PlantConfig::default()).unwrap();
    p.reset(&Q0, &QD0).unwrap();
    let (q, qd) = (p.q().to_vec(), p.qd().to_vec());
    assert!(matches!(
        p.step(&[0.0; 6], 1e-3, &[]),
        Err(PlantError::Length {
            got: 6,
            expected: 7,
            ..
        })
    ));
    let mut nan = [0.0; 7];
    nan[3] = f64::NAN;
    assert!(matches!(
        p.step(&nan, 1e-3, &[]),
        Err(PlantError::NonFinite { index: 3, .. })
    ));
    assert!(matches!(
        p.step(&[0.0; 7], 0.0, &[]),
        Err(PlantError::TimeStep { .. })
    ));
    assert!(p.set_brake(Some(&[-1.0; 7])).is_err());
    assert!(p.reset(&[0.0; 8], &QD0).is_err());
    assert_eq!(p.q(), q.as_slice());
    assert_eq!(p.qd(), qd.as_slice());
    assert!(
        Plant::new(
            model(),
            PlantConfig {
                substeps: 0,
                ..PlantConfig::default()
            }
        )
        .is_err()
    );
}
