//! Turning what a run's observer saw into figures, and printing / writing them.

use std::ops::Range;
use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;
use serde::Serialize;
use trocar_protocol::JointState;

use super::collect::{Collected, Window};
use super::echo::EchoReport;
use super::stats::Distribution;

/// Figures of one run (all times µs).
#[derive(Debug, Clone, Serialize)]
pub struct RunFigures {
    /// `baseline` (echo) or `trocard`.
    pub kind: String,
    /// Wait strategy of the controller (`attached` for `--attach`).
    pub strategy: String,
    /// Service prefix of the run.
    pub prefix: String,
    /// Steps measured (of the requested window that were seen).
    pub steps: u64,
    /// Closed loop: state publish (`JointState.t_ns`) → answering torque publish
    /// (`TorqueCommand.t_ns`), µs.
    pub latency_us: Option<Distribution>,
    /// Controller compute time (telemetry `compute_ns`; echo: receive → publish), µs.
    pub compute_us: Option<Distribution>,
    /// Plant period jitter: `t_ns[k] − t_ns[k−1] − period`, µs.
    pub period_jitter_us: Option<Distribution>,
    /// Controller wake-up lateness: state publish → controller receive, µs.
    pub wake_us: Option<Distribution>,
    /// States in the window that the plant flagged `FLAG_MISSED` (no answer in time).
    pub missed: u64,
    /// States in the window without an answering command seen by the observer.
    pub unanswered: u64,
    /// Daemon-side misses in the window (telemetry), if telemetry was seen.
    pub daemon_misses: Option<u64>,
    /// Joint states the observer itself lost (its queue overflowed); non-zero means holes in
    /// the figures, not misses of the loop.
    pub observer_lost_states: u64,
    /// Controller CPU use over the window, % of one CPU.
    pub cpu_percent: Option<f64>,
    /// Plant exit summary (JSON written by `trocar-sim --summary`), if any.
    pub plant_summary: Option<serde_json::Value>,
    /// Remarks (settings not applied, processes that failed).
    pub notes: Vec<String>,
    /// Raw closed-loop latencies, µs (for the histogram; not serialised).
    #[serde(skip)]
    pub latencies: Vec<f64>,
}

/// Computes the figures of one run.
pub fn figures(
    kind: &str,
    strategy: &str,
    prefix: &str,
    c: &Collected,
    w: Window,
    echo: Option<&EchoReport>,
) -> RunFigures {
    let lo = w.warmup as usize;
    let hi = ((w.warmup + w.ticks) as usize).min(c.state_t.len());
    let mut latency = Vec::new();
    let mut jitter = Vec::new();
    let mut compute = Vec::new();
    let mut wake = Vec::new();
    let (mut missed, mut unanswered, mut steps) = (0, 0, 0);
    for i in lo..hi.max(lo) {
        let t = c.state_t[i];
        if t == 0 {
            continue;
        }
        steps += 1;
        let final_state = c.state_flags[i] & JointState::FLAG_FINAL != 0;
        if c.state_flags[i] & JointState::FLAG_MISSED != 0 {
            missed += 1;
        }
        if c.torque_t[i] != 0 {
            latency.push((c.torque_t[i] as f64 - t as f64) / 1e3);
        } else if !final_state {
            unanswered += 1;
        }
        if i > 0 && c.state_t[i - 1] != 0 {
            jitter.push((t as f64 - c.state_t[i - 1] as f64 - c.period_ns as f64) / 1e3);
        }
        if c.compute_ns[i] != u64::MAX {
            compute.push(c.compute_ns[i] as f64 / 1e3);
        }
        if c.wake_ns[i] != i64::MIN {
            wake.push(c.wake_ns[i] as f64 / 1e3);
        }
    }
    if let (Some(e), Some(base)) = (echo, c.base) {
        for ((s, wk), ta) in e.seq.iter().zip(&e.wake_ns).zip(&e.turnaround_ns) {
            let i = s.saturating_sub(base) as usize;
            if *s >= base && i >= lo && i < hi {
                wake.push(*wk as f64 / 1e3);
                compute.push(*ta as f64 / 1e3);
            }
        }
    }
    let cpu_percent = c.cpu.and_then(|((c0, t0), (c1, t1))| {
        let wall = t1.duration_since(t0).as_secs_f64();
        (wall > 0.0).then(|| 100.0 * (c1 - c0) / wall)
    });
    RunFigures {
        kind: kind.to_owned(),
        strategy: strategy.to_owned(),
        prefix: prefix.to_owned(),
        steps,
        latency_us: Distribution::of(&latency),
        compute_us: Distribution::of(&compute),
        period_jitter_us: Distribution::of(&jitter),
        wake_us: Distribution::of(&wake),
        missed,
        unanswered,
        daemon_misses: c.daemon_misses.map(|(a, b)| b.saturating_sub(a)),
        observer_lost_states: c.lost_states,
        cpu_percent,
        plant_summary: None,
        notes: Vec::new(),
        latencies: latency,
    }
}

