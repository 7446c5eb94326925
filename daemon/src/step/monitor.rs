//! The divergence monitor: bounds checked every running tick on what the robot and the
//! virtual mechanism do, independent of the controller's own checks (its certificate, its
//! errors). A breach moves the lifecycle to a safe hold (the hold torque `g(q) − K sat(q̂ −
//! q_h) − D v̂` holds the arm at the pose of the tick before), disarms, and is reported as a fault event naming the bound
//! and the value; `arm` resumes with the controller re-initialised from the robot state.
//!
//! | bound | default | why |
//! |---|---|---|
//! | `joint_speed` | 2.0 rad/s | below the Panda's own limits (2.175 rad/s joints 1–4, 2.61 rad/s 5–7); nominal surgical motion is below 0.5 rad/s |
//! | `extension_speed_linear` | 1.0 m/s | a virtual slider or insertion depth moving faster than any instrument does |
//! | `extension_speed_angular` | 10 rad/s | a virtual instrument's rotation about the RCM |
//! | virtual joints' range | the mechanism's own limits | the slider's range, the virtual instrument's joint limits |
//! | `rcm_distance_m` | 0.025 m (mechanisms with a dynamic extension only) | shaft farther from the RCM than any mechanism here allows (the relaxed RCM's ±15 mm square reaches 21.2 mm) |
//! | `stored_energy_j` | 5 J | nominal runs store well below 0.1 J; the passivity tank's upper bound is 10 J |
//! | `safety_fraction` over `safety_window_s` | 0.5 over 0.2 s | the safety stage changing the torque on most ticks for longer than a blend-in |
//! | `joint_acceleration` over `acceleration_window_s` | 8 rad/s² RMS over 0.005 s (off for `joint_hold`) | an oscillation the controller pumps against a stiff contact (a body wall of 10⁶ N/m: near 160 Hz, growing about 20x per 100 ms) is large in acceleration long before it is in speed or energy. Nominal runs at 1 kHz reach 1.7 rad/s² (PE, VI, relaxed RCM, ideal plant, 10 s each, as judged): 4.7x margin; the wall run is held 36–45 ms after its onset by it (`docs/daemon.md`: the runs, and the ones whose onset fell in a blend). Not checked during a blend with the hold. Judged on the velocity smoothed over three samples (`Monitor::acceleration`): a differenced 10 µrad encoder (the `franka` preset's default sensors) makes 13–15 rad/s² in the raw difference, 4.2–4.6 rad/s² smoothed (nominal runs, `config/trocard-1khz.toml`) |
//! | `paid_energy_j` over `paid_window_s` | `inf` (off) over 0.01 s | the energy the passivity tank paid (sum of its positive defects) over the last window: a controller creating energy. Off by default: nominal runs at 1 kHz on the ideal plant pay at most 0.97 mJ per 10 ms, so 0.002 J has 2x margin there, but a single position glitch (`u·Δq`), the `franka` preset's accounting (7.6 mJ) and the scripted-plant fault tests pay more, and it would disarm where the loop rides through |
//!
//! Each bound can be set per mechanism (`[monitor.mechanism.NAME]`); `inf` disables one
//! (by default `joint_acceleration` for [`JOINT_HOLD`]).
//! No allocation on the RT thread: the per-mechanism table is built at start-up and only
//! read (a string comparison per entry) when the active mechanism changes.

use serde::Deserialize;
use trocar_dynamics::{Data, FrameId, Model};
use trocar_mechanism::task::shaft_distance;
use trocar_mechanism::{ExtensionKind, Mechanism};
use trocar_protocol::{MAX_EXTENSION, MAX_JOINTS, MonitorBound};

use super::monitor_section::MonitorSection;
use super::window::{SLOTS, Window};

