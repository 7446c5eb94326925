//! The implicit, delay-compensated control law ([`crate::law::LawKind::Implicit`]): one
//! backward-Euler step of the extended system (robot + virtual joints) under the
//! mechanism's forces, evaluated at the one-step prediction of the state. See
//! [`crate::law`] for the equations; everything here is allocation-free.

use trocar_dynamics as dynamics;

use crate::controller::Controller;
use crate::error::TickError;
use crate::extension::solve_padded;
use crate::kinematics::Reference;
use crate::linalg::{DenseMatrix, MAX_DENSE, ldlt_in_place, ldlt_solve};
use crate::mechanism::{MAX_EXT, MAX_JOINTS, MAX_SPRINGS, Mechanism};

use nalgebra::Vector3;

/// State of the prediction's disturbance estimate ([`crate::law::Law::disturbance_observer_s`]):
/// the generalised force the model missed (joint torques, N·m), and the last prediction of
/// the velocity it is judged by. Reset by `Controller::activate`; fixed-size, no allocation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct DisturbanceObserver {
    /// Estimate `d̂` (dim `nq`, N·m).
    pub(crate) estimate: [f64; MAX_JOINTS],
    /// Velocity predicted at the previous tick for this tick's measurement (rad/s).
    predicted_qd: [f64; MAX_JOINTS],
    /// Period the previous prediction was made over, s; 0 before the first prediction.
    predicted_dt: f64,
}

impl DisturbanceObserver {
    /// Forget everything (activation).
    pub(crate) fn reset(&mut self) {
        *self = DisturbanceObserver::default();
    }
}

/// Preallocated buffers of the implicit step (fixed capacity, row-major), owned by the
/// controller (boxed: about 9 KB) so that a tick neither allocates nor zero-fills them.
/// Only the leading `n_q`, `n_e` and `n_c` rows and columns are meaningful, and only within
/// one step.
#[derive(Debug, Clone)]
pub(crate) struct ImplicitWorkspace {
    /// `s M(q)` (`n_q x n_q`, N·m·s²/rad), full.
    m: DenseMatrix,
    /// `L D L^T` factors of `s M(q)` (lower triangle) and `1 / D`.
    l: DenseMatrix,
    inv_dm: [f64; MAX_DENSE],
    /// `A = M_e + T J^T W J` (`n_e x n_e`, lower triangle), then its `L D L^T` factors,
    /// and `1 / D`.
    a: DenseMatrix,
    inv_da: [f64; MAX_DENSE],
    /// `J` (`n_c x n_e`), row `i` = the gradient of coordinate `i`.
    jr: [[f64; MAX_DENSE]; MAX_SPRINGS],
}

impl Default for ImplicitWorkspace {
    fn default() -> Self {
        ImplicitWorkspace {
            m: [[0.0; MAX_DENSE]; MAX_DENSE],
            l: [[0.0; MAX_DENSE]; MAX_DENSE],
            inv_dm: [0.0; MAX_DENSE],
            a: [[0.0; MAX_DENSE]; MAX_DENSE],
            inv_da: [0.0; MAX_DENSE],
            jr: [[0.0; MAX_DENSE]; MAX_SPRINGS],
        }
    }
}

impl Controller {
    /// The prediction's disturbance estimate `d̂` (dim `nq`, N·m): the generalised force,
    /// low-pass filtered, that the law's model missed over the last periods (a steady
    /// contact force appears here as `J^T F`). Zero with the observer off
    /// ([`crate::law::Law::disturbance_observer_s`] = 0) and after `activate`.
    pub fn disturbance_estimate(&self) -> &[f64] {
        &self.observer.estimate[..self.mech.nq]
    }

