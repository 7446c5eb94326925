//! 3+3 spatial algebra used by the algorithms.
//!
//! A motion (twist / spatial acceleration) is a pair `(lin, ang)`: the linear velocity of
//! the point at the frame origin and the angular velocity. A force (wrench) is a pair
//! `(lin, ang)`: the force and the moment about the frame origin. A placement `(rot, pos)`
//! of frame `i` in frame `p` maps coordinates `x_p = rot * x_i + pos`.

use nalgebra::{Matrix3, Vector3};

pub(crate) type V3 = Vector3<f64>;
pub(crate) type M3 = Matrix3<f64>;

/// Skew-symmetric matrix `[v]x` with `[v]x w = v × w`.
#[inline(always)]
pub(crate) fn skew(v: &V3) -> M3 {
    M3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `rot^T * x` written out (avoids building the transpose).
#[inline(always)]
pub(crate) fn tr_mul(rot: &M3, x: &V3) -> V3 {
    rot.tr_mul(x)
}

/// Motion from parent to child coordinates: `(rot, pos)` is the child placement in the parent.
#[inline(always)]
pub(crate) fn motion_to_child(rot: &M3, pos: &V3, lin: &V3, ang: &V3) -> (V3, V3) {
    (tr_mul(rot, &(lin + ang.cross(pos))), tr_mul(rot, ang))
}

/// Force from child to parent coordinates: `(rot, pos)` is the child placement in the parent.
#[inline(always)]
pub(crate) fn force_to_parent(rot: &M3, pos: &V3, lin: &V3, ang: &V3) -> (V3, V3) {
    let f = rot * lin;
    let n = rot * ang + pos.cross(&f);
    (f, n)
}

/// Motion cross product `a ×m b` (both `(lin, ang)`).
#[inline(always)]
pub(crate) fn motion_cross(a_lin: &V3, a_ang: &V3, b_lin: &V3, b_ang: &V3) -> (V3, V3) {
    (a_ang.cross(b_lin) + a_lin.cross(b_ang), a_ang.cross(b_ang))
}

/// Force cross product `v ×* f`.
#[inline(always)]
pub(crate) fn force_cross(v_lin: &V3, v_ang: &V3, f_lin: &V3, f_ang: &V3) -> (V3, V3) {
    (v_ang.cross(f_lin), v_ang.cross(f_ang) + v_lin.cross(f_lin))
}

/// `rot * s * rot^T` for a symmetric `s` (only the upper triangle is computed).
#[inline(always)]
pub(crate) fn rotate_symmetric(rot: &M3, s: &M3) -> M3 {
    let t = rot * s;
    let e = |i: usize, j: usize| {
        t[(i, 0)] * rot[(j, 0)] + t[(i, 1)] * rot[(j, 1)] + t[(i, 2)] * rot[(j, 2)]
    };
    let (a, b, c, d, f, g) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
    M3::new(a, b, c, b, d, f, c, f, g)
}

/// Rigid-body spatial inertia about a frame origin: mass `m` (kg), first moment
/// `h = m c` (kg·m) and rotational inertia about the origin `io` (kg·m², symmetric).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Inertia {
    pub mass: f64,
    pub h: V3,
    pub io: M3,
}

impl Inertia {
    pub(crate) fn zero() -> Self {
        Inertia {
            mass: 0.0,
            h: V3::zeros(),
            io: M3::zeros(),
        }
    }

    /// From mass, centre of mass `com` and inertia about the centre of mass `ic`.
    pub(crate) fn from_com(mass: f64, com: &V3, ic: &M3) -> Self {
        let sc = skew(com);
        Inertia {
            mass,
            h: com * mass,
            io: ic - sc * sc * mass,
        }
    }

    /// Centre of mass (zero for a massless body).
    pub(crate) fn com(&self) -> V3 {
        if self.mass > 0.0 {
            self.h / self.mass
        } else {
            V3::zeros()
        }
    }

    /// Adds another inertia expressed in the same frame.
    #[inline(always)]
    pub(crate) fn add(&mut self, other: &Inertia) {
        self.mass += other.mass;
        self.h += other.h;
        self.io += other.io;
    }

    /// Momentum `I v` of the motion `(lin, ang)`.
    #[inline(always)]
    pub(crate) fn mul_motion(&self, lin: &V3, ang: &V3) -> (V3, V3) {
        (
            lin * self.mass + ang.cross(&self.h),
            self.io * ang + self.h.cross(lin),
        )
    }

    /// This inertia (expressed in frame `i`) expressed in frame `p`, where `(rot, pos)` is
    /// the placement of `i` in `p`.
    #[inline(always)]
    pub(crate) fn expressed_in_parent(&self, rot: &M3, pos: &V3) -> Inertia {
        let h = rot * self.h;
        // Parallel axis: io_p = R io R^T - [r]x[h]x - [h]x[r]x - m [r]x^2, with
        // [a]x[b]x = b a^T - (a.b) 1, i.e. R io R^T + k 1 - (u r^T + r u^T) for
        // u = h + m r / 2 and k = 2 r.h + m |r|^2.
        let u = h + pos * (0.5 * self.mass);
        let k = 2.0 * pos.dot(&h) + self.mass * pos.norm_squared();
        let mut io = rotate_symmetric(rot, &self.io);
        for c in 0..3 {
            for r in 0..3 {
                io[(r, c)] -= u[r] * pos[c] + pos[r] * u[c];
            }
            io[(c, c)] += k;
        }
        Inertia {
            mass: self.mass,
            h: h + pos * self.mass,
            io,
        }
    }
}

/// Articulated-body inertia as 3x3 blocks: `f = a v + b w`, `n = b^T v + c w` for a motion
/// `(v, w)`; `a` and `c` symmetric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ArticulatedInertia {
    pub a: M3,
    pub b: M3,
    pub c: M3,
}

impl ArticulatedInertia {
    pub(crate) fn zero() -> Self {
        ArticulatedInertia {
            a: M3::zeros(),
            b: M3::zeros(),
            c: M3::zeros(),
        }
    }

    /// The articulated inertia of a single rigid body.
    #[inline(always)]
    pub(crate) fn from_rigid(i: &Inertia) -> Self {
        ArticulatedInertia {
            a: M3::from_diagonal_element(i.mass),
            b: -skew(&i.h),
            c: i.io,
        }
    }

    /// `I (lin, ang)`.
    #[inline(always)]
    pub(crate) fn mul_motion(&self, lin: &V3, ang: &V3) -> (V3, V3) {
        (
            self.a * lin + self.b * ang,
            self.b.tr_mul(lin) + self.c * ang,
        )
    }

    /// Adds `X I X^-1`: this inertia expressed in frame `i` moved to frame `p`, where
    /// `(rot, pos)` is the placement of `i` in `p`.
    #[inline(always)]
    pub(crate) fn add_to_parent(&self, rot: &M3, pos: &V3, out: &mut ArticulatedInertia) {
        let a = rotate_symmetric(rot, &self.a);
        let b = rot * self.b * rot.transpose();
        let c = rotate_symmetric(rot, &self.c);
        let sr = skew(pos);
        let b_p = b - a * sr;
        // c_p = c + [r]x b - b^T [r]x - [r]x a [r]x = c + [r]x b_p + ([r]x b)^T
        let rb = sr * b;
        let c_p = c + sr * b_p + rb.transpose();
        out.a += a;
        out.b += b_p;
        out.c += c_p;
    }
}
