//! Controller behaviour on the Panda: torques against energy gradients, gravity
//! compensation against the forward dynamics, input validation, activation, captures,
//! gains, extension initialisation, condition number, and a closed loop through `tick`.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, Vector3};
use trocar_dynamics::{self as dynamics, Data};
use trocar_mechanism::pose::task;
use trocar_mechanism::{
    Controller, GainSet, Mechanism, MechanismConfig, PoseSolver, Reference, ReferenceSource,
    TickError, TickInput,
};

fn controller(name: &str) -> (Arc<Mechanism>, Controller) {
    let mech = common::mechanism(name);
    let gains = GainSet::default_for(&mech).unwrap();
    let ctl = Controller::new(mech.clone(), &gains).unwrap();
    (mech, ctl)
}

/// At zero velocity the mechanism's torque is minus the gradient of its spring energy,
/// `tau = -dE/dq`, `u_c = -dE/dq_c` (checked by finite differences of the energy).
#[test]
fn forces_are_minus_energy_gradient() {
    let centre = common::centre_pose(&common::mechanism("virtual_instrument"));
    for name in trocar_mechanism::preset_names() {
        let (mech, mut ctl) = controller(name);
        let (nq, n) = (mech.n_joints(), mech.n_extension());
        let mut rng = common::Lcg(9);
        let q: Vec<f64> = (0..nq).map(|j| centre.q_e[j] + 0.1 * rng.next()).collect();
        let zero = vec![0.0; nq];
        let r = Reference::fixed(task::centre_tip() + Vector3::new(0.01, -0.02, 0.015));
        ctl.activate(&centre.q_e.as_slice()[..nq], &zero, &r)
            .unwrap();
        let qc: Vec<f64> = match n {
            1 => vec![0.2],
            3 => vec![0.05, 0.3, 0.18],
            _ => vec![],
        };
        let zc = vec![0.0; n];
        let out = *ctl.evaluate(&q, &zero, &qc, &zc, &r, 0.0).unwrap();
        let energy = |ctl: &mut Controller, q: &[f64], qc: &[f64]| {
            ctl.evaluate(q, &zero, qc, &zc, &r, 0.0)
                .unwrap()
                .spring_energy
        };
        let h = 1e-6;
        for j in 0..nq {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let grad = (energy(&mut ctl, &qp, &qc) - energy(&mut ctl, &qm, &qc)) / (2.0 * h);
            let tau_mech = out.tau[j] - out.tau_gravity[j];
            assert!(
                (tau_mech + grad).abs() < 1e-5 * (1.0 + grad.abs()),
                "{name}: tau[{j}] = {tau_mech}, -dE/dq = {}",
                -grad
            );
        }
        if n > 0 {
            let lin = PoseSolver::new(mech.clone())
                .linearize(&[q.clone(), qc.clone()].concat())
                .unwrap();
            let mc = lin.m_e.view((nq, nq), (n, n)).clone_owned();
            let u = &mc * DVector::from_column_slice(&out.ext_qdd[..n]); // qd_c = 0: M_c qdd_c = u_c
            for e in 0..n {
                let (mut cp, mut cm) = (qc.clone(), qc.clone());
                cp[e] += h;
                cm[e] -= h;
                let grad = (energy(&mut ctl, &q, &cp) - energy(&mut ctl, &q, &cm)) / (2.0 * h);
                assert!(
                    (u[e] + grad).abs() < 1e-5 * (1.0 + grad.abs()),
                    "{name}: u_c[{e}] = {}, -dE/dq_c = {}",
                    u[e],
                    -grad
                );
            }
        }
    }
}

/// At a relaxed pose at rest the command is pure gravity compensation: the forward
/// dynamics (ABA) of the plant with gravity then gives zero acceleration.
#[test]
fn gravity_compensation_holds_the_robot() {
    for name in ["prismatic_extension", "virtual_instrument"] {
        let (mech, mut ctl) = controller(name);
        let pose = common::centre_pose(&mech);
        let q = &pose.q_e.as_slice()[..7];
        let zero = [0.0; 7];
        let r = Reference::fixed(task::centre_tip());
        ctl.activate(q, &zero, &r).unwrap();
        let out = *ctl.tick(q, &zero, &r, 0.0, 1e-3).unwrap();
        let robot = mech.robot();
        let mut data = Data::new(robot);
        let qdd = dynamics::aba(robot, &mut data, q, &zero, out.tau()).clone();
        assert!(qdd.amax() < 1e-6, "{name}: qdd = {qdd:?}");
        assert!(
            out.tau_gravity.iter().any(|&g| g.abs() > 1.0),
            "gravity is not negligible"
        );
        // and without compensation the robot would fall
        let qdd0 = dynamics::aba(robot, &mut data, q, &zero, &[0.0; 7]).clone();
        assert!(qdd0.amax() > 1.0);
    }
}

