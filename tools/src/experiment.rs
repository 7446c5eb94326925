//! `trocarctl experiment`: closed-loop simulation of a virtual-mechanism controller on the
//! rigid-body plant over the paper's eight curve (`trocar-experiment`), with metrics, CSV,
//! JSON and PNG figures.
//!
//! * `trocarctl experiment --mechanism NAME|FILE [--gains NAME|FILE] [--duration S]
//!   [--control-rate HZ|continuous] [--out DIR]`: one run.
//! * `trocarctl experiment --paper [--control-rate HZ] [--law implicit|explicit]
//!   [--duration S] [--out DIR]`: the paper's four cases in the continuous idealisation
//!   (figures) and, with a rate, each again sampled at that rate (zero-order hold, one sample
//!   of delay, the chosen law) beside it; for each case whether the loop sampled at the check
//!   rate is stable, by simulation and from the implemented discrete loop along the eight
//!   (`trocar_experiment::certify`), into `comparison.md` / `comparison.json`; with a rate
//!   also the spectral radius against the period (`radius_vs_period.png`) and the margin
//!   map (`margin_map.md`).
//! * `trocarctl experiment --robustness [--control-rate HZ] [--duration S] [--plants K,..]
//!   [--jobs N] [--out DIR]`: the paper's four cases under the implicit law at the rate (1 kHz
//!   by default), one sample of delay, on the grid of plant errors of
//!   `trocar_experiment::robustness` (`robustness.md`, `.csv`, `.json`, `robustness.png`).
//!
//! * `trocarctl experiment --replay demo-out/report.json|SCHEDULE.toml [--daemon-series
//!   demo-out/series.csv] [--control-rate HZ] [--plant-config deploy/sim.toml] [--out DIR]`:
//!   the daemon run's schedule replayed in-process in continuous time (and, with a rate,
//!   sampled at it as a cross-check) on `trocar-sim`'s plant, with per-segment figures over
//!   the aligned windows beside the daemon's own (`replay.md`, `replay.json`; `crate::replay`).
//!
//! A case file may carry a `[model]` section (`trocar_mechanism::model_section`): the
//! controller's armature and friction, applied to the `--urdf` model (or its own `urdf`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use trocar_dynamics::Model;
use trocar_experiment::paper::{
    CaseComparison, Comparison, PAPER_CASES, PaperCase, SampledFigures,
};
use trocar_experiment::run as sim;
use trocar_experiment::{
    ControlMode, ExperimentConfig, RunResult, Trajectory, certify, output, plot, stability,
};
use trocar_mechanism::{GainSet, Mechanism};

