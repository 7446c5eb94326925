//! Order statistics of measured distributions.

use serde::Serialize;

/// Min, percentiles and max of one distribution (same unit as the samples).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    /// Samples.
    pub count: usize,
    /// Smallest.
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
}

/// The `p`-quantile (0..=1) of sorted `v` by the nearest-rank method; NaN if empty.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

impl Distribution {
    /// Statistics of the finite values of `v` (`None` if there are none).
    pub fn of(v: &[f64]) -> Option<Self> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        Some(Distribution {
            count: s.len(),
            min: s[0],
            p50: quantile(&s, 0.5),
            p90: quantile(&s, 0.9),
            p99: quantile(&s, 0.99),
            p999: quantile(&s, 0.999),
            max: s[s.len() - 1],
            mean: s.iter().sum::<f64>() / s.len() as f64,
        })
    }

    /// `min p50 p90 p99 p99.9 max` with one decimal.
    pub fn row(&self) -> String {
        format!(
            "{:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            self.min, self.p50, self.p90, self.p99, self.p999, self.max
        )
    }
}

/// Root mean square of the finite values (NaN if none).
pub fn rms(v: &[f64]) -> f64 {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if f.is_empty() {
        return f64::NAN;
    }
    (f.iter().map(|x| x * x).sum::<f64>() / f.len() as f64).sqrt()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_one_to_thousand() {
        // 1..=1000 shuffled: the p-quantile by nearest rank is ceil(p * 1000).
        let mut v: Vec<f64> = (1..=1000).map(f64::from).collect();
        v.reverse();
        v.swap(3, 700);
        let d = Distribution::of(&v).unwrap();
        assert_eq!((d.min, d.max, d.count), (1.0, 1000.0, 1000));
        assert_eq!((d.p50, d.p90, d.p99, d.p999), (500.0, 900.0, 990.0, 999.0));
        assert!((d.mean - 500.5).abs() < 1e-12);
        assert!(Distribution::of(&[f64::NAN]).is_none());
        assert_eq!(quantile(&[7.0], 0.999), 7.0);
        assert!((rms(&[3.0, -4.0, f64::NAN]) - (12.5f64).sqrt()).abs() < 1e-12);
    }
}
