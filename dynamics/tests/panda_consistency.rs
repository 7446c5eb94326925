//! Cross-checks of the algorithms against each other and against finite differences on
//! the project's Panda + instrument model, at several random states.
#![allow(clippy::unwrap_used)]

mod common;

use common::{Rng, dv, panda, rel_err_mat, rel_err_vec, step, unit};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3xX, Matrix6xX, UnitQuaternion, Vector3};
use trocar_dynamics::*;

const STATES: u64 = 6;

fn states(model: &Model) -> Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let mut rng = Rng::new(7);
    (0..STATES)
        .map(|_| {
            let q = rng.config(model);
            let v = rng.vector(model.nv(), 2.0);
            let a = rng.vector(model.nv(), 5.0);
            (q, v, a)
        })
        .collect()
}

#[test]
fn model_has_the_expected_structure() {
    let model = panda();
    assert_eq!(model.name(), "panda_instrument");
    assert_eq!((model.nq(), model.nv()), (7, 7));
    assert_eq!(
        model.joint_names(),
        (1..=7)
            .map(|k| format!("panda_joint{k}"))
            .collect::<Vec<_>>()
    );
    let tip = model.frame_id("instrument_tip").unwrap();
    assert_eq!(model.frame_body(tip), BodyId(7));
    assert_eq!(
        model
            .frame_id("instrument_tip_joint")
            .map(|f| model.frame_body(f)),
        Some(BodyId(7))
    );
    // Tip at (0.377, 0, 0.042) in panda_link8, which is 0.107 along z of panda_link7.
    let local = model.frame_local(tip);
    assert!((local.translation.vector - Vector3::new(0.377, 0.0, 0.149)).norm() < 1e-12);
    let expect = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    assert!(
        (local.rotation.to_rotation_matrix().into_inner() - expect)
            .abs()
            .max()
            < 1e-12
    );
    // Link 7 carries link7 + link8 (massless) + instrument.
    assert!((model.body_mass(BodyId(7)) - (0.735522 + 0.3)).abs() < 1e-12);
    assert!((model.body_mass(BodyId(0)) - 0.629769).abs() < 1e-12);
    let moving: f64 = [
        4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522, 0.3,
    ]
    .iter()
    .sum();
    assert!((model.total_mass() - moving).abs() < 1e-12);
    assert_eq!(
        model.effort_limits().as_slice(),
        &[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    );
    assert_eq!(model.lower_limits()[3], -3.0718);
    assert_eq!(model.upper_limits()[5], 3.7525);
    assert_eq!(model.velocity_limits()[6], 2.61);
    assert!(model.damping().iter().all(|&d| d == 0.003));
    assert!(model.friction().iter().all(|&f| f == 0.0));
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let model = panda();
    let mut data = Data::new(&model);
    for (q, _, _) in states(&model) {
        let m = crba(&model, &mut data, &q).clone();
        assert_eq!(m, m.transpose());
        let eig = m.clone().symmetric_eigenvalues();
        assert!(eig.min() > 1e-4, "eigenvalues {eig}");
    }
}

#[test]
fn crba_columns_equal_rnea_of_unit_accelerations() {
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let zero = vec![0.0; n];
    for (q, _, _) in states(&model) {
        let m = crba(&model, &mut data, &q).clone();
        let g = rnea(&model, &mut data, &q, &zero, &zero).clone();
        for i in 0..n {
            let col = rnea(&model, &mut data, &q, &zero, &unit(n, i)) - &g;
            let err = rel_err_vec(&m.column(i).into_owned(), &col);
            assert!(err < 1e-12, "column {i}: {err}");
        }
        let gt = gravity_torques(&model, &mut data, &q).clone();
        assert!(rel_err_vec(&gt, &g) < 1e-13);
    }
}

#[test]
fn aba_inverts_rnea() {
    let model = panda();
    let mut data = Data::new(&model);
    for (q, v, a) in states(&model) {
        let tau = rnea(&model, &mut data, &q, &v, &a).clone();
        let qdd = aba(&model, &mut data, &q, &v, tau.as_slice()).clone();
        let err = rel_err_vec(&qdd, &dv(&a));
        assert!(err < 1e-10, "aba(rnea(a)) != a: {err}");
        // And against M^-1 (tau - C v - g) with the other algorithms.
        let m = crba(&model, &mut data, &q).clone();
        let nle = rnea(&model, &mut data, &q, &v, &[0.0; 7]).clone();
        let qdd2 = m.cholesky().unwrap().solve(&(&tau - nle));
        assert!(rel_err_vec(&qdd, &qdd2) < 1e-10);
    }
}

#[test]
fn coriolis_matrix_times_v_is_coriolis_vector() {
    let model = panda();
    let mut data = Data::new(&model);
    let zero = vec![0.0; 7];
    for (q, v, _) in states(&model) {
        let g = gravity_torques(&model, &mut data, &q).clone();
        let nle = rnea(&model, &mut data, &q, &v, &zero) - g;
        let cv = coriolis_vector(&model, &mut data, &q, &v).clone();
        assert!(rel_err_vec(&cv, &nle) < 1e-12);
        let c = coriolis_matrix(&model, &mut data, &q, &v).clone();
        let err = rel_err_vec(&(&c * dv(&v)), &cv);
        assert!(err < 1e-12, "C v != coriolis_vector: {err}");
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let model = panda();
    let mut data = Data::new(&model);
    let h = 1e-6;
    for (q, v, _) in states(&model) {
        let mp = crba(&model, &mut data, &step(&q, &v, h)).clone();
        let mm = crba(&model, &mut data, &step(&q, &v, -h)).clone();
        let mdot = (mp - mm) / (2.0 * h);
        let c = coriolis_matrix(&model, &mut data, &q, &v).clone();
        let n = &mdot - &c * 2.0;
        let skew_err = (&n + n.transpose()).abs().max() / mdot.abs().max();
        assert!(skew_err < 1e-7, "Mdot - 2C not skew: {skew_err}");
        // Equivalently Mdot = C + C^T.
        assert!(rel_err_mat(&(&c + c.transpose()), &mdot) < 1e-7);
    }
}

#[test]
fn coriolis_matrix_is_christoffel_consistent() {
    // C(q, v) w = C(q, w) v characterises the Christoffel form among the factorisations
    // with Mdot = C + C^T.
    let model = panda();
    let mut data = Data::new(&model);
    let mut rng = Rng::new(99);
    for (q, v, _) in states(&model) {
        let w = rng.vector(7, 1.5);
        let cv = coriolis_matrix(&model, &mut data, &q, &v) * dv(&w);
        let cw = coriolis_matrix(&model, &mut data, &q, &w) * dv(&v);
        assert!(rel_err_vec(&cv, &cw) < 1e-12);
    }
}

fn position(data: &Data, f: FrameId) -> Vector3<f64> {
    data.frame_placement(f).translation.vector
}

fn rotation(data: &Data, f: FrameId) -> UnitQuaternion<f64> {
    data.frame_placement(f).rotation
}

/// World angular displacement taking `rm` to `rp` (small angles: twice the vector part of
/// the relative quaternion, accurate to third order, unlike an acos-based angle).
fn angle_between(rp: &UnitQuaternion<f64>, rm: &UnitQuaternion<f64>) -> Vector3<f64> {
    let d = rp * rm.inverse();
    d.imag() * (2.0 * d.w.signum())
}

#[test]
fn frame_jacobians_match_finite_differences_of_kinematics() {
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let h = 1e-6;
    let names = [
        "instrument_tip",
        "instrument",
        "panda_link4",
        "panda_joint6",
        "panda_link8",
        "panda_link0",
    ];
    for (q, _, _) in states(&model) {
        for name in names {
            let f = model.frame_id(name).unwrap();
            forward_kinematics(&model, &mut data, &q);
            let mut jac = Matrix6xX::zeros(n);
            frame_jacobian(&model, &data, f, &mut jac);
            let mut fd = Matrix6xX::zeros(n);
            for i in 0..n {
                forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), h));
                let (pp, rp) = (position(&data, f), rotation(&data, f));
                forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), -h));
                let (pm, rm) = (position(&data, f), rotation(&data, f));
                let lin = (pp - pm) / (2.0 * h);
                let ang = angle_between(&rp, &rm) / (2.0 * h);
                fd.column_mut(i)
                    .copy_from_slice(&[lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]);
            }
            let err = (&jac - &fd).abs().max();
            assert!(err < 1e-8, "{name}: |J - FD| = {err}");
        }
    }
}

