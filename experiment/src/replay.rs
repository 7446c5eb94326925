//! In-process replay of a daemon run's [`Schedule`]: the same plant (a [`PlantSpec`], e.g.
//! `deploy/sim.toml`'s ideal rigid body and body wall, RK4 every `max_substep`), the same
//! start pose, reference, mechanisms and gain sets swapped at the plant times the daemon
//! applied them, with the daemon's start and swap handling, and its figures over the
//! aligned windows ([`crate::schedule::WindowBook`]).
//!
//! What is replayed of the daemon (`daemon/src/step/`):
//! * before the first segment the hold torque `g(q) − K sat(q − q_h) − D q̇` about the start
//!   pose; at the first segment's start the controller is activated at the plant state with
//!   the reference re-based at the tip (the eight, phase origin there, blended in over
//!   `transition_s`), and blended in from the hold over `ramp_s` (quintic);
//! * at each later start the new controller is activated at the plant state and the
//!   reference sampled at its law's lead (a new mechanism starts relaxed), the previous one
//!   keeps ticking, and the torque is blended from it to the new one over `ramp_s`;
//! * every controller runs without its own `g(q)`; `g(q)` of the measured state is added
//!   to the blended control part (as the daemon's step does), and each controller is told
//!   the control part sent before it (the torque in flight).
//!
//! [`ControlMode::Continuous`] ticks the controllers (the paper's explicit law) at every
//! plant sub-step; [`ControlMode::Sampled`] at the given rate with zero-order hold (and one
//! sample of delay, the daemon's timing) under the given law, optionally with the daemon's
//! torque-rate limit on the control part. Not replayed: the passivity tank, the divergence
//! monitor and the safety stage's fallback (they do not act in a healthy run: the daemon's
//! report counts the ticks where they did).

use std::path::Path;
use std::sync::Arc;

use nalgebra::Vector3;
use serde::Serialize;
use trocar_dynamics::{self as dynamics, Data, Model};
use trocar_mechanism::safe_hold::{HoldSpring, HoldState, SafeHold};
use trocar_mechanism::{
    BlendedReference, Controller, Law, MAX_JOINTS, Mechanism, ReferencePath, smoothstep5,
};
use trocar_sim_plant::plant::{Plant, PlantError};

use crate::config::ControlMode;
use crate::error::ExperimentError;
use crate::plant::PlantSpec;
use crate::schedule::{Schedule, WindowBook, WindowFigures, build_segment};

/// The daemon's joint hold (`[hold]`), dims `nq`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoldSettings {
    /// `K`, N·m/rad.
    pub stiffness: Vec<f64>,
    /// `D`, N·m·s/rad.
    pub damping: Vec<f64>,
    /// Largest spring deflection, rad.
    pub max_offset: f64,
}

impl Default for HoldSettings {
    /// The daemon's `[hold]` defaults (`trocar_mechanism::safe_hold`).
    fn default() -> Self {
        use trocar_mechanism::safe_hold;
        HoldSettings {
            stiffness: safe_hold::DEFAULT_STIFFNESS.to_vec(),
            damping: safe_hold::DEFAULT_DAMPING.to_vec(),
            max_offset: safe_hold::DEFAULT_MAX_OFFSET,
        }
    }
}

