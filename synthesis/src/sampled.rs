//! Sampled-data stability of the linearised closed loop under a digital controller.
//!
//! Delay model (`delay_samples = d`): the controller samples the state `x_k` at `t_k = k T`
//! and publishes the torque answering it; the plant holds that torque (zero-order hold)
//! over `[t_{k+d}, t_{k+d+1})`. So `x_{k+1} = Phi x_k + Gamma u_k` with
//! `u_k = -[K C] x_{k-d}`. `d = 1` (the default) is the daemon: torque computed from state
//! `k` is applied over the next period. `d = 0` is the ideal, delay-free sample and hold.

use nalgebra::DMatrix;

use crate::eigen::spectral_radius;
use crate::error::SynthesisError;
use crate::expm::zoh;
use crate::pose::{LinearizedPose, PoseModel};

/// `[diag(k), diag(c)]` (n x 2n).
pub(crate) fn gain_matrix(k: &[f64], c: &[f64]) -> DMatrix<f64> {
    let n = k.len();
    let mut g = DMatrix::zeros(n, 2 * n);
    for j in 0..n {
        g[(j, j)] = k[j];
        g[(j, n + j)] = c[j];
    }
    g
}

pub(crate) fn check_gains(n: usize, k: &[f64], c: &[f64]) -> Result<(), SynthesisError> {
    if k.len() != n {
        return Err(SynthesisError::GainLength {
            what: "k",
            got: k.len(),
            expected: n,
        });
    }
    if c.len() != n {
        return Err(SynthesisError::GainLength {
            what: "c",
            got: c.len(),
            expected: n,
        });
    }
    Ok(())
}

/// Zero-order-hold plant of one pose at period `period_s` (s): `(Phi, Gamma)`,
/// dims 2n x 2n and 2n x n.
pub fn plant_zoh(
    model: &PoseModel,
    period_s: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), SynthesisError> {
    zoh(&model.a(), &model.b(), period_s)
}

/// Transition matrix of the sampled closed loop, state `[x_k; u_k; ...; u_{k+d-1}]`
/// (dim 2n + d n): `x_{k+1} = Phi x_k + Gamma u_k`, `u_{k+d} = -[K C] x_k`.
pub fn sampled_closed_loop(
    model: &PoseModel,
    k: &[f64],
    c: &[f64],
    period_s: f64,
    delay_samples: usize,
) -> Result<DMatrix<f64>, SynthesisError> {
    check_gains(model.n, k, c)?;
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(SynthesisError::InvalidSpec {
            field: "period_s",
            value: format!("{period_s}"),
            reason: "must be finite and > 0",
        });
    }
    let (phi, gamma) = plant_zoh(model, period_s)?;
    Ok(closed_loop_from_zoh(&phi, &gamma, k, c, delay_samples))
}

/// [`sampled_closed_loop`] from a precomputed zero-order-hold plant `(Phi, Gamma)`
/// (2n x 2n, 2n x n) and gains `k`, `c` (dim n): dim `2n + d n`.
pub(crate) fn closed_loop_from_zoh(
    phi: &DMatrix<f64>,
    gamma: &DMatrix<f64>,
    k: &[f64],
    c: &[f64],
    delay_samples: usize,
) -> DMatrix<f64> {
    let n = k.len();
    let kbar = gain_matrix(k, c);
    if delay_samples == 0 {
        return phi - gamma * kbar;
    }
    let d = delay_samples;
    let dim = 2 * n + d * n;
    let mut m = DMatrix::zeros(dim, dim);
    m.view_mut((0, 0), (2 * n, 2 * n)).copy_from(phi);
    m.view_mut((0, 2 * n), (2 * n, n)).copy_from(gamma);
    for i in 0..d - 1 {
        let r = 2 * n + i * n;
        for j in 0..n {
            m[(r + j, r + n + j)] = 1.0;
        }
    }
    let last = 2 * n + (d - 1) * n;
    m.view_mut((last, 0), (n, 2 * n)).copy_from(&(-kbar));
    m
}

