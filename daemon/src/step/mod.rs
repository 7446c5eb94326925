//! The RT algorithm, separate from the loop that runs it: [`ControlStep::tick`] turns one
//! joint state into one torque command and one telemetry sample (read → update → write,
//! with the period measured from the plant's clock), without IPC, allocation, locks, logs
//! or file I/O, so that it can be driven by the real loop and by tests alike.
//!
//! A tick is a sequence of stages, each a small unit of its own:
//!
//! | stage | unit | what |
//! |---|---|---|
//! | 1 intake | [`intake`] | judge the sample: finite, plant not faulted, period equal to the configured rate, `seq` and `t_ns` increasing, stamped within `max_state_age` of now (neither older nor ahead), gap not too large; measure `dt` |
//! | 2 commands | [`transitions`] | apply arm, disarm, clear fault, stop, reference from the non-RT thread |
//! | 3 lifecycle | [`transitions`] | move the lifecycle; entering `running` re-initialises the controller from the robot state (springs relaxed, reference re-based at the tip) and blends from the hold torque |
//! | 4 swap | [`sources`] | at the tick boundary take a prepared controller: activated at the current state and blended in over `ramp_s` while the old one keeps running, then the old one is retired to the non-RT thread |
//! | 5 sources | [`sources`] | `g(q)` once for everyone, the hold torque `g(q) − K sat(q̂ − q_h) − D v̂` (spring-damper about the pose where the hold began, at the state extrapolated to the middle of the period the answer acts over), tick the active (and previous) controller |
//! | 6 blend | [`sources`] | quintic blend of two sources, control and feed-forward parts apart |
//! | 6a tank | [`guard`], [`tank`] | exact ZOH port energy, passivity defect, bounded tank; blends the command toward the hold damping when the tank would run dry |
//! | 6b monitor | [`guard`], [`monitor`] | divergence bounds (joint and virtual-joint speeds and range, RCM distance, stored energy, sustained safety limiting, energy the tank paid and the joint acceleration over short windows); a breach holds at once |
//! | 7 safety | [`crate::safety`] | rate limit, effort clamp, non-finite fallback to the damping brake; repeated controller errors fault |
//! | 8 publish | [`output`] | fill the command (same `seq`) and the telemetry sample |
//!
//! The controllers get, each tick, the control part of the torque sent to the plant
//! answering the previous sample ([`sources::TickInputs::tau_in_flight`]: what their law
//! predicts the robot with) and the reference at their law's lead. The run-time guard
//! (tank, monitor) sits between blend and safety, works on [`sources::Blended`] and moves
//! the lifecycle with
//! `enter_hold_now`.

mod guard;
mod intake;
mod monitor;
mod monitor_section;
mod output;
mod setup;
mod sources;
mod tank;
mod transitions;
mod window;

use std::sync::Arc;
use std::sync::atomic::Ordering;

use nalgebra::Vector3;
use trocar_dynamics::{Data, Model};
use trocar_mechanism::Controller;
use trocar_protocol::{JointState, MAX_JOINTS, Telemetry, TorqueCommand};

use crate::config::ReferenceConfig;
use crate::lifecycle::{HoldReason, Lifecycle};
use crate::reference::ReferenceGenerator;
use crate::safety::{SafetyError, SafetyFlags, SafetyLimits, SafetyStage};
use crate::shared::{RtReport, RtShared};
pub use monitor::{Breach, MonitorBounds, MonitorConfigError, Watch};
pub use monitor_section::MonitorSection;
pub use setup::{ControlChannels, PrepareError, Prepared, StepChannels, StepConfig, channels};
pub use tank::{MAX_PORT_DELAY, TankConfigError, TankSection};

use intake::{Sample, SampleIntake};
use monitor::Monitor;
use sources::{Blended, HoldSpring, HoldState, Mix, Source, Sources, SwapOutcome, TickInputs};
use tank::{Tank, TankTick};

