//! Stages 4–5, the torque sources and their blend: the hold torque `g(q) − K sat(q̂ − q_h)
//! − D v̂` (a joint spring-damper about the pose where the hold began, at the state
//! extrapolated by the measured acceleration to the middle of the period the answer acts
//! over: [`Sources::set_hold`]), the
//! active controller and the previous one (kept ticking during a swap ramp), the swap at a
//! tick boundary, and the quintic blend from one source to another.
//!
//! Every source's torque is split into the feed-forward `g(q)` (computed once per tick by
//! the step and shared by every source that wants it) and the control part, which the
//! safety stage rate-limits.
//!
//! What a controller is fed each tick follows its law's timing (`trocar_mechanism::law`):
//! the control part of the torque actually sent answering the previous sample (after
//! blend and safety: in flight while this sample's answer is computed, the prediction of
//! the implicit law starts from it), and the reference sampled `reference_lead(dt)` after
//! the measured state (the end of the implicit step; 0 for the explicit law).

use trocar_mechanism::TickError;
use trocar_mechanism::safe_hold::SafeHold;
use trocar_protocol::MAX_JOINTS;

use super::setup::Prepared;
use crate::handover::Applier;
use crate::reference::{ReferenceGenerator, smoothstep5};
use crate::shared::SwapKind;

/// What feeds a blend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Source {
    /// `g(q) − K sat(q̂ − q_h) − D v̂`.
    Hold,
    /// The active controller.
    Active,
    /// The controller being replaced.
    Previous,
}

/// A blend from one source to another over `duration` s of controller time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Blend {
    /// Source at weight 0.
    pub from: Source,
    /// Source at weight 1.
    pub to: Source,
    /// Start, controller time, s.
    pub t_start: f64,
    /// Length, s.
    pub duration: f64,
}

impl Blend {
    /// Weight of `to` at time `t` (quintic, 0 → 1).
    fn weight(&self, t: f64) -> f64 {
        smoothstep5((t - self.t_start) / self.duration).0
    }

    /// True once the blend reached `to`.
    pub fn done(&self, t: f64) -> bool {
        t - self.t_start >= self.duration
    }

    fn uses(&self, s: Source) -> bool {
        self.from == s || self.to == s
    }
}

/// Torque contribution of one source this tick (dim `n`, N·m).
#[derive(Debug, Clone, Copy)]
struct Contribution {
    control: [f64; MAX_JOINTS],
    feedforward: [f64; MAX_JOINTS],
    energy: f64,
}

impl Contribution {
    const ZERO: Self = Self {
        control: [0.0; MAX_JOINTS],
        feedforward: [0.0; MAX_JOINTS],
        energy: 0.0,
    };
}

/// Which sources feed this tick and the weight of `to`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Mix {
    /// Source at weight `1 - w`.
    pub from: Source,
    /// Source at weight `w`.
    pub to: Source,
    /// Weight of `to`, 0..=1.
    pub w: f64,
}

impl Mix {
    /// True if a controller feeds this tick (it is ticked).
    pub fn ticks_controller(&self) -> bool {
        self.from != Source::Hold || self.to != Source::Hold
    }

    /// True if the active controller feeds this tick.
    pub fn uses_active(&self) -> bool {
        self.from == Source::Active || self.to == Source::Active
    }
}

/// The blended command before the safety stage (dim `n`, N·m), and the stored energy of
/// the virtual mechanism blended alike (J). A run-time guard between blend and safety
/// works on this: scale `control`, read `energy`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Blended {
    /// Control part (rate-limited by the safety stage).
    pub control: [f64; MAX_JOINTS],
    /// Feed-forward part `g(q)` (not rate-limited).
    pub feedforward: [f64; MAX_JOINTS],
    /// Energy stored in the virtual mechanism, J.
    pub energy: f64,
}

