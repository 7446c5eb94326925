//! The discrete loop of the hold on the robot model (tests of [`super::Sources::set_hold`]):
//! the hold's gains are read off the implementation itself (it is linear about its pose),
//! the plant is the model's `M(q)` at the paper's centre pose, exactly discretised under a
//! zero-order hold, the answer acting one sample late (as a Franka and `trocar-sim`'s
//! default), optionally with the body wall's lateral stiffness at the port
//! (`k Jᵀ J`, `J` the Jacobian of the shaft's offset from the RCM). Stable iff the
//! transition matrix's spectral radius is below 1.
#![allow(clippy::unwrap_used)]

use std::f64::consts::PI;
use std::sync::Arc;

use nalgebra::{DMatrix, Vector3};
use trocar_dynamics::{Data, Model};
use trocar_mechanism::{Mechanism, PoseSolver, task};

use super::{HoldSpring, HoldState, Sources};
use crate::config::DaemonConfig;

const N: usize = 7;

/// The shaft's offset from the RCM: the point of the line base–tip nearest the RCM, minus
/// the RCM, m.
fn shaft_offset(model: &Model, data: &mut Data, q: &[f64]) -> Vector3<f64> {
    trocar_dynamics::forward_kinematics(model, data, q);
    let at = |name| {
        data.frame_placement(model.frame_id(name).unwrap())
            .translation
            .vector
    };
    let (base, tip) = (at("instrument_base"), at("instrument_tip"));
    let s = (tip - base).normalize();
    let p = task::rcm();
    base + s * (p - base).dot(&s) - p
}

/// The robot at the centre pose: `M(q)` (kg·m²) and the wall's Jacobian (3 × 7, m/rad).
fn robot() -> (DMatrix<f64>, DMatrix<f64>) {
    let model = Arc::new(
        Model::from_urdf_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/panda_instrument.urdf"
        ))
        .unwrap(),
    );
    let mech = Arc::new(Mechanism::preset("prismatic_extension", model.clone()).unwrap());
    let q = PoseSolver::new(mech)
        .solve("centre", &task::centre_tip(), &task::PANDA_CENTRE_SEED)
        .unwrap()
        .q_e
        .as_slice()[..N]
        .to_vec();
    let mut data = Data::new(&model);
    let m = trocar_dynamics::crba(&model, &mut data, &q).clone();
    assert!(shaft_offset(&model, &mut data, &q).norm() < 1e-9);
    let mut j = DMatrix::zeros(3, N);
    for c in 0..N {
        let h = 1e-6;
        let (mut a, mut b) = (q.clone(), q.clone());
        a[c] += h;
        b[c] -= h;
        let d =
            (shaft_offset(&model, &mut data, &a) - shaft_offset(&model, &mut data, &b)) / (2.0 * h);
        for r in 0..3 {
            j[(r, c)] = d[r];
        }
    }
    (m, j)
}

/// The hold's gains, read off `set_hold` with the shipped `[hold]` defaults and lead
/// `lead_ticks` periods of `t` s: `u = F_q q + F_v q̇ + F_p q̇_prev` about its pose.
fn hold_gains(t: f64, lead_ticks: f64) -> [DMatrix<f64>; 3] {
    let cfg = DaemonConfig::from_toml_str(
        "model = \"m.urdf\"\nrate_hz = 1000\n",
        std::path::Path::new("t.toml"),
        std::path::Path::new("."),
    )
    .unwrap();
    let (k, d) = (cfg.hold_stiffness(N).unwrap(), cfg.hold_damping(N).unwrap());
    let spring = HoldSpring {
        stiffness: &k,
        damping: &d,
        max_offset: 0.1,
        lead_s: lead_ticks * t,
    };
    let h = 1e-5;
    let mut f = [
        DMatrix::zeros(N, N),
        DMatrix::zeros(N, N),
        DMatrix::zeros(N, N),
    ];
    for c in 0..N {
        let mut e = [0.0; N];
        e[c] = h;
        let z = [0.0; N];
        // (first sample, second sample) for each of q, q̇ and the previous q̇.
        for (g, (first_qd, q, qd)) in [(&z, &e, &z), (&z, &z, &e), (&e, &z, &z)]
            .into_iter()
            .enumerate()
        {
            let mut s = Sources::new();
            let first = HoldState {
                q: &z,
                qd: first_qd,
                elapsed: 0.0,
                fresh: true,
            };
            s.set_hold(None, &spring, &first, true);
            let second = HoldState {
                q,
                qd,
                elapsed: t,
                fresh: true,
            };
            s.set_hold(None, &spring, &second, false);
            for r in 0..N {
                f[g][(r, c)] = s.hold.control[r] / h;
            }
        }
    }
    f
}

