//! The immutable kinematic and inertial description of a fixed-base robot.

use std::collections::HashMap;

use nalgebra::{DVector, Isometry3, UnitQuaternion, Vector3};

use crate::error::LoadError;
use crate::spatial::{Inertia, M3, V3};

/// Index of a named frame (every URDF link and joint), see [`Model::frame_id`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameId(pub usize);

/// Index of a moving body: `BodyId(0)` is the fixed base (the root link and everything
/// fixed to it), `BodyId(k)` for `k >= 1` is the body moved by joint `k - 1` (q index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BodyId(pub usize);

/// Type of a movable joint (each has one degree of freedom).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    /// Rotation about the axis within position limits, rad.
    Revolute,
    /// Rotation about the axis without position limits, rad.
    Continuous,
    /// Translation along the axis, m.
    Prismatic,
}

/// Description of one movable joint, as read from the URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// URDF joint name.
    pub name: String,
    /// Joint type.
    pub joint_type: JointType,
    /// Unit axis in the joint (= child link) frame.
    pub axis: Vector3<f64>,
    /// Lower position limit, rad or m (`-inf` when unlimited).
    pub lower: f64,
    /// Upper position limit, rad or m (`+inf` when unlimited).
    pub upper: f64,
    /// Velocity limit, rad/s or m/s (`inf` when absent).
    pub velocity: f64,
    /// Effort limit, N·m or N (`inf` when absent).
    pub effort: f64,
    /// Viscous damping, N·m·s/rad or N·s/m (0 when absent).
    pub damping: f64,
    /// Coulomb friction, N·m or N (0 when absent).
    pub friction: f64,
    /// URDF parent link.
    pub parent_link: String,
    /// URDF child link.
    pub child_link: String,
}

/// Joint axis specialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AxisKind {
    X,
    Y,
    Z,
    General,
}

/// A moving body: its joint and its inertia. Index 0 is the fixed base (joint fields unused).
#[derive(Debug, Clone)]
pub(crate) struct Body {
    /// Parent body index; always smaller than the body's own index (0 = fixed base).
    pub parent: usize,
    /// Revolute/continuous (true) or prismatic (false).
    pub revolute: bool,
    /// Axis specialisation of `axis`.
    pub axis_kind: AxisKind,
    /// Unit joint axis in the body (= joint) frame.
    pub axis: V3,
    /// Rotation of the joint frame at q = 0 in the parent body frame.
    pub tree_rot: M3,
    /// Position of the joint frame origin in the parent body frame, m.
    pub tree_pos: V3,
    /// `tree_rot` as a unit quaternion.
    pub tree_quat: UnitQuaternion<f64>,
    /// Spatial inertia in the body frame (all links fixed to the body merged).
    pub inertia: Inertia,
    /// One past the last body of this body's subtree (subtrees are contiguous).
    pub subtree_end: usize,
}

impl Body {
    /// Placement of the body in its parent for joint position `q`: `(rot, pos)` with
    /// `x_parent = rot * x_body + pos`.
    #[inline(always)]
    pub(crate) fn local_transform(&self, q: f64) -> (M3, V3) {
        if self.revolute {
            let (s, c) = crate::trig::sin_cos(q);
            (self.rotate_tree(s, c), self.tree_pos)
        } else {
            (
                self.tree_rot,
                self.tree_pos + self.tree_rot * (self.axis * q),
            )
        }
    }

    /// `tree_rot * R_axis(angle)` given `(sin, cos)` of the angle.
    #[inline(always)]
    pub(crate) fn rotate_tree(&self, s: f64, c: f64) -> M3 {
        let t = &self.tree_rot;
        match self.axis_kind {
            AxisKind::Z => {
                let c0 = t.column(0);
                let c1 = t.column(1);
                M3::from_columns(&[c0 * c + c1 * s, c1 * c - c0 * s, t.column(2).into_owned()])
            }
            AxisKind::Y => {
                let c0 = t.column(0);
                let c2 = t.column(2);
                M3::from_columns(&[c0 * c - c2 * s, t.column(1).into_owned(), c2 * c + c0 * s])
            }
            AxisKind::X => {
                let c1 = t.column(1);
                let c2 = t.column(2);
                M3::from_columns(&[t.column(0).into_owned(), c1 * c + c2 * s, c2 * c - c1 * s])
            }
            AxisKind::General => {
                let a = &self.axis;
                let k = crate::spatial::skew(a);
                let r = M3::identity() * c + k * s + (a * a.transpose()) * (1.0 - c);
                t * r
            }
        }
    }

    /// `S^T f` for a force `(lin, ang)` in the body frame.
    #[inline(always)]
    pub(crate) fn s_dot_force(&self, lin: &V3, ang: &V3) -> f64 {
        self.dot_axis(if self.revolute { ang } else { lin })
    }

