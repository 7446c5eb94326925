//! The implemented sampled loop, exactly, at a linearised pose: the zero-order-hold plant,
//! its delay, the controller's predictor and its law (explicit or implicit, see
//! `trocar_mechanism::law`), the virtual joints integrated inside the controller, and an
//! optional low-pass on the measured joint velocity in the controller and an
//! optional torque low-pass in the robot's interface. Stability (spectral radius) and the
//! discrete L2 gain (frequency sweep on the unit circle) of that loop, at the nominal model
//! and over inertia-model errors and extra delays.
//!
//! Coordinates: extended joints `q_e = [q; q_c]` (`n_e = n_q + n_c`), so any number of
//! spring-dampers is handled (`J_c` is `m x n_e`, not necessarily square); directions no
//! spring sees (the kernel of `J_c`) are free masses with eigenvalue 1 and are reported as
//! free modes, not as instability.
//!
//! One period of the loop, state
//! `s_k = [dq, dqd, dq_c, dqd_c, τ_{k-1}, .., τ_{k-H}, τ_f, v_f, w]`:
//! 0. with the velocity low-pass ([`LoopSpec::velocity_filter_hz`] > 0) the controller
//!    first filters the measured velocity, `v_m = v_f + α (dqd - v_f)` (kept as `v_f`),
//!    `α = 1 - exp(-2π f_c T)`, and uses `v_m` wherever step 1 says `dqd`
//!    (`trocar_mechanism::velocity_filter`); the plant moves with the true `dqd`;
//! 1. the controller computes `τ_k` from the measured `(dq, dqd)`, its virtual joints and
//!    (implicit law with one sample of delay) the torque it sent last, `τ_{k-1}`, which it
//!    believes the plant applies now; it advances its virtual joints by one period. With
//!    the disturbance estimate ([`LoopSpec::observer_s`] > 0) it first updates
//!    `d̂ += β ρM (dqd - dqd̂_prev) / T`, `β = T / (τ_o + T)`, from the velocity it predicted
//!    at the previous period, predicts with `ρM^-1 (τ_{k-1} - D dqd + d̂)` and takes the
//!    implicit step with the extended velocity `dqd̂_e + T ρM^-1 d̂` (`trocar_mechanism::law`).
//!    The controller stores `d̂` and its last predicted velocity; the model keeps the one
//!    combination that matters, `w_k = d̂_k - β ρM dqd_k / T` (so `d̂_k = w_k + β ρM dqd_k / T`
//!    and `w_{k+1} = d̂_k - β ρM dqd̂_k / T`): the same loop without `n_q` states that are
//!    identically zero modes (they stall the Schur iteration);
//! 2. the plant holds `τ_{k-D}` (`D` = the plant's delay in samples; `τ_k` for `D = 0`),
//!    filtered by `τ_f ← τ_f + α (τ_{k-D} - τ_f)` when a low-pass is modelled, over
//!    `[t_k, t_{k+1})`: exact ZOH of `M q̈ = τ - D_j qd + J_d^T F_d` with the *true* inertia
//!    `M`, while the controller's model is `inertia_scale · M`.
//!
//! Disturbance `F_d` (forces at the exogenous points, N) is held over each period; the
//! performance output is `e_k = W1 J_d dq_k` (positions, as the continuous `gamma`).

use nalgebra::{Complex, DMatrix, DVector};
use trocar_mechanism::{Law, LawKind};

use crate::eigen::eigenvalues;
use crate::error::SynthesisError;
use crate::expm::zoh;
use crate::pose::LinearizedPose;
use crate::sampled::check_gains;

