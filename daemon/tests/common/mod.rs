//! Helpers for the daemon's tests: the robot model, the paper's centre pose, an in-process
//! plant (semi-implicit Euler on the articulated-body algorithm) and a `ControlStep` wired
//! to channels the test drives in place of the non-RT thread.
#![allow(dead_code, clippy::unwrap_used)]

use std::sync::{Arc, OnceLock};

use nalgebra::Vector3;
use trocar_daemon::config::{DaemonConfig, ReferenceConfig};
use trocar_daemon::shared::{RtShared, SwapKind};
use trocar_daemon::step::{ControlChannels, ControlStep, Prepared, StepConfig, channels};
use trocar_dynamics::{Data, Model};
use trocar_mechanism::pose::task;
use trocar_mechanism::{GainSet, Law, Mechanism, PoseSolver};
use trocar_protocol::{JointState, Telemetry, TorqueCommand};

/// The Panda-with-instrument model (`models/panda_instrument.urdf`), parsed once per test
/// process.
pub fn model() -> Arc<Model> {
    static MODEL: OnceLock<Arc<Model>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let path = concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../models/panda_instrument.urdf"
            );
            Arc::new(Model::from_urdf_file(path).unwrap())
        })
        .clone()
}

/// The paper's centre pose: tip at (0.45, 0, 0.15), shaft through the RCM, J2 = pi/6,
/// J4 = -4 pi/6 (solved with the Prismatic Extension's own coordinates).
pub fn centre_pose(model: &Arc<Model>) -> Vec<f64> {
    let mech = Arc::new(Mechanism::preset("prismatic_extension", model.clone()).unwrap());
    let mut solver = PoseSolver::new(mech);
    let sol = solver
        .solve("centre", &task::centre_tip(), &task::PANDA_CENTRE_SEED)
        .unwrap();
    sol.q_e.as_slice()[..7].to_vec()
}

/// World position of the frame `name` at `q`, m.
pub fn frame_position(model: &Model, data: &mut Data, name: &str, q: &[f64]) -> Vector3<f64> {
    trocar_dynamics::forward_kinematics(model, data, q);
    data.frame_placement(model.frame_id(name).unwrap())
        .translation
        .vector
}

/// Distance from the RCM (0.4, 0, 0.35) to the instrument shaft line at `q`, m.
pub fn rcm_distance(model: &Model, data: &mut Data, q: &[f64]) -> f64 {
    let base = model.frame_id("instrument_base").unwrap();
    let tip = model.frame_id("instrument_tip").unwrap();
    task::shaft_distance(model, data, q, base, tip, &task::rcm())
}

/// A rigid-body plant integrated with semi-implicit Euler at `dt`.
pub struct Plant {
    pub model: Arc<Model>,
    pub data: Data,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub seq: u64,
    pub dt: f64,
    pub substeps: usize,
    pub t_ns: u64,
}

impl Plant {
    pub fn new(model: Arc<Model>, q0: &[f64], rate_hz: f64) -> Self {
        Self {
            data: Data::new(&model),
            q: q0.to_vec(),
            qd: vec![0.0; q0.len()],
            seq: 0,
            dt: 1.0 / rate_hz,
            substeps: 4,
            t_ns: 1_000_000_000,
            model,
        }
    }

    pub fn period_ns(&self) -> u64 {
        (self.dt * 1e9).round() as u64
    }

    /// The current state as a sample, published "now" (`t_ns`).
    pub fn state(&self) -> JointState {
        let mut s = JointState::zeroed();
        s.seq = self.seq;
        s.t_ns = self.t_ns;
        s.sim_t_ns = self.seq * self.period_ns();
        s.period_ns = self.period_ns();
        s.flags = JointState::FLAG_LOCKSTEP;
        let zeros = vec![0.0; self.q.len()];
        s.set_joints(&self.q, &self.qd, &zeros).unwrap();
        s
    }

