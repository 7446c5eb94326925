//! Control laws of a sampled virtual-mechanism controller (design note
//! `discrete-time-control.md` §2).
//!
//! * [`LawKind::Explicit`]: the paper's law at the measured state,
//!   `τ = -J_q^T (f_s(z) + f_d(zdot))`, virtual joints advanced by their own
//!   linearly-implicit step. Exact in continuous time (called every plant sub-step); at
//!   1 kHz with one sample of delay the paper's gains diverge with it.
//! * [`LawKind::Implicit`]: backward Euler in the mechanism's coordinates, evaluated at the
//!   one-step prediction of the state from the torque in flight. With the extended inertia
//!   model `M_e = blkdiag(s M(q) (+ armature), M_c(q_c))`, spring coordinates `z = h(q_e)`,
//!   `J = dh/dq_e`, `W = C' + T K'` (local damping and stiffness), the torque held over the
//!   next period is
//!
//!   `τ_e = -M_e (M_e + T J^T W J)^-1 J^T b`,  `b = f_s(ẑ) + f_d(ẑdot) + T K' J qd̂_e`,
//!
//!   which equals `-J^T (I + T W Λ^-1)^-1 (K ẑ + W ẑdot)` (push-through identity, `Λ^-1 =
//!   J M_e^-1 J^T`) for linear elements, but needs only an `n_e x n_e` SPD solve that stays
//!   well posed when `J` is near singular. `ẑ, ẑdot` are the coordinates at the predicted
//!   state with the reference taken at the end of the implicit step. Nonlinear springs
//!   (deadzones) enter by their force and tangent stiffness at `ẑ`. The virtual joints
//!   advance by the same step and the same forces.
//!
//! Timing (`delay_samples = d`): the torque answering the state measured at `t_k` is held
//! over `[t_{k+d}, t_{k+d+1})`. With `d = 1` (a real Franka, `trocard`, the realtime
//! plant) the law first predicts the robot to `t_{k+1}` under the torque in flight (the
//! answer to `k-1`, which the plant applies during `[t_k, t_{k+1})`):
//! `qd̂ = qd + T a`, `q̂ = q + T qd + T²/2 a`, `a = M_e^-1 (τ_flight - g(q_m) - C(q_m, qd) qd - τ_f(qd))`,
//! `q_m = q + T/2 qd` (one inverse-dynamics pass for both).
//! The reference is sampled at `t_k + (d + 1) T` ([`Law::reference_lead`]). Gravity
//! feed-forward and the gravity the prediction removes are taken at the midpoint of the
//! hold interval they belong to (`q + T/2 qd` of that interval's start state).
//!
//! Disturbance estimate ([`Law::disturbance_observer_s`] `= τ_o > 0`, with one sample of
//! delay): `d̂ += β M_e (qd - qd̂_prev) / T`, `β = T / (τ_o + T)`, from the velocity the
//! previous tick predicted for this one, clamped per joint to
//! [`Law::disturbance_limit`] times the effort limit. It enters the prediction,
//! `a = M_e^-1 (τ_flight - g - C qd - τ_f + d̂)`, and the implicit step, whose velocity gains
//! what `d̂` adds over it: `b += T W J M_e^-1 d̂` (zero on the virtual joints). In steady state
//! under a constant contact force `d̂ = J^T F` and the static displacement is the
//! continuous-time one.

use serde::{Deserialize, Serialize};

/// Which discretisation a controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawKind {
    /// The paper's law at the measured state (continuous-time design, no compensation).
    Explicit,
    /// Backward Euler in the mechanism's coordinates at the predicted state.
    #[default]
    Implicit,
}

impl LawKind {
    /// Name as written in configuration files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            LawKind::Explicit => "explicit",
            LawKind::Implicit => "implicit",
        }
    }
}

impl std::str::FromStr for LawKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "explicit" => Ok(LawKind::Explicit),
            "implicit" => Ok(LawKind::Implicit),
            other => Err(format!(
                "unknown control law '{other}' (expected 'explicit' or 'implicit')"
            )),
        }
    }
}

/// Velocity scale of the smoothed Coulomb friction `f tanh(qd / v_f)` in the prediction,
/// rad/s (the plant simulator's default).
pub const FRICTION_VELOCITY: f64 = 0.01;

