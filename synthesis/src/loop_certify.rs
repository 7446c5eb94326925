//! Discrete-time certification of the implemented loop of a gain set, on the task's design
//! poses ([`crate::discrete`]): what `trocarctl gains check --control-rate HZ` reports and
//! what `trocarctl synthesize --control-rate HZ` requires of its design.
//!
//! Certified means, at every design pose, spectral radius `< 1` (free modes set aside) of
//! the sampled loop
//! 1. at the nominal period `T` with the plant's one sample of delay and the exact inertia;
//! 2. at `2T` (a lost packet doubles one period; a persistently halved rate);
//! 3. with the controller's inertia model scaled by every entry of `inertia_scales`
//!    (default 0.5, 0.75, 1, 1.25, 1.5).
//!
//! Reported beside it, not required: the discrete L2 gain from the exogenous forces to
//! `W1 z_d` (a sweep on the unit circle, [`crate::loop_l2_gain`]) per pose, to compare with
//! the continuous `gamma`, and the margin map (worst radius over inertia scale x extra
//! plant delay), which shows how far the loop is from the edge.

use serde::{Deserialize, Serialize};
use trocar_mechanism::LawKind;

use crate::discrete::{
    LoopPose, LoopSpec, loop_l2_gain, loop_matrices, loop_radius, margin_map, worst_loop_radius,
};
use crate::error::SynthesisError;

/// What [`certify_loop`] checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopCertifySpec {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Control law of the controller.
    pub law: LawKind,
    /// Performance weight `W1` (scalar), 1/m, for the discrete L2 gain.
    pub w1: f64,
    /// Inertia-model scales the loop must be stable for.
    pub inertia_scales: Vec<f64>,
    /// Inertia-model scales of the margin map (rows).
    pub map_scales: Vec<f64>,
    /// Extra plant delays of the margin map (columns), samples.
    pub map_extra_delays: Vec<usize>,
    /// Cut-off of the controller's low-pass on the measured velocity, Hz (0: none;
    /// `trocar_mechanism::Law::velocity_filter_hz`).
    #[serde(default)]
    pub velocity_filter_hz: f64,
}

impl LoopCertifySpec {
    /// The defaults at `rate_hz` with `law`, `W1 = w1`, and the daemon's default velocity
    /// filter (`trocar_mechanism::velocity_filter::DEFAULT_CUTOFF_HZ`).
    pub fn new(rate_hz: f64, law: LawKind, w1: f64) -> Self {
        Self {
            rate_hz,
            law,
            w1,
            inertia_scales: vec![0.5, 0.75, 1.0, 1.25, 1.5],
            map_scales: vec![0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
            map_extra_delays: vec![0, 1],
            velocity_filter_hz: trocar_mechanism::velocity_filter::DEFAULT_CUTOFF_HZ,
        }
    }

    /// The nominal loop (the daemon's: one sample of delay, exact inertia, this velocity
    /// filter).
    pub fn loop_spec(&self) -> LoopSpec {
        LoopSpec {
            velocity_filter_hz: self.velocity_filter_hz,
            ..LoopSpec::daemon(self.law, self.rate_hz)
        }
    }
}

/// One pose of a [`LoopCertificate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopPoseReport {
    /// Pose name.
    pub name: String,
    /// Spectral radius at `T`.
    pub radius: f64,
    /// Spectral radius at `2T`.
    pub radius_2t: f64,
    /// Worst radius over the inertia grid.
    pub radius_inertia: f64,
    /// Discrete L2 gain `F_d -> W1 z_d` at `T` (infinite if unstable).
    pub l2_gain: f64,
    /// Frequency of its peak, Hz.
    pub peak_hz: f64,
}

/// The discrete certificate of a gain set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopCertificate {
    /// What was checked.
    pub spec: LoopCertifySpec,
    /// The nominal loop, in words.
    pub description: String,
    /// Per design pose.
    pub poses: Vec<LoopPoseReport>,
    /// Worst nominal radius and the pose it occurs at.
    pub worst_radius: f64,
    /// Pose of [`Self::worst_radius`].
    pub worst_pose: String,
    /// Worst radius at `2T`.
    pub worst_radius_2t: f64,
    /// Worst discrete L2 gain.
    pub worst_l2_gain: f64,
    /// Worst radius per entry of `spec.inertia_scales`.
    pub inertia_radius: Vec<f64>,
    /// `margin_map[i][j]`: worst radius at `map_scales[i]`, one plus `map_extra_delays[j]`
    /// samples of plant delay.
    pub margin_map: Vec<Vec<f64>>,
    /// Failed checks, in words (empty = certified).
    pub failures: Vec<String>,
}

impl LoopCertificate {
    /// True iff every required check passed.
    pub fn is_ok(&self) -> bool {
        self.failures.is_empty()
    }

    /// One line, e.g. for a gain file's header.
    pub fn summary(&self) -> String {
        format!(
            "{}: worst spectral radius {:.6} ({}), at 2T {:.6}, over inertia model x{:?} {:.6}, worst discrete L2 gain {:.4}: {}",
            self.description,
            self.worst_radius,
            self.worst_pose,
            self.worst_radius_2t,
            self.spec.inertia_scales,
            self.inertia_radius.iter().copied().fold(0.0, f64::max),
            self.worst_l2_gain,
            if self.is_ok() {
                "certified".to_string()
            } else {
                format!("NOT certified ({})", self.failures.join("; "))
            }
        )
    }
}

