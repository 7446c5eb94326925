//! "Is the sampled loop stable at this rate?" answered by simulation: the closed loop with a
//! digital controller (zero-order hold, optional one-sample delay) is run over the reference
//! and declared unstable when [`crate::run`] stops it (non-finite state, joint speed or tip
//! error beyond limits, or a torque oscillation at the control rate after settling).
//!
//! This is the nonlinear, finite-time counterpart of the linearised sampled-data spectral
//! radius (`trocar-synthesis`): a rate close to the boundary grows slowly and may need
//! longer than the simulated window to show, so the simulated lowest stable rate is a
//! bracket, not a certificate.

use std::sync::Arc;

use serde::Serialize;
use trocar_mechanism::{GainSet, Mechanism};

use crate::config::{ControlMode, ExperimentConfig};
use crate::error::ExperimentError;
use crate::metrics::Instability;
use crate::run::run;

/// Outcome of one sampled run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RateCheck {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// One sample of delay.
    pub delay: bool,
    /// Simulated window, s.
    pub duration: f64,
    /// No divergence within the window.
    pub stable: bool,
    /// Why it was stopped, when unstable.
    pub instability: Option<Instability>,
}

/// Run `base` (its reference, limits, sub-step; recording off) with the controller sampled
/// at `rate_hz` (Hz), with or without one sample of delay.
pub fn check_rate(
    mech: &Arc<Mechanism>,
    gains: &GainSet,
    base: &ExperimentConfig,
    seed: &[f64],
    rate_hz: f64,
    delay: bool,
) -> Result<RateCheck, ExperimentError> {
    let mut cfg = base.clone();
    cfg.control = ControlMode::Sampled { rate_hz, delay };
    cfg.record = false;
    let r = run(mech, gains, &cfg, seed, &mut |_| {})?;
    Ok(RateCheck {
        rate_hz,
        delay,
        duration: cfg.duration,
        stable: r.summary.stable,
        instability: r.summary.instability,
    })
}

/// Result of [`lowest_stable_rate`]: every rate checked and the final bracket.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RateBracket {
    /// Lowest rate found stable, Hz (every checked rate above it was stable too).
    pub lowest_stable_hz: f64,
    /// Highest rate found unstable below it, Hz (`None` if `min_hz` was stable).
    pub highest_unstable_hz: Option<f64>,
    /// Runs made, in order.
    pub checks: Vec<RateCheck>,
}

/// Lowest stable control rate by simulation: geometric bisection between `min_hz` and
/// `max_hz` (Hz) until the bracket's ratio is below `1 + rel_tol`. Assumes stability is
/// monotone in the rate (true for the damping-limited loops here: the checks are returned
/// so the assumption can be inspected). `None` if `max_hz` itself is unstable.
pub fn lowest_stable_rate(
    mech: &Arc<Mechanism>,
    gains: &GainSet,
    base: &ExperimentConfig,
    seed: &[f64],
    delay: bool,
    (min_hz, max_hz): (f64, f64),
    rel_tol: f64,
) -> Result<Option<RateBracket>, ExperimentError> {
    if !(min_hz > 0.0 && max_hz > min_hz && max_hz.is_finite()) {
        return Err(ExperimentError::Config {
            field: "rate search range",
            value: min_hz,
            reason: "need 0 < min_hz < max_hz < inf",
        });
    }
    if !(rel_tol.is_finite() && rel_tol > 0.0) {
        return Err(ExperimentError::Config {
            field: "rel_tol",
            value: rel_tol,
            reason: "must be finite and > 0",
        });
    }
    let mut checks = Vec::new();
    let hi_check = check_rate(mech, gains, base, seed, max_hz, delay)?;
    let hi_stable = hi_check.stable;
    checks.push(hi_check);
    if !hi_stable {
        return Ok(None);
    }
    let lo_check = check_rate(mech, gains, base, seed, min_hz, delay)?;
    let lo_stable = lo_check.stable;
    checks.push(lo_check);
    if lo_stable {
        return Ok(Some(RateBracket {
            lowest_stable_hz: min_hz,
            highest_unstable_hz: None,
            checks,
        }));
    }
    let (mut lo, mut hi) = (min_hz, max_hz);
    while hi / lo > 1.0 + rel_tol {
        let mid = (lo * hi).sqrt().round();
        if mid <= lo || mid >= hi {
            break;
        }
        let c = check_rate(mech, gains, base, seed, mid, delay)?;
        if c.stable {
            hi = mid;
        } else {
            lo = mid;
        }
        checks.push(c);
    }
    Ok(Some(RateBracket {
        lowest_stable_hz: hi,
        highest_unstable_hz: Some(lo),
        checks,
    }))
}