#[test]
fn point_jacobian_and_frame_velocity_match() {
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let h = 1e-6;
    let f = model.frame_id("instrument").unwrap();
    let point = Vector3::new(0.01, -0.02, 0.2);
    for (q, v, _) in states(&model) {
        forward_kinematics_velocity(&model, &mut data, &q, &v);
        let mut jp = Matrix3xX::zeros(n);
        point_jacobian(&model, &data, f, &point, &mut jp);
        let mut jf = Matrix6xX::zeros(n);
        frame_jacobian(&model, &data, f, &mut jf);
        // Frame velocity = J v.
        let vel = data.frame_velocity(f);
        assert!((vel - &jf * dv(&v)).abs().max() < 1e-12);
        // Point Jacobian = FD of the point's world position.
        let world = |data: &Data| data.frame_placement(f) * nalgebra::Point3::from(point);
        for i in 0..n {
            forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), h));
            let pp = world(&data);
            forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), -h));
            let pm = world(&data);
            let fd = (pp - pm) / (2.0 * h);
            assert!((jp.column(i) - fd).abs().max() < 1e-8);
        }
    }
}

#[test]
fn jdot_qd_matches_finite_difference_of_jacobian_along_v() {
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let h = 1e-6;
    for name in ["instrument_tip", "panda_link5"] {
        let f = model.frame_id(name).unwrap();
        for (q, v, _) in states(&model) {
            let jac_at = |data: &mut Data, q: &[f64]| {
                forward_kinematics(&model, data, q);
                let mut j = Matrix6xX::zeros(n);
                frame_jacobian(&model, data, f, &mut j);
                j
            };
            let jp = jac_at(&mut data, &step(&q, &v, h));
            let jm = jac_at(&mut data, &step(&q, &v, -h));
            let fd = (jp - jm) / (2.0 * h) * dv(&v);
            forward_kinematics_velocity(&model, &mut data, &q, &v);
            let jdv = frame_jdot_qd(&model, &data, f);
            let err = (jdv - fd).abs().max() / fd.abs().max().max(1.0);
            assert!(err < 1e-7, "{name}: {err}");
        }
    }
}

