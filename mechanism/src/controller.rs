//! `Controller`: a compiled mechanism with its gains and dynamic-extension state, ready to
//! run. Every buffer is allocated in `new`; `tick`, `evaluate`, `set_gains`, `activate`,
//! `initialize_extension` and `jacobian_condition` allocate nothing, lock nothing and do not
//! panic on bad numbers (they return [`TickError`]).
//!
//! Per tick: `F_c = f_s(z_c) + f_d(zdot_c)`, robot torque `tau = -J_q^T F_c (+ g(q))`,
//! extension force `u_c = -J_cc^T F_c`, integrated by the linearly-implicit step of
//! [`crate::extension`].

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};
use trocar_dynamics as dynamics;

use crate::config::{Angle, ReferenceSource};
use crate::error::{TickError, TickInput};
use crate::extension::{add_weighted_gram, solve_padded, virtual_instrument_angles};
use crate::gains::GainSet;
use crate::kinematics::{Evaluator, Reference};
use crate::law::{Law, LawError, LawKind};
use crate::linalg::ConditionWorkspace;
use crate::mechanism::{ExtensionDef, MAX_EXT, MAX_JOINTS, MAX_SPRINGS, Mechanism, RowCoord};
use crate::velocity_filter::VelocityFilter;

/// Everything one tick computed, in fixed-capacity arrays (copy it into telemetry as is).
/// Only the first `n_joints` / `n_springs` / `n_ext` entries are meaningful.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// Time passed to the tick, s.
    pub t: f64,
    /// Robot joints.
    pub n_joints: usize,
    /// Joint torque command including gravity feed-forward, N·m (or N).
    pub tau: [f64; MAX_JOINTS],
    /// Gravity feed-forward part of `tau`, N·m (zero without gravity compensation).
    pub tau_gravity: [f64; MAX_JOINTS],
    /// Spring-dampers.
    pub n_springs: usize,
    /// Coordinates `z_c`, m or rad.
    pub z: [f64; MAX_SPRINGS],
    /// Coordinate velocities `zdot_c`, m/s or rad/s.
    pub zdot: [f64; MAX_SPRINGS],
    /// Spring forces, N or N·m.
    pub spring_force: [f64; MAX_SPRINGS],
    /// Damper forces, N or N·m.
    pub damper_force: [f64; MAX_SPRINGS],
    /// Virtual joints.
    pub n_ext: usize,
    /// Extension positions at which the forces were computed (start of the tick), m or rad.
    pub ext_q: [f64; MAX_EXT],
    /// Extension velocities at the start of the tick.
    pub ext_qd: [f64; MAX_EXT],
    /// Extension accelerations `M_c^-1 (u_c - C_c qd_c)` at the start of the tick.
    pub ext_qdd: [f64; MAX_EXT],
    /// Energy stored in the springs, J.
    pub spring_energy: f64,
    /// Kinetic energy of the extension `qd_c^T M_c qd_c / 2`, J.
    pub extension_kinetic_energy: f64,
    /// `spring_energy + extension_kinetic_energy`, J.
    pub stored_energy: f64,
    /// Power dissipated in the dampers `sum f_d zdot`, W (>= 0).
    pub dissipated_power: f64,
    /// Mechanical power delivered to the robot `(tau - g)^T qd`, W.
    pub power_to_robot: f64,
    /// Power delivered to the extension `u_c^T qd_c`, W.
    pub power_to_extension: f64,
}

impl TickOutput {
    fn empty(n_joints: usize, n_springs: usize, n_ext: usize) -> Self {
        TickOutput {
            t: 0.0,
            n_joints,
            tau: [0.0; MAX_JOINTS],
            tau_gravity: [0.0; MAX_JOINTS],
            n_springs,
            z: [0.0; MAX_SPRINGS],
            zdot: [0.0; MAX_SPRINGS],
            spring_force: [0.0; MAX_SPRINGS],
            damper_force: [0.0; MAX_SPRINGS],
            n_ext,
            ext_q: [0.0; MAX_EXT],
            ext_qd: [0.0; MAX_EXT],
            ext_qdd: [0.0; MAX_EXT],
            spring_energy: 0.0,
            extension_kinetic_energy: 0.0,
            stored_energy: 0.0,
            dissipated_power: 0.0,
            power_to_robot: 0.0,
            power_to_extension: 0.0,
        }
    }

