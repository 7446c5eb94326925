//! A branched tree: two arms on one base, one of them with a side branch (through a fixed
//! mount) off its first link; all joint kinds and axis specialisations appear.
#![allow(clippy::unwrap_used)]

mod common;

use common::{Rng, dv, rel_err_mat, rel_err_vec, step, unit};
use nalgebra::{DMatrix, Matrix6xX};
use trocar_dynamics::*;

fn inertial(m: f64, x: f64, y: f64, z: f64) -> String {
    format!(
        "<inertial><origin xyz=\"{x} {y} {z}\" rpy=\"0.1 0.2 0.3\"/><mass value=\"{m}\"/>\
         <inertia ixx=\"0.02\" ixy=\"0.001\" ixz=\"-0.002\" iyy=\"0.03\" iyz=\"0.0015\" izz=\"0.025\"/></inertial>"
    )
}

fn joint(
    name: &str,
    kind: &str,
    parent: &str,
    child: &str,
    xyz: &str,
    rpy: &str,
    axis: &str,
) -> String {
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>\
         <parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"{axis}\"/>\
         <limit lower=\"-2\" upper=\"2\" effort=\"10\" velocity=\"3\"/></joint>"
    )
}

/// base -> a1 (rev z) -> a2 (rev y) -> a3 (rev x)
///          a1 -> mount (fixed) -> s1 (prismatic, oblique axis)
/// base -> b1 (rev, oblique axis) -> b2 (continuous z)
fn tree_urdf(with_b: bool) -> String {
    let mut s = String::from("<robot name=\"tree\"><link name=\"base\"/>");
    for (name, m) in [
        ("a1", 1.2),
        ("a2", 0.9),
        ("a3", 0.5),
        ("s1", 0.4),
        ("b1", 1.1),
        ("b2", 0.7),
    ] {
        if with_b || !name.starts_with('b') {
            s += &format!(
                "<link name=\"{name}\">{}</link>",
                inertial(m, 0.05, -0.02, 0.1)
            );
        }
    }
    s += "<link name=\"mount\"/><link name=\"a_tip\"/>";
    if with_b {
        s += "<link name=\"b_tip\"/>";
    }
    s += &joint(
        "ja1",
        "revolute",
        "base",
        "a1",
        "0.1 0 0.2",
        "0 0 0",
        "0 0 1",
    );
    s += &joint(
        "ja2",
        "revolute",
        "a1",
        "a2",
        "0 0.05 0.3",
        "0.4 0 0",
        "0 1 0",
    );
    s += &joint(
        "ja3",
        "revolute",
        "a2",
        "a3",
        "0.25 0 0",
        "0 -0.3 0.2",
        "1 0 0",
    );
    s += "<joint name=\"ja_tip\" type=\"fixed\"><origin xyz=\"0.2 0 0\"/><parent link=\"a3\"/><child link=\"a_tip\"/></joint>";
    s += "<joint name=\"jmount\" type=\"fixed\"><origin xyz=\"0 0.1 0.1\" rpy=\"0 0.5 0\"/><parent link=\"a1\"/><child link=\"mount\"/></joint>";
    s += &joint(
        "js1",
        "prismatic",
        "mount",
        "s1",
        "0 0 0.05",
        "0 0 0",
        "1 1 0",
    );
    if with_b {
        s += &joint(
            "jb1",
            "revolute",
            "base",
            "b1",
            "-0.1 0 0.2",
            "0 0 0.7",
            "0.3 -0.4 0.866",
        );
        s += &joint(
            "jb2",
            "continuous",
            "b1",
            "b2",
            "0 0 0.3",
            "0.2 0.1 0",
            "0 0 1",
        );
        s += "<joint name=\"jb_tip\" type=\"fixed\"><origin xyz=\"0 0 0.2\"/><parent link=\"b2\"/><child link=\"b_tip\"/></joint>";
    }
    s + "</robot>"
}

#[test]
fn joints_are_ordered_depth_first() {
    let model = Model::from_urdf_str(&tree_urdf(true)).unwrap();
    assert_eq!(
        model.joint_names(),
        vec!["ja1", "ja2", "ja3", "js1", "jb1", "jb2"]
    );
    assert_eq!(
        model.body_parent(BodyId(4)),
        Some(BodyId(1)),
        "s1 hangs off a1 through the mount"
    );
    assert_eq!(model.body_parent(BodyId(5)), Some(BodyId(0)));
    assert_eq!(
        model.frame_body(model.frame_id("mount").unwrap()),
        BodyId(1)
    );
}