#[test]
fn energies_match_mass_matrix_and_gravity() {
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    let h = 1e-6;
    for (q, v, _) in states(&model) {
        let m = crba(&model, &mut data, &q).clone();
        let ke = kinetic_energy(&model, &mut data, &q, &v);
        let vv = dv(&v);
        let expect = 0.5 * vv.dot(&(&m * &vv));
        assert!((ke - expect).abs() < 1e-12 * expect.abs().max(1.0));
        let g = gravity_torques(&model, &mut data, &q).clone();
        let grad = DVector::from_iterator(
            n,
            (0..n).map(|i| {
                let ep = potential_energy(&model, &mut data, &step(&q, &unit(n, i), h));
                let em = potential_energy(&model, &mut data, &step(&q, &unit(n, i), -h));
                (ep - em) / (2.0 * h)
            }),
        );
        let err = (&grad - &g).abs().max();
        assert!(err < 1e-6, "dV/dq != g: {err}");
    }
}

#[test]
fn center_of_mass_matches_body_placements() {
    let model = panda();
    let mut data = Data::new(&model);
    for (q, _, _) in states(&model) {
        let com = center_of_mass(&model, &mut data, &q);
        forward_kinematics(&model, &mut data, &q);
        let mut sum = Vector3::zeros();
        for b in 1..model.nbodies() {
            let c =
                data.body_placement(BodyId(b)) * nalgebra::Point3::from(model.body_com(BodyId(b)));
            sum += c.coords * model.body_mass(BodyId(b));
        }
        assert!((com - sum / model.total_mass()).norm() < 1e-13);
        // Potential energy = M g_z-height of the centre of mass.
        let pe = potential_energy(&model, &mut data, &q);
        assert!((pe + model.total_mass() * model.gravity().dot(&com)).abs() < 1e-12);
    }
}

#[test]
fn gravity_direction_follows_set_gravity() {
    let mut model = panda();
    let q = Rng::new(3).config(&model);
    let mut data = Data::new(&model);
    let g1 = gravity_torques(&model, &mut data, &q).clone();
    model.set_gravity(Vector3::new(0.0, 0.0, -2.0 * 9.81));
    let g2 = gravity_torques(&model, &mut data, &q).clone();
    assert!(rel_err_vec(&g2, &(g1 * 2.0)) < 1e-14);
    model.set_gravity(Vector3::zeros());
    assert!(gravity_torques(&model, &mut data, &q).abs().max() == 0.0);
}