/// `trocarctl experiment` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Mechanism preset name (e.g. prismatic_extension) or mechanism TOML file.
    #[arg(long, value_name = "NAME|FILE", required_unless_present_any = ["paper", "cases", "robustness", "replay"])]
    mechanism: Option<String>,
    /// Gain preset name (e.g. paper_pe_w20) or gain TOML file; default: the mechanism's default gains.
    #[arg(long, value_name = "NAME|FILE", conflicts_with = "paper")]
    gains: Option<String>,
    /// Run the paper's four cases and write the comparison table.
    #[arg(long, conflicts_with_all = ["mechanism", "cases"])]
    paper: bool,
    /// Run the paper's four cases on the grid of plant errors (implicit law, one sample of
    /// delay, at `--control-rate`, 1000 Hz unless given) and write the robustness table.
    #[arg(long, conflicts_with_all = ["mechanism", "gains", "paper", "cases"])]
    robustness: bool,
    /// With `--robustness`: only these plants of the grid (comma-separated keys, e.g.
    /// `ideal,franka`).
    #[arg(
        long,
        value_name = "KEY,..",
        value_delimiter = ',',
        requires = "robustness"
    )]
    plants: Vec<String>,
    /// With `--robustness`: cases run in parallel on this many threads.
    #[arg(long, default_value_t = 2, value_name = "N")]
    jobs: usize,
    /// Run the cases of a case file (e.g. config/experiments/sampling.toml: paper,
    /// continuous-time and rate-aware synthesized gains) and write the comparison table.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["mechanism", "gains"])]
    cases: Option<std::path::PathBuf>,
    /// Simulated time, s (10 s = one full eight).
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    duration: f64,
    /// Controller timing: `continuous` (called every plant sub-step) or a rate in Hz
    /// (zero-order hold, one sample of delay unless --no-delay). With `--paper` or
    /// `--cases`, a rate runs every case a second time sampled at that rate, beside its
    /// continuous-time run, and the stability statements are made at that rate.
    #[arg(long, default_value = "continuous", value_name = "HZ|continuous")]
    pub(crate) control_rate: String,
    /// Sampled controller without the one-sample state-to-torque delay.
    #[arg(long)]
    no_delay: bool,
    /// Control law of the sampled controller: `implicit` (backward Euler at the predicted
    /// state, the default) or `explicit` (the paper's law).
    #[arg(long, default_value = "implicit", value_name = "explicit|implicit")]
    pub(crate) law: trocar_mechanism::LawKind,
    /// Scale of the implicit law's robot inertia model (1 = the URDF's).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub(crate) inertia_scale: f64,
    /// Largest plant RK4 step, s.
    #[arg(long, default_value_t = 1e-4, value_name = "S")]
    pub(crate) substep: f64,
    /// Metrics are also given for t >= this, s.
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    settle: f64,
    /// Ramp the reference in smoothly over this many seconds (default: no ramp).
    #[arg(long, value_name = "S")]
    ramp: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "experiment-out", value_name = "DIR")]
    pub(crate) out: PathBuf,
    /// Robot model.
    #[arg(
        long,
        default_value = "models/panda_instrument.urdf",
        value_name = "FILE"
    )]
    urdf: PathBuf,
    /// TrueType font for the plots.
    #[arg(long, default_value = plot::DEFAULT_FONT, value_name = "FILE")]
    font: PathBuf,
    /// Write CSV and JSON only.
    #[arg(long)]
    no_plots: bool,
    /// Do not clamp the commanded torque to the effort limits.
    #[arg(long)]
    no_clamp: bool,
    /// Control rate of the stability statements, Hz (default: the `--control-rate`, or
    /// 1000 in continuous time).
    #[arg(long, value_name = "HZ")]
    check_rate: Option<f64>,
    /// Simulated time of each sampled stability run, s.
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    check_duration: f64,
    /// Skip the stability statements (simulated and linearised).
    #[arg(long)]
    no_stability: bool,
    /// Replay the schedule of a daemon run in-process: `trocarctl watch --json`'s report or a
    /// schedule file (TOML, `trocar_experiment::schedule`); always in continuous time, and
    /// with `--control-rate HZ` also sampled at that rate (one sample of delay unless
    /// --no-delay, `--law`, the daemon's gravity and rate limit).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["mechanism", "gains", "paper", "cases", "robustness"])]
    pub(crate) replay: Option<PathBuf>,
    /// With `--replay`: the daemon's running ticks (`trocarctl watch --series`), scored over
    /// the same windows.
    #[arg(long, value_name = "FILE", requires = "replay")]
    pub(crate) daemon_series: Option<PathBuf>,
    /// With `--replay`: the plant simulator's configuration (its `q0` and `[plant]`).
    #[arg(long, default_value = "deploy/sim.toml", value_name = "FILE")]
    pub(crate) plant_config: PathBuf,
    /// With `--replay`: the daemon's swap blend (`[limits] ramp_s`), s; the figure windows
    /// start this long after each swap.
    #[arg(long, default_value_t = 0.2, value_name = "S")]
    pub(crate) ramp_s: f64,
    /// With `--replay`: start each figure window this long after its segment's start
    /// instead of `--ramp-s` (to see how much of a difference is the transient after a swap).
    #[arg(long, value_name = "S")]
    pub(crate) window_after: Option<f64>,
    /// With `--replay`: the daemon's `[reference] transition_s`, s.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub(crate) transition_s: f64,
    /// With `--replay`: the daemon's `[limits] rate_limit` on the control torque of the
    /// sampled replay, N·m/s (0: none).
    #[arg(long, default_value_t = 1000.0, value_name = "NMS")]
    pub(crate) rate_limit: f64,
    /// With `--replay`: `g(q)` of the measured state beside every controller, instead of
    /// the daemon's rule (the implicit law's own `g` at its predicted midpoints under one
    /// sample of delay): what a feed-forward one period late costs.
    #[arg(long, requires = "replay", conflicts_with = "law_gravity")]
    pub(crate) measured_gravity: bool,
    /// With `--replay`: every controller computes its own `g` (the explicit law's at the
    /// measured state).
    #[arg(long, requires = "replay")]
    pub(crate) law_gravity: bool,
    /// With `--replay`: the implicit law's disturbance-estimate time constant, s (default
    /// the daemon's, 0.01).
    #[arg(long, value_name = "S")]
    pub(crate) observer: Option<f64>,
    /// Add the posture element of this file (a `[posture]` table, e.g.
    /// config/posture/weak.toml) to every mechanism run.
    #[arg(long, value_name = "FILE")]
    posture: Option<PathBuf>,
}