    /// Torque command (dim `n_joints`), N·m.
    pub fn tau(&self) -> &[f64] {
        &self.tau[..self.n_joints]
    }
    /// Coordinates (dim `n_springs`).
    pub fn z(&self) -> &[f64] {
        &self.z[..self.n_springs]
    }
    /// Coordinate velocities (dim `n_springs`).
    pub fn zdot(&self) -> &[f64] {
        &self.zdot[..self.n_springs]
    }
}

/// A running virtual-mechanism controller (owns its dynamics buffers and extension state).
#[derive(Debug)]
pub struct Controller {
    pub(crate) mech: Arc<Mechanism>,
    pub(crate) eval: Evaluator,
    pub(crate) k: Vec<f64>,
    pub(crate) c: Vec<f64>,
    local_stiffness: Vec<f64>,
    local_damping: Vec<f64>,
    force: Vec<f64>,
    pub(crate) ext_q: [f64; MAX_EXT],
    pub(crate) ext_qd: [f64; MAX_EXT],
    m_c: Matrix3<f64>,
    cqd_c: Vector3<f64>,
    u_c: Vector3<f64>,
    captured_reference: Vector3<f64>,
    activated: bool,
    pub(crate) out: TickOutput,
    cond: ConditionWorkspace,
    pub(crate) law: Law,
    /// Total joint torque (gravity feed-forward included) the plant applies during the
    /// period that starts at the next measured state, N·m: this controller's own last
    /// output unless the caller said otherwise ([`Self::set_torque_in_flight`]).
    pub(crate) tau_flight: [f64; MAX_JOINTS],
    /// The implicit law's disturbance estimate (`implicit.rs`).
    pub(crate) observer: crate::implicit::DisturbanceObserver,
    /// The implicit law's preallocated matrices (`implicit.rs`).
    pub(crate) ws: Box<crate::implicit::ImplicitWorkspace>,
    /// Low-pass on the measured velocity ([`Law::velocity_filter_hz`]).
    vfilter: VelocityFilter,
}

fn check_len(input: TickInput, x: &[f64], n: usize) -> Result<(), TickError> {
    if x.len() != n {
        return Err(TickError::Length {
            input,
            got: x.len(),
            expected: n,
        });
    }
    Ok(())
}

fn check_finite(input: TickInput, x: &[f64]) -> Result<(), TickError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(TickError::NonFiniteInput { input, index }),
        None => Ok(()),
    }
}

impl Controller {
    /// Allocate a controller for `mech` with `gains` (must be built for `mech`).
    pub fn new(mech: Arc<Mechanism>, gains: &GainSet) -> Result<Controller, TickError> {
        let nc = mech.n_springs();
        let ne = mech.n_extended();
        let mut ctl = Controller {
            eval: Evaluator::new(mech.clone()),
            k: vec![0.0; nc],
            c: vec![0.0; nc],
            local_stiffness: vec![0.0; nc],
            local_damping: vec![0.0; nc],
            force: vec![0.0; nc],
            ext_q: [0.0; MAX_EXT],
            ext_qd: [0.0; MAX_EXT],
            m_c: Matrix3::identity(),
            cqd_c: Vector3::zeros(),
            u_c: Vector3::zeros(),
            captured_reference: Vector3::zeros(),
            activated: false,
            out: TickOutput::empty(mech.n_joints(), nc, mech.n_extension()),
            cond: ConditionWorkspace::new(mech.n_task_springs(), ne),
            law: Law::EXPLICIT,
            tau_flight: [0.0; MAX_JOINTS],
            observer: Default::default(),
            ws: Box::default(),
            vfilter: VelocityFilter::default(),
            mech,
        };
        ctl.set_gains(gains)?;
        Ok(ctl)
    }

    /// A controller running `law` (see [`crate::law`]); [`Self::new`] runs the explicit law.
    pub fn with_law(
        mech: Arc<Mechanism>,
        gains: &GainSet,
        law: Law,
    ) -> Result<Controller, TickError> {
        let mut ctl = Controller::new(mech, gains)?;
        ctl.set_law(law)?;
        Ok(ctl)
    }

    /// The mechanism.
    pub fn mechanism(&self) -> &Arc<Mechanism> {
        &self.mech
    }