/// The bounds one mechanism runs under (`inf`: not checked).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorBounds {
    /// Largest robot joint speed, rad/s (m/s for a prismatic joint).
    pub joint_speed: f64,
    /// Largest speed of a linear virtual joint (slider, insertion depth), m/s.
    pub extension_speed_linear: f64,
    /// Largest speed of an angular virtual joint, rad/s.
    pub extension_speed_angular: f64,
    /// Check the virtual joints against the mechanism's own range.
    pub extension_range: bool,
    /// Largest distance of the instrument shaft from the mechanism's RCM, m (checked for
    /// mechanisms with a dynamic extension, which are the ones holding the shaft there).
    pub rcm_distance_m: f64,
    /// Largest energy stored in the virtual mechanism, J.
    pub stored_energy_j: f64,
    /// Largest share of safety-limited ticks over `safety_window_s`, 0..=1.
    pub safety_fraction: f64,
    /// Window of the safety-limiting share (exponential average), s.
    pub safety_window_s: f64,
    /// Largest energy the passivity tank paid (sum of its positive defects) over the last
    /// `paid_window_s`, J.
    pub paid_energy_j: f64,
    /// Sliding window of `paid_energy_j`, s (at most [`MAX_PAID_WINDOW_S`]).
    pub paid_window_s: f64,
    /// Largest RMS over `acceleration_window_s` of the largest joint acceleration
    /// `max_i |Δq̇_i| / Δt` between consecutive fresh samples, rad/s² (m/s² prismatic).
    pub joint_acceleration: f64,
    /// Sliding window of `joint_acceleration`, s (at most [`MAX_PAID_WINDOW_S`]).
    pub acceleration_window_s: f64,
}

/// The joint-space hold, `joint_acceleration` off by default (its wrist springs pass 8 rad/s²
/// under a steady push: `docs/daemon.md`); a written `[monitor.mechanism]` replaces this.
pub const JOINT_HOLD: &str = "joint_hold";

/// Longest window of the paid energy and of the joint acceleration, s.
pub const MAX_PAID_WINDOW_S: f64 = 0.1;

impl Default for MonitorBounds {
    fn default() -> Self {
        Self {
            joint_speed: 2.0,
            extension_speed_linear: 1.0,
            extension_speed_angular: 10.0,
            extension_range: true,
            rcm_distance_m: 0.025,
            stored_energy_j: 5.0,
            safety_fraction: 0.5,
            safety_window_s: 0.2,
            paid_energy_j: f64::INFINITY,
            paid_window_s: 0.01,
            joint_acceleration: 8.0,
            acceleration_window_s: 0.005,
        }
    }
}

/// A `[monitor]` value that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config `monitor.{key}`: {message}")]
pub struct MonitorConfigError {
    /// Key (`joint_speed`, or `mechanism.NAME.joint_speed`).
    pub key: String,
    /// What is wrong, with the value.
    pub message: String,
}

impl MonitorBounds {
    /// Checks every bound (each > 0 or `inf`, fractions in (0, 1]); `prefix` starts the
    /// key named in the error (`mechanism.NAME.`).
    pub(crate) fn validate(&self, prefix: &str) -> Result<(), MonitorConfigError> {
        let err = |key: &str, message: String| {
            Err(MonitorConfigError {
                key: format!("{prefix}{key}"),
                message,
            })
        };
        for (key, v, unit) in [
            ("joint_speed", self.joint_speed, "rad/s"),
            ("extension_speed_linear", self.extension_speed_linear, "m/s"),
            (
                "extension_speed_angular",
                self.extension_speed_angular,
                "rad/s",
            ),
            ("rcm_distance_m", self.rcm_distance_m, "m"),
            ("stored_energy_j", self.stored_energy_j, "J"),
            ("paid_energy_j", self.paid_energy_j, "J"),
            ("joint_acceleration", self.joint_acceleration, "rad/s²"),
        ] {
            // NaN fails both; `inf` (TOML `inf`) turns the bound off.
            if v.is_nan() || v <= 0.0 {
                return err(key, format!("{v} {unit} must be > 0 (inf: off)"));
            }
        }
        if !(self.safety_fraction > 0.0 && self.safety_fraction <= 1.0) {
            return err(
                "safety_fraction",
                format!("{} must be in (0, 1]", self.safety_fraction),
            );
        }
        if !(self.safety_window_s.is_finite() && self.safety_window_s > 0.0) {
            return err(
                "safety_window_s",
                format!("{} s must be finite and > 0", self.safety_window_s),
            );
        }
        for (key, v) in [
            ("paid_window_s", self.paid_window_s),
            ("acceleration_window_s", self.acceleration_window_s),
        ] {
            if !(v > 0.0 && v <= MAX_PAID_WINDOW_S) {
                return err(
                    key,
                    format!("{v} s must be > 0 and at most {MAX_PAID_WINDOW_S} s"),
                );
            }
        }
        Ok(())
    }
}

