//! Sampling-aware design by per-spring gain caps derived from the control rate.
//!
//! A spring-damper acting on a light effective mass is fast: with a zero-order hold and a
//! sample of delay, the damping rate `c / m` must stay below about `1 / T` (exactly `1 / T`
//! for a pure damper on a single mass with `d = 1`). The least-gain LMI design does not know
//! `T`, so this module bounds the gains spring by spring and re-solves the same convex LMI:
//!
//! 0. **Unconstrained** least-gain LMI. If it is certified at the rate and stable at
//!    [`RATE_MARGIN`] times the rate, it is returned as is.
//! 1. **Rule** ([`caps_for_rate`], from that design's `k0`, `c0`): per pose,
//!    `Lambda_i^-1 diag(c)` has real non-negative eigenvalues (similar to
//!    `C^1/2 Lambda_i^-1 C^1/2`), the damping rates of its modes; the delayed damping-only
//!    loop `v_{k+1} = v_k - T Lambda^-1 C v_{k-d}` is stable iff every `T lambda` is inside
//!    the single-mode limit (`< 1` for `d = 1`). Caps are sought with
//!    `lambda_max(Lambda_i^-1 diag(c_cap)) <= 2 alpha` and
//!    `lambda_max(Lambda_i^-1 diag(k_cap)) <= alpha^2` at every pose,
//!    `alpha = alpha_for_rate(RATE_MARGIN * rate, d)` (the critically damped single mass of
//!    the pole-region rule: `c/m = 2 alpha`, `k/m = alpha^2`). Starting from the design's own
//!    gains, the springs carrying at least [`PARTICIPATION_MIN`] of the largest share of the
//!    worst mode's eigenvector are scaled by `limit / lambda` until every pose meets the
//!    limit; only those springs get a cap. `lambda_max` is monotone in a diagonal `C`, so any
//!    gains below the caps meet the same limits.
//! 2. **Capped LMI**: the caps enter as per-spring gain bounds (the convex inner
//!    approximation of `docs/synthesis.md` §2), same `gamma`, same least-gain selection, and
//!    the result is certified (full sampled loop at the rate and at `RATE_MARGIN` times it).
//!    If only the sampled check fails, [`tighten_caps`] shrinks the caps of the
//!    [`dominant_gains`] (finite-difference sensitivities of the sampled spectral radius,
//!    at least [`SENSITIVITY_MIN`] of the largest) by a factor estimated to bring the worst
//!    radius to [`RADIUS_TARGET`] (clamped to `[0.3, 0.9]`) and re-solves, up to `retries`
//!    times. A result of this stage carries the LMI's guarantees (shared `Q`).
//! 3. **Certified reduction**: if the capped LMI is infeasible (the shared-`Q` LMI and the
//!    inner approximation are conservative: on the paper's PE task even 0.6 x the RCM
//!    dampings is infeasible, while the actual norms stay near 0.2), the best LMI point's
//!    dominant gains are multiplied by a factor in `[REDUCTION_MIN, REDUCTION_MAX]` step by
//!    step, every step fully certified (positivity, decay floor, pose-wise H-infinity norm
//!    below `gamma` by the Hamiltonian test, sampled loop). It stops with
//!    [`SynthesisError::SamplingInfeasible`] as soon as a check other than the sampled one
//!    fails (the rate costs more performance than `gamma` allows), or when no gain decrease
//!    lowers the radius, or after [`MAX_REDUCTIONS`] steps.
//!
//! Heuristic: the rule, the sensitivities, the step sizes, the rate margin. Guaranteed:
//! whatever is returned passes the independent certificate at the rate (sampled spectral
//! radius `< 1` at every design pose, also at `RATE_MARGIN` times the rate), `k, c > 0`,
//! H-infinity norm `< gamma` at every pose. After stage 3 the gains are no longer an LMI
//! point: the shared-`Q` certificate (one Lyapunov matrix for all poses) is lost, the
//! pose-wise norms are certified. `SynthesisResult::reductions` says which case applies.
//! Deterministic: fixed solver settings, fixed step rules, no randomness.

