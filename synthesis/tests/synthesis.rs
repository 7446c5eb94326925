//! End-to-end tests of synthesis, certification and the sampled-data check.
//! Run with `OPENBLAS_NUM_THREADS=1` (the SDP cones use OpenBLAS).
#![allow(clippy::unwrap_used)]

use nalgebra::{Complex, DMatrix};
use trocar_synthesis::synthetic::random_poses;
use trocar_synthesis::*;

fn msd_pose(m: f64) -> LinearizedPose {
    LinearizedPose {
        name: "msd".into(),
        m_e: DMatrix::from_element(1, 1, m),
        j_c: DMatrix::from_element(1, 1, 1.0),
        j_d: DMatrix::from_element(1, 1, 1.0),
    }
}

/// Closed-form peak of |1 / (m s^2 + c s + k)| over s = jw.
fn msd_peak(m: f64, c: f64, k: f64) -> f64 {
    let w2 = (2.0 * m * k - c * c) / (2.0 * m * m);
    if w2 <= 0.0 {
        1.0 / k
    } else {
        1.0 / ((k - m * w2).powi(2) + c * c * w2).sqrt()
    }
}

/// `sigma_max` of the joint-space transfer `W1 J_d (M s^2 + J_c^T C J_c s + J_c^T K J_c)^-1 J_d^T`
/// at `s = jw`: independent of the spring-coordinate state space used by the crate.
fn joint_space_gain(p: &LinearizedPose, k: &[f64], c: &[f64], w1: f64, w: f64) -> f64 {
    let n = k.len();
    let kd = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(k));
    let cd = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(c));
    let kq = p.j_c.transpose() * kd * &p.j_c;
    let cq = p.j_c.transpose() * cd * &p.j_c;
    let d = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(kq[(i, j)] - w * w * p.m_e[(i, j)], w * cq[(i, j)])
    });
    let jdt = p.j_d.transpose().map(|v| Complex::new(v, 0.0));
    let x = d.lu().solve(&jdt).unwrap();
    let g = p.j_d.map(|v| Complex::new(v * w1, 0.0)) * x;
    g.svd(false, false).singular_values.max()
}

fn toy_spec() -> SynthesisSpec {
    SynthesisSpec {
        w1: Weight::Scalar(20.0),
        gamma: GammaMode::Fixed(1.0),
        ..SynthesisSpec::default()
    }
}

#[test]
fn one_dof_certificate_norm_matches_closed_form() {
    for &(m, k, c, w1) in &[
        (1.0, 400.0, 4.0, 20.0),
        (0.2, 50.0, 30.0, 5.0),
        (3.0, 1e4, 50.0, 100.0),
    ] {
        let exact = w1 * msd_peak(m, c, k);
        let gamma = exact * 1.01;
        let cert = certify(
            &[msd_pose(m)],
            &[k],
            &[c],
            &Weight::Scalar(w1),
            &Weight::Scalar(0.0),
            gamma,
            None,
        )
        .unwrap();
        assert!(cert.is_ok(), "{}", cert.summary());
        let got = cert.poses[0].hinf_norm;
        assert!((got - exact).abs() < 3e-6 * exact, "{got} vs {exact}");
        // The certificate's own sweep is a coarse lower bound.
        let sweep = cert.poses[0].sweep_peak;
        assert!(
            sweep <= exact * (1.0 + 1e-9) && sweep > 0.9 * exact,
            "{sweep} vs {exact}"
        );
        // Just below the norm, the same gains must be rejected.
        let cert = certify(
            &[msd_pose(m)],
            &[k],
            &[c],
            &Weight::Scalar(w1),
            &Weight::Scalar(0.0),
            exact * 0.999,
            None,
        )
        .unwrap();
        assert!(matches!(
            cert.failures[..],
            [CheckFailure::NormAboveGamma { .. }]
        ));
    }
}