    /// `axis · v`.
    #[inline(always)]
    pub(crate) fn dot_axis(&self, v: &V3) -> f64 {
        match self.axis_kind {
            AxisKind::X => v.x,
            AxisKind::Y => v.y,
            AxisKind::Z => v.z,
            AxisKind::General => self.axis.dot(v),
        }
    }

    /// `v × axis`.
    #[inline(always)]
    pub(crate) fn cross_axis(&self, v: &V3) -> V3 {
        match self.axis_kind {
            AxisKind::X => V3::new(0.0, v.z, -v.y),
            AxisKind::Y => V3::new(-v.z, 0.0, v.x),
            AxisKind::Z => V3::new(v.y, -v.x, 0.0),
            AxisKind::General => v.cross(&self.axis),
        }
    }

    /// `v += axis * x`.
    #[inline(always)]
    pub(crate) fn add_axis(&self, x: f64, v: &mut V3) {
        match self.axis_kind {
            AxisKind::X => v.x += x,
            AxisKind::Y => v.y += x,
            AxisKind::Z => v.z += x,
            AxisKind::General => *v += self.axis * x,
        }
    }

    /// `m * axis`.
    #[inline(always)]
    pub(crate) fn mat_axis(&self, m: &M3) -> V3 {
        match self.axis_kind {
            AxisKind::X => m.column(0).into_owned(),
            AxisKind::Y => m.column(1).into_owned(),
            AxisKind::Z => m.column(2).into_owned(),
            AxisKind::General => m * self.axis,
        }
    }

    /// `m^T * axis`.
    #[inline(always)]
    pub(crate) fn mat_tr_axis(&self, m: &M3) -> V3 {
        match self.axis_kind {
            AxisKind::X => m.row(0).transpose(),
            AxisKind::Y => m.row(1).transpose(),
            AxisKind::Z => m.row(2).transpose(),
            AxisKind::General => m.tr_mul(&self.axis),
        }
    }

    /// Adds `S x` to the motion `(lin, ang)`.
    #[inline(always)]
    pub(crate) fn add_s(&self, x: f64, lin: &mut V3, ang: &mut V3) {
        self.add_axis(x, if self.revolute { ang } else { lin });
    }

    /// Velocity-product term `v ×m (S x)` for the body motion `v = (lin, ang)`.
    #[inline(always)]
    pub(crate) fn cross_s(&self, x: f64, lin: &V3, ang: &V3) -> (V3, V3) {
        if self.revolute {
            (self.cross_axis(lin) * x, self.cross_axis(ang) * x)
        } else {
            (self.cross_axis(ang) * x, V3::zeros())
        }
    }

    /// Momentum `I S` of a unit joint velocity for a rigid inertia `i` in the body frame.
    #[inline(always)]
    pub(crate) fn inertia_s(&self, i: &Inertia) -> (V3, V3) {
        if self.revolute {
            (-self.cross_axis(&i.h), self.mat_axis(&i.io))
        } else {
            (self.axis * i.mass, self.cross_axis(&i.h))
        }
    }
}

/// A named frame fixed to a body.
#[derive(Debug, Clone)]
pub(crate) struct Frame {
    pub name: String,
    pub body: usize,
    pub local: Isometry3<f64>,
    /// Index into `Data` placements: `body` when `local` is the identity, otherwise a
    /// slot shared by all frames with the same body and local placement.
    pub slot: usize,
    /// Mass of the URDF link for link frames (kg), `None` for joint frames.
    pub link_mass: Option<f64>,
}

/// Kinematic tree with inertias, loaded from URDF; immutable after loading (except gravity).
#[derive(Debug, Clone)]
pub struct Model {
    pub(crate) name: String,
    pub(crate) bodies: Vec<Body>,
    pub(crate) joints: Vec<JointInfo>,
    pub(crate) frames: Vec<Frame>,
    pub(crate) frame_index: HashMap<String, usize>,
    /// `(body, local)` of each extra placement slot (slot `nbodies + k`).
    pub(crate) slots: Vec<(usize, Isometry3<f64>)>,
    /// Some body is not the child of the body just before it (the tree is not a chain).
    pub(crate) branched: bool,
    pub(crate) lower: DVector<f64>,
    pub(crate) upper: DVector<f64>,
    pub(crate) velocity: DVector<f64>,
    pub(crate) effort: DVector<f64>,
    pub(crate) damping: DVector<f64>,
    pub(crate) friction: DVector<f64>,
    pub(crate) gravity: V3,
}

