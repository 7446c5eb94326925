//! The run-time passivity guard: a discrete energy tank between blend and safety.
//!
//! Under a zero-order hold the work the controller does on the robot over one period is
//! exactly `W_k = u_aᵀ (q_k − q_(k−1))`, where `u_a` is the control torque (gravity
//! feed-forward excluded) that acted over `[t_(k−1), t_k)`: the answer sent `port_delay`
//! ticks before the last one (one sample for a Franka and for `trocar-sim`'s default
//! timing). The virtual mechanism stores `H_k` (springs at the measured `z`, inerters and
//! virtual masses), of which the tank counts the share `β_k H_k` that the command passed to
//! the robot carries. The passivity defect of the period is
//!
//! ```text
//! d_k = W_k + β_k H_k − β_(k−1) H_(k−1)        (J; > 0: energy created)
//! ```
//!
//! and the tank pays it: `L_k = min(upper, L_(k−1) − d_k)`. `L + β H` changes only by the
//! port energy (and loses what the upper bound cuts off), so as long as `L` stays above
//! the floor the controller has given the robot no more than `L_0 + H_0 − floor`: passive
//! in discrete time, whatever the model error, the contact or the lost packets.
//!
//! Each tick the tank picks the largest `β ≤ 1` such that the level, after paying this
//! period's defect and its share of the stored energy (the upper bound applied), keeps
//! above the floor what the command commits it to, and sends `β u + (1 − β) u_d`, where
//! `u_d = −D v̂` is the hold damping (dissipative; `v̂` the velocity the hold acts at,
//! `sources.rs`). `β` drops at once and comes back at
//! most at `1/recover_s` per second.
//!
//! The commitment is judged on what the safety stage will send, not on the command: its
//! rate limit `R` (1000 N·m/s, a hard rule of the Franka's torque interface, kept) moves
//! the sent control torque `s` by at most `ΔR = R T` per tick, so a cut reaches the robot
//! over several ticks and the tank pays for each of them. With `s(β)` the command moved
//! from the last sent torque by at most `ΔR` per joint and `c(β) = s(β) − (1 − β) δ u_d`
//! the controller's share of it, the commitment is, at the present joint speed,
//!
//! ```text
//! E(β) = max(0, T c(β)ᵀ q̇)  +  T Σ_i |q̇_i| Σ_(j≥1) max(0, |s_i(β) − δ u_d,i| − j ΔR)
//! ```
//!
//! the work over the period the answer acts, and the work of ramping the sent torque down
//! to the damping at the rate limit afterwards (the ticks `j` after it; at the speed's
//! magnitude, its sign over the ramp being unknown). The torques in flight (sent, not yet
//! acted) are reserved first. If the share chosen at one tick fits, cutting to `β = 0` at
//! the next one fits too (the same ramp, one tick further on), so the level stays at the
//! floor as long as the speed over a ramp is what it was when the ramp was planned; `β` is
//! found by bisection (the commitment grows with it). Without the rate limit the ramp term
//! is zero and this is the one-period forecast alone. Letting the rate limiter cut faster
//! toward the damping when the tank asks would break the interface's rule, and a torque
//! step toward zero is no safer for the robot than the ramp: the tank acts early instead. The port energy counted is
//! the controller's share of what was sent (the sent torque minus the damping blended in):
//! the damping is a passive element of its own, and what it dissipates does not refill the
//! tank. A tank drained by a controller that creates energy therefore stays drained (the
//! command stays the hold damping) until the loop re-enters `running`. Nominally the
//! mechanism's own dampers refill the tank faster than the discretisation and the moving
//! reference drain it, and `β = 1` throughout.
//!
//! The hold damping is passive only in continuous time: applied one sample late against a
//! stiff contact (a body wall of 10⁶ N/m: a mode near 160 Hz, 1.5 periods of lag at 1 kHz
//! are about 90°) it injects energy, and the hold itself diverges. A passivity observer
//! checks it on its own port: each tick the exact ZOH work `w_d` that the full damping
//! `u_d` sent `port_delay` ticks before would have done on the last period's motion is
//! taken from an account `A_d = min(R, A_d − w_d)` (`R = damper_reserve_j`; dissipation
//! refills it, and a debt is paid back by the dissipation the full damping would do before
//! it is applied again: cutting and re-applying it cannot pump energy). While `A_d ≤ 0` the damping share `δ` of the command drops to
//! 0 (the command is the gravity feed-forward alone: nothing is injected); it comes back
//! at most at `1/recover_s` per second once the damping would dissipate again. `δ` scales
//! both the damping the tank blends in, `β u + (1 − β) δ u_d`, and the safe hold's
//! damping `δ u_d` (the hold is guarded too; its spring about the hold pose is not
//! scaled: a conservative element about a fixed pose, whose energy the tank counts as the
//! hold's stored energy). On an ordinary arm the damping dissipates every period and
//! `δ = 1`.
//!
//! No allocation: fixed arrays, one instance per daemon built at start-up.

