//! Closed-form checks: a planar two-link arm (revolute) and a cart-pole (prismatic +
//! revolute), compared with their textbook M, C, g, kinematics and energies.
#![allow(clippy::unwrap_used)]

mod common;

use common::{Rng, dv};
use nalgebra::{DMatrix, Matrix6xX, Vector3};
use trocar_dynamics::*;

// Planar arm: link 1 (m1, lc1, I1 about its com), link 2 built from two links fixed
// together (so merging and the inertial rpy are exercised), tip frame at l2.
const L1: f64 = 0.7;
const L2: f64 = 0.6;
const M1: f64 = 2.0;
const LC1: f64 = 0.3;
const I1: f64 = 0.15;
const MA: f64 = 1.0;
const XA: f64 = 0.2;
const IA: f64 = 0.04;
const MB: f64 = 0.5;
const DB: f64 = 0.35; // fixed joint offset of part B along link 2 x
const XB: f64 = 0.1; // com of part B along its own x
const IBYY: f64 = 0.02;
const IBZZ: f64 = 0.03;
const RB: f64 = 0.4; // inertial rpy roll of part B

fn planar_urdf() -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="planar2">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="{LC1} 0 0"/><mass value="{M1}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.16" iyz="0" izz="{I1}"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="{XA} 0 0"/><mass value="{MA}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.045" iyz="0" izz="{IA}"/></inertial>
  </link>
  <link name="link2b">
    <inertial><origin xyz="{XB} 0 0" rpy="{RB} 0 0"/><mass value="{MB}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="{IBYY}" iyz="0" izz="{IBZZ}"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="link1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
  <joint name="elbow" type="continuous">
    <origin xyz="{L1} 0 0"/><parent link="link1"/><child link="link2"/><axis xyz="0 0 2"/>
    <dynamics damping="0.5" friction="0.1"/>
  </joint>
  <joint name="elbow_b" type="fixed">
    <origin xyz="{DB} 0 0" rpy="1.5707963267948966 0 0"/><parent link="link2"/><child link="link2b"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <origin xyz="{L2} 0 0"/><parent link="link2"/><child link="tip"/>
  </joint>
</robot>"#
    )
}

struct Planar {
    m2: f64,
    lc2: f64,
    i2: f64,
}

fn planar_params() -> Planar {
    let m2 = MA + MB;
    let xb = DB + XB;
    let lc2 = (MA * XA + MB * xb) / m2;
    // Part B's inertia about link 2's z is its inertial-frame yy after the roll RB.
    let ib = IBYY * RB.cos().powi(2) + IBZZ * RB.sin().powi(2);
    let i2 = IA + MA * (XA - lc2).powi(2) + ib + MB * (xb - lc2).powi(2);
    Planar { m2, lc2, i2 }
}

const G: f64 = 9.81;

fn planar_model() -> Model {
    let mut model = Model::from_urdf_str(&planar_urdf()).unwrap();
    model.set_gravity(Vector3::new(0.0, -G, 0.0));
    model
}

/// Textbook M, C (Christoffel form) and g of the planar arm.
fn planar_closed_form(q: &[f64], v: &[f64]) -> (DMatrix<f64>, DMatrix<f64>, Vec<f64>) {
    let Planar { m2, lc2, i2 } = planar_params();
    let (c2, s2) = (q[1].cos(), q[1].sin());
    let m11 = I1 + i2 + M1 * LC1 * LC1 + m2 * (L1 * L1 + lc2 * lc2 + 2.0 * L1 * lc2 * c2);
    let m12 = i2 + m2 * (lc2 * lc2 + L1 * lc2 * c2);
    let m22 = i2 + m2 * lc2 * lc2;
    let h = -m2 * L1 * lc2 * s2;
    let m = DMatrix::from_row_slice(2, 2, &[m11, m12, m12, m22]);
    let c = DMatrix::from_row_slice(2, 2, &[h * v[1], h * (v[0] + v[1]), -h * v[0], 0.0]);
    let c1 = q[0].cos();
    let c12 = (q[0] + q[1]).cos();
    let g = vec![
        (M1 * LC1 + m2 * L1) * G * c1 + m2 * lc2 * G * c12,
        m2 * lc2 * G * c12,
    ];
    (m, c, g)
}

