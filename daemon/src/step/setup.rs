//! What the RT step is built from, all made off the RT thread: its settings
//! ([`StepConfig`]), the controllers handed to it ([`Prepared`]) and the wait-free
//! channels between the non-RT and the RT thread ([`channels`]).

use std::sync::Arc;

use rtrb::{Consumer, Producer, RingBuffer};
use trocar_dynamics::{FrameId, Model};
use trocar_mechanism::{Controller, GainSet, Law, Mechanism, TickError};
use trocar_protocol::MAX_JOINTS;

use super::MonitorSection;
use super::monitor::Watch;
use super::tank::TankSection;
use crate::config::{DaemonConfig, ReferenceConfig};
use crate::handover::{Applier, Preparer, handover};
use crate::shared::{RtCommand, RtReport, SwapKind};

/// Why a controller cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PrepareError {
    /// The mechanism's tip frame is not a frame of the robot model.
    #[error("tip frame '{0}' is not a frame of the robot model")]
    TipFrame(String),
    /// The mechanism cannot be compiled without its gravity feed-forward (never for a
    /// mechanism that compiled once).
    #[error("{0}")]
    Mechanism(#[from] trocar_mechanism::ConfigError),
    /// The controller refuses the gains.
    #[error("{0}")]
    Controller(#[from] TickError),
}

/// A controller built and checked off the RT thread, ready to be swapped in.
#[derive(Debug)]
pub struct Prepared {
    /// Gains or mechanism swap.
    pub kind: SwapKind,
    /// Id of its mechanism.
    pub mechanism_id: u64,
    /// Id of its gain set.
    pub gain_set_id: u64,
    /// The controller (not yet activated: the RT thread activates it at the swap), running
    /// the daemon's control law. Unless [`Prepared::own_gravity`], it computes the virtual
    /// mechanism's torque only: the step adds `g(q)` of the measured state, computed once
    /// per tick for every source, when [`Prepared::gravity_compensation`] says so, and
    /// tells it every tick the control part of the torque in flight (what was sent minus
    /// that feed-forward).
    pub controller: Controller,
    /// Whether the torque sent carries a gravity feed-forward for this controller (the
    /// mechanism asks for it and the robot does not compensate gravity itself).
    pub gravity_compensation: bool,
    /// Whether the controller computes its own gravity: a law that predicts the state (the
    /// implicit law with one sample of delay) takes `g` at the predicted midpoints of the
    /// period its answer acts over, where `g(q)` of the measured state is one period late.
    /// The controller is then told the whole torque in flight. The step still sends `g(q)`
    /// of the measured state as the feed-forward the rate limiter passes; the law's
    /// correction to it is part of the control torque and rate limited with it.
    pub own_gravity: bool,
    /// Robot frame of the instrument tip (re-basing the reference at activation).
    pub tip_frame: FrameId,
    /// What the divergence monitor watches of this mechanism.
    pub watch: Watch,
}

impl Prepared {
    /// Builds the controller for `mechanism` with `gains` running `law` (off the RT thread:
    /// allocates). `send_gravity`: the daemon adds `g(q)` to what it sends (false when the
    /// robot compensates gravity itself).
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        model: &Model,
        mechanism: Arc<Mechanism>,
        gains: &GainSet,
        law: Law,
        send_gravity: bool,
        kind: SwapKind,
        mechanism_id: u64,
        gain_set_id: u64,
    ) -> Result<Self, PrepareError> {
        let tip_name = &mechanism.config().parameters.tip_frame;
        let tip_frame = model
            .frame_id(tip_name)
            .ok_or_else(|| PrepareError::TipFrame(tip_name.clone()))?;
        let gravity_compensation = mechanism.gravity_compensation() && send_gravity;
        let own_gravity = gravity_compensation
            && law.kind == trocar_mechanism::LawKind::Implicit
            && law.delay_samples > 0;
        let watch = Watch::of(&mechanism, model);
        // Otherwise the same mechanism without its own `g(q)`: the step computes gravity
        // once per tick for the hold torque and every controller it blends.
        let torque_only = if mechanism.gravity_compensation() && !own_gravity {
            let mut cfg = mechanism.config().clone();
            cfg.gravity_compensation = false;
            Arc::new(Mechanism::from_config(
                &cfg,
                mechanism.robot().clone(),
                mechanism.source(),
            )?)
        } else {
            mechanism
        };
        let controller = Controller::with_law(torque_only, gains, law)?;
        Ok(Self {
            kind,
            mechanism_id,
            gain_set_id,
            controller,
            gravity_compensation,
            own_gravity,
            tip_frame,
            watch,
        })
    }
}