use serde::Deserialize;
use trocar_protocol::MAX_JOINTS;

/// Largest `port_delay`, ticks.
pub const MAX_PORT_DELAY: u32 = 4;

/// `[tank]`: the passivity tank's bounds (defaults after Ferraguti et al., T-RO 2015,
/// energy tanks for robotic surgery: an upper bound of about 10 J, a floor of about 0.1 J).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TankSection {
    /// Run the tank (false: telemetry shows the accounting, the command is never changed).
    pub enabled: bool,
    /// Upper bound, J: the most energy a controller can inject beyond what its mechanism
    /// stores (10 J: what a 20 kg arm has at 1 m/s; a stored surplus cannot be released
    /// later in one burst).
    pub upper_j: f64,
    /// Floor, J (> 0): below it the command is fully dissipative (0.1 J: never exactly
    /// empty, so rounding in the accounting cannot make it go negative unnoticed).
    pub floor_j: f64,
    /// Level at start and each time the loop enters `running`, J (between floor and upper
    /// bound; default: full).
    pub initial_j: f64,
    /// Ticks between a state and the period its answer acts over (1: the answer to `k`
    /// acts over `[t_(k+1), t_(k+2))`, as a Franka and `trocar-sim`'s default `delay =
    /// "one_sample"`; 0 for `"immediate"`), at most 4.
    pub port_delay: u32,
    /// Time for the passed-through share `β` to come back from 0 to 1 once the tank can
    /// pay again, s (> 0; 0.05 s: a blend, not a step, of the torque).
    pub recover_s: f64,
    /// Reserve of the hold damping's passivity observer, J (> 0; 0.05 J): the most energy
    /// the damping applied late may inject before it is cut, and the most its
    /// dissipation is credited.
    pub damper_reserve_j: f64,
}

impl Default for TankSection {
    fn default() -> Self {
        Self {
            enabled: true,
            upper_j: 10.0,
            floor_j: 0.1,
            initial_j: 10.0,
            port_delay: 1,
            recover_s: 0.05,
            damper_reserve_j: 0.05,
        }
    }
}

/// A `[tank]` value that cannot be used: the key and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config `tank.{key}`: {message}")]
pub struct TankConfigError {
    /// Key under `[tank]`.
    pub key: &'static str,
    /// What is wrong, with the value.
    pub message: String,
}

impl TankSection {
    /// Checks the bounds (finite, `0 < floor < upper`, initial between them, delay <= 4).
    pub fn validate(&self) -> Result<(), TankConfigError> {
        let err = |key, message: String| Err(TankConfigError { key, message });
        for (key, v) in [
            ("upper_j", self.upper_j),
            ("floor_j", self.floor_j),
            ("recover_s", self.recover_s),
            ("damper_reserve_j", self.damper_reserve_j),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return err(key, format!("{v} must be finite and > 0"));
            }
        }
        if self.floor_j >= self.upper_j {
            return err(
                "floor_j",
                format!(
                    "{} J must be below upper_j = {} J",
                    self.floor_j, self.upper_j
                ),
            );
        }
        if !(self.initial_j >= self.floor_j && self.initial_j <= self.upper_j) {
            return err(
                "initial_j",
                format!(
                    "{} J must lie in [floor_j, upper_j] = [{}, {}] J",
                    self.initial_j, self.floor_j, self.upper_j
                ),
            );
        }
        if self.port_delay > MAX_PORT_DELAY {
            return err(
                "port_delay",
                format!("{} ticks: at most {MAX_PORT_DELAY}", self.port_delay),
            );
        }
        Ok(())
    }
}

/// What the tank did this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TankTick {
    /// Level after the tick, J.
    pub level: f64,
    /// Defect of the last period, J.
    pub defect: f64,
    /// Share of the controller's command passed through, 0..=1.
    pub scale: f64,
    /// Share of the hold damping applied, 0..=1 (the passivity observer's `δ`).
    pub damping_scale: f64,
    /// The command was changed (`scale < 1` or `damping_scale < 1`).
    pub acting: bool,
}

const SLOTS: usize = MAX_PORT_DELAY as usize + 1;