use nalgebra::DMatrix;

use crate::certify::{CheckFailure, certify_models};
use crate::eigen::spectral_radius;
use crate::error::SynthesisError;
use crate::pose::PoseModel;
use crate::sampled::{
    alpha_for_rate, check_gains, closed_loop_from_zoh, plant_zoh, worst_sampled_radius,
};
use crate::spec::SpringCap;
use crate::synthesize::{Prepared, SynthesisResult};

/// Share of the largest eigenvector entry (squared) from which a spring takes part in a
/// mode and gets capped by the rule.
pub const PARTICIPATION_MIN: f64 = 0.1;
/// Share of the largest radius sensitivity from which a gain gets its cap tightened.
pub const SENSITIVITY_MIN: f64 = 0.25;
/// Sampled spectral radius aimed at when tightening caps.
pub const RADIUS_TARGET: f64 = 0.98;
/// The design must also be stable at this fraction of the control rate (rate margin).
pub const RATE_MARGIN: f64 = 0.9;
/// Bounds of the factor of one direct gain reduction (stage 3).
pub const REDUCTION_MIN: f64 = 0.8;
/// See [`REDUCTION_MIN`].
pub const REDUCTION_MAX: f64 = 0.97;
/// Direct gain reductions tried before giving up.
pub const MAX_REDUCTIONS: u32 = 100;
/// Relative gain step of the finite-difference sensitivities.
const FD_STEP: f64 = 1e-3;
/// Iteration limit of the rule's cap search.
const RULE_MAX_ITER: usize = 1000;

/// Limits of the rule at a rate (Hz) and delay (samples): `(2 alpha, alpha^2)`, the largest
/// modal damping rate (1/s) and modal stiffness rate (1/s^2), `alpha = alpha_for_rate`.
pub fn rate_limits(rate_hz: f64, delay_samples: usize) -> Result<(f64, f64), SynthesisError> {
    let alpha = alpha_for_rate(rate_hz, delay_samples)?;
    Ok((2.0 * alpha, alpha * alpha))
}

/// Largest eigenvalue of `Lambda_i^-1 diag(g)` over `models` (`g` dim n, `>= 0`): 1/s for
/// dampings, 1/s^2 for stiffnesses. Returns the value, the pose index and the unit
/// eigenvector of the symmetric form `diag(g)^1/2 Lambda^-1 diag(g)^1/2`.
pub fn modal_rate(
    models: &[PoseModel],
    g: &[f64],
) -> Result<(f64, usize, Vec<f64>), SynthesisError> {
    let mut best = (f64::NEG_INFINITY, 0, Vec::new());
    for (i, m) in models.iter().enumerate() {
        let n = m.n;
        if g.len() != n {
            return Err(SynthesisError::GainLength {
                what: "gains of modal_rate",
                got: g.len(),
                expected: n,
            });
        }
        let s = DMatrix::from_fn(n, n, |a, b| {
            (g[a].max(0.0) * g[b].max(0.0)).sqrt() * m.lambda_inv[(a, b)]
        });
        let eig = s.try_symmetric_eigen(1e-14, 10_000).ok_or_else(|| {
            SynthesisError::Numerical(format!("pose `{}`: modal rates did not converge", m.name))
        })?;
        let (idx, lam) = eig.eigenvalues.iter().copied().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |acc, (j, v)| if v > acc.1 { (j, v) } else { acc },
        );
        if lam > best.0 {
            best = (
                lam,
                i,
                eig.eigenvectors.column(idx).iter().copied().collect(),
            );
        }
    }
    Ok(best)
}

