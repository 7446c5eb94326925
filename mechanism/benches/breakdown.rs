//! Cost of the parts of a tick (dynamics calls, coordinate evaluation, force evaluation,
//! full tick), each the best of 400 batches of 500 calls so that a loaded machine still
//! shows the unloaded cost. Run: `cargo bench -p trocar-mechanism -j 2 --bench breakdown`;
//! `-- WORD` runs only the stages whose name contains `WORD` (e.g. under `perf record`).
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;
use trocar_dynamics::{self as dynamics, Model};
use trocar_mechanism::pose::task;
use trocar_mechanism::{Controller, Evaluator, GainSet, Law, Mechanism, PoseSolver, Reference};

/// The stage-name filter: the first argument that is not an option (cargo passes `--bench`).
fn filter() -> Option<String> {
    std::env::args().skip(1).find(|a| !a.starts_with('-'))
}

fn time(name: &str, mut f: impl FnMut()) {
    if let Some(word) = filter()
        && !name.contains(&word)
    {
        return;
    }
    for _ in 0..20000 {
        f();
    }
    let mut best = f64::INFINITY;
    for _ in 0..400 {
        let t = Instant::now();
        for _ in 0..500 {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / 500.0 * 1e9);
    }
    println!("{name:50} {best:8.0} ns (best of 400 batches of 500)");
}

fn main() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/panda_instrument.urdf"
    );
    let robot = Arc::new(Model::from_urdf_file(path).unwrap());
    let pe = Arc::new(Mechanism::preset("prismatic_extension", robot.clone()).unwrap());
    let centre = PoseSolver::new(pe)
        .solve("centre", &task::centre_tip(), &task::PANDA_CENTRE_SEED)
        .unwrap();
    let q: Vec<f64> = centre.q_e.as_slice()[..7].to_vec();
    let qd = [0.05, -0.03, 0.02, 0.04, -0.05, 0.03, 0.02];
    let r = Reference {
        position: task::centre_tip() + Vector3::new(0.002, -0.001, 0.001),
        velocity: Vector3::new(0.01, 0.0, 0.005),
    };
    let mut data = dynamics::Data::new(&robot);
    let frame = robot.frame_id("instrument_base").unwrap();
    let mut jac = nalgebra::Matrix6xX::zeros(7);
    time("fk", || {
        dynamics::forward_kinematics(&robot, &mut data, black_box(&q))
    });
    time("frame_jacobian", || {
        dynamics::frame_jacobian(&robot, &data, frame, &mut jac);
        black_box(jac[(0, 0)]);
    });
    time("gravity_torques", || {
        black_box(dynamics::gravity_torques(&robot, &mut data, black_box(&q))[0]);
    });
    time("coriolis_vector", || {
        black_box(dynamics::coriolis_vector(&robot, &mut data, black_box(&q), &qd)[0]);
    });
    time("rnea (a = 0)", || {
        black_box(dynamics::rnea(&robot, &mut data, black_box(&q), &qd, &[0.0; 7])[0]);
    });
    time("crba", || {
        black_box(dynamics::crba(&robot, &mut data, black_box(&q))[(0, 0)]);
    });
    for name in ["prismatic_extension", "virtual_instrument", "joint_hold"] {
        let mech = Arc::new(Mechanism::preset(name, robot.clone()).unwrap());
        let n = mech.n_extension();
        let mut ev = Evaluator::new(mech.clone());
        let qc = vec![0.1; n];
        time(&format!("{name}: evaluator.evaluate"), || {
            ev.evaluate(black_box(&q), &qd, &qc, &qc, &r);
            black_box(ev.z()[0]);
        });
        let mut ctl = Controller::new(mech.clone(), &GainSet::default_for(&mech).unwrap()).unwrap();
        ctl.activate(&q, &qd, &r).unwrap();
        let (a, b) = (
            ctl.extension_state().0.to_vec(),
            ctl.extension_state().1.to_vec(),
        );
        time(&format!("{name}: controller.evaluate"), || {
            black_box(
                ctl.evaluate(black_box(&q), &qd, &a, &b, &r, 0.0)
                    .unwrap()
                    .tau[0],
            );
        });
        time(&format!("{name}: controller.tick"), || {
            black_box(ctl.tick(black_box(&q), &qd, &r, 0.0, 1e-3).unwrap().tau[0]);
        });
        for (label, law) in [
            ("implicit tick", Law::implicit(1).at_rate(1000.0)),
            (
                "implicit tick, no estimate",
                Law {
                    disturbance_observer_s: 0.0,
                    ..Law::implicit(1).at_rate(1000.0)
                },
            ),
        ] {
            let gains = GainSet::default_for(&mech).unwrap();
            let mut ctl = Controller::with_law(mech.clone(), &gains, law).unwrap();
            ctl.activate(&q, &qd, &r).unwrap();
            time(&format!("{name}: {label}"), || {
                black_box(ctl.tick(black_box(&q), &qd, &r, 0.0, 1e-3).unwrap().tau[0]);
            });
        }
        if let Some(vm) = mech.virtual_model() {
            let mut vd = dynamics::Data::new(vm);
            let l = vm.frame_id("vi_instrument").unwrap();
            let mut vj = nalgebra::Matrix6xX::zeros(3);
            time("vi: fk+jac", || {
                dynamics::forward_kinematics(vm, &mut vd, &[0.1, 0.2, 0.3]);
                dynamics::frame_jacobian(vm, &vd, l, &mut vj);
                black_box(vj[(0, 0)]);
            });
            time("vi: crba", || {
                black_box(dynamics::crba(vm, &mut vd, &[0.1, 0.2, 0.3])[(0, 0)]);
            });
            time("vi: coriolis_vector", || {
                black_box(
                    dynamics::coriolis_vector(vm, &mut vd, &[0.1, 0.2, 0.3], &[0.1, 0.2, 0.3])[0],
                );
            });
        }
    }
}