    /// One implicit step at the measured robot state `(q, qd)` (dim `nq`) with the reference
    /// `r` taken at the end of the step, period `dt` (s). With `predict` the state is first
    /// predicted over one period under the torque in flight (one sample of delay); without,
    /// the torque is for the period starting at `(q, qd)`. Fills the output (torque with
    /// gravity feed-forward, the coordinates and forces at the state the law was evaluated
    /// at, energies) and advances the virtual joints by `dt`. On error nothing is updated
    /// but the output.
    ///
    /// Cost: four rigid-body passes (CRBA at `q`, inverse dynamics at this interval's
    /// midpoint, gravity at the next one's, kinematics at the prediction) and two small
    /// `L D L^T` factorisations (`s M`, `n_q`; `A`, `n_e`) in the preallocated
    /// [`ImplicitWorkspace`]; `J` is copied once into row-major rows so that the
    /// `J^T W J`, `J^T b` and `J y` loops run over contiguous memory.
    pub(crate) fn implicit_step(
        &mut self,
        q: &[f64],
        qd: &[f64],
        r: &Reference,
        t: f64,
        dt: f64,
        predict: bool,
    ) -> Result<(), TickError> {
        let mech: &Mechanism = &self.mech;
        let robot = &**mech.robot();
        let nq = mech.nq;
        let n = mech.n_ext;
        let ne = nq + n;
        let nc = mech.rows.len();
        let law = self.law;
        let ImplicitWorkspace {
            m,
            l,
            inv_dm,
            a,
            inv_da,
            jr,
        } = &mut *self.ws;

        // Extended inertia model M_e = blkdiag(s M(q), M_c(q_c)): `m` holds `s M` (full
        // `nq x nq`), `m_c` the virtual joints' block.
        {
            let mq = dynamics::crba(robot, &mut self.eval.data, q);
            for (i, row) in m.iter_mut().enumerate().take(nq) {
                for (j, x) in row.iter_mut().enumerate().take(nq) {
                    *x = law.inertia_scale * mq[(i, j)];
                }
            }
        }
        let (qc, qdc) = (self.ext_q, self.ext_qd);
        let (m_c, cqd_c) = self.eval.extension_dynamics(&qc[..n], &qdc[..n]);
        // Gravity over a hold interval is taken at its midpoint `q + T/2 qd` (the torque
        // answering state k acts over a whole period, while the robot moves).
        let mut g = [0.0; MAX_JOINTS];
        let mut q_mid = [0.0; MAX_JOINTS];

        // Prediction of the robot over the period of the torque in flight.
        let mut qh = [0.0; MAX_JOINTS];
        let mut qdh = [0.0; MAX_JOINTS];
        qh[..nq].copy_from_slice(q);
        qdh[..nq].copy_from_slice(qd);
        // The disturbance estimate: `d̂ += β M (qd - qd̂_prev) / T_prev`, `β = T / (τ_o + T)`,
        // clamped per joint; committed with the virtual joints at the end.
        let mut dist = [0.0; MAX_JOINTS];
        let observe = predict && law.disturbance_observer_s > 0.0;
        if observe {
            dist = self.observer.estimate;
            let dt_prev = self.observer.predicted_dt;
            if dt_prev > 0.0 {
                let beta = dt / (law.disturbance_observer_s + dt);
                let limits = robot.effort_limits();
                let mut e = [0.0; MAX_JOINTS];
                for j in 0..nq {
                    e[j] = qd[j] - self.observer.predicted_qd[j];
                }
                for (i, d) in dist.iter_mut().enumerate().take(nq) {
                    let f = dot(&m[i][..nq], &e[..nq]);
                    let bound = law.disturbance_limit * limits[i];
                    *d = (*d + beta * f / dt_prev).clamp(-bound, bound);
                }
            }
        }
        // `M^-1 d̂` (robot joints, zero on the virtual ones): the step's velocity gains `T M^-1 d̂`.
        let mut acc_dist = [0.0; MAX_DENSE];
        if predict {
            // The feed-forward in flight cancels the plant's gravity over the interval: the
            // prediction removes `g` (and `C qd`) at the interval's midpoint, both from one
            // inverse-dynamics pass when both are wanted.
            let mut acc = [0.0; MAX_DENSE];
            acc[..nq].copy_from_slice(&self.tau_flight[..nq]);
            for j in 0..nq {
                q_mid[j] = q[j] + 0.5 * dt * qd[j];
            }
            let data = &mut self.eval.data;
            let removed = match (mech.gravity_compensation, law.predict_coriolis) {
                (true, true) => {
                    let zero = [0.0; MAX_JOINTS];
                    Some(dynamics::rnea(robot, data, &q_mid[..nq], qd, &zero[..nq]))
                }
                (true, false) => Some(dynamics::gravity_torques(robot, data, &q_mid[..nq])),
                (false, true) => Some(dynamics::coriolis_vector(robot, data, &q_mid[..nq], qd)),
                (false, false) => None,
            };
            if let Some(v) = removed {
                for j in 0..nq {
                    acc[j] -= v[j];
                }
            }
            if law.predict_friction {
                let (damping, friction) = (robot.damping(), robot.friction());
                let vf = law.friction_velocity;
                for j in 0..nq {
                    acc[j] -= damping[j] * qd[j] + coulomb(friction[j], qd[j], vf);
                }
            }
            // Whole fixed-size rows: inline moves, no `memcpy` calls for short slices.
            l[..nq].copy_from_slice(&m[..nq]);
            if !ldlt_in_place(l, nq, inv_dm) {
                return Err(TickError::NonFiniteOutput);
            }
            ldlt_solve(l, inv_dm, nq, &mut acc);
            if observe {
                acc_dist[..nq].copy_from_slice(&dist[..nq]);
                ldlt_solve(l, inv_dm, nq, &mut acc_dist);
                for j in 0..nq {
                    acc[j] += acc_dist[j];
                }
            }
            for j in 0..nq {
                qh[j] = q[j] + dt * qd[j] + 0.5 * dt * dt * acc[j];
                qdh[j] = qd[j] + dt * acc[j];
            }
        }
        if mech.gravity_compensation {
            for j in 0..nq {
                q_mid[j] = qh[j] + 0.5 * dt * qdh[j];
            }
            let gv = dynamics::gravity_torques(robot, &mut self.eval.data, &q_mid[..nq]);
            g[..nq].copy_from_slice(&gv.as_slice()[..nq]);
        }

        // Coordinates at the predicted state, reference at the end of the step.
        self.eval
            .evaluate(&qh[..nq], &qdh[..nq], &qc[..n], &qdc[..n], r);
        let z = self.eval.z();
        let zd = self.eval.zdot();
        // `J` row by row (the evaluator's is column-major; a mechanism has at least one row).
        if nc > 0 {
            let js = self.eval.jacobian().as_slice();
            for (col, column) in js.chunks_exact(nc).take(ne).enumerate() {
                for (row, &x) in jr.iter_mut().zip(column) {
                    row[col] = x;
                }
            }
        }
        let mut qde = [0.0; MAX_DENSE];
        qde[..nq].copy_from_slice(&qdh[..nq]);
        qde[nq..ne].copy_from_slice(&qdc[..n]);

        // A = M_e (lower triangle), block diagonal.
        a[..nq].copy_from_slice(&m[..nq]);
        for e in 0..n {
            let mut row = [0.0; MAX_DENSE];
            for f in 0..=e {
                row[nq + f] = m_c[(e, f)];
            }
            a[nq + e] = row;
        }

        // b = f_s(ẑ) + f_d(ẑdot) + T K' J qd̂_e, W = C' + T K'; A = M_e + T J^T W J; rhs = J^T b.
        let out = &mut self.out;
        let mut rhs = [0.0; MAX_DENSE];
        let mut b_row = [0.0; MAX_SPRINGS];
        let mut w_row = [0.0; MAX_SPRINGS];
        let (mut e_s, mut p_d) = (0.0, 0.0);
        for (i, row) in mech.rows.iter().enumerate() {
            let s = row.spring.evaluate(self.k[i], z[i]);
            let d = row.damper.evaluate(self.c[i], zd[i]);
            let ji = &jr[i][..ne];
            let jv = dot(ji, &qde[..ne]);
            let jd = dot(ji, &acc_dist[..ne]);
            let w = d.slope + dt * s.stiffness;
            // The disturbance acts over the step too: `qd_e+` gains `T M^-1 d̂`.
            let b = s.force + d.force + dt * s.stiffness * jv + dt * w * jd;
            b_row[i] = b;
            w_row[i] = w;
            out.z[i] = z[i];
            out.zdot[i] = zd[i];
            out.spring_force[i] = s.force;
            e_s += s.energy;
            p_d += d.power;
            for (x, &je) in rhs[..ne].iter_mut().zip(ji) {
                *x += je * b;
            }
            if w == 0.0 {
                continue;
            }
            let dtw = dt * w;
            for (e, &je) in ji.iter().enumerate() {
                if je == 0.0 {
                    continue;
                }
                let tw = dtw * je;
                for (x, &jf) in a[e][..=e].iter_mut().zip(&ji[..=e]) {
                    *x += tw * jf;
                }
            }
        }
        if !ldlt_in_place(a, ne, inv_da) {
            return Err(TickError::SingularExtension);
        }
        let mut y = rhs;
        ldlt_solve(a, inv_da, ne, &mut y);

        // τ_e = -M_e y (block diagonal); the per-coordinate forces F = b - T W J y.
        let mut tau_e = [0.0; MAX_DENSE];
        for i in 0..nq {
            tau_e[i] = -dot(&m[i][..nq], &y[..nq]);
        }
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..n {
                s -= m_c[(i, j)] * y[nq + j];
            }
            tau_e[nq + i] = s;
        }
        for i in 0..nc {
            let jy = dot(&jr[i][..ne], &y[..ne]);
            let f = b_row[i] - dt * w_row[i] * jy;
            out.damper_force[i] = f - out.spring_force[i];
        }
        // Friction compensation: a fraction of the model's friction at the velocity the hold
        // interval starts with (the prediction's).
        let mut comp = [0.0; MAX_JOINTS];
        if law.friction_compensation > 0.0 {
            let (damping, friction) = (robot.damping(), robot.friction());
            let (a, vf) = (law.friction_compensation, law.friction_velocity);
            for j in 0..nq {
                comp[j] = a * (damping[j] * qdh[j] + coulomb(friction[j], qdh[j], vf));
            }
        }
        let mut p_robot = 0.0;
        for j in 0..nq {
            out.tau[j] = tau_e[j] + g[j] + comp[j];
            out.tau_gravity[j] = g[j];
            p_robot += tau_e[j] * qd[j];
        }