/// Runs `trocarctl experiment`.
pub fn run(args: Args) -> Result<()> {
    if let Some(r) = args.check_rate
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--check-rate {r} Hz: must be finite and > 0");
    }
    let control = parse_control(&args.control_rate, args.no_delay)?;
    let urdf = Model::from_urdf_file(&args.urdf)
        .with_context(|| format!("--urdf '{}': cannot load the model", args.urdf.display()))?;
    if let Some(schedule) = &args.replay {
        return crate::replay::run(&args, schedule, control, urdf);
    }
    if !args.no_plots {
        plot::load_font(&args.font)?;
    }
    if args.robustness {
        return robustness(&args, urdf);
    }
    let model = Arc::new(urdf);
    if args.paper {
        let cases: Vec<CaseSpec> = PAPER_CASES.iter().map(CaseSpec::from).collect();
        compare(&args, model, None, &cases, true)
    } else if let Some(path) = &args.cases {
        let cases = CaseFile::load(path)?;
        let model = match &cases.model {
            Some(section) => Arc::new(controller_model(section, &model, path)?),
            None => model,
        };
        compare(&args, model, cases.model.as_ref(), &cases.case, false)
    } else {
        single(&args, model)
    }
}

/// A case file (`--cases`): `[[case]]` tables, run in order.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseFile {
    /// `[model]`: what the controller knows beyond the URDF (armature, friction).
    #[serde(default)]
    model: Option<trocar_mechanism::ModelSection>,
    case: Vec<CaseSpec>,
}

/// The controller's model of a case file: its `[model]` section on its own `urdf`
/// (relative to the file) or on `urdf`.
fn controller_model(
    section: &trocar_mechanism::ModelSection,
    urdf: &Model,
    file: &Path,
) -> Result<Model> {
    let base = match &section.urdf {
        Some(p) => {
            let p = file.parent().unwrap_or(Path::new(".")).join(p);
            Model::from_urdf_file(&p).with_context(|| {
                format!(
                    "--cases '{}': [model] urdf '{}'",
                    file.display(),
                    p.display()
                )
            })?
        }
        None => urdf.clone(),
    };
    section
        .applied(&base)
        .with_context(|| format!("--cases '{}'", file.display()))
}

/// One case of a comparison.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseSpec {
    /// Short key: the output sub-directory name.
    key: String,
    /// Row and figure title.
    label: String,
    /// Mechanism preset name or file (relative to the working directory).
    mechanism: String,
    /// Gain preset name or file.
    gains: String,
    /// Timing of the figure run: `continuous` or a rate in Hz (zero-order hold, one sample
    /// of delay).
    #[serde(default = "continuous")]
    control: String,
}

fn continuous() -> String {
    "continuous".into()
}

impl From<&PaperCase> for CaseSpec {
    fn from(c: &PaperCase) -> Self {
        CaseSpec {
            key: c.key.into(),
            label: c.label.into(),
            mechanism: c.mechanism.into(),
            gains: c.gains.into(),
            control: continuous(),
        }
    }
}

impl CaseFile {
    fn load(path: &Path) -> Result<CaseFile> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--cases '{}': cannot read", path.display()))?;
        let f: CaseFile = toml::from_str(&text)
            .with_context(|| format!("--cases '{}': not a valid case file", path.display()))?;
        if let Some(m) = &f.model {
            m.validate()
                .with_context(|| format!("--cases '{}'", path.display()))?;
        }
        if f.case.is_empty() {
            bail!("--cases '{}': no [[case]] entries", path.display());
        }
        let mut keys = std::collections::BTreeSet::new();
        for c in &f.case {
            if c.key.is_empty()
                || !c
                    .key
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
            {
                bail!(
                    "--cases '{}': case key '{}' must be non-empty [A-Za-z0-9_-] (it names a directory)",
                    path.display(),
                    c.key
                );
            }
            if !keys.insert(c.key.clone()) {
                bail!(
                    "--cases '{}': case key '{}' appears twice",
                    path.display(),
                    c.key
                );
            }
            parse_control(&c.control, false)
                .with_context(|| format!("--cases '{}': case '{}'", path.display(), c.key))?;
        }
        Ok(f)
    }
}