/// A breach: which bound, the value, the limit, and the joint (or virtual joint) index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Breach {
    /// The bound.
    pub bound: MonitorBound,
    /// The value found (units of the bound).
    pub value: f64,
    /// The limit it exceeded.
    pub limit: f64,
    /// Joint or virtual-joint index (0 when not per joint).
    pub index: u32,
}

/// What the monitor watches of a mechanism: its virtual joints' kinds and range, and its
/// RCM with the shaft's frames. Built off the RT thread with the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Watch {
    n_ext: usize,
    /// Per virtual joint: linear (m) or angular (rad).
    ext_linear: [bool; MAX_EXTENSION],
    ext_lower: [f64; MAX_EXTENSION],
    ext_upper: [f64; MAX_EXTENSION],
    /// RCM (world, m), instrument base and tip frames: mechanisms with a dynamic extension.
    rcm: Option<([f64; 3], FrameId, FrameId)>,
}

impl Watch {
    /// For `mechanism` on the robot `model` (allocates: call off the RT thread).
    pub fn of(mechanism: &Mechanism, model: &Model) -> Self {
        let kind = mechanism.extension_kind();
        let n_ext = mechanism.n_extension().min(MAX_EXTENSION);
        let mut w = Watch {
            n_ext,
            ext_linear: [true; MAX_EXTENSION],
            ext_lower: [f64::NEG_INFINITY; MAX_EXTENSION],
            ext_upper: [f64::INFINITY; MAX_EXTENSION],
            rcm: None,
        };
        if kind == ExtensionKind::VirtualInstrument {
            // Two rotations about the RCM (rad), then the insertion depth (m).
            w.ext_linear[..3].copy_from_slice(&[false, false, true]);
        }
        let nq = mechanism.n_joints();
        let (lo, hi) = (mechanism.lower_limits(), mechanism.upper_limits());
        for e in 0..n_ext {
            if let (Some(l), Some(h)) = (lo.get(nq + e), hi.get(nq + e)) {
                w.ext_lower[e] = *l;
                w.ext_upper[e] = *h;
            }
        }
        if kind != ExtensionKind::None {
            let p = &mechanism.config().parameters;
            if let (Some(base), Some(tip)) =
                (model.frame_id(&p.base_frame), model.frame_id(&p.tip_frame))
            {
                let r = mechanism.rcm();
                w.rcm = Some(([r.x, r.y, r.z], base, tip));
            }
        }
        w
    }
}

#[derive(Debug, Clone, Copy)]
struct Watched {
    mechanism_id: u64,
    bounds: MonitorBounds,
    watch: Watch,
}

/// The monitor's state: the bounds of the active mechanism, the safety-limiting average
/// and the window of the energy the tank paid.
#[derive(Debug)]
pub(crate) struct Monitor {
    section: MonitorSection,
    watched: Option<Watched>,
    limited_share: f64,
    /// Windows of the paid energy (J) and the squared largest joint acceleration.
    paid: Window,
    accel: Window,
    /// The joint velocities of the last checked ticks in a row (rad/s), newest first:
    /// the first `seen` are valid.
    qd_prev: [[f64; MAX_JOINTS]; 3],
    seen: usize,
    /// The last judged windowed RMS of the joint acceleration, rad/s² (0 before one).
    #[cfg_attr(not(test), allow(dead_code))]
    last_acceleration: f64,
    /// Breaches since start.
    pub breaches: u64,
    /// The last breach.
    pub last: Option<Breach>,
}

