//! A scripted plant for fault injection: the test process itself publishes `JointState`
//! samples on the plant's services (through `trocar_sim_plant::ports::PlantPorts`, the
//! same ports `trocar-sim` uses), integrates the real rigid-body plant with the answers,
//! and can corrupt, repeat, reorder, age or drop samples on the way. Lockstep: every
//! published sample waits for its answer (or a timeout).
//!
//! [`SafetyCheck`] verifies independently of the daemon what reached the robot: every
//! published torque is finite and within the URDF effort limits, and its controller part
//! (`tau - g(q)`) changes by at most `rate_limit * dt` per tick.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use trocar_dynamics::{Data, Model};
use trocar_protocol::{JointState, Telemetry, TorqueCommand, monotonic_ns};
use trocar_sim_plant::plant::{Plant, PlantConfig};
use trocar_sim_plant::ports::PlantPorts;

use crate::{TelemetryLog, centre_pose, workspace};

/// The plant side of the protocol, driven step by step by a test.
#[derive(Debug)]
pub struct ScriptedPlant {
    ports: PlantPorts,
    plant: Plant,
    /// Plant step, ns.
    pub period_ns: u64,
    /// `seq` of the next state.
    pub seq: u64,
    tau: Vec<f64>,
    /// Every torque command received, in order.
    pub received: Vec<TorqueCommand>,
    /// Samples published.
    pub published: u64,
}

impl ScriptedPlant {
    /// Opens the plant's services under `prefix`; the robot starts at rest at the centre
    /// pose; `rate_hz` sets `period_ns`.
    pub fn new(prefix: &str, rate_hz: f64) -> anyhow::Result<Self> {
        let model = Model::from_urdf_file(workspace().join("models/panda_instrument.urdf"))?;
        let mut plant = Plant::new(model, PlantConfig::default())?;
        let q0 = centre_pose();
        plant.reset(&q0, &vec![0.0; q0.len()])?;
        let tau = plant.gravity_torques().to_vec();
        Ok(Self {
            ports: PlantPorts::open(prefix).context("open the plant's services")?,
            plant,
            period_ns: (1e9 / rate_hz).round() as u64,
            seq: 0,
            tau,
            received: Vec::new(),
            published: 0,
        })
    }

    /// Joint positions of the true plant state, rad.
    pub fn q(&self) -> &[f64] {
        self.plant.q()
    }

    /// The true state as the next sample (`seq`, now, plant time, lockstep flag).
    pub fn state(&self) -> JointState {
        let mut s = JointState::zeroed();
        s.seq = self.seq;
        s.t_ns = monotonic_ns();
        s.sim_t_ns = self.seq * self.period_ns;
        s.period_ns = self.period_ns;
        s.flags = JointState::FLAG_LOCKSTEP;
        let _ = s.set_joints(self.plant.q(), self.plant.qd(), self.plant.applied_torque());
        s
    }

    /// Publishes `s` as it is (any content).
    pub fn publish(&mut self, s: &JointState) -> anyhow::Result<()> {
        self.ports.publish_state(s)?;
        self.published += 1;
        Ok(())
    }

    /// Waits up to `timeout` for an answer to `seq`; every command received is recorded.
    pub fn await_answer(
        &mut self,
        seq: u64,
        timeout: Duration,
    ) -> anyhow::Result<Option<TorqueCommand>> {
        let end = Instant::now() + timeout;
        let mut last_update = Instant::now();
        loop {
            while let Some(c) = self.ports.receive_torque()? {
                self.received.push(c);
                if c.seq == seq {
                    return Ok(Some(c));
                }
            }
            let now = Instant::now();
            if now >= end {
                return Ok(None);
            }
            if now - last_update > Duration::from_millis(10) {
                // A daemon that subscribed late gets the pending sample from the history.
                self.ports.update_connections()?;
                last_update = now;
            }
            self.ports
                .wait_torque_ready((end - now).min(Duration::from_millis(5)))?;
        }
    }

    /// Publishes `s` and waits up to `timeout` for its answer.
    pub fn exchange(
        &mut self,
        s: &JointState,
        timeout: Duration,
    ) -> anyhow::Result<Option<TorqueCommand>> {
        self.publish(s)?;
        self.await_answer(s.seq, timeout)
    }

