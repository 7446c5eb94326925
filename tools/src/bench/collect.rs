//! The bench's observer: subscribes to `joint_state`, `torque`, `telemetry` and `status` of
//! one run like a recorder and keeps, per plant step, the time stamps it needs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use trocar_protocol::JointState;
use trocar_recorder::ports::{Captured, RecorderPorts, Sample};
use trocar_recorder::{Topic, TopicSet};

use super::procs::cpu_seconds;

/// What one run's observer saw, indexed by plant step `seq - base`.
#[derive(Debug, Clone, Default)]
pub struct Collected {
    /// First plant step seen.
    pub base: Option<u64>,
    /// Nominal period of the plant, ns.
    pub period_ns: u64,
    /// `JointState.t_ns` per step (0: not seen).
    pub state_t: Vec<u64>,
    /// `JointState.flags` per step.
    pub state_flags: Vec<u32>,
    /// `t_ns` of the first `TorqueCommand` answering each step (0: none seen).
    pub torque_t: Vec<u64>,
    /// Telemetry `compute_ns` per step (`u64::MAX`: none).
    pub compute_ns: Vec<u64>,
    /// Telemetry `t_receive_ns - t_state_ns` per step, ns (`i64::MIN`: none).
    pub wake_ns: Vec<i64>,
    /// Telemetry `misses` at the first and last telemetry of the measured window.
    pub daemon_misses: Option<(u64, u64)>,
    /// Joint states the observer lost (sequence gaps in its own queue).
    pub lost_states: u64,
    /// The final state (`FLAG_FINAL`) was seen.
    pub final_seen: bool,
    /// Controller CPU time, s, and wall time at the start and end of the window.
    pub cpu: Option<((f64, Instant), (f64, Instant))>,
}

/// Handle of a running observer.
#[derive(Debug)]
pub struct Collector {
    stop: Arc<AtomicBool>,
    /// A `status` sample was seen (the daemon is up).
    pub status_seen: Arc<AtomicBool>,
    /// The final state was seen.
    pub final_seen: Arc<AtomicBool>,
    /// Pid of the controller whose CPU time is measured (0: none).
    pub controller_pid: Arc<AtomicU32>,
    thread: Option<JoinHandle<anyhow::Result<Collected>>>,
}

/// Window of a run: steps `[start, start + ticks)` counted from the first step seen.
#[derive(Debug, Clone, Copy)]
pub struct Window {
    /// Steps skipped after the first one seen.
    pub warmup: u64,
    /// Steps measured.
    pub ticks: u64,
}

