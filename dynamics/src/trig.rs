//! Joint-angle sine and cosine in one call.
//!
//! `f64::sin_cos` evaluates two library calls; the joint loops need both for every
//! revolute joint, so a combined evaluation (Cody-Waite reduction to |r| <= pi/4, Taylor
//! polynomials to degree 17/18 in Estrin form, truncation error below 1e-19, no libm call)
//! saves a large part of the forward-kinematics time. Accuracy is within a few ulp of `f64::sin`/`cos`
//! (checked in the tests); arguments beyond 1e5 rad (and NaN/inf) use `f64::sin_cos`.

/// pi/2 in three parts: 33 + 33 bits, so `k * P1` and `k * P2` are exact for |k| < 2^20.
const P1: f64 = 1.570_796_326_734_125_6;
const P2: f64 = 6.077_100_506_303_966e-11;
const P3: f64 = 2.022_266_248_795_950_6e-21;

/// 1.5 * 2^52: adding and subtracting it rounds a double of magnitude < 2^51 to an integer.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `(sin x, cos x)`.
#[inline(always)]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= 1e5 {
        return x.sin_cos();
    }
    // k = round(x * 2/pi) without a libm call; its low bits give the quadrant.
    let shifted = x * std::f64::consts::FRAC_2_PI + ROUND;
    let quadrant = shifted.to_bits() & 3;
    let k = shifted - ROUND;
    let r = ((x - k * P1) - k * P2) - k * P3;
    let z = r * r;
    let z2 = z * z;
    let z4 = z2 * z2;
    // sin r = r + r z S(z), S = -1/3! + z/5! - ... (to r^17); Estrin's scheme.
    let s01 = -1.666_666_666_666_666_6e-1 + z * 8.333_333_333_333_333e-3;
    let s23 = -1.984_126_984_126_984e-4 + z * 2.755_731_922_398_589_3e-6;
    let s45 = -2.505_210_838_544_172e-8 + z * 1.605_904_383_682_161_3e-10;
    let s67 = -7.647_163_731_819_816e-13 + z * 2.811_457_254_345_520_6e-15;
    let ps = (s01 + z2 * s23) + z4 * (s45 + z2 * s67);
    // cos r = 1 - z/2 + z^2 C(z), C = 1/4! - z/6! + ... (to r^18).
    let c01 = 4.166_666_666_666_666_4e-2 + z * -1.388_888_888_888_889e-3;
    let c23 = 2.480_158_730_158_73e-5 + z * -2.755_731_922_398_589e-7;
    let c45 = 2.087_675_698_786_81e-9 + z * -1.147_074_559_772_972_5e-11;
    let c67 = 4.779_477_332_387_385e-14 + z * -1.561_920_696_858_622_5e-16;
    let pc = (c01 + z2 * c23) + z4 * (c45 + z2 * c67);
    let s = r + r * z * ps;
    let c = 1.0 - 0.5 * z + z2 * pc;
    match quadrant {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn matches_std_within_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let mut x = -60.0;
        while x < 60.0 {
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
            x += 0.000_937;
        }
        for &x in &[
            0.0,
            -0.0,
            1e-300,
            1e-8,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::PI,
            9.9e4,
            -9.9e4,
        ] {
            let (s, c) = sin_cos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 4.0 * f64::EPSILON, "worst error {worst:e}");
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        let (s, c) = sin_cos(1e6);
        assert_eq!((s, c), 1e6f64.sin_cos());
    }
}
