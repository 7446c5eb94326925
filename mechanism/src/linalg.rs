//! Small allocation-free linear algebra used on the control path: the condition number of a
//! preallocated matrix by one-sided Jacobi SVD, and skew matrices.

use nalgebra::DMatrix;
#[cfg(test)]
use nalgebra::{Matrix3, Vector3};

/// Skew-symmetric matrix `[v]x` with `[v]x w = v x w`.
#[cfg(test)]
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Workspace for the condition number of an `r x c` matrix without allocating per call.
#[derive(Debug, Clone)]
pub struct ConditionWorkspace {
    /// Tall copy (`max(r,c) x min(r,c)`) orthogonalised in place.
    work: DMatrix<f64>,
    transpose: bool,
}

impl ConditionWorkspace {
    /// Workspace for matrices of shape `rows x cols` (allocates once).
    pub fn new(rows: usize, cols: usize) -> Self {
        let transpose = rows < cols;
        let (r, c) = if transpose {
            (cols, rows)
        } else {
            (rows, cols)
        };
        ConditionWorkspace {
            work: DMatrix::zeros(r, c),
            transpose,
        }
    }

    /// 2-norm condition number `sigma_max / sigma_min` over the `min(rows, cols)` singular
    /// values of the first `rows` rows of `a` (`a` has the `cols` given to `new` and at
    /// least its `rows`); `inf` if rank deficient, NaN if `a` is not finite. One-sided
    /// (Hestenes) Jacobi; no allocation.
    pub fn condition(&mut self, a: &DMatrix<f64>) -> f64 {
        let (r, c) = self.work.shape();
        if self.transpose {
            debug_assert!(a.ncols() == r && a.nrows() >= c);
            for i in 0..r {
                for j in 0..c {
                    self.work[(i, j)] = a[(j, i)];
                }
            }
        } else {
            debug_assert!(a.ncols() == c && a.nrows() >= r);
            for i in 0..r {
                for j in 0..c {
                    self.work[(i, j)] = a[(i, j)];
                }
            }
        }
        if !self.work.iter().all(|x| x.is_finite()) {
            return f64::NAN;
        }
        if c == 0 {
            return 1.0;
        }
        let w = &mut self.work;
        for _sweep in 0..80 {
            let mut rotated = false;
            for p in 0..c {
                for q in (p + 1)..c {
                    let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                    for i in 0..r {
                        let (x, y) = (w[(i, p)], w[(i, q)]);
                        alpha += x * x;
                        beta += y * y;
                        gamma += x * y;
                    }
                    if gamma == 0.0 || gamma.abs() <= 1e-15 * (alpha * beta).sqrt() {
                        continue;
                    }
                    rotated = true;
                    let zeta = (beta - alpha) / (2.0 * gamma);
                    let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                    let cs = 1.0 / (1.0 + t * t).sqrt();
                    let sn = cs * t;
                    for i in 0..r {
                        let (x, y) = (w[(i, p)], w[(i, q)]);
                        w[(i, p)] = cs * x - sn * y;
                        w[(i, q)] = sn * x + cs * y;
                    }
                }
            }
            if !rotated {
                break;
            }
        }
        let (mut smax, mut smin) = (0.0_f64, f64::INFINITY);
        for j in 0..c {
            let s = w.column(j).norm();
            smax = smax.max(s);
            smin = smin.min(s);
        }
        if smin == 0.0 {
            f64::INFINITY
        } else {
            smax / smin
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn condition_matches_nalgebra_svd() {
        let mut seed = 7;
        for &(r, c) in &[(8, 8), (10, 10), (3, 7), (7, 3), (1, 4), (5, 5)] {
            let mut a = DMatrix::from_fn(r, c, |_, _| lcg(&mut seed));
            // make it badly conditioned along one direction
            for i in 0..r {
                a[(i, 0)] = a[(i, 1)] + 1e-4 * a[(i, 0)];
            }
            let sv = a.clone().svd(false, false).singular_values;
            let expected = sv.max() / sv.min();
            let mut ws = ConditionWorkspace::new(r, c);
            let got = ws.condition(&a);
            assert!(
                (got - expected).abs() <= 1e-8 * expected,
                "{r}x{c}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn condition_of_singular_and_nan() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let mut ws = ConditionWorkspace::new(2, 2);
        assert!(ws.condition(&a) > 1e15);
        let b = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, 2.0, 4.0]);
        assert!(ws.condition(&b).is_nan());
    }

    #[test]
    fn skew_is_cross_product() {
        let v = Vector3::new(0.3, -1.2, 2.0);
        let w = Vector3::new(-0.7, 0.1, 0.5);
        assert!((skew(&v) * w - v.cross(&w)).norm() < 1e-15);
    }
}

/// Largest dimension of the small dense systems of the control law (robot joints plus
/// virtual joints).
pub const MAX_DENSE: usize = crate::mechanism::MAX_JOINTS + crate::mechanism::MAX_EXT;

/// A dense square matrix of dimension `n <= MAX_DENSE` in a fixed array (row-major), for
/// allocation-free factorisations on the control path.
pub type DenseMatrix = [[f64; MAX_DENSE]; MAX_DENSE];

/// In-place `L D L^T` factorisation of the symmetric leading `n x n` block of `a` (only the
/// lower triangle is read): the strictly lower triangle of `a` becomes the unit lower
/// triangular `L`, the diagonal becomes `D`, and `inv_d[j] = 1 / D_j`. Returns false if `A`
/// is not positive definite (some `D_j <= 0`) or not finite (then `a` is partly
/// overwritten).
///
/// No square roots, one division per column, and none in [`ldlt_solve`] (they sat on the
/// critical path of a Cholesky solve). Right-looking: once column `j` is known it is
/// subtracted from the trailing lower triangle row by row over contiguous memory, so the
/// updates are independent of one another.
pub fn ldlt_in_place(a: &mut DenseMatrix, n: usize, inv_d: &mut [f64; MAX_DENSE]) -> bool {
    // One copy per dimension, so that every loop has constant bounds and unrolls.
    macro_rules! by_dim {
        ($($k:literal)*) => {
            match n {
                $($k => ldlt_dim::<$k>(a, inv_d),)*
                _ => ldlt_body(a, n, inv_d),
            }
        };
    }
    by_dim!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15)
}

fn ldlt_dim<const N: usize>(a: &mut DenseMatrix, inv_d: &mut [f64; MAX_DENSE]) -> bool {
    ldlt_body(a, N, inv_d)
}

#[inline(always)]
fn ldlt_body(a: &mut DenseMatrix, n: usize, inv_d: &mut [f64; MAX_DENSE]) -> bool {
    // `c[i] = L_ij D_j` of the current column.
    let mut c = [0.0; MAX_DENSE];
    for j in 0..n {
        let d = a[j][j];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d;
        inv_d[j] = inv;
        for i in j + 1..n {
            c[i] = a[i][j];
            a[i][j] *= inv;
        }
        for i in j + 1..n {
            let lij = a[i][j];
            for (x, &ck) in a[i][j + 1..=i].iter_mut().zip(&c[j + 1..=i]) {
                *x -= lij * ck;
            }
        }
    }
    true
}

/// Solves `L D L^T x = b` in place for the first `n` entries of `b`, with `L` and `inv_d`
/// from [`ldlt_in_place`]; multiplications only.
pub fn ldlt_solve(l: &DenseMatrix, inv_d: &[f64; MAX_DENSE], n: usize, b: &mut [f64; MAX_DENSE]) {
    macro_rules! by_dim {
        ($($k:literal)*) => {
            match n {
                $($k => ldlt_solve_dim::<$k>(l, inv_d, b),)*
                _ => ldlt_solve_body(l, inv_d, n, b),
            }
        };
    }
    by_dim!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15)
}