    /// The control law in use.
    pub fn law(&self) -> &Law {
        &self.law
    }

    /// Change the control law (validated; takes effect at the next `activate`).
    pub fn set_law(&mut self, law: Law) -> Result<(), LawError> {
        law.validate()?;
        self.law = law;
        self.vfilter = VelocityFilter::new(law.velocity_filter_hz);
        Ok(())
    }

    /// Time after the measured state at which callers sample the reference they pass to
    /// [`Self::tick`], for a control period `period` (s): the end of the implicit step, or
    /// 0 for the explicit law ([`Law::reference_lead`]).
    pub fn reference_lead(&self, period: f64) -> f64 {
        self.law.reference_lead(period)
    }

    /// Total joint torque (gravity feed-forward included, dim `nq`, N·m) that the plant
    /// applies during the period starting at the next state this controller will be given.
    /// After `activate` it is the law's own torque at the activation state; after each
    /// `tick` it is that tick's output, until [`Self::set_torque_in_flight`] says otherwise.
    pub fn torque_in_flight(&self) -> &[f64] {
        &self.tau_flight[..self.mech.nq]
    }

    /// Tell the controller which torque was actually sent (after blending, rate limiting,
    /// clamping; dim `nq`, N·m, gravity feed-forward included): the implicit law predicts the
    /// next state with it. Rejects wrong lengths and non-finite values; no allocation.
    pub fn set_torque_in_flight(&mut self, tau: &[f64]) -> Result<(), TickError> {
        let nq = self.mech.nq;
        check_len(TickInput::TorqueInFlight, tau, nq)?;
        check_finite(TickInput::TorqueInFlight, tau)?;
        self.tau_flight[..nq].copy_from_slice(tau);
        Ok(())
    }

    /// Replace the gains (validated when `gains` was built); copies, no allocation.
    pub fn set_gains(&mut self, gains: &GainSet) -> Result<(), TickError> {
        if gains.fingerprint() != self.mech.fingerprint() || gains.k().len() != self.k.len() {
            return Err(TickError::GainMismatch {
                got: gains.fingerprint(),
                expected: self.mech.fingerprint(),
            });
        }
        self.k.copy_from_slice(gains.k());
        self.c.copy_from_slice(gains.c());
        Ok(())
    }

    /// Stiffnesses in use (dim `n_springs`), N/m or N·m/rad.
    pub fn stiffness(&self) -> &[f64] {
        &self.k
    }
    /// Damping coefficients in use (dim `n_springs`), N·s/m or N·m·s/rad.
    pub fn damping(&self) -> &[f64] {
        &self.c
    }

    /// Whether `activate` has run.
    pub fn is_activated(&self) -> bool {
        self.activated
    }

    /// Prepare to run from robot state `(q, qd)` (dim `nq`): capture rest angles marked
    /// `"capture"`, capture the reference if `reference = "capture"` (tip position), and
    /// initialise the extension (see [`Self::initialize_extension`]).
    pub fn activate(
        &mut self,
        q: &[f64],
        qd: &[f64],
        reference: &Reference,
    ) -> Result<(), TickError> {
        self.check_state(q, qd)?;
        check_finite(TickInput::ReferencePosition, reference.position.as_slice())?;
        check_finite(TickInput::ReferenceVelocity, reference.velocity.as_slice())?;
        let mech = self.mech.clone();
        for (i, row) in mech.rows.iter().enumerate() {
            if let RowCoord::Joint {
                index,
                offset: Angle::Capture,
            } = row.coord
            {
                self.eval.set_offset(i, q[index]);
            }
        }
        if mech.reference_source == ReferenceSource::Capture {
            let zeros = [0.0; MAX_EXT];
            let n = mech.n_ext;
            self.eval
                .evaluate(q, qd, &zeros[..n], &zeros[..n], reference);
            self.captured_reference = self.eval.tip_position();
        }
        let r = self.resolve_reference(reference);
        self.initialize_extension(q, qd, &r)?;
        self.observer.reset();
        self.vfilter.reset(qd);
        self.activated = true;
        self.start_torque(q, qd, &r)
    }

