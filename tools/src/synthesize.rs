//! `trocarctl synthesize` and `trocarctl gains check`: LMI gain synthesis on a mechanism's
//! own linearisation at a task's design poses, and independent certification of any gain
//! set (the paper's included), optionally at the control rate the daemon runs.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use trocar_mechanism::{GainSet, Mechanism};
use trocar_synthesis::{
    Certificate, CheckFailure, DesignPose, GainBound, GammaMode, LinearizedPose, RateSearch,
    SamplingDesign, SpringCap, SynthesisResult, SynthesisSpec, TaskSpec, Weight, certify,
    design_poses, lowest_stable_rate, synthesize,
};

/// How `--control-rate` enters the synthesis.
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

/// Options shared by `synthesize` and `gains check`.
#[derive(Debug, clap::Args)]
pub struct Common {
    /// Mechanism: a preset name (e.g. prismatic_extension) or a TOML file.
    #[arg(long)]
    mechanism: String,
    /// Task file with the design poses (e.g. config/tasks/paper_grid.toml).
    #[arg(long)]
    task: PathBuf,
    /// Robot model.
    #[arg(long, default_value = "models/panda_instrument.urdf")]
    urdf: PathBuf,
    /// Weight W1 on the exogenous positions (scalar times identity), 1/m.
    #[arg(long, default_value_t = 20.0)]
    w1: f64,
    /// Weight W2 on the exogenous velocities (scalar times identity), s/m.
    #[arg(long, default_value_t = 0.0)]
    w2: f64,
    /// Required L2 gain from F_d to the weighted output.
    #[arg(long, default_value_t = 1.0)]
    gamma: f64,
    /// Control rate (Hz) to design / certify for: zero-order hold and one sample of delay.
    #[arg(long)]
    control_rate: Option<f64>,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

/// `trocarctl synthesize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    common: Common,
    /// Minimise gamma instead of a feasibility solve at --gamma (needs --max-gain).
    #[arg(long)]
    minimize_gamma: bool,
    /// Bound on every stiffness and damping (N/m, N·s/m or per radian).
    #[arg(long)]
    max_gain: Option<f64>,
    /// How --control-rate enters the design.
    #[arg(long, value_enum, default_value_t = Sampling::Caps)]
    sampling: Sampling,
    /// Where to write the certified gain set (TOML, the format trocard and experiment load).
    #[arg(long)]
    out: PathBuf,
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

struct Problem {
    mech: Arc<Mechanism>,
    task: TaskSpec,
    poses: Vec<DesignPose>,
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

fn check_rate(rate: Option<f64>) -> Result<()> {
    if let Some(r) = rate
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--control-rate {r}: must be a positive number of Hz");
    }
    Ok(())
}

/// Runs `trocarctl synthesize`.
pub fn run(args: Args) -> Result<()> {
    single_threaded_blas();
    let c = &args.common;
    check_rate(c.control_rate)?;
    if args.minimize_gamma && args.max_gain.is_none() {
        bail!(
            "--minimize-gamma needs --max-gain K: without a bound, minimising gamma drives the gains to infinity"
        );
    }
    let p = load_problem(c)?;
    let spec = SynthesisSpec {
        w1: Weight::Scalar(c.w1),
        w2: Weight::Scalar(c.w2),
        gamma: if args.minimize_gamma {
            GammaMode::Minimize
        } else {
            GammaMode::Fixed(c.gamma)
        },
        gain_bound: args.max_gain.map(|g| GainBound { k_max: g, c_max: g }),
        control_rate_hz: c.control_rate,
        sampling: match args.sampling {
            Sampling::Caps => SamplingDesign::GainCaps { retries: 8 },
            Sampling::PoleRegion => SamplingDesign::PoleRegion {
                alpha: None,
                retries: 3,
            },
            Sampling::Certify => SamplingDesign::Certify,
        },
        max_cond_jc: p.task.max_condition,
        ..SynthesisSpec::default()
    };
    eprintln!("solving the LMI (clarabel) ...");
    let started = Instant::now();
    let poses = linearized(&p);
    let result = synthesize(&poses, &spec).context("synthesis failed; no gains written")?;
    let wall = started.elapsed().as_secs_f64();
    let gains = GainSet::from_values(
        &p.mech,
        &result.k,
        &result.c,
        &args.out.display().to_string(),
    )
    .context("synthesized gains rejected by the mechanism")?;
    let rate_note = c.control_rate.map_or("continuous time".to_string(), |r| {
        format!("certified at {r} Hz")
    });
    let description = format!(
        "trocarctl synthesize: task {}, W1 = {} I, W2 = {} I, gamma = {:.4}, {}",
        p.task.name, c.w1, c.w2, result.gamma, rate_note
    );
    let lowest = lowest_stable_rate(&poses, &result.k, &result.c, &RateSearch::default())?;
    let mut text = format!(
        "# Produced by: {}\n# Sampling design: {}\n",
        command_line(),
        design_summary(&result, c.control_rate)
    );
    text.push_str(&gains.to_toml_string(&p.mech, &description));
    text.push_str(&format!(
        "\n# certificate: worst H-infinity norm {:.4} (gamma {:.4}), worst sampled spectral radius {}, lowest stable control rate {} (one sample of delay)\n",
        worst_norm(&result.certificate),
        result.gamma,
        result
            .certificate
            .worst_sampled_radius()
            .map_or("-".into(), |r| format!("{r:.6}")),
        fmt_rate(lowest)
    ));
    std::fs::write(&args.out, text)
        .with_context(|| format!("writing --out {}", args.out.display()))?;

    if c.json {
        let v = serde_json::json!({
            "mechanism": p.mech.name(),
            "task": p.task.name,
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
            "certificate": result.certificate,
            "lowest_stable_rate_hz": lowest,
            "wall_time_s": wall,
            "out": args.out,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "mechanism {}  task {}  W1 = {} I  W2 = {} I  gamma = {:.4}",
            p.mech.name(),
            p.task.name,
            c.w1,
            c.w2,
            result.gamma
        )?;
        writeln!(
            out,
            "solver: {} in {} iterations, {:.3} s solver time, {} solve(s), {:.3} s wall{}",
            result.solver.status,
            result.solver.iterations,
            result.solver.solve_time_s,
            result.solves,
            wall,
            result.alpha.map_or(String::new(), |a| format!(
                ", pole region alpha = {a:.0} 1/s"
            ))
        )?;
        writeln!(
            out,
            "sampling design: {}",
            design_summary(&result, c.control_rate)
        )?;
        print_gains_capped(
            &mut out,
            &p.mech,
            &result.k,
            &result.c,
            result.caps.as_deref(),
        )?;
        print_certificate(&mut out, &result.certificate)?;
        writeln!(out, "lowest stable control rate: {}", fmt_rate(lowest))?;
        writeln!(out, "wrote {}", args.out.display())?;
    }
    Ok(())
}

/// Runs `trocarctl gains check`. Exits non-zero (an error) when a check fails.
pub fn check(args: CheckArgs) -> Result<()> {
    single_threaded_blas();
    let c = &args.common;
    check_rate(c.control_rate)?;
    let p = load_problem(c)?;
    let gains = GainSet::from_file(&p.mech, &args.file)
        .with_context(|| format!("gain set {}", args.file.display()))?;
    let poses = linearized(&p);
    let cert = certify(
        &poses,
        gains.k(),
        gains.c(),
        &Weight::Scalar(c.w1),
        &Weight::Scalar(c.w2),
        c.gamma,
        c.control_rate,
    )?;
    let lowest = lowest_stable_rate(&poses, gains.k(), gains.c(), &RateSearch::default())?;
    if c.json {
        let v = serde_json::json!({
            "file": args.file,
            "mechanism": p.mech.name(),
            "task": p.task.name,
            "certified": cert.is_ok(),
            "certificate": cert,
            "lowest_stable_rate_hz": lowest,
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
        writeln!(out, "lowest stable control rate: {}", fmt_rate(lowest))?;
    }
    if !cert.is_ok() {
        bail!(
            "{} failed certification: {}",
            args.file.display(),
            describe_failures(&p.mech, &cert)
        );
    }
    Ok(())
}

/// The command line as typed (program name shortened to `trocarctl`), for file headers.
fn command_line() -> String {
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
fn design_summary(r: &SynthesisResult, rate: Option<f64>) -> String {
    let Some(rate) = rate else {
        return "none (continuous time)".into();
    };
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
fn worst_norm(cert: &Certificate) -> f64 {
    cert.poses.iter().map(|p| p.hinf_norm).fold(0.0, f64::max)
}

fn fmt_rate(r: Option<f64>) -> String {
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
