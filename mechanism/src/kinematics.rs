//! Operation-space coordinates `z_c = h_c(q_e)` over the extended coordinates
//! `q_e = [q; q_c]`, their Jacobian `J_c` (`n_c x n_e`), velocities
//! `zdot_c = J_c qd_e + (explicit reference terms)` and the bias acceleration
//! `Jdot_c qd_e (+ explicit reference terms)`.
//!
//! Building blocks (each with its exact Jacobian):
//! * points: fixed on a robot frame (`p = o + R s`), the slider end (`s = base + q_p a`),
//!   fixed on the virtual instrument link, fixed in the world, the reference `r(t)`;
//! * vectors `y = R_F^T (p_to - p_from)` expressed in the world or a moving frame `F`:
//!   `ydot = R_F^T (pdot_to - pdot_from - w_F x d)`, so `J_y = R_F^T (J_to - J_from + [d]x J_wF)`;
//! * scalar rows: a joint with offset (`q_j - offset`), a component of a vector, or the
//!   Euclidean norm of selected components (`J = x^T J_x / |x|`; at `|x| <= 1e-12` m the
//!   Jacobian and velocity are set to 0, the minimum-norm sub-gradient, so nothing is NaN).
//!
//! A reference point contributes no Jacobian column: its velocity enters as `-rdot` in
//! `zdot` (dampers act on the relative velocity) and its acceleration as `-rddot` in the bias.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Matrix6xX, Vector3, Vector6};
use trocar_dynamics::{self as dynamics, Data};

use crate::config::Angle;
use crate::mechanism::{ExtensionDef, FrameDef, Mechanism, PointDef, RowCoord};

/// Reference point `r(t)` and its velocity, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
}

impl Reference {
    /// A reference at rest at `position` (m).
    pub fn fixed(position: Vector3<f64>) -> Self {
        Reference {
            position,
            velocity: Vector3::zeros(),
        }
    }
}

const NORM_EPS: f64 = 1e-12;

/// Preallocated evaluator of a mechanism's coordinates; owns the dynamics `Data` buffers.
/// No method allocates after `new`.
#[derive(Debug)]
pub struct Evaluator {
    mech: Arc<Mechanism>,
    pub(crate) data: Data,
    pub(crate) vdata: Option<Data>,
    anchor_jac: Vec<Matrix6xX<f64>>,
    anchor_iso: Vec<Isometry3<f64>>,
    anchor_rot: Vec<Matrix3<f64>>,
    anchor_twist: Vec<Vector6<f64>>,
    anchor_bias: Vec<Vector6<f64>>,
    vjac: Matrix6xX<f64>,
    viso: Isometry3<f64>,
    vtwist: Vector6<f64>,
    vbias: Vector6<f64>,
    point_pos: Vec<Vector3<f64>>,
    point_jac: Vec<Matrix3xX<f64>>,
    point_explicit: Vec<Vector3<f64>>,
    point_vel: Vec<Vector3<f64>>,
    point_acc: Vec<Vector3<f64>>,
    vec_val: Vec<Vector3<f64>>,
    vec_jac: Vec<Matrix3xX<f64>>,
    /// Whether each vector depends on robot joints / on virtual joints.
    vec_cols: Vec<(bool, bool)>,
    vec_explicit: Vec<Vector3<f64>>,
    vec_vel: Vec<Vector3<f64>>,
    vec_acc: Vec<Vector3<f64>>,
    z: DVector<f64>,
    zdot: DVector<f64>,
    bias: DVector<f64>,
    jc: DMatrix<f64>,
    /// Joint-row offsets (rad or m); captured rows hold NaN until set.
    offsets: Vec<f64>,
}

