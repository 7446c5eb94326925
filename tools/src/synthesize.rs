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
    SynthesisSpec, TaskSpec, Weight, certify, design_poses, lowest_stable_rate, synthesize,
};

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
    let mut text = gains.to_toml_string(&p.mech, &description);
    text.push_str(&format!(
        "\n# certificate: worst gamma margin {:.4e}, lowest stable control rate {}\n",
        result.certificate.worst_gamma_margin(),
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
        print_gains(&mut out, &p.mech, &result.k, &result.c)?;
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

fn fmt_rate(r: Option<f64>) -> String {
    match r {
        Some(hz) => format!("{hz:.0} Hz"),
        None => "none up to 1 MHz".into(),
    }
}

fn print_gains(out: &mut impl Write, mech: &Mechanism, k: &[f64], c: &[f64]) -> Result<()> {
    writeln!(
        out,
        "{:>3}  {:<14} {:>12} {:>12}  units",
        "#", "spring", "k", "c"
    )?;
    for i in 0..k.len() {
        let (_, ku, cu) = mech.coordinate_unit(i).units();
        writeln!(
            out,
            "{:>3}  {:<14} {:>12.4} {:>12.4}  {ku}, {cu}",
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
