//! `trocarctl model`: inspect a URDF model and evaluate its dynamics at a state.
//!
//! * `trocarctl model info --urdf FILE [--json]`: joints, links, frames, masses.
//! * `trocarctl model dynamics --urdf FILE --q Q1,..,Qn [--qd ..] [--qdd ..] [--frame NAME]
//!   [--json]`: mass matrix, gravity, Coriolis vector, RNEA torques and frame kinematics.
//!
//! JSON output uses SI units (rad, m, kg, N·m); `null` stands for an absent (infinite)
//! limit.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use nalgebra::{DMatrix, Matrix6xX};
use serde_json::{Value, json};
use trocar_dynamics::{BodyId, Data, FrameId, JointType, Model};

/// `trocarctl model` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, Subcommand)]
enum ModelCommand {
    /// Joints (type, axis, limits, damping), links with mass, frames, total mass, nq/nv.
    Info(InfoArgs),
    /// Mass matrix, gravity, Coriolis vector, inverse dynamics and frame kinematics at a state.
    Dynamics(DynamicsArgs),
}

#[derive(Debug, clap::Args)]
struct InfoArgs {
    /// URDF file.
    #[arg(long)]
    urdf: PathBuf,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct DynamicsArgs {
    /// URDF file.
    #[arg(long)]
    urdf: PathBuf,
    /// Joint positions, comma-separated, rad or m (one per joint, in model order).
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Joint velocities, comma-separated, rad/s or m/s (default zero).
    #[arg(long, allow_hyphen_values = true)]
    qd: Option<String>,
    /// Joint accelerations, comma-separated, rad/s² or m/s²: adds `tau` (inverse dynamics).
    #[arg(long, allow_hyphen_values = true)]
    qdd: Option<String>,
    /// Frame (URDF link or joint name): adds its position, rotation and Jacobian.
    #[arg(long)]
    frame: Option<String>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `trocarctl model`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        ModelCommand::Info(a) => info(&a),
        ModelCommand::Dynamics(a) => dynamics(&a),
    }
}

fn load(path: &Path) -> Result<Model> {
    Model::from_urdf_file(path)
        .with_context(|| format!("--urdf '{}': cannot load the model", path.display()))
}

/// Parses a comma-separated vector given to `flag`, checking its length against the model.
fn parse_vector(flag: &str, text: &str, model: &Model) -> Result<Vec<f64>> {
    let values = text
        .split(',')
        .enumerate()
        .map(|(k, item)| {
            let item = item.trim();
            match item.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => bail!(
                    "{flag} '{text}': element {} '{item}' is not a finite number",
                    k + 1
                ),
            }
        })
        .collect::<Result<Vec<f64>>>()?;
    if values.len() != model.nv() {
        bail!(
            "{flag} '{text}': {} values given, the model has {} joints ({})",
            values.len(),
            model.nv(),
            model.joint_names().join(", ")
        );
    }
    Ok(values)
}

fn joint_type_name(t: JointType) -> &'static str {
    match t {
        JointType::Revolute => "revolute",
        JointType::Continuous => "continuous",
        JointType::Prismatic => "prismatic",
    }
}

/// `null` for infinite values (absent limits).
fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

fn matrix_rows(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| json!(m.row(i).iter().copied().collect::<Vec<f64>>()))
            .collect(),
    )
}

