//! Dynamic extensions (paper §3): virtual joints `q_c` integrated inside the controller,
//! with block-diagonal extended inertia `M_e = blkdiag(M(q), M_c(q_c))`.
//!
//! * Slider (Prismatic Extension): `M_c = m_c` (an inerter across the joint), `C_c = 0`.
//! * Virtual Instrument: a chain fixed in the world at the RCM — `vi_rot1` (about world x),
//!   `vi_rot2` (about the rotated y), `vi_insert` (prismatic along the virtual shaft) — whose
//!   last link has mass `m_i` and inertia `I_i` about its centre; `M_c(q_c)` and `C_c` come
//!   from `trocar-dynamics` on a URDF generated here. At `q_c = 0` the virtual shaft points
//!   straight down (world -z); `q_c[2]` is the insertion depth of the virtual tip beyond the
//!   RCM (m, positive into the patient).
//!
//! The stiff gains of the paper on small virtual inertias (e.g. 810 N·s/m on 0.1 kg) need a
//! linearly-implicit step: with `J = dz_c/dq_c` (`n_c x n_ext`), `S = diag(dF_d/dzdot)` and
//! `K' = diag(dF_s/dz)`,
//!
//! `(M_c + dt J^T S J + dt^2 J^T K' J) qd_c+ = M_c qd_c + dt (u_c - C_c qd_c) + dt J^T S J qd_c`,
//! `q_c+ = q_c + dt qd_c+`,
//!
//! which is the backward-Euler step of the spring-damper forces linearised about the
//! current state (robot velocity held), unconditionally stable for linear springs/dampers.

use nalgebra::{Matrix3, Vector3};
use trocar_dynamics::{FrameId, Model};

use crate::components::VirtualBody;

/// Joint range given to the slider for pose solving (m).
pub const SLIDER_RANGE: f64 = 2.0;

/// Compiled virtual instrument chain.
#[derive(Debug)]
pub struct VirtualInstrumentModel {
    /// Chain model (gravity zero).
    pub model: std::sync::Arc<Model>,
    /// Frame of the virtual instrument link: origin at the virtual tip, z along the virtual shaft.
    pub link: FrameId,
    /// Virtual body.
    pub body: VirtualBody,
    /// Shaft length, m.
    pub length: f64,
}

/// URDF text of the virtual instrument chain at `rcm` (m) for a shaft of `length` (m).
pub fn virtual_instrument_urdf(rcm: &Vector3<f64>, length: f64, body: &VirtualBody) -> String {
    let [ix, iy, iz] = body.inertia;
    let r = |x: f64| format!("{x:.17e}");
    format!(
        r#"<?xml version="1.0"?>
<robot name="virtual_instrument">
  <link name="vi_root"/>
  <joint name="vi_rot1" type="revolute">
    <origin xyz="{cx} {cy} {cz}" rpy="3.14159265358979323846 0 0"/>
    <parent link="vi_root"/>
    <child link="vi_gimbal"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="1e12" velocity="1e12"/>
  </joint>
  <link name="vi_gimbal"/>
  <joint name="vi_rot2" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="vi_gimbal"/>
    <child link="vi_carrier"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="1e12" velocity="1e12"/>
  </joint>
  <link name="vi_carrier"/>
  <joint name="vi_insert" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="vi_carrier"/>
    <child link="vi_instrument"/>
    <axis xyz="0 0 1"/>
    <limit lower="{lo}" upper="{hi}" effort="1e12" velocity="1e12"/>
  </joint>
  <link name="vi_instrument">
    <inertial>
      <origin xyz="0 0 {com}" rpy="0 0 0"/>
      <mass value="{m}"/>
      <inertia ixx="{ix}" ixy="0" ixz="0" iyy="{iy}" iyz="0" izz="{iz}"/>
    </inertial>
  </link>
</robot>
"#,
        cx = r(rcm.x),
        cy = r(rcm.y),
        cz = r(rcm.z),
        lo = r(-2.0 * length - 1.0),
        hi = r(2.0 * length + 1.0),
        com = r(-0.5 * length),
        m = r(body.mass),
        ix = r(ix),
        iy = r(iy),
        iz = r(iz),
    )
}

/// Build the virtual instrument chain model (gravity set to zero: virtual links have no weight).
pub(crate) fn build_virtual_instrument(
    rcm: &Vector3<f64>,
    length: f64,
    body: &VirtualBody,
) -> Result<VirtualInstrumentModel, String> {
    let xml = virtual_instrument_urdf(rcm, length, body);
    let mut model =
        Model::from_urdf_str(&xml).map_err(|e| format!("virtual instrument model: {e}"))?;
    model.set_gravity(Vector3::zeros());
    if model.nq() != 3 {
        return Err(format!(
            "virtual instrument model has {} joints, expected 3",
            model.nq()
        ));
    }
    let link = model
        .frame_id("vi_instrument")
        .ok_or_else(|| "virtual instrument model lacks frame 'vi_instrument'".to_string())?;
    Ok(VirtualInstrumentModel {
        model: std::sync::Arc::new(model),
        link,
        body: *body,
        length,
    })
}

/// Virtual instrument joint angles (rad) and insertion (m) that put the virtual shaft along
/// world direction `u` (unit) with the virtual tip at `rcm + depth * u`. Inverse of the
/// chain's `R = Rx(pi) Rx(a) Ry(b)`, whose z axis is `(sin b, cos b sin a, -cos b cos a)`.
pub(crate) fn virtual_instrument_angles(u: &Vector3<f64>, depth: f64) -> [f64; 3] {
    let a = u.y.atan2(-u.z);
    let b = u.x.clamp(-1.0, 1.0).asin();
    [a, b, depth]
}