/// What one tick of the monitor looks at (dims `n`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Observed<'a> {
    /// Joint positions, rad.
    pub q: &'a [f64],
    /// Joint velocities, rad/s.
    pub qd: &'a [f64],
    /// Virtual joints' positions (m or rad; empty without a mechanism tick).
    pub ext_q: &'a [f64],
    /// Their velocities.
    pub ext_qd: &'a [f64],
    /// Stored energy of the virtual mechanism, J.
    pub stored: f64,
    /// The safety stage changed the torque this tick.
    pub limited: bool,
    /// The passivity tank's defect of the last period, J (> 0: energy created, paid).
    pub defect: f64,
    /// Period, s.
    pub dt: f64,
    /// Check the joint acceleration (false during a blend with the hold: entering
    /// `running` at a moving state, e.g. after a plant fault, is the ramp's transient).
    pub check_acceleration: bool,
}

impl Monitor {
    /// A monitor with `section`'s bounds (valid).
    pub fn new(section: MonitorSection) -> Self {
        Self {
            section,
            watched: None,
            limited_share: 0.0,
            paid: Window::new(),
            accel: Window::new(),
            qd_prev: [[0.0; MAX_JOINTS]; 3],
            seen: 0,
            last_acceleration: 0.0,
            breaches: 0,
            last: None,
        }
    }

    /// Starts watching the mechanism `name` (id `mechanism_id`, what to watch: `watch`)
    /// unless it is watched already; no allocation.
    pub fn select(&mut self, mechanism_id: u64, name: &str, watch: &Watch) {
        if self.watched.is_some_and(|w| w.mechanism_id == mechanism_id) {
            return;
        }
        self.watched = Some(Watched {
            mechanism_id,
            bounds: self.section.bounds_for(name),
            watch: *watch,
        });
        self.reset();
    }

    /// Restarts the safety-limiting average and the paid-energy and acceleration windows
    /// (entering `running`).
    pub fn reset(&mut self) {
        self.limited_share = 0.0;
        self.paid.clear();
        self.forget_state();
    }

    /// The windowed RMS of the joint acceleration at the last tick that judged it, rad/s².
    #[cfg_attr(not(test), allow(dead_code))]
    pub fn last_acceleration(&self) -> f64 {
        self.last_acceleration
    }

    /// Forgets the last joint velocities (a stale sample or an unchecked tick before).
    pub fn forget_state(&mut self) {
        self.seen = 0;
        self.accel.clear();
    }

    /// Checks one running tick; the first bound breached, if any (`data`: scratch for the
    /// forward kinematics of the RCM distance).
    pub fn check(&mut self, o: &Observed<'_>, model: &Model, data: &mut Data) -> Option<Breach> {
        if !self.section.enabled {
            return None;
        }
        let w = self.watched?;
        let b = w.bounds;
        let a = (o.dt / b.safety_window_s).clamp(0.0, 1.0);
        self.limited_share += a * (f64::from(u8::from(o.limited)) - self.limited_share);
        // A window in ticks (a fresh sample's `dt` is at least 1 ns; NaN gives 1 tick).
        let ticks = |window: f64| (window / o.dt).round().clamp(1.0, SLOTS as f64) as usize;
        let paid = self.paid.push(o.defect, ticks(b.paid_window_s)).0;
        let accel = if o.check_acceleration {
            self.acceleration(o, ticks(b.acceleration_window_s))
        } else {
            self.forget_state();
            None
        };
        let breach = first_breach(&w, o, self.limited_share, paid, accel, model, data);
        if let Some(x) = breach {
            self.breaches += 1;
            self.last = Some(x);
        }
        breach
    }
}

