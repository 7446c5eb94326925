//! Deterministic synthetic design problems (tests, benchmarks): random SPD inertias and
//! well-conditioned Jacobians around a common base pose.

use nalgebra::DMatrix;

use crate::pose::LinearizedPose;

/// SplitMix64 generator: small, deterministic, dependency-free.
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// Generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next raw 64-bit value.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[-1, 1)`.
    pub fn symmetric(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    /// `rows x cols` matrix with entries uniform in `[-scale, scale)`.
    pub fn matrix(&mut self, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| self.symmetric() * scale)
    }
}

/// `count` poses with `n` spring-dampers and `m` exogenous outputs: a random base pose
/// (`M_e = R R^T / n + 0.2 I` kg, `J_c = I + 0.3 U`, `J_d = 0.7 U`, `U` uniform in
/// `[-1, 1)`) plus a 10 % random perturbation per pose. Same seed, same poses.
pub fn random_poses(n: usize, m: usize, count: usize, seed: u64) -> Vec<LinearizedPose> {
    let mut rng = SplitMix::new(seed);
    let r = rng.matrix(n, n, 1.0);
    let m_base = &r * r.transpose() / n as f64 + DMatrix::identity(n, n) * 0.2;
    let jc_base = DMatrix::identity(n, n) + rng.matrix(n, n, 0.3);
    let jd_base = rng.matrix(m, n, 0.7);
    (0..count)
        .map(|i| {
            let dm = rng.matrix(n, n, 0.1);
            let m_e = &m_base + (&dm * dm.transpose()) * 0.1;
            let m_e = (&m_e + m_e.transpose()) * 0.5;
            LinearizedPose {
                name: format!("pose{i}"),
                m_e,
                j_c: &jc_base + rng.matrix(n, n, 0.03),
                j_d: &jd_base + rng.matrix(m, n, 0.07),
            }
        })
        .collect()
}

/// Poses of [`random_poses`] (n springs) extended by a light virtual slider of mass
/// `slider_mass` (kg) that the exogenous outputs do not see: `M_e = blkdiag(M, m_s)`,
/// `J_c = R blkdiag(J_c, 1)` with `R` a 45° rotation of the last robot spring and the slider
/// spring, so both springs (n + 1 in all) act on the slider and on the robot, like the
/// prismatic extension's world-frame RCM springs. The light slider makes the damping of those
/// springs fast; used to test sampling-aware designs.
pub fn light_slider_poses(
    n: usize,
    m: usize,
    count: usize,
    seed: u64,
    slider_mass: f64,
) -> Vec<LinearizedPose> {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let mut rot = DMatrix::identity(n + 1, n + 1);
    rot[(n - 1, n - 1)] = s;
    rot[(n - 1, n)] = s;
    rot[(n, n - 1)] = -s;
    rot[(n, n)] = s;
    random_poses(n, m, count, seed)
        .into_iter()
        .map(|p| {
            let mut m_e = DMatrix::zeros(n + 1, n + 1);
            m_e.view_mut((0, 0), (n, n)).copy_from(&p.m_e);
            m_e[(n, n)] = slider_mass;
            let mut j_c = DMatrix::zeros(n + 1, n + 1);
            j_c.view_mut((0, 0), (n, n)).copy_from(&p.j_c);
            j_c[(n, n)] = 1.0;
            let mut j_d = DMatrix::zeros(m, n + 1);
            j_d.view_mut((0, 0), (m, n)).copy_from(&p.j_d);
            LinearizedPose {
                name: p.name,
                m_e,
                j_c: &rot * j_c,
                j_d,
            }
        })
        .collect()
}