/// Spectral radius of the sampled closed loop of one model (stable iff `< 1`).
pub fn sampled_spectral_radius_model(
    model: &PoseModel,
    k: &[f64],
    c: &[f64],
    period_s: f64,
    delay_samples: usize,
) -> Result<f64, SynthesisError> {
    spectral_radius(&sampled_closed_loop(model, k, c, period_s, delay_samples)?)
}

/// Spectral radius of the sampled closed loop of `pose` with gains `k`, `c` (dim n) at
/// period `period_s` (s), one sample of delay (the daemon's timing). Stable iff `< 1`.
pub fn sampled_spectral_radius(
    pose: &LinearizedPose,
    k: &[f64],
    c: &[f64],
    period_s: f64,
) -> Result<f64, SynthesisError> {
    let model = PoseModel::new(pose, f64::INFINITY, None)?;
    sampled_spectral_radius_model(&model, k, c, period_s, 1)
}

/// Search range of [`lowest_stable_rate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateSearch {
    /// Lowest rate tried, Hz.
    pub min_hz: f64,
    /// Highest rate tried, Hz (must be stable for a result).
    pub max_hz: f64,
    /// Delay model, samples.
    pub delay_samples: usize,
    /// Log-spaced rates checked from `max_hz` down (stability need not be monotone in the
    /// rate; the answer is the lowest rate above which every checked rate is stable).
    pub grid_points: usize,
    /// Relative width of the final bisection bracket.
    pub rel_tol: f64,
}

impl Default for RateSearch {
    fn default() -> Self {
        Self {
            min_hz: 1.0,
            max_hz: 1e6,
            delay_samples: 1,
            grid_points: 121,
            rel_tol: 1e-4,
        }
    }
}

/// Largest sampled spectral radius over `models` at `rate_hz`.
pub fn worst_sampled_radius(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    rate_hz: f64,
    delay_samples: usize,
) -> Result<f64, SynthesisError> {
    let mut worst: f64 = 0.0;
    for m in models {
        worst = worst.max(sampled_spectral_radius_model(
            m,
            k,
            c,
            1.0 / rate_hz,
            delay_samples,
        )?);
    }
    Ok(worst)
}

/// Lowest control rate (Hz) such that every pose is stable at every grid rate from it up
/// to `search.max_hz`, refined by bisection to `rel_tol`; `None` if unstable at `max_hz`.
/// Returns `min_hz` if everything down to `min_hz` is stable.
pub fn lowest_stable_rate(
    poses: &[LinearizedPose],
    k: &[f64],
    c: &[f64],
    search: &RateSearch,
) -> Result<Option<f64>, SynthesisError> {
    let models = PoseModel::build_all(poses, f64::INFINITY)?;
    lowest_stable_rate_models(&models, k, c, search)
}

