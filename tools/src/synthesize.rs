//! `trocarctl synthesize` and `trocarctl gains check`: LMI gain synthesis on a mechanism's
//! own linearisation at a task's design poses, and independent certification of any gain
//! set (the paper's included), optionally at the control rate the daemon runs: the
//! continuous certificate plus the discrete certificate of the implemented loop
//! (`trocar_synthesis::loop_certify`, the law the controller runs).
//!
//! `--w1 10,20,50,100` runs a sweep (module `synthesize_sweep`): one design per weight,
//! with a table, a CSV and a plot.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use trocar_mechanism::{CoordinateUnit, GainSet, LawKind, Mechanism};
use trocar_synthesis::{
    Certificate, CheckFailure, DesignPose, GainBound, GammaMode, LinearizedPose, LoopCertificate,
    LoopCertifySpec, LoopPose, Objective, RateSearch, SamplingDesign, SolverBackend, SpringCap,
    SynthesisResult, SynthesisSpec, TaskSpec, Weight, certify, certify_loop, design_poses,
    lowest_loop_rate, lowest_stable_rate, solver_description, synthesize,
};

/// How `--control-rate` enters the synthesis with `--law explicit` (with the implicit law
/// the continuous design is certified on the implemented loop as it is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Sampling {
    /// Per-spring gain caps from the rate, tightened until the sampled check passes, then
    /// certified reductions of the dominant gains if the capped LMI is infeasible.
    Caps,
    /// Pole-region LMI (every pole right of -alpha, alpha from the rate, halved on failure).
    PoleRegion,
    /// No sampling design: solve in continuous time and only certify at the rate.
    Certify,
}

/// Which LMI point `synthesize` returns (see `trocar_synthesis::Objective`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectiveArg {
    /// The softest gains the LMI accepts.
    LeastGain,
    /// The point closest to --target (e.g. the paper's gains, or the set running).
    Closest,
    /// As stiff as the budget (--k-budget/--c-budget, --spring-bound) and the LMI allow.
    Stiffest,
    /// Least gamma under the budget (every spring needs a bound: --max-gain, or the budget
    /// plus --spring-bound for the rest).
    BestGamma,
}

/// Solver of the LMI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendArg {
    /// Structured Schur-complement interior-point method (Clarabel as fallback).
    Structured,
    /// Clarabel only.
    Clarabel,
}

/// Options shared by `synthesize` and `gains check`.
#[derive(Debug, clap::Args)]
pub struct Common {
    /// Mechanism: a preset name (e.g. prismatic_extension) or a TOML file.
    #[arg(long)]
    pub(crate) mechanism: String,
    /// Task file with the design poses (e.g. config/tasks/paper_grid.toml).
    #[arg(long)]
    pub(crate) task: PathBuf,
    /// Robot model.
    #[arg(long, default_value = "models/panda_instrument.urdf")]
    pub(crate) urdf: PathBuf,
    /// Weight W1 on the exogenous positions (scalar times identity), 1/m; for
    /// `synthesize` a comma-separated list runs a sweep (e.g. 10,20,50,100).
    #[arg(long, default_value = "20", value_name = "W[,W..]")]
    pub(crate) w1: String,
    /// Weight W2 on the exogenous velocities (scalar times identity), s/m.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) w2: f64,
    /// Required L2 gain from F_d to the weighted output.
    #[arg(long, default_value_t = 1.0)]
    pub(crate) gamma: f64,
    /// Control rate (Hz) to design / certify for: zero-order hold and one sample of delay.
    #[arg(long)]
    pub(crate) control_rate: Option<f64>,
    /// Control law of the sampled controller the discrete certificate models.
    #[arg(long, default_value = "implicit", value_name = "implicit|explicit")]
    pub(crate) law: LawKind,
    /// Cut-off of the controller's low-pass on the measured velocity, Hz, that the discrete
    /// certificate (and `--track`) models: the daemon's `[controller] velocity_filter_hz`
    /// (0: none, the default). Needs --control-rate.
    #[arg(
        long,
        value_name = "HZ",
        requires = "control_rate",
        allow_negative_numbers = true,
        default_value_t = trocar_mechanism::velocity_filter::DEFAULT_CUTOFF_HZ
    )]
    pub(crate) velocity_filter: f64,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub(crate) json: bool,
}