/// The loop a controller runs in: its law and timing, and what the plant adds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSpec {
    /// Control law.
    pub law: LawKind,
    /// Control period, s (> 0).
    pub period_s: f64,
    /// Samples of delay the (implicit) law compensates: 0 or 1.
    pub law_delay: usize,
    /// Samples of delay the plant really has (the daemon and a Franka: 1; a lost packet
    /// or an unmodelled extra sample: 2).
    pub plant_delay: usize,
    /// Controller's inertia model relative to the plant's (the law uses `scale · M`).
    pub inertia_scale: f64,
    /// First-order torque low-pass in the plant's interface, gain per period in `(0, 1]`
    /// (libfranka's default 100 Hz cut-off at 1 kHz: about 0.386), or none.
    pub lowpass: Option<f64>,
    /// Time constant of the law's disturbance estimate, s (`Law::disturbance_observer_s`;
    /// 0: none). Only the implicit law with one sample of delay runs it.
    pub observer_s: f64,
    /// Cut-off of the controller's low-pass on the measured joint velocity, Hz
    /// (`Law::velocity_filter_hz`; 0: none): `v_f ← v_f + α (qd - v_f)`, `α = 1 -
    /// exp(-2π f_c T)` at this loop's period, one state per robot joint.
    pub velocity_filter_hz: f64,
}

impl LoopSpec {
    /// The daemon's loop at `rate_hz` running `law` with its default settings against a
    /// nominal plant: one sample of delay, compensated by the implicit law (with its default
    /// disturbance estimate, `Law::of_kind`); exact inertia; no low-pass.
    pub fn daemon(law: LawKind, rate_hz: f64) -> LoopSpec {
        LoopSpec::of_law(&Law::of_kind(law), rate_hz)
    }

    /// The daemon's loop at `rate_hz` running `law` as configured (its delay compensation,
    /// inertia model and disturbance estimate) against a plant with one sample of delay,
    /// exact inertia and no low-pass.
    pub fn of_law(law: &Law, rate_hz: f64) -> LoopSpec {
        LoopSpec {
            law: law.kind,
            period_s: 1.0 / rate_hz,
            law_delay: law.delay_samples as usize,
            plant_delay: 1,
            inertia_scale: law.inertia_scale,
            lowpass: None,
            observer_s: law.observer_time_constant(),
            velocity_filter_hz: law.velocity_filter_hz,
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), SynthesisError> {
        let bad = |field: &'static str, value: String, reason: &'static str| {
            Err(SynthesisError::InvalidSpec {
                field,
                value,
                reason,
            })
        };
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return bad(
                "period_s",
                format!("{}", self.period_s),
                "must be finite and > 0",
            );
        }
        if self.law_delay > 1 {
            return bad("law_delay", format!("{}", self.law_delay), "must be 0 or 1");
        }
        if self.plant_delay > 8 {
            return bad(
                "plant_delay",
                format!("{}", self.plant_delay),
                "must be <= 8",
            );
        }
        if !(self.inertia_scale.is_finite() && self.inertia_scale > 0.0) {
            return bad(
                "inertia_scale",
                format!("{}", self.inertia_scale),
                "must be finite and > 0",
            );
        }
        if let Some(a) = self.lowpass
            && !(a.is_finite() && a > 0.0 && a <= 1.0)
        {
            return bad("lowpass", format!("{a}"), "must be in (0, 1]");
        }
        if !(self.observer_s.is_finite() && self.observer_s >= 0.0) {
            return bad(
                "observer_s",
                format!("{}", self.observer_s),
                "must be finite and >= 0",
            );
        }
        let f = self.velocity_filter_hz;
        if !(f.is_finite() && f >= 0.0) {
            return bad(
                "velocity_filter_hz",
                format!("{f}"),
                "must be finite and >= 0",
            );
        }
        Ok(())
    }

    fn predicts(&self) -> bool {
        self.law == LawKind::Implicit && self.law_delay == 1
    }

    /// Whether the loop runs the disturbance estimate.
    pub fn observes(&self) -> bool {
        self.predicts() && self.observer_s > 0.0
    }

    /// Whether the controller filters the measured velocity.
    pub fn filters_velocity(&self) -> bool {
        self.velocity_filter_hz > 0.0
    }

    /// One line, e.g. `"implicit law, 1000 Hz, plant delay 1 (law compensates 1), inertia x1"`.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{} law, {:.0} Hz, zero-order hold, plant delay {} sample{}",
            self.law.name(),
            1.0 / self.period_s,
            self.plant_delay,
            if self.plant_delay == 1 { "" } else { "s" }
        );
        if self.law == LawKind::Implicit {
            s.push_str(&format!(
                " (law compensates {}), inertia model x{}",
                self.law_delay, self.inertia_scale
            ));
        }
        if let Some(a) = self.lowpass {
            s.push_str(&format!(", torque low-pass {a:.3}/period"));
        }
        if self.observes() {
            s.push_str(&format!(
                ", disturbance estimate {:.0} ms",
                self.observer_s * 1e3
            ));
        }
        if self.filters_velocity() {
            s.push_str(&format!(
                ", velocity low-pass {:.0} Hz",
                self.velocity_filter_hz
            ));
        }
        s
    }
}

