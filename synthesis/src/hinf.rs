//! H-infinity norm of `G(s) = C (sI - A)^-1 B` (no feedthrough): Hamiltonian level-set
//! iteration (Boyd–Balakrishnan, Bruinsma–Steinbuch) with every lower bound verified by a
//! direct evaluation of `sigma_max(G(jw))`; plus a plain frequency sweep for cross-checks.

use nalgebra::{Complex, DMatrix};

use crate::eigen::eigenvalues;
use crate::error::SynthesisError;

/// Result of [`hinf_norm`]: `lower <= ||G||_inf <= upper` (up to the rounding of one
/// Hamiltonian eigenvalue computation), attained near `peak_rad_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// Largest `sigma_max(G(jw))` actually evaluated.
    pub lower: f64,
    /// Level at which the Hamiltonian had no imaginary-axis eigenvalue (the certified value).
    pub upper: f64,
    /// Frequency of `lower`, rad/s.
    pub peak_rad_s: f64,
    /// Hamiltonian eigenvalue problems solved.
    pub iterations: usize,
}

fn check_dims(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<(), SynthesisError> {
    let n = a.nrows();
    if a.ncols() != n || b.nrows() != n || c.ncols() != n {
        return Err(SynthesisError::Numerical(format!(
            "state-space shapes do not match: A {}x{}, B {}x{}, C {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols(),
            c.nrows(),
            c.ncols()
        )));
    }
    Ok(())
}

/// Largest singular value of `G(jw) = C (jw I - A)^-1 B`; `w` in rad/s.
pub fn sigma_max_at(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: f64,
) -> Result<f64, SynthesisError> {
    check_dims(a, b, c)?;
    let n = a.nrows();
    let m = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(-a[(i, j)], if i == j { w } else { 0.0 })
    });
    let bc = b.map(|v| Complex::new(v, 0.0));
    let x = m
        .lu()
        .solve(&bc)
        .ok_or_else(|| SynthesisError::Numerical(format!("jwI - A singular at w = {w} rad/s")))?;
    let g = c.map(|v| Complex::new(v, 0.0)) * x;
    let s = g.svd(false, false).singular_values.max();
    if !s.is_finite() {
        return Err(SynthesisError::Numerical(format!(
            "non-finite frequency response at w = {w} rad/s"
        )));
    }
    Ok(s)
}

/// Peak of `sigma_max(G(jw))` over the given frequencies (rad/s): `(peak, w_peak)`.
pub fn peak_gain_sweep(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    omegas: &[f64],
) -> Result<(f64, f64), SynthesisError> {
    let mut best = (0.0, 0.0);
    for &w in omegas {
        let s = sigma_max_at(a, b, c, w)?;
        if s > best.0 {
            best = (s, w);
        }
    }
    Ok(best)
}

/// `count` logarithmically spaced frequencies from `lo` to `hi` (rad/s), plus `0`.
pub fn log_grid(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let mut v = vec![0.0];
    let (l0, l1) = (lo.ln(), hi.ln());
    let steps = count.max(2) - 1;
    v.extend((0..=steps).map(|i| (l0 + (l1 - l0) * i as f64 / steps as f64).exp()));
    v
}