/// `trocarctl synthesize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub(crate) common: Common,
    /// Which point of the LMI's feasible set to return. The default, `stiffest` under the
    /// default budget, tracked best of the four on the paper's PE task at 1 kHz
    /// (docs/synthesis.md §7).
    #[arg(long, value_enum, default_value_t = ObjectiveArg::Stiffest)]
    pub(crate) objective: ObjectiveArg,
    /// Gain set (preset name or file) that `--objective closest` approaches.
    #[arg(long, value_name = "NAME|FILE")]
    pub(crate) target: Option<String>,
    /// Stiffness budget of every translational spring (N/m), for `stiffest` / `best-gamma`
    /// (the other objectives take only --spring-bound and --max-gain).
    #[arg(long, value_name = "N/M", default_value_t = 5000.0)]
    pub(crate) k_budget: f64,
    /// Damping budget of every translational spring (N·s/m), for `stiffest` / `best-gamma`.
    #[arg(long, value_name = "NS/M", default_value_t = 1000.0)]
    pub(crate) c_budget: f64,
    /// Bounds of one spring, `NAME=K_MAX,C_MAX` (repeatable; overrides the budget).
    #[arg(long, value_name = "NAME=K,C")]
    pub(crate) spring_bound: Vec<String>,
    /// Minimise gamma instead of a feasibility solve at --gamma (same as
    /// `--objective best-gamma`; needs --max-gain or a budget on every spring).
    #[arg(long)]
    pub(crate) minimize_gamma: bool,
    /// Bound on every stiffness and damping (N/m, N·s/m or per radian).
    #[arg(long)]
    pub(crate) max_gain: Option<f64>,
    /// How --control-rate enters the design with `--law explicit`.
    #[arg(long, value_enum, default_value_t = Sampling::Caps)]
    pub(crate) sampling: Sampling,
    /// LMI solver.
    #[arg(long, value_enum, default_value_t = BackendArg::Structured)]
    pub(crate) solver: BackendArg,
    /// Also run the eight curve with each design (`trocar-experiment`, the controller at
    /// --control-rate with one sample of delay and --law, or continuous) and report tip RMS
    /// (t >= 0.5 s) and the largest RCM distance.
    #[arg(long)]
    pub(crate) track: bool,
    /// Simulated time of each tracking run, s.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub(crate) track_duration: f64,
    /// Write the linearised design poses (M_e, J_c, J_d per pose) as JSON, for an
    /// independent formulation (`scripts/lmi_cvxpy.py`).
    #[arg(long, value_name = "FILE")]
    pub(crate) export_poses: Option<PathBuf>,
    /// Where to write the certified gain set (TOML, the format trocard and experiment load);
    /// a directory for a sweep.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

/// `trocarctl gains check FILE`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Gain set to certify.
    file: PathBuf,
    #[command(flatten)]
    common: Common,
}

/// Makes OpenBLAS single-threaded before the first solve: under load its threads slow the
/// small dense factorisations of the SDP by orders of magnitude.
fn single_threaded_blas() {
    unsafe extern "C" {
        fn openblas_set_num_threads(n: std::ffi::c_int);
    }
    // SAFETY: plain setter of the linked OpenBLAS, called before any solve.
    unsafe { openblas_set_num_threads(1) };
}

pub(crate) struct Problem {
    pub mech: Arc<Mechanism>,
    pub task: TaskSpec,
    pub poses: Vec<DesignPose>,
}

fn load_problem(c: &Common) -> Result<Problem> {
    let model = trocar_dynamics::Model::from_urdf_file(&c.urdf)
        .with_context(|| format!("loading --urdf {}", c.urdf.display()))?;
    let model = Arc::new(model);
    let mech = if Path::new(&c.mechanism).is_file() {
        Mechanism::from_file(&c.mechanism, model)
    } else {
        Mechanism::preset(&c.mechanism, model)
    }
    .with_context(|| format!("--mechanism {}", c.mechanism))?;
    let mech = Arc::new(mech);
    let task = TaskSpec::from_file(&c.task)?;
    eprintln!(
        "solving {} design poses of task '{}' for mechanism '{}' ...",
        task.targets().len(),
        task.name,
        mech.name()
    );
    let poses = design_poses(&mech, &task)?;
    Ok(Problem { mech, task, poses })
}

fn linearized(p: &Problem) -> Vec<LinearizedPose> {
    p.poses.iter().map(|d| d.linearized.clone()).collect()
}

fn check_sampling(c: &Common) -> Result<()> {
    if let Some(r) = c.control_rate
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--control-rate {r}: must be a positive number of Hz");
    }
    let f = c.velocity_filter;
    if !(f.is_finite() && f >= 0.0) {
        bail!("--velocity-filter {f}: must be a cut-off >= 0 Hz (0: no filter)");
    }
    Ok(())
}

/// What the discrete certificate checks at `rate_hz`: the defaults with the law and the
/// velocity filter of `c`.
fn loop_certify_spec(c: &Common, rate_hz: f64, w1: f64) -> LoopCertifySpec {
    LoopCertifySpec {
        velocity_filter_hz: c.velocity_filter,
        ..LoopCertifySpec::new(rate_hz, c.law, w1)
    }
}