#[test]
fn one_dof_sampled_radius_matches_discrete_polynomial() {
    // m x'' = u, ZOH, u_k = -(k x_{k-1} + c v_{k-1}): z (z-1)^2 + a (z+1) + b (z-1) = 0.
    let (m, k, c, t) = (0.5, 2e4, 60.0, 1e-3);
    let (a, b) = (k * t * t / (2.0 * m), c * t / m);
    // Roots by Durand–Kerner.
    let p = |z: Complex<f64>| ((z - 2.0) * z + (1.0 + a + b)) * z + (a - b);
    let mut z = [
        Complex::new(1.0, 0.0),
        Complex::new(0.4, 0.9),
        Complex::new(-0.65, 0.72),
    ];
    for _ in 0..500 {
        for i in 0..3 {
            let mut d = Complex::new(1.0, 0.0);
            for j in 0..3 {
                if j != i {
                    d *= z[i] - z[j];
                }
            }
            z[i] -= p(z[i]) / d;
        }
    }
    let exact = z.iter().map(|r| r.norm()).fold(0.0, f64::max);
    let rho = sampled_spectral_radius(&msd_pose(m), &[k], &[c], t).unwrap();
    assert!((rho - exact).abs() < 1e-9, "{rho} vs {exact}");
}

#[test]
fn sampled_radius_matches_a_joint_space_simulation() {
    // Two poses' worth of physics: simulate M q'' = tau with tau held over each period and
    // computed from the state one period earlier; compare the growth rate with log(rho).
    let poses = random_poses(3, 2, 1, 5);
    let p = &poses[0];
    let k = [3e4, 2e4, 4e4];
    let c = [20.0, 30.0, 10.0];
    let t = 1e-3;
    let rho = sampled_spectral_radius(p, &k, &c, t).unwrap();
    assert!(
        rho > 1.0,
        "this stiff loop is expected to be unstable at 1 kHz (rho = {rho})"
    );
    let minv = p.m_e.clone().try_inverse().unwrap();
    let kd = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&k));
    let cd = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&c));
    let mut q = nalgebra::DVector::from_column_slice(&[1e-3, -2e-3, 0.5e-3]);
    let mut qd = nalgebra::DVector::zeros(3);
    let mut tau = nalgebra::DVector::zeros(3);
    let mut log_growth = 0.0;
    for step in 0..1400 {
        // Torque answering the current state, applied from the next period on.
        let z = &p.j_c * &q;
        let zd = &p.j_c * &qd;
        let next_tau = -(p.j_c.transpose() * (&kd * z + &cd * zd));
        let acc = &minv * &tau;
        q += &qd * t + &acc * (0.5 * t * t);
        qd += acc * t;
        tau = next_tau;
        // Renormalise (the loop is linear) and accumulate the log growth after a transient.
        let norm = (q.norm_squared() + (t * qd.norm()).powi(2)).sqrt();
        q /= norm;
        qd /= norm;
        tau /= norm;
        if step >= 400 {
            log_growth += norm.ln();
        }
    }
    let rate = log_growth / 1000.0;
    assert!(
        (rate - rho.ln()).abs() < 0.01 * rho.ln().abs(),
        "{rate} vs {}",
        rho.ln()
    );
}

#[test]
fn toy_problem_is_feasible_and_certified() {
    let poses = random_poses(4, 3, 3, 1);
    let res = synthesize(&poses, &toy_spec()).unwrap();
    assert!(res.certificate.is_ok());
    assert!(res.solver.status == "Solved" || res.solver.status == "AlmostSolved");
    for j in 0..4 {
        assert!(res.k[j] > 0.0 && res.c[j] > 0.0);
    }
    for (p, pc) in poses.iter().zip(&res.certificate.poses) {
        assert!(pc.hinf_norm < 1.0 && pc.spectral_abscissa < -0.1);
        // Independent joint-space frequency sweep: never above the certified norm, and
        // close to it on a fine grid around the peak.
        let mut peak: f64 = 0.0;
        for i in 0..4000 {
            let w = 1e-2 * 1e6f64.powf(i as f64 / 3999.0);
            peak = peak.max(joint_space_gain(p, &res.k, &res.c, 20.0, w));
        }
        peak = peak.max(joint_space_gain(p, &res.k, &res.c, 20.0, 0.0));
        peak = peak.max(joint_space_gain(p, &res.k, &res.c, 20.0, pc.peak_rad_s));
        assert!(
            peak <= pc.hinf_norm * (1.0 + 1e-8),
            "{peak} > {}",
            pc.hinf_norm
        );
        assert!(
            peak >= pc.hinf_norm * (1.0 - 1e-3),
            "{peak} << {}",
            pc.hinf_norm
        );
    }
}