/// Certifies gains `k`, `c` on the implemented loop at `poses` (see the module docs).
pub fn certify_loop(
    poses: &[LoopPose],
    k: &[f64],
    c: &[f64],
    spec: &LoopCertifySpec,
) -> Result<LoopCertificate, SynthesisError> {
    if poses.is_empty() {
        return Err(SynthesisError::NoPoses);
    }
    if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0) {
        return Err(SynthesisError::InvalidSpec {
            field: "rate_hz",
            value: format!("{}", spec.rate_hz),
            reason: "must be finite and > 0",
        });
    }
    let nominal = spec.loop_spec();
    let t = nominal.period_s;
    let double = LoopSpec {
        period_s: 2.0 * t,
        ..nominal
    };
    let mut reports = Vec::with_capacity(poses.len());
    let mut failures = Vec::new();
    let mut inertia_radius = vec![0.0_f64; spec.inertia_scales.len()];
    for lp in poses {
        let name = lp.pose.name.clone();
        let lm = loop_matrices(lp, k, c, spec.w1, &nominal)?;
        let radius = loop_radius(&lm)?.radius;
        let (l2_gain, peak) = loop_l2_gain(&lm, t, 1e-5)?;
        let radius_2t = loop_radius(&loop_matrices(lp, k, c, spec.w1, &double)?)?.radius;
        let mut worst_in = 0.0_f64;
        for (i, &s) in spec.inertia_scales.iter().enumerate() {
            let sp = LoopSpec {
                inertia_scale: s,
                ..nominal
            };
            let r = loop_radius(&loop_matrices(lp, k, c, spec.w1, &sp)?)?.radius;
            inertia_radius[i] = inertia_radius[i].max(r);
            worst_in = worst_in.max(r);
            if r >= 1.0 {
                failures.push(format!(
                    "unstable at {name} with the inertia model x{s}: radius {r:.6}"
                ));
            }
        }
        if radius >= 1.0 {
            failures.push(format!(
                "unstable at {name} at {} Hz: radius {radius:.6}",
                spec.rate_hz
            ));
        }
        if radius_2t >= 1.0 {
            failures.push(format!(
                "unstable at {name} at 2T ({} Hz): radius {radius_2t:.6}",
                spec.rate_hz / 2.0
            ));
        }
        reports.push(LoopPoseReport {
            name,
            radius,
            radius_2t,
            radius_inertia: worst_in,
            l2_gain,
            peak_hz: peak / (2.0 * std::f64::consts::PI),
        });
    }
    let (wi, worst) = reports
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |acc, (i, r)| {
            if r.radius > acc.1 { (i, r.radius) } else { acc }
        });
    let map = margin_map(
        poses,
        k,
        c,
        &nominal,
        &spec.map_scales,
        &spec.map_extra_delays,
    )?;
    Ok(LoopCertificate {
        spec: spec.clone(),
        description: nominal.describe(),
        worst_radius: worst,
        worst_pose: reports[wi].name.clone(),
        worst_radius_2t: reports.iter().map(|r| r.radius_2t).fold(0.0, f64::max),
        worst_l2_gain: reports.iter().map(|r| r.l2_gain).fold(0.0, f64::max),
        poses: reports,
        inertia_radius,
        margin_map: map,
        failures,
    })
}

/// Lowest control rate (Hz) at which the implemented loop with `law` (one sample of delay,
/// exact inertia, a velocity low-pass at `velocity_filter_hz`, 0: none) is stable at every
/// pose, searched on a log grid from 20 kHz down to 10 Hz
/// (49 points) and refined by bisection to 0.1 % at the first unstable grid point: the
/// answer is the lowest rate such that every grid rate above it is stable. `None` if
/// unstable at 20 kHz; `Some(10.0)` if stable all the way down.
pub fn lowest_loop_rate(
    poses: &[LoopPose],
    k: &[f64],
    c: &[f64],
    law: LawKind,
    velocity_filter_hz: f64,
) -> Result<Option<f64>, SynthesisError> {
    let stable = |rate: f64| -> Result<bool, SynthesisError> {
        let spec = LoopSpec {
            velocity_filter_hz,
            ..LoopSpec::daemon(law, rate)
        };
        Ok(worst_loop_radius(poses, k, c, &spec)?.0 < 1.0)
    };
    let (hi, lo, count) = (20_000.0_f64, 10.0_f64, 49);
    let ratio = (lo / hi).powf(1.0 / (count - 1) as f64);
    if !stable(hi)? {
        return Ok(None);
    }
    let mut prev = hi;
    for i in 1..count {
        let r = hi * ratio.powi(i);
        if !stable(r)? {
            let (mut a, mut b) = (r, prev); // a unstable, b stable
            while (b - a) / b > 1e-3 {
                let m = (a * b).sqrt();
                if stable(m)? {
                    b = m;
                } else {
                    a = m;
                }
            }
            return Ok(Some(b));
        }
        prev = r;
    }
    Ok(Some(lo))
}
