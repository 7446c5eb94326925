//! Every coordinate's Jacobian, velocity and bias acceleration `Jdot qd_e` against central
//! finite differences of the coordinate values themselves, on the Panda model.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;

use std::sync::Arc;

use nalgebra::{DVector, Vector3};
use trocar_mechanism::{Evaluator, Mechanism, Reference};

/// Mechanism with unusual coordinates on the virtual instrument: points on arbitrary robot
/// frames, differences in moving robot frames and in the virtual frame, norms.
const CUSTOM_VI: &str = r#"
name = "custom_vi"
[extension]
kind = "virtual_instrument"
mass = 0.2
inertia = [0.01, 0.02, 0.015]
[[spring_damper]]
name = "a"
coordinate = { kind = "difference", from = { frame = "panda_link5", offset = [0.01, 0.02, 0.03] }, to = "virtual_centre", frame = "panda_link3", component = "y" }
[[spring_damper]]
name = "b"
coordinate = { kind = "norm", from = "reference", to = "tip", frame = "instrument", components = ["x", "z"] }
[[spring_damper]]
name = "c"
coordinate = { kind = "difference", from = "rcm", to = "virtual_base", frame = "virtual_instrument", component = "x" }
[[spring_damper]]
name = "d"
coordinate = { kind = "difference", from = { world = [0.1, 0.2, 0.3] }, to = "centre", frame = "virtual_instrument", component = "z" }
[[spring_damper]]
name = "e"
coordinate = { kind = "joint", joint = "panda_joint3", offset = 0.3 }
[[spring_damper]]
name = "f"
coordinate = { kind = "difference", from = "reference", to = "virtual_tip", component = "z" }
[[spring_damper]]
name = "g"
coordinate = { kind = "norm", from = "virtual_tip", to = { frame = "panda_link7", offset = [0.0, 0.05, 0.1] }, frame = "panda_link4", components = ["x", "y", "z"] }
"#;

/// Mechanism with unusual coordinates on the slider.
const CUSTOM_SLIDER: &str = r#"
name = "custom_slider"
[extension]
kind = "slider"
inertance = 0.3
[[spring_damper]]
name = "a"
coordinate = { kind = "norm", from = "rcm", to = "slider_end", frame = "instrument", components = ["x", "y", "z"] }
[[spring_damper]]
name = "b"
coordinate = { kind = "difference", from = "slider_end", to = "reference", frame = "panda_link6", component = "x" }
[[spring_damper]]
name = "c"
coordinate = { kind = "difference", from = "base", to = "slider_end", frame = "instrument", component = "z" }
"#;

struct State {
    q: DVector<f64>,
    qd: DVector<f64>,
    r: Vector3<f64>,
    rd: Vector3<f64>,
    rdd: Vector3<f64>,
}

fn z_at(
    ev: &mut Evaluator,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    r: Reference,
) -> (DVector<f64>, DVector<f64>) {
    ev.evaluate_extended(q.as_slice(), qd.as_slice(), &r);
    (ev.z().clone(), ev.zdot().clone())
}