        // Virtual joints: the same step, M_c qdd_c = u_c - C_c qd_c.
        let mut qc_next = qc;
        let mut qdc_next = qdc;
        let mut e_k = 0.0;
        let mut p_ext = 0.0;
        out.ext_q = qc;
        out.ext_qd = qdc;
        out.ext_qdd = [0.0; MAX_EXT];
        if n > 0 {
            let mut u = Vector3::zeros();
            for e in 0..n {
                u[e] = tau_e[nq + e];
            }
            let v = Vector3::new(qdc[0], qdc[1], qdc[2]);
            e_k = 0.5 * v.dot(&(m_c * v));
            p_ext = u.dot(&v);
            let Some(acc) = solve_padded(&m_c, &(u - cqd_c), n) else {
                return Err(TickError::SingularExtension);
            };
            for e in 0..n {
                out.ext_qdd[e] = acc[e];
                qdc_next[e] = qdc[e] + dt * acc[e];
                qc_next[e] = qc[e] + dt * qdc_next[e];
            }
        }
        out.t = t;
        out.spring_energy = e_s;
        out.extension_kinetic_energy = e_k;
        out.stored_energy = e_s + e_k;
        out.dissipated_power = p_d;
        out.power_to_robot = p_robot;
        out.power_to_extension = p_ext;
        let finite = out.tau[..nq].iter().all(|x| x.is_finite())
            && e_s.is_finite()
            && qc_next.iter().chain(qdc_next.iter()).all(|x| x.is_finite());
        if !finite {
            return Err(TickError::NonFiniteOutput);
        }
        self.ext_q = qc_next;
        self.ext_qd = qdc_next;
        if observe {
            self.observer.estimate = dist;
            self.observer.predicted_qd = qdh;
            self.observer.predicted_dt = dt;
        }
        Ok(())
    }
}