/// The RT algorithm: one instance per daemon, all buffers preallocated in [`Self::new`].
#[derive(Debug)]
pub struct ControlStep {
    cfg: StepConfig,
    model: Arc<Model>,
    data: Data,
    ch: StepChannels,
    shared: Arc<RtShared>,
    intake: SampleIntake,
    sources: Sources,
    safety: SafetyStage,
    lifecycle: Lifecycle,
    hold_reason: HoldReason,
    armed: bool,
    stopped: bool,
    recover_once: bool,
    recover_reported: bool,
    errors_in_row: u32,
    reference: ReferenceGenerator,
    target: ReferenceConfig,
    reference_now: Vector3<f64>,
    /// Controller time, s.
    t: f64,
    tick: u64,
    /// `g(q)` of this tick, N·m (zeros when no source wants it).
    gravity: [f64; MAX_JOINTS],
    /// Torque after the safety stage, N·m: until the safety stage of a tick runs, the
    /// previous answer (in flight at the plant); after it, this tick's answer.
    tau: [f64; MAX_JOINTS],
    /// Feed-forward `g(q)` sent within `tau`, N·m (its control part is `tau - this`).
    tau_feedforward: [f64; MAX_JOINTS],
    /// The passivity tank.
    tank: Tank,
    /// What the tank did this tick.
    tank_tick: TankTick,
    /// The divergence monitor.
    monitor: Monitor,
    /// The breach found this tick, if any.
    breach: Option<Breach>,
    /// The safety stage changed the previous tick's torque.
    last_limited: bool,
    /// The previous sample carried `FLAG_FAULT`.
    plant_faulted: bool,
    /// The tank's running dry was reported since the loop last entered `running`.
    tank_drained_reported: bool,
}

impl ControlStep {
    /// An RT algorithm for `model` (its URDF effort limits are enforced) with the torque
    /// rate limit `rate_limit` (N·m/s). Starts in `waiting_for_plant` with no controller:
    /// the first one arrives through the handover like every later one.
    pub fn new(
        cfg: StepConfig,
        model: Arc<Model>,
        rate_limit: f64,
        ch: StepChannels,
        shared: Arc<RtShared>,
    ) -> Result<Self, SafetyError> {
        let effort: Vec<f64> = model.effort_limits().iter().copied().collect();
        let limits = SafetyLimits::new(&effort, rate_limit)?;
        let data = Data::new(&model);
        let reference = ReferenceGenerator::start(
            cfg.reference,
            0.0,
            Vector3::zeros(),
            cfg.transition_s,
            cfg.max_speed,
        );
        let tank = Tank::new(cfg.tank, cfg.n);
        let monitor = Monitor::new(cfg.monitor.clone());
        let step = Self {
            tank_tick: TankTick {
                level: tank.level(),
                defect: 0.0,
                scale: 1.0,
                damping_scale: 1.0,
                acting: false,
            },
            tank,
            monitor,
            breach: None,
            last_limited: false,
            plant_faulted: false,
            tank_drained_reported: false,
            intake: SampleIntake::new(cfg.n, cfg.period_ns, cfg.max_state_age_ns, cfg.max_seq_gap),
            armed: cfg.arm_on_start,
            target: cfg.reference,
            cfg,
            model,
            data,
            ch,
            shared,
            sources: Sources::new(),
            safety: SafetyStage::new(limits),
            lifecycle: Lifecycle::WaitingForPlant,
            hold_reason: HoldReason::NoController,
            stopped: false,
            recover_once: false,
            recover_reported: false,
            errors_in_row: 0,
            reference,
            reference_now: Vector3::zeros(),
            t: 0.0,
            tick: 0,
            gravity: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            tau_feedforward: [0.0; MAX_JOINTS],
        };
        step.publish_shared();
        step.shared
            .lifecycle
            .store(step.lifecycle.as_u8(), Ordering::Release);
        Ok(step)
    }

    /// Current lifecycle.
    pub fn lifecycle(&self) -> Lifecycle {
        self.lifecycle
    }

    /// Why the daemon holds (`None` while running).
    pub fn hold_reason(&self) -> HoldReason {
        self.hold_reason
    }

    /// True once the stop ramp finished: the loop ends after the current tick.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// Ticks so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Samples skipped or waits that timed out.
    pub fn misses(&self) -> u64 {
        self.intake.misses
    }

    /// Samples ignored as malformed (bad version or joint count).
    pub fn invalid_samples(&self) -> u64 {
        self.intake.invalid
    }

    /// Controller time, s (sum of the measured periods of fresh samples).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Active (mechanism id, gain-set id), zeros when none.
    pub fn active_ids(&self) -> (u64, u64) {
        self.sources.active_ids()
    }

    /// Reference position at the last tick, m.
    pub fn reference_position(&self) -> Vector3<f64> {
        self.reference_now
    }