/// The sampled closed loop of one pose: `s_{k+1} = phi s_k + bw F_d`, `e_k = ce s_k`.
#[derive(Debug, Clone)]
pub struct LoopMatrices {
    /// Transition matrix.
    pub phi: DMatrix<f64>,
    /// Disturbance input (forces at the exogenous points, held over the period).
    pub bw: DMatrix<f64>,
    /// Performance output `W1 J_d dq`.
    pub ce: DMatrix<f64>,
    /// Eigenvalues at 1 that belong to directions no spring sees (`2 dim ker J_c`).
    pub free_modes: usize,
    /// Where the disturbance estimate's state `w` (dim `n_robot`, N·m) starts in the state;
    /// `None` without the estimate.
    pub observer_at: Option<usize>,
    /// The disturbance estimate the controller uses in the period of a state, `d̂ = E s`
    /// (`n_robot x n_s`); `None` without the estimate.
    pub estimate: Option<DMatrix<f64>>,
    /// Where the velocity filter's state `v_f` (dim `n_robot`, rad/s: the velocity the
    /// controller used at the previous period) starts in the state; `None` without the filter.
    pub velocity_filter_at: Option<usize>,
}

/// A linearised pose with what the loop model needs beyond [`LinearizedPose`].
#[derive(Debug, Clone, Copy)]
pub struct LoopPose<'a> {
    /// The pose (`m_e` is the plant's extended inertia; `j_c` may have any number of rows).
    pub pose: &'a LinearizedPose,
    /// Robot joints (the first `n_robot` extended coordinates); the rest are virtual.
    pub n_robot: usize,
    /// Viscous joint damping of the robot (dim `n_robot`, N·m·s/rad), in plant and
    /// predictor alike; empty for none.
    pub joint_damping: &'a [f64],
}

fn bad_pose(pose: &str, what: &'static str, detail: String) -> SynthesisError {
    SynthesisError::BadDimensions {
        pose: pose.into(),
        what,
        got_rows: 0,
        got_cols: 0,
        expected: detail,
    }
}

fn spd_inverse(m: &DMatrix<f64>, pose: &str) -> Result<DMatrix<f64>, SynthesisError> {
    let sym = (m + m.transpose()) * 0.5;
    sym.cholesky()
        .map(|c| c.inverse())
        .ok_or_else(|| SynthesisError::InertiaNotSpd {
            pose: pose.into(),
            detail: "Cholesky factorisation failed".into(),
        })
}