impl Collector {
    /// Subscribes under `prefix` and starts observing (subscribers exist when this returns).
    pub fn start(prefix: &str, window: Window, poll: Duration) -> anyhow::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let status_seen = Arc::new(AtomicBool::new(false));
        let final_seen = Arc::new(AtomicBool::new(false));
        let controller_pid = Arc::new(AtomicU32::new(0));
        let (tx, rx) = std::sync::mpsc::channel();
        let prefix = prefix.to_owned();
        let (s, st, fs, pid) = (
            Arc::clone(&stop),
            Arc::clone(&status_seen),
            Arc::clone(&final_seen),
            Arc::clone(&controller_pid),
        );
        let thread = std::thread::spawn(move || {
            let topics = TopicSet::none()
                .with(Topic::JointState)
                .with(Topic::Torque)
                .with(Topic::Telemetry)
                .with(Topic::Status);
            let mut ports = match RecorderPorts::open(&prefix, topics, "trocarctl-bench") {
                Ok(p) => {
                    let _ = tx.send(Ok(()));
                    p
                }
                Err(e) => {
                    let _ = tx.send(Err(e.to_string()));
                    return Err(anyhow!("bench observer on {prefix}: {e}"));
                }
            };
            observe(&mut ports, window, poll, &s, &st, &fs, &pid)
        });
        rx.recv()
            .map_err(|_| anyhow!("bench observer thread ended"))?
            .map_err(|e| anyhow!(e))?;
        Ok(Collector {
            stop,
            status_seen,
            final_seen,
            controller_pid,
            thread: Some(thread),
        })
    }

    /// Stops observing and returns what was seen.
    pub fn finish(mut self) -> anyhow::Result<Collected> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| anyhow!("bench observer panicked"))?,
            None => Err(anyhow!("bench observer already finished")),
        }
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn observe(
    ports: &mut RecorderPorts,
    w: Window,
    poll: Duration,
    stop: &AtomicBool,
    status_seen: &AtomicBool,
    final_seen: &AtomicBool,
    controller_pid: &AtomicU32,
) -> anyhow::Result<Collected> {
    let cap = (w.warmup + w.ticks + 64) as usize;
    let mut c = Collected {
        state_t: vec![0; cap],
        state_flags: vec![0; cap],
        torque_t: vec![0; cap],
        compute_ns: vec![u64::MAX; cap],
        wake_ns: vec![i64::MIN; cap],
        ..Collected::default()
    };
    let mut batch: Vec<Captured> = Vec::with_capacity(4096);
    let mut last_state: Option<u64> = None;
    let mut cpu_start = None;
    let mut cpu_end = None;
    let start_seq = |c: &Collected| c.base.map(|b| b + w.warmup);
    while !stop.load(Ordering::Relaxed) {
        batch.clear();
        ports.drain_into(&mut batch)?;
        for cap_s in &batch {
            match &cap_s.sample {
                Sample::JointState(s) => {
                    let base = *c.base.get_or_insert(s.seq);
                    if c.period_ns == 0 {
                        c.period_ns = s.period_ns;
                    }
                    if let Some(l) = last_state
                        && s.seq > l + 1
                    {
                        c.lost_states += s.seq - l - 1;
                    }
                    last_state = Some(s.seq);
                    if let Some(i) = s.seq.checked_sub(base).map(|i| i as usize)
                        && i < cap
                    {
                        c.state_t[i] = s.t_ns;
                        c.state_flags[i] = s.flags;
                    }
                    let pid = controller_pid.load(Ordering::Relaxed);
                    if Some(s.seq) == start_seq(&c) && pid != 0 {
                        cpu_start = cpu_seconds(pid).map(|t| (t, Instant::now()));
                    }
                    let end = start_seq(&c).map(|s0| s0 + w.ticks);
                    if (Some(s.seq) == end || s.has(JointState::FLAG_FINAL))
                        && cpu_end.is_none()
                        && pid != 0
                    {
                        cpu_end = cpu_seconds(pid).map(|t| (t, Instant::now()));
                    }
                    if s.has(JointState::FLAG_FINAL) {
                        c.final_seen = true;
                        final_seen.store(true, Ordering::Relaxed);
                    }
                }
                Sample::Torque(t) => {
                    if let Some(i) = c
                        .base
                        .and_then(|b| t.seq.checked_sub(b))
                        .map(|i| i as usize)
                        && i < cap
                        && c.torque_t[i] == 0
                    {
                        c.torque_t[i] = t.t_ns;
                    }
                }
                Sample::Telemetry(t) => {
                    if let Some(i) = c
                        .base
                        .and_then(|b| t.plant_seq.checked_sub(b))
                        .map(|i| i as usize)
                        && i < cap
                    {
                        c.compute_ns[i] = t.compute_ns;
                        if t.t_receive_ns != 0 && t.t_state_ns != 0 {
                            c.wake_ns[i] = t.t_receive_ns as i64 - t.t_state_ns as i64;
                        }
                        let in_window = start_seq(&c)
                            .is_some_and(|s0| t.plant_seq >= s0 && t.plant_seq < s0 + w.ticks);
                        if in_window {
                            c.daemon_misses = Some(match c.daemon_misses {
                                None => (t.misses, t.misses),
                                Some((a, _)) => (a, t.misses),
                            });
                        }
                    }
                }
                Sample::Status(_) => status_seen.store(true, Ordering::Relaxed),
                Sample::Event(_) => {}
            }
        }
        std::thread::sleep(poll);
    }
    c.cpu = cpu_start.zip(cpu_end);
    Ok(c)
}