/// Bisection steps for the share `β` (2⁻²⁴ of the range: far below what a tick changes).
const BISECTIONS: usize = 24;

/// Sum over the ticks after the next of what is left of a torque of magnitude `a` ramped
/// toward zero by `step` per tick, `Σ_(j≥1) max(0, a − j·step)` (N·m·ticks; 0 without a
/// finite positive step).
fn ramp_tail(a: f64, step: f64) -> f64 {
    if !(step.is_finite() && step > 0.0 && a > step) {
        return 0.0;
    }
    // Terms j = 1 ..= m are positive: m = ceil(a / step) − 1.
    let m = ((a / step).ceil() - 1.0).max(0.0);
    m * a - step * m * (m + 1.0) / 2.0
}

/// What a choice of the share `β` commits the tank to (one tick's inputs, dims `n`).
struct Blend<'a> {
    /// The controller's command, N·m.
    control: &'a [f64],
    /// The full hold damping `u_d`, N·m (blended in scaled by `delta`).
    damping: &'a [f64],
    delta: f64,
    qd: &'a [f64],
    ramp: &'a Ramp<'a>,
    dt: f64,
}

impl Blend<'_> {
    /// The energy the command with share `beta` commits the tank to beyond its share of the
    /// stored energy, J: the work over the period it acts of the controller's share of what
    /// the safety stage will send (`β u + (1 − β) δ u_d` moved from the last sent torque by
    /// at most the rate step, minus the damping blended in), and the work of ramping that
    /// share down to zero at the rate limit afterwards, which no later cut can avoid. Both
    /// at the present joint speed; the ramp's at its magnitude, since its sign over the
    /// ramp is unknown.
    fn commitment(&self, beta: f64) -> f64 {
        let (mut power, mut tail) = (0.0, 0.0);
        for (i, (&u, &d_full)) in self.control.iter().zip(self.damping).enumerate() {
            let d_full = self.delta * d_full;
            let d = (1.0 - beta) * d_full;
            let wanted = beta * u + d;
            let sent = match self.ramp.last.get(i) {
                Some(&last) if self.ramp.step.is_finite() => {
                    wanted.clamp(last - self.ramp.step, last + self.ramp.step)
                }
                _ => wanted,
            };
            let share = sent - d;
            power += share * self.qd[i];
            // After a full cut the sent torque ramps to the damping `δ u_d`: what is left
            // of the way is the controller's share on each tick of the ramp.
            tail += self.qd[i].abs() * ramp_tail((sent - d_full).abs(), self.ramp.step);
        }
        let cost = (self.dt * power).max(0.0) + self.dt * tail;
        if cost.is_nan() { f64::INFINITY } else { cost }
    }
}

/// What the safety stage will let the sent control torque do this tick: move from `last`
/// (the control part it sent last, N·m, dim `n`) by at most `step` per joint (N·m: the
/// rate limit times the period).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ramp<'a> {
    /// Control part sent last tick (after safety, gravity feed-forward excluded), N·m.
    pub last: &'a [f64],
    /// Largest change per joint this tick, N·m (`inf`: no rate limit).
    pub step: f64,
}

impl Ramp<'static> {
    /// No rate limit.
    #[cfg(test)]
    pub const NONE: Self = Self {
        last: &[],
        step: f64::INFINITY,
    };
}

/// The tank's state (one per daemon).
#[derive(Debug, Clone)]
pub(crate) struct Tank {
    cfg: TankSection,
    n: usize,
    level: f64,
    /// Control torques sent, newest first after [`Self::record_sent`] (N·m).
    sent: [[f64; MAX_JOINTS]; SLOTS],
    q_prev: [f64; MAX_JOINTS],
    have_prev: bool,
    h_eff_prev: f64,
    scale: f64,
    /// The hold damping's share of this tick's command, N·m: a passive element beside the
    /// tank, whose dissipation does not refill it.
    dissipative: [f64; MAX_JOINTS],
    /// The full hold damping `u_d` of this tick, then of the ticks before (newest first
    /// after [`Self::record_sent`]), N·m: what the passivity observer judges.
    damping_now: [f64; MAX_JOINTS],
    damping_sent: [[f64; MAX_JOINTS]; SLOTS],
    /// The observer's account `A_d`, J, and the damping share `δ`.
    damping_account: f64,
    damping_scale: f64,
    /// Sum of the defects since the last reset, J.
    pub defect_sum: f64,
    /// Sum of the positive defects since the last reset, J.
    pub paid_sum: f64,
    /// Ticks at which the tank changed the command, since start.
    pub acting_ticks: u64,
}