/// Default time constant of the implicit law's disturbance estimate, s
/// ([`Law::disturbance_observer_s`]).
pub const DISTURBANCE_OBSERVER_S: f64 = 0.01;

/// Default bound of the disturbance estimate, as a fraction of each joint's effort limit
/// ([`Law::disturbance_limit`]).
pub const DISTURBANCE_LIMIT: f64 = 0.2;

/// A control law and the timing it is designed for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Law {
    /// Discretisation.
    pub kind: LawKind,
    /// Samples between the state a torque answers and the start of the period it is held
    /// over: 0 (ideal sample and hold) or 1 (the daemon's, the realtime plant's and a real
    /// robot's timing). Only the implicit law uses it.
    pub delay_samples: u32,
    /// Scale of the controller's model of the robot inertia `M(q)` (> 0): the law uses
    /// `inertia_scale · M(q)`. Under-estimating (e.g. 0.8) is the safe side.
    pub inertia_scale: f64,
    /// Include the Coriolis/centrifugal torque `C(q, qd) qd` in the prediction.
    pub predict_coriolis: bool,
    /// Include the model's joint damping `d` and Coulomb friction `f` in the prediction,
    /// as `τ_f(qd) = d ∘ qd + f ∘ tanh(qd / friction_velocity)` (the model's values: the
    /// URDF's `<dynamics>` or the `[model]` section, [`crate::model_section`]).
    pub predict_friction: bool,
    /// Velocity scale `v_f` of the smoothed Coulomb friction of the model, rad/s (> 0).
    pub friction_velocity: f64,
    /// Fraction `α` in [0, 1] of the model's friction `τ_f` the implicit law adds to its
    /// torque (feed-forward at the predicted velocity at the start of the hold interval);
    /// 0 (the default): none. Compensation injects the energy friction would have taken:
    /// the robot's joints stay dissipative only while `α τ_f(v) v <= τ_f,real(v) v` for every
    /// `v`, i.e. while the model does not over-estimate the real friction (`docs/mechanism.md`).
    pub friction_compensation: f64,
    /// Time constant `τ_o` of the prediction's disturbance estimate, s (>= 0; 0: off). Used
    /// by the implicit law with one sample of delay (the only one that predicts); ignored
    /// otherwise. Each tick the generalised force the model missed over the last period,
    /// `M (qd - qd̂) / T` (measured minus predicted velocity), is low-pass filtered into
    /// `d̂ += β M (qd - qd̂) / T`, `β = T / (τ_o + T)`, and `d̂` joins the prediction's
    /// acceleration and the implicit step's dynamics (`M_e qd_e+ = M_e qd̂_e + T (τ_e + d̂)`),
    /// so a steady contact force is neither read as an acceleration about to happen nor
    /// lets the springs look softer than they are. It is not fed forward into the torque:
    /// the mechanism's impedance, not a force cancellation, answers the contact. Reset on
    /// activation.
    pub disturbance_observer_s: f64,
    /// Bound of each component of the disturbance estimate, as a fraction in (0, 1] of that
    /// joint's effort limit (the URDF's; [`DISTURBANCE_LIMIT`] by default), so a velocity
    /// glitch cannot kick the prediction by more than `T M^-1` times that.
    pub disturbance_limit: f64,
    /// Control period the law runs at, s (> 0). Each tick uses the period it is given; this
    /// one is used where none has been measured yet: for the torque held over the first
    /// period after activation (and the virtual joints' step over it).
    pub nominal_period_s: f64,
    /// Cut-off of the first-order low-pass on the measured joint velocity the law is given,
    /// Hz (>= 0; 0: off, the default): [`crate::velocity_filter`]. Every use of the velocity
    /// (prediction, disturbance estimate, the law) sees the filtered one. Reset on activation.
    pub velocity_filter_hz: f64,
}

impl Default for Law {
    fn default() -> Self {
        Law::implicit(1)
    }
}

