//! Design poses from a task specification, on the same mechanism definition the controller
//! runs: the mechanism's own pose solver finds every pose (all springs relaxed, `z_c = 0`)
//! and its own linearisation gives `M_e`, `J_c`, `J_d`. No second hand-written model.
//!
//! Task file (TOML, e.g. `config/tasks/paper_grid.toml`):
//!
//! ```toml
//! name = "paper_grid"
//! rcm = [0.4, 0.0, 0.35]          # m, world; must equal the mechanism's RCM
//! centre = [0.45, 0.0, 0.15]      # tip at the centre pose, m, world
//! seed = [2.03, 0.5236, -1.92, -2.0944, -0.64, 1.0, -0.92]   # rad, robot joints
//! continuation_steps = 4          # reference steps from one pose to the next
//! max_condition = 1.0e6           # largest accepted cond(J_c) at a pose
//! [grid]                          # tips on a regular grid (or: tips = [[x,y,z], ...])
//! min = [0.4, -0.05, 0.15]
//! max = [0.5, 0.05, 0.15]
//! counts = [3, 3]                 # points along x and y
//! ```

use std::path::Path;
use std::sync::Arc;

use nalgebra::Vector3;
use serde::Deserialize;
use trocar_mechanism::{Mechanism, PoseError, PoseOptions, PoseSolution, PoseSolver};

use crate::pose::LinearizedPose;

/// A regular grid of tip positions in a box (corners `min`, `max`, m, world).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Lower corner, m.
    pub min: [f64; 3],
    /// Upper corner, m.
    pub max: [f64; 3],
    /// Points along x and along y (z is taken from `min`, or interpolated with x when the
    /// corners differ in z).
    pub counts: [usize; 2],
}

/// Where the design poses are and how they are reached.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Task name, for reports.
    pub name: String,
    /// Remote centre of motion, m, world.
    pub rcm: [f64; 3],
    /// Tip position of the centre pose, m, world.
    pub centre: [f64; 3],
    /// Robot joint seed for the centre pose (dim `nq`), rad; selects the IK branch.
    pub seed: Vec<f64>,
    /// Reference steps of the continuation between consecutive poses.
    #[serde(default = "default_steps")]
    pub continuation_steps: usize,
    /// Largest accepted `cond(J_c)` at a design pose.
    #[serde(default = "default_max_condition")]
    pub max_condition: f64,
    /// Tips on a grid.
    #[serde(default)]
    pub grid: Option<GridSpec>,
    /// Tips listed one by one, m, world.
    #[serde(default)]
    pub tips: Vec<[f64; 3]>,
}

fn default_steps() -> usize {
    4
}

fn default_max_condition() -> f64 {
    1e6
}

/// What is wrong with a task or its poses.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The task file cannot be read.
    #[error("cannot read task file {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// The task file is not valid TOML for this schema.
    #[error("task file {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// Parser message (names the key and line).
        message: String,
    },
    /// A value out of range.
    #[error("task '{task}': {field} {problem}")]
    Invalid {
        /// Task name.
        task: String,
        /// Offending field.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// The synthesis needs as many spring-dampers as degrees of freedom.
    #[error(
        "mechanism '{mechanism}' has {springs} spring-dampers for {dof} degrees of freedom \
         (robot + extension): the LMI synthesis needs them equal"
    )]
    NotSquare {
        /// Mechanism name.
        mechanism: String,
        /// Spring-dampers.
        springs: usize,
        /// Extended degrees of freedom.
        dof: usize,
    },
    /// A pose could not be solved, or is singular.
    #[error(transparent)]
    Pose(#[from] PoseError),
}

/// A solved, linearised design pose.
#[derive(Debug, Clone)]
pub struct DesignPose {
    /// The pose as solved (extended coordinates, residual, `cond(J_c)`).
    pub solution: PoseSolution,
    /// Its linearisation, ready for [`crate::synthesize`] and [`crate::certify`].
    pub linearized: LinearizedPose,
}