    /// Integrates one step with `tau` (N·m; `None`: the last applied torque) and moves to
    /// the next `seq`.
    pub fn advance(&mut self, tau: Option<&[f64]>) -> anyhow::Result<()> {
        if let Some(t) = tau {
            let n = self.tau.len();
            self.tau.copy_from_slice(&t[..n]);
        }
        self.plant
            .step(&self.tau, self.period_ns as f64 * 1e-9, &[])?;
        self.seq += 1;
        Ok(())
    }

    /// One normal lockstep step: publish the true state, wait for the answer (fails after
    /// `timeout`), integrate with it.
    pub fn step(&mut self, timeout: Duration) -> anyhow::Result<TorqueCommand> {
        let s = self.state();
        let Some(c) = self.exchange(&s, timeout)? else {
            bail!("no answer to seq {} within {timeout:?}", s.seq);
        };
        let tau = c.tau().context("answer")?.to_vec();
        self.advance(Some(&tau))?;
        Ok(c)
    }

    /// One step whose published sample is `edit`ed first; integrates with the answer if
    /// one came within `timeout` (else with the last torque). Returns the answer.
    pub fn step_edited(
        &mut self,
        timeout: Duration,
        edit: impl FnOnce(&mut JointState),
    ) -> anyhow::Result<Option<TorqueCommand>> {
        let mut s = self.state();
        edit(&mut s);
        let answer = self.exchange(&s, timeout)?;
        let tau = answer.and_then(|c| c.tau().ok().map(<[f64]>::to_vec));
        self.advance(tau.as_deref())?;
        Ok(answer)
    }

    /// Normal steps until a telemetry sample satisfies `pred` (drained from `log` after
    /// every step), at most `max_steps`.
    pub fn run_until(
        &mut self,
        log: &mut TelemetryLog,
        max_steps: u64,
        what: &str,
        mut pred: impl FnMut(&Telemetry) -> bool,
    ) -> anyhow::Result<()> {
        let mut checked = log.samples.len();
        for i in 0..max_steps {
            let timeout = if i == 0 && self.published == 0 {
                Duration::from_secs(60)
            } else {
                Duration::from_secs(5)
            };
            self.step(timeout)?;
            log.drain()?;
            while checked < log.samples.len() {
                if pred(&log.samples[checked]) {
                    return Ok(());
                }
                checked += 1;
            }
        }
        bail!("telemetry never showed {what} within {max_steps} steps")
    }

    /// `n` normal steps.
    pub fn run(&mut self, n: u64) -> anyhow::Result<()> {
        for _ in 0..n {
            self.step(Duration::from_secs(5))?;
        }
        Ok(())
    }
}

/// What [`SafetyCheck::check`] looked at.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SafetyReport {
    /// Telemetry samples checked against the effort limits.
    pub samples: usize,
    /// Consecutive tick pairs checked against the rate limit.
    pub pairs: usize,
    /// Largest `|tau_j| / effort_j`.
    pub worst_effort_ratio: f64,
    /// Largest controller-torque step divided by the allowed step.
    pub worst_rate_ratio: f64,
}

/// Independent check of published torques against the effort and rate limits.
#[derive(Debug)]
pub struct SafetyCheck {
    model: Model,
    data: Data,
    effort: Vec<f64>,
    /// Rate limit, N·m/s.
    pub rate_limit: f64,
    /// Nominal period, s.
    pub period_s: f64,
}

impl SafetyCheck {
    /// For the Panda + instrument model, `rate_limit` N·m/s and the plant at `rate_hz`.
    pub fn new(rate_limit: f64, rate_hz: f64) -> anyhow::Result<Self> {
        let model = Model::from_urdf_file(workspace().join("models/panda_instrument.urdf"))?;
        let data = Data::new(&model);
        let effort = model.effort_limits().iter().copied().collect();
        Ok(Self {
            model,
            data,
            effort,
            rate_limit,
            period_s: 1.0 / rate_hz,
        })
    }