/// Builds the loop matrices of `lp` with gains `k`, `c` (dim `m`, the rows of `J_c`) under
/// `spec`, performance weight `w1` (scalar on every exogenous output).
pub fn loop_matrices(
    lp: &LoopPose,
    k: &[f64],
    c: &[f64],
    w1: f64,
    spec: &LoopSpec,
) -> Result<LoopMatrices, SynthesisError> {
    spec.validate()?;
    let p = lp.pose;
    let name = p.name.as_str();
    let ne = p.m_e.nrows();
    let nq = lp.n_robot;
    let m = p.j_c.nrows();
    if p.m_e.ncols() != ne || p.j_c.ncols() != ne || p.j_d.ncols() != ne || nq == 0 || nq > ne {
        return Err(bad_pose(
            name,
            "m_e/j_c/j_d",
            format!(
                "m_e n_e x n_e, j_c m x n_e, j_d p x n_e with 0 < n_robot = {nq} <= n_e = {ne}"
            ),
        ));
    }
    if !lp.joint_damping.is_empty() && lp.joint_damping.len() != nq {
        return Err(bad_pose(
            name,
            "joint_damping",
            format!("length {} or 0", nq),
        ));
    }
    check_gains(m, k, c)?;
    let nx = ne - nq;
    let t = spec.period_s;
    let dj = DMatrix::from_fn(nq, nq, |i, j| {
        if i == j && !lp.joint_damping.is_empty() {
            lp.joint_damping[i]
        } else {
            0.0
        }
    });
    let mp = p.m_e.view((0, 0), (nq, nq)).into_owned();
    let mc = p.m_e.view((nq, nq), (nx, nx)).into_owned();
    let mp_inv = spd_inverse(&mp, name)?;

    // Plant: x = [dq; dqd], M q̈ = τ - D qd.
    let mut ap = DMatrix::zeros(2 * nq, 2 * nq);
    let mut bp = DMatrix::zeros(2 * nq, nq);
    for i in 0..nq {
        ap[(i, nq + i)] = 1.0;
    }
    ap.view_mut((nq, nq), (nq, nq)).copy_from(&(-&mp_inv * &dj));
    bp.view_mut((nq, 0), (nq, nq)).copy_from(&mp_inv);
    let (phi_p, gamma_p) = zoh(&ap, &bp, t)?;

    let kk = DMatrix::from_diagonal(&DVector::from_column_slice(k));
    let cc = DMatrix::from_diagonal(&DVector::from_column_slice(c));
    let j = &p.j_c;

    // The law as linear maps: τ_e = -(gx x_e + gv v_e) at the state it is evaluated at.
    let mut me_model = p.m_e.clone();
    me_model
        .view_mut((0, 0), (nq, nq))
        .copy_from(&(&mp * spec.inertia_scale));
    let model_inv = &mp_inv / spec.inertia_scale;
    let (gx, gv, ext_step) = match spec.law {
        LawKind::Implicit => {
            let w = &cc + &kk * t;
            let a = &me_model + j.transpose() * &w * j * t;
            let a_inv = spd_inverse(&a, name)?;
            let base = &me_model * a_inv * j.transpose();
            (&base * &kk * j, &base * &w * j, None)
        }
        LawKind::Explicit => {
            let gx = j.transpose() * &kk * j;
            let gv = j.transpose() * &cc * j;
            // The virtual joints' own linearly-implicit step.
            let jcc = j.view((0, nq), (m, nx)).into_owned();
            let s = jcc.transpose() * &cc * &jcc;
            let a = &mc + &s * t + jcc.transpose() * &kk * &jcc * (t * t);
            let a_inv = if nx > 0 {
                spd_inverse(&a, name)?
            } else {
                DMatrix::zeros(0, 0)
            };
            (gx, gv, Some((a_inv, s)))
        }
    };
    let mc_inv = if nx > 0 {
        spd_inverse(&mc, name)?
    } else {
        DMatrix::zeros(0, 0)
    };

    let predicts = spec.predicts();
    let hist = spec.plant_delay.max(usize::from(predicts));
    let lp_dim = if spec.lowpass.is_some() { nq } else { 0 };
    let (iq, iv, iqc, ivc, ih) = (0, nq, 2 * nq, 2 * nq + nx, 2 * nq + 2 * nx);
    let il = ih + hist * nq;
    let observes = spec.observes();
    let filters = spec.filters_velocity();
    let iv_f = il + lp_dim;
    let vf_dim = if filters { nq } else { 0 };
    let alpha_v = trocar_mechanism::velocity_filter::filter_gain(spec.velocity_filter_hz, t);
    let id = iv_f + vf_dim;
    let ns = id + if observes { nq } else { 0 };
    let beta = t / (spec.observer_s + t);
    let m_beta = &mp * (spec.inertia_scale * beta / t);

    let jdr = p.j_d.view((0, 0), (p.j_d.nrows(), nq)).into_owned();
    let pd = p.j_d.nrows();

    // One period applied to a state (linear).
    let step = |s: &DVector<f64>, fd: &DVector<f64>| -> DVector<f64> {
        let q = s.rows(iq, nq).into_owned();
        let v = s.rows(iv, nq).into_owned();
        let qc = s.rows(iqc, nx).into_owned();
        let vc = s.rows(ivc, nx).into_owned();
        let mut out = DVector::zeros(ns);
        // The velocity the controller sees: `v_f + α (dqd - v_f)`, kept as the filter's state.
        let vm = if filters {
            let f = s.rows(iv_f, nq).into_owned();
            let vm = &f + (&v - &f) * alpha_v;
            out.rows_mut(iv_f, nq).copy_from(&vm);
            vm
        } else {
            v.clone()
        };
        // Disturbance estimate of this period, `d̂ = w + β ρM dqd / T`, and `ρM^-1 d̂`.
        let d = if observes {
            s.rows(id, nq).into_owned() + &m_beta * &vm
        } else {
            DVector::zeros(nq)
        };
        let ud = &model_inv * &d;
        let (qh, vh) = if predicts {
            let tau_prev = s.rows(ih, nq).into_owned();
            let acc = &model_inv * (tau_prev - &dj * &vm) + &ud;
            (&q + &vm * t + &acc * (0.5 * t * t), &vm + &acc * t)
        } else {
            (q.clone(), vm.clone())
        };
        if observes {
            out.rows_mut(id, nq).copy_from(&(&d - &m_beta * &vh));
        }
        let mut xe = DVector::zeros(ne);
        let mut ve = DVector::zeros(ne);
        xe.rows_mut(0, nq).copy_from(&qh);
        xe.rows_mut(nq, nx).copy_from(&qc);
        // The step's velocity includes what the disturbance adds over it (`T ρM^-1 d̂`).
        ve.rows_mut(0, nq).copy_from(&(&vh + &ud * t));
        ve.rows_mut(nq, nx).copy_from(&vc);
        let tau_e = -(&gx * &xe + &gv * &ve);
        let tau_k = tau_e.rows(0, nq).into_owned();
        let u_c = tau_e.rows(nq, nx).into_owned();
        let (qc_n, vc_n) = match &ext_step {
            None => {
                let vn = &vc + &mc_inv * &u_c * t;
                (&qc + &vn * t, vn)
            }
            Some((a_inv, sd)) => {
                let vn = a_inv * (&mc * &vc + &u_c * t + sd * &vc * t);
                (&qc + &vn * t, vn)
            }
        };
        let cmd = if spec.plant_delay == 0 {
            tau_k.clone()
        } else {
            s.rows(ih + (spec.plant_delay - 1) * nq, nq).into_owned()
        };
        let applied = match spec.lowpass {
            Some(alpha) => {
                let f = s.rows(il, nq).into_owned();
                let fnew = &f + (cmd - &f) * alpha;
                out.rows_mut(il, nq).copy_from(&fnew);
                fnew
            }
            None => cmd,
        };
        let mut x = DVector::zeros(2 * nq);
        x.rows_mut(0, nq).copy_from(&q);
        x.rows_mut(nq, nq).copy_from(&v);
        let xn = &phi_p * x + &gamma_p * (applied + jdr.transpose() * fd);
        out.rows_mut(0, 2 * nq).copy_from(&xn);
        out.rows_mut(iqc, nx).copy_from(&qc_n);
        out.rows_mut(ivc, nx).copy_from(&vc_n);
        if hist > 0 {
            out.rows_mut(ih, nq).copy_from(&tau_k);
            for h in 1..hist {
                let prev = s.rows(ih + (h - 1) * nq, nq).into_owned();
                out.rows_mut(ih + h * nq, nq).copy_from(&prev);
            }
        }
        out
    };

    let zero_fd = DVector::zeros(pd);
    let mut phi = DMatrix::zeros(ns, ns);
    for col in 0..ns {
        let mut e = DVector::zeros(ns);
        e[col] = 1.0;
        phi.set_column(col, &step(&e, &zero_fd));
    }
    let zero_s = DVector::zeros(ns);
    let mut bw = DMatrix::zeros(ns, pd);
    for col in 0..pd {
        let mut f = DVector::zeros(pd);
        f[col] = 1.0;
        bw.set_column(col, &step(&zero_s, &f));
    }
    let mut ce = DMatrix::zeros(pd, ns);
    ce.view_mut((0, iq), (pd, nq)).copy_from(&(jdr * w1));

    let rank = j
        .clone()
        .svd(false, false)
        .rank(1e-9 * j.amax().max(1e-300));
    Ok(LoopMatrices {
        phi,
        bw,
        ce,
        free_modes: 2 * (ne - rank.min(ne)),
        observer_at: observes.then_some(id),
        velocity_filter_at: filters.then_some(iv_f),
        estimate: observes.then(|| {
            let mut e = DMatrix::zeros(nq, ns);
            e.view_mut((0, id), (nq, nq))
                .copy_from(&DMatrix::identity(nq, nq));
            // `d̂ = w + β ρM v_m / T` with the velocity the controller sees,
            // `v_m = α dqd + (1 - α) v_f` (`v_m = dqd` without the filter).
            e.view_mut((0, iv), (nq, nq))
                .copy_from(&(&m_beta * alpha_v));
            if filters {
                e.view_mut((0, iv_f), (nq, nq))
                    .copy_from(&(&m_beta * (1.0 - alpha_v)));
            }
            e
        }),
    })
}