/// [`lowest_stable_rate`] on prebuilt models.
pub fn lowest_stable_rate_models(
    models: &[PoseModel],
    k: &[f64],
    c: &[f64],
    search: &RateSearch,
) -> Result<Option<f64>, SynthesisError> {
    if !(search.min_hz > 0.0 && search.max_hz > search.min_hz && search.max_hz.is_finite()) {
        return Err(SynthesisError::InvalidSpec {
            field: "rate search range",
            value: format!("[{}, {}] Hz", search.min_hz, search.max_hz),
            reason: "need 0 < min_hz < max_hz < inf",
        });
    }
    let stable = |f: f64| -> Result<bool, SynthesisError> {
        Ok(worst_sampled_radius(models, k, c, f, search.delay_samples)? < 1.0)
    };
    if !stable(search.max_hz)? {
        return Ok(None);
    }
    let pts = search.grid_points.max(2);
    let (l0, l1) = (search.max_hz.ln(), search.min_hz.ln());
    let mut hi = search.max_hz;
    let mut lo = None;
    for i in 1..pts {
        let f = (l0 + (l1 - l0) * i as f64 / (pts - 1) as f64).exp();
        if stable(f)? {
            hi = f;
        } else {
            lo = Some(f);
            break;
        }
    }
    let Some(mut lo) = lo else {
        return Ok(Some(search.min_hz));
    };
    while hi / lo > 1.0 + search.rel_tol {
        let mid = (hi * lo).sqrt();
        if stable(mid)? {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(Some(hi))
}

/// Largest `w T` for which the critically damped single mass (both continuous poles at
/// `-w`) stays stable when sampled with `delay_samples` of delay: 1 for `d = 0`, the
/// smallest root of `w^3 - 8 w^2 + 22 w - 8` (about 0.4262) for `d = 1`.
pub fn critical_omega_t(delay_samples: usize) -> Result<f64, SynthesisError> {
    let model = PoseModel {
        name: "unit mass".into(),
        n: 1,
        m: 1,
        lambda_inv: DMatrix::from_element(1, 1, 1.0),
        lambda_inv_g: DMatrix::from_element(1, 1, 1.0),
        h: DMatrix::from_element(1, 1, 1.0),
        cond_j_c: 1.0,
    };
    let stable = |w: f64| -> Result<bool, SynthesisError> {
        Ok(sampled_spectral_radius_model(&model, &[w * w], &[2.0 * w], 1.0, delay_samples)? < 1.0)
    };
    let (mut lo, mut hi) = (1e-6, 4.0);
    if !stable(lo)? || stable(hi)? {
        return Err(SynthesisError::Numerical(format!(
            "critical pole product for delay {delay_samples} not bracketed by [{lo}, {hi}]"
        )));
    }
    while hi - lo > 1e-12 {
        let mid = 0.5 * (lo + hi);
        if stable(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// Safety factor applied to [`critical_omega_t`] by [`alpha_for_rate`].
pub const ALPHA_SAFETY: f64 = 0.9;

/// Pole-region bound `alpha` (1/s) for a control rate (Hz):
/// `alpha = ALPHA_SAFETY * critical_omega_t(d) * rate` (about `0.38 * rate` for
/// `d = 1`). Exact for single masses with real poles; a heuristic for coupled modes,
/// which the sampled-data certificate then checks.
pub fn alpha_for_rate(rate_hz: f64, delay_samples: usize) -> Result<f64, SynthesisError> {
    Ok(ALPHA_SAFETY * critical_omega_t(delay_samples)? * rate_hz)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn one_dof(mass: f64) -> PoseModel {
        PoseModel {
            name: "1dof".into(),
            n: 1,
            m: 1,
            lambda_inv: DMatrix::from_element(1, 1, 1.0 / mass),
            lambda_inv_g: DMatrix::from_element(1, 1, 1.0 / mass),
            h: DMatrix::from_element(1, 1, 1.0),
            cond_j_c: 1.0,
        }
    }

    /// Roots of a monic cubic by Durand–Kerner (independent of the eigenvalue code).
    fn cubic_roots(c2: f64, c1: f64, c0: f64) -> [nalgebra::Complex<f64>; 3] {
        use nalgebra::Complex;
        let p = |z: Complex<f64>| ((z + c2) * z + c1) * z + c0;
        let mut z = [
            Complex::new(1.0, 0.0),
            Complex::new(0.4, 0.9),
            Complex::new(0.4, 0.9) * Complex::new(0.4, 0.9),
        ];
        for _ in 0..500 {
            for i in 0..3 {
                let mut d = Complex::new(1.0, 0.0);
                for j in 0..3 {
                    if j != i {
                        d *= z[i] - z[j];
                    }
                }
                z[i] -= p(z[i]) / d;
            }
        }
        z
    }

    #[test]
    fn one_dof_delayed_loop_matches_characteristic_polynomial() {
        // m x'' = u, u_k = -(k x_{k-1} + c v_{k-1}), ZOH at T:
        // z (z - 1)^2 + a (z + 1) + b (z - 1) = 0, a = k T^2 / (2 m), b = c T / m.
        for &(m, k, c, t) in &[
            (1.0, 1e4, 50.0, 1e-3),
            (0.3, 2e5, 40.0, 1e-3),
            (2.0, 100.0, 1.0, 0.01),
            (1.0, 3e5, 600.0, 1e-3),
        ] {
            let a = k * t * t / (2.0 * m);
            let b = c * t / m;
            let roots = cubic_roots(-2.0, 1.0 + a + b, a - b);
            let exact = roots.iter().map(|z| z.norm()).fold(0.0, f64::max);
            let rho = sampled_spectral_radius_model(&one_dof(m), &[k], &[c], t, 1).unwrap();
            assert!((rho - exact).abs() < 1e-9, "{rho} vs {exact}");
        }
    }

    #[test]
    fn one_dof_undelayed_loop_matches_characteristic_polynomial() {
        // (z - 1)^2 + a (z + 1) + b (z - 1) = 0.
        let (m, k, c, t) = (0.5, 4e4, 30.0, 1e-3);
        let a = k * t * t / (2.0 * m);
        let b = c * t / m;
        let (p1, p0) = (a + b - 2.0, 1.0 + a - b);
        let disc: nalgebra::Complex<f64> = nalgebra::Complex::new(p1 * p1 - 4.0 * p0, 0.0).sqrt();
        let r1: nalgebra::Complex<f64> = (disc - p1) / 2.0;
        let r2: nalgebra::Complex<f64> = (-disc - p1) / 2.0;
        let exact = r1.norm().max(r2.norm());
        let rho = sampled_spectral_radius_model(&one_dof(m), &[k], &[c], t, 0).unwrap();
        assert!((rho - exact).abs() < 1e-12);
    }

    #[test]
    fn two_sample_delay_matches_quartic_via_one_step_shift() {
        // With d = 2 the characteristic polynomial is z^2 (z - 1)^2 + a (z + 1) + b (z - 1);
        // check that its roots are eigenvalues: det(zI - M) = 0 at each numeric root is hard,
        // so check the sampled matrix satisfies the polynomial identity p(M) = 0 instead.
        let (m, k, c, t) = (1.0, 2e4, 80.0, 1e-3);
        let a = k * t * t / (2.0 * m);
        let b = c * t / m;
        let mm = sampled_closed_loop(&one_dof(m), &[k], &[c], t, 2).unwrap();
        let id = DMatrix::identity(4, 4);
        let mm2 = &mm * &mm;
        let p = &mm2 * (&mm - &id) * (&mm - &id) + (&mm + &id) * a + (&mm - &id) * b;
        assert!(p.amax() < 1e-12, "p(M) = {}", p.amax());
    }

    #[test]
    fn critical_products_match_jury_boundaries() {
        assert!((critical_omega_t(0).unwrap() - 1.0).abs() < 1e-9);
        // Smallest root of w^3 - 8 w^2 + 22 w - 8 by Newton from 0.4.
        let mut w: f64 = 0.4;
        for _ in 0..50 {
            w -= (((w - 8.0) * w + 22.0) * w - 8.0) / ((3.0 * w - 16.0) * w + 22.0);
        }
        assert!((critical_omega_t(1).unwrap() - w).abs() < 1e-9, "{w}");
        assert!(critical_omega_t(2).unwrap() < w);
    }

    #[test]
    fn lowest_stable_rate_brackets_the_boundary() {
        let model = one_dof(1.0);
        let (k, c) = ([4e4], [300.0]);
        let search = RateSearch::default();
        let f = lowest_stable_rate_models(std::slice::from_ref(&model), &k, &c, &search)
            .unwrap()
            .unwrap();
        let rho = |f: f64| sampled_spectral_radius_model(&model, &k, &c, 1.0 / f, 1).unwrap();
        assert!(rho(f) < 1.0);
        assert!(rho(f * (1.0 - 2.0 * search.rel_tol)) >= 1.0);
        for i in 0..50 {
            let g = f * (search.max_hz / f).powf(i as f64 / 49.0);
            assert!(rho(g) < 1.0, "unstable at {g} Hz above the reported {f} Hz");
        }
    }
}
