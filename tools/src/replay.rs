//! `trocarctl experiment --replay FILE`: a daemon run's schedule replayed in-process
//! (`trocar_experiment::replay`) on the plant of the simulator's configuration, in
//! continuous time and optionally sampled, and per segment the figures over the aligned
//! windows beside the daemon's own (from `trocarctl watch --series`), with the change
//! against continuous time. Writes `replay.md` and `replay.json` to `--out`.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use trocar_dynamics::Model;
use trocar_experiment::ControlMode;
use trocar_experiment::plant::PlantSpec;
use trocar_experiment::replay::{ReplayGravity, ReplayResult, ReplaySettings, replay};
use trocar_experiment::schedule::{Schedule, WindowBook, WindowFigures, build_segment};
use trocar_mechanism::Law;
use trocar_sim_plant::config::SimConfig;

use crate::experiment::Args;

/// The daemon's figures, from its running ticks.
#[derive(Debug, Serialize)]
struct DaemonFigures {
    /// The CSV read.
    series: String,
    /// Running ticks read.
    ticks: usize,
    /// Plant period of the ticks (median spacing), s.
    period_s: f64,
    figures: Vec<WindowFigures>,
}

#[derive(Debug, Serialize)]
struct Output {
    schedule_file: String,
    plant_config: String,
    plant: String,
    ramp_s: f64,
    window_after_s: f64,
    transition_s: f64,
    daemon: Option<DaemonFigures>,
    continuous: ReplayResult,
    sampled: Option<ReplayResult>,
}

/// Reads `watch --series` CSV rows `(t_s, q)`.
fn read_series(path: &Path, nq: usize) -> Result<Vec<(f64, Vec<f64>)>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--daemon-series {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            if !line.starts_with("t_s,") {
                bail!(
                    "--daemon-series {}: the first line is not the header `t_s,mechanism_id,gain_set_id,q0,..`",
                    path.display()
                );
            }
            continue;
        }
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 3 + nq {
            bail!(
                "--daemon-series {} line {}: {} columns, expected {} (t_s, 2 ids, {nq} joints)",
                path.display(),
                i + 1,
                cols.len(),
                3 + nq
            );
        }
        let num = |s: &str| -> Result<f64> {
            let v: f64 = s.trim().parse().with_context(|| {
                format!(
                    "--daemon-series {} line {}: '{s}' is not a number",
                    path.display(),
                    i + 1
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "--daemon-series {} line {}: {v} is not finite",
                    path.display(),
                    i + 1
                );
            }
            Ok(v)
        };
        let t = num(cols[0])?;
        let q = cols[3..]
            .iter()
            .map(|c| num(c))
            .collect::<Result<Vec<_>>>()?;
        rows.push((t, q));
    }
    Ok(rows)
}

fn pct(a: f64, b: f64) -> String {
    if a.is_finite() && b.is_finite() && b != 0.0 {
        format!("{:+.1} %", 100.0 * (a / b - 1.0))
    } else {
        "—".into()
    }
}

fn mm(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{:.3}", 1e3 * v),
        _ => "—".into(),
    }
}

/// One figure of a window, m.
type Figure = fn(&WindowFigures) -> f64;

