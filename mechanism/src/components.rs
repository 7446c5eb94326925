//! Ideal components acting across one scalar operation-space coordinate `z` (paper §2.3):
//! springs (energy storage, `F = f_s(z)`, `dE/dz = f_s`), dampers (`F = f_d(zdot)`,
//! `f_d · zdot >= 0`), the inerter across a virtual joint (`F = m zddot`) and the virtual
//! rigid body of a dynamic extension.
//!
//! Sign convention: the force `F` is the generalised force the component exerts *against*
//! an increase of `z`; the controller applies `u = -J^T F`.

use crate::error::ComponentError;

fn finite(field: &'static str, value: f64) -> Result<(), ComponentError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ComponentError::NonFinite { field, value })
    }
}

/// Spring characteristic on one coordinate; the stiffness `k` comes from the gain set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Spring {
    /// No spring: zero force and energy (a damper-only element).
    None,
    /// Linear spring: `F = k (z - rest)`, `E = k (z - rest)^2 / 2`; `rest` in the coordinate's unit.
    Linear {
        /// Rest position (m or rad).
        rest: f64,
    },
    /// Piecewise-linear spring with a slack region: `F = 0` for `|z - rest| <= width`, outside
    /// `F = k (|e| - width) sign(e)`, `E = k (|e| - width)^2 / 2` with `e = z - rest`.
    /// The force is continuous; the slack region is `2 width` wide.
    Deadzone {
        /// Rest position (m or rad).
        rest: f64,
        /// Half-width of the slack region (m or rad), `>= 0`.
        width: f64,
    },
}

/// Spring output at one coordinate value.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpringState {
    /// Force (N or N·m).
    pub force: f64,
    /// Stored energy (J), `>= 0`.
    pub energy: f64,
    /// Local stiffness `dF/dz` (N/m or N·m/rad), used by the implicit extension step.
    pub stiffness: f64,
}

impl Spring {
    /// Check the characteristic's own parameters (finite, `width >= 0`).
    pub fn validate(&self) -> Result<(), ComponentError> {
        match *self {
            Spring::None => Ok(()),
            Spring::Linear { rest } => finite("rest", rest),
            Spring::Deadzone { rest, width } => {
                finite("rest", rest)?;
                finite("width", width)?;
                if width < 0.0 {
                    return Err(ComponentError::NegativeWidth(width));
                }
                Ok(())
            }
        }
    }

    /// Whether this element has a spring at all.
    pub fn is_present(&self) -> bool {
        !matches!(self, Spring::None)
    }

    /// Force, energy and local stiffness for stiffness `k` at coordinate value `z`.
    #[inline]
    pub fn evaluate(&self, k: f64, z: f64) -> SpringState {
        match *self {
            Spring::None => SpringState::default(),
            Spring::Linear { rest } => {
                let e = z - rest;
                SpringState {
                    force: k * e,
                    energy: 0.5 * k * e * e,
                    stiffness: k,
                }
            }
            Spring::Deadzone { rest, width } => {
                let e = z - rest;
                let excess = e.abs() - width;
                if excess > 0.0 {
                    SpringState {
                        force: k * excess * e.signum(),
                        energy: 0.5 * k * excess * excess,
                        stiffness: k,
                    }
                } else {
                    SpringState::default()
                }
            }
        }
    }
}

/// Damper characteristic on one coordinate; the coefficient `c` comes from the gain set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damper {
    /// No damper.
    None,
    /// Linear damper `F = c zdot`.
    Linear,
    /// Saturating viscous damper `F = c zdot / (1 + c |zdot| / max_force)`: linear for slow
    /// motion, force bounded by `max_force`; `F zdot >= 0` for every `zdot`.
    Saturating {
        /// Force bound (N or N·m), `> 0`.
        max_force: f64,
    },
}

/// Damper output at one coordinate velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DamperState {
    /// Force (N or N·m).
    pub force: f64,
    /// Dissipated power `F zdot` (W), `>= 0`.
    pub power: f64,
    /// Local damping `dF/dzdot` (N·s/m or N·m·s/rad), `>= 0`, used by the implicit step.
    pub slope: f64,
}

impl Damper {
    /// Check the characteristic's own parameters.
    pub fn validate(&self) -> Result<(), ComponentError> {
        match *self {
            Damper::None | Damper::Linear => Ok(()),
            Damper::Saturating { max_force } => {
                finite("max_force", max_force)?;
                if max_force <= 0.0 {
                    return Err(ComponentError::NotPositive {
                        field: "max_force",
                        value: max_force,
                    });
                }
                Ok(())
            }
        }
    }