/// Shrinks the springs of the fastest mode until `lambda_max(Lambda_i^-1 diag(g)) <= limit`
/// at every pose; returns the capped values (`None` = not capped).
fn cap_modal_rate(
    models: &[PoseModel],
    g0: &[f64],
    limit: f64,
) -> Result<Vec<Option<f64>>, SynthesisError> {
    let mut g = g0.to_vec();
    let mut capped = vec![false; g.len()];
    for _ in 0..RULE_MAX_ITER {
        let (lam, _, v) = modal_rate(models, &g)?;
        if lam <= limit {
            return Ok(g
                .iter()
                .zip(&capped)
                .map(|(v, c)| c.then_some(*v))
                .collect());
        }
        let pmax = v.iter().map(|x| x * x).fold(0.0, f64::max);
        for (j, x) in v.iter().enumerate() {
            if x * x >= PARTICIPATION_MIN * pmax {
                g[j] *= limit / lam;
                capped[j] = true;
            }
        }
    }
    Err(SynthesisError::Numerical(format!(
        "per-spring caps for modal rate {limit:.4e} did not converge in {RULE_MAX_ITER} steps"
    )))
}

/// The rule's caps (dim n) for gains `k`, `c` (dim n) at `rate_hz` (Hz) and `delay_samples`:
/// only springs whose modal damping or stiffness rate exceeds the limits get a cap.
pub fn caps_for_rate(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    rate_hz: f64,
    delay_samples: usize,
) -> Result<Vec<SpringCap>, SynthesisError> {
    let (c_limit, k_limit) = rate_limits(rate_hz, delay_samples)?;
    let kc = cap_modal_rate(models, k, k_limit)?;
    let cc = cap_modal_rate(models, c, c_limit)?;
    Ok(kc
        .into_iter()
        .zip(cc)
        .map(|(k_max, c_max)| SpringCap { k_max, c_max })
        .collect())
}

/// Sampled spectral radius of one pose and its decrease per relative decrease of each gain
/// (one-sided difference): `(rho, d rho / d ln k_j, d rho / d ln c_j)` (dim n each; positive
/// where lowering the gain lowers the radius), period `period_s` (s).
pub fn radius_sensitivities(
    model: &PoseModel,
    k: &[f64],
    c: &[f64],
    period_s: f64,
    delay_samples: usize,
) -> Result<(f64, Vec<f64>, Vec<f64>), SynthesisError> {
    check_gains(model.n, k, c)?;
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(SynthesisError::InvalidSpec {
            field: "period_s",
            value: format!("{period_s}"),
            reason: "must be finite and > 0",
        });
    }
    let (phi, gam) = plant_zoh(model, period_s)?;
    let rho = |k: &[f64], c: &[f64]| {
        spectral_radius(&closed_loop_from_zoh(&phi, &gam, k, c, delay_samples))
    };
    let r0 = rho(k, c)?;
    let n = k.len();
    let (mut sk, mut sc) = (vec![0.0; n], vec![0.0; n]);
    let (mut kk, mut cc) = (k.to_vec(), c.to_vec());
    for j in 0..n {
        kk[j] = k[j] * (1.0 - FD_STEP);
        sk[j] = (r0 - rho(&kk, c)?) / FD_STEP;
        kk[j] = k[j];
        cc[j] = c[j] * (1.0 - FD_STEP);
        sc[j] = (r0 - rho(k, &cc)?) / FD_STEP;
        cc[j] = c[j];
    }
    Ok((r0, sk, sc))
}

/// Gains that dominate the unstable sampled modes, and the step that should fix them.
#[derive(Debug, Clone, PartialEq)]
pub struct Dominant {
    /// Stiffnesses to reduce (dim n).
    pub k: Vec<bool>,
    /// Dampings to reduce (dim n).
    pub c: Vec<bool>,
    /// Largest sampled spectral radius found (over poses and checked rates).
    pub radius: f64,
    /// Factor (< 1) estimated, from the linearised radius of the worst case, to bring it to
    /// [`RADIUS_TARGET`]; not clamped.
    pub factor: f64,
}

