//! Interval estimates and paired tests for success rates: Wilson score intervals,
//! the exact McNemar test, and percentile bootstrap intervals of a mean.

use crate::rng::Rng;

/// z for a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of `k` successes in `n` trials; (0, 1) when n = 0.
pub fn wilson(k: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// ln C(n, k).
fn ln_choose(n: u64, k: u64) -> f64 {
    ln_factorial(n) - ln_factorial(k) - ln_factorial(n - k)
}

fn ln_factorial(n: u64) -> f64 {
    (2..=n).map(|i| (i as f64).ln()).sum()
}

/// Exact two-sided McNemar p-value from the discordant pair counts: `b` pairs where
/// only the first arm succeeded, `c` where only the second did. Under H0 the smaller
/// count is Binomial(b + c, 1/2); p = min(1, 2 P(X <= min(b, c))). 1 when b + c = 0.
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let lo = b.min(c);
    let ln_half_n = n as f64 * 0.5f64.ln();
    let tail: f64 = (0..=lo).map(|i| (ln_choose(n, i) + ln_half_n).exp()).sum();
    (2.0 * tail).min(1.0)
}

/// Percentile bootstrap 95% interval of the mean of `values` (resampling with
/// replacement, `n_boot` resamples, seeded).
pub fn bootstrap_mean_ci(values: &[f64], n_boot: usize, seed: u64) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = Rng::new(seed);
    let n = values.len();
    let mut means: Vec<f64> = (0..n_boot.max(1))
        .map(|_| (0..n).map(|_| values[(rng.uniform() * n as f64) as usize % n]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    (at(0.025), at(0.975))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_reference_values() {
        // Reference values (statsmodels proportion_confint(method="wilson")).
        let (lo, hi) = wilson(8, 10, Z95);
        assert!((lo - 0.4901625).abs() < 1e-6 && (hi - 0.9433178).abs() < 1e-6, "{lo} {hi}");
        let (lo, hi) = wilson(0, 20, Z95);
        assert!(lo == 0.0 && (hi - 0.1611252).abs() < 1e-6, "{hi}");
        assert_eq!(wilson(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn mcnemar_exact_matches_the_binomial() {
        // b = 1, c = 6: 2 * (1 + 7) / 128 = 0.125.
        assert!((mcnemar_exact(1, 6) - 0.125).abs() < 1e-12);
        assert!((mcnemar_exact(6, 1) - 0.125).abs() < 1e-12);
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact(5, 5), 1.0);
        // b = 0, c = 10: 2 / 1024.
        assert!((mcnemar_exact(0, 10) - 2.0 / 1024.0).abs() < 1e-15);
    }

    #[test]
    fn bootstrap_brackets_the_mean() {
        let v: Vec<f64> = (0..200).map(|i| (i % 5) as f64).collect();
        let (lo, hi) = bootstrap_mean_ci(&v, 2000, 1);
        assert!(lo < 2.0 && 2.0 < hi && hi - lo < 0.6, "{lo} {hi}");
        assert_eq!(bootstrap_mean_ci(&v, 500, 3), bootstrap_mean_ci(&v, 500, 3));
        assert_eq!(bootstrap_mean_ci(&[1.0; 10], 100, 0), (1.0, 1.0));
    }
}