fn load_mechanism(spec: &str, model: Arc<Model>, posture: Option<&Path>) -> Result<Arc<Mechanism>> {
    let m = if Path::new(spec).is_file() {
        Mechanism::from_file(spec, model)
    } else {
        Mechanism::preset(spec, model)
    };
    let m = m.with_context(|| format!("--mechanism '{spec}'"))?;
    let Some(path) = posture else {
        return Ok(Arc::new(m));
    };
    let p = trocar_mechanism::PostureConfig::from_file(path)
        .with_context(|| format!("--posture '{}'", path.display()))?;
    Ok(Arc::new(m.with_posture(&p).with_context(|| {
        format!("--posture '{}' on '{spec}'", path.display())
    })?))
}

fn load_gains(spec: Option<&str>, mech: &Mechanism) -> Result<GainSet> {
    let g = match spec {
        Some(s) if Path::new(s).is_file() => GainSet::from_file(mech, s),
        Some(s) => GainSet::preset(mech, s),
        None => GainSet::default_for(mech),
    };
    g.with_context(|| format!("--gains '{}'", spec.unwrap_or("<mechanism default>")))
}

fn base_config(args: &Args) -> ExperimentConfig {
    ExperimentConfig {
        duration: args.duration,
        max_substep: args.substep,
        settle_time: args.settle,
        trajectory: Trajectory::paper_eight().with_ramp(args.ramp),
        clamp_effort: !args.no_clamp,
        law: trocar_mechanism::Law {
            kind: args.law,
            inertia_scale: args.inertia_scale,
            ..trocar_mechanism::Law::default()
        },
        ..ExperimentConfig::default()
    }
}

fn parse_control(text: &str, no_delay: bool) -> Result<ControlMode> {
    if text.eq_ignore_ascii_case("continuous") {
        if no_delay {
            bail!("--no-delay only applies to a sampled controller (--control-rate HZ)");
        }
        return Ok(ControlMode::Continuous);
    }
    let rate: f64 = text.parse().with_context(|| {
        format!("--control-rate '{text}': expected a rate in Hz or 'continuous'")
    })?;
    if !(rate.is_finite() && rate > 0.0) {
        bail!("--control-rate {rate} Hz: must be finite and > 0");
    }
    Ok(ControlMode::Sampled {
        rate_hz: rate,
        delay: !no_delay,
    })
}

fn progress_bar(label: &str) -> ProgressBar {
    let pb = ProgressBar::new(1000);
    if let Ok(style) = ProgressStyle::with_template(
        "{msg:24} [{bar:40.cyan/blue}] {percent:>3}% {elapsed_precise}",
    ) {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(label.to_string());
    pb
}

fn run_with_bar(
    label: &str,
    mech: &Arc<Mechanism>,
    gains: &GainSet,
    cfg: &ExperimentConfig,
) -> Result<RunResult> {
    let pb = progress_bar(label);
    let seed = sim::default_seed();
    let result = sim::run(mech, gains, cfg, &seed, &mut |f| {
        pb.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64)
    })
    .with_context(|| format!("experiment '{label}'"))?;
    pb.finish();
    Ok(result)
}

/// Linearised poses of `mech` along the eight curve (`n` reference points over one period),
/// all on the centre pose's branch.
fn print_summary(label: &str, r: &RunResult) {
    let s = &r.summary;
    let mm = |x: f64| 1e3 * x;
    println!("{label}: {} — {}", s.mechanism, s.control);
    match &s.instability {
        None => println!("  stable over {:.3} s", s.simulated_time),
        Some(i) => println!("  UNSTABLE at t = {:.4} s: {}", i.t, i.reason),
    }
    println!(
        "  tip error: RMS {:.4} mm (t >= {} s: {:.4} mm), max {:.4} mm ({:.4} mm)",
        mm(s.tip_error.rms),
        s.settle_time,
        mm(s.tip_error.rms_settled),
        mm(s.tip_error.max),
        mm(s.tip_error.max_settled)
    );
    println!(
        "  shaft axis to RCM: max {:.4} mm (t >= {} s: {:.4} mm)",
        mm(s.rcm_distance.max),
        s.settle_time,
        mm(s.rcm_distance.max_settled)
    );
    println!(
        "  torque w/o gravity: max {:.3} N·m (settled {:.4} N·m); rate max {:.1} N·m/s (settled {:.3} N·m/s)",
        s.max_torque[0], s.max_torque[1], s.max_torque_rate[0], s.max_torque_rate[1]
    );
    println!(
        "  cond(J_c): {:.1} .. {:.1} ({} samples); energy balance residual {:.3e} J (damper work {:.3e} J)",
        s.condition.min,
        s.condition.max,
        s.condition.samples,
        s.energy.balance_residual_final,
        s.energy.dissipated_dampers
    );
    println!("  wall time {:.2} s", s.wall_time);
}

