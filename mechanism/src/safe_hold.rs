//! The safe hold's joint spring-damper, `τ = −K sat(q̂ − q_h) − D v̂` about the pose `q_h`
//! where the hold began, at the state `(q̂, v̂)` extrapolated ahead of the measured one
//! (the daemon's hold torque, without its gravity feed-forward; the in-process replay of a
//! daemon run uses the same). Allocation-free; dims `n ≤ MAX_JOINTS`.

use crate::mechanism::MAX_JOINTS;

/// Default joint damping `D` of the hold on the Panda with instrument (7 joints),
/// N·m·s/rad: `M^-1 D T` stays below about 0.2 at 1 kHz (the daemon's `[hold] damping`).
pub const DEFAULT_DAMPING: [f64; 7] = [20.0, 20.0, 20.0, 20.0, 3.0, 3.0, 1.0];

/// Default joint stiffness `K` of the hold (7 joints), N·m/rad: with
/// [`DEFAULT_DAMPING`], joints 1–4 near 10 rad/s at a damping ratio about 0.5 on the
/// Panda's shoulder inertia (about 2 kg·m²); `K·T·1.5` (the spring's lag at 1 kHz with one
/// sample of delay, a negative damping) below 2 % of `D` (the daemon's `[hold] stiffness`).
pub const DEFAULT_STIFFNESS: [f64; 7] = [200.0, 200.0, 200.0, 200.0, 20.0, 20.0, 5.0];

/// Default largest spring deflection of the hold, rad (the daemon's `[hold] max_offset`).
pub const DEFAULT_MAX_OFFSET: f64 = 0.1;

/// The hold's joint spring-damper (dims `n`).
#[derive(Debug, Clone, Copy)]
pub struct HoldSpring<'a> {
    /// `K`, N·m/rad.
    pub stiffness: &'a [f64],
    /// `D`, N·m·s/rad.
    pub damping: &'a [f64],
    /// Largest deflection, rad.
    pub max_offset: f64,
    /// How far ahead of the measured state the spring-damper acts, s: to the middle of the
    /// period the answer acts over (`(port_delay + ½) T`); 0: at the measured state.
    pub lead_s: f64,
}

/// The sample the hold acts on (dims `n`).
#[derive(Debug, Clone, Copy)]
pub struct HoldState<'a> {
    /// Joint positions, rad.
    pub q: &'a [f64],
    /// Joint velocities, rad/s.
    pub qd: &'a [f64],
    /// Time since the previous sample, s (0: none).
    pub elapsed: f64,
    /// The sample is fresh (else the measured acceleration is unknown: the hold acts at
    /// the measured state, and the next sample too).
    pub fresh: bool,
}

/// What the hold remembers between samples.
#[derive(Debug, Clone, Copy, Default)]
pub struct SafeHold {
    /// The pose the spring pulls toward, rad (`None` until the first sample).
    anchor: Option<[f64; MAX_JOINTS]>,
    /// The joint velocities of the last fresh sample, rad/s (`None` after one that was not).
    qd_prev: Option<[f64; MAX_JOINTS]>,
}

/// One sample's hold torque (first `n` joints; the rest zero), N·m.
#[derive(Debug, Clone, Copy)]
pub struct HoldTorque {
    /// `−K sat(q̂ − q_h) − D v̂`.
    pub control: [f64; MAX_JOINTS],
    /// Its damping part `−D v̂`.
    pub damping: [f64; MAX_JOINTS],
}

impl SafeHold {
    /// Forgets the hold pose: the next [`Self::torque`] takes the pose it is given.
    pub fn forget_pose(&mut self) {
        self.anchor = None;
    }

    /// The hold torque at `state`. `(q̂, v̂)` is the state `spring.lead_s` ahead of the
    /// measured one, extrapolated with the measured acceleration `a = (q̇ − q̇_prev) /
    /// elapsed`: `v̂ = q̇ + lead · a`, `q̂ = q + lead · q̇` (at the measured velocity without
    /// a fresh previous sample). While `follow` the hold pose is the current `q`; otherwise
    /// it stays, and farther than `spring.max_offset` from it the pose is dragged along
    /// (the spring torque stays at `K · max_offset`). A non-finite state gives no spring.
    pub fn torque(
        &mut self,
        spring: &HoldSpring<'_>,
        state: &HoldState<'_>,
        follow: bool,
    ) -> HoldTorque {
        let (q, qd) = (state.q, state.qd);
        let n = q.len().min(qd.len()).min(MAX_JOINTS);
        let mut out = HoldTorque {
            control: [0.0; MAX_JOINTS],
            damping: [0.0; MAX_JOINTS],
        };
        if follow || self.anchor.is_none() {
            let mut a = [0.0; MAX_JOINTS];
            a[..n].copy_from_slice(&q[..n]);
            self.anchor = Some(a);
        }
        let lead = if spring.lead_s.is_finite() && spring.lead_s > 0.0 {
            spring.lead_s
        } else {
            0.0
        };
        let prev = self
            .qd_prev
            .filter(|_| state.fresh && state.elapsed.is_finite() && state.elapsed > 0.0);
        let anchor = self.anchor.get_or_insert([0.0; MAX_JOINTS]);
        for i in 0..n {
            let k = spring.stiffness.get(i).copied().unwrap_or(0.0);
            let d = spring.damping.get(i).copied().unwrap_or(0.0);
            let v = match prev {
                Some(p) => qd[i] + lead * (qd[i] - p[i]) / state.elapsed,
                None => qd[i],
            };
            let ahead = q[i] + lead * qd[i];
            if !anchor[i].is_finite() {
                anchor[i] = q[i];
            }
            let mut e = ahead - anchor[i];
            if !e.is_finite() {
                e = 0.0;
            } else if e.abs() > spring.max_offset {
                e = spring.max_offset.copysign(e);
                anchor[i] = ahead - e;
            }
            out.damping[i] = -d * v;
            out.control[i] = -k * e + out.damping[i];
        }
        if state.fresh && qd[..n].iter().all(|v| v.is_finite()) {
            let mut p = [0.0; MAX_JOINTS];
            p[..n].copy_from_slice(&qd[..n]);
            self.qd_prev = Some(p);
        } else {
            self.qd_prev = None;
        }
        out
    }
}