/// Eigenvalues of a loop's transition matrix: [`eigenvalues`] (balanced real Schur form),
/// and where that iteration stalls (clusters of equal eigenvalues, e.g. the disturbance
/// estimate's `1 - β` once per joint with an exact inertia model), LAPACK's `dgeev` (the
/// system OpenBLAS the crate links already), checked against the trace.
pub fn loop_eigenvalues(phi: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, SynthesisError> {
    let first = match eigenvalues(phi) {
        Ok(e) => return Ok(e),
        Err(e) => e,
    };
    let n = phi.nrows();
    let Ok(ni) = i32::try_from(n) else {
        return Err(first);
    };
    let mut a: Vec<f64> = phi.as_slice().to_vec(); // column-major, as LAPACK wants
    let (mut wr, mut wi) = (vec![0.0; n], vec![0.0; n]);
    let (mut vl, mut vr) = ([0.0; 1], [0.0; 1]);
    let lwork = 8 * n.max(1);
    let mut work = vec![0.0; lwork];
    let mut info = 0;
    // SAFETY: every slice has the length `dgeev` reads or writes for `n`, `lda = n`, no
    // eigenvectors (`ldvl = ldvr = 1`), `lwork >= 4 n`.
    unsafe {
        lapack::dgeev(
            b'N',
            b'N',
            ni,
            &mut a,
            ni.max(1),
            &mut wr,
            &mut wi,
            &mut vl,
            1,
            &mut vr,
            1,
            &mut work,
            lwork as i32,
            &mut info,
        );
    }
    let ev: Vec<Complex<f64>> = wr
        .iter()
        .zip(&wi)
        .map(|(&r, &i)| Complex::new(r, i))
        .collect();
    let sum: f64 = wr.iter().sum();
    let scale = phi.norm() * n as f64;
    let finite = ev.iter().all(|z| z.re.is_finite() && z.im.is_finite());
    if info == 0 && finite && (sum - phi.trace()).abs() <= 1e-8 * scale.max(f64::MIN_POSITIVE) {
        Ok(ev)
    } else {
        Err(first)
    }
}

/// Spectral radius of a loop, free modes excluded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopRadius {
    /// Largest eigenvalue modulus over the modes springs act on (stable iff `< 1`).
    pub radius: f64,
    /// Eigenvalues set aside as free modes (at 1 within `1e-6`).
    pub free_modes: usize,
}

