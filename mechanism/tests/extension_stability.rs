//! The linearly-implicit extension step with the paper's gains at dt = 1 ms, robot held
//! fixed: the extension state stays bounded, its stored energy never grows and it converges
//! to the relaxed state found independently by the pose solver; explicit Euler on the same
//! system (same forces, from the controller's continuous-form evaluation) diverges.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;

use trocar_mechanism::pose::task;
use trocar_mechanism::{Controller, GainSet, Reference};

struct Outcome {
    implicit_final_error: f64,
    implicit_max_excursion: f64,
    implicit_energy_rise: f64,
    explicit_diverged_at: Option<usize>,
}

fn run(preset: &str, gains: &str, perturbation: &[f64], seconds: f64) -> Outcome {
    let mech = common::mechanism(preset);
    let pose = common::centre_pose(&mech);
    let gains = GainSet::preset(&mech, gains).unwrap();
    let mut ctl = Controller::new(mech.clone(), &gains).unwrap();
    let (nq, n) = (mech.n_joints(), mech.n_extension());
    let q = &pose.q_e.as_slice()[..nq];
    let relaxed = &pose.q_e.as_slice()[nq..];
    let qd = vec![0.0; nq];
    let r = Reference::fixed(task::centre_tip());
    ctl.activate(q, &qd, &r).unwrap();
    let start: Vec<f64> = relaxed
        .iter()
        .zip(perturbation)
        .map(|(a, b)| a + b)
        .collect();
    let dt = 1e-3;
    let steps = (seconds / dt) as usize;

    // Linearly-implicit step (the controller's tick).
    ctl.set_extension_state(&start, &vec![0.0; n]).unwrap();
    let mut max_excursion = 0.0_f64;
    let mut energy_rise = 0.0_f64;
    let mut last_energy = f64::INFINITY;
    for k in 0..steps {
        let out = ctl.tick(q, &qd, &r, k as f64 * dt, dt).unwrap();
        let e = out.stored_energy;
        energy_rise = energy_rise.max(e - last_energy);
        last_energy = e;
        let (qc, _) = ctl.extension_state();
        for (a, b) in qc.iter().zip(relaxed) {
            max_excursion = max_excursion.max((a - b).abs());
        }
    }
    let (qc, qdc) = ctl.extension_state();
    let final_error = qc
        .iter()
        .zip(relaxed)
        .map(|(a, b)| (a - b).abs())
        .chain(qdc.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);

    // Explicit Euler on the same continuous dynamics.
    let mut qc: Vec<f64> = start.clone();
    let mut qdc = vec![0.0; n];
    let mut diverged = None;
    for k in 0..steps {
        match ctl.evaluate(q, &qd, &qc, &qdc, &r, k as f64 * dt) {
            Ok(out) => {
                let acc = out.ext_qdd;
                for e in 0..n {
                    qc[e] += dt * qdc[e];
                    qdc[e] += dt * acc[e];
                }
                if qc
                    .iter()
                    .zip(relaxed)
                    .any(|(a, b)| (a - b).is_nan() || (a - b).abs() >= 10.0)
                {
                    diverged = Some(k);
                    break;
                }
            }
            Err(_) => {
                diverged = Some(k);
                break;
            }
        }
    }
    eprintln!(
        "{preset}/{gains}: implicit final error {final_error:.3e}, max excursion {max_excursion:.3e}, energy rise {energy_rise:.3e}; explicit Euler diverged at step {diverged:?}",
        gains = gains.source()
    );
    Outcome {
        implicit_final_error: final_error,
        implicit_max_excursion: max_excursion,
        implicit_energy_rise: energy_rise,
        explicit_diverged_at: diverged,
    }
}

#[test]
fn prismatic_extension_table1_implicit_stable_explicit_diverges() {
    let o = run("prismatic_extension", "paper_pe_w20", &[0.05], 4.0);
    assert!(
        o.implicit_max_excursion <= 0.05 + 1e-12,
        "bounded by the initial offset: {}",
        o.implicit_max_excursion
    );
    assert!(
        o.implicit_energy_rise <= 1e-12,
        "stored energy must not grow: {}",
        o.implicit_energy_rise
    );
    assert!(
        o.implicit_final_error < 1e-6,
        "converges to the RCM projection: {}",
        o.implicit_final_error
    );
    let k = o
        .explicit_diverged_at
        .expect("explicit Euler at 1 ms must diverge with c/m_c = 8100 1/s");
    assert!(k < 200, "diverges within 0.2 s, at step {k}");
}

#[test]
fn virtual_instrument_table2_implicit_stable_explicit_diverges() {
    let o = run(
        "virtual_instrument",
        "paper_vi_w20",
        &[0.05, -0.04, 0.02],
        20.0,
    );
    assert!(
        o.implicit_max_excursion < 0.1,
        "bounded: {}",
        o.implicit_max_excursion
    );
    assert!(
        o.implicit_energy_rise <= 1e-9,
        "stored energy must not grow: {}",
        o.implicit_energy_rise
    );
    assert!(
        o.implicit_final_error < 1e-4,
        "converges to the relaxed pose: {}",
        o.implicit_final_error
    );
    assert!(
        o.explicit_diverged_at.is_some(),
        "explicit Euler at 1 ms must diverge with Table 2 gains"
    );
}

#[test]
fn virtual_instrument_w100_implicit_stable() {
    let o = run(
        "virtual_instrument",
        "paper_vi_w100",
        &[0.05, -0.04, 0.02],
        20.0,
    );
    assert!(
        o.implicit_max_excursion < 0.1,
        "bounded: {}",
        o.implicit_max_excursion
    );
    assert!(
        o.implicit_energy_rise <= 1e-9,
        "stored energy must not grow: {}",
        o.implicit_energy_rise
    );
    assert!(
        o.implicit_final_error < 1e-4,
        "converges: {}",
        o.implicit_final_error
    );
    assert!(o.explicit_diverged_at.is_some());
}