/// Check J, zdot and bias of every row at `s` against finite differences.
fn check(mech: &Arc<Mechanism>, s: &State) {
    let mut ev = Evaluator::new(mech.clone());
    for i in 0..mech.n_springs() {
        if ev.offsets()[i].is_nan() {
            ev.set_offset(i, 0.2); // a captured rest angle
        }
    }
    let (nq, n) = (mech.n_joints(), mech.n_extended());
    let reference = Reference {
        position: s.r,
        velocity: s.rd,
    };
    ev.evaluate_with_bias(
        &s.q.as_slice()[..nq],
        &s.qd.as_slice()[..nq],
        &s.q.as_slice()[nq..],
        &s.qd.as_slice()[nq..],
        &reference,
        &s.rdd,
    );
    let (z0, zdot, j, bias) = (
        ev.z().clone(),
        ev.zdot().clone(),
        ev.jacobian().clone(),
        ev.bias().clone(),
    );
    assert!(
        z0.iter()
            .chain(zdot.iter())
            .chain(j.iter())
            .chain(bias.iter())
            .all(|x| x.is_finite())
    );
    // The velocity-only evaluation gives the same values.
    let (z1, zd1) = z_at(&mut ev, &s.q, &s.qd, reference);
    assert_eq!(z0, z1);
    assert_eq!(zdot, zd1);

    let h = 1e-6;
    let tol = |x: f64| 2e-7 * (1.0 + x.abs());
    // Jacobian, column by column.
    for col in 0..n {
        let mut qp = s.q.clone();
        let mut qm = s.q.clone();
        qp[col] += h;
        qm[col] -= h;
        let (zp, _) = z_at(&mut ev, &qp, &s.qd, reference);
        let (zm, _) = z_at(&mut ev, &qm, &s.qd, reference);
        for row in 0..mech.n_springs() {
            let fd = (zp[row] - zm[row]) / (2.0 * h);
            assert!(
                (j[(row, col)] - fd).abs() < tol(fd),
                "{}: J[{}, {col}] = {} vs finite difference {fd}",
                mech.name(),
                mech.spring_name(row),
                j[(row, col)]
            );
        }
    }
    // Velocity along q_e(t) = q_e + t qd_e, r(t) = r + t rdot.
    let path = |t: f64| {
        let q = &s.q + &s.qd * t;
        let r = Reference {
            position: s.r + s.rd * t + s.rdd * (0.5 * t * t),
            velocity: s.rd + s.rdd * t,
        };
        (q, r)
    };
    let (qp, rp) = path(h);
    let (qm, rm) = path(-h);
    let (zp, zdp) = z_at(&mut ev, &qp, &s.qd, rp);
    let (zm, zdm) = z_at(&mut ev, &qm, &s.qd, rm);
    for row in 0..mech.n_springs() {
        let fd = (zp[row] - zm[row]) / (2.0 * h);
        assert!(
            (zdot[row] - fd).abs() < tol(fd),
            "{}: zdot[{}] = {} vs {fd}",
            mech.name(),
            mech.spring_name(row),
            zdot[row]
        );
        // qdd_e = 0 along the path, so d/dt zdot = Jdot qd_e - rddot terms = bias.
        let fd2 = (zdp[row] - zdm[row]) / (2.0 * h);
        assert!(
            (bias[row] - fd2).abs() < 5.0 * tol(fd2),
            "{}: bias[{}] = {} vs {fd2}",
            mech.name(),
            mech.spring_name(row),
            bias[row]
        );
    }
}

fn random_states(mech: &Arc<Mechanism>, seed: u64, count: usize) -> Vec<State> {
    let centre = common::centre_pose(&common::mechanism("virtual_instrument"));
    let mut rng = common::Lcg(seed);
    let (nq, n) = (mech.n_joints(), mech.n_extended());
    (0..count)
        .map(|_| {
            let mut q = DVector::zeros(n);
            for i in 0..nq {
                q[i] = centre.q_e[i] + 0.3 * rng.next();
            }
            match n - nq {
                1 => q[nq] = 0.15 + 0.1 * rng.next(),
                3 => {
                    q[nq] = 0.3 * rng.next();
                    q[nq + 1] = 0.25 + 0.3 * rng.next();
                    q[nq + 2] = 0.2 + 0.1 * rng.next();
                }
                _ => {}
            }
            let qd = DVector::from_fn(n, |_, _| rng.next());
            State {
                q,
                qd,
                r: Vector3::new(
                    0.45 + 0.1 * rng.next(),
                    0.1 * rng.next(),
                    0.15 + 0.1 * rng.next(),
                ),
                rd: Vector3::new(rng.next(), rng.next(), rng.next()) * 0.3,
                rdd: Vector3::new(rng.next(), rng.next(), rng.next()) * 2.0,
            }
        })
        .collect()
}

#[test]
fn presets_match_finite_differences() {
    for name in trocar_mechanism::preset_names() {
        let mech = common::mechanism(name);
        for s in random_states(&mech, 11, 4) {
            check(&mech, &s);
        }
    }
}

#[test]
fn custom_coordinates_match_finite_differences() {
    for text in [CUSTOM_VI, CUSTOM_SLIDER] {
        let mech =
            Arc::new(Mechanism::from_toml_str(text, "custom.toml", common::panda()).unwrap());
        for s in random_states(&mech, 5, 6) {
            check(&mech, &s);
        }
    }
}

