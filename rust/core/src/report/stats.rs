//! Interval estimates and tests for success rates and chain lengths: Wilson score
//! intervals, the exact McNemar and Fisher tests, Welch's z-test, and percentile
//! bootstrap intervals of a mean. The tables and the nightly trend both use these, so
//! each test exists once.

use crate::error::{check_finite, Error, Result};
use crate::rng::Rng;

/// z for a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Bootstrap resamples of the chain tables (and the bindings' default).
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Seed of a bootstrap interval when the caller has no reason to pick one.
pub const BOOTSTRAP_SEED: u64 = 0;

/// Relative tolerance under which two tables count as equally likely in
/// [`fisher_exact`]: floats would otherwise split exact ties (R and SciPy use 1e-7).
const FISHER_TIE_TOLERANCE: f64 = 1e-7;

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

/// Two-sided Fisher exact p of `k1` successes in `n1` trials against `k2` in `n2`: the
/// probability, under the hypergeometric law of the tables with the observed margins, of
/// the tables no more likely than the observed one (ties within a relative 1e-7
/// included). 1 when there are no trials.
///
/// The weights are built in log space from the ratio of neighbouring tables,
/// w(x+1) / w(x) = (k - x)(n1 - x) / ((x + 1)(n - k - n1 + x + 1)), so no factorial is
/// formed and n up to 10^5 and beyond loses no more than ~1e-10 relative.
pub fn fisher_exact(k1: u64, n1: u64, k2: u64, n2: u64) -> Result<f64> {
    for (k, n, which) in [(k1, n1, "1"), (k2, n2, "2")] {
        if k > n {
            return Err(Error::config(format!("fisher_exact: k{which} = {k} successes exceed n{which} = {n} trials")));
        }
    }
    let (n, k) = (n1 + n2, k1 + k2);
    if n == 0 {
        return Ok(1.0);
    }
    // Support of the first arm's successes x given the margins.
    let (lo, hi) = ((n1 + k).saturating_sub(n), n1.min(k));
    let mut ln_w = Vec::with_capacity((hi - lo + 1) as usize);
    let mut acc = 0.0;
    ln_w.push(acc);
    for x in lo..hi {
        let up = (k - x) as f64 * (n1 - x) as f64;
        let down = (x + 1) as f64 * ((n + x + 1) - (k + n1)) as f64;
        acc += (up / down).ln();
        ln_w.push(acc);
    }
    let observed = ln_w[(k1 - lo) as usize] + FISHER_TIE_TOLERANCE.ln_1p();
    let top = ln_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (mut total, mut tail) = (0.0, 0.0);
    for &l in &ln_w {
        let w = (l - top).exp();
        total += w;
        if l <= observed {
            tail += w;
        }
    }
    Ok((tail / total).min(1.0))
}

/// Two-sided p of Welch's z-test on the means of `a` and `b` (normal approximation of
/// the difference over its unpooled standard error). 1 when either sample has fewer
/// than 2 values. When both variances are 0 the test is degenerate: equal means give 1
/// (no evidence of a difference), different means 0 (a difference with no noise).
pub fn welch_z_p(a: &[f64], b: &[f64]) -> Result<f64> {
    check_finite("a", a)?;
    check_finite("b", b)?;
    if a.len() < 2 || b.len() < 2 {
        return Ok(1.0);
    }
    let moments = |v: &[f64]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        (m, v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0) / n)
    };
    let ((ma, va), (mb, vb)) = (moments(a), moments(b));
    let se = (va + vb).sqrt();
    if se == 0.0 {
        return Ok(if ma == mb { 1.0 } else { 0.0 });
    }
    Ok(erfc((ma - mb).abs() / se / std::f64::consts::SQRT_2))
}

/// The complementary error function, relative error below ~1e-13 over the range where
/// it is a normal double (|x| < 26.5): the power series of erf (all terms positive) for
/// |x| < 2, the continued fraction of erfc (modified Lentz) beyond.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x > 27.5 {
        // exp(-x^2) underflows; also keeps infinity out of the continued fraction.
        return 0.0;
    }
    let pi = std::f64::consts::PI;
    if x < 2.0 {
        // erf(x) = 2/sqrt(pi) exp(-x^2) sum_n 2^n x^(2n+1) / (1 3 5 ... (2n+1)).
        let (x2, mut term, mut sum) = (x * x, x, x);
        for n in 1..200 {
            term *= 2.0 * x2 / (2 * n + 1) as f64;
            sum += term;
            if term < sum * 1e-17 {
                break;
            }
        }
        return 1.0 - 2.0 / pi.sqrt() * (-x2).exp() * sum;
    }
    // erfc(x) = exp(-x^2) / sqrt(pi) / (x + (1/2) / (x + 1 / (x + (3/2) / (x + ...)))).
    let tiny = 1e-300;
    let (mut f, mut c, mut d) = (x, x, 0.0);
    for n in 1..500 {
        let a = n as f64 / 2.0;
        d = x + a * d;
        d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
        c = x + a / c;
        if c.abs() < tiny {
            c = tiny;
        }
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x * x).exp() / pi.sqrt() / f
}

