//! Eigenvalues of dense nonsymmetric matrices: diagonal balancing, then nalgebra's real
//! Schur form with an iteration cap, then a trace check of the result.

use nalgebra::{Complex, DMatrix, Schur};

use crate::error::SynthesisError;

/// Parlett–Reinsch balancing by powers of two (exact in floating point): returns
/// `D^-1 A D` with row and column norms of each index roughly equal. Same eigenvalues.
pub fn balance(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut m = a.clone();
    const RADIX: f64 = 2.0;
    const RADIX2: f64 = RADIX * RADIX;
    for _sweep in 0..100 {
        let mut converged = true;
        for i in 0..n {
            let mut c = 0.0;
            let mut r = 0.0;
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let mut g = r / RADIX;
            while c < g {
                f *= RADIX;
                c *= RADIX2;
            }
            g = r * RADIX;
            while c >= g {
                f /= RADIX;
                c /= RADIX2;
            }
            if (c + r) / f < 0.95 * s {
                converged = false;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
        if converged {
            break;
        }
    }
    m
}

/// All eigenvalues of a square real matrix (any order). Errors if the Schur iteration does
/// not converge, the result is non-finite, or the eigenvalue sum misses the trace.
pub fn eigenvalues(a: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, SynthesisError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(SynthesisError::Numerical(format!(
            "eigenvalues of a non-square {}x{} matrix",
            n,
            a.ncols()
        )));
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(SynthesisError::Numerical(
            "eigenvalues of a non-finite matrix".into(),
        ));
    }
    if n == 0 {
        return Ok(Vec::new());
    }
    let b = balance(a);
    let schur = Schur::try_new(b.clone(), f64::EPSILON, 1000 * n.max(10)).ok_or_else(|| {
        SynthesisError::Numerical(format!(
            "real Schur form of a {n}x{n} matrix did not converge"
        ))
    })?;
    let ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    if ev.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
        return Err(SynthesisError::Numerical(format!(
            "non-finite eigenvalue of a {n}x{n} matrix"
        )));
    }
    let sum: f64 = ev.iter().map(|z| z.re).sum();
    let trace = b.trace();
    let scale = b.norm() * n as f64;
    if (sum - trace).abs() > 1e-8 * scale.max(f64::MIN_POSITIVE) {
        return Err(SynthesisError::Numerical(format!(
            "eigenvalue sum {sum:.6e} differs from the trace {trace:.6e}"
        )));
    }
    Ok(ev)
}

/// Largest real part of the eigenvalues (the spectral abscissa), same unit as `a`.
pub fn spectral_abscissa(a: &DMatrix<f64>) -> Result<f64, SynthesisError> {
    Ok(eigenvalues(a)?
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// Largest eigenvalue modulus (the spectral radius).
pub fn spectral_radius(a: &DMatrix<f64>) -> Result<f64, SynthesisError> {
    Ok(eigenvalues(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Every expected value has a computed eigenvalue within `tol`, and vice versa.
    fn same_set(got: &[Complex<f64>], want: &[Complex<f64>], tol: f64) {
        assert_eq!(got.len(), want.len());
        for w in want {
            assert!(
                got.iter().any(|g| (g - w).norm() < tol),
                "{w} missing from {got:?}"
            );
        }
        for g in got {
            assert!(want.iter().any(|w| (g - w).norm() < tol), "{g} unexpected");
        }
    }

    #[test]
    fn companion_matrix_has_the_polynomial_roots() {
        // (s + 1)(s + 2)(s^2 + 2 s + 5) = s^4 + 5 s^3 + 13 s^2 + 19 s + 10: roots -1, -2, -1 +- 2i.
        let c = [10.0, 19.0, 13.0, 5.0];
        let mut a = DMatrix::zeros(4, 4);
        for i in 0..3 {
            a[(i + 1, i)] = 1.0;
        }
        for i in 0..4 {
            a[(i, 3)] = -c[i];
        }
        let exact = [
            Complex::new(-2.0, 0.0),
            Complex::new(-1.0, -2.0),
            Complex::new(-1.0, 0.0),
            Complex::new(-1.0, 2.0),
        ];
        same_set(&eigenvalues(&a).unwrap(), &exact, 1e-10);
    }

    #[test]
    fn balancing_keeps_eigenvalues_of_a_badly_scaled_matrix() {
        // D V diag(1, 2, 3) V^-1 D^-1 with D = diag(1, 1e6, 1e-6).
        let v = DMatrix::from_row_slice(3, 3, &[1.0, 0.3, -0.2, 0.4, 1.0, 0.1, -0.3, 0.2, 1.0]);
        let t = &v
            * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&[1.0, 2.0, 3.0]))
            * v.clone().try_inverse().unwrap();
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&[1.0, 1e6, 1e-6]));
        let dinv = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&[1.0, 1e-6, 1e6]));
        let a = &d * t * &dinv;
        assert!(a.amax() > 1e9);
        let b = balance(&a);
        assert!(
            b.amax() < 1e2,
            "balanced matrix still badly scaled: {}",
            b.amax()
        );
        let exact: Vec<Complex<f64>> = [1.0, 2.0, 3.0]
            .iter()
            .map(|&x| Complex::new(x, 0.0))
            .collect();
        same_set(&eigenvalues(&a).unwrap(), &exact, 1e-9);
    }

    #[test]
    fn radius_and_abscissa_of_a_rotation() {
        let (r, th) = (0.9_f64, 0.3_f64);
        let a = DMatrix::from_row_slice(
            2,
            2,
            &[r * th.cos(), -r * th.sin(), r * th.sin(), r * th.cos()],
        );
        assert!((spectral_radius(&a).unwrap() - r).abs() < 1e-14);
        assert!((spectral_abscissa(&a).unwrap() - r * th.cos()).abs() < 1e-14);
    }
}