fn info(args: &InfoArgs) -> Result<()> {
    let model = load(&args.urdf)?;
    let frames: Vec<FrameId> = (0..model.nframes()).map(FrameId).collect();
    let body_joint = |b: BodyId| (b.0 > 0).then(|| model.joints()[b.0 - 1].name.clone());
    if args.json {
        let joints: Vec<Value> = model
            .joints()
            .iter()
            .map(|j| {
                json!({
                    "name": j.name,
                    "type": joint_type_name(j.joint_type),
                    "axis": [j.axis.x, j.axis.y, j.axis.z],
                    "lower": num(j.lower),
                    "upper": num(j.upper),
                    "velocity": num(j.velocity),
                    "effort": num(j.effort),
                    "damping": j.damping,
                    "friction": j.friction,
                    "parent_link": j.parent_link,
                    "child_link": j.child_link,
                })
            })
            .collect();
        let links: Vec<Value> = frames
            .iter()
            .filter_map(|&f| {
                model.link_mass(f).map(|m| json!({"name": model.frame_name(f), "mass": m, "body": model.frame_body(f).0}))
            })
            .collect();
        let frame_list: Vec<Value> = frames
            .iter()
            .map(|&f| {
                let p = model.frame_local(f).translation.vector;
                json!({
                    "name": model.frame_name(f),
                    "kind": if model.link_mass(f).is_some() { "link" } else { "joint" },
                    "body": model.frame_body(f).0,
                    "position_in_body": [p.x, p.y, p.z],
                })
            })
            .collect();
        let bodies: Vec<Value> = (0..model.nbodies())
            .map(|b| json!({"id": b, "joint": body_joint(BodyId(b)), "mass": model.body_mass(BodyId(b))}))
            .collect();
        let out = json!({
            "name": model.name(),
            "nq": model.nq(),
            "nv": model.nv(),
            "total_mass": model.total_mass(),
            "base_mass": model.body_mass(BodyId(0)),
            "gravity": [model.gravity().x, model.gravity().y, model.gravity().z],
            "joints": joints,
            "links": links,
            "bodies": bodies,
            "frames": frame_list,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("model '{}' ({})", model.name(), args.urdf.display());
    println!(
        "nq = {}, nv = {}, moving mass {:.6} kg, fixed base {:.6} kg",
        model.nq(),
        model.nv(),
        model.total_mass(),
        model.body_mass(BodyId(0))
    );
    println!();
    println!(
        "{:>2}  {:<24} {:<10} {:<24} {:>10} {:>10} {:>10} {:>10} {:>9} {:>9}",
        "#", "joint", "type", "axis", "lower", "upper", "velocity", "effort", "damping", "friction"
    );
    let lim = |x: f64| {
        if x.is_finite() {
            format!("{x}")
        } else {
            "-".to_string()
        }
    };
    for (k, j) in model.joints().iter().enumerate() {
        let axis = format!("[{}, {}, {}]", j.axis.x, j.axis.y, j.axis.z);
        println!(
            "{k:>2}  {:<24} {:<10} {:<24} {:>10} {:>10} {:>10} {:>10} {:>9} {:>9}",
            j.name,
            joint_type_name(j.joint_type),
            axis,
            lim(j.lower),
            lim(j.upper),
            lim(j.velocity),
            lim(j.effort),
            j.damping,
            j.friction
        );
    }
    println!();
    println!("{:<28} {:>12}  body (moved by)", "link", "mass (kg)");
    for &f in &frames {
        if let Some(m) = model.link_mass(f) {
            let b = model.frame_body(f);
            let by = body_joint(b).unwrap_or_else(|| "fixed base".to_string());
            println!("{:<28} {:>12}  {} ({by})", model.frame_name(f), m, b.0);
        }
    }
    println!();
    println!(
        "frames ({}): {}",
        frames.len(),
        model.frame_names().join(", ")
    );
    Ok(())
}

fn dynamics(args: &DynamicsArgs) -> Result<()> {
    let model = load(&args.urdf)?;
    let n = model.nv();
    let q = parse_vector("--q", &args.q, &model)?;
    let qd = match &args.qd {
        Some(t) => parse_vector("--qd", t, &model)?,
        None => vec![0.0; n],
    };
    let qdd = args
        .qdd
        .as_deref()
        .map(|t| parse_vector("--qdd", t, &model))
        .transpose()?;
    let frame = match &args.frame {
        Some(name) => Some(model.frame_id(name).with_context(|| {
            format!(
                "--frame '{name}': no such frame; available: {}",
                model.frame_names().join(", ")
            )
        })?),
        None => None,
    };

    let mut data = Data::new(&model);
    let m = trocar_dynamics::crba(&model, &mut data, &q).clone();
    let g: Vec<f64> = trocar_dynamics::gravity_torques(&model, &mut data, &q)
        .iter()
        .copied()
        .collect();
    let c: Vec<f64> = trocar_dynamics::coriolis_vector(&model, &mut data, &q, &qd)
        .iter()
        .copied()
        .collect();
    let tau: Option<Vec<f64>> = qdd.as_ref().map(|a| {
        trocar_dynamics::rnea(&model, &mut data, &q, &qd, a)
            .iter()
            .copied()
            .collect()
    });

    let mut out = json!({
        "joint_names": model.joint_names(),
        "mass_matrix": matrix_rows(&m),
        "gravity": g,
        "coriolis": c,
    });
    if let Some(tau) = &tau {
        out["tau"] = json!(tau);
    }
    if let Some(f) = frame {
        trocar_dynamics::forward_kinematics(&model, &mut data, &q);
        let pose = data.frame_placement(f);
        let p = pose.translation.vector;
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let mut jac = Matrix6xX::zeros(n);
        trocar_dynamics::frame_jacobian(&model, &data, f, &mut jac);
        let rows = |rows: usize, get: &dyn Fn(usize, usize) -> f64, cols: usize| -> Value {
            Value::Array(
                (0..rows)
                    .map(|i| json!((0..cols).map(|j| get(i, j)).collect::<Vec<f64>>()))
                    .collect(),
            )
        };
        out["frame"] = json!({
            "name": model.frame_name(f),
            "position": [p.x, p.y, p.z],
            "rotation": rows(3, &|i, j| r[(i, j)], 3),
            "jacobian": rows(6, &|i, j| jac[(i, j)], n),
        });
    }
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!("joints: {}", model.joint_names().join(", "));
        println!("mass matrix M(q):{m}");
        println!("gravity g(q): {g:?}");
        println!("coriolis C(q, qd) qd: {c:?}");
        if let Some(tau) = &tau {
            println!("tau = M qdd + C qd + g: {tau:?}");
        }
        if let Some(fr) = out.get("frame") {
            println!("frame '{}':", fr["name"].as_str().unwrap_or_default());
            println!("  position (m): {}", fr["position"]);
            println!("  rotation (world <- frame): {}", fr["rotation"]);
            println!(
                "  jacobian (6 x nv, linear; angular, world-aligned): {}",
                fr["jacobian"]
            );
        }
    }
    Ok(())
}