/// Spectral radius of `lm.phi` with the `lm.free_modes` eigenvalues nearest 1 set aside
/// (only those within `1e-6` of 1: a free mode that moved is counted).
pub fn loop_radius(lm: &LoopMatrices) -> Result<LoopRadius, SynthesisError> {
    let mut eig = loop_eigenvalues(&lm.phi)?;
    let one = Complex::new(1.0, 0.0);
    eig.sort_by(|a, b| (a - one).norm().total_cmp(&(b - one).norm()));
    let mut skipped = 0;
    let mut radius = 0.0_f64;
    for (i, l) in eig.iter().enumerate() {
        if i < lm.free_modes && (l - one).norm() < 1e-6 {
            skipped += 1;
            continue;
        }
        radius = radius.max(l.norm());
    }
    Ok(LoopRadius {
        radius,
        free_modes: skipped,
    })
}

/// Largest singular value of `G(e^{jθ}) = ce (e^{jθ} I - phi)^-1 bw` at `theta = ω T` (rad).
pub fn loop_sigma_at(lm: &LoopMatrices, theta: f64) -> Result<f64, SynthesisError> {
    let n = lm.phi.nrows();
    let z = Complex::new(theta.cos(), theta.sin());
    let m = DMatrix::from_fn(n, n, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(lm.phi[(i, j)], 0.0)
    });
    let b = lm.bw.map(|v| Complex::new(v, 0.0));
    let x = m
        .lu()
        .solve(&b)
        .ok_or_else(|| SynthesisError::Numerical(format!("e^(j{theta}) I - phi is singular")))?;
    let g = lm.ce.map(|v| Complex::new(v, 0.0)) * x;
    let s = g.svd(false, false).singular_values.max();
    if s.is_finite() {
        Ok(s)
    } else {
        Err(SynthesisError::Numerical(format!(
            "non-finite frequency response at theta = {theta}"
        )))
    }
}