    /// Holds `tau` (N·m) over one period (with URDF joint damping), then advances `seq`.
    pub fn step(&mut self, tau: &[f64]) {
        let h = self.dt / self.substeps as f64;
        let n = self.q.len();
        let damping: Vec<f64> = self.model.damping().iter().copied().collect();
        let mut t = vec![0.0; n];
        for _ in 0..self.substeps {
            for i in 0..n {
                t[i] = tau[i] - damping[i] * self.qd[i];
            }
            let qdd =
                trocar_dynamics::aba(&self.model, &mut self.data, &self.q, &self.qd, &t).clone();
            for i in 0..n {
                self.qd[i] += h * qdd[i];
                self.q[i] += h * self.qd[i];
            }
        }
        self.seq += 1;
        self.t_ns += self.period_ns();
    }
}

/// A step configuration at `rate_hz` from the daemon's defaults.
pub fn step_config(rate_hz: f64, reference: ReferenceConfig) -> StepConfig {
    let cfg = DaemonConfig::from_toml_str(
        &format!("model = \"m.urdf\"\nrate_hz = {rate_hz}\n"),
        std::path::Path::new("t.toml"),
        std::path::Path::new("."),
    )
    .unwrap();
    let mut s = StepConfig::from_config(&cfg, 7).unwrap();
    s.reference = reference;
    // Samples in tests carry synthetic times: never judge them stale by the wall clock.
    s.max_state_age_ns = u64::MAX;
    s
}

/// The law a `trocard` with a default `[controller]` runs at 1 kHz (the implicit law with
/// its disturbance estimate and the default velocity filter).
pub fn daemon_default_law() -> Law {
    trocar_daemon::config::ControllerSection::default().law_at(1000.0)
}

/// A controller for `mechanism` with `gains` (presets), built as the non-RT thread does,
/// running the daemon's default law (implicit, one sample of delay compensated).
pub fn prepared(
    model: &Arc<Model>,
    mechanism: &str,
    gains: &str,
    kind: SwapKind,
    mech_id: u64,
    gain_id: u64,
) -> Box<Prepared> {
    prepared_with_law(
        model,
        mechanism,
        gains,
        daemon_default_law(),
        kind,
        mech_id,
        gain_id,
    )
}

/// [`prepared`] running `law`.
pub fn prepared_with_law(
    model: &Arc<Model>,
    mechanism: &str,
    gains: &str,
    law: Law,
    kind: SwapKind,
    mech_id: u64,
    gain_id: u64,
) -> Box<Prepared> {
    let mech = Arc::new(Mechanism::preset(mechanism, model.clone()).unwrap());
    let g = GainSet::preset(&mech, gains).unwrap();
    Box::new(Prepared::build(model, mech, &g, law, true, kind, mech_id, gain_id).unwrap())
}

pub struct Rig {
    pub step: ControlStep,
    pub ctl: ControlChannels,
    pub shared: Arc<RtShared>,
    pub model: Arc<Model>,
    pub cmd: TorqueCommand,
    pub tel: Telemetry,
}

impl Rig {
    pub fn new(model: Arc<Model>, cfg: StepConfig) -> Self {
        let shared = Arc::new(RtShared::default());
        let (ctl, rt) = channels();
        let step = ControlStep::new(cfg, model.clone(), 1000.0, rt, shared.clone()).unwrap();
        Self {
            step,
            ctl,
            shared,
            model,
            cmd: TorqueCommand::zeroed(),
            tel: Telemetry::zeroed(),
        }
    }

    /// Queues a controller for `mechanism` with `gains` (presets).
    pub fn send(
        &mut self,
        mechanism: &str,
        gains: &str,
        kind: SwapKind,
        mech_id: u64,
        gain_id: u64,
    ) {
        let p = prepared(&self.model, mechanism, gains, kind, mech_id, gain_id);
        self.ctl.preparer.send(p).ok().unwrap();
    }

    /// One tick on `state`; returns the published torque.
    pub fn tick(&mut self, state: &JointState) -> Vec<f64> {
        assert!(
            self.step
                .tick(state, state.t_ns, &mut self.cmd, &mut self.tel)
        );
        assert_eq!(self.cmd.seq, state.seq);
        self.ctl.preparer.collect_retired();
        self.cmd.tau().unwrap().to_vec()
    }
}