/// Percentile bootstrap 95% interval of the mean of `values` (resampling with
/// replacement, `n_boot` resamples, seeded); (NaN, NaN) when `values` is empty.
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

    fn close(got: f64, want: f64, rel: f64) -> bool {
        (got - want).abs() <= rel * want.abs()
    }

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
    fn fisher_matches_reference_values() {
        // scipy.stats.fisher_exact(...).pvalue (SciPy 1.17).
        let cases = [
            ((9, 10, 2, 10), 0.005477494641581328),
            ((3, 7, 5, 7), 0.592074592074592),
            ((10, 10, 0, 10), 1.082508822446903e-05),
            ((0, 5, 5, 5), 0.007936507936507938),
            ((50_000, 100_000, 50_500, 100_000), 0.02563959662539231),
            ((31, 100_000, 12, 100_000), 0.005396708628509561),
        ];
        for ((k1, n1, k2, n2), want) in cases {
            let p = fisher_exact(k1, n1, k2, n2).unwrap();
            assert!(close(p, want, 1e-9), "{k1}/{n1} vs {k2}/{n2}: {p} vs {want}");
        }
        assert!((fisher_exact(9, 10, 2, 10).unwrap() - 0.005477).abs() < 1e-6);
    }

    #[test]
    fn fisher_edge_cases_and_symmetry() {
        assert_eq!(fisher_exact(0, 0, 0, 0).unwrap(), 1.0);
        assert_eq!(fisher_exact(0, 3, 0, 0).unwrap(), 1.0);
        // Identical arms: every other table is less likely, ties included.
        assert_eq!(fisher_exact(1, 2, 1, 2).unwrap(), 1.0);
        assert_eq!(fisher_exact(40_000, 100_000, 40_000, 100_000).unwrap(), 1.0);
        for (k1, n1, k2, n2) in [(3, 9, 7, 12), (0, 4, 4, 4), (17, 40, 3, 25)] {
            let p = fisher_exact(k1, n1, k2, n2).unwrap();
            assert!(close(fisher_exact(k2, n2, k1, n1).unwrap(), p, 1e-12));
            assert!(close(fisher_exact(n1 - k1, n1, n2 - k2, n2).unwrap(), p, 1e-12));
        }
        assert!(matches!(fisher_exact(11, 10, 2, 10), Err(Error::Config(m)) if m.contains("k1")));
        assert!(matches!(fisher_exact(1, 10, 3, 2), Err(Error::Config(m)) if m.contains("k2")));
    }

    #[test]
    fn erfc_matches_reference_values() {
        // Python's math.erfc (correctly rounded to within an ulp or so).
        let cases = [
            (0.0, 1.0),
            (0.1, 0.8875370839817152),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028513),
            (1.5, 0.033894853524689274),
            (2.0, 0.004677734981047265),
            (2.5, 0.0004069520174449589),
            (3.0, 2.2090496998585438e-05),
            (4.0, 1.541725790028002e-08),
            (5.0, 1.5374597944280351e-12),
            (6.0, 2.1519736712498916e-17),
            (10.0, 2.088487583762545e-45),
            (20.0, 5.3958656116079005e-176),
            (26.0, 5.663192408856143e-296),
            (-0.5, 1.5204998778130465),
            (-2.0, 1.9953222650189528),
        ];
        for (x, want) in cases {
            assert!(close(erfc(x), want, 1e-12), "erfc({x}) = {:e}, want {want:e}", erfc(x));
        }
        assert_eq!(erfc(40.0), 0.0);
        assert_eq!(erfc(f64::NEG_INFINITY), 2.0);
        assert!(erfc(f64::NAN).is_nan());
    }

    #[test]
    fn welch_rules() {
        assert_eq!(welch_z_p(&[1.0], &[1.0, 2.0]).unwrap(), 1.0);
        assert_eq!(welch_z_p(&[2.0, 2.0], &[2.0, 2.0, 2.0]).unwrap(), 1.0);
        assert_eq!(welch_z_p(&[1.0, 1.0], &[3.0, 3.0]).unwrap(), 0.0);
        // Means 1.5 and 3.5, variances 0.5 over 2 values each: se = sqrt(0.5), so
        // z = 2 / sqrt(0.5) and p = erfc(z / sqrt(2)) = erfc(2).
        let p = welch_z_p(&[1.0, 2.0], &[3.0, 4.0]).unwrap();
        assert!(close(p, 0.004677734981047265, 1e-13), "{p}");
        assert!(matches!(welch_z_p(&[1.0, f64::NAN], &[1.0, 2.0]), Err(Error::NonFinite { index: 1, .. })));
        assert!(matches!(welch_z_p(&[1.0, 2.0], &[f64::INFINITY]), Err(Error::NonFinite { .. })));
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