/// Overhead of the daemon against the baseline of one strategy (ratios of closed-loop latency).
#[derive(Debug, Clone, Serialize)]
pub struct Overhead {
    /// Wait strategy.
    pub strategy: String,
    /// trocard p50 / baseline p50.
    pub p50_ratio: f64,
    /// trocard p99 / baseline p99.
    pub p99_ratio: f64,
    /// trocard p99.9 / baseline p99.9.
    pub p999_ratio: f64,
    /// trocard p50 − baseline p50, µs.
    pub p50_added_us: f64,
}

/// Ratios for every strategy that has both runs.
pub fn overheads(runs: &[RunFigures]) -> Vec<Overhead> {
    let mut out = Vec::new();
    for d in runs.iter().filter(|r| r.kind == "trocard") {
        let base = runs.iter().find(|r| {
            r.kind == "baseline" && (r.strategy == d.strategy || d.strategy == "attached")
        });
        if let (Some(dl), Some(bl)) = (d.latency_us, base.and_then(|b| b.latency_us)) {
            out.push(Overhead {
                strategy: d.strategy.clone(),
                p50_ratio: dl.p50 / bl.p50,
                p99_ratio: dl.p99 / bl.p99,
                p999_ratio: dl.p999 / bl.p999,
                p50_added_us: dl.p50 - bl.p50,
            });
        }
    }
    out
}

/// The text table of all runs.
pub fn lines(runs: &[RunFigures], over: &[Overhead]) -> Vec<String> {
    let mut out = Vec::new();
    let head = format!(
        "  {:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "µs", "min", "p50", "p90", "p99", "p99.9", "max"
    );
    for r in runs {
        out.push(format!(
            "{} / {} ({} steps, prefix {})",
            r.kind, r.strategy, r.steps, r.prefix
        ));
        out.push(head.clone());
        for (name, d) in [
            ("closed loop state->torque", &r.latency_us),
            ("compute", &r.compute_us),
            ("wake-up lateness", &r.wake_us),
            ("plant period jitter", &r.period_jitter_us),
        ] {
            match d {
                Some(d) => out.push(format!("  {name:<30} {}", d.row())),
                None => out.push(format!("  {name:<30} (no data)")),
            }
        }
        out.push(format!(
            "  missed {} (plant FLAG_MISSED), unanswered {}, daemon misses {}, observer lost {}, CPU {}",
            r.missed,
            r.unanswered,
            r.daemon_misses.map_or("-".into(), |m| m.to_string()),
            r.observer_lost_states,
            r.cpu_percent.map_or("-".into(), |c| format!("{c:.1} %")),
        ));
        for n in &r.notes {
            out.push(format!("  note: {n}"));
        }
    }
    if !over.is_empty() {
        out.push("overhead of trocard over the echo baseline (closed-loop latency):".into());
        for o in over {
            out.push(format!(
                "  {:<11} p50 x{:.2} (+{:.1} µs), p99 x{:.2}, p99.9 x{:.2}",
                o.strategy, o.p50_ratio, o.p50_added_us, o.p99_ratio, o.p999_ratio
            ));
        }
    }
    out
}