fn single(args: &Args, model: Arc<Model>) -> Result<()> {
    let spec = args.mechanism.as_deref().unwrap_or_default();
    let mech = load_mechanism(spec, model, args.posture.as_deref())?;
    let gains = load_gains(args.gains.as_deref(), &mech)?;
    let mut cfg = base_config(args);
    cfg.control = parse_control(&args.control_rate, args.no_delay)?;
    let label = mech.name().to_string();
    let result = run_with_bar(&label, &mech, &gains, &cfg)?;
    let written = output::write_run(&args.out, &mech, &result, &label, !args.no_plots)?;
    print_summary(&label, &result);
    if !args.no_stability {
        let rate = check_rate(args);
        let lin = certify::certify_along_eight(&mech, &gains, args.law, rate, 20)?;
        print_certificate(&lin);
        let path = args.out.join("stability.json");
        output::write_json(&path, &lin)?;
        println!("  wrote {}", path.display());
    }
    for p in written {
        println!("  wrote {}", p.display());
    }
    Ok(())
}

/// Rate of the stability statements: `--check-rate`, else the `--control-rate`, else 1 kHz.
fn check_rate(args: &Args) -> f64 {
    args.check_rate
        .unwrap_or(match parse_control(&args.control_rate, args.no_delay) {
            Ok(ControlMode::Sampled { rate_hz, .. }) => rate_hz,
            _ => 1000.0,
        })
}

fn print_certificate(c: &certify::LoopCertificate) {
    println!(
        "  implemented discrete loop at {:.0} Hz (zero-order hold, {} sample of delay, {} poses along the eight): \
         {} law rho = {:.4} ({}, worst at {}); explicit law rho = {:.4}, stable from {}; \
         implicit law with a second, uncompensated sample of delay rho = {:.4}",
        c.rate_hz,
        c.delay_samples,
        c.poses,
        c.law,
        c.worst_radius,
        if c.stable { "stable" } else { "UNSTABLE" },
        c.worst_pose,
        c.explicit_radius,
        c.explicit_lowest_stable_rate_hz
            .map_or("no rate up to 1 MHz".into(), |r| format!("{r:.0} Hz")),
        c.implicit_extra_delay_radius,
    );
    if let Some(n) = &c.note {
        println!("  ({n})");
    }
}

