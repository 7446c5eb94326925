//! Sampling-aware design by per-spring gain caps (`SamplingDesign::GainCaps`), on the
//! light-slider fixture (a light virtual mass behind two springs the output needs, like the
//! prismatic extension's RCM springs). Run with `OPENBLAS_NUM_THREADS=1`.
#![allow(clippy::unwrap_used)]

use nalgebra::DMatrix;
use trocar_synthesis::synthetic::light_slider_poses;
use trocar_synthesis::*;

fn spec(rate: Option<f64>) -> SynthesisSpec {
    SynthesisSpec {
        w1: Weight::Scalar(20.0),
        gamma: GammaMode::Fixed(1.0),
        control_rate_hz: rate,
        sampling: SamplingDesign::GainCaps { retries: 8 },
        ..SynthesisSpec::default()
    }
}

fn worst_radius(poses: &[LinearizedPose], k: &[f64], c: &[f64], rate: f64) -> f64 {
    poses
        .iter()
        .map(|p| sampled_spectral_radius(p, k, c, 1.0 / rate).unwrap())
        .fold(0.0, f64::max)
}

/// Continuous design, and a rate (80 % of its lowest stable rate) at which it is unstable.
fn continuous_and_rate(poses: &[LinearizedPose]) -> (SynthesisResult, f64) {
    let cont = synthesize(poses, &spec(None)).unwrap();
    let f = lowest_stable_rate(poses, &cont.k, &cont.c, &RateSearch::default())
        .unwrap()
        .unwrap();
    let rate = 0.8 * f;
    assert!(
        worst_radius(poses, &cont.k, &cont.c, rate) > 1.0,
        "continuous design should be unstable at {rate} Hz"
    );
    (cont, rate)
}

/// Independent checks of a rate-aware result at `rate`.
fn assert_certified_at(poses: &[LinearizedPose], r: &SynthesisResult, rate: f64) {
    for j in 0..r.k.len() {
        assert!(r.k[j] > 0.0 && r.c[j] > 0.0, "k {:?} c {:?}", r.k, r.c);
    }
    // Stable at the rate and with the 10 % rate margin.
    for f in [rate, rate_caps::RATE_MARGIN * rate] {
        let rho = worst_radius(poses, &r.k, &r.c, f);
        assert!(rho < 1.0, "radius {rho} at {f} Hz");
    }
    let cert = certify(
        poses,
        &r.k,
        &r.c,
        &Weight::Scalar(20.0),
        &Weight::Scalar(0.0),
        1.0,
        Some(rate),
    )
    .unwrap();
    assert!(cert.is_ok(), "{}", cert.summary());
}

#[test]
fn capped_lmi_is_certified_where_the_continuous_design_is_unstable() {
    let poses = light_slider_poses(4, 3, 3, 3, 0.01);
    let (_, rate) = continuous_and_rate(&poses);
    let r = synthesize(&poses, &spec(Some(rate))).unwrap();
    assert_certified_at(&poses, &r, rate);
    // The LMI's own point under caps (no reduction after the solve), gains below the caps.
    assert_eq!(r.reductions, 0);
    assert!(r.solves >= 2);
    let caps = r.caps.as_ref().unwrap();
    assert!(caps.iter().any(|c| c.c_max.is_some()));
    for (j, cap) in caps.iter().enumerate() {
        assert!(cap.k_max.is_none_or(|v| r.k[j] <= v * (1.0 + 1e-9)));
        assert!(cap.c_max.is_none_or(|v| r.c[j] <= v * (1.0 + 1e-9)));
    }
}

#[test]
fn gain_reduction_is_certified_where_the_continuous_design_is_unstable() {
    let poses = light_slider_poses(4, 3, 3, 1, 0.01);
    let (cont, rate) = continuous_and_rate(&poses);
    let r = synthesize(&poses, &spec(Some(rate))).unwrap();
    assert_certified_at(&poses, &r, rate);
    assert!(r.reductions > 0, "expected the direct reduction path");
    assert!(r.note.is_some());
    // Only reductions of the LMI point: no gain above the continuous design's, and the
    // slider springs (the fast mode) reduced.
    for j in 0..r.k.len() {
        assert!(r.k[j] <= cont.k[j] * (1.0 + 1e-12) && r.c[j] <= cont.c[j] * (1.0 + 1e-12));
    }
    assert!(r.c[3] < 0.9 * cont.c[3] && r.c[4] < 0.9 * cont.c[4]);
}

#[test]
fn too_low_a_rate_is_a_clear_sampling_error() {
    let poses = light_slider_poses(4, 3, 3, 1, 0.01);
    let (_, rate) = continuous_and_rate(&poses);
    let low = rate / 8.0;
    match synthesize(&poses, &spec(Some(low))) {
        Err(e @ SynthesisError::SamplingInfeasible { .. }) => {
            let SynthesisError::SamplingInfeasible {
                rate_hz,
                delay_samples,
                ref reason,
                ..
            } = e
            else {
                unreachable!()
            };
            assert_eq!(rate_hz, low);
            assert_eq!(delay_samples, 1);
            let text = e.to_string();
            assert!(text.contains("Hz") && text.contains("delay"), "{text}");
            assert!(
                reason.contains("not solvable") || reason.contains("NormAboveGamma"),
                "{reason}"
            );
        }
        other => panic!("expected SamplingInfeasible, got {other:?}"),
    }
}

