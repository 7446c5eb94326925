//! A first-order low-pass on the measured joint velocity, per joint, discrete
//! ([`crate::law::Law::velocity_filter_hz`]).
//!
//! A robot's joint velocity is often the backward difference of a quantised encoder: with a
//! resolution `δ` (rad) at period `T` it moves in steps of `δ / T` (1e-5 rad at 1 kHz:
//! 0.01 rad/s) from one sample to the next, and a law whose velocity gain is of the order of
//! `M / T` turns every step into a torque jump. The filter
//!
//! `v_f,k = v_f,k-1 + α (qd_k - v_f,k-1)`,  `α = 1 - exp(-2π f_c T_k)`
//!
//! (the exact discretisation of `τ v̇_f = qd - v_f`, `τ = 1 / (2π f_c)`, for a velocity held
//! over the period `T_k` the tick is given) hands the law `v_f` instead of `qd`: a step of
//! `δ / T` moves the law's velocity by `α δ / T`. Its lag, `τ` at low frequency, is in the
//! loop: `trocar_synthesis::discrete` models it (one state per joint), so the certificate is
//! that of the loop that runs. On activation the state is set to the measured velocity
//! (no transient). `f_c = 0`: off, `v_f = qd`. Fixed-size, no allocation.

use crate::mechanism::MAX_JOINTS;

/// The cut-off `trocard` runs by default (`[controller] velocity_filter_hz`), Hz, and the one
/// `trocar_synthesis::LoopCertifySpec::new` (`trocarctl gains check`, `synthesize`)
/// certifies with: none. A first-order lag that removes the torque-rate limiting a
/// differenced 10 µrad encoder causes at 1 kHz (30 Hz, 5.3 ms) costs the loop its tolerance
/// of lost and late answers, and one that keeps it (100 Hz) does not remove the limiting
/// (`docs/daemon.md`); [`FRANKA_ENCODER_CUTOFF_HZ`] is set where the sensors need it.
pub const DEFAULT_CUTOFF_HZ: f64 = 0.0;

/// The cut-off `config/trocard-1khz.toml` runs, Hz (lag 5.3 ms): the highest tried (30–300
/// Hz) under which the paper's Table 1 gains at 1 kHz against `trocar-sim --plant franka`
/// (10 µrad encoder, velocity by differencing) no longer meet the 1000 N·m/s torque-rate
/// limit on more than a handful of ticks.
pub const FRANKA_ENCODER_CUTOFF_HZ: f64 = 30.0;

/// Gain per period `α = 1 - exp(-2π f_c T)` of the filter at cut-off `cutoff_hz` (Hz, > 0)
/// and period `period_s` (s, > 0); 1 (no filtering) for `cutoff_hz = 0`.
pub fn filter_gain(cutoff_hz: f64, period_s: f64) -> f64 {
    if cutoff_hz > 0.0 {
        -(-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp_m1()
    } else {
        1.0
    }
}

/// Lag of the filter at low frequency, s: `1 / (2π f_c)` (0 when off).
pub fn filter_lag_s(cutoff_hz: f64) -> f64 {
    if cutoff_hz > 0.0 {
        1.0 / (2.0 * std::f64::consts::PI * cutoff_hz)
    } else {
        0.0
    }
}

/// State of the velocity filter of one controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityFilter {
    cutoff_hz: f64,
    state: [f64; MAX_JOINTS],
    primed: bool,
}

impl Default for VelocityFilter {
    fn default() -> Self {
        VelocityFilter::new(0.0)
    }
}

impl VelocityFilter {
    /// A filter at `cutoff_hz` (Hz; 0 or a non-finite or negative value: off; the caller
    /// validates, [`crate::law::Law::validate`]).
    pub fn new(cutoff_hz: f64) -> Self {
        VelocityFilter {
            cutoff_hz: if cutoff_hz.is_finite() && cutoff_hz > 0.0 {
                cutoff_hz
            } else {
                0.0
            },
            state: [0.0; MAX_JOINTS],
            primed: false,
        }
    }