/// A law that cannot be run.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LawError {
    /// `inertia_scale` must be finite and > 0.
    #[error("law.inertia_scale = {0} must be finite and > 0")]
    InertiaScale(f64),
    /// `nominal_period_s` must be finite and > 0.
    #[error("law.nominal_period_s = {0} s must be finite and > 0")]
    Period(f64),
    /// `delay_samples` must be 0 or 1.
    #[error("law.delay_samples = {0}: the law compensates 0 or 1 samples of delay")]
    Delay(u32),
    /// `friction_velocity` must be finite and > 0.
    #[error("law.friction_velocity = {0} rad/s must be finite and > 0")]
    FrictionVelocity(f64),
    /// `friction_compensation` must be in [0, 1].
    #[error(
        "law.friction_compensation = {0} must be in [0, 1] (a fraction of the model's friction)"
    )]
    FrictionCompensation(f64),
    /// `disturbance_observer_s` must be finite and >= 0.
    #[error(
        "law.disturbance_observer_s = {0} s must be finite and >= 0 (0: no disturbance estimate)"
    )]
    DisturbanceObserver(f64),
    /// `disturbance_limit` must be in (0, 1].
    #[error(
        "law.disturbance_limit = {0} must be in (0, 1] (a fraction of each joint's effort limit)"
    )]
    DisturbanceLimit(f64),
    /// `velocity_filter_hz` must be finite and >= 0.
    #[error("law.velocity_filter_hz = {0} Hz must be finite and >= 0 (0: no velocity filter)")]
    VelocityFilter(f64),
    /// Friction compensation is only part of the implicit law.
    #[error(
        "law.friction_compensation = {0}: only the implicit law compensates friction (set it to 0 for the explicit law)"
    )]
    CompensationNeedsImplicit(f64),
}

impl Law {
    /// The paper's explicit law.
    pub const EXPLICIT: Law = Law {
        kind: LawKind::Explicit,
        delay_samples: 1,
        inertia_scale: 1.0,
        predict_coriolis: true,
        predict_friction: true,
        friction_velocity: FRICTION_VELOCITY,
        friction_compensation: 0.0,
        disturbance_observer_s: 0.0,
        disturbance_limit: DISTURBANCE_LIMIT,
        nominal_period_s: 1e-3,
        velocity_filter_hz: 0.0,
    };

    /// The implicit law compensating `delay_samples` (0 or 1) samples of delay, with the
    /// model's inertia as it is.
    pub const fn implicit(delay_samples: u32) -> Law {
        Law {
            kind: LawKind::Implicit,
            delay_samples,
            inertia_scale: 1.0,
            predict_coriolis: true,
            predict_friction: true,
            friction_velocity: FRICTION_VELOCITY,
            friction_compensation: 0.0,
            disturbance_observer_s: if delay_samples == 1 {
                DISTURBANCE_OBSERVER_S
            } else {
                0.0
            },
            disturbance_limit: DISTURBANCE_LIMIT,
            nominal_period_s: 1e-3,
            velocity_filter_hz: 0.0,
        }
    }

    /// This law run at `rate_hz` (sets [`Self::nominal_period_s`]).
    pub fn at_rate(self, rate_hz: f64) -> Law {
        Law {
            nominal_period_s: 1.0 / rate_hz,
            ..self
        }
    }