/// `Σ x_i y_i` in index order (the same rounding as the textbook loop).
#[inline(always)]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut s = 0.0;
    for (a, b) in x.iter().zip(y) {
        s += a * b;
    }
    s
}

/// The model's smoothed Coulomb friction `f tanh(qd / v_f)` (N·m); no `tanh` for a joint
/// without Coulomb friction (`f = 0`, the common case).
#[inline(always)]
fn coulomb(f: f64, qd: f64, vf: f64) -> f64 {
    if f == 0.0 { 0.0 } else { f * (qd / vf).tanh() }
}

/// The implicit tick against a straightforward evaluation of the law's equations
/// ([`crate::law`]) in dynamic-size nalgebra matrices: the prediction with gravity and
/// `C qd` from separate dynamics calls and an LU solve, and the step in its push-through
/// form `τ_e = -J^T (I + T W Λ^-1)^-1 b`, `Λ^-1 = J M_e^-1 J^T` (an `n_c x n_c` system
/// instead of the tick's `n_e x n_e` `L D L^T`), the forces `F = (I + T W Λ^-1)^-1 b`.
/// Random states, references and periods tick after tick, on every preset, with and
/// without the disturbance estimate, friction in the model and its compensation, an
/// inertia-model error, and without delay; all within 1e-9 relative.
#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::needless_range_loop)]
mod reference_tests {
    use std::sync::Arc;