impl Evaluator {
    /// Allocate every buffer for `mech`.
    pub fn new(mech: Arc<Mechanism>) -> Self {
        let robot = mech.robot().clone();
        let nq = mech.nq;
        let ne = mech.n_extended();
        let nc = mech.rows.len();
        let na = mech.anchors.len();
        let np = mech.points.len();
        let nv = mech.vectors.len();
        let vdata = match &mech.extension {
            ExtensionDef::VirtualInstrument(vi) => Some(Data::new(&vi.model)),
            _ => None,
        };
        let offsets = mech
            .rows
            .iter()
            .map(|r| match r.coord {
                RowCoord::Joint {
                    offset: Angle::Value(x),
                    ..
                } => x,
                RowCoord::Joint {
                    offset: Angle::Capture,
                    ..
                } => f64::NAN,
                _ => 0.0,
            })
            .collect();
        Evaluator {
            data: Data::new(&robot),
            vdata,
            anchor_jac: vec![Matrix6xX::zeros(nq); na],
            anchor_iso: vec![Isometry3::identity(); na],
            anchor_rot: vec![Matrix3::identity(); na],
            anchor_twist: vec![Vector6::zeros(); na],
            anchor_bias: vec![Vector6::zeros(); na],
            vjac: Matrix6xX::zeros(mech.n_ext),
            viso: Isometry3::identity(),
            vtwist: Vector6::zeros(),
            vbias: Vector6::zeros(),
            point_pos: vec![Vector3::zeros(); np],
            point_jac: vec![Matrix3xX::zeros(ne); np],
            point_explicit: vec![Vector3::zeros(); np],
            point_vel: vec![Vector3::zeros(); np],
            point_acc: vec![Vector3::zeros(); np],
            vec_val: vec![Vector3::zeros(); nv],
            vec_jac: vec![Matrix3xX::zeros(ne); nv],
            vec_cols: mech
                .vectors
                .iter()
                .map(|v| {
                    let robot_point = |i: usize| {
                        matches!(mech.points[i], PointDef::Robot { .. } | PointDef::SliderEnd)
                    };
                    let ext_point = |i: usize| {
                        matches!(
                            mech.points[i],
                            PointDef::Virtual { .. } | PointDef::SliderEnd
                        )
                    };
                    (
                        robot_point(v.from)
                            || robot_point(v.to)
                            || matches!(v.frame, FrameDef::Robot { .. }),
                        ext_point(v.from) || ext_point(v.to) || v.frame == FrameDef::Virtual,
                    )
                })
                .collect(),
            vec_explicit: vec![Vector3::zeros(); nv],
            vec_vel: vec![Vector3::zeros(); nv],
            vec_acc: vec![Vector3::zeros(); nv],
            z: DVector::zeros(nc),
            zdot: DVector::zeros(nc),
            bias: DVector::zeros(nc),
            jc: DMatrix::zeros(nc, ne),
            offsets,
            mech,
        }
    }

    /// The mechanism evaluated.
    pub fn mechanism(&self) -> &Arc<Mechanism> {
        &self.mech
    }

