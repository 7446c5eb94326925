//! Certification of a gain set, independent of the LMI solver: positivity, Hurwitz
//! closed loops, H-infinity norms below `gamma` (Hamiltonian test, cross-checked by a
//! frequency sweep), gain bounds, and sampled-data stability at the control rate.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::eigen::eigenvalues;
use crate::error::SynthesisError;
use crate::hinf::{hinf_norm, peak_gain_sweep};
use crate::pose::{LinearizedPose, PoseModel};
use crate::sampled::{check_gains, sampled_spectral_radius_model};
use crate::spec::{GainBound, Weight};

/// What the gains are checked against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CertifySpec {
    /// Weight on exogenous positions (m x m).
    pub w1: Weight,
    /// Weight on exogenous velocities (m x m).
    pub w2: Weight,
    /// Required bound on the H-infinity norm from `F_d` to `e` at every pose.
    pub gamma: f64,
    /// Control rate, Hz; `None` skips the sampled-data check.
    pub control_rate_hz: Option<f64>,
    /// Delay model of the sampled-data check, samples (see [`crate::sampled`]).
    pub delay_samples: usize,
    /// Optional bound on every `|k_j|`, `|c_j|`.
    pub gain_bound: Option<GainBound>,
    /// Required decay rate, 1/s: every closed-loop pole must have real part `< -min_decay`
    /// (0 = Hurwitz only).
    pub min_decay: f64,
}

/// Per-pose figures of a certificate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseCertificate {
    /// Pose name.
    pub name: String,
    /// 2-norm condition number of `J_c`.
    pub cond_j_c: f64,
    /// Largest real part of the continuous closed-loop poles, 1/s (must be < 0).
    pub spectral_abscissa: f64,
    /// Fastest closed-loop pole modulus, rad/s.
    pub fastest_pole_rad_s: f64,
    /// Certified upper bound of the H-infinity norm `F_d -> e`.
    pub hinf_norm: f64,
    /// Verified lower bound of the same norm.
    pub hinf_lower: f64,
    /// Frequency of the peak, rad/s.
    pub peak_rad_s: f64,
    /// `gamma - hinf_norm` (must be > 0).
    pub gamma_margin: f64,
    /// Peak of a log-spaced frequency sweep (cross-check; must not exceed `hinf_norm`).
    pub sweep_peak: f64,
    /// Spectral radius of the sampled closed loop at the control rate (must be < 1).
    pub sampled_radius: Option<f64>,
}

/// One failed check, with the offending value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CheckFailure {
    /// `k_j <= 0` (or not finite).
    NonPositiveStiffness {
        /// Spring index.
        spring: usize,
        /// Value.
        value: f64,
    },
    /// `c_j <= 0` (or not finite).
    NonPositiveDamping {
        /// Spring index.
        spring: usize,
        /// Value.
        value: f64,
    },
    /// `|k_j|` or `|c_j|` above the bound.
    GainAboveBound {
        /// Spring index.
        spring: usize,
        /// `"k"` or `"c"`.
        which: String,
        /// Value.
        value: f64,
        /// Bound.
        bound: f64,
    },
    /// Closed loop not Hurwitz at a pose.
    NotHurwitz {
        /// Pose name.
        pose: String,
        /// Spectral abscissa, 1/s.
        abscissa: f64,
    },
    /// Hurwitz, but some pole is slower than the required decay rate.
    SlowDecay {
        /// Pose name.
        pose: String,
        /// Spectral abscissa, 1/s.
        abscissa: f64,
        /// Required decay rate, 1/s.
        min_decay: f64,
    },
    /// H-infinity norm not below `gamma`.
    NormAboveGamma {
        /// Pose name.
        pose: String,
        /// Certified norm.
        norm: f64,
        /// Required bound.
        gamma: f64,
    },
    /// Sampled closed loop not stable at the control rate.
    SampledUnstable {
        /// Pose name.
        pose: String,
        /// Rate, Hz.
        rate_hz: f64,
        /// Spectral radius (>= 1).
        radius: f64,
    },
    /// The frequency sweep found a larger gain than the Hamiltonian bound.
    Inconsistent {
        /// Pose name.
        pose: String,
        /// Sweep peak.
        sweep: f64,
        /// Hamiltonian bound.
        bound: f64,
    },
    /// A numerical step failed at a pose.
    Numerical {
        /// Pose name.
        pose: String,
        /// What failed.
        detail: String,
    },
}