/// `A += w * J^T diag(d) J` restricted to extension columns (`J` given column by column
/// through `col(i, e)`, `n_ext <= 3`); allocation-free.
#[inline]
pub(crate) fn add_weighted_gram(
    a: &mut Matrix3<f64>,
    n_rows: usize,
    n_ext: usize,
    w: f64,
    d: &[f64],
    col: impl Fn(usize, usize) -> f64,
) {
    for (i, &di) in d.iter().enumerate().take(n_rows) {
        if di == 0.0 {
            continue;
        }
        for e in 0..n_ext {
            let je = col(i, e);
            if je == 0.0 {
                continue;
            }
            for f in 0..n_ext {
                a[(e, f)] += w * di * je * col(i, f);
            }
        }
    }
}

/// Solve the SPD system `A x = b` for the first `n` unknowns (`n <= 3`), padding the unused
/// block with identity; `None` if not positive definite or not finite.
#[inline]
pub(crate) fn solve_padded(a: &Matrix3<f64>, b: &Vector3<f64>, n: usize) -> Option<Vector3<f64>> {
    if n == 1 {
        // One virtual joint (the slider): a division.
        let (m, r) = (a[(0, 0)], b[0]);
        let x = r / m;
        return (m > 0.0 && m.is_finite() && x.is_finite()).then(|| Vector3::new(x, 0.0, 0.0));
    }
    let mut m = *a;
    let mut r = *b;
    for i in n..3 {
        for j in 0..3 {
            m[(i, j)] = 0.0;
            m[(j, i)] = 0.0;
        }
        m[(i, i)] = 1.0;
        r[i] = 0.0;
    }
    if !m.iter().all(|x| x.is_finite()) || !r.iter().all(|x| x.is_finite()) {
        return None;
    }
    let chol = m.cholesky()?;
    let x = chol.solve(&r);
    if x.iter().all(|v| v.is_finite()) {
        Some(x)
    } else {
        None
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The implicit step on a 1-DOF mass-spring-damper (exact Jacobian 1) must equal the
    /// closed-form backward-Euler update, and be stable where explicit Euler is not.
    #[test]
    fn implicit_step_is_backward_euler_on_linear_system() {
        let (m, k, c, dt) = (0.1, 3470.0, 810.0, 1e-3);
        let (mut q, mut v) = (0.05, 0.0);
        let (mut qe, mut ve) = (0.05_f64, 0.0_f64);
        for _ in 0..4000 {
            let f = k * q + c * v;
            let mut a = Matrix3::zeros();
            a[(0, 0)] = m;
            add_weighted_gram(&mut a, 1, 1, dt, &[c], |_, _| 1.0);
            add_weighted_gram(&mut a, 1, 1, dt * dt, &[k], |_, _| 1.0);
            let rhs = Vector3::new(m * v + dt * (-f) + dt * c * v, 0.0, 0.0);
            let vn = solve_padded(&a, &rhs, 1).unwrap()[0];
            // closed-form backward Euler: m (v+ - v) = -dt (k (q + dt v+) + c v+)
            let vbe = (m * v - dt * k * q) / (m + dt * c + dt * dt * k);
            assert!((vn - vbe).abs() < 1e-9 * (1.0 + vbe.abs()));
            v = vn;
            q += dt * v;
            // explicit Euler on the same system
            let acc = -(k * qe + c * ve) / m;
            qe += dt * ve;
            ve += dt * acc;
        }
        assert!(q.abs() < 1e-6 && v.abs() < 1e-4, "implicit: q={q} v={v}");
        assert!(
            qe.is_nan() || qe.abs() >= 1e3,
            "explicit Euler should diverge (c dt / m = 8.1): q={qe}"
        );
    }

    #[test]
    fn padded_solve_ignores_unused_block() {
        let mut a = Matrix3::from_element(f64::NAN);
        a[(0, 0)] = 2.0;
        let b = Vector3::new(4.0, f64::NAN, 1.0);
        let x = solve_padded(&a, &b, 1).unwrap();
        assert!((x - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-15, "{x:?}");
        let mut s = Matrix3::identity();
        s[(1, 1)] = -1.0;
        assert!(solve_padded(&s, &Vector3::new(1.0, 1.0, 1.0), 2).is_none());
        // One joint: a positive, finite mass only, and a finite answer.
        for (m, r) in [
            (-1.0, 1.0),
            (0.0, 1.0),
            (f64::NAN, 1.0),
            (2.0, f64::NAN),
            (1e-300, 1e300),
        ] {
            let mut a = Matrix3::identity();
            a[(0, 0)] = m;
            assert!(
                solve_padded(&a, &Vector3::new(r, 0.0, 0.0), 1).is_none(),
                "{m} {r}"
            );
        }
    }

    #[test]
    fn angles_reproduce_direction() {
        for u in [
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(-0.05, 0.0, -0.2).normalize(),
            Vector3::new(0.3, -0.4, -0.8).normalize(),
        ] {
            let [a, b, _] = virtual_instrument_angles(&u, 0.1);
            let z = Vector3::new(b.sin(), b.cos() * a.sin(), -b.cos() * a.cos());
            assert!((z - u).norm() < 1e-12, "{u:?}");
        }
    }
}