impl Monitor {
    /// This tick's RMS over the last `ticks` ticks of the largest joint acceleration
    /// (rad/s², a non-finite one counts as 0) and the joint of this tick's largest; `None`
    /// until three checked ticks precede this one.
    ///
    /// The acceleration is that of the velocity smoothed over three samples,
    /// `v̄_k = (q̇_k + 2 q̇_(k-1) + q̇_(k-2)) / 4` (gain `cos²(ωT/2)`: 1 at rest, 0.77 at
    /// 160 Hz and 1 kHz, 0 at the Nyquist frequency), so `|v̄_k - v̄_(k-1)| / T =
    /// |q̇_k + q̇_(k-1) - q̇_(k-2) - q̇_(k-3)| / (4 T)`. A differenced encoder's quantisation
    /// noise lies mostly near the Nyquist frequency: its RMS through this is a quarter of
    /// that of the raw difference (for independent errors `e`, the second difference has
    /// the power of `(2 - 2 cos ωT)²`, 6 on average, here `sin⁴ ωT`, 3/8), while a motion
    /// or an oscillation well below 500 Hz keeps most of its amplitude, one sample later.
    fn acceleration(&mut self, o: &Observed<'_>, ticks: usize) -> Option<(f64, usize)> {
        let n = o.qd.len().min(MAX_JOINTS);
        let mut now = [0.0; MAX_JOINTS];
        now[..n].copy_from_slice(&o.qd[..n]);
        let prev = self.qd_prev;
        let seen = self.seen;
        self.qd_prev = [now, prev[0], prev[1]];
        self.seen = (seen + 1).min(3);
        if seen < 3 || o.dt.is_nan() || o.dt <= 0.0 {
            return None;
        }
        let (mut largest, mut joint) = (0.0f64, 0usize);
        for i in 0..n {
            let a = (now[i] + prev[0][i] - prev[1][i] - prev[2][i]).abs() / (4.0 * o.dt);
            if a > largest {
                (largest, joint) = (a, i);
            }
        }
        let (sum, m) = self.accel.push(largest * largest, ticks);
        self.last_acceleration = (sum / m as f64).sqrt();
        Some((self.last_acceleration, joint))
    }
}

#[allow(clippy::too_many_arguments)]
fn first_breach(
    w: &Watched,
    o: &Observed<'_>,
    limited_share: f64,
    paid: f64,
    accel: Option<(f64, usize)>,
    model: &Model,
    data: &mut Data,
) -> Option<Breach> {
    let b = &w.bounds;
    let w = &w.watch;
    let breach = |bound, value, limit, index: usize| {
        Some(Breach {
            bound,
            value,
            limit,
            index: index as u32,
        })
    };
    let n = o.qd.len().min(MAX_JOINTS);
    for (i, v) in o.qd[..n].iter().enumerate() {
        if v.abs() > b.joint_speed {
            return breach(MonitorBound::JointSpeed, v.abs(), b.joint_speed, i);
        }
    }
    let e = w.n_ext.min(o.ext_q.len()).min(o.ext_qd.len());
    for i in 0..e {
        let (x, lo, hi) = (o.ext_q[i], w.ext_lower[i], w.ext_upper[i]);
        if b.extension_range && (x < lo || x > hi) {
            let beyond = if x < lo { lo - x } else { x - hi };
            return breach(MonitorBound::ExtensionRange, beyond, 0.0, i);
        }
        let limit = if w.ext_linear[i] {
            b.extension_speed_linear
        } else {
            b.extension_speed_angular
        };
        if o.ext_qd[i].abs() > limit {
            return breach(MonitorBound::ExtensionSpeed, o.ext_qd[i].abs(), limit, i);
        }
    }
    if let Some((rcm, base, tip)) = w.rcm.filter(|_| b.rcm_distance_m.is_finite()) {
        let d = shaft_distance(model, data, o.q, base, tip, &rcm.into());
        if d.is_nan() || d > b.rcm_distance_m {
            return breach(MonitorBound::RcmDistance, d, b.rcm_distance_m, 0);
        }
    }
    if o.stored > b.stored_energy_j {
        return breach(MonitorBound::StoredEnergy, o.stored, b.stored_energy_j, 0);
    }
    if paid > b.paid_energy_j {
        return breach(MonitorBound::PaidEnergy, paid, b.paid_energy_j, 0);
    }
    if let Some((a, joint)) = accel.filter(|a| a.0 > b.joint_acceleration) {
        return breach(
            MonitorBound::JointAcceleration,
            a,
            b.joint_acceleration,
            joint,
        );
    }
    if limited_share > b.safety_fraction {
        return breach(
            MonitorBound::SafetyLimiting,
            limited_share,
            b.safety_fraction,
            0,
        );
    }
    None
}

#[cfg(test)]
#[path = "monitor_tests.rs"]
mod tests;