    fn gravity(&mut self, q: &[f64]) -> Vec<f64> {
        trocar_dynamics::gravity_torques(&self.model, &mut self.data, q)
            .iter()
            .copied()
            .collect()
    }

    /// Checks torque commands as the robot got them: finite, `n` joints, within the
    /// effort limits; returns how many.
    pub fn check_commands(&self, cmds: &[TorqueCommand]) -> anyhow::Result<usize> {
        for c in cmds {
            let tau = c.tau().context("torque command")?;
            if tau.len() != self.effort.len() {
                bail!("command for seq {} has {} joints", c.seq, tau.len());
            }
            for (j, (x, e)) in tau.iter().zip(&self.effort).enumerate() {
                if !x.is_finite() || x.abs() > *e + 1e-9 {
                    bail!(
                        "command for seq {}: joint {j} torque {x} outside ±{e}",
                        c.seq
                    );
                }
            }
        }
        Ok(cmds.len())
    }

    /// Checks every sample: `tau` finite and `|tau_j| <= effort_j`; for consecutive ticks
    /// `|tau - clamp(c_prev + g(q))| <= rate_limit * dt` (`c_prev = tau_prev - g(q_prev)`
    /// the previous controller torque, clamp to the effort limits), with `dt` the nominal period times the
    /// `plant_seq` advance (at least 1). `g` is taken at the sample's `q`, or at the last
    /// finite `q` when the sample's is not finite. Pairs across a plant restart (`seq`
    /// back, newer state time) or a plant fault (the limiter restarts from the hold
    /// torque by design) are not rate checked. Fails naming the tick and joint.
    pub fn check(&mut self, samples: &[Telemetry]) -> anyhow::Result<SafetyReport> {
        let mut r = SafetyReport::default();
        let mut last_q: Option<Vec<f64>> = None;
        let mut prev: Option<(&Telemetry, Vec<f64>)> = None;
        for t in samples {
            let tau = t.tau().context("telemetry tau")?;
            let q = t.q().context("telemetry q")?;
            for (j, (x, e)) in tau.iter().zip(&self.effort).enumerate() {
                if !x.is_finite() || x.abs() > *e + 1e-9 {
                    bail!(
                        "tick {} (plant seq {}): joint {j} torque {x} outside ±{e}",
                        t.tick,
                        t.plant_seq
                    );
                }
                r.worst_effort_ratio = r.worst_effort_ratio.max(x.abs() / e);
            }
            r.samples += 1;
            if q.iter().all(|x| x.is_finite()) {
                last_q = Some(q.to_vec());
            }
            let Some(qg) = last_q.clone() else {
                prev = None;
                continue;
            };
            let g = self.gravity(&qg);
            let control: Vec<f64> = tau.iter().zip(&g).map(|(a, b)| a - b).collect();
            if let Some((p, pc)) = &prev {
                let restart = t.plant_seq < p.plant_seq && t.t_state_ns > p.t_state_ns;
                let fault =
                    t.has(Telemetry::FLAG_PLANT_FAULT) || p.has(Telemetry::FLAG_PLANT_FAULT);
                if t.tick == p.tick + 1 && !restart && !fault {
                    let steps = t.plant_seq.saturating_sub(p.plant_seq).max(1) as f64;
                    let allowed = self.rate_limit * self.period_s * steps;
                    for (j, (pcj, (x, (gj, e)))) in pc
                        .iter()
                        .zip(tau.iter().zip(g.iter().zip(&self.effort)))
                        .enumerate()
                    {
                        // Against the previous controller torque with this tick's
                        // feed-forward, clamped as the stage clamps (1-Lipschitz).
                        let held = (pcj + gj).clamp(-e, *e);
                        let d = (x - held).abs();
                        if d > allowed + 1e-9 {
                            bail!(
                                "tick {} (plant seq {} after {}): joint {j} controller torque moved {d} N·m, rate limit allows {allowed}",
                                t.tick,
                                t.plant_seq,
                                p.plant_seq
                            );
                        }
                        r.worst_rate_ratio = r.worst_rate_ratio.max(d / allowed);
                    }
                    r.pairs += 1;
                }
            }
            prev = Some((t, control));
        }
        Ok(r)
    }
}