    /// Coordinate values `z_c` (dim `n_c`, m or rad) of the last evaluation.
    pub fn z(&self) -> &DVector<f64> {
        &self.z
    }
    /// Coordinate velocities `zdot_c` (dim `n_c`, m/s or rad/s).
    pub fn zdot(&self) -> &DVector<f64> {
        &self.zdot
    }
    /// Controller Jacobian `J_c` (`n_c x n_e`).
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jc
    }
    /// Bias acceleration `Jdot_c qd_e - (reference terms)` (dim `n_c`), valid after `evaluate_with_bias`.
    pub fn bias(&self) -> &DVector<f64> {
        &self.bias
    }
    /// World position of the instrument tip (m) at the last evaluation.
    pub fn tip_position(&self) -> Vector3<f64> {
        self.point_pos[self.mech.tip_point]
    }
    /// World position of the instrument base (m) at the last evaluation.
    pub fn base_position(&self) -> Vector3<f64> {
        self.point_pos[self.mech.base_point]
    }
    /// Jacobian of the tip position (3 x `n_e`) at the last evaluation.
    pub fn tip_jacobian(&self) -> &Matrix3xX<f64> {
        &self.point_jac[self.mech.tip_point]
    }
    /// Jacobian of the base position (3 x `n_e`) at the last evaluation.
    pub fn base_jacobian(&self) -> &Matrix3xX<f64> {
        &self.point_jac[self.mech.base_point]
    }
    /// Joint-row offsets (rad or m; meaningful only for joint rows).
    pub fn offsets(&self) -> &[f64] {
        &self.offsets
    }
    /// Set the offset of joint row `row` (e.g. a captured rest angle), rad or m.
    pub fn set_offset(&mut self, row: usize, value: f64) {
        self.offsets[row] = value;
    }

    /// Evaluate `z_c`, `J_c`, `zdot_c` at robot state `(q, qd)` (dim `nq`, rad, rad/s),
    /// extension state `(qc, qdc)` (dim `n_ext`) and `reference`. One robot FK, one frame
    /// Jacobian per rigid body used, no allocation.
    pub fn evaluate(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qc: &[f64],
        qdc: &[f64],
        reference: &Reference,
    ) {
        self.run(q, qd, qc, qdc, reference, None);
    }

    /// As [`Self::evaluate`], plus the bias acceleration `Jdot_c qd_e` including the
    /// reference acceleration `reference_acceleration` (m/s², enters as `-rddot`).
    pub fn evaluate_with_bias(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qc: &[f64],
        qdc: &[f64],
        reference: &Reference,
        reference_acceleration: &Vector3<f64>,
    ) {
        self.run(q, qd, qc, qdc, reference, Some(reference_acceleration));
    }

    /// Convenience: evaluate at extended `q_e`, `qd_e` (dim `n_e`).
    pub fn evaluate_extended(&mut self, q_e: &[f64], qd_e: &[f64], reference: &Reference) {
        let nq = self.mech.nq;
        self.run(
            &q_e[..nq],
            &qd_e[..nq],
            &q_e[nq..],
            &qd_e[nq..],
            reference,
            None,
        );
    }

    fn run(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qc: &[f64],
        qdc: &[f64],
        reference: &Reference,
        rddot: Option<&Vector3<f64>>,
    ) {
        let mech = &*self.mech;
        let robot = &**mech.robot();
        let nq = mech.nq;
        let ne = nq + mech.n_ext;
        let nc = mech.rows.len();
        let with_bias = rddot.is_some();

        // Robot kinematics.
        if with_bias {
            dynamics::forward_kinematics_velocity(robot, &mut self.data, q, qd);
        } else {
            dynamics::forward_kinematics(robot, &mut self.data, q);
        }
        for (a, &frame) in mech.anchors.iter().enumerate() {
            self.anchor_iso[a] = *self.data.frame_placement(frame);
            self.anchor_rot[a] = self.anchor_iso[a]
                .rotation
                .to_rotation_matrix()
                .into_inner();
            dynamics::frame_jacobian(robot, &self.data, frame, &mut self.anchor_jac[a]);
            if with_bias {
                self.anchor_twist[a] = self.data.frame_velocity(frame);
                self.anchor_bias[a] = dynamics::frame_jdot_qd(robot, &self.data, frame);
            }
        }
        // Virtual instrument kinematics.
        if let (ExtensionDef::VirtualInstrument(vi), Some(vdata)) =
            (&mech.extension, self.vdata.as_mut())
        {
            if with_bias {
                dynamics::forward_kinematics_velocity(&vi.model, vdata, qc, qdc);
            } else {
                dynamics::forward_kinematics(&vi.model, vdata, qc);
            }
            self.viso = *vdata.frame_placement(vi.link);
            dynamics::frame_jacobian(&vi.model, vdata, vi.link, &mut self.vjac);
            if with_bias {
                self.vtwist = vdata.frame_velocity(vi.link);
                self.vbias = dynamics::frame_jdot_qd(&vi.model, vdata, vi.link);
            }
        }

        // Points.
        for (i, p) in mech.points.iter().enumerate() {
            let pj = &mut self.point_jac[i];
            let mut explicit = Vector3::zeros();
            let mut vel = Vector3::zeros();
            let mut acc = Vector3::zeros();
            let pos = match p {
                PointDef::Robot { anchor, offset } => {
                    let iso = &self.anchor_iso[*anchor];
                    let r = self.anchor_rot[*anchor] * offset;
                    write_point_columns(pj, &self.anchor_jac[*anchor], &r, 0);
                    if with_bias {
                        let (v, w) = split(&self.anchor_twist[*anchor]);
                        let (a, al) = split(&self.anchor_bias[*anchor]);
                        vel = v + w.cross(&r);
                        acc = a + al.cross(&r) + w.cross(&w.cross(&r));
                    }
                    iso.translation.vector + r
                }
                PointDef::SliderEnd => {
                    let ExtensionDef::Slider {
                        anchor, base, axis, ..
                    } = &mech.extension
                    else {
                        unreachable_point(pj);
                        continue;
                    };
                    let iso = &self.anchor_iso[*anchor];
                    let qp = qc[0];
                    let rot = &self.anchor_rot[*anchor];
                    let r = rot * (base + axis * qp);
                    let u = rot * axis;
                    write_point_columns(pj, &self.anchor_jac[*anchor], &r, 0);
                    pj.set_column(nq, &u);
                    if with_bias {
                        let (v, w) = split(&self.anchor_twist[*anchor]);
                        let (a, al) = split(&self.anchor_bias[*anchor]);
                        vel = v + w.cross(&r) + u * qdc[0];
                        acc = a + al.cross(&r) + w.cross(&w.cross(&r)) + 2.0 * w.cross(&u) * qdc[0];
                    }
                    iso.translation.vector + r
                }
                PointDef::Virtual { offset } => {
                    let r = self.viso.rotation * offset;
                    write_point_columns(pj, &self.vjac, &r, nq);
                    if with_bias {
                        let (v, w) = split(&self.vtwist);
                        let (a, al) = split(&self.vbias);
                        vel = v + w.cross(&r);
                        acc = a + al.cross(&r) + w.cross(&w.cross(&r));
                    }
                    self.viso.translation.vector + r
                }
                PointDef::World(x) => *x,
                PointDef::Reference => {
                    explicit = reference.velocity;
                    vel = reference.velocity;
                    if let Some(rdd) = rddot {
                        acc = *rdd;
                    }
                    reference.position
                }
            };
            self.point_pos[i] = pos;
            self.point_explicit[i] = explicit;
            self.point_vel[i] = vel;
            self.point_acc[i] = acc;
        }

        // Vectors y = R^T (p_to - p_from).
        for (k, v) in mech.vectors.iter().enumerate() {
            let d = self.point_pos[v.to] - self.point_pos[v.from];
            let (rot, jw_src, w, al): FrameMotion = match &v.frame {
                FrameDef::World => (
                    Matrix3::identity(),
                    None,
                    Vector3::zeros(),
                    Vector3::zeros(),
                ),
                FrameDef::Robot { anchor, rotation } => {
                    let r = self.anchor_rot[*anchor] * rotation;
                    let (_, w) = split(&self.anchor_twist[*anchor]);
                    let (_, al) = split(&self.anchor_bias[*anchor]);
                    (r, Some((&self.anchor_jac[*anchor], 0)), w, al)
                }
                FrameDef::Virtual => {
                    let r = self.viso.rotation.to_rotation_matrix().into_inner();
                    let (_, w) = split(&self.vtwist);
                    let (_, al) = split(&self.vbias);
                    (r, Some((&self.vjac, nq)), w, al)
                }
            };
            let rt = rot.transpose();
            let vj = &mut self.vec_jac[k];
            let (ja, jb) = (&self.point_jac[v.from], &self.point_jac[v.to]);
            for col in columns(self.vec_cols[k], nq, ne) {
                let mut jd = jb.column(col) - ja.column(col);
                if let Some((src, start)) = jw_src
                    && col >= start
                    && col - start < src.ncols()
                {
                    let c = col - start;
                    let jw = Vector3::new(src[(3, c)], src[(4, c)], src[(5, c)]);
                    jd += d.cross(&jw);
                }
                vj.set_column(col, &(rt * jd));
            }
            self.vec_val[k] = rt * d;
            self.vec_explicit[k] = rt * (self.point_explicit[v.to] - self.point_explicit[v.from]);
            if with_bias {
                let dd = self.point_vel[v.to] - self.point_vel[v.from];
                let ddd = self.point_acc[v.to] - self.point_acc[v.from];
                self.vec_vel[k] = rt * (dd - w.cross(&d));
                self.vec_acc[k] =
                    rt * (ddd - 2.0 * w.cross(&dd) + w.cross(&w.cross(&d)) - al.cross(&d));
            }
        }

        // Scalar rows.
        let fill = RowFill {
            nq,
            ne,
            nc,
            qd,
            qdc,
        };
        for (i, row) in mech.rows.iter().enumerate() {
            match &row.coord {
                RowCoord::Joint { index, .. } => {
                    // the other columns are structurally zero (set in `new`)
                    self.jc[(i, *index)] = 1.0;
                    self.z[i] = q[*index] - self.offsets[i];
                    self.zdot[i] = qd[*index];
                    self.bias[i] = 0.0;
                }
                RowCoord::Component { vector, axis } => {
                    let zd = fill.row(
                        self.jc.as_mut_slice(),
                        i,
                        self.vec_jac[*vector].as_slice(),
                        self.vec_cols[*vector],
                        self.vec_explicit[*vector][*axis],
                        |c| c[*axis],
                    );
                    self.z[i] = self.vec_val[*vector][*axis];
                    self.zdot[i] = zd;
                    if with_bias {
                        self.bias[i] = self.vec_acc[*vector][*axis];
                    }
                }
                RowCoord::Norm { vector, mask } => {
                    let y = &self.vec_val[*vector];
                    let x = Vector3::from_fn(|j, _| if mask[j] { y[j] } else { 0.0 });
                    let n = x.norm();
                    self.z[i] = n;
                    if n <= NORM_EPS {
                        for col in 0..ne {
                            self.jc[(i, col)] = 0.0;
                        }
                        self.zdot[i] = 0.0;
                        self.bias[i] = 0.0;
                        continue;
                    }
                    let u = x / n;
                    let zd = fill.row(
                        self.jc.as_mut_slice(),
                        i,
                        self.vec_jac[*vector].as_slice(),
                        self.vec_cols[*vector],
                        u.dot(&self.vec_explicit[*vector]),
                        |c| u.x * c[0] + u.y * c[1] + u.z * c[2],
                    );
                    self.zdot[i] = zd;
                    if with_bias {
                        let xd = Vector3::from_fn(|j, _| {
                            if mask[j] {
                                self.vec_vel[*vector][j]
                            } else {
                                0.0
                            }
                        });
                        let xdd = Vector3::from_fn(|j, _| {
                            if mask[j] {
                                self.vec_acc[*vector][j]
                            } else {
                                0.0
                            }
                        });
                        self.bias[i] = (xd.norm_squared() - zd * zd) / n + u.dot(&xdd);
                    }
                }
            }
        }
    }

    /// Extension inertia `M_c(q_c)` (padded 3x3) and `C_c(q_c, qd_c) qd_c` for the extension
    /// state `(qc, qdc)`; allocation-free.
    pub(crate) fn extension_dynamics(
        &mut self,
        qc: &[f64],
        qdc: &[f64],
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut m = Matrix3::zeros();
        let mut cqd = Vector3::zeros();
        match (&self.mech.extension, self.vdata.as_mut()) {
            (ExtensionDef::Slider { inerter, .. }, _) => {
                m[(0, 0)] = inerter.inertance;
            }
            (ExtensionDef::VirtualInstrument(vi), Some(vdata)) => {
                let mm = dynamics::crba(&vi.model, vdata, qc);
                for r in 0..3 {
                    for c in 0..3 {
                        m[(r, c)] = mm[(r, c)];
                    }
                }
                let cv = dynamics::coriolis_vector(&vi.model, vdata, qc, qdc);
                for r in 0..3 {
                    cqd[r] = cv[r];
                }
            }
            _ => {}
        }
        (m, cqd)
    }
}