#[test]
fn rejects_bad_input_without_changing_state() {
    let (mech, mut ctl) = controller("prismatic_extension");
    let pose = common::centre_pose(&mech);
    let q: Vec<f64> = pose.q_e.as_slice()[..7].to_vec();
    let qd = vec![0.1; 7];
    let r = Reference::fixed(task::centre_tip());
    assert_eq!(
        ctl.tick(&q, &qd, &r, 0.0, 1e-3).unwrap_err(),
        TickError::NotActivated
    );
    ctl.activate(&q, &qd, &r).unwrap();
    ctl.tick(&q, &qd, &r, 0.0, 1e-3).unwrap();
    let before = (
        ctl.extension_state().0.to_vec(),
        ctl.extension_state().1.to_vec(),
        *ctl.output(),
    );
    let mut bad = q.clone();
    bad[2] = f64::NAN;
    assert_eq!(
        ctl.tick(&bad, &qd, &r, 0.0, 1e-3).unwrap_err(),
        TickError::NonFiniteInput {
            input: TickInput::Q,
            index: 2
        }
    );
    let mut badv = qd.clone();
    badv[6] = f64::INFINITY;
    assert_eq!(
        ctl.tick(&q, &badv, &r, 0.0, 1e-3).unwrap_err(),
        TickError::NonFiniteInput {
            input: TickInput::Qd,
            index: 6
        }
    );
    let badr = Reference {
        position: Vector3::new(0.0, f64::NAN, 0.0),
        velocity: Vector3::zeros(),
    };
    assert!(matches!(
        ctl.tick(&q, &qd, &badr, 0.0, 1e-3),
        Err(TickError::NonFiniteInput {
            input: TickInput::ReferencePosition,
            index: 1
        })
    ));
    assert_eq!(
        ctl.tick(&q, &qd, &r, 0.0, 0.0).unwrap_err(),
        TickError::BadTimeStep(0.0)
    );
    assert!(matches!(
        ctl.tick(&q[..6], &qd, &r, 0.0, 1e-3),
        Err(TickError::Length {
            input: TickInput::Q,
            got: 6,
            expected: 7
        })
    ));
    assert!(ctl.set_extension_state(&[f64::NAN], &[0.0]).is_err());
    let after = (
        ctl.extension_state().0.to_vec(),
        ctl.extension_state().1.to_vec(),
        *ctl.output(),
    );
    assert_eq!(before, after);
    // A diverged extension state from outside is reported, not propagated.
    ctl.set_extension_state(&[1e300], &[1e300]).unwrap();
    assert!(ctl.tick(&q, &qd, &r, 0.0, 1e-3).is_err());
}

#[test]
fn joint_hold_captures_rest_angles() {
    let (mech, mut ctl) = controller("joint_hold");
    let q0: Vec<f64> = task::PANDA_CENTRE_SEED.to_vec();
    let zero = vec![0.0; 7];
    let r = Reference::default();
    ctl.activate(&q0, &zero, &r).unwrap();
    let out = *ctl.tick(&q0, &zero, &r, 0.0, 1e-3).unwrap();
    assert!(out.z().iter().all(|z| z.abs() < 1e-15));
    let mut q = q0.clone();
    q[3] += 0.01;
    let out = *ctl.tick(&q, &zero, &r, 0.0, 1e-3).unwrap();
    let k = ctl.stiffness()[3];
    let tau_mech: Vec<f64> = (0..7).map(|j| out.tau[j] - out.tau_gravity[j]).collect();
    assert!((tau_mech[3] + k * 0.01).abs() < 1e-12, "{tau_mech:?}");
    assert!(
        tau_mech
            .iter()
            .enumerate()
            .all(|(j, t)| j == 3 || *t == 0.0)
    );
    assert_eq!(mech.n_springs(), 7);
}