    /// The active controller (for inspection in tests).
    pub fn active_controller(&self) -> Option<&Controller> {
        self.sources.active.as_ref().map(|a| &a.controller)
    }

    /// One tick: judges `state`, received at `now_ns` (ns, `CLOCK_MONOTONIC`), and fills
    /// `cmd` (the answer, same `seq`) and `tel`. Returns false (and fills nothing) for a
    /// malformed sample, which is not answered. `cmd.t_ns`, `tel.t_compute_ns`,
    /// `tel.t_publish_ns` and `tel.compute_ns` are left to the caller.
    pub fn tick(
        &mut self,
        state: &JointState,
        now_ns: u64,
        cmd: &mut TorqueCommand,
        tel: &mut Telemetry,
    ) -> bool {
        // 1. Sample intake and judgement.
        let Some(sample) = self.intake.judge(state, now_ns) else {
            return false;
        };
        self.t += sample.elapsed;
        if sample.problem != HoldReason::BadState {
            self.shared.plant_seen.store(true, Ordering::Relaxed);
        }
        let n = self.cfg.n;
        let (q, qd) = (&sample.q[..n], &sample.qd[..n]);

        // 2–3. Commands, lifecycle transitions.
        self.apply_commands(sample.seq);
        self.transition(&sample);

        // 4. Swap at the tick boundary.
        let mut flags = 0u32;
        if self.swap(q, qd, sample.seq) {
            flags |= Telemetry::FLAG_SWAPPED;
        }

        // 5. Sources: g(q) once, the hold torque, the controllers.
        let hold = self.hold_torque(&sample);
        let mix = self
            .sources
            .mix(self.lifecycle.commands_controller(), self.t);
        flags |= self.tick_controllers(&sample, mix);

        // 6. Blend.
        let mut blended = self.sources.blend(mix, n);
        if let Some(b) = self.sources.finish_blend(&mut self.ch.applier, self.t)
            && b.to == Source::Hold
            && self.lifecycle == Lifecycle::Stopping
        {
            self.stopped = true;
        }

        // 6a–6b. Run-time guard: the passivity tank may blend the command toward its
        // dissipative part; a monitor breach holds now (this tick answers with the hold).
        flags |= self.guard(&sample, &mut blended, &hold, mix);

        // 7. Safety stage; repeated controller errors fault.
        flags |= self.apply_safety(&blended, &hold, sample.dt);
        self.last_limited = flags & Telemetry::FLAG_SAFETY_LIMITED != 0;
        self.record_sent(&blended);
        if self.errors_in_row >= self.cfg.fault_after_errors && self.lifecycle != Lifecycle::Faulted
        {
            self.enter_hold_now(Lifecycle::Faulted, HoldReason::ControllerError, sample.seq);
        }
        flags |= self.sample_flags(&sample);

        // 8. Publish: the answer, telemetry, the shared state.
        self.answer(&sample, cmd);
        self.fill_telemetry(&sample, state, now_ns, &blended, mix, flags, tel);
        self.end_tick(q, flags, sample.seq);
        true
    }

    /// Computes `g(q)` once for every source and the hold torque of this tick (gravity,
    /// the hold spring about the pose the hold began at, damping, both half a period after
    /// the answer reaches the plant, by the measured acceleration); a restarted or faulted
    /// plant forgets that pose and the safety stage's torque history.
    fn hold_torque(&mut self, sample: &Sample) -> [f64; MAX_JOINTS] {
        let n = self.cfg.n;
        let (q, qd) = (&sample.q[..n], &sample.qd[..n]);
        self.compute_gravity(q);
        let gravity = self.cfg.hold_gravity.then_some(&self.gravity[..n]);
        let restarted = sample.restart || sample.problem == HoldReason::PlantFault;
        if restarted {
            // The plant restarted or brakes: the pose the hold began at means nothing.
            self.sources.forget_hold_pose();
        }
        // Ahead to the middle of the period the answer acts over (the plant's timing, the
        // tank's `port_delay`).
        let lead_ticks = f64::from(self.cfg.tank.port_delay) + 0.5;
        let spring = HoldSpring {
            stiffness: &self.cfg.hold_stiffness[..n],
            damping: &self.cfg.hold_damping[..n],
            max_offset: self.cfg.hold_max_offset,
            lead_s: lead_ticks * sample.dt,
        };
        let state = HoldState {
            q,
            qd,
            elapsed: sample.elapsed,
            fresh: sample.fresh() && !restarted,
        };
        // The hold pose follows the robot while the hold commands nothing.
        let follow = self.lifecycle == Lifecycle::Running && !self.sources.blend_uses_hold();
        let hold = self.sources.set_hold(gravity, &spring, &state, follow);
        if restarted {
            // Our torque history means nothing to the plant either.
            self.safety.reset_to(&hold[..n]);
        }
        hold
    }

