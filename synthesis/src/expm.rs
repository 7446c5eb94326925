//! Matrix exponential (scaling and squaring with Padé approximants, Higham 2005) and the
//! zero-order-hold discretisation built on it.

use nalgebra::DMatrix;

use crate::error::SynthesisError;

const B3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const B5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const B7: [f64; 8] = [
    17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0,
];
const B9: [f64; 10] = [
    17643225600.0,
    8821612800.0,
    2075673600.0,
    302702400.0,
    30270240.0,
    2162160.0,
    110880.0,
    3960.0,
    90.0,
    1.0,
];
const B13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];
/// Largest 1-norms for which the Padé approximants of degree 3, 5, 7, 9, 13 reach unit
/// roundoff in double precision (Higham 2005, Table 2.3).
const THETA: [f64; 5] = [
    1.495585217958292e-2,
    2.539_398_330_063_23e-1,
    9.504178996162932e-1,
    2.097847961257068e0,
    5.371920351148152e0,
];

fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// `(U, V)` of a low-degree Padé approximant: `U = A sum b_odd A^2k`, `V = sum b_even A^2k`.
fn pade_low(a: &DMatrix<f64>, b: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let a2 = a * a;
    let mut pow = DMatrix::identity(n, n);
    let mut u = DMatrix::zeros(n, n);
    let mut v = DMatrix::zeros(n, n);
    for pair in b.chunks(2) {
        v += &pow * pair[0];
        if pair.len() > 1 {
            u += &pow * pair[1];
        }
        pow = &pow * &a2;
    }
    (a * u, v)
}

fn pade13(a: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let b = &B13;
    let id = DMatrix::<f64>::identity(n, n);
    let a2 = a * a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_in = &a6 * (&a6 * b[13] + &a4 * b[11] + &a2 * b[9])
        + &a6 * b[7]
        + &a4 * b[5]
        + &a2 * b[3]
        + &id * b[1];
    let u = a * u_in;
    let v = &a6 * (&a6 * b[12] + &a4 * b[10] + &a2 * b[8])
        + &a6 * b[6]
        + &a4 * b[4]
        + &a2 * b[2]
        + &id * b[0];
    (u, v)
}

/// `exp(A)` for a square `A` (any size), by scaling and squaring with Padé degree
/// 3..13 chosen from `||A||_1` (Higham 2005). Errors on non-finite input.
pub fn expm(a: &DMatrix<f64>) -> Result<DMatrix<f64>, SynthesisError> {
    if a.nrows() != a.ncols() {
        return Err(SynthesisError::Numerical(format!(
            "expm of a non-square {}x{} matrix",
            a.nrows(),
            a.ncols()
        )));
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(SynthesisError::Numerical(
            "expm of a non-finite matrix".into(),
        ));
    }
    let n = a.nrows();
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let nrm = norm1(a);
    let (u, v, squarings) = if nrm <= THETA[0] {
        let (u, v) = pade_low(a, &B3);
        (u, v, 0)
    } else if nrm <= THETA[1] {
        let (u, v) = pade_low(a, &B5);
        (u, v, 0)
    } else if nrm <= THETA[2] {
        let (u, v) = pade_low(a, &B7);
        (u, v, 0)
    } else if nrm <= THETA[3] {
        let (u, v) = pade_low(a, &B9);
        (u, v, 0)
    } else {
        let s = (nrm / THETA[4]).log2().ceil().max(0.0) as i32;
        let scaled = a * 2f64.powi(-s);
        let (u, v) = pade13(&scaled);
        (u, v, s)
    };
    let p = &v + &u;
    let q = &v - &u;
    let mut r = q
        .lu()
        .solve(&p)
        .ok_or_else(|| SynthesisError::Numerical("expm: singular Padé denominator".into()))?;
    for _ in 0..squarings {
        r = &r * &r;
    }
    if r.iter().any(|v| !v.is_finite()) {
        return Err(SynthesisError::Numerical("expm overflowed".into()));
    }
    Ok(r)
}