/// How the schedule is replayed. Times in s.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplaySettings {
    /// Controller timing.
    pub control: ControlMode,
    /// Law of a sampled controller (its delay and period follow `control`); the continuous
    /// controller runs the paper's explicit law.
    pub law: Law,
    /// Largest plant RK4 step, s (the control period is split into equal sub-steps).
    pub max_substep: f64,
    /// Spacing of the figure samples, s (a whole number of sub-steps): the daemon's period,
    /// so both runs are scored at the same instants.
    pub figure_interval: f64,
    /// Blend of a swap and of the first activation, s (`[limits] ramp_s`; 0: none).
    pub ramp_s: f64,
    /// Start of each segment's figure window after the segment's start, s (the swap blend,
    /// `ramp_s`, unless a longer settling is asked for).
    pub window_after_s: f64,
    /// Blend of the reference into the eight, s (`[reference] transition_s`).
    pub transition_s: f64,
    /// `[reference] max_speed`, m/s.
    pub max_speed: f64,
    /// The joint hold before the first segment.
    pub hold: HoldSettings,
    /// Which gravity the controllers answer with. The feed-forward sent beside the
    /// control part is always `g(q)` of the measured state; as the daemon does by default,
    /// a controller whose law predicts the state (the implicit law with one sample of
    /// delay) computes its own `g` at the predicted midpoints of the period the answer
    /// acts over, and its correction to `g(q)` is part of its (rate-limited) control part.
    pub gravity: ReplayGravity,
    /// Torque-rate limit on the control part, N·m/s, sampled runs only (`[limits]
    /// rate_limit`; `None`: none).
    pub rate_limit: Option<f64>,
}

/// Source of the gravity feed-forward in a replay ([`ReplaySettings::gravity`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplayGravity {
    /// The daemon's rule: the controller's own `g` for the implicit law with one sample of
    /// delay (its correction to `g(q)` in the control part), `g(q)` of the measured state
    /// alone otherwise.
    #[default]
    AsDaemon,
    /// `g(q)` of the measured state beside every controller: one period late under one
    /// sample of delay (what that costs).
    Measured,
    /// Every controller's own `g` (the explicit law's at the measured state).
    Law,
}

impl Default for ReplaySettings {
    /// Continuous time, RK4 every 100 µs, figures every 1 ms, `config/trocard-1khz.toml`'s
    /// blend, transition and hold.
    fn default() -> Self {
        ReplaySettings {
            control: ControlMode::Continuous,
            law: Law::default(),
            max_substep: 1e-4,
            figure_interval: 1e-3,
            ramp_s: 0.2,
            window_after_s: 0.2,
            transition_s: 1.0,
            max_speed: 0.05,
            hold: HoldSettings::default(),
            gravity: ReplayGravity::AsDaemon,
            rate_limit: None,
        }
    }
}

/// What a replay measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayResult {
    /// The schedule replayed.
    pub schedule: Schedule,
    /// Controller timing and law, e.g. `"continuous (controller every plant sub-step)"`.
    pub control: String,
    /// The plant's label.
    pub plant: String,
    /// Plant RK4 step, s.
    pub plant_substep: f64,
    /// Controller period, s.
    pub control_period: f64,
    /// Spacing of the figure samples, s.
    pub figure_interval: f64,
    /// Plant times at which each segment's controller was activated, s.
    pub applied_at: Vec<f64>,
    /// Per-window figures.
    pub figures: Vec<WindowFigures>,
    /// Why the run ended early (`None`: it ran to the schedule's end).
    pub instability: Option<String>,
    /// Wall time of the run, s.
    pub wall_time: f64,
}

struct Slot {
    controller: Controller,
    /// Control part of the last tick's torque (beyond `g(q)` of the measured state), N·m.
    tau: [f64; MAX_JOINTS],
}

#[derive(Clone, Copy, PartialEq)]
enum Src {
    Hold,
    Active,
    Previous,
}

/// The same mechanism without its own `g(q)` (the daemon adds `g(q)` once per tick).
fn torque_only(mech: &Arc<Mechanism>) -> Result<Arc<Mechanism>, ExperimentError> {
    if !mech.gravity_compensation() {
        return Ok(mech.clone());
    }
    let mut cfg = mech.config().clone();
    cfg.gravity_compensation = false;
    Mechanism::from_config(&cfg, mech.robot().clone(), mech.source())
        .map(Arc::new)
        .map_err(|e| ExperimentError::Setup {
            what: format!("mechanism '{}' without gravity", mech.name()),
            message: e.to_string(),
        })
}

