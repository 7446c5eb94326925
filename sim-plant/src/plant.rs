//! The simulated robot: rigid-body dynamics integrated with classical RK4, no IPC.
//!
//! Equation of motion integrated per step (dim `nv`):
//!
//! `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ_c + τ_ext(q) − τ_d(q̇)`
//!
//! with `τ_c` the commanded torque clamped to the effort limits, `τ_ext = Σ J(q)ᵀ w` the
//! joint torque of external wrenches `w` (world-aligned, at a frame origin), and
//! `τ_d = d ∘ q̇ + f ∘ tanh(q̇ / v_f)` the URDF joint damping `d` and (optionally) a smoothed
//! Coulomb friction `f`. While the brake is set ([`Plant::set_brake`]) the actuators add
//! `−D ∘ q̇` inside the integrator (so a stiff brake stays stable) and the sum
//! `clamp(τ_c − D ∘ q̇)` respects the effort limits. `q̈` comes from `trocar_dynamics::aba`. The work of actuators,
//! external wrenches and dissipation is integrated by the same RK4 as the state, so
//! `E(t) − E(0) = W_act + W_ext − W_diss` holds to integration accuracy.

use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};
use trocar_dynamics::{self as dynamics, Data, FrameId, Model};

/// Options of [`Plant`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// RK4 sub-steps per [`Plant::step`], `>= 1` (step `dt` is split into equal parts).
    pub substeps: usize,
    /// Apply the URDF viscous joint damping `-d q̇` (`<dynamics damping>`, N·m·s/rad).
    pub joint_damping: bool,
    /// Apply the URDF Coulomb friction `-f tanh(q̇ / friction_velocity)` (`<dynamics friction>`, N·m).
    pub joint_friction: bool,
    /// Velocity scale `v_f` of the smoothed Coulomb friction, rad/s (> 0).
    pub friction_velocity: f64,
    /// Clamp commanded torques to `±effort` (joints with an infinite limit are not clamped).
    pub clamp_effort: bool,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            substeps: 4,
            joint_damping: true,
            joint_friction: false,
            friction_velocity: 0.01,
            clamp_effort: true,
        }
    }
}

/// An external wrench acting on the body of `frame`, applied at the frame's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Frame whose origin the force acts at.
    pub frame: FrameId,
    /// Force, world-aligned, N.
    pub force: Vector3<f64>,
    /// Moment, world-aligned, N·m.
    pub torque: Vector3<f64>,
}

/// What happened in one [`Plant::step`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// At least one commanded torque exceeded its effort limit and was clamped.
    pub effort_clamped: bool,
}

/// Errors of [`Plant`] operations; the plant state is unchanged when one is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A vector has the wrong length.
    #[error("{what}: length {got}, the model has nv = {expected}")]
    Length {
        /// Argument name.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The model's `nv`.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what}[{index}] = {value} is not finite")]
    NonFinite {
        /// Argument name.
        what: &'static str,
        /// Offending index.
        index: usize,
        /// Offending value.
        value: f64,
    },
    /// A value that must be `>= 0` is negative.
    #[error("{what}[{index}] = {value} must be >= 0")]
    Negative {
        /// Argument name.
        what: &'static str,
        /// Offending index.
        index: usize,
        /// Offending value.
        value: f64,
    },
    /// The time step is not a positive finite number.
    #[error("time step dt = {dt} s must be positive and finite")]
    TimeStep {
        /// Step given, s.
        dt: f64,
    },
    /// The integration produced a non-finite state (the step was undone).
    #[error("integration diverged at t = {t} s (non-finite state); step undone")]
    Diverged {
        /// Plant time at the start of the failed step, s.
        t: f64,
    },
    /// A configuration value is out of range.
    #[error("plant config: {0}")]
    Config(String),
}

/// Indices of the work integrals carried beside the state.
const W_ACT: usize = 0;
const W_EXT: usize = 1;
const W_DISS: usize = 2;

/// One RK4 stage derivative: `(q̇, q̈, Ẇ)`.
#[derive(Debug, Clone)]
struct Stage {
    dq: DVector<f64>,
    dv: DVector<f64>,
    dw: [f64; 3],
}