/// What the controllers tick on (one tick, dims `n`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct TickInputs<'a> {
    /// Joint positions, rad.
    pub q: &'a [f64],
    /// Joint velocities, rad/s.
    pub qd: &'a [f64],
    /// `g(q)`, N·m (zeros when nobody asked for it).
    pub gravity: &'a [f64],
    /// Control part of the torque sent to the plant answering the previous sample (after
    /// blend and safety, the feed-forward `g(q)` that was sent with it removed), N·m: in
    /// flight while this sample's answer is computed. Each controller is told it
    /// (`set_torque_in_flight`) before it ticks.
    pub tau_in_flight: &'a [f64],
    /// The whole torque in flight, that feed-forward included, N·m: what a controller with
    /// its own gravity ([`super::Prepared::own_gravity`]) is told instead.
    pub tau_sent: &'a [f64],
    /// The reference trajectory; each controller samples it at `t + reference_lead(dt)`.
    pub reference: &'a ReferenceGenerator,
    /// Controller time of the measured state, s.
    pub t: f64,
    /// Step, s.
    pub dt: f64,
}

/// What a swap at the tick boundary did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SwapOutcome {
    /// Nothing waited, or a swap may not happen now.
    None,
    /// The prepared controller could not start at the robot's pose; it was retired.
    Failed {
        /// Its ids.
        ids: (u64, u64),
        /// Why.
        error: TickError,
    },
    /// Swapped in.
    Swapped {
        /// Gains or mechanism.
        kind: SwapKind,
        /// New ids.
        ids: (u64, u64),
        /// Previous ids.
        old: (u64, u64),
    },
}

/// The controllers, the blend between sources and this tick's contributions.
#[derive(Debug)]
pub(crate) struct Sources {
    /// The controller commanding the robot (or to command it once running).
    pub active: Option<Box<Prepared>>,
    /// The controller being blended out (or waiting to be retired).
    pub previous: Option<Box<Prepared>>,
    /// The blend in progress.
    pub blend: Option<Blend>,
    hold: Contribution,
    act: Contribution,
    prev: Contribution,
    /// The hold's pose and last velocity.
    safe_hold: SafeHold,
}

pub(crate) use trocar_mechanism::safe_hold::{HoldSpring, HoldState};

impl Sources {
    /// No controller, no blend.
    pub fn new() -> Self {
        Self {
            active: None,
            previous: None,
            blend: None,
            hold: Contribution::ZERO,
            act: Contribution::ZERO,
            prev: Contribution::ZERO,
            safe_hold: SafeHold::default(),
        }
    }

    /// True if the blend in progress uses the hold.
    pub fn blend_uses_hold(&self) -> bool {
        self.blend.is_some_and(|b| b.uses(Source::Hold))
    }

    /// Active (mechanism id, gain-set id), zeros when none.
    pub fn active_ids(&self) -> (u64, u64) {
        self.active
            .as_ref()
            .map_or((0, 0), |a| (a.mechanism_id, a.gain_set_id))
    }

    /// True if the active or the previous controller wants `g(q)`.
    pub fn want_gravity(&self) -> bool {
        [&self.active, &self.previous]
            .into_iter()
            .flatten()
            .any(|p| p.gravity_compensation)
    }

    /// Hands the previous controller back to the non-RT thread, unless a blend still uses
    /// it (or the ring is full: then it is kept and retried next tick, never dropped here).
    pub fn retire_previous(&mut self, applier: &mut Applier<Prepared>) {
        if self.blend.is_some_and(|b| b.uses(Source::Previous)) {
            return;
        }
        if let Some(old) = self.previous.take()
            && let Err(old) = applier.retire(old)
        {
            self.previous = Some(old);
        }
    }

    /// Ends any blend at once and starts one from `from` to `to` at `t` over `duration` s.
    pub fn restart_blend(
        &mut self,
        applier: &mut Applier<Prepared>,
        from: Source,
        to: Source,
        t: f64,
        duration: f64,
    ) {
        self.blend = None;
        self.retire_previous(applier);
        self.blend = Some(Blend {
            from,
            to,
            t_start: t,
            duration,
        });
    }