fn table(o: &Output, sampled_label: &str) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "Aligned windows (plant time, from {} s after each swap (the blend: {} s) to the next swap; figures every {} ms). \
         Plant: {} (RK4 every {} µs in-process). Daemon: its running ticks (telemetry: plant time, joint positions). \
         Continuous: {}.\n\n",
        o.window_after_s,
        o.ramp_s,
        o.continuous.figure_interval * 1e3,
        o.plant,
        o.continuous.plant_substep * 1e6,
        o.continuous.control
    ));
    s.push_str(&format!(
        "| segment | window s | figure | daemon | in-process {sampled_label} | continuous | daemon vs continuous | in-process {sampled_label} vs continuous |\n|---|---|---|---|---|---|---|---|\n"
    ));
    for (i, c) in o.continuous.figures.iter().enumerate() {
        let seg = &o.continuous.schedule.segments[c.window.segment];
        let d = o.daemon.as_ref().and_then(|d| d.figures.get(i));
        let sp = o.sampled.as_ref().and_then(|r| r.figures.get(i));
        let rows: [(&str, Figure); 4] = [
            ("tip RMS mm", |f| f.tip_rms),
            ("tip max mm", |f| f.tip_max),
            ("RCM max mm", |f| f.rcm_max),
            ("RCM RMS mm", |f| f.rcm_rms),
        ];
        for (name, get) in rows {
            let cv = get(c);
            s.push_str(&format!(
                "| {} ({}) | {:.3}–{:.3} | {name} | {} | {} | {} | {} | {} |\n",
                seg.mechanism,
                seg.gains,
                c.window.from,
                c.window.to,
                mm(d.map(get)),
                mm(sp.map(get)),
                mm(Some(cv)),
                d.map_or("—".into(), |d| pct(get(d), cv)),
                sp.map_or("—".into(), |x| pct(get(x), cv)),
            ));
        }
    }
    if let Some(d) = &o.daemon {
        let counts: Vec<String> = d.figures.iter().map(|f| f.samples.to_string()).collect();
        let cc: Vec<String> = o
            .continuous
            .figures
            .iter()
            .map(|f| f.samples.to_string())
            .collect();
        s.push_str(&format!(
            "\nSamples per window: daemon {}, in-process {} (daemon ticks read: {}, period {:.3} ms).\n",
            counts.join(" / "),
            cc.join(" / "),
            d.ticks,
            d.period_s * 1e3
        ));
    }
    for r in std::iter::once(&o.continuous).chain(o.sampled.as_ref()) {
        if let Some(e) = &r.instability {
            s.push_str(&format!("\n{}: ended early: {e}\n", r.control));
        }
    }
    s
}

