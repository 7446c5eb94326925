//! The non-RT thread: serves the command service, validates and builds gain sets and
//! controllers, hands them to the RT thread and drops the retired ones, turns RT reports
//! into events, publishes the status, pings the systemd watchdog while the RT loop makes
//! progress, and handles SIGTERM (ramp to hold, exit) and SIGHUP (reload through the same
//! validated path as a swap).
//!
//! Every request gets exactly one answer. A request is accepted only once the RT thread
//! confirmed the swap at a tick boundary (or, with no plant sample to tick on, once the
//! controller was queued while nothing of the old one was on the robot); a rejected
//! request changes nothing.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use trocar_dynamics::Model;
use trocar_mechanism::{Controller, GainSet, Mechanism, Reference};
use trocar_protocol::{
    COMMAND_REASON_CAPACITY, CommandKind, CommandRequest, CommandResponse, Event, EventKind,
    PROTOCOL_VERSION, ProtocolError, Status, monotonic_ns,
};

use crate::config::{DaemonConfig, ReferenceConfig};
use crate::lifecycle::{HoldReason, Lifecycle};
use crate::notify;
use crate::ports::{ActiveCommand, ControlPorts};
use crate::shared::{RtCommand, RtReport, RtShared, SwapKind};
use crate::step::{ControlChannels, Prepared};
use crate::validate::{self, Refusal, Stability};

/// How long a command waits for the RT thread to confirm, beyond the ramp.
const ACK_TIMEOUT: Duration = Duration::from_secs(2);
/// Status publishing period.
const STATUS_PERIOD: Duration = Duration::from_millis(50);

/// What the RT thread runs (as far as the non-RT thread knows from its confirmations).
#[derive(Debug, Clone)]
pub struct ActiveSet {
    /// The mechanism.
    pub mechanism: Arc<Mechanism>,
    /// Its gains.
    pub gains: GainSet,
    /// Mechanism id.
    pub mechanism_id: u64,
    /// Gain-set id.
    pub gain_set_id: u64,
    /// Mechanism name for status.
    pub mechanism_name: String,
    /// Gain-set name for status.
    pub gain_set_name: String,
}

/// A controller configuration to validate and swap in.
#[derive(Debug, Clone)]
pub struct SwapRequest {
    /// New mechanism (`None`: keep the active one, new gains only).
    pub mechanism: Option<Arc<Mechanism>>,
    /// Gains (validated against the mechanism that will run them).
    pub gains: GainSet,
    /// Name of the gain set for status.
    pub gain_set_name: String,
}

/// The `SetMechanism` payload when it is not a bare mechanism definition: any of a new
/// mechanism (preset or definition), gains for it (or for the active mechanism) and a new
/// reference. Serialised by `trocarctl`.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerDocument {
    /// Mechanism preset name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// Mechanism definition (TOML text of a mechanism file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mechanism_toml: Option<String>,
    /// Name of the mechanism file, for error messages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mechanism_source: Option<String>,
    /// Gain preset name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains_preset: Option<String>,
    /// Gain set (TOML text of a gain file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains_toml: Option<String>,
    /// Name of the gain file, for error messages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains_source: Option<String>,
    /// New reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceDocument>,
}

/// A reference in a [`ControllerDocument`].
#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceDocument {
    /// `eight`, `hold` or `point`.
    pub kind: crate::config::ReferenceKind,
    /// Target of `point`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
}

impl ReferenceDocument {
    /// The trajectory, or why not.
    pub fn to_config(self) -> Result<ReferenceConfig, String> {
        use crate::config::ReferenceKind as K;
        match (self.kind, self.position) {
            (K::Eight, None) => Ok(ReferenceConfig::Eight),
            (K::Hold, None) => Ok(ReferenceConfig::Hold),
            (K::Point, Some(p)) if p.iter().all(|x| x.is_finite()) => Ok(ReferenceConfig::Point(p)),
            (K::Point, Some(p)) => Err(format!("reference.position {p:?} must be finite")),
            (K::Point, None) => {
                Err("reference kind \"point\" needs position = [x, y, z] (m)".into())
            }
            (_, Some(_)) => Err("reference.position is only used with kind = \"point\"".into()),
        }
    }
}

/// The `Ping` payload.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct PingDocument {
    /// `"gains"`: answer with the active gain set as a gain file.
    query: Option<String>,
}

/// The outcome of handling one request.
struct Outcome {
    accepted: bool,
    reason: String,
}

impl Outcome {
    fn ok(reason: impl Into<String>) -> Self {
        Self {
            accepted: true,
            reason: reason.into(),
        }
    }
    fn no(reason: impl Into<String>) -> Self {
        Self {
            accepted: false,
            reason: reason.into(),
        }
    }
}