    /// The torque in flight before the first tick: the law's own torque at the activation
    /// state (held from the activation state on). For the implicit law with one sample of
    /// delay this also advances the virtual joints over that first period, so that they
    /// are in step with the torque in flight at the first tick.
    fn start_torque(&mut self, q: &[f64], qd: &[f64], r: &Reference) -> Result<(), TickError> {
        let nq = self.mech.nq;
        match self.law.kind {
            LawKind::Explicit => {
                let (qc, qdc) = (self.ext_q, self.ext_qd);
                self.compute(q, qd, &qc, &qdc, r, 0.0)?;
            }
            LawKind::Implicit => {
                let period = self.law.nominal_period_s;
                let advance = self.law.delay_samples > 0;
                let (qc, qdc) = (self.ext_q, self.ext_qd);
                self.implicit_step(q, qd, r, 0.0, period, false)?;
                if !advance {
                    self.ext_q = qc;
                    self.ext_qd = qdc;
                }
            }
        }
        let tau = self.out.tau;
        self.tau_flight[..nq].copy_from_slice(&tau[..nq]);
        Ok(())
    }

    fn check_state(&self, q: &[f64], qd: &[f64]) -> Result<(), TickError> {
        let nq = self.mech.n_joints();
        check_len(TickInput::Q, q, nq)?;
        check_len(TickInput::Qd, qd, nq)?;
        check_finite(TickInput::Q, q)?;
        check_finite(TickInput::Qd, qd)
    }

    fn resolve_reference(&self, input: &Reference) -> Reference {
        match self.mech.reference_source {
            ReferenceSource::Input => *input,
            ReferenceSource::Fixed => Reference::fixed(self.mech.reference_position),
            ReferenceSource::Capture => Reference::fixed(self.captured_reference),
        }
    }

    /// Extension positions (dim `n_ext`) and velocities, m or rad.
    pub fn extension_state(&self) -> (&[f64], &[f64]) {
        let n = self.mech.n_extension();
        (&self.ext_q[..n], &self.ext_qd[..n])
    }

    /// Overwrite the extension state (dim `n_ext` each); rejects non-finite values.
    pub fn set_extension_state(&mut self, qc: &[f64], qdc: &[f64]) -> Result<(), TickError> {
        let n = self.mech.n_extension();
        check_len(TickInput::ExtensionState, qc, n)?;
        check_len(TickInput::ExtensionState, qdc, n)?;
        check_finite(TickInput::ExtensionState, qc)?;
        check_finite(TickInput::ExtensionState, qdc)?;
        self.ext_q[..n].copy_from_slice(qc);
        self.ext_qd[..n].copy_from_slice(qdc);
        Ok(())
    }

    /// Put the extension where every spring touching it is as relaxed as possible with the
    /// robot held at `q`: Gauss-Newton least squares of those coordinates over `q_c`, from
    /// an analytic start (slider: projection of the RCM on the shaft; virtual instrument:
    /// the line RCM-tip). Then the velocity `qd_c` minimising those coordinates' velocity at
    /// robot velocity `qd`. Needed for bumpless switching. `reference` is used as given
    /// (already resolved by the caller for fixed/captured sources).
    pub fn initialize_extension(
        &mut self,
        q: &[f64],
        qd: &[f64],
        reference: &Reference,
    ) -> Result<(), TickError> {
        self.check_state(q, qd)?;
        let (qc, qdc) = relax_extension(&mut self.eval, q, qd, reference)?;
        self.ext_q = qc;
        self.ext_qd = qdc;
        Ok(())
    }

    /// One control tick at robot state `(q, qd)` (dim `nq`, rad, rad/s), `reference`
    /// (used when the reference source is `input`), time `t` (s) and step `dt` (s): computes
    /// the torque from the current extension state, then advances the extension to `t + dt`.
    /// On an input error nothing is updated; on `NonFiniteOutput` / `SingularExtension` the
    /// extension state is kept and [`Self::output`] holds the offending values for diagnosis.
    pub fn tick(
        &mut self,
        q: &[f64],
        qd: &[f64],
        reference: &Reference,
        t: f64,
        dt: f64,
    ) -> Result<&TickOutput, TickError> {
        self.check_state(q, qd)?;
        check_finite(TickInput::ReferencePosition, reference.position.as_slice())?;
        check_finite(TickInput::ReferenceVelocity, reference.velocity.as_slice())?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(TickError::BadTimeStep(dt));
        }
        if !self.activated {
            return Err(TickError::NotActivated);
        }
        let r = self.resolve_reference(reference);
        // The law sees the filtered velocity (the measured one with the filter off); the
        // filter keeps it only if the tick succeeds.
        let filtered = self.vfilter.peek(qd, dt);
        let qd = &filtered[..qd.len()];
        if self.law.kind == LawKind::Implicit {
            let predict = self.law.delay_samples > 0;
            self.implicit_step(q, qd, &r, t, dt, predict)?;
            let nq = self.mech.nq;
            let tau = self.out.tau;
            self.tau_flight[..nq].copy_from_slice(&tau[..nq]);
            self.vfilter.commit(&filtered);
            return Ok(&self.out);
        }
        let (qc, qdc) = (self.ext_q, self.ext_qd);
        self.compute(q, qd, &qc, &qdc, &r, t)?;