#[test]
fn rule_caps_match_the_single_mass_limit() {
    // One spring on a mass m: the cap is exactly 2 alpha m on c and alpha^2 m on k.
    let m = 0.25;
    let model = PoseModel::new(
        &LinearizedPose {
            name: "mass".into(),
            m_e: DMatrix::from_element(1, 1, m),
            j_c: DMatrix::from_element(1, 1, 1.0),
            j_d: DMatrix::from_element(1, 1, 1.0),
        },
        1e10,
        None,
    )
    .unwrap();
    let rate = 500.0;
    let alpha = alpha_for_rate(rate, 1).unwrap();
    let caps = caps_for_rate(std::slice::from_ref(&model), &[1e6], &[1e4], rate, 1).unwrap();
    let (kc, cc) = (caps[0].k_max.unwrap(), caps[0].c_max.unwrap());
    assert!((cc - 2.0 * alpha * m).abs() < 1e-9 * cc, "{cc}");
    assert!((kc - alpha * alpha * m).abs() < 1e-9 * kc, "{kc}");
    // Gains already below the limits get no cap.
    let caps = caps_for_rate(std::slice::from_ref(&model), &[1.0], &[1.0], rate, 1).unwrap();
    assert_eq!(caps[0], SpringCap::default());
}

#[test]
fn rule_caps_bound_every_modal_rate() {
    let poses = light_slider_poses(4, 3, 3, 7, 0.01);
    let models = PoseModel::build_all(&poses, 1e10).unwrap();
    let k = vec![400.0; 5];
    let c = vec![60.0; 5];
    let rate = 200.0;
    let (c_lim, k_lim) = rate_caps::rate_limits(rate, 1).unwrap();
    let caps = caps_for_rate(&models, &k, &c, rate, 1).unwrap();
    let capped = |g: &[f64], pick: &dyn Fn(&SpringCap) -> Option<f64>| -> Vec<f64> {
        g.iter()
            .zip(&caps)
            .map(|(v, cap)| pick(cap).unwrap_or(*v))
            .collect()
    };
    let kc = capped(&k, &|c| c.k_max);
    let cc = capped(&c, &|c| c.c_max);
    // Eigenvalues of Lambda^-1 diag(g) by the general (non-symmetric) eigen solver.
    for m in &models {
        for (g, lim) in [(&kc, k_lim), (&cc, c_lim)] {
            let a =
                &m.lambda_inv * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(g));
            let ev = eigenvalues(&a).unwrap();
            for z in ev {
                assert!(z.im.abs() < 1e-6 * z.norm().max(1.0));
                assert!(z.re <= lim * (1.0 + 1e-9), "{} > {lim}", z.re);
            }
        }
    }
    // The slider springs carry the fast mode and are capped.
    assert!(caps[3].c_max.is_some() && caps[4].c_max.is_some());
    // Caps only lower the gains.
    for j in 0..5 {
        assert!(kc[j] <= k[j] && cc[j] <= c[j]);
    }
}

#[test]
fn radius_sensitivities_match_a_finite_difference_of_the_public_radius() {
    let poses = light_slider_poses(4, 3, 1, 12, 0.01);
    let model = PoseModel::new(&poses[0], 1e10, None).unwrap();
    let (k, c) = (
        vec![30.0, 20.0, 25.0, 15.0, 15.0],
        vec![5.0, 4.0, 6.0, 4.0, 4.0],
    );
    let t = 1.0 / 300.0;
    let (r, sk, sc) = radius_sensitivities(&model, &k, &c, t, 1).unwrap();
    assert!((r - sampled_spectral_radius(&poses[0], &k, &c, t).unwrap()).abs() < 1e-12);
    // d rho / d ln g: central difference on the public function, relative step 1e-4.
    for j in 0..5 {
        for (which, s) in [(0, sk[j]), (1, sc[j])] {
            let mut lo = (k.clone(), c.clone());
            let mut hi = (k.clone(), c.clone());
            let h = 1e-4;
            if which == 0 {
                lo.0[j] *= 1.0 - h;
                hi.0[j] *= 1.0 + h;
            } else {
                lo.1[j] *= 1.0 - h;
                hi.1[j] *= 1.0 + h;
            }
            let d = (sampled_spectral_radius(&poses[0], &hi.0, &hi.1, t).unwrap()
                - sampled_spectral_radius(&poses[0], &lo.0, &lo.1, t).unwrap())
                / (2.0 * h);
            assert!(
                (s - d).abs() < 2e-3 * d.abs().max(1e-3),
                "spring {j}/{which}: {s} vs {d}"
            );
        }
    }
}