    /// Whether this element has a damper at all.
    pub fn is_present(&self) -> bool {
        !matches!(self, Damper::None)
    }

    /// Force, dissipated power and slope for coefficient `c` at velocity `zdot` (m/s or rad/s).
    #[inline]
    pub fn evaluate(&self, c: f64, zdot: f64) -> DamperState {
        match *self {
            Damper::None => DamperState::default(),
            Damper::Linear => DamperState {
                force: c * zdot,
                power: c * zdot * zdot,
                slope: c,
            },
            Damper::Saturating { max_force } => {
                let s = 1.0 + c * zdot.abs() / max_force;
                let force = c * zdot / s;
                DamperState {
                    force,
                    power: force * zdot,
                    slope: c / (s * s),
                }
            }
        }
    }
}

/// Check one element's gains against its parts: `k, c` finite and `>= 0`, and zero where the
/// element has no spring / no damper.
pub fn validate_gains(
    spring: &Spring,
    damper: &Damper,
    k: f64,
    c: f64,
) -> Result<(), ComponentError> {
    finite("k", k)?;
    finite("c", c)?;
    if k < 0.0 {
        return Err(ComponentError::NegativeStiffness(k));
    }
    if c < 0.0 {
        return Err(ComponentError::NegativeDamping(c));
    }
    if !spring.is_present() && k != 0.0 {
        return Err(ComponentError::GainForAbsentPart {
            field: "k",
            value: k,
            what: "spring",
        });
    }
    if !damper.is_present() && c != 0.0 {
        return Err(ComponentError::GainForAbsentPart {
            field: "c",
            value: c,
            what: "damper",
        });
    }
    Ok(())
}

/// Ideal linear inerter across a virtual joint: `F = m qdd`, kinetic energy `m qd^2 / 2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inerter {
    /// Inertance (kg for a prismatic joint, kg·m² for a revolute one), `> 0`.
    pub inertance: f64,
}

impl Inerter {
    /// Check `inertance` is finite and `> 0` (a massless virtual joint has no defined acceleration).
    pub fn validate(&self) -> Result<(), ComponentError> {
        finite("inertance", self.inertance)?;
        if self.inertance <= 0.0 {
            return Err(ComponentError::NotPositive {
                field: "inertance",
                value: self.inertance,
            });
        }
        Ok(())
    }

    /// Force for joint acceleration `qdd` (m/s²): N.
    pub fn force(&self, qdd: f64) -> f64 {
        self.inertance * qdd
    }

    /// Kinetic energy at joint velocity `qd` (m/s): J.
    pub fn energy(&self, qd: f64) -> f64 {
        0.5 * self.inertance * qd * qd
    }
}

/// Virtual rigid link: mass (kg) and principal moments of inertia about its centre of mass (kg·m²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualBody {
    /// Mass, kg, `> 0`.
    pub mass: f64,
    /// Principal moments (about the link's x, y, z axes through the centre of mass), kg·m², each `> 0`.
    pub inertia: [f64; 3],
}