        // Linearly-implicit extension step.
        let mech = &*self.mech;
        let (nq, n) = (mech.nq, mech.n_ext);
        if n > 0 {
            let jc = self.eval.jacobian();
            let nc = mech.rows.len();
            let col = |i: usize, e: usize| jc[(i, nq + e)];
            let mut a = self.m_c;
            add_weighted_gram(&mut a, nc, n, dt, &self.local_damping, col);
            add_weighted_gram(&mut a, nc, n, dt * dt, &self.local_stiffness, col);
            let qd_v = Vector3::new(qdc[0], qdc[1], qdc[2]);
            let mut s_qd = Matrix3::zeros();
            add_weighted_gram(&mut s_qd, nc, n, 1.0, &self.local_damping, col);
            let rhs = self.m_c * qd_v + dt * (self.u_c - self.cqd_c) + dt * (s_qd * qd_v);
            let Some(v_next) = solve_padded(&a, &rhs, n) else {
                return Err(TickError::SingularExtension);
            };
            let mut q_next = qc;
            let mut qd_next = [0.0; MAX_EXT];
            for e in 0..n {
                qd_next[e] = v_next[e];
                q_next[e] += dt * v_next[e];
            }
            if q_next.iter().chain(qd_next.iter()).any(|x| !x.is_finite()) {
                return Err(TickError::NonFiniteOutput);
            }
            self.ext_q = q_next;
            self.ext_qd = qd_next;
        }
        let nq = self.mech.nq;
        let tau = self.out.tau;
        self.tau_flight[..nq].copy_from_slice(&tau[..nq]);
        self.vfilter.commit(&filtered);
        Ok(&self.out)
    }

    /// The joint velocity the law used at the last successful `tick` (dim `nq`, rad/s): the
    /// measured one through the velocity filter ([`Law::velocity_filter_hz`]; the measured
    /// one itself with the filter off), or the activation velocity before the first tick.
    pub fn filtered_velocity(&self) -> &[f64] {
        &self.vfilter.state()[..self.mech.nq]
    }

    /// Continuous-form evaluation at an explicit extended state: robot `(q, qd)` (dim `nq`)
    /// and extension `(qc, qdc)` (dim `n_ext`). Fills the output (torque, forces, energies
    /// and `ext_qdd = M_c^-1 (u_c - C_c qd_c)`) without touching the controller's extension
    /// state: for plants that integrate robot and extension together (e.g. RK4).
    pub fn evaluate(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qc: &[f64],
        qdc: &[f64],
        reference: &Reference,
        t: f64,
    ) -> Result<&TickOutput, TickError> {
        self.check_state(q, qd)?;
        let n = self.mech.n_extension();
        check_len(TickInput::ExtensionState, qc, n)?;
        check_len(TickInput::ExtensionState, qdc, n)?;
        check_finite(TickInput::ExtensionState, qc)?;
        check_finite(TickInput::ExtensionState, qdc)?;
        check_finite(TickInput::ReferencePosition, reference.position.as_slice())?;
        check_finite(TickInput::ReferenceVelocity, reference.velocity.as_slice())?;
        if !self.activated {
            return Err(TickError::NotActivated);
        }
        let r = self.resolve_reference(reference);
        let mut a = [0.0; MAX_EXT];
        let mut b = [0.0; MAX_EXT];
        a[..n].copy_from_slice(qc);
        b[..n].copy_from_slice(qdc);
        self.compute(q, qd, &a, &b, &r, t)?;
        Ok(&self.out)
    }

    fn compute(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qc: &[f64; MAX_EXT],
        qdc: &[f64; MAX_EXT],
        r: &Reference,
        t: f64,
    ) -> Result<(), TickError> {
        let mech = &*self.mech;
        let (nq, n) = (mech.nq, mech.n_ext);
        let nc = mech.rows.len();
        self.eval.evaluate(q, qd, &qc[..n], &qdc[..n], r);
        let out = &mut self.out;
        out.t = t;
        let (mut e_s, mut p_d) = (0.0, 0.0);
        {
            let z = self.eval.z();
            let zd = self.eval.zdot();
            for (i, row) in mech.rows.iter().enumerate() {
                let s = row.spring.evaluate(self.k[i], z[i]);
                let d = row.damper.evaluate(self.c[i], zd[i]);
                self.force[i] = s.force + d.force;
                self.local_stiffness[i] = s.stiffness;
                self.local_damping[i] = d.slope;
                out.z[i] = z[i];
                out.zdot[i] = zd[i];
                out.spring_force[i] = s.force;
                out.damper_force[i] = d.force;
                e_s += s.energy;
                p_d += d.power;
            }
        }
        if mech.gravity_compensation {
            let g = dynamics::gravity_torques(mech.robot(), &mut self.eval.data, q);
            for j in 0..nq {
                self.out.tau_gravity[j] = g[j];
            }
        }
        let out = &mut self.out;
        let jc = self.eval.jacobian();
        let mut p_robot = 0.0;
        for j in 0..nq {
            let mut tj = 0.0;
            for i in 0..nc {
                tj -= jc[(i, j)] * self.force[i];
            }
            out.tau[j] = tj;
            p_robot += tj * qd[j];
        }
        if mech.gravity_compensation {
            for j in 0..nq {
                out.tau[j] += out.tau_gravity[j];
            }
        }
        let mut u = Vector3::zeros();
        for e in 0..n {
            let mut ue = 0.0;
            for i in 0..nc {
                ue -= jc[(i, nq + e)] * self.force[i];
            }
            u[e] = ue;
        }
        self.u_c = u;
        let mut e_k = 0.0;
        let mut p_ext = 0.0;
        out.ext_q = *qc;
        out.ext_qd = *qdc;
        out.ext_qdd = [0.0; MAX_EXT];
        if n > 0 {
            let (m, cqd) = self.eval.extension_dynamics(&qc[..n], &qdc[..n]);
            self.m_c = m;
            self.cqd_c = cqd;
            let v = Vector3::new(qdc[0], qdc[1], qdc[2]);
            e_k = 0.5 * v.dot(&(m * v));
            p_ext = u.dot(&v);
            let Some(acc) = solve_padded(&m, &(u - cqd), n) else {
                return Err(TickError::SingularExtension);
            };
            let out = &mut self.out;
            out.ext_qdd[..n].copy_from_slice(&acc.as_slice()[..n]);
        }
        let out = &mut self.out;
        out.spring_energy = e_s;
        out.extension_kinetic_energy = e_k;
        out.stored_energy = e_s + e_k;
        out.dissipated_power = p_d;
        out.power_to_robot = p_robot;
        out.power_to_extension = p_ext;
        if out.tau[..nq].iter().any(|x| !x.is_finite()) || !e_s.is_finite() {
            return Err(TickError::NonFiniteOutput);
        }
        Ok(())
    }

    /// Output of the last successful `tick` / `evaluate`.
    pub fn output(&self) -> &TickOutput {
        &self.out
    }

    /// `J_c` (`n_c x n_e`) of the last tick.
    pub fn jacobian(&self) -> &nalgebra::DMatrix<f64> {
        self.eval.jacobian()
    }

    /// 2-norm condition number of the last tick's `J_c` over the mechanism's own rows (the
    /// posture element's identity rows left out; one-sided Jacobi SVD on a preallocated
    /// copy: no allocation, but O(n^3): call it at a low rate, not every tick).
    pub fn jacobian_condition(&mut self) -> f64 {
        self.cond.condition(self.eval.jacobian())
    }

    /// World position of the instrument tip at the last tick, m.
    pub fn tip_position(&self) -> Vector3<f64> {
        self.eval.tip_position()
    }

    /// The reference the controller uses for `input` (the resolved one for fixed/captured sources).
    pub fn effective_reference(&self, input: &Reference) -> Reference {
        self.resolve_reference(input)
    }
}

