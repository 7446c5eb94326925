//! The safety stage: the last thing every torque passes through before it is published.
//!
//! Whatever the controller computed, the published torque is finite, within the URDF
//! effort limits, and its controller part changes by at most `rate_limit * dt` per tick
//! (the Franka enforces 1000 N·m/s on the commanded torque). Gravity feed-forward is not
//! rate limited: on a Franka the robot compensates gravity itself and the limit applies to
//! the user torque only; trocar adds gravity in the daemon and keeps the same rule.
//!
//! Allocation-free and panic-free: fixed-size arrays, no `Vec`, every input checked.

use trocar_protocol::MAX_JOINTS;

/// Status bits reported by [`SafetyStage::apply`], also published in telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafetyFlags(pub u32);

impl SafetyFlags {
    /// The controller torque had a NaN or infinite entry; the fallback torque was used.
    pub const NON_FINITE: u32 = 1 << 0;
    /// At least one joint was clamped to its effort limit.
    pub const EFFORT_CLAMPED: u32 = 1 << 1;
    /// At least one joint's controller torque was rate limited.
    pub const RATE_LIMITED: u32 = 1 << 2;
    /// The fallback torque itself was non-finite; zero controller torque was used.
    pub const FALLBACK_NON_FINITE: u32 = 1 << 3;

    /// True if bit `bit` is set.
    pub fn contains(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// Limits enforced by the daemon; fixed at start-up, never changed by clients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Number of joints used (`<= MAX_JOINTS`).
    pub n: usize,
    /// Effort limit per joint, N·m (or N), from the URDF; `> 0`.
    pub effort: [f64; MAX_JOINTS],
    /// Largest rate of change of the controller torque, N·m/s (default 1000).
    pub rate_limit: f64,
}

/// Why a set of limits cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyError {
    /// More joints than the wire format carries.
    #[error("{n} joints exceed the protocol capacity of {MAX_JOINTS}")]
    TooManyJoints {
        /// Joints requested.
        n: usize,
    },
    /// A non-positive or non-finite effort limit.
    #[error("effort limit of joint {joint} is {value}: it must be finite and > 0")]
    BadEffort {
        /// Joint index.
        joint: usize,
        /// The offending limit, N·m.
        value: f64,
    },
    /// A non-positive or non-finite rate limit.
    #[error("torque rate limit {0} N·m/s must be finite and > 0")]
    BadRate(f64),
}

impl SafetyLimits {
    /// Limits for `effort.len()` joints, `effort` in N·m, `rate_limit` in N·m/s.
    pub fn new(effort: &[f64], rate_limit: f64) -> Result<Self, SafetyError> {
        if effort.len() > MAX_JOINTS {
            return Err(SafetyError::TooManyJoints { n: effort.len() });
        }
        if !(rate_limit.is_finite() && rate_limit > 0.0) {
            return Err(SafetyError::BadRate(rate_limit));
        }
        let mut e = [0.0; MAX_JOINTS];
        for (joint, (&value, slot)) in effort.iter().zip(e.iter_mut()).enumerate() {
            if !(value.is_finite() && value > 0.0) {
                return Err(SafetyError::BadEffort { joint, value });
            }
            *slot = value;
        }
        Ok(Self {
            n: effort.len(),
            effort: e,
            rate_limit,
        })
    }
}

/// Stateful safety filter: remembers the last published controller torque for the
/// rate limit. One per RT loop.
#[derive(Debug, Clone)]
pub struct SafetyStage {
    limits: SafetyLimits,
    last_control: [f64; MAX_JOINTS],
}

impl SafetyStage {
    /// A stage whose last controller torque is zero (the robot starts unpowered).
    pub fn new(limits: SafetyLimits) -> Self {
        Self {
            limits,
            last_control: [0.0; MAX_JOINTS],
        }
    }

    /// The limits this stage enforces.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The controller torque published last, N·m (dim `n`).
    pub fn last_control(&self) -> &[f64] {
        &self.last_control[..self.limits.n]
    }

    /// Filters one tick. `control` is the controller torque (N·m, dim `n`, may hold
    /// NaN), `feedforward` the gravity feed-forward (N·m, not rate limited; non-finite
    /// entries count as 0), `fallback` the safe controller torque used when `control`
    /// is not finite (e.g. a joint-damping brake), `dt` the tick period (s; non-finite or
    /// negative means 0, which freezes the controller torque). Writes the torque to
    /// publish into `out` (dim `n`) and returns what was done.
    pub fn apply(
        &mut self,
        control: &[f64],
        feedforward: &[f64],
        fallback: &[f64],
        dt: f64,
        out: &mut [f64],
    ) -> SafetyFlags {
        let n = self.limits.n;
        let mut flags = 0u32;
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let step = self.limits.rate_limit * dt;

        let control_ok = control.len() >= n && control[..n].iter().all(|x| x.is_finite());
        let fallback_ok = fallback.len() >= n && fallback[..n].iter().all(|x| x.is_finite());
        if !control_ok {
            flags |= SafetyFlags::NON_FINITE;
            if !fallback_ok {
                flags |= SafetyFlags::FALLBACK_NON_FINITE;
            }
        }

        for i in 0..n.min(out.len()) {
            let wanted = if control_ok {
                control[i]
            } else if fallback_ok {
                fallback[i]
            } else {
                0.0
            };
            let last = self.last_control[i];
            let limited = wanted.clamp(last - step, last + step);
            if limited != wanted {
                flags |= SafetyFlags::RATE_LIMITED;
            }
            let ff = feedforward.get(i).copied().filter(|x| x.is_finite());
            let total = limited + ff.unwrap_or(0.0);
            let e = self.limits.effort[i];
            let clamped = total.clamp(-e, e);
            if clamped != total {
                flags |= SafetyFlags::EFFORT_CLAMPED;
            }
            // What the robot really receives defines the controller torque for the next
            // rate limit: the clamp may have cut it.
            self.last_control[i] = clamped - ff.unwrap_or(0.0);
            out[i] = clamped;
        }
        SafetyFlags(flags)
    }

