//! Linearised design poses and their state-space models in spring coordinates.

use nalgebra::DMatrix;

use crate::error::SynthesisError;

/// One design pose, linearised: `m_e` (n x n, SPD, kg / kg·m^2), `j_c` (n x n, invertible,
/// Jacobian of the spring coordinates `z_c` w.r.t. the extended joints `q_e`), `j_d`
/// (m x n, Jacobian of the exogenous outputs `z_d`).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearizedPose {
    /// Name used in errors and certificates.
    pub name: String,
    /// Extended inertia `M_e(q_i)`, n x n.
    pub m_e: DMatrix<f64>,
    /// Controller Jacobian `J_c(q_i)`, n x n.
    pub j_c: DMatrix<f64>,
    /// Exogenous-output Jacobian `J_d(q_i)`, m x n.
    pub j_d: DMatrix<f64>,
}

/// State-space data of one pose in spring coordinates `x = [dz; dz']` (dim 2n):
/// `x' = A x + B u + Bw F_d`, `u = -[K C] x`, `e = Ce x` (design note §1).
#[derive(Debug, Clone)]
pub struct PoseModel {
    /// Pose name.
    pub name: String,
    /// Number of spring-dampers (= degrees of freedom).
    pub n: usize,
    /// Number of exogenous inputs/outputs.
    pub m: usize,
    /// `Lambda^-1 = J_c M_e^-1 J_c^T` (n x n, SPD).
    pub lambda_inv: DMatrix<f64>,
    /// `Lambda^-1 G = J_c M_e^-1 J_d^T` (n x m).
    pub lambda_inv_g: DMatrix<f64>,
    /// `H = J_d J_c^-1 = G^T` (m x n).
    pub h: DMatrix<f64>,
    /// 2-norm condition number of `J_c`.
    pub cond_j_c: f64,
}

fn check_finite(pose: &str, what: &'static str, m: &DMatrix<f64>) -> Result<(), SynthesisError> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(SynthesisError::NonFinite {
                    pose: pose.into(),
                    what,
                    row: i,
                    col: j,
                });
            }
        }
    }
    Ok(())
}

fn check_shape(
    pose: &str,
    what: &'static str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
    expected: &str,
) -> Result<(), SynthesisError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(SynthesisError::BadDimensions {
            pose: pose.into(),
            what,
            got_rows: m.nrows(),
            got_cols: m.ncols(),
            expected: expected.into(),
        });
    }
    Ok(())
}

impl PoseModel {
    /// Validates a pose (shapes, finiteness, `M_e` SPD, `cond(J_c) <= max_cond`) and builds
    /// its model. `expect` = `(n, m)` imposed by the first pose, if any.
    pub fn new(
        pose: &LinearizedPose,
        max_cond: f64,
        expect: Option<(usize, usize)>,
    ) -> Result<Self, SynthesisError> {
        let name = pose.name.as_str();
        let (n, m) = expect.unwrap_or((pose.m_e.nrows(), pose.j_d.nrows()));
        let nn = format!("{n}x{n}");
        check_shape(name, "m_e", &pose.m_e, n, n, &nn)?;
        check_shape(name, "j_c", &pose.j_c, n, n, &nn)?;
        check_shape(name, "j_d", &pose.j_d, m, n, &format!("{m}x{n}"))?;
        if n == 0 || m == 0 {
            return Err(SynthesisError::BadDimensions {
                pose: name.into(),
                what: "j_d",
                got_rows: pose.j_d.nrows(),
                got_cols: pose.j_d.ncols(),
                expected: "at least 1 spring-damper and 1 exogenous output".into(),
            });
        }
        check_finite(name, "m_e", &pose.m_e)?;
        check_finite(name, "j_c", &pose.j_c)?;
        check_finite(name, "j_d", &pose.j_d)?;

        let scale = pose.m_e.amax();
        let asym = (&pose.m_e - pose.m_e.transpose()).amax();
        if asym > 1e-9 * scale {
            return Err(SynthesisError::InertiaNotSpd {
                pose: name.into(),
                detail: format!("asymmetry {asym:.3e} vs largest entry {scale:.3e}"),
            });
        }
        let m_sym = (&pose.m_e + pose.m_e.transpose()) * 0.5;
        let chol = m_sym
            .cholesky()
            .ok_or_else(|| SynthesisError::InertiaNotSpd {
                pose: name.into(),
                detail: "Cholesky factorisation failed".into(),
            })?;

        let sv = pose.j_c.clone().svd(false, false).singular_values;
        let smax = sv.max();
        let smin = sv.min();
        let cond = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        if cond.is_nan() || cond > max_cond {
            return Err(SynthesisError::SingularJc {
                pose: name.into(),
                cond,
                limit: max_cond,
            });
        }

        // Lambda^-1 = J_c M^-1 J_c^T and Lambda^-1 G = J_c M^-1 J_d^T need no inverse of J_c.
        let minv_jct = chol.solve(&pose.j_c.transpose());
        let mut lambda_inv = &pose.j_c * minv_jct;
        lambda_inv = (&lambda_inv + lambda_inv.transpose()) * 0.5;
        let lambda_inv_g = &pose.j_c * chol.solve(&pose.j_d.transpose());
        // H^T = J_c^-T J_d^T.
        let lu = pose.j_c.transpose().full_piv_lu();
        let ht = lu
            .solve(&pose.j_d.transpose())
            .ok_or_else(|| SynthesisError::SingularJc {
                pose: name.into(),
                cond,
                limit: max_cond,
            })?;
        Ok(Self {
            name: name.into(),
            n,
            m,
            lambda_inv,
            lambda_inv_g,
            h: ht.transpose(),
            cond_j_c: cond,
        })
    }