fn ldlt_solve_dim<const N: usize>(
    l: &DenseMatrix,
    inv_d: &[f64; MAX_DENSE],
    b: &mut [f64; MAX_DENSE],
) {
    ldlt_solve_body(l, inv_d, N, b)
}

#[inline(always)]
fn ldlt_solve_body(l: &DenseMatrix, inv_d: &[f64; MAX_DENSE], n: usize, b: &mut [f64; MAX_DENSE]) {
    for i in 1..n {
        let mut s = b[i];
        for (lik, bk) in l[i][..i].iter().zip(&b[..i]) {
            s -= lik * bk;
        }
        b[i] = s;
    }
    for (x, inv) in b[..n].iter_mut().zip(&inv_d[..n]) {
        *x *= inv;
    }
    for k in (1..n).rev() {
        let xk = b[k];
        let (head, _) = b.split_at_mut(k);
        for (x, lki) in head.iter_mut().zip(&l[k][..k]) {
            *x -= lki * xk;
        }
    }
}

#[cfg(test)]
mod dense_tests {
    use super::*;

    /// `L D L^T` solve against nalgebra's LU on a random SPD matrix; the factors against
    /// `A`; rejection of an indefinite and of a non-finite one.
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn ldlt_matches_lu_and_rejects_indefinite() {
        let n = 9;
        let g = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
        let spd = &g * g.transpose() + DMatrix::identity(n, n) * 0.3;
        let b = nalgebra::DVector::from_fn(n, |i, _| (i as f64).sin());
        let mut a = [[0.0; MAX_DENSE]; MAX_DENSE];
        for i in 0..n {
            for j in 0..n {
                a[i][j] = spd[(i, j)];
            }
        }
        let mut inv_d = [0.0; MAX_DENSE];
        assert!(ldlt_in_place(&mut a, n, &mut inv_d));
        // L D L^T reproduces A.
        for i in 0..n {
            for j in 0..=i {
                let mut s = 0.0;
                for k in 0..=j {
                    let lik = if k == i { 1.0 } else { a[i][k] };
                    let ljk = if k == j { 1.0 } else { a[j][k] };
                    s += lik * a[k][k] * ljk;
                }
                assert!(
                    (s - spd[(i, j)]).abs() < 1e-12,
                    "A[{i}][{j}]: {s} vs {}",
                    spd[(i, j)]
                );
            }
            assert!((inv_d[i] * a[i][i] - 1.0).abs() < 1e-15);
        }
        let mut x = [0.0; MAX_DENSE];
        x[..n].copy_from_slice(b.as_slice());
        ldlt_solve(&a, &inv_d, n, &mut x);
        let reference = spd.lu().solve(&b).expect("SPD matrix is invertible");
        for i in 0..n {
            assert!(
                (x[i] - reference[i]).abs() < 1e-10,
                "{i}: {} vs {}",
                x[i],
                reference[i]
            );
        }
        let mut bad = [[0.0; MAX_DENSE]; MAX_DENSE];
        bad[0][0] = 1.0;
        bad[1][0] = 2.0;
        bad[1][1] = 1.0;
        assert!(
            !ldlt_in_place(&mut bad, 2, &mut inv_d),
            "[[1,2],[2,1]] is indefinite"
        );
        let mut nan = [[0.0; MAX_DENSE]; MAX_DENSE];
        nan[0][0] = 1.0;
        nan[1][0] = f64::NAN;
        nan[1][1] = 1.0;
        assert!(!ldlt_in_place(&mut nan, 2, &mut inv_d), "NaN entry");
    }
}