impl Tank {
    /// A tank for `n` joints (valid `cfg`), at its initial level.
    pub fn new(cfg: TankSection, n: usize) -> Self {
        Self {
            cfg,
            n: n.min(MAX_JOINTS),
            level: cfg.initial_j,
            sent: [[0.0; MAX_JOINTS]; SLOTS],
            q_prev: [0.0; MAX_JOINTS],
            have_prev: false,
            h_eff_prev: 0.0,
            scale: 1.0,
            dissipative: [0.0; MAX_JOINTS],
            damping_now: [0.0; MAX_JOINTS],
            damping_sent: [[0.0; MAX_JOINTS]; SLOTS],
            damping_account: cfg.damper_reserve_j,
            damping_scale: 1.0,
            defect_sum: 0.0,
            paid_sum: 0.0,
            acting_ticks: 0,
        }
    }

    /// Current level, J.
    pub fn level(&self) -> f64 {
        self.level
    }

    /// Refills to the initial level and clears the sums (entering `running`). The torque
    /// history and the last state are kept: the physics did not restart.
    pub fn reset(&mut self) {
        self.level = self.cfg.initial_j;
        self.defect_sum = 0.0;
        self.paid_sum = 0.0;
        self.scale = 1.0;
    }

    /// Forgets the last state (a plant restart or a gap: the next period's work is unknown).
    pub fn forget_state(&mut self) {
        self.have_prev = false;
        self.dissipative = [0.0; MAX_JOINTS];
        self.damping_now = [0.0; MAX_JOINTS];
    }

    /// Exact ZOH work of the control torque that acted over the last period on the move
    /// from the previous state to `q` (rad), J.
    fn port_energy(&self, q: &[f64]) -> f64 {
        if !self.have_prev {
            return 0.0;
        }
        let applied = &self.sent[self.cfg.port_delay as usize];
        (0..self.n)
            .map(|i| applied[i] * (q[i] - self.q_prev[i]))
            .sum()
    }

    /// Exact ZOH work that the full hold damping sent `port_delay` ticks ago would have
    /// done on the last period's motion to `q`, J (> 0: it would inject energy).
    fn damping_energy(&self, q: &[f64]) -> f64 {
        if !self.have_prev {
            return 0.0;
        }
        let d = &self.damping_sent[self.cfg.port_delay as usize];
        (0..self.n).map(|i| d[i] * (q[i] - self.q_prev[i])).sum()
    }