    use nalgebra::{DMatrix, DVector, Vector3};
    use trocar_dynamics::{self as dynamics, Data, Model};

    use crate::pose::task;
    use crate::{Controller, Evaluator, GainSet, Law, Mechanism, PoseSolver, Reference};

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// The reference law's own state between ticks.
    struct RefState {
        qc: DVector<f64>,
        qdc: DVector<f64>,
        tau_flight: DVector<f64>,
        estimate: DVector<f64>,
        predicted_qd: DVector<f64>,
        predicted_dt: f64,
    }

    /// What one reference tick produces.
    struct RefOut {
        tau: DVector<f64>,
        spring_force: DVector<f64>,
        damper_force: DVector<f64>,
    }

    fn smoothed_friction(robot: &Model, qd: &DVector<f64>, vf: f64) -> DVector<f64> {
        DVector::from_fn(qd.len(), |j, _| {
            robot.damping()[j] * qd[j] + robot.friction()[j] * (qd[j] / vf).tanh()
        })
    }

    /// One tick of the law written out from its equations.
    #[allow(clippy::too_many_arguments)]
    fn reference_tick(
        mech: &Mechanism,
        eval: &mut Evaluator,
        data: &mut Data,
        law: &Law,
        k: &[f64],
        c: &[f64],
        st: &mut RefState,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        r: &Reference,
        dt: f64,
    ) -> RefOut {
        let robot = &**mech.robot();
        let (nq, n) = (mech.nq, mech.n_ext);
        let ne = nq + n;
        let m = dynamics::crba(robot, data, q.as_slice()).clone() * law.inertia_scale;
        let (mc3, cqd3) = eval.extension_dynamics(st.qc.as_slice(), st.qdc.as_slice());
        let mut me = DMatrix::zeros(ne, ne);
        me.view_mut((0, 0), (nq, nq)).copy_from(&m);
        for i in 0..n {
            for j in 0..n {
                me[(nq + i, nq + j)] = mc3[(i, j)];
            }
        }
        let predict = law.delay_samples == 1;
        let observe = predict && law.disturbance_observer_s > 0.0;
        // Disturbance estimate.
        if observe && st.predicted_dt > 0.0 {
            let beta = dt / (law.disturbance_observer_s + dt);
            let step = &m * (qd - &st.predicted_qd) * (beta / st.predicted_dt);
            for j in 0..nq {
                let bound = law.disturbance_limit * robot.effort_limits()[j];
                st.estimate[j] = (st.estimate[j] + step[j]).clamp(-bound, bound);
            }
        }
        let minv_d = if observe {
            m.clone().lu().solve(&st.estimate).unwrap()
        } else {
            DVector::zeros(nq)
        };
        // Prediction over the torque in flight.
        let (qh, qdh) = if predict {
            let q_mid = q + qd * (0.5 * dt);
            let mut rhs = st.tau_flight.clone();
            if mech.gravity_compensation {
                rhs -= dynamics::gravity_torques(robot, data, q_mid.as_slice());
            }
            if law.predict_coriolis {
                rhs -= dynamics::coriolis_vector(robot, data, q_mid.as_slice(), qd.as_slice());
            }
            if law.predict_friction {
                rhs -= smoothed_friction(robot, qd, law.friction_velocity);
            }
            let acc = m.clone().lu().solve(&rhs).unwrap() + &minv_d;
            (q + qd * dt + &acc * (0.5 * dt * dt), qd + &acc * dt)
        } else {
            (q.clone(), qd.clone())
        };
        let g = if mech.gravity_compensation {
            let q_mid = &qh + &qdh * (0.5 * dt);
            dynamics::gravity_torques(robot, data, q_mid.as_slice()).clone()
        } else {
            DVector::zeros(nq)
        };
        // Coordinates at the prediction.
        eval.evaluate(
            qh.as_slice(),
            qdh.as_slice(),
            st.qc.as_slice(),
            st.qdc.as_slice(),
            r,
        );
        let jc = eval.jacobian().clone();
        let nc = jc.nrows();
        let mut v_e = DVector::zeros(ne);
        v_e.rows_mut(0, nq).copy_from(&qdh);
        v_e.rows_mut(nq, n).copy_from(&st.qdc);
        let mut a_d = DVector::zeros(ne);
        a_d.rows_mut(0, nq).copy_from(&minv_d);
        let (jv, jd) = (&jc * &v_e, &jc * &a_d);
        let mut b = DVector::zeros(nc);
        let mut w = DVector::zeros(nc);
        let mut f_s = DVector::zeros(nc);
        for (i, row) in mech.rows.iter().enumerate() {
            let s = row.spring.evaluate(k[i], eval.z()[i]);
            let d = row.damper.evaluate(c[i], eval.zdot()[i]);
            w[i] = d.slope + dt * s.stiffness;
            b[i] = s.force + d.force + dt * s.stiffness * jv[i] + dt * w[i] * jd[i];
            f_s[i] = s.force;
        }
        // Push-through form of the backward-Euler step.
        let me_inv_jt = me.clone().lu().solve(&jc.transpose()).unwrap();
        let lambda_inv = &jc * me_inv_jt;
        let s_mat = DMatrix::identity(nc, nc) + DMatrix::from_diagonal(&w) * lambda_inv * dt;
        let force = s_mat.lu().solve(&b).unwrap();
        let tau_e = -(jc.transpose() * &force);
        let mut tau = tau_e.rows(0, nq) + &g;
        if law.friction_compensation > 0.0 {
            tau +=
                smoothed_friction(robot, &qdh, law.friction_velocity) * law.friction_compensation;
        }
        // Virtual joints.
        if n > 0 {
            let mc = me.view((nq, nq), (n, n)).clone_owned();
            let u = tau_e.rows(nq, n) - cqd3.rows(0, n);
            let acc = mc.lu().solve(&u).unwrap();
            st.qdc += acc * dt;
            st.qc += &st.qdc * dt;
        }
        if observe {
            st.predicted_qd = qdh;
            st.predicted_dt = dt;
        }
        st.tau_flight = tau.clone();
        RefOut {
            tau,
            spring_force: f_s.clone(),
            damper_force: force - f_s,
        }
    }

