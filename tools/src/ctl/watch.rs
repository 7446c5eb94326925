//! `trocarctl watch`: follows the daemon's telemetry (and events) and reports what the
//! daemon published: per mechanism segment the tip error (the tip-reference spring
//! coordinates `tip_x, tip_y, tip_z` of `z_c`), the distance of the instrument shaft from
//! the RCM (forward kinematics of the published `q`), sequence gaps, the daemon's misses,
//! swaps and rejections. Per segment the plant times of its first and last running tick
//! (the schedule `trocarctl experiment --replay` replays); `--series FILE` writes every
//! running tick's plant time, ids and joint positions (CSV) for the aligned comparison.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use nalgebra::Vector3;
use serde::Serialize;
use trocar_dynamics::{Data, FrameId, Model};
use trocar_mechanism::Mechanism;
use trocar_protocol::{EventKind, Lifecycle, PROTOCOL_VERSION, Telemetry};

use super::{Conn, client, version_mismatch};

/// `watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    #[command(flatten)]
    conn: Conn,
    /// Stop after this many seconds (wall clock).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Stop once no telemetry arrived for this many seconds after the first sample.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    idle: f64,
    /// Robot URDF for the RCM distance (forward kinematics of the published q); default:
    /// the Panda + instrument model built into trocarctl (`models/panda_instrument.urdf`),
    /// so `watch` works from any directory.
    #[arg(long, value_name = "FILE")]
    urdf: Option<PathBuf>,
    /// Print one line per second while watching.
    #[arg(long)]
    follow: bool,
    /// Write every running tick as CSV: `t_s` (plant time of the answered state, s),
    /// `mechanism_id`, `gain_set_id`, `q0..q(n-1)` (rad).
    #[arg(long, value_name = "FILE")]
    series: Option<PathBuf>,
}

impl WatchArgs {
    /// `--json` given.
    pub fn json(&self) -> bool {
        self.conn.json
    }
}

#[derive(Debug, Default, Serialize)]
struct Segment {
    mechanism_id: u64,
    gain_set_id: u64,
    mechanism: String,
    gain_set: String,
    first_plant_seq: u64,
    last_plant_seq: u64,
    samples: u64,
    running_samples: u64,
    tip_error_rms_m: Option<f64>,
    tip_error_max_m: Option<f64>,
    rcm_distance_max_m: Option<f64>,
    /// Plant time of the first running tick, s.
    first_running_sim_t_s: Option<f64>,
    /// Plant time of the last running tick, s.
    last_running_sim_t_s: Option<f64>,
    /// Running ticks whose torque the safety stage changed.
    safety_limited_running: u64,
    #[serde(skip)]
    tip_sq_sum: f64,
    #[serde(skip)]
    tip_n: u64,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    protocol_version: u32,
    samples: u64,
    first_tick: Option<u64>,
    last_tick: Option<u64>,
    lost_samples: u64,
    daemon_seq_gaps: u64,
    /// Misses the daemon counted while this watch ran (between the first and the last sample
    /// published after it started).
    daemon_misses: u64,
    /// The daemon's miss counter at the last sample (since it started).
    daemon_misses_total: u64,
    safety_limited_ticks: u64,
    non_finite_ticks: u64,
    overrun_ticks: u64,
    /// First controller activations (an event with `old_id` 0), not swaps.
    activations: u64,
    /// Mechanism swaps (each comes with its gain set).
    mechanism_swaps: u64,
    /// Gain-set swaps on the running mechanism (not counting those of a mechanism swap).
    gain_swaps: u64,
    rejections: u64,
    rejection_messages: Vec<String>,
    /// Plant publish to daemon publish of the answer (`t_publish_ns - t_state_ns`), µs.
    latency_us: Option<Latency>,
    /// Controller computation per tick (`compute_ns`), µs.
    compute_us: Option<Latency>,
    segments: Vec<Segment>,
}

#[derive(Debug, Serialize)]
struct Latency {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
}

fn latency(v: &mut [u64]) -> Option<Latency> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    Some(Latency {
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: at(1.0),
    })
}

struct Kinematics {
    model: Model,
    data: Data,
    tip: FrameId,
    base: FrameId,
}