#[test]
fn reference_sources() {
    // capture: the tip where it is at activation
    let mut cfg: MechanismConfig = trocar_mechanism::preset("cartesian_impedance").unwrap();
    cfg.parameters.reference = ReferenceSource::Capture;
    let mech = Arc::new(Mechanism::from_config(&cfg, common::panda(), "capture.toml").unwrap());
    let mut ctl = Controller::new(mech.clone(), &GainSet::default_for(&mech).unwrap()).unwrap();
    let q = task::PANDA_CENTRE_SEED;
    let zero = [0.0; 7];
    let ignored = Reference::fixed(Vector3::new(9.0, 9.0, 9.0));
    ctl.activate(&q, &zero, &ignored).unwrap();
    let out = *ctl.tick(&q, &zero, &ignored, 0.0, 1e-3).unwrap();
    assert!(out.z().iter().all(|z| z.abs() < 1e-12), "{:?}", out.z());
    // fixed: the configured point, whatever the input
    cfg.parameters.reference = ReferenceSource::Fixed;
    cfg.parameters.reference_position = Some([0.45, 0.0, 0.15]);
    let mech = Arc::new(Mechanism::from_config(&cfg, common::panda(), "fixed.toml").unwrap());
    let mut ctl = Controller::new(mech.clone(), &GainSet::default_for(&mech).unwrap()).unwrap();
    ctl.activate(&q, &zero, &ignored).unwrap();
    let out = *ctl.tick(&q, &zero, &ignored, 0.0, 1e-3).unwrap();
    let tip = ctl.tip_position();
    for a in 0..3 {
        assert!((out.z[a] - (tip[a] - [0.45, 0.0, 0.15][a])).abs() < 1e-12);
    }
}

/// Dampers act on the relative velocity tip - reference: a reference moving with the tip
/// gives no damper force.
#[test]
fn dampers_see_relative_velocity() {
    let (mech, mut ctl) = controller("cartesian_impedance");
    let q = task::PANDA_CENTRE_SEED;
    let qd = [0.1, -0.2, 0.05, 0.1, 0.3, -0.1, 0.2];
    let zero = [0.0; 7];
    let r0 = Reference::default();
    ctl.activate(&q, &zero, &r0).unwrap();
    let mut solver = PoseSolver::new(mech.clone());
    let lin = solver.linearize(&q).unwrap();
    let v_tip = lin.j_d.rows(0, 3) * DVector::from_column_slice(&qd);
    let r = Reference {
        position: Vector3::new(0.4, 0.0, 0.2),
        velocity: Vector3::new(v_tip[0], v_tip[1], v_tip[2]),
    };
    let out = *ctl.tick(&q, &qd, &r, 0.0, 1e-3).unwrap();
    assert!(
        out.damper_force[..3].iter().all(|f| f.abs() < 1e-9),
        "{:?}",
        &out.damper_force[..3]
    );
    assert!(out.zdot().iter().all(|v| v.abs() < 1e-12));
    let still = Reference::fixed(r.position);
    let out = *ctl.tick(&q, &qd, &still, 0.0, 1e-3).unwrap();
    assert!(out.damper_force[..3].iter().any(|f| f.abs() > 0.1));
}

#[test]
fn set_gains_checks_mechanism_and_copies() {
    let (mech, mut ctl) = controller("prismatic_extension");
    let vi = common::mechanism("virtual_instrument");
    let vi_gains = GainSet::default_for(&vi).unwrap();
    assert!(matches!(
        ctl.set_gains(&vi_gains),
        Err(TickError::GainMismatch { .. })
    ));
    let q = task::PANDA_CENTRE_SEED;
    let zero = [0.0; 7];
    let r = Reference::fixed(task::centre_tip());
    ctl.activate(&q, &zero, &r).unwrap();
    let (qc, qdc) = (
        ctl.extension_state().0.to_vec(),
        ctl.extension_state().1.to_vec(),
    );
    let f1 = ctl
        .evaluate(&q, &zero, &qc, &qdc, &r, 0.0)
        .unwrap()
        .spring_force;
    let base = GainSet::default_for(&mech).unwrap();
    let doubled: Vec<f64> = base.k().iter().map(|k| 2.0 * k).collect();
    let g2 = GainSet::from_values(&mech, &doubled, base.c(), "doubled").unwrap();
    ctl.set_gains(&g2).unwrap();
    let f2 = ctl
        .evaluate(&q, &zero, &qc, &qdc, &r, 0.0)
        .unwrap()
        .spring_force;
    for i in 0..mech.n_springs() {
        assert!((f2[i] - 2.0 * f1[i]).abs() <= 1e-12 * f1[i].abs().max(1.0));
    }
    assert_eq!(ctl.stiffness(), &doubled[..]);
}