#[test]
fn planar_arm_loads_with_merged_inertia() {
    let model = planar_model();
    assert_eq!(model.joint_names(), vec!["shoulder", "elbow"]);
    assert!((model.body_mass(BodyId(2)) - (MA + MB)).abs() < 1e-15);
    assert!(
        (model.body_com(BodyId(2)) - Vector3::new(planar_params().lc2, 0.0, 0.0)).norm() < 1e-15
    );
    let elbow = &model.joints()[1];
    assert_eq!(elbow.joint_type, JointType::Continuous);
    assert_eq!(elbow.axis, Vector3::z(), "axis is normalised");
    assert_eq!(
        (elbow.lower, elbow.upper),
        (f64::NEG_INFINITY, f64::INFINITY)
    );
    assert_eq!(
        (elbow.velocity, elbow.effort),
        (f64::INFINITY, f64::INFINITY)
    );
    assert_eq!((elbow.damping, elbow.friction), (0.5, 0.1));
    let shoulder = &model.joints()[0];
    assert_eq!(
        (
            shoulder.lower,
            shoulder.upper,
            shoulder.effort,
            shoulder.velocity
        ),
        (-3.0, 3.0, 10.0, 2.0)
    );
    assert_eq!((shoulder.damping, shoulder.friction), (0.0, 0.0));
    assert_eq!(
        model.frame_body(model.frame_id("link2b").unwrap()),
        BodyId(2)
    );
    assert_eq!(
        model.frame_body(model.frame_id("elbow_b").unwrap()),
        BodyId(2)
    );
}

#[test]
fn planar_arm_dynamics_match_closed_form() {
    let model = planar_model();
    let mut data = Data::new(&model);
    let mut rng = Rng::new(11);
    for _ in 0..10 {
        let q = rng.vector(2, 3.0);
        let v = rng.vector(2, 2.0);
        let a = rng.vector(2, 4.0);
        let (m, c, g) = planar_closed_form(&q, &v);
        let tol = 1e-13;
        assert!((crba(&model, &mut data, &q) - &m).abs().max() < tol);
        assert!(
            (coriolis_matrix(&model, &mut data, &q, &v) - &c)
                .abs()
                .max()
                < tol
        );
        assert!(
            (gravity_torques(&model, &mut data, &q) - dv(&g))
                .abs()
                .max()
                < tol
        );
        let cv = &c * dv(&v);
        assert!(
            (coriolis_vector(&model, &mut data, &q, &v) - &cv)
                .abs()
                .max()
                < tol
        );
        let tau = &m * dv(&a) + &cv + dv(&g);
        assert!((rnea(&model, &mut data, &q, &v, &a) - &tau).abs().max() < tol);
        assert!(
            (aba(&model, &mut data, &q, &v, tau.as_slice()) - dv(&a))
                .abs()
                .max()
                < 1e-11
        );
        let ke = 0.5 * dv(&v).dot(&(&m * dv(&v)));
        assert!((kinetic_energy(&model, &mut data, &q, &v) - ke).abs() < tol);
        let Planar { m2, lc2, .. } = planar_params();
        let pe = G * (M1 * LC1 * q[0].sin() + m2 * (L1 * q[0].sin() + lc2 * (q[0] + q[1]).sin()));
        assert!((potential_energy(&model, &mut data, &q) - pe).abs() < tol);
    }
}