impl Kinematics {
    fn shaft_distance(&mut self, q: &[f64], rcm: &Vector3<f64>) -> f64 {
        trocar_mechanism::task::shaft_distance(
            &self.model,
            &mut self.data,
            q,
            self.base,
            self.tip,
            rcm,
        )
    }
}

/// Spring indices of `tip_x, tip_y, tip_z` and the RCM of a preset mechanism.
fn layout(model: &Arc<Model>, name: &str) -> Option<([usize; 3], Vector3<f64>)> {
    let m = Mechanism::preset(name, model.clone()).ok()?;
    let idx = [
        m.spring_index("tip_x")?,
        m.spring_index("tip_y")?,
        m.spring_index("tip_z")?,
    ];
    Some((idx, m.rcm()))
}

/// RCM coordinate indices in `z_c` and the RCM point (m), per mechanism.
type RcmLayout = ([usize; 3], Vector3<f64>);

/// The model built into trocarctl: the Panda + instrument the shipped configs run.
const BUILT_IN_URDF: &str = include_str!("../../../models/panda_instrument.urdf");

/// `--urdf FILE`, or the built-in model.
fn load_model(urdf: Option<&Path>) -> anyhow::Result<Model> {
    match urdf {
        Some(p) => Model::from_urdf_file(p).with_context(|| format!("--urdf {}", p.display())),
        None => Model::from_urdf_str(BUILT_IN_URDF)
            .context("the built-in model (models/panda_instrument.urdf)"),
    }
}