/// Extension state `(q_c, qd_c)` relaxing every spring touching the extension with the robot
/// at `(q, qd)` (see [`Controller::initialize_extension`]); allocation-free.
pub(crate) fn relax_extension(
    eval: &mut Evaluator,
    q: &[f64],
    qd: &[f64],
    reference: &Reference,
) -> Result<([f64; MAX_EXT], [f64; MAX_EXT]), TickError> {
    let mech = eval.mechanism().clone();
    let n = mech.n_ext;
    let mut qc = [0.0; MAX_EXT];
    let mut qdc = [0.0; MAX_EXT];
    if n == 0 {
        return Ok((qc, qdc));
    }
    let zeros = [0.0; MAX_EXT];
    // Analytic start.
    eval.evaluate(q, qd, &zeros[..n], &zeros[..n], reference);
    let tip = eval.tip_position();
    let base = eval.base_position();
    let axis = (tip - base) / mech.instrument_length;
    match &mech.extension {
        ExtensionDef::Slider { .. } => {
            qc[0] = (mech.rcm - base).dot(&axis);
        }
        ExtensionDef::VirtualInstrument(_) => {
            let mut u = tip - mech.rcm;
            let mut depth = u.norm();
            if depth < 1e-9 {
                u = axis;
            } else {
                u /= depth;
                if u.dot(&axis) < 0.0 {
                    u = -u;
                    depth = -depth;
                }
            }
            qc[..3].copy_from_slice(&virtual_instrument_angles(&u, depth));
        }
        ExtensionDef::None => {}
    }
    // Gauss-Newton on the rows touching the extension.
    for _ in 0..30 {
        eval.evaluate(q, qd, &qc[..n], &zeros[..n], reference);
        let (a, g) = normal_equations(&mech, eval, |ev, i| ev.z()[i]);
        let Some(step) = solve_padded(&a, &g, n) else {
            return Err(TickError::SingularExtension);
        };
        for e in 0..n {
            qc[e] -= step[e];
        }
        if step.norm() < 1e-13 {
            break;
        }
    }
    // Velocity: minimise |J_cq qd + J_cc qd_c + explicit| over the touching rows.
    eval.evaluate(q, qd, &qc[..n], &zeros[..n], reference);
    let (a, g) = normal_equations(&mech, eval, |ev, i| ev.zdot()[i]);
    let Some(v) = solve_padded(&a, &g, n) else {
        return Err(TickError::SingularExtension);
    };
    for e in 0..n {
        qdc[e] = -v[e];
    }
    if qc.iter().chain(qdc.iter()).any(|x| !x.is_finite()) {
        return Err(TickError::NonFiniteOutput);
    }
    Ok((qc, qdc))
}