/// Zero-order-hold discretisation of `x' = A x + B u` at period `t` (s):
/// `Phi = exp(A t)` (dim nx x nx), `Gamma = int_0^t exp(A s) ds B` (dim nx x nu), from
/// `exp([[A, B], [0, 0]] t) = [[Phi, Gamma], [0, I]]`.
pub fn zoh(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    t: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), SynthesisError> {
    let nx = a.nrows();
    let nu = b.ncols();
    if a.ncols() != nx || b.nrows() != nx {
        return Err(SynthesisError::Numerical(format!(
            "zoh: A is {}x{}, B is {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        )));
    }
    let mut aug = DMatrix::zeros(nx + nu, nx + nu);
    aug.view_mut((0, 0), (nx, nx)).copy_from(&(a * t));
    aug.view_mut((0, nx), (nx, nu)).copy_from(&(b * t));
    let e = expm(&aug)?;
    Ok((
        e.view((0, 0), (nx, nx)).into_owned(),
        e.view((0, nx), (nx, nu)).into_owned(),
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm().max(1e-300)
    }

    /// Taylor series with many terms; only accurate for moderate norms.
    fn taylor(a: &DMatrix<f64>, terms: usize) -> DMatrix<f64> {
        let n = a.nrows();
        let mut sum = DMatrix::identity(n, n);
        let mut term = DMatrix::identity(n, n);
        for k in 1..terms {
            term = &term * a / k as f64;
            sum += &term;
        }
        sum
    }

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn rotation_generator_matches_cos_sin() {
        // Covers every Padé degree and the scaling branch.
        for &w in &[1e-3, 0.1, 0.7, 1.5, 4.0, 30.0, 400.0] {
            let a = DMatrix::from_row_slice(2, 2, &[0.0, -w, w, 0.0]);
            let e = expm(&a).unwrap();
            let exact = DMatrix::from_row_slice(2, 2, &[w.cos(), -w.sin(), w.sin(), w.cos()]);
            assert!((e - exact).amax() < 1e-12 * w.max(1.0), "w = {w}");
        }
    }

    #[test]
    fn nilpotent_is_a_finite_sum() {
        let t = 3.7;
        let mut a = DMatrix::zeros(4, 4);
        a[(0, 1)] = t;
        a[(1, 2)] = t;
        a[(2, 3)] = t;
        let e = expm(&a).unwrap();
        let a2 = &a * &a;
        let a3 = &a2 * &a;
        let exact = DMatrix::identity(4, 4) + &a + &a2 / 2.0 + &a3 / 6.0;
        assert!(rel_err(&e, &exact) < 1e-14);
    }

    #[test]
    fn random_matrices_match_taylor() {
        let mut seed = 7u64;
        for &scale in &[0.005, 0.1, 0.5, 1.0, 2.0, 3.0] {
            let a = DMatrix::from_fn(5, 5, |_, _| lcg(&mut seed)) * scale;
            let e = expm(&a).unwrap();
            assert!(rel_err(&e, &taylor(&a, 80)) < 1e-13, "scale {scale}");
        }
    }

    #[test]
    fn large_norm_matches_eigendecomposition() {
        // A = V diag(d) V^-1 with real eigenvalues up to +-25: exp(A) = V diag(e^d) V^-1.
        let mut seed = 11u64;
        let v = DMatrix::from_fn(4, 4, |i, j| {
            lcg(&mut seed) * 0.3 + if i == j { 1.0 } else { 0.0 }
        });
        let d = [-25.0, -3.0, 0.5, 12.0];
        let vinv = v.clone().try_inverse().unwrap();
        let a = &v * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&d)) * &vinv;
        let ed: Vec<f64> = d.iter().map(|x: &f64| x.exp()).collect();
        let exact = &v * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(ed)) * &vinv;
        assert!(rel_err(&expm(&a).unwrap(), &exact) < 1e-11);
        // exp(B) exp(-B) = I for a moderately conditioned B.
        let b = &a * 0.25;
        let p = expm(&b).unwrap() * expm(&(-&b)).unwrap();
        assert!((p - DMatrix::identity(4, 4)).amax() < 1e-9);
    }

    #[test]
    fn zoh_of_double_integrator_is_exact() {
        let t = 1e-3;
        let m = 2.5;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / m]);
        let (phi, gamma) = zoh(&a, &b, t).unwrap();
        assert!((phi - DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0])).amax() < 1e-15);
        let g = DMatrix::from_row_slice(2, 1, &[t * t / (2.0 * m), t / m]);
        assert!(rel_err(&gamma, &g) < 1e-14);
    }

    #[test]
    fn zoh_of_first_order_lag() {
        // x' = -a x + u: Phi = e^{-aT}, Gamma = (1 - e^{-aT}) / a.
        let (aa, t) = (40.0, 0.013);
        let (phi, gamma) = zoh(
            &DMatrix::from_element(1, 1, -aa),
            &DMatrix::from_element(1, 1, 1.0),
            t,
        )
        .unwrap();
        assert!((phi[(0, 0)] - (-aa * t).exp()).abs() < 1e-15);
        assert!((gamma[(0, 0)] - (1.0 - (-aa * t).exp()) / aa).abs() < 1e-15);
    }
}