/// Signals seen by the process.
#[derive(Debug, Clone)]
pub struct Signals {
    /// SIGTERM or SIGINT.
    pub term: Arc<AtomicBool>,
    /// SIGHUP (cleared when handled).
    pub hup: Arc<AtomicBool>,
}

/// The non-RT side.
#[derive(Debug)]
pub struct Control {
    cfg: DaemonConfig,
    config_path: Option<PathBuf>,
    model: Arc<Model>,
    ch: ControlChannels,
    shared: Arc<RtShared>,
    ports: ControlPorts,
    active: Option<ActiveSet>,
    pending: Option<ActiveSet>,
    initial: Option<SwapRequest>,
    next_mechanism_id: u64,
    next_gain_set_id: u64,
    event_seq: u64,
    last_status: Instant,
    last_published_lifecycle: Lifecycle,
    watchdog: Option<Duration>,
    last_ping: Instant,
    last_progress: u64,
    ready_sent: bool,
    stop_sent: bool,
    error_events: u64,
    status_line: String,
}

/// How the daemon ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    /// SIGTERM handled: ramped to hold and stopped.
    Clean,
    /// The initial controller was refused at the plant's pose.
    InitialRejected(String),
    /// The RT thread ended on its own (error).
    RtEnded,
}

fn mechanism_display(m: &Mechanism) -> String {
    m.name().to_string()
}

impl Control {
    /// The non-RT side for `cfg` (loaded from `config_path`), with the initial controller
    /// `initial` (validated structurally; checked at the plant's pose once it is seen).
    pub fn new(
        cfg: DaemonConfig,
        config_path: Option<PathBuf>,
        model: Arc<Model>,
        ch: ControlChannels,
        shared: Arc<RtShared>,
        ports: ControlPorts,
        initial: SwapRequest,
    ) -> Self {
        Self {
            cfg,
            config_path,
            model,
            ch,
            shared,
            ports,
            active: None,
            pending: None,
            initial: Some(initial),
            next_mechanism_id: 1,
            next_gain_set_id: 1,
            event_seq: 0,
            last_status: Instant::now() - STATUS_PERIOD,
            last_published_lifecycle: Lifecycle::Starting,
            watchdog: notify::watchdog_interval(),
            last_ping: Instant::now(),
            last_progress: 0,
            ready_sent: false,
            stop_sent: false,
            error_events: 0,
            status_line: String::new(),
        }
    }

    /// Builds the initial [`SwapRequest`] from the `[controller]` section (no pose needed).
    pub fn initial_request(cfg: &DaemonConfig, model: &Arc<Model>) -> anyhow::Result<SwapRequest> {
        use anyhow::Context;
        let c = &cfg.controller;
        let mech = match (&c.mechanism, &c.mechanism_file) {
            (_, Some(path)) => Mechanism::from_file(path, model.clone())
                .with_context(|| "config `controller.mechanism_file`".to_string())?,
            (Some(name), None) => Mechanism::preset(name, model.clone())
                .with_context(|| "config `controller.mechanism`".to_string())?,
            (None, None) => anyhow::bail!("config `controller.mechanism`: no mechanism given"),
        };
        let (gains, gain_set_name) = match (&c.gains, &c.gains_file) {
            (_, Some(path)) => (
                GainSet::from_file(&mech, path)
                    .with_context(|| "config `controller.gains_file`".to_string())?,
                path.file_stem()
                    .map_or("gains".into(), |s| s.to_string_lossy().into_owned()),
            ),
            (Some(name), None) => (
                GainSet::preset(&mech, name)
                    .with_context(|| "config `controller.gains`".to_string())?,
                name.clone(),
            ),
            (None, None) => (
                GainSet::default_for(&mech).with_context(|| {
                    "config `controller.gains` (the mechanism's default)".to_string()
                })?,
                mech.default_gains().unwrap_or("default").to_string(),
            ),
        };
        validate::check_caps(&mech, &gains, &cfg.limits)
            .with_context(|| "config `controller.gains`".to_string())?;
        // Must be buildable now.
        Controller::new(Arc::new(mech.clone()), &gains)
            .map_err(|e| anyhow::anyhow!("config `controller`: {e}"))?;
        Ok(SwapRequest {
            mechanism: Some(Arc::new(mech)),
            gains,
            gain_set_name,
        })
    }

    fn lifecycle(&self) -> Lifecycle {
        self.shared.lifecycle()
    }

    fn ids(&self) -> (u64, u64) {
        self.active
            .as_ref()
            .map_or((0, 0), |a| (a.mechanism_id, a.gain_set_id))
    }

    fn event(&mut self, kind: EventKind, plant_seq: u64, old: u64, new: u64, code: u32, msg: &str) {
        let mut e = Event::new(kind, self.event_seq, monotonic_ns()).with_message(msg);
        e.plant_seq = plant_seq;
        e.old_id = old;
        e.new_id = new;
        e.code = code;
        self.event_seq += 1;
        if let Err(err) = self.ports.publish_event(&e) {
            eprintln!("trocard: cannot publish event: {err}");
        }
    }