impl Stage {
    fn new(nv: usize) -> Self {
        Self {
            dq: DVector::zeros(nv),
            dv: DVector::zeros(nv),
            dw: [0.0; 3],
        }
    }
}

/// A simulated fixed-base robot. Every buffer is allocated in [`Plant::new`]; `step` does
/// not allocate.
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    data: Data,
    config: PlantConfig,
    q: DVector<f64>,
    qd: DVector<f64>,
    t: f64,
    work: [f64; 3],
    tau_applied: DVector<f64>,
    tau_actuator: DVector<f64>,
    effort: DVector<f64>,
    brake: Option<DVector<f64>>,
    // scratch
    tau_total: DVector<f64>,
    tau_ext: DVector<f64>,
    q_stage: DVector<f64>,
    v_stage: DVector<f64>,
    q_save: DVector<f64>,
    v_save: DVector<f64>,
    jac: Matrix6xX<f64>,
    stages: [Stage; 4],
}

impl Plant {
    /// A plant for `model` at rest at `q = 0`.
    pub fn new(model: Model, config: PlantConfig) -> Result<Self, PlantError> {
        if config.substeps == 0 {
            return Err(PlantError::Config("substeps must be >= 1".into()));
        }
        if config.joint_friction
            && !(config.friction_velocity.is_finite() && config.friction_velocity > 0.0)
        {
            return Err(PlantError::Config(format!(
                "friction_velocity = {} rad/s must be positive and finite",
                config.friction_velocity
            )));
        }
        let nv = model.nv();
        let data = Data::new(&model);
        let z = || DVector::zeros(nv);
        let effort = model.effort_limits().map(|lim| {
            if config.clamp_effort && lim.is_finite() && lim > 0.0 {
                lim
            } else {
                f64::INFINITY
            }
        });
        Ok(Self {
            tau_actuator: z(),
            effort,
            brake: None,
            data,
            config,
            q: z(),
            qd: z(),
            t: 0.0,
            work: [0.0; 3],
            tau_applied: z(),
            tau_total: z(),
            tau_ext: z(),
            q_stage: z(),
            v_stage: z(),
            q_save: z(),
            v_save: z(),
            jac: Matrix6xX::zeros(nv),
            stages: [
                Stage::new(nv),
                Stage::new(nv),
                Stage::new(nv),
                Stage::new(nv),
            ],
            model,
        })
    }

    /// The robot model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The options given at construction.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// Degrees of freedom `nv`.
    pub fn nv(&self) -> usize {
        self.model.nv()
    }

    /// Sets the state `q` (dim `nv`, rad) and `qd` (dim `nv`, rad/s); time and work integrals
    /// restart at 0 and the applied torque is zeroed.
    pub fn reset(&mut self, q: &[f64], qd: &[f64]) -> Result<(), PlantError> {
        self.check_vector("q", q)?;
        self.check_vector("qd", qd)?;
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.t = 0.0;
        self.work = [0.0; 3];
        self.tau_applied.fill(0.0);
        self.tau_actuator.fill(0.0);
        Ok(())
    }