/// Runs `cases` (figure run, with a `--control-rate` the same case sampled at that rate,
/// then the sampled-rate statements) and writes the comparison; `paper_figures`: also the
/// paper-layout figures (results.png, relaxed_rcm.png).
fn compare(
    args: &Args,
    model: Arc<Model>,
    section: Option<&trocar_mechanism::ModelSection>,
    cases: &[CaseSpec],
    paper_figures: bool,
) -> Result<()> {
    let wall = Instant::now();
    let mut base = base_config(args);
    if let Some(s) = section {
        base.law = s.law(base.law);
    }
    let rate = check_rate(args);
    let sampled_control = match parse_control(&args.control_rate, args.no_delay)? {
        ControlMode::Continuous => None,
        c => Some(c),
    };
    output::create_dir(&args.out)?;
    let mut rows = Vec::new();
    let mut results = Vec::new();
    let mut sampled_results = Vec::new();
    let mut radius_curves = Vec::new();
    let mut margins = Vec::new();
    for case in cases {
        let mech = load_mechanism(&case.mechanism, model.clone(), args.posture.as_deref())?;
        let gains = load_gains(Some(&case.gains), &mech)?;
        let cfg = ExperimentConfig {
            control: parse_control(&case.control, false)?,
            ..base.clone()
        };
        let label = case.label.as_str();
        let result = run_with_bar(label, &mech, &gains, &cfg)?;
        let dir = args.out.join(&case.key);
        output::write_run(&dir, &mech, &result, label, !args.no_plots)?;
        print_summary(label, &result);
        let mut row = CaseComparison::from_run(&case.key, label, &result.summary);
        if let Some(control) = sampled_control {
            let scfg = ExperimentConfig {
                control,
                ..base.clone()
            };
            let slabel = format!("{label} @ {}", scfg.control.describe());
            let sres = run_with_bar(&slabel, &mech, &gains, &scfg)?;
            let sdir = args.out.join(format!("{}_sampled", case.key));
            output::write_run(&sdir, &mech, &sres, &slabel, !args.no_plots)?;
            print_summary(&slabel, &sres);
            row.sampled = Some(SampledFigures::against(
                &sres.summary,
                &result.summary,
                Some(sres.summary.max_torque_rate_start),
            ));
            sampled_results.push((case, sres));
        }
        if !args.no_stability {
            let check = ExperimentConfig {
                duration: args.check_duration,
                ..base.clone()
            };
            let seed = sim::default_seed();
            let spinner = ProgressBar::new_spinner();
            spinner.set_message(format!("{label}: sampled-rate checks"));
            spinner.enable_steady_tick(std::time::Duration::from_millis(200));
            row.simulated_at_rate = Some(stability::check_rate(
                &mech, &gains, &check, &seed, rate, true,
            )?);
            row.simulated_lowest_rate = stability::lowest_stable_rate(
                &mech,
                &gains,
                &check,
                &seed,
                true,
                (500.0, 16000.0),
                0.03,
            )?;
            let cert = certify::certify_along_eight(&mech, &gains, args.law, rate, 20)?;
            print_certificate(&cert);
            row.linear = Some(cert);
            if sampled_control.is_some() {
                let poses = certify::poses_along_eight(&mech, 12)?;
                let nq = mech.n_joints();
                radius_curves.push((
                    label.to_string(),
                    certify::radius_against_period(&poses, nq, &gains, (5e-5, 1e-2), 41)?,
                ));
                margins.push((
                    label.to_string(),
                    certify::margin_map(&poses, nq, &gains, rate, &MARGIN_SCALES, &MARGIN_DELAYS)?,
                ));
            }
            spinner.finish_and_clear();
        }
        rows.push(row);
        results.push((case, mech, result));
    }
    if !args.no_plots && !paper_figures {
        // One column per case that stayed stable (a diverged run would flatten the axes).
        let figure: Vec<(&str, &trocar_experiment::TimeSeries)> = results
            .iter()
            .filter(|(_, _, r)| r.summary.stable)
            .map(|(c, _, r)| (c.label.as_str(), &r.series))
            .collect();
        if !figure.is_empty() {
            let path = args.out.join("results.png");
            plot::case_figure(&path, &figure, base.settle_time)?;
            println!("wrote {}", path.display());
        }
    }
    if !args.no_plots && paper_figures {
        let figure: Vec<(&str, &trocar_experiment::TimeSeries)> = results
            .iter()
            .filter(|(c, _, _)| c.key != "relaxed_pe")
            .map(|(c, _, r)| (c.label.as_str(), &r.series))
            .collect();
        let path = args.out.join("results.png");
        plot::case_figure(&path, &figure, base.settle_time)?;
        println!("wrote {}", path.display());
        let pe = results.iter().find(|(c, _, _)| c.key == "pe_w20");
        let relaxed = results.iter().find(|(c, _, _)| c.key == "relaxed_pe");
        if let Some(((case, _, relaxed), hw)) =
            relaxed.and_then(|r| output::relaxed_rcm_half_widths(&r.1).map(|hw| (r, hw)))
        {
            let path = args.out.join("relaxed_rcm.png");
            plot::relaxed_figure(
                &path,
                case.label.as_str(),
                &relaxed.series,
                hw,
                pe.map(|(c, _, r)| (c.label.as_str(), &r.series)),
            )?;
            println!("wrote {}", path.display());
        }
    }
    if !args.no_plots && !sampled_results.is_empty() {
        let figure: Vec<(&str, &trocar_experiment::TimeSeries)> = sampled_results
            .iter()
            .filter(|(c, r)| r.summary.stable && !(paper_figures && c.key == "relaxed_pe"))
            .map(|(c, r)| (c.label.as_str(), &r.series))
            .collect();
        if !figure.is_empty() {
            let path = args.out.join("results_sampled.png");
            plot::case_figure(&path, &figure, base.settle_time)?;
            println!("wrote {}", path.display());
        }
    }
    if !args.no_plots && !radius_curves.is_empty() {
        let curves: Vec<(&str, &[certify::PeriodPoint])> = radius_curves
            .iter()
            .map(|(l, c)| (l.as_str(), c.as_slice()))
            .collect();
        let path = args.out.join("radius_vs_period.png");
        plot::radius_figure(&path, &curves)?;
        println!("wrote {}", path.display());
    }
    if !radius_curves.is_empty() {
        let path = args.out.join("radius_vs_period.json");
        output::write_json(&path, &radius_curves)?;
        println!("wrote {}", path.display());
    }
    if !margins.is_empty() {
        let md = margin_markdown(rate, &margins);
        let path = args.out.join("margin_map.md");
        output::write_text(&path, &md)?;
        println!("\n{md}");
        println!("wrote {}", path.display());
    }
    let comparison = Comparison {
        duration: base.duration,
        settle_time: base.settle_time,
        plant_substep: base.max_substep,
        check_rate_hz: rate,
        check_duration: args.check_duration,
        law: args.law.name().to_string(),
        cases: rows,
    };
    let md = comparison.markdown();
    let md_path = args.out.join("comparison.md");
    output::write_text(&md_path, &md)?;
    let json_path = args.out.join("comparison.json");
    output::write_json(&json_path, &comparison)?;
    println!("\n{md}");
    println!("wrote {} and {}", md_path.display(), json_path.display());
    println!("total wall time {:.1} s", wall.elapsed().as_secs_f64());
    Ok(())
}

