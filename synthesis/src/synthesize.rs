//! Top-level synthesis: validate, assemble, solve, read out, certify.

use serde::{Deserialize, Serialize};

use crate::certify::{Certificate, CertifySpec, CheckFailure, certify_models};
use crate::error::SynthesisError;
use crate::lmi::{GammaVar, LmiProblem, PoseLmiData, SolverReport, gains_from, solve};
use crate::pose::{LinearizedPose, PoseModel};
use crate::sampled::alpha_for_rate;
use crate::spec::{GammaMode, SamplingDesign, SynthesisSpec};

/// Certified gains and how they were obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthesisResult {
    /// Stiffness per spring-damper (dim n), N/m or N·m/rad.
    pub k: Vec<f64>,
    /// Damping per spring-damper (dim n), N·s/m or N·m·s/rad.
    pub c: Vec<f64>,
    /// `gamma` of the LMI (the given one, or the minimised one).
    pub gamma: f64,
    /// Pole-region bound of the accepted solve, 1/s (if any).
    pub alpha: Option<f64>,
    /// LMI solves run (more than one when `alpha` was halved after a failed check).
    pub solves: u32,
    /// Solver figures of the accepted solve.
    pub solver: SolverReport,
    /// Independent certificate (always `is_ok()` in a returned result).
    pub certificate: Certificate,
}

/// Synthesises `k`, `c` for the given poses; returns only certified gains.
pub fn synthesize(
    poses: &[LinearizedPose],
    spec: &SynthesisSpec,
) -> Result<SynthesisResult, SynthesisError> {
    spec.validate()?;
    let models = PoseModel::build_all(poses, spec.max_cond_jc)?;
    synthesize_models(&models, spec)
}

/// [`synthesize`] on prebuilt models.
pub fn synthesize_models(
    models: &[PoseModel],
    spec: &SynthesisSpec,
) -> Result<SynthesisResult, SynthesisError> {
    spec.validate()?;
    let first = models.first().ok_or(SynthesisError::NoPoses)?;
    let (n, m) = (first.n, first.m);
    let w1 = spec.w1.to_matrix(m, "w1")?;
    let w2 = spec.w2.to_matrix(m, "w2")?;
    let rate = spec.control_rate_hz;
    let mut data = Vec::with_capacity(models.len());
    for model in models {
        let ce = model.ce(&w1, &w2);
        if ce.nrows() == 0 {
            return Err(SynthesisError::InvalidSpec {
                field: "w1, w2",
                value: "0".into(),
                reason: "the weighted performance output is identically zero",
            });
        }
        data.push(PoseLmiData::new(model, &ce));
    }
    // Pole region only matters with a rate (or an explicit alpha).
    let (mut alpha, retries) = match (spec.sampling, rate) {
        (
            SamplingDesign::PoleRegion {
                alpha: Some(a),
                retries,
            },
            _,
        ) => (Some(a), retries),
        (
            SamplingDesign::PoleRegion {
                alpha: None,
                retries,
            },
            Some(r),
        ) => (Some(alpha_for_rate(r, spec.delay_samples)?), retries),
        _ => (None, 0),
    };
    let mut solves = 0;
    loop {
        let prob = LmiProblem {
            n,
            gamma: match spec.gamma {
                GammaMode::Fixed(g) => GammaVar::Fixed(g),
                GammaMode::Minimize => GammaVar::Minimize,
            },
            eps: spec.eps,
            gain_bound: spec.gain_bound,
            alpha,
            min_decay: spec.min_decay,
            settings: spec.solver,
        };
        let sol = solve(&prob, &data)?;
        solves += 1;
        let (k, c) = gains_from(&sol)?;
        let cspec = CertifySpec {
            w1: spec.w1.clone(),
            w2: spec.w2.clone(),
            gamma: sol.gamma,
            control_rate_hz: rate,
            delay_samples: spec.delay_samples,
            gain_bound: spec.gain_bound,
            min_decay: spec.min_decay,
        };
        let certificate = certify_models(models, &k, &c, &cspec)?;
        if certificate.is_ok() {
            return Ok(SynthesisResult {
                k,
                c,
                gamma: sol.gamma,
                alpha,
                solves,
                solver: sol.report,
                certificate,
            });
        }
        let only_sampling = certificate
            .failures
            .iter()
            .all(|f| matches!(f, CheckFailure::SampledUnstable { .. }));
        match alpha {
            Some(a) if only_sampling && solves <= retries && a / 2.0 > spec.min_decay => {
                alpha = Some(a / 2.0);
            }
            _ => return Err(SynthesisError::CertificationFailed(Box::new(certificate))),
        }
    }
}