    /// `kind` with the default settings (one sample of delay, inertia as modelled).
    pub fn of_kind(kind: LawKind) -> Law {
        Law {
            kind,
            ..Law::default()
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), LawError> {
        if !(self.inertia_scale.is_finite() && self.inertia_scale > 0.0) {
            return Err(LawError::InertiaScale(self.inertia_scale));
        }
        if !(self.nominal_period_s.is_finite() && self.nominal_period_s > 0.0) {
            return Err(LawError::Period(self.nominal_period_s));
        }
        if self.delay_samples > 1 {
            return Err(LawError::Delay(self.delay_samples));
        }
        if !(self.friction_velocity.is_finite() && self.friction_velocity > 0.0) {
            return Err(LawError::FrictionVelocity(self.friction_velocity));
        }
        let a = self.friction_compensation;
        if !(a.is_finite() && (0.0..=1.0).contains(&a)) {
            return Err(LawError::FrictionCompensation(a));
        }
        let o = self.disturbance_observer_s;
        if !(o.is_finite() && o >= 0.0) {
            return Err(LawError::DisturbanceObserver(o));
        }
        let b = self.disturbance_limit;
        if !(b.is_finite() && b > 0.0 && b <= 1.0) {
            return Err(LawError::DisturbanceLimit(b));
        }
        let f = self.velocity_filter_hz;
        if !(f.is_finite() && f >= 0.0) {
            return Err(LawError::VelocityFilter(f));
        }
        if a > 0.0 && self.kind == LawKind::Explicit {
            return Err(LawError::CompensationNeedsImplicit(a));
        }
        Ok(())
    }

    /// Time from the measured state to the instant the reference must be sampled at, for a
    /// control period `period` (s): `(d + 1) T` for the implicit law (the end of its step),
    /// 0 for the explicit one (the measured state's time).
    pub fn reference_lead(&self, period: f64) -> f64 {
        match self.kind {
            LawKind::Explicit => 0.0,
            LawKind::Implicit => (self.delay_samples as f64 + 1.0) * period,
        }
    }

    /// Time constant of the disturbance estimate that runs, s: [`Self::disturbance_observer_s`]
    /// for the implicit law with one sample of delay, 0 (none) otherwise.
    pub fn observer_time_constant(&self) -> f64 {
        if self.kind == LawKind::Implicit && self.delay_samples == 1 {
            self.disturbance_observer_s
        } else {
            0.0
        }
    }

    /// Short description, e.g. `"implicit (1-sample delay compensated, inertia x1)"`.
    pub fn describe(&self) -> String {
        match self.kind {
            LawKind::Explicit => "explicit".into(),
            LawKind::Implicit => {
                format!(
                    "implicit ({}, inertia x{})",
                    if self.delay_samples == 1 {
                        "1-sample delay compensated"
                    } else {
                        "no delay"
                    },
                    self.inertia_scale
                ) + &if self.observer_time_constant() > 0.0 {
                    format!(
                        ", disturbance estimate {:.0} ms",
                        self.observer_time_constant() * 1e3
                    )
                } else {
                    String::new()
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_named() {
        for k in [LawKind::Explicit, LawKind::Implicit] {
            assert_eq!(k.name().parse::<LawKind>(), Ok(k));
        }
        let e = "semi".parse::<LawKind>().unwrap_err();
        assert!(e.contains("'semi'"), "{e}");
    }

    #[test]
    fn validation_names_the_field() {
        let mut l = Law::default();
        assert!(l.validate().is_ok());
        l.inertia_scale = -0.5;
        assert_eq!(l.validate(), Err(LawError::InertiaScale(-0.5)));
        l.inertia_scale = 1.0;
        l.delay_samples = 2;
        assert_eq!(l.validate(), Err(LawError::Delay(2)));
    }

    #[test]
    fn disturbance_settings_are_checked_and_only_run_where_the_law_predicts() {
        let mut l = Law::default();
        assert_eq!(l.observer_time_constant(), DISTURBANCE_OBSERVER_S);
        l.disturbance_observer_s = -1e-3;
        assert_eq!(l.validate(), Err(LawError::DisturbanceObserver(-1e-3)));
        l.disturbance_observer_s = f64::NAN;
        assert!(matches!(
            l.validate(),
            Err(LawError::DisturbanceObserver(_))
        ));
        l.disturbance_observer_s = 0.0;
        assert!(l.validate().is_ok());
        l.disturbance_limit = 0.0;
        assert_eq!(l.validate(), Err(LawError::DisturbanceLimit(0.0)));
        l.disturbance_limit = 1.5;
        assert_eq!(l.validate(), Err(LawError::DisturbanceLimit(1.5)));
        assert_eq!(Law::implicit(0).observer_time_constant(), 0.0);
        let explicit = Law {
            kind: LawKind::Explicit,
            ..Law::default()
        };
        assert!(explicit.validate().is_ok());
        assert_eq!(explicit.observer_time_constant(), 0.0);
        let e = LawError::DisturbanceObserver(-1.0).to_string();
        assert!(e.contains("disturbance_observer_s"), "{e}");
    }

    #[test]
    fn reference_lead_is_end_of_step() {
        assert_eq!(Law::EXPLICIT.reference_lead(1e-3), 0.0);
        assert!((Law::implicit(1).reference_lead(1e-3) - 2e-3).abs() < 1e-18);
        assert!((Law::implicit(0).reference_lead(1e-3) - 1e-3).abs() < 1e-18);
    }

    #[test]
    fn toml_fields_are_checked() {
        let l: Law = toml::from_str("kind = \"explicit\"\ninertia_scale = 0.8").unwrap();
        assert_eq!(l.kind, LawKind::Explicit);
        assert_eq!(l.inertia_scale, 0.8);
        assert!(toml::from_str::<Law>("kind = \"euler\"").is_err());
        assert!(toml::from_str::<Law>("scale = 1.0").is_err());
    }
}