#[test]
fn synthesis_is_reproducible() {
    let poses = random_poses(4, 3, 3, 2);
    let a = synthesize(&poses, &toy_spec()).unwrap();
    let b = synthesize(&poses, &toy_spec()).unwrap();
    assert_eq!(a.k, b.k);
    assert_eq!(a.c, b.c);
}

#[test]
fn heavier_weight_gives_stiffer_gains() {
    let poses = random_poses(4, 3, 3, 3);
    let soft = synthesize(&poses, &toy_spec()).unwrap();
    let spec = SynthesisSpec {
        w1: Weight::Scalar(100.0),
        ..toy_spec()
    };
    let stiff = synthesize(&poses, &spec).unwrap();
    let sum = |v: &[f64]| v.iter().sum::<f64>();
    assert!(
        sum(&stiff.k) > 2.0 * sum(&soft.k),
        "{:?} vs {:?}",
        stiff.k,
        soft.k
    );
}

#[test]
fn velocity_weight_enters_the_norm() {
    let poses = random_poses(3, 2, 2, 4);
    let spec = SynthesisSpec {
        w2: Weight::Scalar(2.0),
        ..toy_spec()
    };
    let res = synthesize(&poses, &spec).unwrap();
    // The same gains measured without the velocity channel have a smaller norm.
    let cert = certify(
        &poses,
        &res.k,
        &res.c,
        &Weight::Scalar(20.0),
        &Weight::Scalar(0.0),
        1.0,
        None,
    )
    .unwrap();
    for (a, b) in res.certificate.poses.iter().zip(&cert.poses) {
        assert!(b.hinf_norm <= a.hinf_norm * (1.0 + 1e-9));
    }
}

#[test]
fn tampered_gains_are_rejected_with_the_right_check() {
    let poses = random_poses(4, 3, 3, 1);
    let res = synthesize(&poses, &toy_spec()).unwrap();
    let (w1, w2) = (Weight::Scalar(20.0), Weight::Scalar(0.0));

    let mut c = res.c.clone();
    c[2] = -c[2];
    let cert = certify(&poses, &res.k, &c, &w1, &w2, 1.0, None).unwrap();
    assert!(!cert.is_ok());
    assert!(cert.failures.iter().any(
        |f| matches!(f, CheckFailure::NonPositiveDamping { spring: 2, value } if *value < 0.0)
    ));
    assert!(
        !cert
            .failures
            .iter()
            .any(|f| matches!(f, CheckFailure::NonPositiveStiffness { .. }))
    );

    let mut k = res.k.clone();
    k[1] /= 100.0;
    let cert = certify(&poses, &k, &res.c, &w1, &w2, 1.0, None).unwrap();
    assert!(!cert.is_ok());
    assert!(
        cert.failures
            .iter()
            .all(|f| matches!(f, CheckFailure::NormAboveGamma { .. }))
    );
    let worst = cert.poses.iter().map(|p| p.hinf_norm).fold(0.0, f64::max);
    assert!(worst > 1.0 && cert.worst_gamma_margin() < 0.0);
}

#[test]
fn minimised_gamma_respects_the_gain_bound() {
    let poses = random_poses(4, 3, 3, 6);
    let bound = GainBound {
        k_max: 2e3,
        c_max: 2e2,
    };
    let spec = SynthesisSpec {
        gamma: GammaMode::Minimize,
        gain_bound: Some(bound),
        ..toy_spec()
    };
    let res = synthesize(&poses, &spec).unwrap();
    let fixed = synthesize(&poses, &toy_spec()).unwrap();
    assert!(res.gamma < 1.0);
    for j in 0..4 {
        assert!(res.k[j] <= bound.k_max && res.c[j] <= bound.c_max);
    }
    for pc in &res.certificate.poses {
        assert!(pc.hinf_norm < res.gamma);
    }
    assert!(res.certificate.worst_gamma_margin() > 0.0);
    assert!(fixed.certificate.poses[0].hinf_norm > res.certificate.poses[0].hinf_norm);
    // Without a bound, minimising gamma is refused.
    let bad = SynthesisSpec {
        gain_bound: None,
        ..spec
    };
    assert!(matches!(
        synthesize(&poses, &bad),
        Err(SynthesisError::InvalidSpec {
            field: "gain_bound",
            ..
        })
    ));
}