    /// Cut-off frequency, Hz (0: off).
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// Whether the filter changes anything.
    pub fn is_on(&self) -> bool {
        self.cutoff_hz > 0.0
    }

    /// Starts from the measured velocity `qd` (dim `n <= MAX_JOINTS`, rad/s): activation.
    pub fn reset(&mut self, qd: &[f64]) {
        let n = qd.len().min(MAX_JOINTS);
        self.state = [0.0; MAX_JOINTS];
        self.state[..n].copy_from_slice(&qd[..n]);
        self.primed = true;
    }

    /// Filters the measured velocity `qd` (dim `n`, rad/s) held over a period `dt` (s, > 0)
    /// and returns the filtered one (first `n` entries). Unprimed (no [`Self::reset`] yet)
    /// it starts from `qd`. The state is not changed: [`Self::commit`] it once the tick
    /// that used it succeeded.
    pub fn peek(&self, qd: &[f64], dt: f64) -> [f64; MAX_JOINTS] {
        let n = qd.len().min(MAX_JOINTS);
        let mut out = [0.0; MAX_JOINTS];
        if !self.is_on() || !self.primed {
            out[..n].copy_from_slice(&qd[..n]);
            return out;
        }
        let a = filter_gain(self.cutoff_hz, dt);
        for j in 0..n {
            out[j] = self.state[j] + a * (qd[j] - self.state[j]);
        }
        out
    }

    /// Keeps `filtered` (from [`Self::peek`]) as the state.
    pub fn commit(&mut self, filtered: &[f64; MAX_JOINTS]) {
        self.state = *filtered;
        self.primed = true;
    }

    /// The filtered velocity of the last committed tick (dim `MAX_JOINTS`).
    pub fn state(&self) -> &[f64; MAX_JOINTS] {
        &self.state
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The filter's step response is the continuous first-order one sampled at the ticks
    /// (exact discretisation for a held input), and it is off at 0 Hz.
    #[test]
    fn step_response_is_the_sampled_first_order_lag() {
        let (fc, t) = (40.0, 1e-3);
        let tau = filter_lag_s(fc);
        let mut f = VelocityFilter::new(fc);
        f.reset(&[0.0, 0.0]);
        for k in 1..=30 {
            let v = f.peek(&[1.0, -2.0], t);
            f.commit(&v);
            let expected = 1.0 - (-(k as f64) * t / tau).exp();
            assert!((v[0] - expected).abs() < 1e-12, "tick {k}: {}", v[0]);
            assert!((v[1] + 2.0 * expected).abs() < 1e-12);
        }
        let off = VelocityFilter::new(0.0);
        assert!(!off.is_on());
        assert_eq!(off.peek(&[0.3], t)[0], 0.3);
        assert_eq!(filter_gain(0.0, t), 1.0);
        // A quantisation step of the differenced velocity reaches the law scaled by α.
        let a = filter_gain(fc, t);
        assert!((a - (1.0 - (-2.0 * std::f64::consts::PI * fc * t).exp())).abs() < 1e-15);
        assert!(a > 0.2 && a < 0.23, "{a}");
    }

    #[test]
    fn peek_leaves_the_state_and_reset_starts_at_the_measurement() {
        let mut f = VelocityFilter::new(50.0);
        // Unprimed: the measurement as it is.
        assert_eq!(f.peek(&[0.5], 1e-3)[0], 0.5);
        f.reset(&[0.2]);
        let v = f.peek(&[1.2], 1e-3);
        assert_eq!(f.state()[0], 0.2);
        assert!(v[0] > 0.2 && v[0] < 1.2);
        f.commit(&v);
        assert_eq!(f.state()[0], v[0]);
        for bad in [f64::NAN, -1.0, f64::INFINITY] {
            assert!(!VelocityFilter::new(bad).is_on());
        }
    }
}