    /// The passivity observer of the hold damping: pays the last period's work of the
    /// full damping from the account and returns the damping share `δ` for this tick.
    fn damping_share(&mut self, q: &[f64], dt: f64) -> f64 {
        let r = self.cfg.damper_reserve_j;
        let w = self.damping_energy(q);
        if w.is_finite() {
            self.damping_account = (self.damping_account - w).min(r);
        }
        let most: f64 = if self.damping_account > 0.0 { 1.0 } else { 0.0 };
        let delta = if self.cfg.enabled {
            most.min(self.damping_scale + dt / self.cfg.recover_s)
                .clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.damping_scale = delta;
        delta
    }

    /// The monitor replaced this tick's command by the hold (control part `control`: the
    /// spring about the hold pose plus the damping `damping` = `−D v̂`; changed in place):
    /// the damping is scaled by this tick's `δ`, and it is the hold's work, not the
    /// controller's.
    pub fn hold_now(&mut self, control: &mut [f64], damping: &[f64]) {
        let n = self.n.min(control.len()).min(damping.len());
        self.dissipative = [0.0; MAX_JOINTS];
        self.damping_now = [0.0; MAX_JOINTS];
        self.damping_now[..n].copy_from_slice(&damping[..n]);
        for i in 0..n {
            self.dissipative[i] = self.damping_scale * damping[i];
            control[i] -= (1.0 - self.damping_scale) * damping[i];
        }
    }

    /// One tick on a fresh state `(q, qd)` (rad, rad/s, dim `n`), period `dt` (s): pays the
    /// last period's defect and, if `controller` (a controller feeds the command) and the
    /// tank is enabled, blends `control` (N·m, the command's control part, changed in
    /// place) toward `dissipative` (the hold damping `−D v̂`) so that the level stays above
    /// the floor; without a controller (the hold) `control` is the hold (spring about the
    /// hold pose and damping) and only its damping is scaled by the observer's `δ`.
    /// `stored` is the controller's stored energy in the command (J).
    #[allow(clippy::too_many_arguments)]
    pub fn guard(
        &mut self,
        q: &[f64],
        qd: &[f64],
        dt: f64,
        controller: bool,
        stored: f64,
        control: &mut [f64],
        dissipative: &[f64],
        ramp: &Ramp<'_>,
    ) -> TankTick {
        let n = self.n;
        let w = self.port_energy(q);
        let delta = self.damping_share(q, dt);
        self.damping_now = [0.0; MAX_JOINTS];
        self.damping_now[..n].copy_from_slice(&dissipative[..n]);
        let stored = if stored.is_finite() {
            stored.max(0.0)
        } else {
            0.0
        };
        let scale = if controller && self.cfg.enabled {
            // Level left after this period's work, before counting this tick's stored
            // energy, above the floor; and what this tick's command would cost: its share
            // of the stored energy plus the work it would do at the present velocity.
            // The torques already sent and not yet acted (one per tick of delay) cannot be
            // withdrawn: their work at the present velocity is reserved first.
            let in_flight: f64 = (0..self.cfg.port_delay as usize)
                .map(|j| {
                    let p: f64 = (0..n).map(|i| self.sent[j][i] * qd[i]).sum();
                    (dt * p).max(0.0)
                })
                .sum();
            // What the level would be after this tick for a share `β` (its stored energy
            // paid, the upper bound applied) must keep room above the floor for the
            // torques in flight and for what the command commits the tank to.
            let available = self.level - w + self.h_eff_prev;
            let blend = Blend {
                control,
                damping: dissipative,
                delta,
                qd,
                ramp,
                dt,
            };
            let (upper, floor) = (self.cfg.upper_j, self.cfg.floor_j);
            let fits = |beta: f64| {
                let after = (available - beta * stored).min(upper);
                after - floor - in_flight >= blend.commitment(beta)
            };
            let most = if available.is_nan() || !fits(0.0) {
                0.0
            } else if fits(1.0) {
                1.0
            } else {
                // The largest share that fits (the cost grows with the share).
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..BISECTIONS {
                    let mid = 0.5 * (lo + hi);
                    if fits(mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                lo
            };
            most.min(self.scale + dt / self.cfg.recover_s)
                .clamp(0.0, 1.0)
        } else {
            1.0
        };
        self.dissipative = [0.0; MAX_JOINTS];
        if !controller {
            // The hold: its damping guarded by the observer, its spring about the fixed
            // hold pose (conservative) left alone.
            for i in 0..n {
                self.dissipative[i] = delta * dissipative[i];
                control[i] -= (1.0 - delta) * dissipative[i];
            }
        } else if scale < 1.0 {
            for i in 0..n {
                self.dissipative[i] = (1.0 - scale) * delta * dissipative[i];
                control[i] = scale * control[i] + self.dissipative[i];
            }
        }
        // In the hold the command is the hold element alone, accounted by its observer.
        let h_eff = if controller { scale * stored } else { 0.0 };
        let defect = w + h_eff - self.h_eff_prev;
        let defect = if defect.is_finite() { defect } else { 0.0 };
        self.level = (self.level - defect).min(self.cfg.upper_j);
        self.defect_sum += defect;
        self.paid_sum += defect.max(0.0);
        self.h_eff_prev = h_eff;
        self.scale = scale;
        self.q_prev[..n].copy_from_slice(&q[..n]);
        self.have_prev = true;
        let acting = scale < 1.0 || delta < 1.0;
        if acting {
            self.acting_ticks += 1;
        }
        TankTick {
            level: self.level,
            defect,
            scale,
            damping_scale: delta,
            acting,
        }
    }

    /// Records the control torque sent this tick (after the safety stage, gravity
    /// feed-forward excluded, N·m, dim `n`): it acts `port_delay` periods later. The tank
    /// accounts for the controller's share only: the hold damping it blended in is passive
    /// on its own and its dissipation does not refill the tank (else the controller could
    /// spend again what the damping took from the arm, burst after burst).
    pub fn record_sent(&mut self, control: &[f64]) {
        self.damping_sent.rotate_right(1);
        self.damping_sent[0] = self.damping_now;
        self.sent.rotate_right(1);
        let n = self.n;
        self.sent[0] = [0.0; MAX_JOINTS];
        for ((s, c), d) in self.sent[0][..n]
            .iter_mut()
            .zip(control)
            .zip(&self.dissipative)
        {
            *s = if c.is_finite() { *c - *d } else { 0.0 };
        }
    }
}

#[cfg(test)]
#[path = "tank_tests.rs"]
mod tests;