#[test]
fn planar_arm_kinematics_match_closed_form() {
    let model = planar_model();
    let mut data = Data::new(&model);
    let tip = model.frame_id("tip").unwrap();
    let mut rng = Rng::new(5);
    for _ in 0..10 {
        let q = rng.vector(2, 3.0);
        let v = rng.vector(2, 2.0);
        forward_kinematics_velocity(&model, &mut data, &q, &v);
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let p = Vector3::new(L1 * c1 + L2 * c12, L1 * s1 + L2 * s12, 0.0);
        let pose = data.frame_placement(tip);
        assert!((pose.translation.vector - p).norm() < 1e-14);
        let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), q[0] + q[1]);
        assert!(
            (pose.rotation.to_rotation_matrix().matrix() - rot.matrix())
                .abs()
                .max()
                < 1e-14
        );
        let mut j = Matrix6xX::zeros(2);
        frame_jacobian(&model, &data, tip, &mut j);
        #[rustfmt::skip]
        let expect = Matrix6xX::from_row_slice(&[
            -L1 * s1 - L2 * s12, -L2 * s12,
            L1 * c1 + L2 * c12, L2 * c12,
            0.0, 0.0,
            0.0, 0.0,
            0.0, 0.0,
            1.0, 1.0,
        ]);
        assert!((&j - &expect).abs().max() < 1e-14);
        // Classical tip acceleration at qdd = 0: -(l1 c1 w1^2 + l2 c12 w12^2), ...
        let (w1, w12) = (v[0], v[0] + v[1]);
        let acc = Vector3::new(
            -L1 * c1 * w1 * w1 - L2 * c12 * w12 * w12,
            -L1 * s1 * w1 * w1 - L2 * s12 * w12 * w12,
            0.0,
        );
        let jdv = frame_jdot_qd(&model, &data, tip);
        assert!((jdv.fixed_rows::<3>(0) - acc).norm() < 1e-13);
        assert!(jdv.fixed_rows::<3>(3).norm() < 1e-14);
    }
}

// Cart-pole: prismatic cart along x, pendulum about y hanging along -z.
const MC: f64 = 1.3;
const MP: f64 = 0.4;
const LP: f64 = 0.45;
const IP: f64 = 0.012;

fn cart_pole() -> Model {
    Model::from_urdf_str(&format!(
        r#"<robot name="cartpole">
  <link name="world"/>
  <link name="cart"><inertial><mass value="{MC}"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link name="pole"><inertial><origin xyz="0 0 -{LP}"/><mass value="{MP}"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="{IP}" iyz="0" izz="0.001"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="world"/><child link="cart"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="50" velocity="3"/></joint>
  <joint name="hinge" type="continuous"><parent link="cart"/><child link="pole"/><axis xyz="0 1 0"/></joint>
</robot>"#
    ))
    .unwrap()
}

#[test]
fn cart_pole_dynamics_match_closed_form() {
    let model = cart_pole();
    assert_eq!(model.joints()[0].joint_type, JointType::Prismatic);
    let mut data = Data::new(&model);
    let mut rng = Rng::new(21);
    for _ in 0..10 {
        let q = rng.vector(2, 2.0);
        let v = rng.vector(2, 2.0);
        let a = rng.vector(2, 3.0);
        let (s, c) = q[1].sin_cos();
        let m = DMatrix::from_row_slice(
            2,
            2,
            &[MC + MP, -MP * LP * c, -MP * LP * c, MP * LP * LP + IP],
        );
        let cm = DMatrix::from_row_slice(2, 2, &[0.0, MP * LP * s * v[1], 0.0, 0.0]);
        let g = dv(&[0.0, MP * G * LP * s]);
        let tol = 1e-13;
        assert!((crba(&model, &mut data, &q) - &m).abs().max() < tol);
        assert!(
            (coriolis_matrix(&model, &mut data, &q, &v) - &cm)
                .abs()
                .max()
                < tol
        );
        assert!((gravity_torques(&model, &mut data, &q) - &g).abs().max() < tol);
        let tau = &m * dv(&a) + &cm * dv(&v) + &g;
        assert!((rnea(&model, &mut data, &q, &v, &a) - &tau).abs().max() < tol);
        assert!(
            (aba(&model, &mut data, &q, &v, tau.as_slice()) - dv(&a))
                .abs()
                .max()
                < 1e-11
        );
        let pe = -MP * G * LP * c;
        assert!((potential_energy(&model, &mut data, &q) - pe).abs() < tol);
        let com = center_of_mass(&model, &mut data, &q);
        let expect = (Vector3::new(q[0], 0.0, 0.0) * MC
            + Vector3::new(q[0] - LP * s, 0.0, -LP * c) * MP)
            / (MC + MP);
        assert!((com - expect).norm() < 1e-14);
    }
}