/// Runs `watch`.
pub fn run(a: WatchArgs) -> anyhow::Result<()> {
    let c = client(&a.conn)?;
    let tel = c.telemetry_subscriber().context("subscribe to telemetry")?;
    let events = c.events_subscriber().context("subscribe to events")?;
    let model = load_model(a.urdf.as_deref())?;
    let shared_model = Arc::new(model.clone());
    let mut kin = Kinematics {
        data: Data::new(&model),
        tip: model
            .frame_id("instrument_tip")
            .context("the model has no frame instrument_tip")?,
        base: model
            .frame_id("instrument_base")
            .context("the model has no frame instrument_base")?,
        model,
    };
    let mut names: BTreeMap<u64, (String, String)> = BTreeMap::new();
    let mut layouts: BTreeMap<String, Option<RcmLayout>> = BTreeMap::new();
    let mut last_mechanism_swap_step: Option<u64> = None;
    let mut report = Report {
        protocol_version: PROTOCOL_VERSION,
        ..Report::default()
    };
    let start = Instant::now();
    // The watched window: samples published from now on (a subscriber may also be handed
    // older ones the service keeps).
    let started_ns = trocar_protocol::monotonic_ns();
    let mut last_rx = Instant::now();
    let mut last_print = Instant::now();
    let mut last: Option<Telemetry> = None;
    let mut misses_at_start: Option<u64> = None;
    let mut current: Option<Segment> = None;
    let mut lat: Vec<u64> = Vec::new();
    let mut comp: Vec<u64> = Vec::new();
    let mut series = match &a.series {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("--series {}", p.display()))?,
        )),
        None => None,
    };
    let mut series_header = false;
    loop {
        if let Ok(Some(st)) = c.status(Duration::ZERO) {
            if st.version != PROTOCOL_VERSION {
                version_mismatch("status", st.version);
            }
            names.insert(
                st.gain_set_id,
                (
                    st.mechanism_name().unwrap_or("").to_string(),
                    st.gain_set_name().unwrap_or("").to_string(),
                ),
            );
        }
        while let Some(e) = events.receive().context("receive events")? {
            match e.kind() {
                Ok(EventKind::Rejection) => {
                    report.rejections += 1;
                    report
                        .rejection_messages
                        .push(e.message().unwrap_or("").to_string());
                }
                // The daemon reports a mechanism swap as a mechanism event followed by the
                // gain event of the same step; the first activation has old id 0.
                Ok(EventKind::MechanismSwap) if e.old_id == 0 => report.activations += 1,
                Ok(EventKind::MechanismSwap) => {
                    report.mechanism_swaps += 1;
                    last_mechanism_swap_step = Some(e.plant_seq);
                }
                Ok(EventKind::GainSwap)
                    if e.old_id == 0 || last_mechanism_swap_step == Some(e.plant_seq) => {}
                Ok(EventKind::GainSwap) => report.gain_swaps += 1,
                Ok(_) => {}
                Err(trocar_protocol::ProtocolError::Version { got, .. }) => {
                    version_mismatch("events", got)
                }
                Err(_) => {}
            }
        }
        let mut got = false;
        while let Some(s) = tel.receive().context("receive telemetry")? {
            let t: Telemetry = *s;
            got = true;
            if t.version != PROTOCOL_VERSION {
                version_mismatch("telemetry", t.version);
            }
            if t.t_publish_ns < started_ns {
                continue;
            }
            report.samples += 1;
            lat.push(t.t_publish_ns.saturating_sub(t.t_state_ns));
            comp.push(t.compute_ns);
            report.first_tick.get_or_insert(t.tick);
            report.last_tick = Some(t.tick);
            let first_misses = *misses_at_start.get_or_insert(t.misses);
            report.daemon_misses = t.misses.saturating_sub(first_misses);
            report.daemon_misses_total = t.misses;
            if let Some(p) = &last {
                if t.tick > p.tick + 1 {
                    report.lost_samples += t.tick - p.tick - 1;
                }
                let off_now = t.plant_seq.wrapping_sub(t.tick);
                let off_before = p.plant_seq.wrapping_sub(p.tick);
                if off_now != off_before && t.tick == p.tick + 1 {
                    report.daemon_seq_gaps += 1;
                }
            }
            if t.has(Telemetry::FLAG_SAFETY_LIMITED) {
                report.safety_limited_ticks += 1;
            }
            if t.has(Telemetry::FLAG_NON_FINITE) {
                report.non_finite_ticks += 1;
            }
            if t.has(Telemetry::FLAG_OVERRUN) {
                report.overrun_ticks += 1;
            }
            let new_segment = current
                .as_ref()
                .is_none_or(|s| s.mechanism_id != t.mechanism_id || s.gain_set_id != t.gain_set_id);
            if new_segment {
                if let Some(s) = current.take() {
                    report.segments.push(s);
                }
                current = Some(Segment {
                    mechanism_id: t.mechanism_id,
                    gain_set_id: t.gain_set_id,
                    first_plant_seq: t.plant_seq,
                    ..Segment::default()
                });
            }
            let seg = current.as_mut().context("segment")?;
            if seg.mechanism.is_empty()
                && let Some((m, g)) = names.get(&t.gain_set_id)
            {
                seg.mechanism = m.clone();
                seg.gain_set = g.clone();
            }
            seg.samples += 1;
            seg.last_plant_seq = t.plant_seq;
            let running = Lifecycle::from_u8(t.lifecycle) == Ok(Lifecycle::Running);
            if running {
                // Timing and series of every running tick, also before the segment's names
                // are known (a status poll after the swap).
                let t_s = t.sim_t_ns as f64 * 1e-9;
                seg.first_running_sim_t_s.get_or_insert(t_s);
                seg.last_running_sim_t_s = Some(t_s);
                if t.has(Telemetry::FLAG_SAFETY_LIMITED) {
                    seg.safety_limited_running += 1;
                }
                if let (Some(w), Ok(q)) = (series.as_mut(), t.q()) {
                    use std::io::Write;
                    if !series_header {
                        series_header = true;
                        write!(w, "t_s,mechanism_id,gain_set_id")?;
                        for i in 0..q.len() {
                            write!(w, ",q{i}")?;
                        }
                        writeln!(w)?;
                    }
                    write!(w, "{t_s:.9},{},{}", t.mechanism_id, t.gain_set_id)?;
                    for v in q {
                        write!(w, ",{v:e}")?;
                    }
                    writeln!(w)?;
                }
            }
            if running && !seg.mechanism.is_empty() {
                seg.running_samples += 1;
                let lay = layouts
                    .entry(seg.mechanism.clone())
                    .or_insert_with(|| layout(&shared_model, &seg.mechanism));
                if let (Some((idx, rcm)), Ok(z), Ok(q)) = (lay, t.z_c(), t.q())
                    && idx.iter().all(|&i| i < z.len())
                {
                    let e = Vector3::new(z[idx[0]], z[idx[1]], z[idx[2]]).norm();
                    seg.tip_sq_sum += e * e;
                    seg.tip_n += 1;
                    seg.tip_error_max_m = Some(seg.tip_error_max_m.map_or(e, |m: f64| m.max(e)));
                    let d = kin.shaft_distance(q, rcm);
                    seg.rcm_distance_max_m =
                        Some(seg.rcm_distance_max_m.map_or(d, |m: f64| m.max(d)));
                }
            }
            last = Some(t);
        }
        if got {
            last_rx = Instant::now();
        }
        if a.follow && last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(t) = &last {
                eprintln!(
                    "watch: tick {} plant seq {} lifecycle {} mechanism id {} gains id {}",
                    t.tick,
                    t.plant_seq,
                    Lifecycle::from_u8(t.lifecycle).map_or("?", |l| l.name()),
                    t.mechanism_id,
                    t.gain_set_id
                );
            }
        }
        if a.duration
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        if report.samples > 0 && last_rx.elapsed().as_secs_f64() >= a.idle {
            break;
        }
        if report.samples == 0
            && a.duration.is_none()
            && start.elapsed().as_secs_f64() >= a.conn.timeout.max(a.idle)
        {
            anyhow::bail!(
                "no telemetry from a daemon under prefix '{}' within {} s",
                a.conn.prefix,
                a.conn.timeout.max(a.idle)
            );
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    if let Some(s) = current.take() {
        report.segments.push(s);
    }
    if let Some(mut w) = series.take() {
        use std::io::Write;
        w.flush().context("--series: write")?;
    }
    report.latency_us = latency(&mut lat);
    report.compute_us = latency(&mut comp);
    for s in &mut report.segments {
        if s.tip_n > 0 {
            s.tip_error_rms_m = Some((s.tip_sq_sum / s.tip_n as f64).sqrt());
        }
    }
    if a.conn.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

fn mm(x: Option<f64>) -> String {
    x.map_or("     n/a".into(), |v| format!("{:8.3}", v * 1e3))
}

fn print_report(r: &Report) {
    println!(
        "telemetry: {} samples (ticks {}..{}), {} lost by this subscriber, {} daemon sequence gaps, {} daemon misses ({} since the daemon started)",
        r.samples,
        r.first_tick.unwrap_or(0),
        r.last_tick.unwrap_or(0),
        r.lost_samples,
        r.daemon_seq_gaps,
        r.daemon_misses,
        r.daemon_misses_total
    );
    println!(
        "ticks with safety limiting: {}, non-finite controller output: {}, overruns: {}",
        r.safety_limited_ticks, r.non_finite_ticks, r.overrun_ticks
    );
    for (what, l) in [
        ("state -> answer latency", &r.latency_us),
        ("controller compute", &r.compute_us),
    ] {
        if let Some(l) = l {
            println!(
                "{what}: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
                l.p50, l.p99, l.p999, l.max
            );
        }
    }
    println!(
        "swaps applied (events): {} mechanism, {} gain set (after {} activation); rejections: {}",
        r.mechanism_swaps, r.gain_swaps, r.activations, r.rejections
    );
    for m in &r.rejection_messages {
        println!("  rejected: {m}");
    }
    println!(
        "{:<22} {:<28} {:>9} {:>9} {:>12} {:>12} {:>14}",
        "mechanism", "gains", "ticks", "running", "tip RMS mm", "tip max mm", "RCM dist max mm"
    );
    for s in &r.segments {
        println!(
            "{:<22} {:<28} {:>9} {:>9} {:>12} {:>12} {:>14}",
            if s.mechanism.is_empty() {
                "(none)"
            } else {
                &s.mechanism
            },
            if s.gain_set.is_empty() {
                "(none)"
            } else {
                &s.gain_set
            },
            s.samples,
            s.running_samples,
            mm(s.tip_error_rms_m),
            mm(s.tip_error_max_m),
            mm(s.rcm_distance_max_m)
        );
    }
}