/// Replays `schedule` on `plant` from joint positions `q0` (rad, at rest); segment files
/// are taken relative to `dir`. `robot` is the controllers' model (the daemon's URDF).
pub fn replay(
    robot: &Arc<Model>,
    plant: &PlantSpec,
    q0: &[f64],
    schedule: &Schedule,
    dir: &Path,
    s: &ReplaySettings,
) -> Result<ReplayResult, ExperimentError> {
    let wall = std::time::Instant::now();
    schedule
        .validate("replay")
        .map_err(|e| ExperimentError::Start(e.to_string()))?;
    let nq = robot.nv();
    let config_err = |field: &'static str, value: f64| ExperimentError::Config {
        field,
        value,
        reason: "must be finite and > 0",
    };
    for (field, v) in [
        ("max_substep", s.max_substep),
        ("figure_interval", s.figure_interval),
        ("transition_s", s.transition_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(config_err(field, v));
        }
    }
    if !(s.ramp_s.is_finite() && s.ramp_s >= 0.0) {
        return Err(ExperimentError::Config {
            field: "ramp_s",
            value: s.ramp_s,
            reason: "must be finite and >= 0",
        });
    }
    if q0.len() != nq || plant.model.nv() != nq {
        return Err(ExperimentError::Setup {
            what: "replay start".into(),
            message: format!(
                "q0 has {} joints, the plant's model {}, the controllers' {nq}",
                q0.len(),
                plant.model.nv()
            ),
        });
    }
    for (name, v) in [
        ("hold.stiffness", &s.hold.stiffness),
        ("hold.damping", &s.hold.damping),
    ] {
        if v.len() != nq {
            return Err(ExperimentError::Setup {
                what: "replay hold".into(),
                message: format!("{name} has {} values, the robot {nq} joints", v.len()),
            });
        }
    }

    // Controllers of every segment, built up front (a bad name fails before the run).
    let mut built = Vec::with_capacity(schedule.segments.len());
    let cexp = crate::config::ExperimentConfig {
        control: s.control,
        law: s.law,
        max_substep: s.max_substep,
        ..crate::config::ExperimentConfig::default()
    };
    let law = cexp.effective_law();
    let (period, h, n_sub) = cexp.timing();
    let delay = matches!(s.control, ControlMode::Sampled { delay: true, .. });
    let law_gravity = match s.gravity {
        ReplayGravity::AsDaemon => {
            delay && law.kind == trocar_mechanism::LawKind::Implicit && law.delay_samples > 0
        }
        ReplayGravity::Measured => false,
        ReplayGravity::Law => true,
    };
    for (i, seg) in schedule.segments.iter().enumerate() {
        let (mech, gains) =
            build_segment(seg, i, robot, dir).map_err(|e| ExperimentError::Start(e.to_string()))?;
        let rcm = mech.rcm();
        let ctl = Controller::with_law(
            if law_gravity {
                mech.clone()
            } else {
                torque_only(&mech)?
            },
            &gains,
            law,
        )
        .map_err(|e| ExperimentError::Setup {
            what: format!("controller of segment {i} ('{}')", seg.mechanism),
            message: e.to_string(),
        })?;
        built.push((Some(ctl), rcm));
    }
    let rcm: Vec<Vector3<f64>> = built.iter().map(|b| b.1).collect();
    let windows = schedule.windows(s.window_after_s);
    let mut book = WindowBook::new(robot, schedule, windows, rcm, s.transition_s, s.max_speed)
        .map_err(|e| ExperimentError::Start(e.to_string()))?;

    let mut p = Plant::with_physics(
        plant.model.clone(),
        plant.config.clone(),
        plant.physics.clone(),
    )
    .map_err(|e| ExperimentError::Start(format!("plant '{}': {e}", plant.label)))?;
    let zeros = vec![0.0; nq];
    p.reset(q0, &zeros)
        .map_err(|e| ExperimentError::Start(e.to_string()))?;
    let mut data = Data::new(robot);
    let tip_frame =
        robot
            .frame_id("instrument_tip")
            .ok_or_else(|| ExperimentError::MissingFrame {
                model: robot.name().to_string(),
                frame: "instrument_tip".into(),
                role: "instrument tip",
            })?;
    let effort: Vec<f64> = robot.effort_limits().iter().copied().collect();

    let fig_every = ((s.figure_interval / h).round() as usize).max(1);
    let total = (schedule.end_s / h).round() as usize;
    let mut next = 0usize;
    let mut active: Option<Slot> = None;
    let mut previous: Option<Slot> = None;
    let mut blend: Option<(Src, f64)> = None;
    let mut reference = BlendedReference::start(
        ReferencePath::Hold,
        0.0,
        Vector3::zeros(),
        s.transition_s,
        s.max_speed,
    );
    // The daemon's hold: about the pose where it began, ahead to the middle of the period
    // the answer acts over (`port_delay + ½` periods sampled; at the measured state in
    // continuous time).
    let mut safe_hold = SafeHold::default();
    let hold_lead = match s.control {
        ControlMode::Sampled { .. } => (if delay { 1.5 } else { 0.5 }) * period,
        _ => 0.0,
    };
    let mut sent_control = [0.0; MAX_JOINTS];
    let mut sent_total = [0.0; MAX_JOINTS];
    let mut applied = vec![0.0; nq];
    let mut pending = vec![0.0; nq];
    let mut have_pending = false;
    let mut applied_at = Vec::new();
    let mut instability = None;
    let (mut q, mut qd) = (vec![0.0; nq], vec![0.0; nq]);

    'run: for j in 0..=total {
        let t = j as f64 * h;
        q.copy_from_slice(p.q());
        qd.copy_from_slice(p.qd());
        if j % n_sub == 0 {
            // Swap (or first activation) at this tick boundary.
            while next < schedule.segments.len() && t >= schedule.segments[next].start_s - 0.5 * h {
                let Some(mut ctl) = built[next].0.take() else {
                    break;
                };
                if active.is_none() {
                    dynamics::forward_kinematics(robot, &mut data, &q);
                    let tip = data.frame_placement(tip_frame).translation.vector;
                    reference = BlendedReference::start(
                        ReferencePath::Eight,
                        t,
                        tip,
                        s.transition_s,
                        s.max_speed,
                    );
                }
                let r = reference.sample(t + ctl.reference_lead(period));
                if let Err(e) = ctl.activate(&q, &qd, &r) {
                    instability = Some(format!(
                        "segment {next} ('{}') could not start at t = {t:.4} s: {e}",
                        schedule.segments[next].mechanism
                    ));
                    break 'run;
                }
                let from = if active.is_some() {
                    Src::Previous
                } else {
                    Src::Hold
                };
                previous = active.take();
                active = Some(Slot {
                    controller: ctl,
                    tau: [0.0; MAX_JOINTS],
                });
                blend = (s.ramp_s > 0.0).then_some((from, t));
                if blend.is_none() {
                    previous = None;
                }
                applied_at.push(t);
                next += 1;
            }

            let mut g = [0.0; MAX_JOINTS];
            g[..nq]
                .copy_from_slice(&dynamics::gravity_torques(robot, &mut data, &q).as_slice()[..nq]);
            // The hold about the pose where it began (followed while a controller alone
            // commands the robot).
            let running = active.is_some();
            let follow = running && blend.is_none_or(|(f, _)| f != Src::Hold);
            let hold = safe_hold
                .torque(
                    &HoldSpring {
                        stiffness: &s.hold.stiffness,
                        damping: &s.hold.damping,
                        max_offset: s.hold.max_offset,
                        lead_s: hold_lead,
                    },
                    &HoldState {
                        q: &q,
                        qd: &qd,
                        elapsed: period,
                        fresh: true,
                    },
                    follow,
                )
                .control;
            // Tick the controllers the blend uses.
            let (from, to, w) = match (blend, running) {
                (Some((f, t0)), _) => (
                    f,
                    Src::Active,
                    if s.ramp_s > 0.0 {
                        smoothstep5((t - t0) / s.ramp_s).0
                    } else {
                        1.0
                    },
                ),
                (None, true) => (Src::Active, Src::Active, 1.0),
                (None, false) => (Src::Hold, Src::Hold, 1.0),
            };
            for (src, slot) in [(Src::Active, &mut active), (Src::Previous, &mut previous)] {
                if from != src && to != src {
                    continue;
                }
                let Some(slot) = slot.as_mut() else { continue };
                let c = &mut slot.controller;
                let r = reference.sample(t + c.reference_lead(period));
                let flight = if law_gravity {
                    &sent_total
                } else {
                    &sent_control
                };
                let res = c
                    .set_torque_in_flight(&flight[..nq])
                    .and_then(|_| c.tick(&q, &qd, &r, t, period).map(|o| o.tau));
                match res {
                    Ok(tau) => {
                        // As the daemon: the feed-forward is `g(q)` of the measured
                        // state; a law with its own gravity has its correction to it in
                        // the control part (rate limited). Without it the controller runs
                        // the mechanism without gravity: its torque is the control part.
                        for k in 0..nq {
                            slot.tau[k] = if law_gravity { tau[k] - g[k] } else { tau[k] };
                        }
                    }
                    Err(e) => {
                        instability = Some(format!("controller at t = {t:.4} s: {e}"));
                        break 'run;
                    }
                }
            }
            let part = |src: Src, k: usize| match src {
                Src::Hold => hold[k],
                Src::Active => active.as_ref().map_or(hold[k], |a| a.tau[k]),
                Src::Previous => previous.as_ref().map_or(hold[k], |a| a.tau[k]),
            };
            let mut control = [0.0; MAX_JOINTS];
            for (k, c) in control.iter_mut().enumerate().take(nq) {
                *c = (1.0 - w) * part(from, k) + w * part(to, k);
            }
            if let Some((_, t0)) = blend
                && t - t0 >= s.ramp_s
            {
                blend = None;
                previous = None;
            }
            if let (Some(limit), ControlMode::Sampled { .. }) = (s.rate_limit, s.control) {
                let step = limit * period;
                for k in 0..nq {
                    control[k] = control[k].clamp(sent_control[k] - step, sent_control[k] + step);
                }
            }
            // Total torque clamped to the effort limits; the control part as sent.
            let mut out = [0.0; MAX_JOINTS];
            for k in 0..nq {
                out[k] = (g[k] + control[k]).clamp(-effort[k], effort[k]);
                sent_control[k] = out[k] - g[k];
                sent_total[k] = out[k];
            }
            if delay {
                if have_pending {
                    applied.copy_from_slice(&pending);
                } else {
                    // Before the first answer acts: the hold at the start state.
                    for k in 0..nq {
                        applied[k] = g[k] + hold[k];
                    }
                }
                pending.copy_from_slice(&out[..nq]);
                have_pending = true;
            } else {
                applied.copy_from_slice(&out[..nq]);
            }
        }
        if j % fig_every == 0 && next > 0 {
            book.push(t, &q);
        }
        if j == total {
            break;
        }
        match p.step(&applied, h, &[]) {
            Ok(_) => {}
            Err(PlantError::Diverged { t }) => {
                instability = Some(format!("plant state became non-finite at t = {t:.4} s"));
                break;
            }
            Err(e) => return Err(ExperimentError::Start(format!("plant step: {e}"))),
        }
    }

    Ok(ReplayResult {
        schedule: schedule.clone(),
        control: cexp.describe_control(),
        plant: plant.label.clone(),
        plant_substep: h,
        control_period: period,
        figure_interval: fig_every as f64 * h,
        applied_at,
        figures: book.figures(),
        instability,
        wall_time: wall.elapsed().as_secs_f64(),
    })
}