    /// Advances by `dt` (s) under commanded torque `tau` (dim `nv`, N·m) and the external
    /// `wrenches` (held constant over the step), with `substeps` RK4 sub-steps.
    pub fn step(
        &mut self,
        tau: &[f64],
        dt: f64,
        wrenches: &[Wrench],
    ) -> Result<StepReport, PlantError> {
        self.check_vector("tau", tau)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlantError::TimeStep { dt });
        }
        let mut report = StepReport::default();
        for (i, &t) in tau.iter().enumerate() {
            let lim = self.effort[i];
            report.effort_clamped |= t.abs() > lim;
            self.tau_applied[i] = t.clamp(-lim, lim);
        }
        self.q_save.copy_from(&self.q);
        self.v_save.copy_from(&self.qd);
        let work_save = self.work;
        let h = dt / self.config.substeps as f64;
        for _ in 0..self.config.substeps {
            self.rk4_substep(h, wrenches);
        }
        let finite = self.q.iter().chain(self.qd.iter()).all(|x| x.is_finite())
            && self.work.iter().all(|x| x.is_finite());
        if !finite {
            self.q.copy_from(&self.q_save);
            self.qd.copy_from(&self.v_save);
            self.work = work_save;
            return Err(PlantError::Diverged { t: self.t });
        }
        self.t += dt;
        Ok(report)
    }

    /// One classical RK4 sub-step of length `h` (s) from the current state.
    fn rk4_substep(&mut self, h: f64, wrenches: &[Wrench]) {
        const A: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
        for (s, a) in A.iter().enumerate() {
            self.q_stage.copy_from(&self.q);
            self.v_stage.copy_from(&self.qd);
            if s > 0 {
                let prev = &self.stages[s - 1];
                self.q_stage.axpy(a * h, &prev.dq, 1.0);
                self.v_stage.axpy(a * h, &prev.dv, 1.0);
            }
            self.derivative(s, wrenches);
        }
        let [k1, k2, k3, k4] = &self.stages;
        let w = h / 6.0;
        for i in 0..self.q.len() {
            self.q[i] += w * (k1.dq[i] + 2.0 * k2.dq[i] + 2.0 * k3.dq[i] + k4.dq[i]);
            self.qd[i] += w * (k1.dv[i] + 2.0 * k2.dv[i] + 2.0 * k3.dv[i] + k4.dv[i]);
        }
        for j in 0..3 {
            self.work[j] += w * (k1.dw[j] + 2.0 * k2.dw[j] + 2.0 * k3.dw[j] + k4.dw[j]);
        }
    }

    /// Derivative of `(q, q̇, W)` at the stage state `(q_stage, v_stage)`, into `stages[s]`.
    fn derivative(&mut self, s: usize, wrenches: &[Wrench]) {
        let nv = self.q.len();
        if wrenches.is_empty() {
            self.tau_ext.fill(0.0);
        } else {
            let q = self.q_stage.as_slice();
            dynamics::forward_kinematics(&self.model, &mut self.data, q);
            accumulate_wrench_torques(
                &self.model,
                &self.data,
                wrenches,
                &mut self.jac,
                &mut self.tau_ext,
            );
        }
        let damping = self.model.damping();
        let friction = self.model.friction();
        let (mut p_act, mut p_ext, mut p_diss) = (0.0, 0.0, 0.0);
        for i in 0..nv {
            let v = self.v_stage[i];
            let act = match &self.brake {
                Some(d) => (self.tau_applied[i] - d[i] * v).clamp(-self.effort[i], self.effort[i]),
                None => self.tau_applied[i],
            };
            self.tau_actuator[i] = act;
            let mut tau_d = 0.0;
            if self.config.joint_damping {
                tau_d += damping[i] * v;
            }
            if self.config.joint_friction {
                tau_d += friction[i] * (v / self.config.friction_velocity).tanh();
            }
            self.tau_total[i] = act + self.tau_ext[i] - tau_d;
            p_act += act * v;
            p_ext += self.tau_ext[i] * v;
            p_diss += tau_d * v;
        }
        let qdd = dynamics::aba(
            &self.model,
            &mut self.data,
            self.q_stage.as_slice(),
            self.v_stage.as_slice(),
            self.tau_total.as_slice(),
        );
        let st = &mut self.stages[s];
        st.dq.copy_from(&self.v_stage);
        st.dv.copy_from(qdd);
        st.dw[W_ACT] = p_act;
        st.dw[W_EXT] = p_ext;
        st.dw[W_DISS] = p_diss;
    }

    /// Joint positions (dim `nv`), rad.
    pub fn q(&self) -> &[f64] {
        self.q.as_slice()
    }

    /// Joint velocities (dim `nv`), rad/s.
    pub fn qd(&self) -> &[f64] {
        self.qd.as_slice()
    }

    /// Plant time since the last reset, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Actuator torque at the last integrator evaluation of the last step (commanded torque
    /// after clamping, plus the brake if set), dim `nv`, N·m; zero after a reset.
    pub fn applied_torque(&self) -> &[f64] {
        self.tau_actuator.as_slice()
    }

    /// Sets (`Some(D)`, dim `nv`, N·m·s/rad, each >= 0) or releases (`None`) the brake
    /// `−D ∘ q̇` that the actuators add to the commanded torque, inside the integrator.
    pub fn set_brake(&mut self, damping: Option<&[f64]>) -> Result<(), PlantError> {
        match damping {
            None => self.brake = None,
            Some(d) => {
                self.check_vector("brake damping", d)?;
                if let Some((index, &value)) = d.iter().enumerate().find(|(_, x)| **x < 0.0) {
                    return Err(PlantError::Negative {
                        what: "brake damping",
                        index,
                        value,
                    });
                }
                match &mut self.brake {
                    Some(b) => b.copy_from_slice(d),
                    None => self.brake = Some(DVector::from_column_slice(d)),
                }
            }
        }
        Ok(())
    }

    /// True while the brake is set.
    pub fn brake_engaged(&self) -> bool {
        self.brake.is_some()
    }

    /// Kinetic energy `½ q̇ᵀ M q̇` at the current state, J.
    pub fn kinetic_energy(&mut self) -> f64 {
        dynamics::kinetic_energy(
            &self.model,
            &mut self.data,
            self.q.as_slice(),
            self.qd.as_slice(),
        )
    }

    /// Gravitational potential energy at the current state, J.
    pub fn potential_energy(&mut self) -> f64 {
        dynamics::potential_energy(&self.model, &mut self.data, self.q.as_slice())
    }

    /// Kinetic plus potential energy, J.
    pub fn total_energy(&mut self) -> f64 {
        self.kinetic_energy() + self.potential_energy()
    }

    /// Work done by the actuators since reset, `∫ τ_c · q̇ dt`, J.
    pub fn work_actuators(&self) -> f64 {
        self.work[W_ACT]
    }

    /// Work done by external wrenches since reset, `∫ τ_ext · q̇ dt`, J.
    pub fn work_external(&self) -> f64 {
        self.work[W_EXT]
    }

    /// Energy dissipated by joint damping and friction since reset, `∫ τ_d · q̇ dt` (>= 0), J.
    pub fn work_dissipated(&self) -> f64 {
        self.work[W_DISS]
    }

    /// Gravity torques `g(q)` at the current state (dim `nv`), N·m.
    pub fn gravity_torques(&mut self) -> &[f64] {
        dynamics::gravity_torques(&self.model, &mut self.data, self.q.as_slice()).as_slice()
    }

    /// Joint torques `Σ J(q)ᵀ w` of `wrenches` at the current `q`, into `out` (dim `nv`), N·m.
    pub fn external_torque(
        &mut self,
        wrenches: &[Wrench],
        out: &mut [f64],
    ) -> Result<(), PlantError> {
        if out.len() != self.nv() {
            return Err(PlantError::Length {
                what: "out",
                got: out.len(),
                expected: self.nv(),
            });
        }
        dynamics::forward_kinematics(&self.model, &mut self.data, self.q.as_slice());
        accumulate_wrench_torques(
            &self.model,
            &self.data,
            wrenches,
            &mut self.jac,
            &mut self.tau_ext,
        );
        out.copy_from_slice(self.tau_ext.as_slice());
        Ok(())
    }

    fn check_vector(&self, what: &'static str, v: &[f64]) -> Result<(), PlantError> {
        let nv = self.nv();
        if v.len() != nv {
            return Err(PlantError::Length {
                what,
                got: v.len(),
                expected: nv,
            });
        }
        if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(PlantError::NonFinite { what, index, value });
        }
        Ok(())
    }
}

/// `out = Σ J_frame(q)ᵀ [f; m]` over `wrenches`; needs `forward_kinematics` on `data`.
fn accumulate_wrench_torques(
    model: &Model,
    data: &Data,
    wrenches: &[Wrench],
    jac: &mut Matrix6xX<f64>,
    out: &mut DVector<f64>,
) {
    out.fill(0.0);
    for w in wrenches {
        dynamics::frame_jacobian(model, data, w.frame, jac);
        let wrench = Vector6::new(
            w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z,
        );
        out.gemv_tr(1.0, jac, &wrench, 1.0);
    }
}