    /// Takes a prepared controller at this tick boundary, if one waits and may be taken
    /// (no blend, nothing to retire). `running`: the old controller is on the robot, so the
    /// new one is activated at `(q, qd)` and `reference` (sampled at `t` plus its law's
    /// lead for a period of `period` s) now and blended in over `ramp_s`; otherwise it only
    /// replaces the old one (activated when the loop enters running).
    #[allow(clippy::too_many_arguments)]
    pub fn swap(
        &mut self,
        applier: &mut Applier<Prepared>,
        running: bool,
        q: &[f64],
        qd: &[f64],
        reference: &ReferenceGenerator,
        t: f64,
        period: f64,
        ramp_s: f64,
    ) -> SwapOutcome {
        if self.previous.is_some() || self.blend.is_some() {
            return SwapOutcome::None;
        }
        let Some(mut new) = applier.take_new() else {
            return SwapOutcome::None;
        };
        let old = self.active_ids();
        let ids = (new.mechanism_id, new.gain_set_id);
        if running {
            let r = reference.sample(t + new.controller.reference_lead(period));
            if let Err(error) = new.controller.activate(q, qd, &r) {
                self.previous = Some(new);
                self.retire_previous(applier);
                return SwapOutcome::Failed { ids, error };
            }
            if new.kind == SwapKind::Gains
                && let Some(a) = self.active.as_ref()
                && a.mechanism_id == new.mechanism_id
            {
                let (qc, qdc) = a.controller.extension_state();
                let mut bq = [0.0; 3];
                let mut bqd = [0.0; 3];
                let m = qc.len().min(3);
                bq[..m].copy_from_slice(&qc[..m]);
                bqd[..m].copy_from_slice(&qdc[..m]);
                // Same layout: cannot fail; on failure the relaxed start stays.
                let _ = new.controller.set_extension_state(&bq[..m], &bqd[..m]);
            }
            self.previous = self.active.take();
            self.blend = Some(Blend {
                from: if self.previous.is_some() {
                    Source::Previous
                } else {
                    Source::Hold
                },
                to: Source::Active,
                t_start: t,
                duration: ramp_s,
            });
        } else {
            // Nothing of the controller is on the robot: replace it now.
            self.previous = self.active.take();
        }
        let kind = new.kind;
        self.active = Some(new);
        self.retire_previous(applier);
        SwapOutcome::Swapped { kind, ids, old }
    }

    /// Sets the hold source `g(q) − K sat(q̂ − q_h) − D v̂` (`gravity`: `g(q)`, or `None`
    /// without gravity compensation; dims `n`) and returns its damping part `−D v̂` (the
    /// dissipative torque the tank blends toward and the safety stage falls back to).
    ///
    /// `(q̂, v̂)` is the state `spring.lead_s` ahead of the measured one, extrapolated with
    /// the measured acceleration `a = (q̇ − q̇_prev) / elapsed`: `v̂ = q̇ + lead · a`,
    /// `q̂ = q + lead · q̇`. The answer acts one sample late and over a period; at the
    /// measured state a damper lags its velocity by 1.5 periods at 1 kHz, which is more than
    /// a quarter period for any mode above 167 Hz: there it injects energy. A stiff contact
    /// makes such a mode (the 10⁶ N/m body wall against the light wrist: near 200 Hz), and
    /// the hold at the measured state is unstable on it (discrete radius 1.0055, the tests
    /// below). The measured acceleration carries the contact's force, which the robot model
    /// does not know (a model-based prediction leaves the radius at 1.0047), and with it the
    /// lag is compensated to first order: radius 0.9937, the wall mode damped. In
    /// continuous time `−D (q̇ + lead q̈)` is a damper and an inerter of `D · lead` (1.5·10⁻³
    /// kg·m² on joint 7 against its 0.021 of the model), both passive; the damping's late
    /// action is still judged by the tank's observer. Without a measured acceleration (the
    /// first sample, one after a gap) it acts at the measured state.
    ///
    /// `q_h` is the hold pose: while `follow` (the hold commands nothing: running, no
    /// blend with the hold) it is the current `q`, so a hold begins at the pose of the last
    /// tick before it; otherwise it stays and the spring pulls the arm back to it. Farther
    /// than `spring.max_offset` from it the pose is dragged along (the spring torque stays
    /// at `K · max_offset`; what the drag takes is lost). A spring about a fixed pose and
    /// a damper: passive in continuous time (`Re Z(jω) = D ≥ 0`).
    pub fn set_hold(
        &mut self,
        gravity: Option<&[f64]>,
        spring: &HoldSpring<'_>,
        state: &HoldState<'_>,
        follow: bool,
    ) -> [f64; MAX_JOINTS] {
        let mut h = Contribution::ZERO;
        if let Some(g) = gravity {
            h.feedforward[..g.len()].copy_from_slice(g);
        }
        let t = self.safe_hold.torque(spring, state, follow);
        h.control.copy_from_slice(&t.control[..MAX_JOINTS]);
        self.hold = h;
        let mut damping = [0.0; MAX_JOINTS];
        damping.copy_from_slice(&t.damping[..MAX_JOINTS]);
        damping
    }