/// Table 2 rows 6:7 are expressed in the moving instrument frame: their Jacobian must be the
/// frozen-frame derivative plus the rotation term `R^T (d x J_w)`, computed here from the
/// dynamics library's frame Jacobian, and that term must matter when `d != 0`.
#[test]
fn moving_frame_rotation_term() {
    use trocar_dynamics as dynamics;
    let mech = common::mechanism("virtual_instrument");
    let robot = mech.robot().clone();
    let vm = mech.virtual_model().unwrap().clone();
    let pose = common::centre_pose(&mech);
    let mut q = pose.q_e.clone();
    q[9] -= 0.05; // virtual tip 5 cm short of the real tip
    q[7] += 0.02;
    let zeros = DVector::zeros(10);
    let mut ev = Evaluator::new(mech.clone());
    ev.evaluate_extended(q.as_slice(), zeros.as_slice(), &Reference::default());
    let row = mech.spring_index("vtip_x").unwrap();
    let j_full = ev.jacobian().clone();

    let mut data = dynamics::Data::new(&robot);
    let mut vdata = dynamics::Data::new(&vm);
    let base = robot.frame_id("instrument_base").unwrap();
    let tip = robot.frame_id("instrument_tip").unwrap();
    let vlink = vm.frame_id("vi_instrument").unwrap();
    let world_points = |data: &mut dynamics::Data, vdata: &mut dynamics::Data, q: &DVector<f64>| {
        dynamics::forward_kinematics(&robot, data, &q.as_slice()[..7]);
        dynamics::forward_kinematics(&vm, vdata, &q.as_slice()[7..]);
        let r = data
            .frame_placement(base)
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let t = data.frame_placement(tip).translation.vector;
        let vt = vdata.frame_placement(vlink).translation.vector;
        (r, t - vt)
    };
    let (r0, d0) = world_points(&mut data, &mut vdata, &q);
    let mut jw = nalgebra::Matrix6xX::zeros(7);
    dynamics::frame_jacobian(&robot, &data, base, &mut jw);
    let h = 1e-6;
    let mut largest_rotation_term = 0.0_f64;
    for col in 0..7 {
        let mut qp = q.clone();
        let mut qm = q.clone();
        qp[col] += h;
        qm[col] -= h;
        let (_, dp) = world_points(&mut data, &mut vdata, &qp);
        let (_, dm) = world_points(&mut data, &mut vdata, &qm);
        let frozen = (r0.transpose() * (dp - dm) / (2.0 * h)).x;
        let w = Vector3::new(jw[(3, col)], jw[(4, col)], jw[(5, col)]);
        let rotation_term = (r0.transpose() * d0.cross(&w)).x;
        largest_rotation_term = largest_rotation_term.max(rotation_term.abs());
        assert!(
            (j_full[(row, col)] - (frozen + rotation_term)).abs() < 1e-7,
            "col {col}: J = {} vs frozen {frozen} + rotation {rotation_term}",
            j_full[(row, col)]
        );
    }
    assert!(
        largest_rotation_term > 1e-3,
        "rotation term should matter: {largest_rotation_term}"
    );
}

#[test]
fn norm_at_zero_is_finite() {
    let text = r#"
name = "disk_zero"
[extension]
kind = "slider"
inertance = 0.1
[[spring_damper]]
name = "radial"
coordinate = { kind = "norm", from = "rcm", to = "slider_end", components = ["x", "y"] }
spring = { kind = "deadzone", width = 0.03 }
[[spring_damper]]
name = "tipnorm"
coordinate = { kind = "norm", from = "reference", to = "tip", components = ["x", "y", "z"] }
"#;
    let mech = Arc::new(Mechanism::from_toml_str(text, "disk.toml", common::panda()).unwrap());
    let pe = common::mechanism("prismatic_extension");
    let pose = common::centre_pose(&pe); // slider end exactly at the RCM, tip at the reference
    let mut ev = Evaluator::new(mech.clone());
    let n = mech.n_extended();
    let qd = DVector::from_element(n, 0.3);
    let r = Reference {
        position: trocar_mechanism::pose::task::centre_tip(),
        velocity: Vector3::new(0.1, 0.0, 0.0),
    };
    ev.evaluate_with_bias(
        &pose.q_e.as_slice()[..7],
        &qd.as_slice()[..7],
        &pose.q_e.as_slice()[7..],
        &qd.as_slice()[7..],
        &r,
        &Vector3::new(1.0, 1.0, 1.0),
    );
    assert!(ev.z().iter().all(|x| x.abs() < 1e-9), "{:?}", ev.z());
    for x in ev
        .jacobian()
        .iter()
        .chain(ev.zdot().iter())
        .chain(ev.bias().iter())
    {
        assert!(x.is_finite());
    }
    assert!(
        ev.jacobian().iter().all(|&x| x == 0.0),
        "J at the norm's zero is the zero sub-gradient"
    );
}