/// Slider start: the RCM projected on the shaft line (closed form), velocity with no
/// component of the slider end's relative velocity along the shaft.
#[test]
fn slider_initialisation_projects_rcm_on_shaft() {
    let (mech, mut ctl) = controller("prismatic_extension");
    let q = [2.0, 0.6, -1.9, -2.0, -0.6, 1.1, -0.9]; // shaft does not pass through the RCM
    let qd = [0.2, -0.1, 0.3, 0.1, -0.2, 0.25, 0.1];
    let r = Reference::fixed(task::centre_tip());
    ctl.activate(&q, &qd, &r).unwrap();
    let robot = mech.robot();
    let mut data = Data::new(robot);
    dynamics::forward_kinematics(robot, &mut data, &q);
    let base = data
        .frame_placement(robot.frame_id("instrument_base").unwrap())
        .translation
        .vector;
    let tip = data
        .frame_placement(robot.frame_id("instrument_tip").unwrap())
        .translation
        .vector;
    let axis = (tip - base).normalize();
    let expected = (mech.rcm() - base).dot(&axis);
    let (qc, qdc) = ctl.extension_state();
    assert!((qc[0] - expected).abs() < 1e-12, "{} vs {expected}", qc[0]);
    let (qc, qdc) = (qc.to_vec(), qdc.to_vec());
    let out = *ctl.evaluate(&q, &qd, &qc, &qdc, &r, 0.0).unwrap();
    let i = mech.spring_index("rcm_x").unwrap();
    let v = Vector3::new(out.zdot[i], out.zdot[i + 1], out.zdot[i + 2]);
    assert!(
        v.dot(&axis).abs() < 1e-12,
        "relative velocity along the shaft: {}",
        v.dot(&axis)
    );
    assert!(v.norm() > 1e-3, "the robot moves the shaft sideways");
}

/// Virtual instrument start at a pose through the RCM: every instrument spring relaxed, and
/// the same virtual state as the pose solver's independent solution.
#[test]
fn virtual_instrument_initialisation_relaxes_springs() {
    let (mech, mut ctl) = controller("virtual_instrument");
    let pose = common::centre_pose(&mech);
    let q = &pose.q_e.as_slice()[..7];
    let zero = [0.0; 7];
    let r = Reference::fixed(task::centre_tip());
    ctl.activate(q, &zero, &r).unwrap();
    let (qc, _) = ctl.extension_state();
    for e in 0..3 {
        assert!(
            (qc[e] - pose.q_e[7 + e]).abs() < 1e-8,
            "{qc:?} vs {:?}",
            &pose.q_e.as_slice()[7..]
        );
    }
    let out = *ctl.tick(q, &zero, &r, 0.0, 1e-3).unwrap();
    for i in 5..10 {
        assert!(
            out.z[i].abs() < 1e-9 && out.spring_force[i].abs() < 1e-6,
            "{}: z = {}",
            mech.spring_name(i),
            out.z[i]
        );
    }
    // Velocity: least squares optimality J_cc^T zdot = 0 on the instrument rows.
    let qd = [0.2, -0.1, 0.3, 0.1, -0.2, 0.25, 0.1];
    ctl.initialize_extension(q, &qd, &r).unwrap();
    let (qc, qdc) = (
        ctl.extension_state().0.to_vec(),
        ctl.extension_state().1.to_vec(),
    );
    ctl.evaluate(q, &qd, &qc, &qdc, &r, 0.0).unwrap();
    let jc = ctl.jacobian().clone();
    let zdot = ctl.output().zdot;
    for e in 0..3 {
        let g: f64 = (5..10).map(|i| jc[(i, 7 + e)] * zdot[i]).sum();
        assert!(g.abs() < 1e-10, "normal equation {e}: {g}");
    }
}