impl TaskSpec {
    /// Parses a task from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, TaskError> {
        let spec: TaskSpec = toml::from_str(text).map_err(|e| TaskError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Reads and parses a task file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, TaskError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| TaskError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    fn invalid(&self, field: &'static str, problem: impl Into<String>) -> TaskError {
        TaskError::Invalid {
            task: self.name.clone(),
            field,
            problem: problem.into(),
        }
    }

    /// Checks finiteness and ranges.
    pub fn validate(&self) -> Result<(), TaskError> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&self.rcm) {
            return Err(self.invalid("rcm", format!("{:?} is not finite", self.rcm)));
        }
        if !finite(&self.centre) {
            return Err(self.invalid("centre", format!("{:?} is not finite", self.centre)));
        }
        if !finite(&self.seed) {
            return Err(self.invalid("seed", format!("{:?} is not finite", self.seed)));
        }
        if !(self.max_condition.is_finite() && self.max_condition > 1.0) {
            return Err(self.invalid(
                "max_condition",
                format!("{} must be finite and > 1", self.max_condition),
            ));
        }
        if self.continuation_steps == 0 {
            return Err(self.invalid("continuation_steps", "must be >= 1"));
        }
        if let Some(g) = &self.grid {
            if !finite(&g.min) || !finite(&g.max) {
                return Err(self.invalid("grid", "corners must be finite"));
            }
            if g.counts[0] == 0 || g.counts[1] == 0 {
                return Err(self.invalid("grid.counts", format!("{:?} must be >= 1", g.counts)));
            }
        }
        if let Some(t) = self.tips.iter().find(|t| !finite(&t[..])) {
            return Err(self.invalid("tips", format!("{t:?} is not finite")));
        }
        if self.grid.is_none() && self.tips.is_empty() {
            return Err(self.invalid("grid/tips", "no design pose given"));
        }
        Ok(())
    }

    /// Every tip position of the task with its label, grid first (row-major in x, then y),
    /// then the listed tips.
    pub fn targets(&self) -> Vec<(String, Vector3<f64>)> {
        let mut out = Vec::new();
        if let Some(g) = &self.grid {
            let at = |lo: f64, hi: f64, i: usize, n: usize| {
                if n == 1 {
                    0.5 * (lo + hi)
                } else {
                    lo + (hi - lo) * i as f64 / (n - 1) as f64
                }
            };
            for ix in 0..g.counts[0] {
                for iy in 0..g.counts[1] {
                    let x = at(g.min[0], g.max[0], ix, g.counts[0]);
                    let y = at(g.min[1], g.max[1], iy, g.counts[1]);
                    let z = at(g.min[2], g.max[2], ix, g.counts[0]);
                    out.push((format!("grid({ix},{iy})"), Vector3::new(x, y, z)));
                }
            }
        }
        for (i, t) in self.tips.iter().enumerate() {
            out.push((format!("tip{i}"), Vector3::new(t[0], t[1], t[2])));
        }
        out
    }
}

