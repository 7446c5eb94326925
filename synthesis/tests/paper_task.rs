//! The paper's design task (PE and VI mechanisms, nine grid poses): prints synthesis
//! figures (continuous time and rate-aware at 1 kHz), the certificate of the paper's
//! Table 1 PE gains and sampled-data limits.
//! Slow (minutes); run explicitly:
//! `OPENBLAS_NUM_THREADS=1 cargo test --release -p trocar-synthesis --test paper_task -- --ignored --nocapture`
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::time::Instant;

use trocar_mechanism::Mechanism;
use trocar_synthesis::*;

fn poses(name: &str) -> Vec<LinearizedPose> {
    let root = env!("CARGO_MANIFEST_DIR");
    let urdf = format!("{root}/../models/panda_instrument.urdf");
    let model = Arc::new(trocar_dynamics::Model::from_urdf_file(&urdf).unwrap());
    let task = TaskSpec::from_file(format!("{root}/../config/tasks/paper_grid.toml")).unwrap();
    let mech = Arc::new(Mechanism::preset(name, model).unwrap());
    design_poses(&mech, &task)
        .unwrap()
        .into_iter()
        .map(|p| p.linearized)
        .collect()
}

fn rates(poses: &[LinearizedPose], k: &[f64], c: &[f64]) -> [Option<f64>; 2] {
    [0, 1].map(|d| {
        let search = RateSearch {
            delay_samples: d,
            ..RateSearch::default()
        };
        lowest_stable_rate(poses, k, c, &search).unwrap()
    })
}

#[test]
#[ignore]
fn paper_task_figures() {
    let pe = poses("prismatic_extension");
    let (w1, w2) = (Weight::Scalar(20.0), Weight::Scalar(0.0));
    let k = [2500.0, 3180.0, 1940.0, 0.131, 0.148, 3470.0, 4230.0, 1930.0];
    let c = [401.0, 572.0, 277.0, 0.56, 1.2, 810.0, 984.0, 359.0];
    let cert = certify(&pe, &k, &c, &w1, &w2, 1.0, Some(1000.0)).unwrap();
    let worst = cert.poses.iter().map(|p| p.hinf_norm).fold(0.0, f64::max);
    println!(
        "Table 1 PE gains: worst norm {worst:.4}, worst rho at 1 kHz (d = 1) {:.3}, lowest stable rate (d = 0, d = 1) {:?} Hz",
        cert.worst_sampled_radius().unwrap(),
        rates(&pe, &k, &c)
    );
    for (name, w) in [
        ("prismatic_extension", 20.0),
        ("virtual_instrument", 20.0),
        ("virtual_instrument", 100.0),
    ] {
        let poses = if name == "prismatic_extension" {
            pe.clone()
        } else {
            poses(name)
        };
        let spec = SynthesisSpec {
            w1: Weight::Scalar(w),
            ..SynthesisSpec::default()
        };
        let t = Instant::now();
        let r = synthesize(&poses, &spec).unwrap();
        let worst = r
            .certificate
            .poses
            .iter()
            .map(|p| p.hinf_norm)
            .fold(0.0, f64::max);
        println!(
            "{name}, W1 = {w}: {} in {} iterations, solver {:.2} s, total {:.2} s; worst norm {worst:.4}",
            r.solver.status,
            r.solver.iterations,
            r.solver.solve_time_s,
            t.elapsed().as_secs_f64()
        );
        println!("  k = {:.4?}\n  c = {:.4?}", r.k, r.c);
        println!(
            "  lowest stable rate (d = 0, d = 1): {:?} Hz",
            rates(&poses, &r.k, &r.c)
        );
        // Rate-aware design at 1 kHz with one sample of delay (the default sampling design).
        let spec = SynthesisSpec {
            control_rate_hz: Some(1000.0),
            ..spec
        };
        let t = Instant::now();
        let r = synthesize(&poses, &spec).unwrap();
        let worst = r
            .certificate
            .poses
            .iter()
            .map(|p| p.hinf_norm)
            .fold(0.0, f64::max);
        println!(
            "  at 1 kHz: {} solves, {} reductions, total {:.2} s; worst norm {worst:.4}, worst radius {:?}",
            r.solves,
            r.reductions,
            t.elapsed().as_secs_f64(),
            r.certificate.worst_sampled_radius()
        );
        println!("  k = {:.4?}\n  c = {:.4?}", r.k, r.c);
        println!(
            "  lowest stable rate (d = 0, d = 1): {:?} Hz",
            rates(&poses, &r.k, &r.c)
        );
        for p in &poses {
            assert!(sampled_spectral_radius(p, &r.k, &r.c, 1e-3).unwrap() < 1.0);
        }
    }
    for alpha in [1500.0, 2000.0] {
        let spec = SynthesisSpec {
            control_rate_hz: Some(1000.0),
            sampling: SamplingDesign::PoleRegion {
                alpha: Some(alpha),
                retries: 0,
            },
            ..SynthesisSpec::default()
        };
        let outcome = match synthesize(&pe, &spec) {
            Ok(r) => format!("certified, rho {:?}", r.certificate.worst_sampled_radius()),
            Err(SynthesisError::CertificationFailed(c)) => {
                format!("not certified, rho {:?}", c.worst_sampled_radius())
            }
            Err(e) => e.to_string(),
        };
        println!("PE at 1 kHz with alpha = {alpha}: {outcome}");
    }
}