/// Runs the replay mode of `trocarctl experiment`.
pub fn run(args: &Args, schedule_path: &Path, control: ControlMode, urdf: Model) -> Result<()> {
    let schedule = Schedule::from_file(schedule_path)?;
    let sim = SimConfig::from_file(&args.plant_config)
        .with_context(|| format!("--plant-config {}", args.plant_config.display()))?;
    let q0 = sim.q0.clone().with_context(|| {
        format!(
            "--plant-config {}: no q0 (the replay starts where the simulator does)",
            args.plant_config.display()
        )
    })?;
    let robot = Arc::new(urdf);
    let plant = PlantSpec::from_section(
        format!(
            "{} ([plant] of {})",
            if sim.plant.wall.enabled {
                "rigid body + body wall"
            } else {
                "rigid body"
            },
            args.plant_config.display()
        ),
        &robot,
        &sim.plant,
    )?;
    let dir = std::env::current_dir().context("current directory")?;
    let mut law = Law {
        inertia_scale: args.inertia_scale,
        ..Law::of_kind(args.law)
    };
    if let Some(o) = args.observer {
        law.disturbance_observer_s = o;
    }
    let window_after = args.window_after.unwrap_or(args.ramp_s);
    if !(window_after.is_finite() && window_after >= 0.0) {
        bail!("--window-after {window_after} s: must be finite and >= 0");
    }
    // The daemon's ticks, and their period: the in-process runs are scored at it too.
    let rows = match &args.daemon_series {
        Some(p) => Some(read_series(p, robot.nv())?),
        None => None,
    };
    let figure_interval = match &rows {
        Some(rows) if rows.len() > 1 => {
            let mut gaps: Vec<f64> = rows.windows(2).map(|w| w[1].0 - w[0].0).collect();
            gaps.sort_by(f64::total_cmp);
            gaps[gaps.len() / 2]
        }
        _ => match control {
            ControlMode::Sampled { rate_hz, .. } => 1.0 / rate_hz,
            ControlMode::Continuous => 1e-3,
        },
    };
    if !(figure_interval.is_finite() && figure_interval > 0.0) {
        bail!(
            "the daemon's ticks are not in increasing plant time (median spacing {figure_interval} s)"
        );
    }
    let base = ReplaySettings {
        figure_interval,
        max_substep: args.substep,
        ramp_s: args.ramp_s,
        window_after_s: window_after,
        gravity: if args.measured_gravity {
            ReplayGravity::Measured
        } else if args.law_gravity {
            ReplayGravity::Law
        } else {
            ReplayGravity::AsDaemon
        },
        transition_s: args.transition_s,
        law,
        rate_limit: (args.rate_limit > 0.0).then_some(args.rate_limit),
        ..ReplaySettings::default()
    };
    eprintln!(
        "replay: {} segments to {} s, continuous time{}",
        schedule.segments.len(),
        schedule.end_s,
        match control {
            ControlMode::Sampled { rate_hz, .. } => format!(" and sampled at {rate_hz} Hz"),
            ControlMode::Continuous => String::new(),
        }
    );
    let continuous = replay(&robot, &plant, &q0, &schedule, &dir, &base)?;
    eprintln!("continuous: {:.1} s wall", continuous.wall_time);
    let (sampled, sampled_label) = match control {
        ControlMode::Sampled { rate_hz, .. } => {
            let r = replay(
                &robot,
                &plant,
                &q0,
                &schedule,
                &dir,
                &ReplaySettings {
                    control,
                    ..base.clone()
                },
            )?;
            eprintln!("sampled: {:.1} s wall", r.wall_time);
            (Some(r), format!("{rate_hz} Hz"))
        }
        ControlMode::Continuous => (None, "sampled".to_string()),
    };
    let daemon = match (&args.daemon_series, rows) {
        (Some(p), Some(rows)) => {
            let rcm = schedule
                .segments
                .iter()
                .enumerate()
                .map(|(i, s)| build_segment(s, i, &robot, &dir).map(|(m, _)| m.rcm()))
                .collect::<Result<Vec<_>, _>>()?;
            let mut book = WindowBook::new(
                &robot,
                &schedule,
                schedule.windows(window_after),
                rcm,
                args.transition_s,
                base.max_speed,
            )?;
            for (t, q) in &rows {
                book.push(*t, q);
            }
            Some(DaemonFigures {
                series: p.display().to_string(),
                ticks: rows.len(),
                period_s: figure_interval,
                figures: book.figures(),
            })
        }
        _ => None,
    };
    let out = Output {
        schedule_file: schedule_path.display().to_string(),
        plant_config: args.plant_config.display().to_string(),
        plant: plant.label.clone(),
        ramp_s: args.ramp_s,
        window_after_s: window_after,
        transition_s: args.transition_s,
        daemon,
        continuous,
        sampled,
    };
    let md = table(&out, &sampled_label);
    print!("{md}");
    std::fs::create_dir_all(&args.out).with_context(|| format!("--out {}", args.out.display()))?;
    std::fs::write(args.out.join("replay.md"), &md)
        .with_context(|| format!("write {}/replay.md", args.out.display()))?;
    std::fs::write(
        args.out.join("replay.json"),
        serde_json::to_string_pretty(&out)?,
    )
    .with_context(|| format!("write {}/replay.json", args.out.display()))?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn write(text: &str) -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), text).unwrap();
        f
    }

    #[test]
    fn the_series_is_read_and_bad_lines_are_named() {
        let f =
            write("t_s,mechanism_id,gain_set_id,q0,q1\n0.017,1,1,0.5,-1e-3\n0.018,1,1,0.25,2\n");
        let rows = read_series(f.path(), 2).unwrap();
        assert_eq!(
            rows,
            vec![(0.017, vec![0.5, -1e-3]), (0.018, vec![0.25, 2.0])]
        );
        for (text, says) in [
            ("0.017,1,1,0.5,1\n", "header"),
            (
                "t_s,m,g,q0,q1\n0.017,1,1,0.5\n",
                "line 2: 4 columns, expected 5",
            ),
            (
                "t_s,m,g,q0,q1\n0.017,1,1,0.5,x\n",
                "line 2: 'x' is not a number",
            ),
            (
                "t_s,m,g,q0,q1\n0.017,1,1,0.5,NaN\n",
                "line 2: NaN is not finite",
            ),
        ] {
            let e = format!("{:#}", read_series(write(text).path(), 2).unwrap_err());
            assert!(e.contains(says), "{text:?}: {e}");
        }
    }
}