/// Settings of the RT algorithm, fixed at start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct StepConfig {
    /// Robot joints.
    pub n: usize,
    /// Expected plant period, ns.
    pub period_ns: u64,
    /// Blend time of swaps, arming and disarming, s.
    pub ramp_s: f64,
    /// Hold damping per joint, N·m·s/rad.
    pub hold_damping: [f64; MAX_JOINTS],
    /// Hold stiffness per joint about the pose where the hold began, N·m/rad.
    pub hold_stiffness: [f64; MAX_JOINTS],
    /// Largest deflection of the hold spring, rad (the pose is dragged beyond it).
    pub hold_max_offset: f64,
    /// Add `g(q)` to the hold torque.
    pub hold_gravity: bool,
    /// Oldest acceptable sample, ns.
    pub max_state_age_ns: u64,
    /// Fresh samples needed to leave a hold.
    pub recover_after: u32,
    /// Largest acceptable `seq` jump (samples skipped).
    pub max_seq_gap: u64,
    /// Consecutive controller errors that fault.
    pub fault_after_errors: u32,
    /// Send `FLAG_RECOVER` to a faulted plant.
    pub auto_recover: bool,
    /// Start armed.
    pub arm_on_start: bool,
    /// Initial reference.
    pub reference: ReferenceConfig,
    /// Reference blend time, s.
    pub transition_s: f64,
    /// Largest mean speed of a point move, m/s.
    pub max_speed: f64,
    /// The passivity tank.
    pub tank: TankSection,
    /// The divergence monitor.
    pub monitor: MonitorSection,
}

impl StepConfig {
    /// From the daemon configuration for a robot of `n` joints (`hold_damping` expanded).
    pub fn from_config(cfg: &DaemonConfig, n: usize) -> Result<Self, crate::config::ConfigError> {
        let damping = cfg.hold_damping(n)?;
        let mut hold_damping = [0.0; MAX_JOINTS];
        for (d, v) in hold_damping.iter_mut().zip(&damping) {
            *d = *v;
        }
        let stiffness = cfg.hold_stiffness(n)?;
        let mut hold_stiffness = [0.0; MAX_JOINTS];
        for (k, v) in hold_stiffness.iter_mut().zip(&stiffness) {
            *k = *v;
        }
        Ok(Self {
            n,
            period_ns: cfg.period_ns(),
            ramp_s: cfg.limits.ramp_s,
            hold_damping,
            hold_stiffness,
            hold_max_offset: cfg.hold.max_offset,
            hold_gravity: cfg.hold.gravity_compensation && cfg.sends_gravity(),
            max_state_age_ns: (cfg.timing.max_state_age_ms * 1e6) as u64,
            recover_after: cfg.timing.recover_after,
            max_seq_gap: cfg.timing.max_seq_gap,
            fault_after_errors: cfg.timing.fault_after_errors,
            auto_recover: cfg.plant.auto_recover,
            arm_on_start: cfg.controller.arm_on_start,
            reference: cfg.reference.trajectory(),
            transition_s: cfg.reference.transition_s,
            max_speed: cfg.reference.max_speed,
            tank: cfg.tank,
            monitor: cfg.monitor.clone(),
        })
    }
}

/// The non-RT ends of the channels to the RT thread.
#[derive(Debug)]
pub struct ControlChannels {
    /// Sends prepared controllers, collects retired ones.
    pub preparer: Preparer<Prepared>,
    /// Commands to the RT thread.
    pub commands: Producer<RtCommand>,
    /// Reports from the RT thread.
    pub reports: Consumer<RtReport>,
}

/// The RT ends of the channels.
#[derive(Debug)]
pub struct StepChannels {
    /// Takes prepared controllers, retires old ones.
    pub applier: Applier<Prepared>,
    /// Commands from the non-RT thread.
    pub commands: Consumer<RtCommand>,
    /// Reports to the non-RT thread (dropped and counted when full).
    pub reports: Producer<RtReport>,
}

/// Creates the channels between the non-RT and the RT thread (allocates; call at start-up).
pub fn channels() -> (ControlChannels, StepChannels) {
    let (preparer, applier) = handover(1);
    let (cmd_tx, cmd_rx) = RingBuffer::new(64);
    let (rep_tx, rep_rx) = RingBuffer::new(1024);
    (
        ControlChannels {
            preparer,
            commands: cmd_tx,
            reports: rep_rx,
        },
        StepChannels {
            applier,
            commands: cmd_rx,
            reports: rep_tx,
        },
    )
}
