//! Checks a gain set must pass before the daemon accepts it, beyond what
//! [`trocar_mechanism::GainSet`] already enforces (names and count match the mechanism,
//! every `k`, `c` finite and `>= 0`): the daemon's caps on `k` and `c`, and sampled-data
//! stability at the daemon's rate at the robot's current pose.
//!
//! All of this runs on the non-RT thread (it allocates).

use std::sync::Arc;

use trocar_mechanism::{
    Controller, CoordinateUnit, GainSet, Mechanism, PoseSolver, Reference, TickError,
};
use trocar_synthesis::{LinearizedPose, sampled_spectral_radius};

use crate::config::LimitsSection;

/// Outcome of the sampled-data stability check.
#[derive(Debug, Clone, PartialEq)]
pub enum Stability {
    /// Checked: spectral radius of the zero-order-hold closed loop with one sample of
    /// delay at `rate_hz` (stable iff `< 1`).
    Checked {
        /// Spectral radius.
        radius: f64,
        /// Rate checked at, Hz.
        rate_hz: f64,
    },
    /// Not checked, and why (reported verbatim in the command response).
    NotChecked(String),
}

impl Stability {
    /// One line for responses and logs.
    pub fn describe(&self) -> String {
        match self {
            Self::Checked { radius, rate_hz } => format!(
                "sampled-data spectral radius {radius:.6} at {rate_hz} Hz (zero-order hold, one sample delay, current pose)"
            ),
            Self::NotChecked(why) => format!("sampled-data stability NOT checked: {why}"),
        }
    }
}

/// Why a gain set or mechanism was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// A gain above the daemon's cap.
    #[error("gains.{name}: {which} = {value} {unit} exceeds the cap {cap} {unit} (limits.{key})")]
    AboveCap {
        /// Spring-damper name.
        name: String,
        /// `"k"` or `"c"`.
        which: &'static str,
        /// Value given.
        value: f64,
        /// Cap.
        cap: f64,
        /// Unit of value and cap.
        unit: &'static str,
        /// Configuration key of the cap.
        key: &'static str,
    },
    /// Unstable (or not stable enough) at the daemon's rate.
    #[error(
        "unstable at the daemon's rate: sampled-data spectral radius {radius:.6} >= {limit} at {rate_hz} Hz (zero-order hold, one sample delay, current pose)"
    )]
    Unstable {
        /// Spectral radius found.
        radius: f64,
        /// Acceptance limit (`limits.max_spectral_radius`).
        limit: f64,
        /// Rate, Hz.
        rate_hz: f64,
    },
    /// The controller cannot be set up at the current pose.
    #[error("controller cannot start at the current pose: {0}")]
    Controller(TickError),
    /// The check itself failed numerically.
    #[error("sampled-data check failed: {0}")]
    Check(String),
}

/// Checks every gain against the caps of `limits` by its coordinate's unit.
pub fn check_caps(
    mech: &Mechanism,
    gains: &GainSet,
    limits: &LimitsSection,
) -> Result<(), Refusal> {
    for i in 0..mech.n_springs() {
        let (kcap, ccap, kkey, ckey) = match mech.coordinate_unit(i) {
            CoordinateUnit::Length => (
                limits.k_max_linear,
                limits.c_max_linear,
                "k_max_linear",
                "c_max_linear",
            ),
            CoordinateUnit::Angle => (
                limits.k_max_angular,
                limits.c_max_angular,
                "k_max_angular",
                "c_max_angular",
            ),
        };
        let (_, ku, cu) = mech.coordinate_unit(i).units();
        let checks = [
            ("k", gains.k()[i], kcap, ku, kkey),
            ("c", gains.c()[i], ccap, cu, ckey),
        ];
        for (which, value, cap, unit, key) in checks {
            if value > cap {
                return Err(Refusal::AboveCap {
                    name: mech.spring_name(i).to_string(),
                    which,
                    value,
                    cap,
                    unit,
                    key,
                });
            }
        }
    }
    Ok(())
}

/// Sampled-data stability of `gains` on `mech` at `rate_hz` (Hz), linearised at robot pose
/// `q` (dim `nq`, rad) with the extension relaxed there and the robot at rest.
///
/// The linearisation uses each spring's nominal stiffness (a deadzone spring its outer
/// stiffness, the stiffer side). Returns `NotChecked` when `enabled` is false or when the
/// mechanism has a different number of spring-dampers than extended joints (the check
/// works in spring coordinates and needs a square, invertible `J_c`).
pub fn sampled_stability(
    mech: &Arc<Mechanism>,
    gains: &GainSet,
    q: &[f64],
    reference: &Reference,
    rate_hz: f64,
    enabled: bool,
) -> Result<Stability, Refusal> {
    if !enabled {
        return Ok(Stability::NotChecked(
            "disabled by limits.sampled_stability_check = false".into(),
        ));
    }
    let (nc, ne) = (mech.n_springs(), mech.n_extended());
    if nc != ne {
        return Ok(Stability::NotChecked(format!(
            "mechanism '{}' has {nc} spring-dampers for {ne} extended joints; the check needs \
             them equal (square J_c)",
            mech.name()
        )));
    }
    // The extension where the controller would start it: relaxed at this pose.
    let mut ctl = Controller::new(mech.clone(), gains).map_err(Refusal::Controller)?;
    let qd = vec![0.0; q.len()];
    ctl.activate(q, &qd, reference)
        .map_err(Refusal::Controller)?;
    let (qc, _) = ctl.extension_state();
    let mut q_e = q.to_vec();
    q_e.extend_from_slice(qc);
    let mut solver = PoseSolver::new(mech.clone());
    let lin = solver
        .linearize(&q_e)
        .map_err(|e| Refusal::Check(e.to_string()))?;
    let pose = LinearizedPose {
        name: "current pose".into(),
        m_e: lin.m_e,
        j_c: lin.j_c,
        j_d: lin.j_d,
    };
    let radius = sampled_spectral_radius(&pose, gains.k(), gains.c(), 1.0 / rate_hz)
        .map_err(|e| Refusal::Check(e.to_string()))?;
    Ok(Stability::Checked { radius, rate_hz })
}

/// [`sampled_stability`] and the acceptance rule: `radius < limit`.
pub fn require_stable(
    mech: &Arc<Mechanism>,
    gains: &GainSet,
    q: &[f64],
    reference: &Reference,
    rate_hz: f64,
    limits: &LimitsSection,
) -> Result<Stability, Refusal> {
    let s = sampled_stability(
        mech,
        gains,
        q,
        reference,
        rate_hz,
        limits.sampled_stability_check,
    )?;
    if let Stability::Checked { radius, rate_hz } = s
        && radius.partial_cmp(&limits.max_spectral_radius) != Some(std::cmp::Ordering::Less)
    {
        return Err(Refusal::Unstable {
            radius,
            limit: limits.max_spectral_radius,
            rate_hz,
        });
    }
    Ok(s)
}
