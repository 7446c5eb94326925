//! Helpers shared by the implemented-loop tests (`discrete_loop.rs`,
//! `disturbance_observer.rs`, `velocity_filter.rs`): the paper's task on the Panda +
//! instrument model, and the real controller driving a linear plant of a design pose.
#![allow(dead_code, clippy::unwrap_used)]

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use trocar_mechanism::{Controller, Mechanism, Reference};
use trocar_synthesis::{
    DesignPose, LoopPose, LoopSpec, TaskSpec, design_poses, margin_map, worst_loop_radius,
};

/// The mechanism preset `name` on `models/panda_instrument.urdf` and the design poses of
/// `config/tasks/paper_grid.toml`.
pub fn setup(name: &str) -> (Arc<Mechanism>, Vec<DesignPose>) {
    let root = env!("CARGO_MANIFEST_DIR");
    let urdf = format!("{root}/../models/panda_instrument.urdf");
    let model = Arc::new(trocar_dynamics::Model::from_urdf_file(&urdf).unwrap());
    let task = TaskSpec::from_file(format!("{root}/../config/tasks/paper_grid.toml")).unwrap();
    let mech = Arc::new(Mechanism::preset(name, model).unwrap());
    let poses = design_poses(&mech, &task).unwrap();
    (mech, poses)
}

/// A design pose as the loop pose of a robot with `nq` joints and no joint damping.
pub fn loop_pose(pose: &DesignPose, nq: usize) -> LoopPose<'_> {
    LoopPose {
        pose: &pose.linearized,
        n_robot: nq,
        joint_damping: &[],
    }
}

/// The design poses as loop poses of a robot with `nq` joints and no joint damping.
pub fn loop_poses(poses: &[DesignPose], nq: usize) -> Vec<LoopPose<'_>> {
    poses.iter().map(|p| loop_pose(p, nq)).collect()
}

/// Asserts the loop `spec` with gains `(k, c)` stable at every pose of `lps`: at its
/// period, at twice it, and with the inertia model scaled by 0.5, 0.75, 1.25 and 1.5;
/// prints the radii after `what`.
pub fn assert_certified(lps: &[LoopPose], k: &[f64], c: &[f64], spec: &LoopSpec, what: &str) {
    let (r, _) = worst_loop_radius(lps, k, c, spec).unwrap();
    let slow = LoopSpec {
        period_s: 2.0 * spec.period_s,
        ..*spec
    };
    let (r2, _) = worst_loop_radius(lps, k, c, &slow).unwrap();
    let map = margin_map(lps, k, c, spec, &[0.5, 0.75, 1.25, 1.5], &[0]).unwrap();
    println!("{what}: radius {r:.6}, at 2T {r2:.6}, inertia 0.5..1.5 {map:?}");
    assert!(r < 1.0 && r2 < 1.0, "{what}: {r} {r2}");
    for row in &map {
        assert!(row[0] < 1.0, "{what}: {map:?}");
    }
}

/// The tip frame's position at the joint configuration `q` (m, base frame).
pub fn tip(mech: &Mechanism, q: &[f64]) -> nalgebra::Vector3<f64> {
    let robot = mech.robot();
    let mut data = trocar_dynamics::Data::new(robot);
    trocar_dynamics::forward_kinematics(robot, &mut data, q);
    let f = robot.frame_id(&mech.config().parameters.tip_frame).unwrap();
    data.frame_placement(f).translation.vector
}

/// The loop model's state and the plant's torque in flight at the start of a run of the
/// activated controller `ctl` on a linear ZOH plant of `pose` (robot displaced `dq`,
/// velocity `dv`; `ns` states): robot offsets, virtual joints about the pose's solution,
/// and the torque in flight without its gravity feed-forward (the linear plant has no
/// gravity; the state order of `trocar_synthesis::discrete`). Returns `(s_0, flight)`.
pub fn model_start(
    ctl: &Controller,
    mech: &Mechanism,
    pose: &DesignPose,
    dq: &DVector<f64>,
    dv: &DVector<f64>,
    ns: usize,
) -> (DVector<f64>, DVector<f64>) {
    let (nq, n_ext) = (mech.n_joints(), mech.n_extension());
    let q_e = pose.solution.q_e.as_slice();
    let mut s = DVector::zeros(ns);
    let mut flight = DVector::zeros(nq);
    for i in 0..nq {
        s[i] = dq[i];
        s[nq + i] = dv[i];
    }
    let (qc, vc) = ctl.extension_state();
    for e in 0..n_ext {
        s[2 * nq + e] = qc[e] - q_e[nq + e];
        s[2 * nq + n_ext + e] = vc[e];
    }
    let q: Vec<f64> = (0..nq).map(|i| q_e[i] + dq[i]).collect();
    let robot = mech.robot();
    let mut data = trocar_dynamics::Data::new(robot);
    let g0 = trocar_dynamics::gravity_torques(robot, &mut data, &q).clone();
    let fl = ctl.torque_in_flight();
    for i in 0..nq {
        s[2 * nq + 2 * n_ext + i] = fl[i] - g0[i];
        flight[i] = fl[i] - g0[i];
    }
    (s, flight)
}

/// A linear plant of a design pose, `M q̈ = τ + f` about the pose's joint solution `q*`
/// (no gravity, no damping), driven by the real controller with one sample of delay: each
/// period the torque in flight acts (zero-order hold, integrated exactly) while the
/// controller's answer to the state at the period's start becomes the next one.
pub struct LinearPlant {
    /// The pose's joint solution `q*`, rad.
    pub q_star: Vec<f64>,
    /// `M^-1` of the pose's robot block.
    pub minv: DMatrix<f64>,
    /// Joint offsets from `q*`, rad.
    pub dq: DVector<f64>,
    /// Joint velocities, rad/s.
    pub dv: DVector<f64>,
    /// The torque in flight without its gravity part, N·m.
    pub flight: DVector<f64>,
}

impl LinearPlant {
    /// The plant of `pose` at `(q* + dq, dv)` with `flight` in flight.
    pub fn new(
        pose: &DesignPose,
        nq: usize,
        dq: DVector<f64>,
        dv: DVector<f64>,
        flight: DVector<f64>,
    ) -> Self {
        let m = pose.linearized.m_e.view((0, 0), (nq, nq)).into_owned();
        LinearPlant {
            q_star: pose.solution.q_e.as_slice()[..nq].to_vec(),
            minv: m.try_inverse().unwrap(),
            dq,
            dv,
            flight,
        }
    }

    /// One period of `t` s: `ctl` ticks on the present state (reference `r`), the torque
    /// in flight plus the generalised force `f` (N·m; `None`: none) acts, and the
    /// controller's torque without its `g` (the plant has no gravity) goes in flight.
    pub fn step(&mut self, ctl: &mut Controller, r: &Reference, t: f64, f: Option<&DVector<f64>>) {
        let nq = self.q_star.len();
        let q: Vec<f64> = (0..nq).map(|i| self.q_star[i] + self.dq[i]).collect();
        let v: Vec<f64> = self.dv.iter().copied().collect();
        let out = *ctl.tick(&q, &v, r, 0.0, t).unwrap();
        let tau = DVector::from_fn(nq, |i, _| out.tau[i] - out.tau_gravity[i]);
        let a = match f {
            Some(f) => &self.minv * (&self.flight + f),
            None => &self.minv * &self.flight,
        };
        self.dq += &self.dv * t + &a * (0.5 * t * t);
        self.dv += &a * t;
        self.flight = tau;
    }
}