    /// Takes a prepared controller at this tick boundary, if one waits and may be taken;
    /// true if one was swapped in.
    fn swap(&mut self, q: &[f64], qd: &[f64], plant_seq: u64) -> bool {
        if self.lifecycle == Lifecycle::Stopping {
            return false;
        }
        let running = self.lifecycle == Lifecycle::Running;
        let r = self.reference;
        let (t, ramp) = (self.t, self.cfg.ramp_s);
        let period = self.cfg.period_ns as f64 * 1e-9;
        match self
            .sources
            .swap(&mut self.ch.applier, running, q, qd, &r, t, period, ramp)
        {
            SwapOutcome::None => false,
            SwapOutcome::Failed { ids, error } => {
                self.report(RtReport::SwapFailed {
                    mechanism_id: ids.0,
                    gain_set_id: ids.1,
                    error,
                });
                false
            }
            SwapOutcome::Swapped { kind, ids, old } => {
                self.report(RtReport::Swapped {
                    kind,
                    mechanism_id: ids.0,
                    gain_set_id: ids.1,
                    old_mechanism_id: old.0,
                    old_gain_set_id: old.1,
                    plant_seq,
                });
                true
            }
        }
    }

    /// `g(q)` into `self.gravity`, once, if the hold torque or a controller wants it.
    fn compute_gravity(&mut self, q: &[f64]) {
        if self.cfg.hold_gravity || self.sources.want_gravity() {
            let g = trocar_dynamics::gravity_torques(&self.model, &mut self.data, q);
            self.gravity[..q.len()].copy_from_slice(&g.as_slice()[..q.len()]);
        } else {
            self.gravity = [0.0; MAX_JOINTS];
        }
    }

    /// Ticks the controllers `mix` uses; counts an error (that source then contributed the
    /// hold torque) and returns the telemetry flags it raises.
    fn tick_controllers(&mut self, sample: &Sample, mix: Mix) -> u32 {
        if !mix.ticks_controller() {
            return 0;
        }
        let n = self.cfg.n;
        let reference = self.reference;
        let mut in_flight = [0.0; MAX_JOINTS];
        for (f, (t, g)) in in_flight
            .iter_mut()
            .zip(self.tau.iter().zip(&self.tau_feedforward))
        {
            *f = t - g;
        }
        let inputs = TickInputs {
            q: &sample.q[..n],
            qd: &sample.qd[..n],
            gravity: &self.gravity[..n],
            tau_in_flight: &in_flight[..n],
            tau_sent: &self.tau[..n],
            reference: &reference,
            t: self.t,
            dt: sample.dt,
        };
        match self.sources.tick(mix, &inputs) {
            None => {
                self.errors_in_row = 0;
                0
            }
            Some(error) => {
                self.errors_in_row += 1;
                self.shared
                    .controller_errors
                    .fetch_add(1, Ordering::Relaxed);
                self.report(RtReport::ControllerError {
                    error,
                    plant_seq: sample.seq,
                });
                Telemetry::FLAG_NON_FINITE
            }
        }
    }

    /// The telemetry flags the sample's judgement raises (stale, plant fault); counts a
    /// plant fault once per fault episode.
    fn sample_flags(&mut self, sample: &Sample) -> u32 {
        let mut flags = 0;
        if !sample.fresh() {
            flags |= Telemetry::FLAG_STALE_STATE;
        }
        let plant_fault = sample.problem == HoldReason::PlantFault;
        if plant_fault {
            flags |= Telemetry::FLAG_PLANT_FAULT;
            if !self.plant_faulted {
                self.shared.plant_faults.fetch_add(1, Ordering::Relaxed);
            }
        }
        if sample.problem != HoldReason::BadState {
            self.plant_faulted = plant_fault;
        }
        flags
    }