/// Discrete L2 gain (H-infinity norm on the unit circle) of a stable loop, by a log sweep of
/// `theta = ω T` from `theta_min` to `π` (200 points) refined by golden-section search
/// around the peak: `(gain, ω at the peak in rad/s)`. Infinite for an unstable loop.
pub fn loop_l2_gain(
    lm: &LoopMatrices,
    period_s: f64,
    theta_min: f64,
) -> Result<(f64, f64), SynthesisError> {
    if loop_radius(lm)?.radius >= 1.0 {
        return Ok((f64::INFINITY, f64::NAN));
    }
    let count = 200;
    let (l0, l1) = (theta_min.ln(), std::f64::consts::PI.ln());
    let grid: Vec<f64> = (0..count)
        .map(|i| (l0 + (l1 - l0) * i as f64 / (count - 1) as f64).exp())
        .collect();
    let mut best = (0.0, 0usize);
    for (i, &th) in grid.iter().enumerate() {
        let s = loop_sigma_at(lm, th)?;
        if s > best.0 {
            best = (s, i);
        }
    }
    let (mut a, mut b) = (
        grid[best.1.saturating_sub(1)],
        grid[(best.1 + 1).min(count - 1)],
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = b - g * (b - a);
    let mut x2 = a + g * (b - a);
    let (mut f1, mut f2) = (loop_sigma_at(lm, x1)?, loop_sigma_at(lm, x2)?);
    for _ in 0..40 {
        if f1 > f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = loop_sigma_at(lm, x1)?;
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = loop_sigma_at(lm, x2)?;
        }
    }
    let (peak, th) = if f1 > f2 { (f1, x1) } else { (f2, x2) };
    let (peak, th) = if peak > best.0 {
        (peak, th)
    } else {
        (best.0, grid[best.1])
    };
    Ok((peak, th / period_s))
}

/// Spectral radius of the implemented loop at every pose (free modes excluded): the
/// largest, and the pose it occurs at.
pub fn worst_loop_radius(
    poses: &[LoopPose],
    k: &[f64],
    c: &[f64],
    spec: &LoopSpec,
) -> Result<(f64, usize), SynthesisError> {
    let mut worst = (0.0_f64, 0usize);
    for (i, lp) in poses.iter().enumerate() {
        let r = loop_radius(&loop_matrices(lp, k, c, 1.0, spec)?)?.radius;
        if r > worst.0 || i == 0 {
            worst = (worst.0.max(r), if r >= worst.0 { i } else { worst.1 });
        }
    }
    Ok(worst)
}