    /// Handles every pending RT report; returns true if one confirmed or refused the
    /// pending swap `(mechanism_id, gain_set_id)`.
    fn pump_reports(&mut self, waiting: Option<(u64, u64)>) -> Option<Result<(), String>> {
        let mut result = None;
        while let Ok(r) = self.ch.reports.pop() {
            match r {
                RtReport::Lifecycle {
                    from,
                    to,
                    reason,
                    plant_seq,
                } => {
                    let msg = if reason == HoldReason::None {
                        format!("{} -> {}", from.name(), to.name())
                    } else {
                        format!("{} -> {}: {}", from.name(), to.name(), reason.text())
                    };
                    eprintln!("trocard: lifecycle {msg} (plant seq {plant_seq})");
                    self.event(
                        EventKind::LifecycleChange,
                        plant_seq,
                        from.wire().as_u8() as u64,
                        to.wire().as_u8() as u64,
                        reason as u32,
                        &msg,
                    );
                    if to == Lifecycle::Faulted && from != Lifecycle::Faulted {
                        self.event(EventKind::Fault, plant_seq, 0, 0, reason as u32, &msg);
                    }
                    if from == Lifecycle::Faulted && to != Lifecycle::Faulted {
                        self.event(EventKind::FaultCleared, plant_seq, 0, 0, 0, &msg);
                    }
                    self.last_status = Instant::now() - STATUS_PERIOD;
                }
                RtReport::Swapped {
                    kind,
                    mechanism_id,
                    gain_set_id,
                    old_mechanism_id,
                    old_gain_set_id,
                    plant_seq,
                } => {
                    if let Some(p) = self.pending.take() {
                        if p.mechanism_id == mechanism_id && p.gain_set_id == gain_set_id {
                            self.active = Some(p);
                        } else {
                            self.pending = Some(p);
                        }
                    }
                    let (name_m, name_g) = self
                        .active
                        .as_ref()
                        .map_or((String::new(), String::new()), |a| {
                            (a.mechanism_name.clone(), a.gain_set_name.clone())
                        });
                    let msg = format!(
                        "mechanism '{name_m}' ({mechanism_id}), gains '{name_g}' ({gain_set_id})"
                    );
                    eprintln!("trocard: swapped in at plant seq {plant_seq}: {msg}");
                    if kind == SwapKind::Mechanism {
                        self.event(
                            EventKind::MechanismSwap,
                            plant_seq,
                            old_mechanism_id,
                            mechanism_id,
                            0,
                            &msg,
                        );
                    }
                    self.event(
                        EventKind::GainSwap,
                        plant_seq,
                        old_gain_set_id,
                        gain_set_id,
                        0,
                        &msg,
                    );
                    if waiting == Some((mechanism_id, gain_set_id)) {
                        result = Some(Ok(()));
                    }
                    self.last_status = Instant::now() - STATUS_PERIOD;
                }
                RtReport::SwapFailed {
                    mechanism_id,
                    gain_set_id,
                    error,
                } => {
                    let msg = format!("controller could not start at the robot's pose: {error}");
                    eprintln!("trocard: swap refused by the RT thread: {msg}");
                    if self.pending.as_ref().is_some_and(|p| {
                        p.mechanism_id == mechanism_id && p.gain_set_id == gain_set_id
                    }) {
                        self.pending = None;
                    }
                    if waiting == Some((mechanism_id, gain_set_id)) {
                        result = Some(Err(msg));
                    }
                }
                RtReport::Reference { target, plant_seq } => {
                    eprintln!("trocard: reference {target:?} from plant seq {plant_seq}");
                    if waiting == Some((0, 0)) {
                        result = Some(Ok(()));
                    }
                }
                RtReport::ControllerError { error, plant_seq } => {
                    self.error_events += 1;
                    if self.error_events <= 10 || self.error_events.is_power_of_two() {
                        eprintln!(
                            "trocard: controller error at plant seq {plant_seq} (hold torque used): {error} [{} so far]",
                            self.error_events
                        );
                    }
                }
                RtReport::RecoverSent { plant_seq } => {
                    eprintln!(
                        "trocard: plant faulted; FLAG_RECOVER sent answering seq {plant_seq}"
                    );
                }
                RtReport::Stopped { plant_seq } => {
                    eprintln!("trocard: stop ramp done at plant seq {plant_seq}");
                }
            }
        }
        self.ch.preparer.collect_retired();
        result
    }