    /// Validates every pose (all must share `n` and `m`) and builds their models.
    pub fn build_all(poses: &[LinearizedPose], max_cond: f64) -> Result<Vec<Self>, SynthesisError> {
        let first = poses.first().ok_or(SynthesisError::NoPoses)?;
        let dims = (first.m_e.nrows(), first.j_d.nrows());
        poses
            .iter()
            .map(|p| Self::new(p, max_cond, Some(dims)))
            .collect()
    }

    /// Operation-space inertia `Lambda = J_c^-T M_e J_c^-1` (n x n).
    pub fn lambda(&self) -> Option<DMatrix<f64>> {
        self.lambda_inv.clone().cholesky().map(|c| c.inverse())
    }

    /// Open-loop `A = [[0, I], [0, 0]]` (2n x 2n).
    pub fn a(&self) -> DMatrix<f64> {
        let n = self.n;
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for j in 0..n {
            a[(j, n + j)] = 1.0;
        }
        a
    }

    /// Control input matrix `B = [0; Lambda^-1]` (2n x n); input = spring forces.
    pub fn b(&self) -> DMatrix<f64> {
        let n = self.n;
        let mut b = DMatrix::zeros(2 * n, n);
        b.view_mut((n, 0), (n, n)).copy_from(&self.lambda_inv);
        b
    }

    /// Disturbance input matrix `Bw = [0; Lambda^-1 G]` (2n x m); input `F_d`, N.
    pub fn bw(&self) -> DMatrix<f64> {
        let n = self.n;
        let mut b = DMatrix::zeros(2 * n, self.m);
        b.view_mut((n, 0), (n, self.m))
            .copy_from(&self.lambda_inv_g);
        b
    }

    /// Performance output `Ce = [[W1 H, 0], [0, W2 H]]` (p x 2n, p <= 2m): rows that are
    /// identically zero (e.g. all of `W2 = 0`) are dropped; they do not change any norm.
    pub fn ce(&self, w1: &DMatrix<f64>, w2: &DMatrix<f64>) -> DMatrix<f64> {
        let n = self.n;
        let m = self.m;
        let mut full = DMatrix::zeros(2 * m, 2 * n);
        full.view_mut((0, 0), (m, n)).copy_from(&(w1 * &self.h));
        full.view_mut((m, n), (m, n)).copy_from(&(w2 * &self.h));
        let keep: Vec<usize> = (0..2 * m)
            .filter(|&r| full.row(r).iter().any(|v| *v != 0.0))
            .collect();
        DMatrix::from_fn(keep.len(), 2 * n, |i, j| full[(keep[i], j)])
    }

    /// Closed loop `A_cl = [[0, I], [-Lambda^-1 K, -Lambda^-1 C]]` (2n x 2n); `k`, `c` dim n.
    pub fn closed_loop(&self, k: &[f64], c: &[f64]) -> DMatrix<f64> {
        let n = self.n;
        let mut a = self.a();
        for i in 0..n {
            for j in 0..n {
                a[(n + i, j)] = -self.lambda_inv[(i, j)] * k[j];
                a[(n + i, n + j)] = -self.lambda_inv[(i, j)] * c[j];
            }
        }
        a
    }
}