#[test]
fn mass_matrix_matches_jacobian_sum() {
    // M = sum_b J_b^T I_b J_b with body-origin Jacobians: an independent route to M.
    let model = panda();
    let mut data = Data::new(&model);
    let n = model.nv();
    for (q, _, _) in states(&model) {
        let m = crba(&model, &mut data, &q).clone();
        forward_kinematics(&model, &mut data, &q);
        let mut sum = DMatrix::zeros(n, n);
        for name in (1..=7).map(|k| format!("panda_link{k}")) {
            let f = model.frame_id(&name).unwrap();
            let b = model.frame_body(f);
            let mut j = Matrix6xX::zeros(n);
            frame_jacobian(&model, &data, f, &mut j);
            let rot = data
                .frame_placement(f)
                .rotation
                .to_rotation_matrix()
                .into_inner();
            // Spatial inertia about the body origin, world-aligned, from the URDF numbers.
            let (mass, c_body, ic_body) = body_inertia_by_hand(b);
            let c = rot * c_body;
            let ic = rot * ic_body * rot.transpose();
            let sc = c.cross_matrix();
            let mut i6 = nalgebra::Matrix6::zeros();
            i6.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(Matrix3::identity() * mass));
            i6.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-sc * mass));
            i6.fixed_view_mut::<3, 3>(3, 0).copy_from(&(sc * mass));
            i6.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(ic - sc * sc * mass));
            sum += j.transpose() * i6 * &j;
        }
        assert!(rel_err_mat(&sum, &m) < 1e-12);
    }
}

/// Mass, centre of mass and inertia about it of a body, from the URDF numbers by hand
/// (Panda inertial frames have rpy 0; body 7 merges link7, link8 (massless) and the
/// instrument).
fn body_inertia_by_hand(b: BodyId) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let sym = |xx: f64, xy: f64, xz: f64, yy: f64, yz: f64, zz: f64| {
        Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
    };
    let links = [
        sym(0.70337, -0.000139, 0.006772, 0.70661, 0.019169, 0.009117),
        sym(0.007962, -0.003925, 0.010254, 0.02811, 0.000704, 0.025995),
        sym(0.037242, -0.004761, -0.011396, 0.036155, -0.012805, 0.01083),
        sym(0.025853, 0.007796, -0.001332, 0.019552, 0.008641, 0.028323),
        sym(0.035549, -0.002117, -0.004037, 0.029474, 0.000229, 0.008627),
        sym(0.001964, 0.000109, -0.001158, 0.004354, 0.000341, 0.005433),
        sym(
            0.012516, -0.000428, -0.001196, 0.010027, -0.000741, 0.004815,
        ),
    ];
    let masses = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555];
    let coms = [
        Vector3::new(0.003875, 0.002081, -0.04762),
        Vector3::new(-0.003141, -0.02872, 0.003495),
        Vector3::new(2.7518e-02, 3.9252e-02, -6.6502e-02),
        Vector3::new(-5.317e-02, 1.04419e-01, 2.7454e-02),
        Vector3::new(-1.1953e-02, 4.1065e-02, -3.8437e-02),
        Vector3::new(6.0149e-02, -1.4117e-02, -1.0517e-02),
    ];
    if b.0 < 7 {
        return (masses[b.0 - 1], coms[b.0 - 1], links[b.0 - 1]);
    }
    // Body 7: parallel-axis combination of link7 and the instrument.
    let (m7, c7) = (0.735522, Vector3::new(1.0517e-02, -4.252e-03, 6.1597e-02));
    let r = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    let (mi, ci) = (
        0.3,
        Vector3::new(0.042, 0.0, 0.149) + r * Vector3::new(0.0, 0.0, 0.1675),
    );
    let ii =
        r * Matrix3::from_diagonal(&Vector3::new(0.0028056, 0.0028056, 0.0000024)) * r.transpose();
    let c = (c7 * m7 + ci * mi) / (m7 + mi);
    let shift = |m: f64, d: Vector3<f64>| (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * m;
    (
        m7 + mi,
        c,
        links[6] + shift(m7, c7 - c) + ii + shift(mi, ci - c),
    )
}