impl Model {
    /// Loads a URDF file; errors name the file and the offending element.
    pub fn from_urdf_file(path: impl AsRef<std::path::Path>) -> Result<Model, LoadError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let xml = std::fs::read_to_string(path).map_err(|error| LoadError::Io {
            file: file.clone(),
            error,
        })?;
        crate::urdf::build(&xml, &file)
    }

    /// Loads a URDF document from a string (errors name the source `<string>`).
    pub fn from_urdf_str(xml: &str) -> Result<Model, LoadError> {
        crate::urdf::build(xml, "<string>")
    }

    /// The `<robot name>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of configuration coordinates (= `nv`: one per movable joint).
    pub fn nq(&self) -> usize {
        self.joints.len()
    }

    /// Number of velocity coordinates.
    pub fn nv(&self) -> usize {
        self.joints.len()
    }

    /// Movable joints in q order (depth-first over the URDF tree, siblings in document order).
    pub fn joints(&self) -> &[JointInfo] {
        &self.joints
    }

    /// Joint names in q order (allocates; not for hot paths).
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Index into q of the movable joint `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Frame of a URDF link or joint name (a joint frame coincides with its child link
    /// frame; if a link and a joint share a name, the link is returned).
    pub fn frame_id(&self, name: &str) -> Option<FrameId> {
        self.frame_index.get(name).map(|&i| FrameId(i))
    }

    /// Name of a frame. Panics if `id` is not a frame of this model.
    pub fn frame_name(&self, id: FrameId) -> &str {
        &self.frames[id.0].name
    }

    /// All frame names in frame-id order (allocates).
    pub fn frame_names(&self) -> Vec<&str> {
        self.frames.iter().map(|f| f.name.as_str()).collect()
    }

    /// Mass (kg) of the URDF link named by `id`, as written in the URDF before merging;
    /// `None` when `id` is a joint frame. Panics if `id` is not a frame of this model.
    pub fn link_mass(&self, id: FrameId) -> Option<f64> {
        self.frames[id.0].link_mass
    }

    /// Number of frames.
    pub fn nframes(&self) -> usize {
        self.frames.len()
    }

    /// Number of bodies, including the fixed base `BodyId(0)` (= `nv + 1`).
    pub fn nbodies(&self) -> usize {
        self.bodies.len()
    }

    /// The body a frame is fixed to.
    pub fn frame_body(&self, id: FrameId) -> BodyId {
        BodyId(self.frames[id.0].body)
    }

    /// Placement of a frame in its body's frame (body <- frame), m.
    pub fn frame_local(&self, id: FrameId) -> &Isometry3<f64> {
        &self.frames[id.0].local
    }

    /// Lower position limits (dim `nv`), rad or m; `-inf` for continuous joints.
    pub fn lower_limits(&self) -> &DVector<f64> {
        &self.lower
    }

    /// Upper position limits (dim `nv`), rad or m; `+inf` for continuous joints.
    pub fn upper_limits(&self) -> &DVector<f64> {
        &self.upper
    }

    /// Velocity limits (dim `nv`), rad/s or m/s; `inf` when absent.
    pub fn velocity_limits(&self) -> &DVector<f64> {
        &self.velocity
    }

    /// Effort limits (dim `nv`), N·m or N; `inf` when absent.
    pub fn effort_limits(&self) -> &DVector<f64> {
        &self.effort
    }

    /// Viscous joint damping (dim `nv`), N·m·s/rad or N·s/m; 0 when absent. Not used by
    /// the rigid-body algorithms.
    pub fn damping(&self) -> &DVector<f64> {
        &self.damping
    }

    /// Coulomb joint friction (dim `nv`), N·m or N; 0 when absent. Not used by the
    /// rigid-body algorithms.
    pub fn friction(&self) -> &DVector<f64> {
        &self.friction
    }

    /// Gravity acceleration in the world frame, m/s² (default `(0, 0, -9.81)`).
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets the gravity acceleration in the world frame, m/s².
    pub fn set_gravity(&mut self, g: Vector3<f64>) {
        self.gravity = g;
    }

    /// Mass of the moving bodies (every link except those fixed to the base), kg.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().skip(1).map(|b| b.inertia.mass).sum()
    }

    /// Mass of one body (all links fixed to it), kg; `BodyId(0)` is the fixed base.
    pub fn body_mass(&self, body: BodyId) -> f64 {
        self.bodies[body.0].inertia.mass
    }

    /// Centre of mass of one body in its own frame, m (zero when massless).
    pub fn body_com(&self, body: BodyId) -> Vector3<f64> {
        self.bodies[body.0].inertia.com()
    }

    /// Parent of a body (`None` for the fixed base).
    pub fn body_parent(&self, body: BodyId) -> Option<BodyId> {
        (body.0 > 0).then(|| BodyId(self.bodies[body.0].parent))
    }
}