/// Rotation (world <- frame), source of its angular Jacobian (matrix and first extended
/// column), angular velocity and angular bias acceleration of an expression frame.
type FrameMotion<'a> = (
    Matrix3<f64>,
    Option<(&'a Matrix6xX<f64>, usize)>,
    Vector3<f64>,
    Vector3<f64>,
);

/// Columns of `q_e` a vector can depend on: robot joints and/or virtual joints. The others
/// are structurally zero and never written.
#[inline]
fn columns((robot, ext): (bool, bool), nq: usize, ne: usize) -> impl Iterator<Item = usize> {
    let a = if robot { 0..nq } else { 0..0 };
    let b = if ext { nq..ne } else { ne..ne };
    a.chain(b)
}

/// Fills one scalar row of the column-major coordinate Jacobian from a vector
/// coordinate's Jacobian.
struct RowFill<'a> {
    /// Robot joints.
    nq: usize,
    /// Robot and virtual joints.
    ne: usize,
    /// Rows of the coordinate Jacobian.
    nc: usize,
    /// Robot joint velocities, dim `nq`.
    qd: &'a [f64],
    /// Virtual joint velocities, dim `ne - nq`.
    qdc: &'a [f64],
}

impl RowFill<'_> {
    /// Sets `J[i, col] = entry(column col of vj)` (`vj`: 3 × `ne`, column-major; `jc`:
    /// `nc` × `ne`, column-major) over the columns `used` says the vector depends on
    /// (robot, virtual), and returns `zd + Σ J[i, col] q̇_col`, summed in column order.
    #[inline]
    fn row(
        &self,
        jc: &mut [f64],
        i: usize,
        vj: &[f64],
        (robot, ext): (bool, bool),
        mut zd: f64,
        entry: impl Fn(&[f64]) -> f64,
    ) -> f64 {
        // Robot columns, then virtual ones (column-major storage, no iterator chain).
        for (cols, v) in [(0..self.nq, self.qd), (self.nq..self.ne, self.qdc)]
            .into_iter()
            .zip([robot, ext])
            .filter_map(|(x, used)| used.then_some(x))
        {
            for (col, &vel) in cols.zip(v) {
                let j = entry(&vj[3 * col..3 * col + 3]);
                jc[col * self.nc + i] = j;
                zd += j * vel;
            }
        }
        zd
    }
}

#[inline]
fn split(t: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(t[0], t[1], t[2]),
        Vector3::new(t[3], t[4], t[5]),
    )
}

/// Columns `start..start+ncols(src)` of `pj` = linear + angular x r of the frame Jacobian `src`.
#[inline]
fn write_point_columns(
    pj: &mut Matrix3xX<f64>,
    src: &Matrix6xX<f64>,
    r: &Vector3<f64>,
    start: usize,
) {
    for c in 0..src.ncols() {
        let lin = Vector3::new(src[(0, c)], src[(1, c)], src[(2, c)]);
        let ang = Vector3::new(src[(3, c)], src[(4, c)], src[(5, c)]);
        pj.set_column(start + c, &(lin + ang.cross(r)));
    }
}

/// A slider point without a slider cannot be built by `Mechanism::from_config`; keep the
/// evaluator total anyway.
#[cold]
fn unreachable_point(pj: &mut Matrix3xX<f64>) {
    pj.fill(f64::NAN);
}