/// `trocarctl experiment --robustness`.
fn robustness(args: &Args, urdf: Model) -> Result<()> {
    use trocar_experiment::robustness;
    let wall = Instant::now();
    let rate = match parse_control(&args.control_rate, args.no_delay)? {
        ControlMode::Continuous => 1000.0,
        ControlMode::Sampled { rate_hz, delay } => {
            if !delay {
                bail!("--robustness runs with one sample of delay (drop --no-delay)");
            }
            rate_hz
        }
    };
    if args.law != trocar_mechanism::LawKind::Implicit {
        bail!(
            "--robustness runs the implicit law (drop --law {})",
            args.law.name()
        );
    }
    let grid = robustness::select_plants(&args.plants)?;
    let cases = robustness::paper_cases(&Arc::new(urdf.clone()))?;
    let cfg = ExperimentConfig {
        control: ControlMode::sampled(rate),
        limits: robustness::robustness_limits(),
        record: false,
        ..base_config(args)
    };
    println!(
        "robustness: {} cases x {} plants, {} s each, {}",
        cases.len(),
        grid.len(),
        cfg.duration,
        cfg.describe_control()
    );
    let seed = sim::default_seed();
    let table = robustness::run_grid(&cases, &grid, &urdf, &cfg, &seed, args.jobs, &|r| {
        println!(
            "  {:16} {:32} {} tip RMS {:.4} mm, RCM max {:.4} mm, trocar force max {} ({:.1} s)",
            r.case,
            r.plant_label,
            if r.stable { "stable  " } else { "UNSTABLE" },
            r.tip_rms_mm,
            r.rcm_max_mm,
            r.trocar_force_max_n
                .map_or("—".to_string(), |f| format!("{f:.3} N")),
            r.wall_time_s
        )
    })?;
    let written = robustness::write_outputs(&args.out, &table, !args.no_plots)?;
    println!("\n{}", table.markdown());
    for p in written {
        println!("wrote {}", p.display());
    }
    println!("total wall time {:.1} s", wall.elapsed().as_secs_f64());
    Ok(())
}

/// Inertia-model scales of the margin map (rows).
const MARGIN_SCALES: [f64; 7] = [0.25, 0.5, 0.8, 1.0, 1.25, 1.5, 2.0];
/// Extra samples of plant delay of the margin map (columns).
const MARGIN_DELAYS: [usize; 3] = [0, 1, 2];

