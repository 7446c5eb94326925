//! Tip reference trajectories `r(t)` (world frame, m) started at a plant time and blended in
//! from where the reference was: the daemon's reference, also replayed in-process by the
//! experiment crate. The eight curve is [`crate::task::eight`].
//!
//! A [`BlendedReference`] is plain `Copy` data evaluated without allocation. Starting a
//! trajectory never makes the reference jump: it is blended in from the position at the
//! start with the quintic `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` (zero velocity and acceleration at
//! both ends) over the transition time, so `r` is C¹ and its velocity is exact.

use nalgebra::Vector3;

use crate::kinematics::Reference;
use crate::task::eight;

/// The quintic blend `s(x)` and its derivative `ds/dx` for `x` in [0, 1] (clamped; a
/// non-finite `x` counts as the end).
pub fn smoothstep5(x: f64) -> (f64, f64) {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let x2 = x * x;
    (
        x2 * x * (10.0 - 15.0 * x + 6.0 * x2),
        30.0 * x2 * (1.0 - 2.0 * x + x2),
    )
}

/// The path a [`BlendedReference`] goes to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferencePath {
    /// The paper's eight curve, its phase origin at the start time.
    Eight,
    /// Hold the start position.
    Hold,
    /// A fixed point, world, m.
    Point([f64; 3]),
}

/// A path followed from plant time `t0`, blended in from position `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlendedReference {
    path: ReferencePath,
    /// Plant time at which the path started, s.
    t0: f64,
    /// Reference position when the path started, m.
    from: Vector3<f64>,
    /// Blend duration, s (> 0).
    blend_s: f64,
}

impl BlendedReference {
    /// Follows `path` from time `t0` (s), starting at position `from` (m) and blending over
    /// `transition_s` (s); a point takes at least `1.875 distance / max_speed` (m/s; the
    /// quintic's peak speed is 1.875 times its mean), so its peak speed is `max_speed`.
    pub fn start(
        path: ReferencePath,
        t0: f64,
        from: Vector3<f64>,
        transition_s: f64,
        max_speed: f64,
    ) -> Self {
        let mut blend_s = transition_s.max(1e-6);
        if let ReferencePath::Point(p) = path {
            let d = (Vector3::from(p) - from).norm();
            if max_speed > 0.0 && d.is_finite() {
                blend_s = blend_s.max(1.875 * d / max_speed);
            }
        }
        Self {
            path,
            t0,
            from,
            blend_s,
        }
    }

    /// The path being followed.
    pub fn path(&self) -> ReferencePath {
        self.path
    }

    /// Start time, s.
    pub fn t0(&self) -> f64 {
        self.t0
    }

    /// Blend duration, s.
    pub fn blend_s(&self) -> f64 {
        self.blend_s
    }

    /// Reference at plant time `t` (s): position (m) and velocity (m/s), world frame; before
    /// `t0` it holds `from`.
    pub fn sample(&self, t: f64) -> Reference {
        let tau = (t - self.t0).max(0.0);
        let (goal, goal_v) = match self.path {
            ReferencePath::Eight => {
                let r = eight(tau);
                (r.position, r.velocity)
            }
            ReferencePath::Hold => (self.from, Vector3::zeros()),
            ReferencePath::Point(p) => (Vector3::from(p), Vector3::zeros()),
        };
        let (s, ds) = smoothstep5(tau / self.blend_s);
        let d = goal - self.from;
        Reference {
            position: self.from + d * s,
            velocity: goal_v * s + d * (ds / self.blend_s),
        }
    }
}