/// Radius over a grid of inertia-model scales (rows) and extra plant delays (columns):
/// `radius[i][j]` for `inertia_scales[i]`, `spec.plant_delay + extra_delays[j]`, worst
/// over `poses`.
pub fn margin_map(
    poses: &[LoopPose],
    k: &[f64],
    c: &[f64],
    spec: &LoopSpec,
    inertia_scales: &[f64],
    extra_delays: &[usize],
) -> Result<Vec<Vec<f64>>, SynthesisError> {
    inertia_scales
        .iter()
        .map(|&s| {
            extra_delays
                .iter()
                .map(|&d| {
                    let sp = LoopSpec {
                        inertia_scale: s,
                        plant_delay: spec.plant_delay + d,
                        ..*spec
                    };
                    worst_loop_radius(poses, k, c, &sp).map(|w| w.0)
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// One mass `m`, one damper `c` (no spring): the design note's table.
    fn one_mass(m: f64) -> LinearizedPose {
        LinearizedPose {
            name: "mass".into(),
            m_e: DMatrix::from_element(1, 1, m),
            j_c: DMatrix::from_element(1, 1, 1.0),
            j_d: DMatrix::from_element(1, 1, 1.0),
        }
    }

    fn radius(law: LawKind, law_delay: usize, plant_delay: usize, rho: f64, a: f64) -> f64 {
        let (m, t) = (2.0, 1e-3);
        let pose = one_mass(m);
        let lp = LoopPose {
            pose: &pose,
            n_robot: 1,
            joint_damping: &[],
        };
        let spec = LoopSpec {
            law,
            period_s: t,
            law_delay,
            plant_delay,
            inertia_scale: rho,
            lowpass: None,
            observer_s: 0.0,
            velocity_filter_hz: 0.0,
        };
        let c = a * m / t;
        let lm = loop_matrices(&lp, &[0.0], &[c], 1.0, &spec).unwrap();
        // Without a spring the position is a pure integrator (one eigenvalue exactly 1);
        // the table is about the velocity loop: set that one eigenvalue aside.
        let mut eig = eigenvalues(&lm.phi).unwrap();
        let one = Complex::new(1.0, 0.0);
        eig.sort_by(|x, y| (x - one).norm().total_cmp(&(y - one).norm()));
        assert!(
            (eig[0] - one).norm() < 1e-9,
            "position integrator: {:?}",
            eig[0]
        );
        eig[1..].iter().map(|l| l.norm()).fold(0.0, f64::max)
    }

    /// Largest root modulus of `z^2 + p z + q`.
    fn roots(p: f64, q: f64) -> f64 {
        let d = p * p - 4.0 * q;
        if d >= 0.0 {
            let s = d.sqrt();
            ((-p + s) / 2.0).abs().max(((-p - s) / 2.0).abs())
        } else {
            q.sqrt()
        }
    }

    #[test]
    fn one_dof_table() {
        let a = 4.2;
        let r = a / (1.0 + a);
        // explicit, no delay: z = 1 - cT/m
        assert!((radius(LawKind::Explicit, 0, 0, 1.0, a) - (1.0 - a).abs()).abs() < 1e-9);
        // explicit, one delay: |z| = sqrt(cT/m)
        assert!((radius(LawKind::Explicit, 0, 1, 1.0, a) - a.sqrt()).abs() < 1e-9);
        // implicit gain, one delay, no prediction: z^2 - z + r = 0
        assert!((radius(LawKind::Implicit, 0, 1, 1.0, a) - roots(-1.0, r)).abs() < 1e-9);
        // implicit with exact prediction: z = 1 - r (and the zero root of the history)
        assert!((radius(LawKind::Implicit, 1, 1, 1.0, a) - (1.0 - r)).abs() < 1e-9);
        // controller mass rho m: z^2 - (1 - r') z + r' (rho - 1) = 0, r' from rho m
        for rho in [0.5, 1.5, 2.5] {
            let ar = a / rho;
            let rr = ar / (1.0 + ar);
            let expected = roots(-(1.0 - rr), rr * (rho - 1.0));
            let got = radius(LawKind::Implicit, 1, 1, rho, a);
            assert!(
                (got - expected).abs() < 1e-9,
                "rho {rho}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn free_directions_are_set_aside_and_gain_is_finite() {
        // Two masses, one spring-damper on the first only: the second is free.
        let pose = LinearizedPose {
            name: "two".into(),
            m_e: DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 2.0])),
            j_c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            j_d: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        };
        let lp = LoopPose {
            pose: &pose,
            n_robot: 2,
            joint_damping: &[],
        };
        let spec = LoopSpec::daemon(LawKind::Implicit, 1000.0);
        let lm = loop_matrices(&lp, &[100.0], &[20.0], 1.0, &spec).unwrap();
        assert_eq!(lm.free_modes, 2);
        let r = loop_radius(&lm).unwrap();
        assert_eq!(r.free_modes, 2);
        assert!(r.radius < 1.0, "{r:?}");
        // Static gain of the spring: |e/F| -> 1/k at low frequency.
        let (g, _) = loop_l2_gain(&lm, 1e-3, 1e-4).unwrap();
        assert!((g - 0.01).abs() < 1e-3, "gain {g}");
    }
}