fn stiff_spec(rate: Option<f64>, sampling: SamplingDesign) -> SynthesisSpec {
    SynthesisSpec {
        gamma: GammaMode::Minimize,
        gain_bound: Some(GainBound {
            k_max: 1e7,
            c_max: 1e5,
        }),
        control_rate_hz: rate,
        sampling,
        ..toy_spec()
    }
}

#[test]
fn pole_region_design_is_stable_at_the_control_rate() {
    let poses = random_poses(4, 3, 3, 7);
    let rate = 1000.0;
    // Unconstrained: very stiff, unstable when sampled at 1 kHz with one sample of delay.
    let stiff = synthesize(&poses, &stiff_spec(None, SamplingDesign::Certify)).unwrap();
    let worst = poses
        .iter()
        .map(|p| sampled_spectral_radius(p, &stiff.k, &stiff.c, 1.0 / rate).unwrap())
        .fold(0.0, f64::max);
    assert!(
        worst > 1.0,
        "stiff design unexpectedly stable at 1 kHz: rho = {worst}"
    );
    // Certifying it at 1 kHz fails with the sampled check.
    let spec = stiff_spec(Some(rate), SamplingDesign::Certify);
    match synthesize(&poses, &spec) {
        Err(SynthesisError::CertificationFailed(c)) => {
            assert!(
                c.failures
                    .iter()
                    .all(|f| matches!(f, CheckFailure::SampledUnstable { .. }))
            );
        }
        other => panic!("expected a sampled-data failure, got {other:?}"),
    }
    // Pole region from the rate: certified at 1 kHz, every pole right of -alpha.
    let spec = stiff_spec(
        Some(rate),
        SamplingDesign::PoleRegion {
            alpha: None,
            retries: 0,
        },
    );
    let res = synthesize(&poses, &spec).unwrap();
    let alpha = res.alpha.unwrap();
    assert!((alpha - alpha_for_rate(rate, 1).unwrap()).abs() < 1e-9);
    for p in &poses {
        assert!(sampled_spectral_radius(p, &res.k, &res.c, 1.0 / rate).unwrap() < 1.0);
        let model = PoseModel::new(p, 1e10, None).unwrap();
        let ev = eigenvalues(&model.closed_loop(&res.k, &res.c)).unwrap();
        assert!(
            ev.iter().all(|z| z.re >= -alpha * (1.0 + 1e-6)),
            "pole left of -alpha"
        );
    }
    assert!(res.certificate.worst_sampled_radius().unwrap() < 1.0);
}

#[test]
fn lowest_stable_rate_is_consistent() {
    let poses = random_poses(4, 3, 3, 7);
    let stiff = synthesize(&poses, &stiff_spec(None, SamplingDesign::Certify)).unwrap();
    let search = RateSearch::default();
    let f = lowest_stable_rate(&poses, &stiff.k, &stiff.c, &search)
        .unwrap()
        .unwrap();
    assert!(
        f > 1000.0,
        "stiff gains should need more than 1 kHz, got {f}"
    );
    let worst = |rate: f64| {
        poses
            .iter()
            .map(|p| sampled_spectral_radius(p, &stiff.k, &stiff.c, 1.0 / rate).unwrap())
            .fold(0.0, f64::max)
    };
    assert!(worst(f) < 1.0);
    assert!(worst(f * (1.0 - 2.0 * search.rel_tol)) >= 1.0);
    for i in 0..40 {
        let g = f * (search.max_hz / f).powf(i as f64 / 39.0);
        assert!(
            worst(g) < 1.0,
            "unstable at {g} Hz, above the reported {f} Hz"
        );
    }
    // Below: unstable on a coarse grid down to a tenth of the rate.
    for i in 1..20 {
        let g = f * 0.1f64.powf(i as f64 / 19.0);
        assert!(
            worst(g) >= 1.0,
            "stable at {g} Hz, below the reported {f} Hz"
        );
    }
}