    /// Forgets the hold pose: the next [`Self::set_hold`] takes the pose it is given (a
    /// restarted or faulted plant: the pose before means nothing).
    pub fn forget_hold_pose(&mut self) {
        self.safe_hold.forget_pose();
    }

    /// The sources of this tick: the blend's, or the steady one (`controller`: the active
    /// controller commands the robot, else the hold torque).
    pub fn mix(&self, controller: bool, t: f64) -> Mix {
        let steady = if controller {
            Source::Active
        } else {
            Source::Hold
        };
        match self.blend {
            Some(b) => Mix {
                from: b.from,
                to: b.to,
                w: b.weight(t),
            },
            None => Mix {
                from: steady,
                to: steady,
                w: 1.0,
            },
        }
    }

    /// Ticks the controllers `mix` uses; the last error, if any (that source then
    /// contributes the hold torque).
    pub fn tick(&mut self, mix: Mix, inputs: &TickInputs<'_>) -> Option<TickError> {
        debug_assert_eq!(inputs.tau_in_flight.len(), inputs.q.len());
        let mut error = None;
        for s in [Source::Active, Source::Previous] {
            if (mix.from == s || mix.to == s)
                && let Some(e) = self.tick_source(s, inputs)
            {
                error = Some(e);
            }
        }
        error
    }

    fn tick_source(&mut self, which: Source, inputs: &TickInputs<'_>) -> Option<TickError> {
        let n = inputs.q.len();
        let slot = match which {
            Source::Active => self.active.as_mut(),
            Source::Previous => self.previous.as_mut(),
            Source::Hold => return None,
        };
        let hold = self.hold;
        let Some(slot) = slot else {
            *self.contribution_mut(which) = hold;
            return None;
        };
        let gravity = slot.gravity_compensation;
        let own_gravity = slot.own_gravity;
        let in_flight = if own_gravity {
            inputs.tau_sent
        } else {
            inputs.tau_in_flight
        };
        if let Err(e) = slot.controller.set_torque_in_flight(in_flight) {
            *self.contribution_mut(which) = hold;
            return Some(e);
        }
        let lead = slot.controller.reference_lead(inputs.dt);
        let reference = inputs.reference.sample(inputs.t + lead);
        let result = slot
            .controller
            .tick(inputs.q, inputs.qd, &reference, inputs.t, inputs.dt);
        match result {
            Ok(out) => {
                let mut c = Contribution::ZERO;
                if own_gravity {
                    // The feed-forward stays `g(q)` of the measured state; the law's
                    // correction to it (its `g` at the predicted midpoints minus that)
                    // goes with the control part through the torque-rate limiter.
                    for j in 0..n {
                        c.control[j] = out.tau[j] - inputs.gravity[j];
                        c.feedforward[j] = inputs.gravity[j];
                    }
                } else {
                    c.control[..n].copy_from_slice(&out.tau[..n]);
                    if gravity {
                        c.feedforward[..n].copy_from_slice(inputs.gravity);
                    }
                }
                c.energy = out.stored_energy;
                *self.contribution_mut(which) = c;
                None
            }
            Err(e) => {
                *self.contribution_mut(which) = hold;
                Some(e)
            }
        }
    }

    fn contribution_mut(&mut self, which: Source) -> &mut Contribution {
        match which {
            Source::Active => &mut self.act,
            Source::Previous => &mut self.prev,
            Source::Hold => &mut self.hold,
        }
    }

    fn contribution(&self, which: Source) -> &Contribution {
        match which {
            Source::Active => &self.act,
            Source::Previous => &self.prev,
            Source::Hold => &self.hold,
        }
    }

    /// `(1 − w) from + w to`, part by part, for the first `n` joints.
    pub fn blend(&self, mix: Mix, n: usize) -> Blended {
        let (a, b, w) = (
            self.contribution(mix.from),
            self.contribution(mix.to),
            mix.w,
        );
        let mut out = Blended {
            control: [0.0; MAX_JOINTS],
            feedforward: [0.0; MAX_JOINTS],
            energy: (1.0 - w) * a.energy + w * b.energy,
        };
        for i in 0..n {
            out.control[i] = (1.0 - w) * a.control[i] + w * b.control[i];
            out.feedforward[i] = (1.0 - w) * a.feedforward[i] + w * b.feedforward[i];
        }
        out
    }