/// At every pose and every rate in `rates_hz` (Hz) where the sampled loop of `k`, `c`
/// (dim n) is unstable (radius `>= 1`), the gains whose decrease lowers the radius by at
/// least `SENSITIVITY_MIN` of the largest such decrease. `None` if everything is stable or
/// no gain decrease lowers an unstable radius.
pub fn dominant_gains(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    rates_hz: &[f64],
    delay_samples: usize,
) -> Result<Option<Dominant>, SynthesisError> {
    let n = k.len();
    let mut dom = Dominant {
        k: vec![false; n],
        c: vec![false; n],
        radius: 0.0,
        factor: 1.0,
    };
    let mut any = false;
    for &rate in rates_hz {
        for m in models {
            let (r, sk, sc) = radius_sensitivities(m, k, c, 1.0 / rate, delay_samples)?;
            if r < 1.0 {
                continue;
            }
            let smax = sk.iter().chain(&sc).copied().fold(0.0, f64::max);
            if smax <= 0.0 {
                continue;
            }
            let mut total = 0.0;
            for j in 0..n {
                if sk[j] >= SENSITIVITY_MIN * smax {
                    dom.k[j] = true;
                    total += sk[j];
                }
                if sc[j] >= SENSITIVITY_MIN * smax {
                    dom.c[j] = true;
                    total += sc[j];
                }
            }
            if !any || r > dom.radius {
                // rho(f) ~ r - total * ln(1/f) = RADIUS_TARGET.
                dom.radius = r;
                dom.factor = (-(r - RADIUS_TARGET) / total).exp();
            }
            any = true;
        }
    }
    Ok(any.then_some(dom))
}

/// Tightened caps after a design `k`, `c` (dim n) failed the sampled check at one of
/// `rates_hz`: the [`dominant_gains`] get `cap = min(cap, gain) * f`, `f` their factor
/// clamped to `[0.3, 0.9]`. `None` if there is nothing to tighten.
pub fn tighten_caps(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    caps: &[SpringCap],
    rates_hz: &[f64],
    delay_samples: usize,
) -> Result<Option<Vec<SpringCap>>, SynthesisError> {
    let Some(dom) = dominant_gains(models, k, c, rates_hz, delay_samples)? else {
        return Ok(None);
    };
    let f = dom.factor.clamp(0.3, 0.9);
    let shrink = |cap: Option<f64>, g: f64| Some(cap.map_or(g, |v| v.min(g)) * f);
    Ok(Some(
        (0..k.len())
            .map(|j| {
                let cap = caps.get(j).copied().unwrap_or_default();
                SpringCap {
                    k_max: if dom.k[j] {
                        shrink(cap.k_max, k[j])
                    } else {
                        cap.k_max
                    },
                    c_max: if dom.c[j] {
                        shrink(cap.c_max, c[j])
                    } else {
                        cap.c_max
                    },
                }
            })
            .collect(),
    ))
}

