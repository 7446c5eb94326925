//! Tip reference trajectories `r(t)` (world frame, m) and smooth transitions between them:
//! [`trocar_mechanism::BlendedReference`] (shared with the in-process replay of the
//! experiment crate) on the daemon's trajectory setting; the eight curve is
//! [`trocar_mechanism::task::eight`].
//!
//! A [`ReferenceGenerator`] is plain `Copy` data evaluated once per tick without
//! allocation. Switching trajectory never makes the reference jump: the new trajectory is
//! blended in from the reference position at the switch with the quintic
//! `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` (zero velocity and acceleration at both ends) over the
//! transition time, so `r` is C¹ and the velocity handed to the dampers is exact.

use nalgebra::Vector3;
use trocar_mechanism::{BlendedReference, Reference, ReferencePath};

pub use trocar_mechanism::smoothstep5;

use crate::config::ReferenceConfig;

/// The path of a trajectory setting.
pub fn path_of(target: ReferenceConfig) -> ReferencePath {
    match target {
        ReferenceConfig::Eight => ReferencePath::Eight,
        ReferenceConfig::Hold => ReferencePath::Hold,
        ReferenceConfig::Point(p) => ReferencePath::Point(p),
    }
}

/// The reference the RT loop follows: a target trajectory, blended in from `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceGenerator {
    target: ReferenceConfig,
    blended: BlendedReference,
}

impl ReferenceGenerator {
    /// Follows `target` from time `t0` (s), starting at position `from` (m) and blending
    /// over `transition_s` (s); a point target takes at least `distance / max_speed`.
    /// `Hold` holds `from`.
    pub fn start(
        target: ReferenceConfig,
        t0: f64,
        from: Vector3<f64>,
        transition_s: f64,
        max_speed: f64,
    ) -> Self {
        Self {
            target,
            blended: BlendedReference::start(path_of(target), t0, from, transition_s, max_speed),
        }
    }

    /// The trajectory being followed.
    pub fn target(&self) -> ReferenceConfig {
        self.target
    }

    /// Blend duration, s.
    pub fn blend_s(&self) -> f64 {
        self.blended.blend_s()
    }

    /// Reference at plant time `t` (s): position (m) and velocity (m/s), world frame.
    pub fn sample(&self, t: f64) -> Reference {
        self.blended.sample(t)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use trocar_mechanism::task::eight;

    fn fd(g: &ReferenceGenerator, t: f64) -> Vector3<f64> {
        let h = 1e-6;
        (g.sample(t + h).position - g.sample(t - h).position) / (2.0 * h)
    }

    #[test]
    fn velocity_is_the_derivative_of_position_everywhere() {
        let from = Vector3::new(0.42, 0.01, 0.2);
        for target in [
            ReferenceConfig::Eight,
            ReferenceConfig::Hold,
            ReferenceConfig::Point([0.5, -0.02, 0.12]),
        ] {
            let g = ReferenceGenerator::start(target, 2.0, from, 0.5, 0.05);
            for i in 0..200 {
                let t = 2.0 + 0.037 * i as f64 + 1e-3;
                let v = g.sample(t).velocity;
                assert!(
                    (v - fd(&g, t)).norm() < 1e-6,
                    "{target:?} at t = {t}: {v} vs fd"
                );
            }
        }
    }

    #[test]
    fn blend_starts_at_from_and_ends_on_the_target() {
        let from = Vector3::new(0.4, 0.0, 0.2);
        let g = ReferenceGenerator::start(ReferenceConfig::Eight, 1.0, from, 0.8, 0.05);
        let r = g.sample(1.0);
        assert!((r.position - from).norm() < 1e-15);
        assert!(r.velocity.norm() < 1e-15);
        // After the blend the generator is the eight curve delayed by t0.
        let r = g.sample(4.0);
        let e = eight(3.0);
        assert!(
            (r.position - e.position).norm() < 1e-15 && (r.velocity - e.velocity).norm() < 1e-15
        );
        // Before t0 it holds at `from`.
        assert!((g.sample(0.0).position - from).norm() < 1e-15);
    }

    #[test]
    fn far_points_are_approached_no_faster_than_max_speed_on_average() {
        let from = Vector3::zeros();
        let g = ReferenceGenerator::start(
            ReferenceConfig::Point([0.1, 0.0, 0.0]),
            0.0,
            from,
            0.2,
            0.05,
        );
        // 0.1 m at a peak of 0.05 m/s.
        assert!((g.blend_s() - 1.875 * 2.0).abs() < 1e-12);
        let peak = (0..1000)
            .map(|i| g.sample(i as f64 * g.blend_s() / 1000.0).velocity.norm())
            .fold(0.0, f64::max);
        assert!(peak <= 0.05 + 1e-9, "peak {peak}");
        assert!(peak > 0.049, "peak {peak}");
    }

    #[test]
    fn smoothstep_has_flat_ends() {
        assert_eq!(smoothstep5(0.0), (0.0, 0.0));
        assert_eq!(smoothstep5(1.0), (1.0, 0.0));
        assert_eq!(smoothstep5(f64::NAN).0, 1.0);
        let (s, _) = smoothstep5(0.5);
        assert!((s - 0.5).abs() < 1e-15);
    }
}