/// Histogram PNG of the closed-loop latency: one panel per strategy, baseline and trocard
/// overlaid, log-scaled counts.
pub fn histogram(path: &Path, runs: &[RunFigures]) -> anyhow::Result<()> {
    let mut strategies: Vec<&str> = Vec::new();
    for r in runs {
        if !strategies.contains(&r.strategy.as_str()) {
            strategies.push(&r.strategy);
        }
    }
    let rows = strategies.len().max(1);
    let root = BitMapBackend::new(path, (1200, 380 * rows as u32)).into_drawing_area();
    let e = |m: String| anyhow!("{}: {m}", path.display());
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let areas = root.split_evenly((rows, 1));
    for (area, s) in areas.iter().zip(&strategies) {
        let mine: Vec<&RunFigures> = runs.iter().filter(|r| r.strategy == *s).collect();
        // Up to the largest p99.9 of the panel, so the body of the distribution is visible.
        let hi = mine
            .iter()
            .filter_map(|r| r.latency_us.map(|d| d.p999))
            .fold(1.0_f64, f64::max)
            * 1.1;
        let bins = 120usize;
        let w = hi / bins as f64;
        let x: Range<f64> = 0.0..hi;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("closed-loop latency, {s} (tail beyond p99.9 cut)"),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(42)
            .y_label_area_size(70)
            .build_cartesian_2d(x, (0.5f64..1e6f64).log_scale())
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("state publish -> torque publish [µs]")
            .y_desc("count")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        for r in &mine {
            let mut counts = vec![0u64; bins];
            for &v in &r.latencies {
                if v >= 0.0 && v < hi {
                    counts[((v / w) as usize).min(bins - 1)] += 1;
                }
            }
            let mut pts = Vec::with_capacity(2 * bins);
            for (i, &n) in counts.iter().enumerate() {
                let y = (n as f64).max(0.5);
                pts.push((i as f64 * w, y));
                pts.push(((i + 1) as f64 * w, y));
            }
            let color = if r.kind == "baseline" {
                RGBColor(31, 119, 180)
            } else {
                RGBColor(214, 39, 40)
            };
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?
                .label(format!(
                    "{} (p50 {:.1}, p99 {:.1} µs)",
                    r.kind,
                    r.latency_us.map_or(f64::NAN, |d| d.p50),
                    r.latency_us.map_or(f64::NAN, |d| d.p99)
                ))
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 22, y)], color.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(120, 120, 120))
            .draw()
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_pair_states_with_their_answers_inside_the_window() {
        // 10 steps at 1 ms; answers 30 µs after each state except step 6; step 4 missed.
        let n = 10;
        let mut c = Collected {
            base: Some(100),
            period_ns: 1_000_000,
            state_t: (0..n)
                .map(|i| 1_000_000_000 + i * 1_000_000 + if i == 5 { 7_000 } else { 0 })
                .collect(),
            state_flags: vec![0; n as usize],
            torque_t: vec![0; n as usize],
            compute_ns: vec![u64::MAX; n as usize],
            wake_ns: vec![i64::MIN; n as usize],
            ..Collected::default()
        };
        for i in 0..n as usize {
            if i != 6 {
                c.torque_t[i] = c.state_t[i] + 30_000;
            }
        }
        c.state_flags[4] = JointState::FLAG_MISSED;
        let f = figures(
            "trocard",
            "event",
            "p",
            &c,
            Window {
                warmup: 2,
                ticks: 6,
            },
            None,
        );
        assert_eq!(f.steps, 6); // indices 2..8
        assert_eq!(f.missed, 1);
        assert_eq!(f.unanswered, 1); // index 6
        let l = f.latency_us.unwrap_or_else(|| panic!("no latency"));
        assert_eq!((l.count, l.min, l.max), (5, 30.0, 30.0));
        // Periods: 1 ms except 5 (+7 µs) and 6 (-7 µs).
        let j = f.period_jitter_us.unwrap_or_else(|| panic!("no jitter"));
        assert_eq!(j.count, 6);
        assert!((j.max - 7.0).abs() < 1e-9 && (j.min + 7.0).abs() < 1e-9);
    }
}