impl VirtualBody {
    /// Check the body is physical: finite, positive, triangle inequality on the moments.
    pub fn validate(&self) -> Result<(), ComponentError> {
        finite("mass", self.mass)?;
        if self.mass <= 0.0 {
            return Err(ComponentError::NotPositive {
                field: "mass",
                value: self.mass,
            });
        }
        for &i in &self.inertia {
            finite("inertia", i)?;
            if i <= 0.0 {
                return Err(ComponentError::NotPositive {
                    field: "inertia",
                    value: i,
                });
            }
        }
        let [a, b, c] = self.inertia;
        if a + b < c || a + c < b || b + c < a {
            return Err(ComponentError::InertiaTriangle(self.inertia));
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Central difference of a scalar function.
    fn diff(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn spring_force_is_energy_gradient() {
        let springs = [
            Spring::Linear { rest: 0.1 },
            Spring::Deadzone {
                rest: -0.02,
                width: 0.03,
            },
        ];
        let k = 1234.0;
        for s in springs {
            for i in -40..=40 {
                let z = i as f64 * 0.0037 + 0.0011;
                let st = s.evaluate(k, z);
                let de = diff(|x| s.evaluate(k, x).energy, z, 1e-7);
                assert!(
                    (st.force - de).abs() < 1e-5 * (1.0 + st.force.abs()),
                    "{s:?} z={z}: F={} dE={de}",
                    st.force
                );
                let df = diff(|x| s.evaluate(k, x).force, z, 1e-7);
                assert!(
                    (st.stiffness - df).abs() < 1e-3 * k,
                    "{s:?} z={z}: K'={} dF={df}",
                    st.stiffness
                );
                assert!(st.energy >= 0.0);
            }
        }
    }

    #[test]
    fn deadzone_is_slack_inside_and_continuous_at_edge() {
        let s = Spring::Deadzone {
            rest: 0.0,
            width: 0.03,
        };
        for z in [-0.03, -0.01, 0.0, 0.02, 0.03] {
            assert_eq!(s.evaluate(2000.0, z).force, 0.0);
            assert_eq!(s.evaluate(2000.0, z).energy, 0.0);
        }
        // continuity at the edge and closed-form outer branch
        let eps = 1e-9;
        assert!(s.evaluate(2000.0, 0.03 + eps).force.abs() < 1e-5);
        let st = s.evaluate(2000.0, -0.05);
        assert!((st.force - (-2000.0 * 0.02)).abs() < 1e-12);
        assert!((st.energy - 0.5 * 2000.0 * 0.02 * 0.02).abs() < 1e-12);
    }

    #[test]
    fn dampers_dissipate_and_saturate() {
        let dampers = [Damper::Linear, Damper::Saturating { max_force: 20.0 }];
        for d in dampers {
            for i in -50..=50 {
                let v = i as f64 * 0.1;
                let st = d.evaluate(300.0, v);
                assert!(st.power >= 0.0 && st.force * v >= 0.0, "{d:?} v={v}");
                assert!(st.slope >= 0.0);
                let df = diff(|x| d.evaluate(300.0, x).force, v + 1e-3, 1e-7);
                let sl = d.evaluate(300.0, v + 1e-3).slope;
                assert!(
                    (sl - df).abs() < 1e-4 * (1.0 + sl),
                    "{d:?} v={v}: slope {sl} vs {df}"
                );
            }
        }
        let sat = Damper::Saturating { max_force: 20.0 };
        assert!(sat.evaluate(300.0, 1e6).force < 20.0);
        // linear for slow motion: F = c v (1 - c v / F_max + ...)
        let slow = sat.evaluate(300.0, 1e-6).force;
        assert!((slow - 300.0e-6).abs() < 2e-5 * 300.0e-6, "{slow}");
    }

    #[test]
    fn gain_validation_rejects_non_passive_values() {
        let s = Spring::Linear { rest: 0.0 };
        let d = Damper::Linear;
        assert_eq!(
            validate_gains(&s, &d, -1.0, 1.0),
            Err(ComponentError::NegativeStiffness(-1.0))
        );
        assert_eq!(
            validate_gains(&s, &d, 1.0, -2.0),
            Err(ComponentError::NegativeDamping(-2.0))
        );
        assert!(matches!(
            validate_gains(&s, &d, f64::NAN, 1.0),
            Err(ComponentError::NonFinite { field: "k", .. })
        ));
        assert!(matches!(
            validate_gains(&s, &d, 1.0, f64::INFINITY),
            Err(ComponentError::NonFinite { field: "c", .. })
        ));
        assert!(matches!(
            validate_gains(&Spring::None, &d, 3.0, 1.0),
            Err(ComponentError::GainForAbsentPart { field: "k", .. })
        ));
        assert!(validate_gains(&s, &d, 0.0, 0.0).is_ok());
        assert_eq!(
            Spring::Deadzone {
                rest: 0.0,
                width: -0.1
            }
            .validate(),
            Err(ComponentError::NegativeWidth(-0.1))
        );
        assert!(Damper::Saturating { max_force: 0.0 }.validate().is_err());
        assert!(Inerter { inertance: 0.0 }.validate().is_err());
        assert!(
            Inerter {
                inertance: f64::NAN
            }
            .validate()
            .is_err()
        );
        assert!(Inerter { inertance: 0.1 }.validate().is_ok());
        assert!(
            VirtualBody {
                mass: 0.1,
                inertia: [0.01; 3]
            }
            .validate()
            .is_ok()
        );
        assert!(
            VirtualBody {
                mass: 0.1,
                inertia: [0.01, 0.01, 0.05]
            }
            .validate()
            .is_err()
        );
        assert!(
            VirtualBody {
                mass: -0.1,
                inertia: [0.01; 3]
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn inerter_energy_matches_work() {
        // Work of F = m qdd over a motion with constant acceleration equals the energy change.
        let m = Inerter { inertance: 0.1 };
        let (qd0, a, t) = (0.3, 2.0, 0.7);
        let work = m.force(a) * (qd0 * t + 0.5 * a * t * t);
        let de = m.energy(qd0 + a * t) - m.energy(qd0);
        assert!((work - de).abs() < 1e-12);
    }
}