#[test]
fn branches_do_not_couple() {
    let model = Model::from_urdf_str(&tree_urdf(true)).unwrap();
    let arm_a = Model::from_urdf_str(&tree_urdf(false)).unwrap();
    let mut data = Data::new(&model);
    let mut data_a = Data::new(&arm_a);
    let mut rng = Rng::new(17);
    for _ in 0..5 {
        let q = rng.vector(6, 1.5);
        let m = crba(&model, &mut data, &q).clone();
        // Arm a (joints 0..4) and arm b (4..6) do not share bodies.
        assert_eq!(m.view((0, 4), (4, 2)).abs().max(), 0.0);
        assert_eq!(m.view((4, 0), (2, 4)).abs().max(), 0.0);
        // The side branch s1 does not move a2/a3.
        assert_eq!(m[(1, 3)], 0.0);
        assert_eq!(m[(2, 3)], 0.0);
        // Arm a's block equals the model without arm b.
        let ma = crba(&arm_a, &mut data_a, &q[..4]).clone();
        assert!(rel_err_mat(&m.view((0, 0), (4, 4)).into_owned(), &ma) < 1e-14);
        forward_kinematics(&model, &mut data, &q);
        let mut j = Matrix6xX::zeros(6);
        frame_jacobian(&model, &data, model.frame_id("a_tip").unwrap(), &mut j);
        assert_eq!(
            j.columns(3, 3).abs().max(),
            0.0,
            "a_tip is moved by ja1..ja3 only"
        );
        assert!(j.column(2).norm() > 0.0);
        frame_jacobian(&model, &data, model.frame_id("b_tip").unwrap(), &mut j);
        assert_eq!(
            j.columns(0, 4).abs().max(),
            0.0,
            "b_tip is moved by jb1, jb2 only"
        );
        frame_jacobian(&model, &data, model.frame_id("s1").unwrap(), &mut j);
        assert_eq!(j.columns(1, 2).abs().max(), 0.0);
        assert_eq!(j.columns(4, 2).abs().max(), 0.0);
        assert!(
            j.column(3).fixed_rows::<3>(3).norm() == 0.0,
            "prismatic column has no angular part"
        );
    }
}

#[test]
fn algorithms_agree_on_the_tree() {
    let model = Model::from_urdf_str(&tree_urdf(true)).unwrap();
    let mut data = Data::new(&model);
    let n = model.nv();
    let zero = vec![0.0; n];
    let mut rng = Rng::new(23);
    let h = 1e-6;
    for _ in 0..5 {
        let q = rng.vector(n, 1.5);
        let v = rng.vector(n, 2.0);
        let a = rng.vector(n, 3.0);
        let m = crba(&model, &mut data, &q).clone();
        let g = gravity_torques(&model, &mut data, &q).clone();
        for i in 0..n {
            let col = rnea(&model, &mut data, &q, &zero, &unit(n, i)) - &g;
            assert!(rel_err_vec(&m.column(i).into_owned(), &col) < 1e-12);
        }
        let tau = rnea(&model, &mut data, &q, &v, &a).clone();
        assert!(
            rel_err_vec(
                &aba(&model, &mut data, &q, &v, tau.as_slice()).clone(),
                &dv(&a)
            ) < 1e-10
        );
        let cv = coriolis_vector(&model, &mut data, &q, &v).clone();
        let c = coriolis_matrix(&model, &mut data, &q, &v).clone();
        assert!(rel_err_vec(&(&c * dv(&v)), &cv) < 1e-12);
        let mp = crba(&model, &mut data, &step(&q, &v, h)).clone();
        let mm = crba(&model, &mut data, &step(&q, &v, -h)).clone();
        let mdot: DMatrix<f64> = (mp - mm) / (2.0 * h);
        assert!(
            rel_err_mat(&(&c + c.transpose()), &mdot) < 1e-7,
            "Mdot != C + C^T"
        );
        let w = rng.vector(n, 1.0);
        let cw = coriolis_matrix(&model, &mut data, &q, &w) * dv(&v);
        assert!(rel_err_vec(&(&c * dv(&w)), &cw) < 1e-12);
        // Frame Jacobian of the oblique prismatic branch by finite differences.
        let f = model.frame_id("s1").unwrap();
        forward_kinematics(&model, &mut data, &q);
        let mut jac = Matrix6xX::zeros(n);
        frame_jacobian(&model, &data, f, &mut jac);
        for i in 0..n {
            forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), h));
            let pp = data.frame_placement(f).translation.vector;
            forward_kinematics(&model, &mut data, &step(&q, &unit(n, i), -h));
            let pm = data.frame_placement(f).translation.vector;
            assert!((jac.column(i).fixed_rows::<3>(0) - (pp - pm) / (2.0 * h)).norm() < 1e-8);
        }
        // Jdot v on the oblique revolute branch.
        let f = model.frame_id("b_tip").unwrap();
        let jac_at = |data: &mut Data, q: &[f64]| {
            forward_kinematics(&model, data, q);
            let mut j = Matrix6xX::zeros(n);
            frame_jacobian(&model, data, f, &mut j);
            j
        };
        let fd = (jac_at(&mut data, &step(&q, &v, h)) - jac_at(&mut data, &step(&q, &v, -h)))
            / (2.0 * h)
            * dv(&v);
        forward_kinematics_velocity(&model, &mut data, &q, &v);
        assert!((frame_jdot_qd(&model, &data, f) - fd).norm() < 1e-7);
    }
}