/// Parses `--w1` (one value or a comma-separated list).
pub(crate) fn parse_w1(text: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for part in text.split(',') {
        let v: f64 = part
            .trim()
            .parse()
            .with_context(|| format!("--w1 '{text}': '{part}' is not a number"))?;
        if !(v.is_finite() && v > 0.0) {
            bail!("--w1 '{text}': {v} must be finite and > 0");
        }
        out.push(v);
    }
    Ok(out)
}

/// Loop poses of the design poses (robot joints first, the rest virtual).
pub(crate) fn loop_poses<'a>(mech: &Mechanism, poses: &'a [LinearizedPose]) -> Vec<LoopPose<'a>> {
    poses
        .iter()
        .map(|p| LoopPose {
            pose: p,
            n_robot: mech.n_joints(),
            joint_damping: &[],
        })
        .collect()
}

/// Per-spring caps from `--k-budget`, `--c-budget` (translational springs) and
/// `--spring-bound NAME=K,C`; empty if none given.
fn budget_caps(args: &Args, mech: &Mechanism) -> Result<Vec<SpringCap>> {
    let n = mech.n_springs();
    let mut caps = vec![SpringCap::default(); n];
    let mut any = false;
    let budgeted = matches!(
        args.objective,
        ObjectiveArg::Stiffest | ObjectiveArg::BestGamma
    ) || args.minimize_gamma;
    for v in [args.k_budget, args.c_budget] {
        if !(v.is_finite() && v > 0.0) {
            bail!("--k-budget/--c-budget {v}: must be finite and > 0");
        }
    }
    for (i, cap) in caps.iter_mut().enumerate() {
        if budgeted && mech.coordinate_unit(i) == CoordinateUnit::Length {
            any = true;
            cap.k_max = Some(args.k_budget);
            cap.c_max = Some(args.c_budget);
        }
    }
    for b in &args.spring_bound {
        let (name, vals) = b
            .split_once('=')
            .with_context(|| format!("--spring-bound '{b}': expected NAME=K_MAX,C_MAX"))?;
        let i = (0..n)
            .find(|&i| mech.spring_name(i) == name.trim())
            .with_context(|| {
                format!(
                    "--spring-bound '{b}': no spring '{name}' in mechanism '{}' (springs: {})",
                    mech.name(),
                    (0..n)
                        .map(|i| mech.spring_name(i))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?;
        let (k, c) = vals
            .split_once(',')
            .with_context(|| format!("--spring-bound '{b}': expected NAME=K_MAX,C_MAX"))?;
        let parse = |v: &str| -> Result<f64> {
            let x: f64 = v
                .trim()
                .parse()
                .with_context(|| format!("--spring-bound '{b}': '{v}' is not a number"))?;
            if !(x.is_finite() && x > 0.0) {
                bail!("--spring-bound '{b}': {x} must be finite and > 0");
            }
            Ok(x)
        };
        caps[i] = SpringCap {
            k_max: Some(parse(k)?),
            c_max: Some(parse(c)?),
        };
        any = true;
    }
    Ok(if any { caps } else { Vec::new() })
}

/// One design: the LMI point, its continuous certificate, and (with a rate) the discrete
/// certificate of the implemented loop.
pub(crate) struct Design {
    pub w1: f64,
    pub result: SynthesisResult,
    pub loop_cert: Option<LoopCertificate>,
    pub lowest_rate: Option<f64>,
    pub wall_s: f64,
}

/// The specification for `w1` from the command line.
fn build_spec(args: &Args, p: &Problem, w1: f64) -> Result<SynthesisSpec> {
    let c = &args.common;
    let minimize = args.minimize_gamma || args.objective == ObjectiveArg::BestGamma;
    let caps = budget_caps(args, &p.mech)?;
    let objective = match args.objective {
        _ if minimize => Objective::LeastGain,
        ObjectiveArg::LeastGain | ObjectiveArg::BestGamma => Objective::LeastGain,
        ObjectiveArg::Stiffest => Objective::Stiffest,
        ObjectiveArg::Closest => {
            let t = args
                .target
                .as_deref()
                .context("--objective closest needs --target NAME|FILE (e.g. paper_pe_w20)")?;
            let g = if Path::new(t).is_file() {
                GainSet::from_file(&p.mech, t)
            } else {
                GainSet::preset(&p.mech, t)
            }
            .with_context(|| format!("--target {t}"))?;
            Objective::ClosestTo {
                k: g.k().to_vec(),
                c: g.c().to_vec(),
            }
        }
    };
    if minimize
        && args.max_gain.is_none()
        && !(caps.len() == p.mech.n_springs()
            && caps.iter().all(|s| s.k_max.is_some() && s.c_max.is_some()))
    {
        bail!(
            "minimising gamma needs a bound on every gain: --max-gain K, or --k-budget/--c-budget plus --spring-bound for the rotational springs (without a bound, minimising gamma drives the gains to infinity)"
        );
    }
    let explicit = c.law == LawKind::Explicit;
    Ok(SynthesisSpec {
        w1: Weight::Scalar(w1),
        w2: Weight::Scalar(c.w2),
        gamma: if minimize {
            GammaMode::Minimize
        } else {
            GammaMode::Fixed(c.gamma)
        },
        objective,
        gain_bound: args.max_gain.map(|g| GainBound { k_max: g, c_max: g }),
        spring_caps: caps,
        // With the implicit law the continuous design is certified on the implemented loop
        // as it is; the rate enters the LMI design (caps, pole region) only for the
        // explicit law.
        control_rate_hz: if explicit { c.control_rate } else { None },
        sampling: match args.sampling {
            Sampling::Caps => SamplingDesign::GainCaps { retries: 8 },
            Sampling::PoleRegion => SamplingDesign::PoleRegion {
                alpha: None,
                retries: 3,
            },
            Sampling::Certify => SamplingDesign::Certify,
        },
        max_cond_jc: p.task.max_condition,
        solver: trocar_synthesis::SolverSettings {
            backend: match args.solver {
                BackendArg::Structured => SolverBackend::Structured,
                BackendArg::Clarabel => SolverBackend::Clarabel,
            },
            ..Default::default()
        },
        ..SynthesisSpec::default()
    })
}

/// Designs and certifies for one `w1`.
pub(crate) fn design(
    args: &Args,
    p: &Problem,
    poses: &[LinearizedPose],
    w1: f64,
) -> Result<Design> {
    let c = &args.common;
    let spec = build_spec(args, p, w1)?;
    let started = Instant::now();
    let result = synthesize(poses, &spec)
        .with_context(|| format!("synthesis at W1 = {w1} failed; no gains written"))?;
    let (loop_cert, lowest_rate) = match c.control_rate {
        Some(rate) => {
            let lps = loop_poses(&p.mech, poses);
            let cert = certify_loop(&lps, &result.k, &result.c, &loop_certify_spec(c, rate, w1))?;
            let lowest = lowest_loop_rate(&lps, &result.k, &result.c, c.law, c.velocity_filter)?;
            (Some(cert), lowest)
        }
        None => (
            None,
            lowest_stable_rate(poses, &result.k, &result.c, &RateSearch::default())?,
        ),
    };
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(cert) = &loop_cert
        && !cert.is_ok()
    {
        bail!(
            "the design at W1 = {w1} is not certified on the implemented loop; no gains written: {}",
            cert.summary()
        );
    }
    Ok(Design {
        w1,
        result,
        loop_cert,
        lowest_rate,
        wall_s,
    })
}

/// The gain file text of a design.
pub(crate) fn gain_file_text(args: &Args, p: &Problem, d: &Design, name: &str) -> Result<String> {
    let c = &args.common;
    let r = &d.result;
    let gains = GainSet::from_values(&p.mech, &r.k, &r.c, name)
        .context("synthesized gains rejected by the mechanism")?;
    let rate_note = match (c.control_rate, &d.loop_cert) {
        (Some(rate), Some(cert)) => format!(
            "certified at {rate} Hz ({} law, one sample of delay): worst radius {:.6}",
            c.law.name(),
            cert.worst_radius
        ),
        _ => "continuous time".to_string(),
    };
    let description = format!(
        "trocarctl synthesize: task {}, W1 = {} I, W2 = {} I, gamma = {:.4}, objective {}, {}",
        p.task.name,
        d.w1,
        c.w2,
        r.gamma,
        objective_name(args),
        rate_note
    );
    let mut text = format!(
        "# Produced by: {}\n# Objective: {}\n# Solver: {}; {} in {} iterations{}\n# Sampling design: {}\n",
        command_line(),
        objective_name(args),
        solver_description(&build_spec(args, p, d.w1)?.solver),
        r.solver.status,
        r.solver.iterations,
        r.solver
            .fallback
            .as_deref()
            .map_or(String::new(), |f| format!(" (clarabel after: {f})")),
        design_summary(r, c.control_rate, c.law)
    );
    if let Some(cert) = &d.loop_cert {
        text.push_str(&format!("# Implemented loop: {}\n", cert.summary()));
    }
    text.push_str(&gains.to_toml_string(&p.mech, &description));
    text.push_str(&format!(
        "\n# certificate: worst H-infinity norm {:.4} (gamma {:.4}){}, lowest stable control rate {} ({})\n",
        worst_norm(&r.certificate),
        r.gamma,
        r.certificate
            .worst_sampled_radius()
            .map_or(String::new(), |x| format!(", worst sampled spectral radius {x:.6}")),
        fmt_rate(d.lowest_rate),
        rate_model(c)
    ));
    Ok(text)
}

fn rate_model(c: &Common) -> String {
    match c.control_rate {
        Some(_) if c.velocity_filter > 0.0 => format!(
            "{} law, one sample of delay, {} Hz velocity filter",
            c.law.name(),
            c.velocity_filter
        ),
        Some(_) => format!("{} law, one sample of delay", c.law.name()),
        None => "explicit law, one sample of delay".into(),
    }
}

pub(crate) fn objective_name(args: &Args) -> String {
    match (args.objective, args.minimize_gamma) {
        (_, true) | (ObjectiveArg::BestGamma, _) => {
            "best gamma (least gamma under the bounds)".into()
        }
        (ObjectiveArg::LeastGain, _) => "least gain".into(),
        (ObjectiveArg::Closest, _) => {
            format!("closest to {}", args.target.as_deref().unwrap_or("(none)"))
        }
        (ObjectiveArg::Stiffest, _) => format!(
            "stiffest under the budget ({} N/m, {} N·s/m per translational spring{})",
            args.k_budget,
            args.c_budget,
            if args.spring_bound.is_empty() {
                String::new()
            } else {
                format!("; {}", args.spring_bound.join(", "))
            }
        ),
    }
}

/// Writes the linearised poses as JSON for an independent formulation.
fn export_poses(
    path: &Path,
    poses: &[LinearizedPose],
    w1: f64,
    spec: &SynthesisSpec,
) -> Result<()> {
    let rows = |m: &nalgebra::DMatrix<f64>| -> Vec<Vec<f64>> {
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
            .collect()
    };
    let gamma = match spec.gamma {
        GammaMode::Fixed(g) => g,
        GammaMode::Minimize => f64::NAN,
    };
    let v = serde_json::json!({
        "w1": w1,
        "gamma": gamma,
        "eps": spec.eps,
        "min_decay": spec.min_decay,
        "poses": poses.iter().map(|p| serde_json::json!({
            "name": p.name,
            "m_e": rows(&p.m_e),
            "j_c": rows(&p.j_c),
            "j_d": rows(&p.j_d),
        })).collect::<Vec<_>>(),
    });
    std::fs::write(path, serde_json::to_string(&v)?)
        .with_context(|| format!("writing --export-poses {}", path.display()))
}

/// Runs `trocarctl synthesize`.
pub fn run(args: Args) -> Result<()> {
    single_threaded_blas();
    let c = &args.common;
    check_sampling(c)?;
    let w1s = parse_w1(&c.w1)?;
    let p = load_problem(c)?;
    let poses = linearized(&p);
    if let Some(path) = &args.export_poses {
        export_poses(path, &poses, w1s[0], &build_spec(&args, &p, w1s[0])?)?;
        eprintln!("wrote {}", path.display());
    }
    if w1s.len() > 1 {
        return crate::synthesize_sweep::run(&args, &p, &poses, &w1s);
    }
    eprintln!("solving the LMI ...");
    let d = design(&args, &p, &poses, w1s[0])?;
    let text = gain_file_text(&args, &p, &d, &args.out.display().to_string())?;
    std::fs::write(&args.out, text)
        .with_context(|| format!("writing --out {}", args.out.display()))?;
    let tracking = if args.track {
        Some(track(&args, &p, &d)?)
    } else {
        None
    };
    let result = &d.result;
    if c.json {
        let v = serde_json::json!({
            "mechanism": p.mech.name(),
            "task": p.task.name,
            "w1": d.w1,
            "objective": objective_name(&args),
            "springs": (0..p.mech.n_springs()).map(|i| p.mech.spring_name(i)).collect::<Vec<_>>(),
            "k": result.k,
            "c": result.c,
            "gamma": result.gamma,
            "alpha": result.alpha,
            "caps": result.caps,
            "reductions": result.reductions,
            "note": result.note,
            "solves": result.solves,
            "solver": result.solver,
            "solver_settings": solver_description(&build_spec(&args, &p, d.w1)?.solver),
            "certificate": result.certificate,
            "loop_certificate": d.loop_cert,
            "lowest_stable_rate_hz": d.lowest_rate,
            "tracking": tracking,
            "wall_time_s": d.wall_s,
            "out": args.out,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "mechanism {}  task {}  W1 = {} I  W2 = {} I  gamma = {:.4}  objective: {}",
            p.mech.name(),
            p.task.name,
            d.w1,
            c.w2,
            result.gamma,
            objective_name(&args)
        )?;
        writeln!(
            out,
            "solver: {} ({}) in {} iterations, {:.3} s solver time, {} solve(s), {:.3} s wall (synthesis + certificates){}",
            result.solver.status,
            result.solver.backend,
            result.solver.iterations,
            result.solver.solve_time_s,
            result.solves,
            d.wall_s,
            result.alpha.map_or(String::new(), |a| format!(
                ", pole region alpha = {a:.0} 1/s"
            ))
        )?;
        if let Some(f) = &result.solver.fallback {
            writeln!(out, "  (handed to clarabel: {f})")?;
        }
        writeln!(
            out,
            "sampling design: {}",
            design_summary(result, c.control_rate, c.law)
        )?;
        print_gains_capped(
            &mut out,
            &p.mech,
            &result.k,
            &result.c,
            result.caps.as_deref(),
        )?;
        print_certificate(&mut out, &result.certificate)?;
        if let Some(cert) = &d.loop_cert {
            print_loop_certificate(&mut out, cert, &result.certificate)?;
        }
        writeln!(
            out,
            "lowest stable control rate: {} ({})",
            fmt_rate(d.lowest_rate),
            rate_model(c)
        )?;
        if let Some(t) = &tracking {
            writeln!(out, "tracking on the eight: {}", t.describe())?;
        }
        writeln!(out, "wrote {}", args.out.display())?;
    }
    Ok(())
}

/// Tracking figures of one run on the eight.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Tracking {
    pub control: String,
    pub duration_s: f64,
    pub stable: bool,
    pub tip_rms_settled_mm: f64,
    pub tip_max_settled_mm: f64,
    pub rcm_max_mm: f64,
}

impl Tracking {
    pub fn describe(&self) -> String {
        if self.stable {
            format!(
                "tip RMS {:.3} mm (t >= 0.5 s), tip max {:.3} mm, RCM distance max {:.3} mm ({}, {} s, RK4 plant)",
                self.tip_rms_settled_mm,
                self.tip_max_settled_mm,
                self.rcm_max_mm,
                self.control,
                self.duration_s
            )
        } else {
            format!("diverged ({}, {} s)", self.control, self.duration_s)
        }
    }
}

/// Runs the eight with a design's gains (`trocar-experiment`).
pub(crate) fn track(args: &Args, p: &Problem, d: &Design) -> Result<Tracking> {
    use trocar_experiment::{ControlMode, ExperimentConfig, run as sim};
    let c = &args.common;
    let gains = GainSet::from_values(&p.mech, &d.result.k, &d.result.c, "synthesized")
        .context("synthesized gains rejected by the mechanism")?;
    let control = match c.control_rate {
        Some(rate_hz) => ControlMode::Sampled {
            rate_hz,
            delay: true,
        },
        None => ControlMode::Continuous,
    };
    let cfg = ExperimentConfig {
        duration: args.track_duration,
        control,
        law: trocar_mechanism::Law {
            kind: c.law,
            velocity_filter_hz: c.velocity_filter,
            ..trocar_mechanism::Law::default()
        },
        record: false,
        ..ExperimentConfig::default()
    };
    let r = sim::run(&p.mech, &gains, &cfg, &sim::default_seed(), &mut |_| {})
        .context("tracking run on the eight")?;
    let s = &r.summary;
    Ok(Tracking {
        control: match c.control_rate {
            Some(rate) => format!(
                "{} law at {rate} Hz, zero-order hold, one sample of delay",
                c.law.name()
            ),
            None => "continuous controller".into(),
        },
        duration_s: args.track_duration,
        stable: s.stable,
        tip_rms_settled_mm: s.tip_error.rms_settled * 1e3,
        tip_max_settled_mm: s.tip_error.max_settled * 1e3,
        rcm_max_mm: s.rcm_distance.max * 1e3,
    })
}

/// Runs `trocarctl gains check`. Exits non-zero (an error) when a check fails.
pub fn check(args: CheckArgs) -> Result<()> {
    single_threaded_blas();
    let c = &args.common;
    check_sampling(c)?;
    let w1s = parse_w1(&c.w1)?;
    let [w1] = w1s[..] else {
        bail!("gains check takes one --w1, got '{}'", c.w1);
    };
    let p = load_problem(c)?;
    let gains = GainSet::from_file(&p.mech, &args.file)
        .with_context(|| format!("gain set {}", args.file.display()))?;
    let poses = linearized(&p);
    // The explicit law's sampled check (spring coordinates) runs inside the continuous
    // certificate; the implicit law is certified by the implemented-loop model alone.
    let cert = certify(
        &poses,
        gains.k(),
        gains.c(),
        &Weight::Scalar(w1),
        &Weight::Scalar(c.w2),
        c.gamma,
        if c.law == LawKind::Explicit {
            c.control_rate
        } else {
            None
        },
    )?;
    let lps = loop_poses(&p.mech, &poses);
    let loop_cert = match c.control_rate {
        Some(rate) => Some(certify_loop(
            &lps,
            gains.k(),
            gains.c(),
            &loop_certify_spec(c, rate, w1),
        )?),
        None => None,
    };
    let lowest = match c.control_rate {
        Some(_) => lowest_loop_rate(&lps, gains.k(), gains.c(), c.law, c.velocity_filter)?,
        None => lowest_stable_rate(&poses, gains.k(), gains.c(), &RateSearch::default())?,
    };
    let ok = cert.is_ok() && loop_cert.as_ref().is_none_or(|l| l.is_ok());
    if c.json {
        let v = serde_json::json!({
            "file": args.file,
            "mechanism": p.mech.name(),
            "task": p.task.name,
            "certified": ok,
            "certificate": cert,
            "loop_certificate": loop_cert,
            "lowest_stable_rate_hz": lowest,
            "lowest_stable_rate_model": rate_model(c),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "gain set {} on mechanism {}",
            args.file.display(),
            p.mech.name()
        )?;
        print_gains(&mut out, &p.mech, gains.k(), gains.c())?;
        print_certificate(&mut out, &cert)?;
        if let Some(l) = &loop_cert {
            print_loop_certificate(&mut out, l, &cert)?;
        }
        writeln!(
            out,
            "lowest stable control rate: {} ({})",
            fmt_rate(lowest),
            rate_model(c)
        )?;
    }
    if !ok {
        let mut why = describe_failures(&p.mech, &cert);
        if let Some(l) = loop_cert.as_ref().filter(|l| !l.is_ok()) {
            if !why.is_empty() {
                why.push_str("; ");
            }
            why.push_str(&l.failures.join("; "));
        }
        bail!("{} failed certification: {why}", args.file.display());
    }
    Ok(())
}

/// The discrete certificate as tables: per pose, the inertia grid, the margin map.
fn print_loop_certificate(
    out: &mut impl Write,
    l: &LoopCertificate,
    cont: &Certificate,
) -> Result<()> {
    writeln!(out, "implemented loop: {}", l.description)?;
    writeln!(
        out,
        "{:<10} {:>10} {:>10} {:>12} {:>12} {:>10} {:>12}",
        "pose", "rho(T)", "rho(2T)", "rho(inertia)", "L2 discrete", "peak Hz", "H-inf cont."
    )?;
    for (i, r) in l.poses.iter().enumerate() {
        writeln!(
            out,
            "{:<10} {:>10.6} {:>10.6} {:>12.6} {:>12.4e} {:>10.2} {:>12.4e}",
            r.name,
            r.radius,
            r.radius_2t,
            r.radius_inertia,
            r.l2_gain,
            r.peak_hz,
            cont.poses.get(i).map_or(f64::NAN, |p| p.hinf_norm)
        )?;
    }
    writeln!(
        out,
        "worst: radius {:.6} at {}, at 2T {:.6}; discrete L2 gain {:.4} (continuous {:.4}, gamma {})",
        l.worst_radius,
        l.worst_pose,
        l.worst_radius_2t,
        l.worst_l2_gain,
        worst_norm(cont),
        cont.spec.gamma
    )?;
    let grid: Vec<String> = l
        .spec
        .inertia_scales
        .iter()
        .zip(&l.inertia_radius)
        .map(|(s, r)| format!("x{s}: {r:.6}"))
        .collect();
    writeln!(
        out,
        "inertia model grid (worst radius): {}",
        grid.join(", ")
    )?;
    write!(
        out,
        "margin map (worst radius; rows: inertia model scale, columns: plant delay)\n{:>8}",
        "scale"
    )?;
    for d in &l.spec.map_extra_delays {
        let n = 1 + d;
        write!(
            out,
            " {:>10}",
            format!("{n} sample{}", if n == 1 { "" } else { "s" })
        )?;
    }
    writeln!(out)?;
    for (s, row) in l.spec.map_scales.iter().zip(&l.margin_map) {
        write!(out, "{s:>8}")?;
        for r in row {
            write!(
                out,
                " {:>10}",
                format!("{r:.4}{}", if *r >= 1.0 { "!" } else { "" })
            )?;
        }
        writeln!(out)?;
    }
    if l.is_ok() {
        writeln!(out, "implemented loop: certified (T, 2T, inertia grid)")?;
    } else {
        for f in &l.failures {
            writeln!(out, "FAILED: {f}")?;
        }
    }
    Ok(())
}

/// The command line as typed (program name shortened to `trocarctl`), for file headers.
pub(crate) fn command_line() -> String {
    let mut parts = vec!["trocarctl".to_string()];
    for a in std::env::args().skip(1) {
        if a.is_empty() || a.contains(|ch: char| ch.is_whitespace() || "'\"$\\".contains(ch)) {
            parts.push(format!("'{}'", a.replace('\'', "'\\''")));
        } else {
            parts.push(a);
        }
    }
    parts.join(" ")
}

/// One line on how the gains were obtained.
pub(crate) fn design_summary(r: &SynthesisResult, rate: Option<f64>, law: LawKind) -> String {
    let Some(rate) = rate else {
        return "none (continuous time)".into();
    };
    if law == LawKind::Implicit {
        return format!(
            "continuous LMI design ({} solve(s)), certified on the implemented loop at {rate} Hz (implicit law, one sample of delay)",
            r.solves
        );
    }
    let how = if r.reductions > 0 {
        format!(
            "least-gain LMI point, then {} certified reductions of the gains driving the sampled modes ({})",
            r.reductions,
            r.note.as_deref().unwrap_or("")
        )
    } else if r.caps.is_some() {
        "least-gain LMI under per-spring gain caps".into()
    } else if let Some(a) = r.alpha {
        format!("pole-region LMI, alpha = {a:.0} 1/s")
    } else {
        "least-gain LMI point, stable at the rate without caps".into()
    };
    format!(
        "{how}; {} LMI solve(s); certified at {rate} Hz with one sample of delay",
        r.solves
    )
}

/// Largest certified H-infinity norm over the poses.
pub(crate) fn worst_norm(cert: &Certificate) -> f64 {
    cert.poses.iter().map(|p| p.hinf_norm).fold(0.0, f64::max)
}

pub(crate) fn fmt_rate(r: Option<f64>) -> String {
    match r {
        Some(hz) => format!("{hz:.0} Hz"),
        None => "none up to 1 MHz".into(),
    }
}

fn print_gains(out: &mut impl Write, mech: &Mechanism, k: &[f64], c: &[f64]) -> Result<()> {
    print_gains_capped(out, mech, k, c, None)
}

/// The layout of the paper's Tables 1-2 (one row per spring-damper `z_c`: k, c), plus the
/// per-spring caps of a sampling design if any.
fn print_gains_capped(
    out: &mut impl Write,
    mech: &Mechanism,
    k: &[f64],
    c: &[f64],
    caps: Option<&[SpringCap]>,
) -> Result<()> {
    let cap_cols = if caps.is_some() {
        format!(" {:>12} {:>12}", "k cap", "c cap")
    } else {
        String::new()
    };
    writeln!(
        out,
        "{:>3}  {:<14} {:>12} {:>12}{cap_cols}  units",
        "z_c", "spring", "k", "c"
    )?;
    let fmt_cap = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    for i in 0..k.len() {
        let (_, ku, cu) = mech.coordinate_unit(i).units();
        let cap = caps
            .map(|cs| {
                let cp = cs.get(i).copied().unwrap_or_default();
                format!(" {:>12} {:>12}", fmt_cap(cp.k_max), fmt_cap(cp.c_max))
            })
            .unwrap_or_default();
        writeln!(
            out,
            "{:>3}  {:<14} {:>12.4} {:>12.4}{cap}  {ku}, {cu}",
            i + 1,
            mech.spring_name(i),
            k[i],
            c[i]
        )?;
    }
    Ok(())
}

fn print_certificate(out: &mut impl Write, cert: &Certificate) -> Result<()> {
    writeln!(
        out,
        "{:<10} {:>10} {:>12} {:>12} {:>12} {:>10}",
        "pose", "cond(J_c)", "abscissa", "H-inf", "gamma-H", "rho(T)"
    )?;
    for p in &cert.poses {
        writeln!(
            out,
            "{:<10} {:>10.1} {:>12.4e} {:>12.4e} {:>12.4e} {:>10}",
            p.name,
            p.cond_j_c,
            p.spectral_abscissa,
            p.hinf_norm,
            p.gamma_margin,
            p.sampled_radius.map_or("-".into(), |r| format!("{r:.4}"))
        )?;
    }
    writeln!(
        out,
        "worst H-infinity norm {:.4} (gamma {}){}",
        worst_norm(cert),
        cert.spec.gamma,
        cert.worst_sampled_radius()
            .map_or(String::new(), |r| format!(
                ", worst sampled spectral radius {r:.6}"
            ))
    )?;
    if cert.is_ok() {
        writeln!(out, "certificate: all checks passed")?;
    } else {
        for f in &cert.failures {
            writeln!(out, "FAILED: {f:?}")?;
        }
    }
    Ok(())
}

fn describe_failures(mech: &Mechanism, cert: &Certificate) -> String {
    let name = |i: usize| mech.spring_name(i).to_string();
    cert.failures
        .iter()
        .map(|f| match f {
            CheckFailure::NonPositiveStiffness { spring, value } => {
                format!("stiffness of '{}' is {value} (must be > 0)", name(*spring))
            }
            CheckFailure::NonPositiveDamping { spring, value } => {
                format!("damping of '{}' is {value} (must be > 0)", name(*spring))
            }
            CheckFailure::NormAboveGamma { pose, norm, gamma } => {
                format!(
                    "H-infinity norm {norm:.4} at {pose} exceeds gamma = {gamma} by {:.4}",
                    norm - gamma
                )
            }
            CheckFailure::SampledUnstable {
                pose,
                rate_hz,
                radius,
            } => format!("unstable at {rate_hz} Hz at {pose}: spectral radius {radius:.4} >= 1"),
            other => format!("{other:?}"),
        })
        .collect::<Vec<_>>()
        .join("; ")
}