/// Caps in force, as `#j: k <= .., c <= ..` with 1-based spring numbers.
pub fn describe_caps(caps: &[SpringCap]) -> String {
    let parts: Vec<String> = caps
        .iter()
        .enumerate()
        .filter(|(_, c)| c.k_max.is_some() || c.c_max.is_some())
        .map(|(j, c)| {
            let mut s = format!("#{}:", j + 1);
            if let Some(k) = c.k_max {
                s.push_str(&format!(" k <= {k:.4e}"));
            }
            if let Some(v) = c.c_max {
                s.push_str(&format!(" c <= {v:.4e}"));
            }
            s
        })
        .collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// Rates (Hz) a sampling design must be stable at: the control rate and
/// `RATE_MARGIN` times it.
pub fn design_rates(rate_hz: f64) -> [f64; 2] {
    [rate_hz, RATE_MARGIN * rate_hz]
}

/// True iff the sampled loop is stable at every pose and every rate of `rates_hz`.
fn stable_at(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    rates_hz: &[f64],
    delay_samples: usize,
) -> Result<bool, SynthesisError> {
    for &r in rates_hz {
        if worst_sampled_radius(models, k, c, r, delay_samples)? >= 1.0 {
            return Ok(false);
        }
    }
    Ok(true)
}

/// The [`crate::SamplingDesign::GainCaps`] design at `rate_hz` (see the module docs).
pub(crate) fn design(
    prep: &Prepared<'_>,
    rate_hz: f64,
    retries: u32,
) -> Result<SynthesisResult, SynthesisError> {
    let d = prep.spec.delay_samples;
    let models = prep.models;
    let rates = design_rates(rate_hz);
    let first = prep.attempt(None, None)?;
    let mut solves = 1;
    if first.certificate.is_ok() && stable_at(models, &first.k, &first.c, &rates, d)? {
        return Ok(first.into_result(None, None, solves));
    }
    if !(first.certificate.is_ok() || first.fails_only_sampling()) {
        return Err(SynthesisError::CertificationFailed(Box::new(
            first.certificate,
        )));
    }
    // Stage 1: the LMI under per-spring caps.
    let mut caps = caps_for_rate(models, &first.k, &first.c, RATE_MARGIN * rate_hz, d)?;
    if caps.iter().all(|c| c.k_max.is_none() && c.c_max.is_none()) {
        caps = tighten_caps(models, &first.k, &first.c, &caps, &rates, d)?.unwrap_or(caps);
    }
    let mut best = first;
    let mut best_caps = None;
    let lmi_note;
    let mut tightenings = 0;
    loop {
        match prep.attempt(None, Some(&caps)) {
            Ok(a) => {
                solves += 1;
                if a.certificate.is_ok() && stable_at(models, &a.k, &a.c, &rates, d)? {
                    return Ok(a.into_result(None, Some(caps), solves));
                }
                if !(a.certificate.is_ok() || a.fails_only_sampling()) {
                    lmi_note = format!("capped LMI point failed: {}", a.certificate.summary());
                    break;
                }
                best = a;
                best_caps = Some(caps.clone());
                if tightenings >= retries {
                    lmi_note = format!("{retries} cap tightenings used up");
                    break;
                }
                match tighten_caps(models, &best.k, &best.c, &caps, &rates, d)? {
                    Some(c) => caps = c,
                    None => {
                        lmi_note = "no gain decrease lowers the sampled radius".into();
                        break;
                    }
                }
                tightenings += 1;
            }
            Err(SynthesisError::Infeasible { status, iterations }) => {
                solves += 1;
                lmi_note = format!(
                    "the L2-gain LMI under caps {} is not solvable (status {status} after {iterations} iterations)",
                    describe_caps(&caps)
                );
                break;
            }
            Err(e) => return Err(e),
        }
    }
    // Stage 2: reduce the best LMI point's dominant gains, certifying every step.
    let mut k = best.k.clone();
    let mut c = best.c.clone();
    let cspec = best.certificate.spec.clone();
    for step in 1..=MAX_REDUCTIONS {
        let Some(dom) = dominant_gains(models, &k, &c, &rates, d)? else {
            return Err(SynthesisError::SamplingInfeasible {
                rate_hz,
                delay_samples: d,
                solves,
                reason: format!(
                    "{lmi_note}; after {} gain reductions no gain decrease lowers the sampled radius",
                    step - 1
                ),
                caps: caps.clone(),
            });
        };
        let f = dom.factor.clamp(REDUCTION_MIN, REDUCTION_MAX);
        for j in 0..k.len() {
            if dom.k[j] {
                k[j] *= f;
            }
            if dom.c[j] {
                c[j] *= f;
            }
        }
        let cert = certify_models(models, &k, &c, &cspec)?;
        let only_sampling = cert
            .failures
            .iter()
            .all(|f| matches!(f, CheckFailure::SampledUnstable { .. }));
        if !only_sampling {
            return Err(SynthesisError::SamplingInfeasible {
                rate_hz,
                delay_samples: d,
                solves,
                reason: format!(
                    "{lmi_note}; reducing the gains that drive the sampled modes breaks another check after {step} reductions: {}",
                    cert.summary()
                ),
                caps: caps.clone(),
            });
        }
        if cert.is_ok() && stable_at(models, &k, &c, &rates, d)? {
            let mut res = best.into_result(None, best_caps, solves);
            res.k = k;
            res.c = c;
            res.certificate = cert;
            res.reductions = step;
            res.note = Some(lmi_note);
            return Ok(res);
        }
    }
    Err(SynthesisError::SamplingInfeasible {
        rate_hz,
        delay_samples: d,
        solves,
        reason: format!("{lmi_note}; still unstable after {MAX_REDUCTIONS} gain reductions"),
        caps,
    })
}