/// Spectral radius of the hold's loop and the frequency of its largest mode (Hz), on the
/// robot `(m, j)` with a wall of `k_wall` N/m, at period `t` s, lead `lead_ticks`.
fn hold_loop_radius(
    (m, j): &(DMatrix<f64>, DMatrix<f64>),
    k_wall: f64,
    t: f64,
    lead_ticks: f64,
) -> (f64, f64) {
    let minv = m.clone().try_inverse().unwrap();
    let i = DMatrix::<f64>::identity(N, N);
    let mut a = DMatrix::zeros(2 * N, 2 * N);
    a.view_mut((0, N), (N, N)).copy_from(&i);
    a.view_mut((N, 0), (N, N))
        .copy_from(&(-&minv * j.transpose() * j * k_wall));
    let mut b = DMatrix::zeros(2 * N, N);
    b.view_mut((N, 0), (N, N)).copy_from(&minv);
    let (phi, gamma) = trocar_synthesis::zoh(&a, &b, t).unwrap();
    let [fq, fv, fp] = hold_gains(t, lead_ticks);
    // State [q, q̇, u in flight, q̇ of the sample before]: the answer to sample k acts
    // over the period after sample k + 1.
    let mut c = DMatrix::zeros(4 * N, 4 * N);
    c.view_mut((0, 0), (2 * N, 2 * N)).copy_from(&phi);
    c.view_mut((0, 2 * N), (2 * N, N)).copy_from(&gamma);
    c.view_mut((2 * N, 0), (N, N)).copy_from(&fq);
    c.view_mut((2 * N, N), (N, N)).copy_from(&fv);
    c.view_mut((2 * N, 3 * N), (N, N)).copy_from(&fp);
    c.view_mut((3 * N, N), (N, N)).copy_from(&i);
    let ev = trocar_synthesis::discrete::loop_eigenvalues(&c).unwrap();
    let top = ev
        .iter()
        .max_by(|x, y| x.norm().total_cmp(&y.norm()))
        .unwrap();
    (top.norm(), top.arg().abs() / (2.0 * PI * t))
}

#[test]
fn the_hold_loop_is_stable_on_the_model_and_at_the_stiff_wall() {
    let robot = robot();
    let t = 1e-3;
    // The shipped lead: half a period after the answer reaches the plant.
    let lead = f64::from(crate::step::TankSection::default().port_delay) + 0.5;
    for k_wall in [0.0, 1e5, 3e5, 1e6] {
        let (at_state, f0) = hold_loop_radius(&robot, k_wall, t, 0.0);
        let (ahead, f1) = hold_loop_radius(&robot, k_wall, t, lead);
        eprintln!(
            "hold loop, 1 kHz, one sample of delay, wall {k_wall:e} N/m: at the measured \
             state radius {at_state:.5} ({f0:.0} Hz), {lead} periods ahead {ahead:.5} ({f1:.0} Hz)"
        );
        assert!(ahead < 1.0, "wall {k_wall}: radius {ahead}");
    }
    // The cause of the oscillation at the wall: at the measured state the hold's damping
    // lags a mode near 200 Hz by more than a quarter period.
    let (at_state, f) = hold_loop_radius(&robot, 1e6, t, 0.0);
    assert!(
        at_state > 1.0 && (150.0..250.0).contains(&f),
        "{at_state} at {f} Hz"
    );
    // At 8 kHz (`config/trocard.toml`) the same defaults, with and without the wall.
    for k_wall in [0.0, 1e6] {
        let (r, _) = hold_loop_radius(&robot, k_wall, 1.25e-4, lead);
        eprintln!("hold loop, 8 kHz, wall {k_wall:e} N/m: radius {r:.5}");
        assert!(r < 1.0, "8 kHz, wall {k_wall}: radius {r}");
    }
}