    /// Forgets the torque history (e.g. after the plant restarted): the next tick ramps
    /// from `control` (N·m, dim `n`; non-finite entries count as 0).
    pub fn reset_to(&mut self, control: &[f64]) {
        for (i, slot) in self.last_control[..self.limits.n].iter_mut().enumerate() {
            *slot = control
                .get(i)
                .copied()
                .filter(|x| x.is_finite())
                .unwrap_or(0.0);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn stage() -> SafetyStage {
        SafetyStage::new(SafetyLimits::new(&[87.0, 87.0, 12.0], 1000.0).unwrap())
    }

    #[test]
    fn bad_limits_are_rejected_with_the_joint() {
        let e = SafetyLimits::new(&[87.0, -1.0], 1000.0).unwrap_err();
        assert_eq!(
            e,
            SafetyError::BadEffort {
                joint: 1,
                value: -1.0
            }
        );
        assert!(e.to_string().contains("joint 1"));
        assert!(SafetyLimits::new(&[87.0], f64::NAN).is_err());
        assert!(SafetyLimits::new(&[1.0; MAX_JOINTS + 1], 1.0).is_err());
    }

    #[test]
    fn rate_limit_caps_change_per_tick_and_feedforward_passes() {
        let mut s = stage();
        let mut out = [0.0; 3];
        let f = s.apply(
            &[10.0, -10.0, 0.5],
            &[5.0, 0.0, 0.0],
            &[0.0; 3],
            1e-3,
            &mut out,
        );
        // 1000 N·m/s * 1 ms = 1 N·m per tick on the controller part.
        assert_eq!(out, [6.0, -1.0, 0.5]);
        assert!(f.contains(SafetyFlags::RATE_LIMITED));
        let f = s.apply(
            &[10.0, -10.0, 0.5],
            &[5.0, 0.0, 0.0],
            &[0.0; 3],
            1e-3,
            &mut out,
        );
        assert_eq!(out, [7.0, -2.0, 0.5]);
        assert!(f.contains(SafetyFlags::RATE_LIMITED));
    }

    #[test]
    fn non_finite_uses_fallback_and_flags() {
        let mut s = stage();
        let mut out = [0.0; 3];
        let f = s.apply(
            &[f64::NAN, 0.0, 0.0],
            &[0.0; 3],
            &[0.3, -0.2, 0.1],
            1e-3,
            &mut out,
        );
        assert!(f.contains(SafetyFlags::NON_FINITE));
        assert_eq!(out, [0.3, -0.2, 0.1]);
        let f = s.apply(
            &[f64::INFINITY; 3],
            &[f64::NAN; 3],
            &[f64::NAN; 3],
            1e-3,
            &mut out,
        );
        assert!(f.contains(SafetyFlags::FALLBACK_NON_FINITE));
        assert!(out.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn effort_clamp_includes_feedforward() {
        let mut s = stage();
        s.reset_to(&[0.0, 0.0, 11.5]);
        let mut out = [0.0; 3];
        let f = s.apply(
            &[0.0, 0.0, 12.0],
            &[0.0, 0.0, 3.0],
            &[0.0; 3],
            1e-3,
            &mut out,
        );
        assert_eq!(out[2], 12.0);
        assert!(f.contains(SafetyFlags::EFFORT_CLAMPED));
        // The clamp cut the controller part to 9: the next rate step starts from there.
        assert_eq!(s.last_control()[2], 9.0);
    }

    proptest! {
        /// For any input sequence the output is finite, within the effort limits, and
        /// its controller part moves by at most rate_limit * dt per tick.
        #[test]
        fn output_always_finite_bounded_and_rate_limited(
            seq in prop::collection::vec(
                (prop::array::uniform3(prop_oneof![
                    -1e6f64..1e6, Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]),
                 prop::array::uniform3(-50f64..50.0),
                 prop::array::uniform3(prop_oneof![-1e3f64..1e3, Just(f64::NAN)]),
                 prop_oneof![0.0f64..0.01, Just(f64::NAN), Just(-1.0)]),
                1..60)
        ) {
            let mut s = stage();
            let mut out = [0.0; 3];
            for (control, ff, fallback, dt) in seq {
                let before: Vec<f64> = s.last_control().to_vec();
                s.apply(&control, &ff, &fallback, dt, &mut out);
                let step = if dt.is_finite() && dt > 0.0 { 1000.0 * dt } else { 0.0 };
                for i in 0..3 {
                    prop_assert!(out[i].is_finite());
                    prop_assert!(out[i].abs() <= s.limits().effort[i]);
                    // Against what the previous controller torque would give with this
                    // tick's feed-forward (clamp is 1-Lipschitz, so this bounds the jump).
                    let e = s.limits().effort[i];
                    let held = (before[i] + ff[i]).clamp(-e, e);
                    let moved = (out[i] - held).abs();
                    prop_assert!(moved <= step + 1e-9, "joint {} moved {} > {}", i, moved, step);
                    prop_assert!((out[i] - s.last_control()[i] - ff[i]).abs() < 1e-9);
                }
            }
        }
    }
}