    /// Sends a prepared controller and waits for the RT thread's answer.
    fn swap_and_wait(&mut self, prepared: Box<Prepared>, set: ActiveSet) -> Result<(), String> {
        let ids = (set.mechanism_id, set.gain_set_id);
        self.pending = Some(set);
        if let Err(back) = self.ch.preparer.send(prepared) {
            drop(back);
            self.pending = None;
            return Err("busy: the previous swap has not been applied yet".into());
        }
        let deadline =
            Instant::now() + ACK_TIMEOUT + Duration::from_secs_f64(self.cfg.limits.ramp_s);
        loop {
            if let Some(r) = self.pump_reports(Some(ids)) {
                return r;
            }
            self.housekeeping();
            if self.shared.finished.load(Ordering::Acquire) {
                return Err("the RT loop has ended".into());
            }
            if Instant::now() >= deadline {
                // Still queued: it will be applied at the next tick boundary; say so.
                return Err(
                    "not confirmed in time by the RT thread (still queued; it applies at the next plant sample)"
                        .into(),
                );
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    /// Validates `req` at the current pose and swaps it in; the accepted reason.
    pub fn apply_swap(&mut self, req: SwapRequest) -> Result<String, String> {
        if self.ch.preparer.pending() > 0 || self.pending.is_some() {
            return Err("busy: the previous swap has not been applied yet".into());
        }
        let (mech, kind, mech_id, mech_name) = match (&req.mechanism, &self.active) {
            (Some(m), _) => (
                m.clone(),
                SwapKind::Mechanism,
                self.next_mechanism_id,
                mechanism_display(m),
            ),
            (None, Some(a)) => (
                a.mechanism.clone(),
                SwapKind::Gains,
                a.mechanism_id,
                a.mechanism_name.clone(),
            ),
            (None, None) => {
                return Err("no controller is active yet (waiting for the plant)".into());
            }
        };
        if req.gains.fingerprint() != mech.fingerprint() {
            return Err(format!(
                "gain set is for mechanism '{}', the active mechanism is '{}'",
                req.gains.mechanism(),
                mech.name()
            ));
        }
        validate::check_caps(&mech, &req.gains, &self.cfg.limits).map_err(|e| e.to_string())?;
        let stability = match self.shared.load_state() {
            Some(s) => {
                let q = &s.q[..s.n];
                let r = Reference::fixed(s.reference.into());
                validate::require_stable(
                    &mech,
                    &req.gains,
                    q,
                    &r,
                    self.cfg.rate_hz,
                    &self.cfg.limits,
                )
                .map_err(|e| e.to_string())?
            }
            None if !self.cfg.limits.sampled_stability_check => {
                Stability::NotChecked("disabled by limits.sampled_stability_check = false".into())
            }
            None => {
                return Err(Refusal::Check(
                    "no robot state received yet: the check needs the current pose".into(),
                )
                .to_string());
            }
        };
        let gain_id = self.next_gain_set_id;
        let prepared = Box::new(Prepared::build(
            &self.model,
            mech.clone(),
            &req.gains,
            kind,
            mech_id,
            gain_id,
        )?);
        let set = ActiveSet {
            mechanism: mech,
            gains: req.gains,
            mechanism_id: mech_id,
            gain_set_id: gain_id,
            mechanism_name: mech_name.clone(),
            gain_set_name: req.gain_set_name.clone(),
        };
        // Ids are used once, even if the swap fails.
        if kind == SwapKind::Mechanism {
            self.next_mechanism_id += 1;
        }
        self.next_gain_set_id += 1;
        self.swap_and_wait(prepared, set)?;
        Ok(format!(
            "active: mechanism '{mech_name}' (id {mech_id}), gains '{}' (id {gain_id}), blended in over {} s; {}",
            req.gain_set_name,
            self.cfg.limits.ramp_s,
            stability.describe()
        ))
    }

    fn send_rt(&mut self, c: RtCommand) -> Result<(), String> {
        self.ch
            .commands
            .push(c)
            .map_err(|_| "busy: the RT command queue is full".to_string())
    }

    fn set_reference(&mut self, r: ReferenceConfig) -> Result<String, String> {
        // Drain stale reports first so the acknowledgement is ours.
        self.pump_reports(None);
        self.send_rt(RtCommand::Reference(r))?;
        let deadline = Instant::now() + ACK_TIMEOUT;
        loop {
            if let Some(res) = self.pump_reports(Some((0, 0))) {
                return res.map(|()| format!("reference {r:?} is being blended in"));
            }
            self.housekeeping();
            if Instant::now() >= deadline {
                return Err("not confirmed in time by the RT thread".into());
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    fn gains_request(&self, text: &str, source: &str) -> Result<SwapRequest, String> {
        let Some(a) = &self.active else {
            return Err("no controller is active yet (waiting for the plant)".into());
        };
        let gains =
            GainSet::from_toml_str(&a.mechanism, text, source).map_err(|e| e.to_string())?;
        Ok(SwapRequest {
            mechanism: None,
            gain_set_name: gain_set_label(text, source),
            gains,
        })
    }

    fn controller_document(&mut self, text: &str) -> Result<String, String> {
        let table: toml::Table =
            toml::from_str(text).map_err(|e| format!("request payload: {e}"))?;
        let doc = if table.contains_key("spring_damper") {
            ControllerDocument {
                mechanism_toml: Some(text.to_string()),
                mechanism_source: Some("request".into()),
                ..ControllerDocument::default()
            }
        } else {
            toml::from_str::<ControllerDocument>(text)
                .map_err(|e| format!("request payload: {e}"))?
        };
        let reference = match doc.reference {
            Some(r) => Some(r.to_config()?),
            None => None,
        };
        let mech = match (&doc.preset, &doc.mechanism_toml) {
            (Some(_), Some(_)) => return Err("give `preset` or `mechanism_toml`, not both".into()),
            (Some(name), None) => {
                Some(Mechanism::preset(name, self.model.clone()).map_err(|e| e.to_string())?)
            }
            (None, Some(t)) => Some(
                Mechanism::from_toml_str(
                    t,
                    doc.mechanism_source.as_deref().unwrap_or("request"),
                    self.model.clone(),
                )
                .map_err(|e| e.to_string())?,
            ),
            (None, None) => None,
        };
        let mut replies = Vec::new();
        if let Some(mech) = mech {
            let (gains, name) = match (&doc.gains_preset, &doc.gains_toml) {
                (Some(_), Some(_)) => {
                    return Err("give `gains_preset` or `gains_toml`, not both".into());
                }
                (Some(p), None) => (
                    GainSet::preset(&mech, p).map_err(|e| e.to_string())?,
                    p.clone(),
                ),
                (None, Some(t)) => {
                    let src = doc.gains_source.as_deref().unwrap_or("request");
                    (
                        GainSet::from_toml_str(&mech, t, src).map_err(|e| e.to_string())?,
                        gain_set_label(t, src),
                    )
                }
                (None, None) => (
                    GainSet::default_for(&mech).map_err(|e| e.to_string())?,
                    mech.default_gains().unwrap_or("default").to_string(),
                ),
            };
            replies.push(self.apply_swap(SwapRequest {
                mechanism: Some(Arc::new(mech)),
                gains,
                gain_set_name: name,
            })?);
        } else if doc.gains_preset.is_some() || doc.gains_toml.is_some() {
            let req = match (&doc.gains_preset, &doc.gains_toml) {
                (Some(p), None) => {
                    let Some(a) = &self.active else {
                        return Err("no controller is active yet (waiting for the plant)".into());
                    };
                    SwapRequest {
                        mechanism: None,
                        gains: GainSet::preset(&a.mechanism, p).map_err(|e| e.to_string())?,
                        gain_set_name: p.clone(),
                    }
                }
                (None, Some(t)) => {
                    self.gains_request(t, doc.gains_source.as_deref().unwrap_or("request"))?
                }
                _ => return Err("give `gains_preset` or `gains_toml`, not both".into()),
            };
            replies.push(self.apply_swap(req)?);
        }
        if let Some(r) = reference {
            replies.push(self.set_reference(r)?);
        }
        if replies.is_empty() {
            return Err("request payload names no mechanism, gains or reference".into());
        }
        Ok(replies.join("; "))
    }

    fn active_gains_text(&self) -> Result<String, String> {
        let Some(a) = &self.active else {
            return Err("no controller is active yet".into());
        };
        let mut s = format!(
            "mechanism = {:?}\ndescription = {:?}\n\n[gains]\n",
            a.mechanism.name(),
            format!(
                "active gain set '{}' (id {})",
                a.gain_set_name, a.gain_set_id
            )
        );
        for i in 0..a.mechanism.n_springs() {
            s.push_str(&format!(
                "{} = {{ k = {:?}, c = {:?} }}\n",
                a.mechanism.spring_name(i),
                a.gains.k()[i],
                a.gains.c()[i]
            ));
        }
        if s.len() > COMMAND_REASON_CAPACITY {
            return Err(format!(
                "the active gain set is {} bytes as TOML, more than the {COMMAND_REASON_CAPACITY} bytes a response carries",
                s.len()
            ));
        }
        Ok(s)
    }

    fn handle(&mut self, req: &CommandRequest) -> Outcome {
        let kind = match req.kind() {
            Ok(k) => k,
            Err(ProtocolError::Version { got, expected, .. }) => {
                return Outcome::no(format!(
                    "protocol version {got} not spoken here: trocard speaks protocol version {expected}"
                ));
            }
            Err(e) => return Outcome::no(e.to_string()),
        };
        let payload = match req.payload() {
            Ok(p) => p.to_string(),
            Err(e) => return Outcome::no(e.to_string()),
        };
        let result = match kind {
            CommandKind::SetGains => self
                .gains_request(&payload, "request")
                .and_then(|r| self.apply_swap(r)),
            CommandKind::SetMechanism => self.controller_document(&payload),
            CommandKind::Activate => self.send_rt(RtCommand::Arm).map(|()| {
                format!(
                    "armed: running after {} fresh plant samples",
                    self.cfg.timing.recover_after
                )
            }),
            CommandKind::Deactivate => self.send_rt(RtCommand::Disarm).map(|()| {
                format!(
                    "disarmed: blending to the hold torque over {} s",
                    self.cfg.limits.ramp_s
                )
            }),
            CommandKind::ClearFault => self.send_rt(RtCommand::ClearFault).map(|()| {
                "fault cleared: the controller restarts from the robot state".to_string()
            }),
            CommandKind::Ping => {
                let doc: Result<PingDocument, String> = if payload.trim().is_empty() {
                    Ok(PingDocument::default())
                } else {
                    toml::from_str(&payload).map_err(|e| format!("request payload: {e}"))
                };
                match doc {
                    Err(e) => Err(e),
                    Ok(d) => match d.query.as_deref() {
                        None => Ok(self.describe()),
                        Some("gains") => self.active_gains_text(),
                        Some(other) => Err(format!("unknown query {other:?} (known: \"gains\")")),
                    },
                }
            }
        };
        match result {
            Ok(r) => Outcome::ok(r),
            Err(r) => Outcome::no(r),
        }
    }

    fn describe(&self) -> String {
        let (m, g) = self.ids();
        let (mn, gn) = self.active.as_ref().map_or(("none", "none"), |a| {
            (a.mechanism_name.as_str(), a.gain_set_name.as_str())
        });
        let hold = HoldReason::from_u32(self.shared.hold_reason.load(Ordering::Relaxed));
        let life = self.lifecycle();
        let why = if matches!(life, Lifecycle::Running) {
            String::new()
        } else {
            format!(" ({})", hold.text())
        };
        format!(
            "trocard {}, protocol {PROTOCOL_VERSION}: {}{why}, armed {}, mechanism '{mn}' ({m}), gains '{gn}' ({g}), rate {} Hz",
            env!("CARGO_PKG_VERSION"),
            life.name(),
            self.shared.armed.load(Ordering::Relaxed),
            self.cfg.rate_hz
        )
    }

    fn serve_commands(&mut self) {
        loop {
            let active: ActiveCommand = match self.ports.receive_command() {
                Ok(Some(r)) => r,
                Ok(None) => return,
                Err(e) => {
                    eprintln!("trocard: command service: {e}");
                    return;
                }
            };
            let req: CommandRequest = *active;
            let resp = self.answer(&req);
            if let Err(e) = self.ports.respond(&active, &resp) {
                eprintln!("trocard: cannot answer request {}: {e}", req.request_id);
            }
        }
    }

    /// Handles one request as the command server does (validate, swap, query; log it;
    /// publish a `rejection` event when refused) and returns its response. Any bytes in
    /// `req` (version, kind, length, payload) get an answer with a non-empty reason.
    pub fn answer(&mut self, req: &CommandRequest) -> CommandResponse {
        let outcome = self.handle(req);
        let (m, g) = self.ids();
        let kind_name = CommandKind::from_u32(req.kind).map_or("unknown", |k| k.name());
        eprintln!(
            "trocard: request {} ({kind_name}): {} — {}",
            req.request_id,
            if outcome.accepted {
                "accepted"
            } else {
                "rejected"
            },
            outcome.reason
        );
        if !outcome.accepted {
            let seq = self.shared.plant_seq.load(Ordering::Relaxed);
            let msg = outcome.reason.clone();
            self.event(EventKind::Rejection, seq, 0, req.request_id, req.kind, &msg);
        }
        CommandResponse::new(
            req,
            outcome.accepted,
            self.lifecycle().wire(),
            m,
            g,
            &outcome.reason,
        )
    }

    fn publish_status(&mut self, force: bool) {
        let life = self.lifecycle();
        if !force
            && life == self.last_published_lifecycle
            && self.last_status.elapsed() < STATUS_PERIOD
        {
            return;
        }
        self.last_status = Instant::now();
        self.last_published_lifecycle = life;
        let s = &self.shared;
        let mut st = Status::zeroed();
        st.lifecycle = life.wire().as_u8();
        st.t_ns = monotonic_ns();
        st.tick = s.tick.load(Ordering::Relaxed);
        st.misses = s.misses.load(Ordering::Relaxed);
        st.faults = s.faults.load(Ordering::Relaxed);
        st.plant_seq = s.plant_seq.load(Ordering::Relaxed);
        st.mechanism_id = s.mechanism_id.load(Ordering::Relaxed);
        st.gain_set_id = s.gain_set_id.load(Ordering::Relaxed);
        st.compute_ns_last = s.compute_ns_last.load(Ordering::Relaxed);
        st.compute_ns_max = s.compute_ns_max.load(Ordering::Relaxed);
        st.status_flags = s.flags.load(Ordering::Relaxed);
        st.n = self.model.nv() as u32;
        if let Some(a) = &self.active {
            st.set_mechanism_name(&a.mechanism_name);
            st.set_gain_set_name(&a.gain_set_name);
        }
        if let Err(e) = self.ports.publish_status(&st) {
            eprintln!("trocard: cannot publish status: {e}");
        }
        let hold = HoldReason::from_u32(s.hold_reason.load(Ordering::Relaxed));
        let line = if life == Lifecycle::Running {
            format!("running: {}", self.describe_short())
        } else {
            format!("{}: {}", life.name(), hold.text())
        };
        if line != self.status_line {
            notify::status(&line);
            self.status_line = line;
        }
    }

    fn describe_short(&self) -> String {
        self.active.as_ref().map_or_else(String::new, |a| {
            format!(
                "mechanism {} (id {}), gains {} (id {})",
                a.mechanism_name, a.mechanism_id, a.gain_set_name, a.gain_set_id
            )
        })
    }

    /// Watchdog pings (only while the RT loop progresses), retired objects, status.
    fn housekeeping(&mut self) {
        self.ch.preparer.collect_retired();
        let p = self.shared.progress.load(Ordering::Relaxed);
        if watchdog_due(
            self.watchdog,
            self.last_ping.elapsed(),
            p,
            self.last_progress,
        ) {
            notify::watchdog();
            self.last_progress = p;
            self.last_ping = Instant::now();
        }
        self.publish_status(false);
    }

    fn try_initial_load(&mut self) -> Option<Exit> {
        if self.initial.is_none() || self.shared.load_state().is_none() {
            return None;
        }
        let req = self.initial.take()?;
        match self.apply_swap(req) {
            Ok(reason) => {
                eprintln!("trocard: initial controller accepted: {reason}");
                notify::ready();
                self.ready_sent = true;
                None
            }
            Err(reason) => {
                eprintln!("trocard: initial controller refused at the plant's pose: {reason}");
                Some(Exit::InitialRejected(reason))
            }
        }
    }

    fn reload(&mut self) {
        let Some(path) = self.config_path.clone() else {
            eprintln!("trocard: SIGHUP: started without a config file, nothing to reload");
            return;
        };
        notify::reloading();
        let result = (|| -> Result<String, String> {
            let new = DaemonConfig::from_file(&path).map_err(|e| e.to_string())?;
            let mut notes = Vec::new();
            let fixed: [(&str, bool); 7] = [
                ("prefix", new.prefix != self.cfg.prefix),
                ("rate_hz", new.rate_hz != self.cfg.rate_hz),
                ("model", new.model != self.cfg.model),
                ("rt", new.rt != self.cfg.rt),
                ("timing", new.timing != self.cfg.timing),
                ("hold", new.hold != self.cfg.hold),
                ("plant", new.plant != self.cfg.plant),
            ];
            for (key, changed) in fixed {
                if changed {
                    notes.push(format!("`{key}` changed: takes effect after a restart"));
                }
            }
            if new.limits.ramp_s != self.cfg.limits.ramp_s
                || new.limits.rate_limit != self.cfg.limits.rate_limit
            {
                notes.push(
                    "`limits.ramp_s`/`limits.rate_limit` changed: take effect after a restart"
                        .into(),
                );
            }
            if new.controller != self.cfg.controller {
                let req = Self::initial_request(&new, &self.model).map_err(|e| format!("{e:#}"))?;
                let mut c = self.cfg.clone();
                c.limits = new.limits;
                let old = std::mem::replace(&mut self.cfg, c);
                let r = self.apply_swap(req);
                if r.is_err() {
                    self.cfg = old;
                }
                notes.push(r?);
                self.cfg.controller = new.controller.clone();
            }
            if new.reference.trajectory() != self.cfg.reference.trajectory() {
                notes.push(self.set_reference(new.reference.trajectory())?);
                self.cfg.reference = new.reference;
            }
            self.cfg.limits.k_max_linear = new.limits.k_max_linear;
            self.cfg.limits.k_max_angular = new.limits.k_max_angular;
            self.cfg.limits.c_max_linear = new.limits.c_max_linear;
            self.cfg.limits.c_max_angular = new.limits.c_max_angular;
            self.cfg.limits.sampled_stability_check = new.limits.sampled_stability_check;
            self.cfg.limits.max_spectral_radius = new.limits.max_spectral_radius;
            if notes.is_empty() {
                notes.push("nothing changed".into());
            }
            Ok(notes.join("; "))
        })();
        match result {
            Ok(r) => eprintln!("trocard: SIGHUP reload of {}: {r}", path.display()),
            Err(e) => eprintln!(
                "trocard: SIGHUP reload of {} refused, nothing changed: {e}",
                path.display()
            ),
        }
        notify::ready();
    }

    /// Runs until SIGTERM (then ramps to hold) or until the RT loop ends.
    pub fn run(&mut self, signals: &Signals) -> Exit {
        loop {
            self.pump_reports(None);
            if !self.ready_sent
                && let Some(exit) = self.try_initial_load()
            {
                let _ = self.send_rt(RtCommand::Stop);
                self.wait_rt_finished(Duration::from_secs(2));
                return exit;
            }
            self.serve_commands();
            if signals.hup.swap(false, Ordering::AcqRel) {
                self.reload();
            }
            if signals.term.load(Ordering::Relaxed) && !self.stop_sent {
                eprintln!("trocard: SIGTERM: ramping to the hold torque, then exiting");
                notify::stopping();
                self.stop_sent = true;
                let _ = self.send_rt(RtCommand::Stop);
            }
            self.housekeeping();
            if self.shared.finished.load(Ordering::Acquire) {
                self.pump_reports(None);
                self.publish_status(true);
                return if self.stop_sent {
                    Exit::Clean
                } else {
                    Exit::RtEnded
                };
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn wait_rt_finished(&mut self, timeout: Duration) {
        let end = Instant::now() + timeout;
        while !self.shared.finished.load(Ordering::Acquire) && Instant::now() < end {
            self.pump_reports(None);
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Whether to send `WATCHDOG=1` now: the watchdog is on (`interval`), half an interval
/// passed since the last ping, and the RT loop's progress counter moved since then (a hung
/// RT loop stops the pings, so systemd restarts the daemon).
pub fn watchdog_due(
    interval: Option<Duration>,
    since_last_ping: Duration,
    progress: u64,
    progress_at_last_ping: u64,
) -> bool {
    interval.is_some_and(|i| since_last_ping >= i / 2) && progress != progress_at_last_ping
}

/// A short name for a gain set given as TOML text: its `description`'s first words or the
/// source name.
fn gain_set_label(text: &str, source: &str) -> String {
    let stem = std::path::Path::new(source)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| source.to_string());
    if stem != "request" {
        return stem;
    }
    let from_desc = toml::from_str::<toml::Table>(text).ok().and_then(|t| {
        t.get("description")
            .and_then(|d| d.as_str().map(str::to_string))
    });
    from_desc.unwrap_or(stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_pings_only_while_the_rt_loop_progresses() {
        let i = Some(Duration::from_millis(100));
        assert!(watchdog_due(i, Duration::from_millis(50), 8, 7));
        // The loop did not move: no ping, however long it has been.
        assert!(!watchdog_due(i, Duration::from_secs(10), 7, 7));
        // Too early.
        assert!(!watchdog_due(i, Duration::from_millis(10), 8, 7));
        // No watchdog configured.
        assert!(!watchdog_due(None, Duration::from_secs(1), 8, 7));
    }

    #[test]
    fn reference_documents_and_labels() {
        use crate::config::ReferenceKind;
        let r = ReferenceDocument {
            kind: ReferenceKind::Point,
            position: Some([0.4, 0.0, 0.2]),
        };
        assert_eq!(r.to_config(), Ok(ReferenceConfig::Point([0.4, 0.0, 0.2])));
        let r = ReferenceDocument {
            kind: ReferenceKind::Point,
            position: None,
        };
        assert!(r.to_config().is_err());
        let r = ReferenceDocument {
            kind: ReferenceKind::Eight,
            position: Some([0.0; 3]),
        };
        assert!(r.to_config().is_err());
        assert_eq!(
            gain_set_label("", "config/gains/paper_pe_w20.toml"),
            "paper_pe_w20"
        );
        assert_eq!(
            gain_set_label("mechanism = \"x\"\ndescription = \"soft\"\n", "request"),
            "soft"
        );
        // The document trocarctl sends round-trips through TOML.
        let doc = ControllerDocument {
            preset: Some("virtual_instrument".into()),
            gains_toml: Some("mechanism = \"virtual_instrument\"\n[gains]\n".into()),
            reference: Some(ReferenceDocument {
                kind: ReferenceKind::Hold,
                position: None,
            }),
            ..ControllerDocument::default()
        };
        let text = toml::to_string(&doc).unwrap_or_default();
        let back: ControllerDocument = toml::from_str(&text).unwrap_or_default();
        assert_eq!(back.preset.as_deref(), Some("virtual_instrument"));
        assert_eq!(back.gains_toml, doc.gains_toml);
        assert!(back.reference.is_some());
    }
}
