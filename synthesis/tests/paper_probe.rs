#![allow(clippy::unwrap_used)]
use std::sync::Arc;
use trocar_mechanism::Mechanism;
use trocar_synthesis::*;

#[test]
#[ignore]
fn probe() {
    let urdf = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/panda_instrument.urdf"
    );
    let model = Arc::new(trocar_dynamics::Model::from_urdf_file(urdf).unwrap());
    let task = TaskSpec::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/tasks/paper_grid.toml"
    ))
    .unwrap();
    let pe_k = [2500.0, 3180.0, 1940.0, 0.131, 0.148, 3470.0, 4230.0, 1930.0];
    let pe_c = [401.0, 572.0, 277.0, 0.56, 1.2, 810.0, 984.0, 359.0];
    for (name, w1) in [
        ("prismatic_extension", 20.0),
        ("virtual_instrument", 20.0),
        ("virtual_instrument", 100.0),
    ] {
        let m = Arc::new(Mechanism::preset(name, model.clone()).unwrap());
        let poses: Vec<LinearizedPose> = design_poses(&m, &task)
            .unwrap()
            .into_iter()
            .map(|p| p.linearized)
            .collect();
        for p in &poses {
            let l = PoseModel::new(p, 1e12, None).unwrap();
            eprintln!(
                "{} cond {:.3e} lambda diag {:.3?}",
                p.name,
                l.cond_j_c,
                l.lambda().unwrap().diagonal().as_slice()
            );
        }
        if name == "prismatic_extension" {
            let cert = certify(
                &poses,
                &pe_k,
                &pe_c,
                &Weight::Scalar(20.0),
                &Weight::Scalar(0.0),
                1.0,
                Some(1000.0),
            )
            .unwrap();
            eprintln!("paper PE gains: {}", cert.summary());
            for pc in &cert.poses {
                eprintln!(
                    "  {} hinf {:.4} abs {:.3e} rho {:?}",
                    pc.name, pc.hinf_norm, pc.spectral_abscissa, pc.sampled_radius
                );
            }
        }
        if name != "prismatic_extension" {
            continue;
        }
        for d in [0usize, 1] {
            let search = RateSearch {
                delay_samples: d,
                ..RateSearch::default()
            };
            eprintln!(
                "paper PE gains d={d}: lowest stable rate {:?}",
                lowest_stable_rate(&poses, &pe_k, &pe_c, &search).unwrap()
            );
        }
        let r = synthesize(
            &poses,
            &SynthesisSpec {
                w1: Weight::Scalar(w1),
                ..SynthesisSpec::default()
            },
        )
        .unwrap();
        for d in [0usize, 1] {
            let search = RateSearch {
                delay_samples: d,
                ..RateSearch::default()
            };
            eprintln!(
                "least-gain PE d={d}: lowest stable rate {:?}",
                lowest_stable_rate(&poses, &r.k, &r.c, &search).unwrap()
            );
        }
        let spec = SynthesisSpec {
            w1: Weight::Scalar(w1),
            control_rate_hz: Some(1000.0),
            sampling: SamplingDesign::PoleRegion {
                alpha: Some(1500.0),
                retries: 0,
            },
            ..SynthesisSpec::default()
        };
        match synthesize(&poses, &spec) {
            Ok(r) => eprintln!(
                "alpha 1500 ok rho {:?}",
                r.certificate.worst_sampled_radius()
            ),
            Err(SynthesisError::CertificationFailed(c)) => {
                eprintln!("alpha 1500 cert fail rho {:?}", c.worst_sampled_radius())
            }
            Err(e) => eprintln!("alpha 1500 {e}"),
        }
    }
}