/// H-infinity norm with default relative accuracy `1e-6`; see [`hinf_norm_tol`].
pub fn hinf_norm(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> Result<HinfNorm, SynthesisError> {
    hinf_norm_tol(a, b, c, 1e-6)
}

/// H-infinity norm of `(A, B, C, D = 0)` to relative accuracy `rtol`. Infinite (both
/// bounds) if `A` is not Hurwitz. For `gamma > 0` the Hamiltonian
/// `[[A, B B^T / gamma^2], [-C^T C, -A^T]]` has an eigenvalue `jw` iff `gamma` is a
/// singular value of `G(jw)`; levels are raised to verified `sigma_max` values at the
/// candidate frequencies and their midpoints until a level shows no crossing.
pub fn hinf_norm_tol(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    rtol: f64,
) -> Result<HinfNorm, SynthesisError> {
    check_dims(a, b, c)?;
    let n = a.nrows();
    let infinite = HinfNorm {
        lower: f64::INFINITY,
        upper: f64::INFINITY,
        peak_rad_s: 0.0,
        iterations: 0,
    };
    if n == 0 || b.ncols() == 0 || c.nrows() == 0 {
        return Ok(HinfNorm {
            lower: 0.0,
            upper: 0.0,
            peak_rad_s: 0.0,
            iterations: 0,
        });
    }
    let ev_a = eigenvalues(a)?;
    if ev_a.iter().any(|z| z.re >= 0.0) {
        return Ok(infinite);
    }
    // Initial lower bound: DC and the natural frequencies of A.
    let mut lo = 0.0;
    let mut w_lo = 0.0;
    let mut trial = vec![0.0];
    trial.extend(ev_a.iter().flat_map(|z| [z.norm(), z.im.abs()]));
    for w in trial {
        let s = sigma_max_at(a, b, c, w)?;
        if s > lo {
            lo = s;
            w_lo = w;
        }
    }
    if lo == 0.0 {
        return Ok(HinfNorm {
            lower: 0.0,
            upper: 0.0,
            peak_rad_s: 0.0,
            iterations: 0,
        });
    }
    let bbt = b * b.transpose();
    let ctc = c.transpose() * c;
    let at = a.transpose();
    let mut ham = DMatrix::zeros(2 * n, 2 * n);
    ham.view_mut((0, 0), (n, n)).copy_from(a);
    ham.view_mut((n, 0), (n, n)).copy_from(&(-&ctc));
    ham.view_mut((n, n), (n, n)).copy_from(&(-&at));
    for it in 1..=200 {
        let gamma = lo * (1.0 + 2.0 * rtol);
        ham.view_mut((0, n), (n, n))
            .copy_from(&(&bbt / (gamma * gamma)));
        let ev = eigenvalues(&ham)?;
        let scale = ev.iter().map(|z| z.norm()).fold(0.0, f64::max);
        // Generous filter: spurious candidates are rejected by the evaluation below.
        let mut cands: Vec<f64> = ev
            .iter()
            .filter(|z| z.re.abs() <= 1e-6 * z.norm() + 1e-9 * scale)
            .map(|z| z.im.abs())
            .collect();
        cands.sort_by(f64::total_cmp);
        cands.dedup_by(|x, y| (*x - *y).abs() <= 1e-12 * y.abs().max(1.0));
        let mut best = (0.0, 0.0);
        let mut probe = cands.clone();
        probe.extend(cands.windows(2).map(|p| 0.5 * (p[0] + p[1])));
        for w in probe {
            let s = sigma_max_at(a, b, c, w)?;
            if s > best.0 {
                best = (s, w);
            }
        }
        if best.0 > lo {
            lo = best.0;
            w_lo = best.1;
        }
        if best.0 < gamma {
            return Ok(HinfNorm {
                lower: lo,
                upper: gamma.max(lo),
                peak_rad_s: w_lo,
                iterations: it,
            });
        }
    }
    Err(SynthesisError::Numerical(
        "H-infinity level-set iteration did not converge in 200 steps".into(),
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Closed form peak of |1/(m s^2 + c s + k)| over s = jw.
    fn msd_peak(m: f64, c: f64, k: f64) -> (f64, f64) {
        // |D(jw)|^2 = (k - m w^2)^2 + c^2 w^2, minimised at w^2 = (2 m k - c^2) / (2 m^2).
        let w2 = (2.0 * m * k - c * c) / (2.0 * m * m);
        if w2 <= 0.0 {
            (1.0 / k, 0.0)
        } else {
            let d2 = (k - m * w2).powi(2) + c * c * w2;
            (1.0 / d2.sqrt(), w2.sqrt())
        }
    }

    fn msd(m: f64, c: f64, k: f64, w1: f64) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -k / m, -c / m]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / m]),
            DMatrix::from_row_slice(1, 2, &[w1, 0.0]),
        )
    }

    #[test]
    fn mass_spring_damper_matches_closed_form() {
        // Lightly damped, moderately damped, overdamped (peak at DC), stiff.
        for &(m, c, k, w1) in &[
            (1.0, 0.02, 100.0, 20.0),
            (2.5, 3.0, 400.0, 20.0),
            (0.3, 50.0, 10.0, 1.0),
            (0.1, 0.5, 1e5, 100.0),
        ] {
            let (a, b, cc) = msd(m, c, k, w1);
            let (peak, w_peak) = msd_peak(m, c, k);
            let exact = w1 * peak;
            let h = hinf_norm(&a, &b, &cc).unwrap();
            assert!(h.lower <= h.upper);
            assert!(
                (h.upper - exact).abs() <= 3e-6 * exact,
                "Hamiltonian {} vs exact {exact} for {m} {c} {k}",
                h.upper
            );
            assert!(h.lower <= exact * (1.0 + 1e-12));
            // Dense sweep around the known peak frequency.
            let wn = (k / m).sqrt();
            let mut grid = log_grid(wn * 1e-3, wn * 1e3, 4000);
            grid.push(w_peak);
            let (sweep, _) = peak_gain_sweep(&a, &b, &cc, &grid).unwrap();
            assert!(
                (sweep - exact).abs() <= 1e-9 * exact,
                "sweep {sweep} vs {exact}"
            );
        }
    }

    #[test]
    fn unstable_system_has_infinite_norm() {
        let (a, b, c) = msd(1.0, -0.1, 10.0, 1.0);
        assert!(hinf_norm(&a, &b, &c).unwrap().upper.is_infinite());
    }

    #[test]
    fn two_resonances_find_the_higher_peak() {
        // Block-diagonal: two mass-spring-dampers driven by the same input, outputs summed
        // separately (2 outputs): the norm is the larger of the two single peaks only if the
        // resonances are far apart; compare with a fine sweep.
        let mut a = DMatrix::zeros(4, 4);
        let (a1, _, _) = msd(1.0, 0.05, 1.0, 1.0);
        let (a2, _, _) = msd(1.0, 0.2, 900.0, 1.0);
        a.view_mut((0, 0), (2, 2)).copy_from(&a1);
        a.view_mut((2, 2), (2, 2)).copy_from(&a2);
        let b = DMatrix::from_row_slice(4, 1, &[0.0, 1.0, 0.0, 1.0]);
        let c = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 300.0, 0.0]);
        let h = hinf_norm(&a, &b, &c).unwrap();
        let (sweep, _) = peak_gain_sweep(&a, &b, &c, &log_grid(1e-2, 1e3, 200_000)).unwrap();
        assert!(sweep <= h.upper * (1.0 + 1e-9));
        assert!(
            (h.upper - sweep).abs() <= 1e-5 * sweep,
            "{} vs {sweep}",
            h.upper
        );
    }
}