/// The margin maps as Markdown: one table per case, radius over inertia scale × extra delay.
fn margin_markdown(rate: f64, maps: &[(String, Vec<Vec<f64>>)]) -> String {
    let mut s = format!(
        "## Margin map at {rate:.0} Hz: worst spectral radius of the implicit law along the eight\n\n\
         Rows: the controller's inertia model relative to the plant's; columns: samples of plant \
         delay beyond the one the law compensates. Bold: unstable (ρ ≥ 1).\n"
    );
    for (label, map) in maps {
        s.push_str(&format!("\n### {label}\n\n| inertia scale |"));
        for d in MARGIN_DELAYS {
            s.push_str(&format!(" +{d} sample{} |", if d == 1 { "" } else { "s" }));
        }
        s.push_str(&format!("\n|---|{}\n", "---|".repeat(MARGIN_DELAYS.len())));
        for (scale, row) in MARGIN_SCALES.iter().zip(map) {
            s.push_str(&format!("| {scale} |"));
            for r in row {
                if *r >= 1.0 {
                    s.push_str(&format!(" **{r:.4}** |"));
                } else {
                    s.push_str(&format!(" {r:.4} |"));
                }
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn case_files_are_validated_with_the_offending_entry_named() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let ok = write(
            "ok.toml",
            "[[case]]\nkey = \"a\"\nlabel = \"A\"\nmechanism = \"prismatic_extension\"\n\
             gains = \"paper_pe_w20\"\ncontrol = \"1000\"\n",
        );
        let f = CaseFile::load(&ok).unwrap();
        assert_eq!(f.case.len(), 1);
        assert_eq!(f.case[0].control, "1000");
        let shipped = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/experiments/sampling.toml"
        );
        assert!(CaseFile::load(Path::new(shipped)).unwrap().case.len() >= 4);
        for (name, text, needle) in [
            ("empty.toml", "case = []\n", "no [[case]]"),
            (
                "dup.toml",
                "[[case]]\nkey = \"a\"\nlabel = \"A\"\nmechanism = \"m\"\ngains = \"g\"\n\
                 [[case]]\nkey = \"a\"\nlabel = \"B\"\nmechanism = \"m\"\ngains = \"g\"\n",
                "appears twice",
            ),
            (
                "rate.toml",
                "[[case]]\nkey = \"a\"\nlabel = \"A\"\nmechanism = \"m\"\ngains = \"g\"\ncontrol = \"fast\"\n",
                "case 'a'",
            ),
            (
                "key.toml",
                "[[case]]\nkey = \"../x\"\nlabel = \"A\"\nmechanism = \"m\"\ngains = \"g\"\n",
                "names a directory",
            ),
            (
                "field.toml",
                "[[case]]\nkey = \"a\"\nlabel = \"A\"\nmechanism = \"m\"\ngain = \"g\"\n",
                "not a valid case file",
            ),
        ] {
            let p = write(name, text);
            let e = format!("{:#}", CaseFile::load(&p).unwrap_err());
            assert!(e.contains(needle), "{name}: {e}");
        }
    }

    #[test]
    fn case_files_take_a_model_section() {
        let dir = tempfile::tempdir().unwrap();
        let case = "[[case]]\nkey = \"a\"\nlabel = \"A\"\nmechanism = \"prismatic_extension\"\n\
                    gains = \"paper_pe_w20\"\n";
        let ok = dir.path().join("ok.toml");
        std::fs::write(
            &ok,
            format!("[model]\narmature = 0.1\n[model.friction]\ncoulomb = 0.2\n{case}"),
        )
        .unwrap();
        let f = CaseFile::load(&ok).unwrap();
        let section = f.model.unwrap();
        let urdf = Model::from_urdf_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/panda_instrument.urdf"
        ))
        .unwrap();
        let m = controller_model(&section, &urdf, &ok).unwrap();
        assert_eq!(m.armature().as_slice(), &[0.1; 7]);
        assert_eq!(m.friction().as_slice(), &[0.2; 7]);
        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, format!("[model]\narmature = -1.0\n{case}")).unwrap();
        let e = format!("{:#}", CaseFile::load(&bad).unwrap_err());
        assert!(e.contains("model.armature"), "{e}");
        let short = dir.path().join("short.toml");
        std::fs::write(&short, format!("[model]\narmature = [0.1, 0.1]\n{case}")).unwrap();
        let f = CaseFile::load(&short).unwrap();
        let e = format!(
            "{:#}",
            controller_model(&f.model.unwrap(), &urdf, &short).unwrap_err()
        );
        assert!(
            e.contains("model.armature") && e.contains("7 values"),
            "{e}"
        );
    }

    #[test]
    fn control_rate_parsing() {
        assert_eq!(
            parse_control("continuous", false).unwrap(),
            ControlMode::Continuous
        );
        assert_eq!(
            parse_control("1000", false).unwrap(),
            ControlMode::Sampled {
                rate_hz: 1000.0,
                delay: true
            }
        );
        assert_eq!(
            parse_control("4000", true).unwrap(),
            ControlMode::Sampled {
                rate_hz: 4000.0,
                delay: false
            }
        );
        assert!(parse_control("continuous", true).is_err());
        assert!(parse_control("fast", false).is_err());
        assert!(parse_control("-5", false).is_err());
    }
}