/// Outcome of [`certify`]: figures per pose and every failed check. Gains are acceptable
/// only if [`Certificate::is_ok`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// What was checked.
    pub spec: CertifySpec,
    /// Stiffnesses checked (dim n).
    pub k: Vec<f64>,
    /// Dampings checked (dim n).
    pub c: Vec<f64>,
    /// Per-pose figures.
    pub poses: Vec<PoseCertificate>,
    /// Failed checks (empty = certified).
    pub failures: Vec<CheckFailure>,
}

impl Certificate {
    /// True iff every check passed.
    pub fn is_ok(&self) -> bool {
        self.failures.is_empty()
    }

    /// Smallest `gamma - ||G_i||_inf` over poses.
    pub fn worst_gamma_margin(&self) -> f64 {
        self.poses
            .iter()
            .map(|p| p.gamma_margin)
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest sampled spectral radius over poses, if checked.
    pub fn worst_sampled_radius(&self) -> Option<f64> {
        self.poses
            .iter()
            .filter_map(|p| p.sampled_radius)
            .reduce(f64::max)
    }

    /// One line per failure (or "certified").
    pub fn summary(&self) -> String {
        if self.is_ok() {
            return "certified".into();
        }
        self.failures
            .iter()
            .map(|f| format!("{f:?}"))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// Certifies gains `k`, `c` (dim n) on `poses` for weights `w1`, `w2`, level `gamma` and an
/// optional control rate (Hz, one sample of delay). Input errors are `Err`; failed checks
/// are listed in the certificate.
pub fn certify(
    poses: &[LinearizedPose],
    k: &[f64],
    c: &[f64],
    w1: &Weight,
    w2: &Weight,
    gamma: f64,
    control_rate_hz: Option<f64>,
) -> Result<Certificate, SynthesisError> {
    let spec = CertifySpec {
        w1: w1.clone(),
        w2: w2.clone(),
        gamma,
        control_rate_hz,
        delay_samples: 1,
        gain_bound: None,
        min_decay: 0.0,
    };
    certify_with(poses, k, c, &spec)
}

/// [`certify`] with every option.
pub fn certify_with(
    poses: &[LinearizedPose],
    k: &[f64],
    c: &[f64],
    spec: &CertifySpec,
) -> Result<Certificate, SynthesisError> {
    let models = PoseModel::build_all(poses, f64::INFINITY)?;
    certify_models(&models, k, c, spec)
}

/// [`certify`] on prebuilt models.
pub fn certify_models(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    spec: &CertifySpec,
) -> Result<Certificate, SynthesisError> {
    let first = models.first().ok_or(SynthesisError::NoPoses)?;
    let (n, m) = (first.n, first.m);
    check_gains(n, k, c)?;
    if !(spec.gamma.is_finite() && spec.gamma > 0.0) {
        return Err(SynthesisError::InvalidSpec {
            field: "gamma",
            value: format!("{}", spec.gamma),
            reason: "must be finite and > 0",
        });
    }
    let w1 = spec.w1.to_matrix(m, "w1")?;
    let w2 = spec.w2.to_matrix(m, "w2")?;
    let mut failures = Vec::new();
    for j in 0..n {
        if !(k[j] > 0.0 && k[j].is_finite()) {
            failures.push(CheckFailure::NonPositiveStiffness {
                spring: j,
                value: k[j],
            });
        }
        if !(c[j] > 0.0 && c[j].is_finite()) {
            failures.push(CheckFailure::NonPositiveDamping {
                spring: j,
                value: c[j],
            });
        }
        if let Some(b) = spec.gain_bound {
            for (which, v, bound) in [("k", k[j], b.k_max), ("c", c[j], b.c_max)] {
                if v.abs() > bound {
                    failures.push(CheckFailure::GainAboveBound {
                        spring: j,
                        which: which.into(),
                        value: v,
                        bound,
                    });
                }
            }
        }
    }
    let gains_finite = k.iter().chain(c).all(|v| v.is_finite());
    let mut out = Vec::with_capacity(models.len());
    for model in models {
        let mut pc = PoseCertificate {
            name: model.name.clone(),
            cond_j_c: model.cond_j_c,
            spectral_abscissa: f64::NAN,
            fastest_pole_rad_s: f64::NAN,
            hinf_norm: f64::INFINITY,
            hinf_lower: f64::NAN,
            peak_rad_s: f64::NAN,
            gamma_margin: f64::NEG_INFINITY,
            sweep_peak: f64::NAN,
            sampled_radius: None,
        };
        if gains_finite
            && let Err(e) = certify_pose(model, k, c, &w1, &w2, spec, &mut pc, &mut failures)
        {
            failures.push(CheckFailure::Numerical {
                pose: model.name.clone(),
                detail: e.to_string(),
            });
        }
        out.push(pc);
    }
    Ok(Certificate {
        spec: spec.clone(),
        k: k.to_vec(),
        c: c.to_vec(),
        poses: out,
        failures,
    })
}

#[allow(clippy::too_many_arguments)]
fn certify_pose(
    model: &PoseModel,
    k: &[f64],
    c: &[f64],
    w1: &DMatrix<f64>,
    w2: &DMatrix<f64>,
    spec: &CertifySpec,
    pc: &mut PoseCertificate,
    failures: &mut Vec<CheckFailure>,
) -> Result<(), SynthesisError> {
    let a = model.closed_loop(k, c);
    let ev = eigenvalues(&a)?;
    let abscissa = ev.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    let fastest = ev.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let slowest = ev.iter().map(|z| z.norm()).fold(f64::INFINITY, f64::min);
    pc.spectral_abscissa = abscissa;
    pc.fastest_pole_rad_s = fastest;
    if let Some(rate) = spec.control_rate_hz {
        let rho = sampled_spectral_radius_model(model, k, c, 1.0 / rate, spec.delay_samples)?;
        pc.sampled_radius = Some(rho);
        if rho.is_nan() || rho >= 1.0 {
            failures.push(CheckFailure::SampledUnstable {
                pose: model.name.clone(),
                rate_hz: rate,
                radius: rho,
            });
        }
    }
    if abscissa.is_nan() || abscissa >= 0.0 {
        failures.push(CheckFailure::NotHurwitz {
            pose: model.name.clone(),
            abscissa,
        });
        return Ok(());
    }
    if spec.min_decay > 0.0 && abscissa >= -spec.min_decay {
        failures.push(CheckFailure::SlowDecay {
            pose: model.name.clone(),
            abscissa,
            min_decay: spec.min_decay,
        });
    }
    let b = model.bw();
    let ce = model.ce(w1, w2);
    let h = hinf_norm(&a, &b, &ce)?;
    pc.hinf_norm = h.upper;
    pc.hinf_lower = h.lower;
    pc.peak_rad_s = h.peak_rad_s;
    pc.gamma_margin = spec.gamma - h.upper;
    if h.upper.is_nan() || h.upper >= spec.gamma {
        failures.push(CheckFailure::NormAboveGamma {
            pose: model.name.clone(),
            norm: h.upper,
            gamma: spec.gamma,
        });
    }
    // Cross-check: a sweep can only find values below the true norm.
    let lo = (slowest * 0.01).max(1e-6);
    let hi = fastest * 100.0;
    let mut grid = crate::hinf::log_grid(lo, hi.max(lo * 10.0), 400);
    grid.extend(ev.iter().map(|z| z.im.abs()));
    let (sweep, _) = peak_gain_sweep(&a, &b, &ce, &grid)?;
    pc.sweep_peak = sweep;
    if sweep > h.upper * (1.0 + 1e-6) {
        failures.push(CheckFailure::Inconsistent {
            pose: model.name.clone(),
            sweep,
            bound: h.upper,
        });
    }
    Ok(())
}