/// `(J_e^T J_e + eps I, J_e^T r)` over rows touching the extension, `J_e` = extension
/// columns of the last evaluation, `r_i = value(i)`.
fn normal_equations(
    mech: &Mechanism,
    eval: &Evaluator,
    value: impl Fn(&Evaluator, usize) -> f64,
) -> (Matrix3<f64>, Vector3<f64>) {
    let (nq, n) = (mech.nq, mech.n_ext);
    let jc = eval.jacobian();
    let mut a = Matrix3::<f64>::zeros();
    let mut g = Vector3::<f64>::zeros();
    for (i, row) in mech.rows.iter().enumerate() {
        if !row.touches_extension {
            continue;
        }
        let r = value(eval, i);
        for e in 0..n {
            let je = jc[(i, nq + e)];
            g[e] += je * r;
            for f in 0..n {
                a[(e, f)] += je * jc[(i, nq + f)];
            }
        }
    }
    let scale = a.trace().max(1e-300);
    for e in 0..n {
        a[(e, e)] += 1e-12 * scale;
    }
    (a, g)
}

#[cfg(test)]
mod tests {
    /// The controller moves into the real-time thread; the mechanism is shared.
    #[test]
    fn thread_traits() {
        fn send<T: Send>() {}
        fn send_sync<T: Send + Sync>() {}
        send::<super::Controller>();
        send_sync::<super::Mechanism>();
        send_sync::<crate::GainSet>();
        send::<super::TickOutput>();
    }
}