#[test]
fn singular_jc_names_pose_and_condition() {
    let mut poses = random_poses(3, 2, 2, 8);
    poses[1].name = "grid(1,2)".into();
    let col = poses[1].j_c.column(0).into_owned();
    poses[1].j_c.set_column(2, &(col * 2.0));
    match synthesize(&poses, &toy_spec()) {
        Err(SynthesisError::SingularJc { pose, cond, .. }) => {
            assert_eq!(pose, "grid(1,2)");
            assert!(cond > 1e10);
        }
        other => panic!("expected SingularJc, got {other:?}"),
    }
}

#[test]
fn bad_dimensions_are_named() {
    let mut poses = random_poses(3, 2, 2, 9);
    poses[1].j_d = DMatrix::zeros(2, 4);
    match synthesize(&poses, &toy_spec()) {
        Err(SynthesisError::BadDimensions { pose, what, .. }) => {
            assert_eq!(pose, "pose1");
            assert_eq!(what, "j_d");
        }
        other => panic!("expected BadDimensions, got {other:?}"),
    }
    let poses = random_poses(3, 2, 2, 9);
    let err = certify(
        &poses,
        &[1.0, 2.0],
        &[1.0, 2.0, 3.0],
        &Weight::Scalar(1.0),
        &Weight::Scalar(0.0),
        1.0,
        None,
    );
    assert!(matches!(
        err,
        Err(SynthesisError::GainLength {
            what: "k",
            got: 2,
            expected: 3
        })
    ));
}

#[test]
fn infeasible_problem_reports_the_solver_status() {
    // Poles confined right of -1/s cannot reach gamma = 1e-3.
    let poses = random_poses(3, 2, 2, 10);
    let spec = SynthesisSpec {
        gamma: GammaMode::Fixed(1e-3),
        sampling: SamplingDesign::PoleRegion {
            alpha: Some(1.0),
            retries: 0,
        },
        min_decay: 0.0,
        ..toy_spec()
    };
    match synthesize(&poses, &spec) {
        Err(SynthesisError::Infeasible { status, .. }) => {
            assert!(status.contains("Infeasible"), "status {status}");
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }
}

#[test]
fn too_large_alpha_is_halved_until_the_sampled_check_passes() {
    let poses = random_poses(4, 3, 3, 7);
    let rate = 1000.0;
    let sampling = |retries| SamplingDesign::PoleRegion {
        alpha: Some(8000.0),
        retries,
    };
    match synthesize(&poses, &stiff_spec(Some(rate), sampling(0))) {
        Err(SynthesisError::CertificationFailed(c)) => {
            assert!(
                c.failures
                    .iter()
                    .all(|f| matches!(f, CheckFailure::SampledUnstable { .. }))
            );
        }
        other => panic!("expected a sampled-data failure, got {other:?}"),
    }
    let res = synthesize(&poses, &stiff_spec(Some(rate), sampling(6))).unwrap();
    assert!(res.solves > 1);
    assert_eq!(
        res.alpha.unwrap(),
        8000.0 / 2f64.powi(res.solves as i32 - 1)
    );
    assert!(res.certificate.worst_sampled_radius().unwrap() < 1.0);
}

#[test]
fn springs_unseen_by_the_output_get_small_gains_and_the_decay_floor() {
    // Make springs 1 and 2 invisible to z_d: zero columns of H = J_d J_c^-1.
    let mut poses = random_poses(4, 3, 3, 11);
    for p in &mut poses {
        let mut h = &p.j_d * p.j_c.clone().try_inverse().unwrap();
        h.column_mut(1).fill(0.0);
        h.column_mut(2).fill(0.0);
        p.j_d = h * &p.j_c;
    }
    let spec = toy_spec();
    let res = synthesize(&poses, &spec).unwrap();
    let seen = res.k[0].min(res.k[3]);
    for j in [1, 2] {
        assert!(res.k[j] > 0.0 && res.k[j] < 0.05 * seen, "k = {:?}", res.k);
    }
    for pc in &res.certificate.poses {
        assert!(pc.spectral_abscissa < -spec.min_decay);
        assert!(
            pc.spectral_abscissa > -10.0 * spec.min_decay,
            "decay floor not active"
        );
    }
}