    /// Passes the blended command through the safety stage into `self.tau` (`hold`: the
    /// hold torque's control part, the fallback); returns the telemetry flags it raises.
    fn apply_safety(&mut self, blended: &Blended, hold: &[f64; MAX_JOINTS], dt: f64) -> u32 {
        let n = self.cfg.n;
        let sf = self.safety.apply(
            &blended.control[..n],
            &blended.feedforward[..n],
            &hold[..n],
            dt,
            &mut self.tau[..n],
        );
        self.tau_feedforward[..n].copy_from_slice(&blended.feedforward[..n]);
        let mut flags = 0;
        if sf.contains(SafetyFlags::NON_FINITE) {
            flags |= Telemetry::FLAG_NON_FINITE;
        }
        if sf.0 & (SafetyFlags::EFFORT_CLAMPED | SafetyFlags::RATE_LIMITED) != 0 {
            flags |= Telemetry::FLAG_SAFETY_LIMITED;
        }
        flags
    }

    /// Counts the tick and publishes the state the non-RT thread reads.
    fn end_tick(&mut self, q: &[f64], flags: u32, plant_seq: u64) {
        self.tick += 1;
        self.reference_now = self.reference.sample(self.t).position;
        let r = self.reference_now;
        self.shared.store_state(q, &[r.x, r.y, r.z]);
        self.shared.flags.store(flags, Ordering::Relaxed);
        self.publish_shared();
        if self.stopped {
            self.report(RtReport::Stopped { plant_seq });
        }
    }

    /// No sample arrived within the stale timeout: hold (nothing can be answered), count a
    /// miss, apply commands and swaps that need no tick.
    pub fn on_timeout(&mut self) {
        self.on_silence(true);
    }

    /// No sample within the stale timeout. `plant_gone`: false for a lockstep plant that
    /// has been silent for less than [`crate::rt_loop::LOCKSTEP_STALE_AFTER_NS`] (it is
    /// the clock and waits for nobody: a pause is not a fault), so a running controller
    /// stays running and only commands are applied; true: as [`Self::on_timeout`].
    /// After the plant's final sample (`JointState::FLAG_FINAL`) the silence is the end of
    /// its run: hold at once with [`HoldReason::PlantEnded`], no miss counted.
    pub fn on_silence(&mut self, plant_gone: bool) {
        let seq = self.intake.last_seq();
        self.apply_commands(seq);
        let ended = self.intake.plant_ended();
        let plant_gone = plant_gone || ended;
        let reason = if ended {
            HoldReason::PlantEnded
        } else {
            HoldReason::NoSample
        };
        if !plant_gone && self.lifecycle == Lifecycle::Running {
            self.sources.retire_previous(&mut self.ch.applier);
            self.publish_shared();
            return;
        }
        // A miss is a tick the running loop should have made; waiting for a plant that has
        // not started (or has gone) is not one.
        if self.lifecycle == Lifecycle::Running && !ended {
            self.intake.misses += 1;
        }
        self.intake.fresh_run = 0;
        match self.lifecycle {
            Lifecycle::Running => self.enter_hold_now(Lifecycle::SafeHold, reason, seq),
            Lifecycle::Stopping => {
                // No plant to ramp on: stop now.
                self.sources.blend = None;
                self.sources.retire_previous(&mut self.ch.applier);
                self.stopped = true;
            }
            Lifecycle::SafeHold => {
                if self.sources.blend.is_some() {
                    self.sources.blend = None;
                    self.sources.retire_previous(&mut self.ch.applier);
                }
                self.set_lifecycle(Lifecycle::SafeHold, reason, seq);
            }
            _ => {}
        }
        let zeros = [0.0; MAX_JOINTS];
        let n = self.cfg.n;
        if self.lifecycle != Lifecycle::Running {
            self.swap(&zeros[..n], &zeros[..n], seq);
        }
        self.sources.retire_previous(&mut self.ch.applier);
        self.publish_shared();
        if self.stopped {
            self.report(RtReport::Stopped { plant_seq: seq });
        }
    }

    fn publish_shared(&self) {
        let s = &self.shared;
        let (m, g) = self.active_ids();
        s.tick.store(self.tick, Ordering::Relaxed);
        s.misses.store(self.intake.misses, Ordering::Relaxed);
        s.plant_seq.store(self.intake.last_seq(), Ordering::Relaxed);
        s.mechanism_id.store(m, Ordering::Relaxed);
        s.gain_set_id.store(g, Ordering::Relaxed);
        s.armed.store(self.armed, Ordering::Relaxed);
    }
}