    fn assert_close(what: &str, got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len(), "{what}");
        let scale = want.iter().fold(0.0_f64, |s, x| s.max(x.abs()));
        let err = got
            .iter()
            .zip(want)
            .fold(0.0_f64, |s, (a, b)| s.max((a - b).abs()));
        assert!(
            err <= 1e-9 * scale + 1e-12,
            "{what}: max error {err:e} against max |value| {scale:e}\n got {got:?}\nwant {want:?}"
        );
    }

    fn panda(friction: bool) -> Arc<Model> {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/panda_instrument.urdf"
        );
        let xml = std::fs::read_to_string(path).unwrap();
        let xml = if friction {
            xml.replace("friction=\"0.0\"", "friction=\"0.4\"")
        } else {
            xml
        };
        Arc::new(Model::from_urdf_str(&xml).unwrap())
    }

    #[test]
    fn optimised_tick_equals_the_laws_equations_on_random_states() {
        let base = Law::implicit(1).at_rate(1000.0);
        let laws = [
            ("default (estimate on)", base),
            (
                "no estimate",
                Law {
                    disturbance_observer_s: 0.0,
                    ..base
                },
            ),
            (
                "inertia x0.8, no Coriolis, friction compensated",
                Law {
                    inertia_scale: 0.8,
                    predict_coriolis: false,
                    friction_compensation: 0.5,
                    ..base
                },
            ),
            ("no delay", Law::implicit(0).at_rate(1000.0)),
        ];
        let mut rng = Lcg(0x5eed);
        let mut checked = 0;
        for friction in [false, true] {
            let robot = panda(friction);
            assert_eq!(robot.friction()[0], if friction { 0.4 } else { 0.0 });
            let pe = Arc::new(Mechanism::preset("prismatic_extension", robot.clone()).unwrap());
            let centre = PoseSolver::new(pe)
                .solve("centre", &task::centre_tip(), &task::PANDA_CENTRE_SEED)
                .unwrap();
            let q0 = DVector::from_column_slice(&centre.q_e.as_slice()[..7]);
            for name in crate::preset_names() {
                let mech = Arc::new(Mechanism::preset(name, robot.clone()).unwrap());
                let gains = GainSet::default_for(&mech).unwrap();
                for (label, law) in laws {
                    let what = format!("{name}, {label}, friction {friction}");
                    let mut ctl = Controller::with_law(mech.clone(), &gains, law).unwrap();
                    let r0 = Reference::fixed(task::centre_tip());
                    let qd0 = DVector::from_fn(7, |_, _| 0.2 * rng.next());
                    ctl.activate(q0.as_slice(), qd0.as_slice(), &r0).unwrap();
                    let mut eval = Evaluator::new(mech.clone());
                    for (i, &o) in ctl.eval.offsets().iter().enumerate() {
                        eval.set_offset(i, o);
                    }
                    let mut data = Data::new(&robot);
                    let (qc, qdc) = ctl.extension_state();
                    let mut st = RefState {
                        qc: DVector::from_column_slice(qc),
                        qdc: DVector::from_column_slice(qdc),
                        tau_flight: DVector::from_column_slice(ctl.torque_in_flight()),
                        estimate: DVector::zeros(7),
                        predicted_qd: DVector::zeros(7),
                        predicted_dt: 0.0,
                    };
                    for tick in 0..25 {
                        let q = DVector::from_fn(7, |j, _| q0[j] + 0.15 * rng.next());
                        let qd = DVector::from_fn(7, |_, _| 0.5 * rng.next());
                        let r = Reference {
                            position: task::centre_tip()
                                + Vector3::new(rng.next(), rng.next(), rng.next()) * 0.02,
                            velocity: Vector3::new(rng.next(), rng.next(), rng.next()) * 0.05,
                        };
                        let dt = 1e-3 * (1.0 + 0.3 * rng.next());
                        let what = format!("{what}, tick {tick}");
                        let out = *ctl.tick(q.as_slice(), qd.as_slice(), &r, 0.0, dt).unwrap();
                        let r_eff = ctl.effective_reference(&r);
                        let want = reference_tick(
                            &mech,
                            &mut eval,
                            &mut data,
                            &law,
                            ctl.stiffness(),
                            ctl.damping(),
                            &mut st,
                            &q,
                            &qd,
                            &r_eff,
                            dt,
                        );
                        let nc = mech.n_springs();
                        assert_close(&format!("{what}: tau"), out.tau(), want.tau.as_slice());
                        assert_close(
                            &format!("{what}: spring force"),
                            &out.spring_force[..nc],
                            want.spring_force.as_slice(),
                        );
                        assert_close(
                            &format!("{what}: damper force"),
                            &out.damper_force[..nc],
                            want.damper_force.as_slice(),
                        );
                        let (qc, qdc) = ctl.extension_state();
                        assert_close(&format!("{what}: q_c"), qc, st.qc.as_slice());
                        assert_close(&format!("{what}: qd_c"), qdc, st.qdc.as_slice());
                        assert_close(
                            &format!("{what}: estimate"),
                            ctl.disturbance_estimate(),
                            st.estimate.as_slice(),
                        );
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, 2 * crate::preset_names().count() * laws.len() * 25);
    }
}
