//! Validation of the daemon configuration's values (those that need no robot model):
//! every check names the key, the value and what is allowed; the first failing check is
//! the error.

use super::{ConfigError, DaemonConfig, ReferenceKind, WaitStrategy, invalid};

fn positive(key: &'static str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{v} {unit} must be finite and > 0")))
    }
}

impl DaemonConfig {
    /// Checks every value that does not need the robot model.
    pub fn validate(&self) -> Result<(), ConfigError> {
        trocar_protocol::validate_prefix(&self.prefix)
            .map_err(|e| invalid("prefix", e.to_string()))?;
        if !(self.rate_hz.is_finite() && self.rate_hz >= 1.0 && self.rate_hz <= 100_000.0) {
            return Err(invalid(
                "rate_hz",
                format!("{} Hz must be in [1, 100000]", self.rate_hz),
            ));
        }
        let c = &self.controller;
        if c.mechanism.is_some() && c.mechanism_file.is_some() {
            return Err(invalid(
                "controller.mechanism",
                "give either `mechanism` (preset) or `mechanism_file`, not both",
            ));
        }
        if c.gains.is_some() && c.gains_file.is_some() {
            return Err(invalid(
                "controller.gains",
                "give either `gains` (preset) or `gains_file`, not both",
            ));
        }
        if self.model.urdf.is_none() {
            return Err(invalid(
                "model.urdf",
                "the [model] section needs `urdf` (the robot's URDF, relative to this file)",
            ));
        }
        self.model
            .validate()
            .map_err(|e| invalid(e.key, e.message))?;
        c.law_at(self.rate_hz).validate().map_err(|e| {
            let key = match e {
                trocar_mechanism::LawError::DisturbanceObserver(_) => {
                    "controller.disturbance_observer_s"
                }
                trocar_mechanism::LawError::VelocityFilter(_) => "controller.velocity_filter_hz",
                _ => "controller.inertia_scale",
            };
            invalid(key, e.to_string())
        })?;
        self.law().validate().map_err(|e| {
            invalid(
                "model.friction.compensation",
                format!("{e} (controller.law = \"{}\")", c.law.name()),
            )
        })?;
        let r = &self.reference;
        match (r.kind, r.position) {
            (ReferenceKind::Point, None) => {
                return Err(invalid(
                    "reference.position",
                    "kind = \"point\" needs position = [x, y, z] (m)",
                ));
            }
            (ReferenceKind::Point, Some(p)) if p.iter().any(|x| !x.is_finite()) => {
                return Err(invalid(
                    "reference.position",
                    format!("{p:?} must be finite"),
                ));
            }
            (ReferenceKind::Eight | ReferenceKind::Hold, Some(_)) => {
                return Err(invalid(
                    "reference.position",
                    "position is only used with kind = \"point\"",
                ));
            }
            _ => {}
        }
        let finite = |p: &[f64; 3]| p.iter().all(|x| x.is_finite());
        if !(finite(&r.region_min)
            && finite(&r.region_max)
            && (0..3).all(|i| r.region_min[i] < r.region_max[i]))
        {
            return Err(invalid(
                "reference.region_min",
                format!(
                    "region_min {:?} and region_max {:?} (m) must be finite with min < max on \
                     every axis",
                    r.region_min, r.region_max
                ),
            ));
        }
        if let Some(p) = r.position
            && !r.region().contains(&p)
        {
            return Err(invalid(
                "reference.position",
                format!(
                    "{p:?} m is outside the task region ({})",
                    r.region().describe()
                ),
            ));
        }
        // `reference eight` can always be asked for, and the gate checks poses on it.
        let (lo, hi) = trocar_mechanism::task::EIGHT_BOX;
        if !(r.region().contains(&lo) && r.region().contains(&hi)) {
            return Err(invalid(
                "reference.region_min",
                format!(
                    "the task region ({}) must contain the eight curve, {lo:?} to {hi:?} m",
                    r.region().describe()
                ),
            ));
        }
        positive("reference.transition_s", r.transition_s, "s")?;
        positive("reference.max_speed", r.max_speed, "m/s")?;
        let l = &self.limits;
        positive("limits.rate_limit", l.rate_limit, "N·m/s")?;
        positive("limits.ramp_s", l.ramp_s, "s")?;
        positive("limits.k_max_linear", l.k_max_linear, "N/m")?;
        positive("limits.k_max_angular", l.k_max_angular, "N·m/rad")?;
        positive("limits.c_max_linear", l.c_max_linear, "N·s/m")?;
        positive("limits.c_max_angular", l.c_max_angular, "N·m·s/rad")?;
        if !l.sampled_stability_check {
            return Err(invalid(
                "limits.sampled_stability_check",
                "false is refused: every gain set and mechanism is checked for stability of \
                 the implemented discrete loop at rate_hz (remove the key or set it to true)",
            ));
        }
        if !(l.max_spectral_radius > 0.0 && l.max_spectral_radius <= 1.0) {
            return Err(invalid(
                "limits.max_spectral_radius",
                format!("{} must be in (0, 1]", l.max_spectral_radius),
            ));
        }
        let h = &self.hold;
        for (key, values, unit) in [
            ("hold.damping", &h.damping, "N·m·s/rad"),
            ("hold.stiffness", &h.stiffness, "N·m/rad"),
        ] {
            if values.is_empty() {
                return Err(invalid(key, "needs one value or one per joint"));
            }
            if let Some((i, v)) = values
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
            {
                return Err(invalid(
                    key,
                    format!("entry {i} = {v} {unit} must be finite and >= 0"),
                ));
            }
        }
        if !(h.max_offset.is_finite() && h.max_offset > 0.0) {
            return Err(invalid(
                "hold.max_offset",
                format!("{} rad must be finite and > 0", h.max_offset),
            ));
        }
        if !h.gravity_compensation && !self.plant.compensates_gravity {
            return Err(invalid(
                "hold.gravity_compensation",
                "false is refused: the robot does not compensate gravity itself \
                 (plant.compensates_gravity = false), so a hold without g(q) lets the arm fall",
            ));
        }
        let t = &self.timing;
        positive("timing.stale_after_ms", t.stale_after_ms, "ms")?;
        positive("timing.max_state_age_ms", t.max_state_age_ms, "ms")?;
        positive("timing.predictive_margin_us", t.predictive_margin_us, "µs")?;
        if t.recover_after == 0 {
            return Err(invalid("timing.recover_after", "must be >= 1"));
        }
        if t.max_seq_gap == 0 {
            return Err(invalid("timing.max_seq_gap", "must be >= 1"));
        }
        if t.fault_after_errors == 0 {
            return Err(invalid("timing.fault_after_errors", "must be >= 1"));
        }
        let period_us = 1e6 / self.rate_hz;
        if t.wait == WaitStrategy::Predictive && t.predictive_margin_us >= period_us {
            return Err(invalid(
                "timing.predictive_margin_us",
                format!(
                    "{} µs must be shorter than the control period {period_us:.1} µs",
                    t.predictive_margin_us
                ),
            ));
        }
        self.rt
            .validate()
            .map_err(|e| invalid("rt.fifo_priority", e.to_string()))?;
        self.tank
            .validate()
            .map_err(|e| invalid("tank", format!("{}: {}", e.key, e.message)))?;
        self.monitor
            .validate()
            .map_err(|e| invalid("monitor", format!("{}: {}", e.key, e.message)))?;
        if t.wait == WaitStrategy::Spin && self.rt.is_fifo() {
            return Err(invalid(
                "timing.wait",
                "\"spin\" with rt.fifo_priority set is refused: a SCHED_FIFO thread that never \
                 sleeps is stalled by RT throttling (about 50 ms every second on these \
                 machines); use \"event\" or \"predictive\" with SCHED_FIFO, or drop \
                 rt.fifo_priority to spin under SCHED_OTHER",
            ));
        }
        Ok(())
    }
}