/// Solves and linearises every design pose of `task` on `mech`: the centre pose from the
/// task's seed, then every target by continuation from it (one inverse-kinematics
/// branch). Errors name the pose and the residual or condition number.
pub fn design_poses(mech: &Arc<Mechanism>, task: &TaskSpec) -> Result<Vec<DesignPose>, TaskError> {
    task.validate()?;
    let (springs, dof) = (mech.n_springs(), mech.n_extended());
    if springs != dof {
        return Err(TaskError::NotSquare {
            mechanism: mech.name().to_string(),
            springs,
            dof,
        });
    }
    let rcm = mech.rcm();
    if (rcm - Vector3::from(task.rcm)).amax() > 1e-9 {
        return Err(task.invalid(
            "rcm",
            format!(
                "{:?} differs from the RCM of mechanism '{}' ({:.4}, {:.4}, {:.4})",
                task.rcm,
                mech.name(),
                rcm.x,
                rcm.y,
                rcm.z
            ),
        ));
    }
    if task.seed.len() != mech.n_joints() {
        return Err(task.invalid(
            "seed",
            format!(
                "has {} entries, the robot has {} joints",
                task.seed.len(),
                mech.n_joints()
            ),
        ));
    }
    let options = PoseOptions {
        max_condition: task.max_condition,
        ..PoseOptions::default()
    };
    let mut solver = PoseSolver::with_options(mech.clone(), options);
    let centre = solver.solve("centre", &Vector3::from(task.centre), &task.seed)?;
    let solutions = solver.continue_along(&centre, &task.targets(), task.continuation_steps)?;
    let mut out = Vec::with_capacity(solutions.len());
    for solution in solutions {
        let lin = solver.linearize(solution.q_e.as_slice())?;
        out.push(DesignPose {
            linearized: LinearizedPose {
                name: solution.label.clone(),
                m_e: lin.m_e,
                j_c: lin.j_c,
                j_d: lin.j_d,
            },
            solution,
        });
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../../config/tasks/paper_grid.toml");

    fn mech(name: &str) -> Arc<Mechanism> {
        let urdf = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/panda_instrument.urdf"
        );
        let model = Arc::new(trocar_dynamics::Model::from_urdf_file(urdf).unwrap());
        Arc::new(Mechanism::preset(name, model).unwrap())
    }

    #[test]
    fn paper_task_has_nine_grid_tips() {
        let task = TaskSpec::from_toml_str(PAPER, "paper_grid.toml").unwrap();
        let t = task.targets();
        assert_eq!(t.len(), 9);
        assert!((t[0].1 - Vector3::new(0.4, -0.05, 0.15)).norm() < 1e-12);
        assert!((t[8].1 - Vector3::new(0.5, 0.05, 0.15)).norm() < 1e-12);
        assert!((t[4].1 - Vector3::new(0.45, 0.0, 0.15)).norm() < 1e-12);
    }

    #[test]
    fn malformed_tasks_name_the_field() {
        let e = TaskSpec::from_toml_str("name = 1", "bad.toml").unwrap_err();
        assert!(e.to_string().contains("bad.toml"), "{e}");
        let text = PAPER.replace("counts = [3, 3]", "counts = [0, 3]");
        let e = TaskSpec::from_toml_str(&text, "x").unwrap_err();
        assert!(e.to_string().contains("grid.counts"), "{e}");
        let text = PAPER.replace("rcm = [0.4, 0.0, 0.35]", "rcm = [0.4, nan, 0.35]");
        let e = TaskSpec::from_toml_str(&text, "x").unwrap_err();
        assert!(e.to_string().contains("rcm"), "{e}");
    }

    #[test]
    fn paper_poses_relax_every_spring_and_are_well_conditioned() {
        let task = TaskSpec::from_toml_str(PAPER, "paper_grid.toml").unwrap();
        for name in ["prismatic_extension", "virtual_instrument"] {
            let m = mech(name);
            let poses = design_poses(&m, &task).unwrap();
            assert_eq!(poses.len(), 9);
            let mut solver = PoseSolver::new(m.clone());
            for p in &poses {
                assert!(p.solution.residual < 1e-9, "{name} {}", p.solution.label);
                // Tip on its target, independently of the solver's own residual.
                let (tip, _) = solver.instrument_points(p.solution.q_e.as_slice());
                assert!((tip - p.solution.reference).norm() < 1e-8);
                assert!(
                    p.solution.condition < 1e3,
                    "{name} cond {}",
                    p.solution.condition
                );
                let n = m.n_extended();
                assert_eq!(p.linearized.j_c.shape(), (n, n));
                assert_eq!(p.linearized.j_d.shape(), (6, n));
            }
        }
    }

    #[test]
    fn unreachable_pose_is_an_error_naming_it() {
        let mut task = TaskSpec::from_toml_str(PAPER, "paper_grid.toml").unwrap();
        task.grid = None;
        task.tips = vec![[3.0, 0.0, 0.15]];
        let e = design_poses(&mech("prismatic_extension"), &task).unwrap_err();
        assert!(e.to_string().contains("tip0"), "{e}");
    }

    #[test]
    fn non_square_mechanism_is_refused() {
        let task = TaskSpec::from_toml_str(PAPER, "paper_grid.toml").unwrap();
        let e = design_poses(&mech("cartesian_impedance"), &task).unwrap_err();
        assert!(matches!(e, TaskError::NotSquare { .. }), "{e}");
    }
}