    /// Ends a finished blend; returns it.
    pub fn finish_blend(&mut self, applier: &mut Applier<Prepared>, t: f64) -> Option<Blend> {
        let done = self.blend.filter(|b| b.done(t));
        if done.is_some() {
            self.blend = None;
            self.retire_previous(applier);
        }
        if self.previous.is_some() {
            self.retire_previous(applier);
        }
        done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_spring_pulls_toward_the_pose_where_the_hold_began_and_drags_beyond_its_range() {
        let (k, d) = ([200.0, 5.0], [20.0, 1.0]);
        let spring = HoldSpring {
            stiffness: &k,
            damping: &d,
            max_offset: 0.1,
            lead_s: 0.0,
        };
        let at = |q: &'static [f64], qd: &'static [f64]| HoldState {
            q,
            qd,
            elapsed: 1e-3,
            fresh: true,
        };
        let mut s = Sources::new();
        let qd = &[0.5, -2.0];
        // Following: the pose is the robot's, the hold is the damping alone.
        let damping = s.set_hold(None, &spring, &at(&[1.0, 2.0], qd), true);
        assert_eq!(&damping[..2], &[-10.0, 2.0]);
        assert_eq!(&s.hold.control[..2], &[-10.0, 2.0]);
        // Holding: 0.05 rad and -0.02 rad from the pose.
        s.set_hold(None, &spring, &at(&[1.05, 1.98], qd), false);
        let want = [-200.0 * 0.05 - 10.0, 5.0 * 0.02 + 2.0];
        for (c, w) in s.hold.control[..2].iter().zip(want) {
            assert!((c - w).abs() < 1e-12, "{c} vs {w}");
        }
        // 0.3 rad away: the deflection stays at 0.1 rad and the pose is dragged to 1.2.
        s.set_hold(None, &spring, &at(&[1.3, 2.0], &[0.0, 0.0]), false);
        assert!((s.hold.control[0] + 20.0).abs() < 1e-12);
        s.set_hold(None, &spring, &at(&[1.25, 2.0], &[0.0, 0.0]), false);
        assert!((s.hold.control[0] + 200.0 * 0.05).abs() < 1e-9);
        // Forgotten (a restarted plant): the next pose is taken as it is.
        s.forget_hold_pose();
        s.set_hold(None, &spring, &at(&[-3.0, 0.0], &[0.0, 0.0]), false);
        assert_eq!(&s.hold.control[..2], &[0.0, 0.0]);
    }

    #[test]
    fn hold_acts_at_the_state_extrapolated_by_the_measured_acceleration() {
        let (k, d) = ([200.0], [20.0]);
        let lead = 1.5e-3;
        let spring = HoldSpring {
            stiffness: &k,
            damping: &d,
            max_offset: 0.1,
            lead_s: lead,
        };
        let mut s = Sources::new();
        let state = |qd: &'static [f64], elapsed, fresh| HoldState {
            q: &[0.0],
            qd,
            elapsed,
            fresh,
        };
        // The first sample: no acceleration known, the damping at the measured velocity;
        // the spring at the pose `lead` ahead (the pose followed: q_h = 0).
        let u = s.set_hold(None, &spring, &state(&[1.0], 0.0, true), true);
        assert_eq!(u[0], -20.0);
        assert!((s.hold.control[0] - (-200.0 * lead - 20.0)).abs() < 1e-12);
        // 1 ms later at 1.2 rad/s: a = 200 rad/s², v̂ = 1.2 + 1.5e-3 · 200 = 1.5 rad/s.
        let u = s.set_hold(None, &spring, &state(&[1.2], 1e-3, true), false);
        assert!((u[0] + 20.0 * 1.5).abs() < 1e-9, "{}", u[0]);
        // A sample that is not fresh: at the measured state, and so is the next one.
        let u = s.set_hold(None, &spring, &state(&[2.0], 1e-3, false), false);
        assert_eq!(u[0], -40.0);
        let u = s.set_hold(None, &spring, &state(&[2.5], 1e-3, true), false);
        assert_eq!(u[0], -50.0);
        let u = s.set_hold(None, &spring, &state(&[2.5], 1e-3, true), false);
        assert_eq!(u[0], -50.0);
    }
}

#[cfg(test)]
#[path = "hold_loop_tests.rs"]
mod hold_loop_tests;