#[test]
fn condition_number_matches_svd() {
    for name in [
        "prismatic_extension",
        "virtual_instrument",
        "cartesian_impedance",
    ] {
        let (_, mut ctl) = controller(name);
        let q = task::PANDA_CENTRE_SEED;
        let zero = [0.0; 7];
        let r = Reference::fixed(task::centre_tip());
        ctl.activate(&q, &zero, &r).unwrap();
        ctl.tick(&q, &zero, &r, 0.0, 1e-3).unwrap();
        let j: DMatrix<f64> = ctl.jacobian().clone();
        let sv = j.svd(false, false).singular_values;
        let expected = sv.max() / sv.min();
        let got = ctl.jacobian_condition();
        assert!(
            (got - expected).abs() < 1e-8 * expected,
            "{name}: {got} vs {expected}"
        );
    }
}

/// Closed loop through `tick` (extension integrated by the controller) with an RK4 plant
/// stepped at the tick period, 10 kHz: the robot settles at the relaxed pose.
#[test]
fn closed_loop_tick_settles() {
    for (name, gains) in [
        ("prismatic_extension", "paper_pe_w20"),
        ("virtual_instrument", "paper_vi_w20"),
    ] {
        let mech = common::mechanism(name);
        let pose = common::centre_pose(&mech);
        let mut ctl =
            Controller::new(mech.clone(), &GainSet::preset(&mech, gains).unwrap()).unwrap();
        let robot = mech.robot().clone();
        let mut data = Data::new(&robot);
        let r = Reference::fixed(task::centre_tip());
        let mut q: Vec<f64> = pose.q_e.as_slice()[..7].iter().map(|x| x + 0.02).collect();
        let mut qd = vec![0.0; 7];
        ctl.activate(&q, &qd, &r).unwrap();
        let dt = 1e-4;
        let mut e_first = None;
        for k in 0..20000 {
            let out = *ctl.tick(&q, &qd, &r, k as f64 * dt, dt).unwrap();
            let e = out.stored_energy + dynamics::kinetic_energy(&robot, &mut data, &q, &qd);
            e_first.get_or_insert(e);
            let tau = out.tau;
            // RK4 of the plant with the torque held over the step.
            let mut f =
                |q: &[f64], v: &[f64]| dynamics::aba(&robot, &mut data, q, v, &tau[..7]).clone();
            let a1 = f(&q, &qd);
            let q2: Vec<f64> = (0..7).map(|j| q[j] + 0.5 * dt * qd[j]).collect();
            let v2: Vec<f64> = (0..7).map(|j| qd[j] + 0.5 * dt * a1[j]).collect();
            let a2 = f(&q2, &v2);
            let q3: Vec<f64> = (0..7).map(|j| q[j] + 0.5 * dt * v2[j]).collect();
            let v3: Vec<f64> = (0..7).map(|j| qd[j] + 0.5 * dt * a2[j]).collect();
            let a3 = f(&q3, &v3);
            let q4: Vec<f64> = (0..7).map(|j| q[j] + dt * v3[j]).collect();
            let v4: Vec<f64> = (0..7).map(|j| qd[j] + dt * a3[j]).collect();
            let a4 = f(&q4, &v4);
            for j in 0..7 {
                q[j] += dt / 6.0 * (qd[j] + 2.0 * v2[j] + 2.0 * v3[j] + v4[j]);
                qd[j] += dt / 6.0 * (a1[j] + 2.0 * a2[j] + 2.0 * a3[j] + a4[j]);
            }
        }
        let out = *ctl.tick(&q, &qd, &r, 2.0, dt).unwrap();
        let e_end = out.stored_energy + dynamics::kinetic_energy(&robot, &mut data, &q, &qd);
        eprintln!(
            "{name}: closed loop energy {:.4e} J -> {e_end:.4e} J, tip error {:?}",
            e_first.unwrap(),
            &out.z[..3]
        );
        assert!(
            e_end < 1e-3 * e_first.unwrap(),
            "{name}: energy {} -> {e_end}",
            e_first.unwrap()
        );
        // tip and RCM constraint recovered (J2/J4 springs are weak, so only the task rows)
        assert!(
            out.z[..3].iter().all(|z| z.abs() < 1e-3),
            "{name}: tip error {:?}",
            &out.z[..3]
        );
    }
}
