//! Multiplicity and power for the paired comparisons of the tables: Holm's step-down
//! adjustment of a family of p-values, the power of the exact McNemar test, the minimum
//! detectable effect of a run and the number of pairs an effect needs.
//!
//! The model of a paired comparison of arms A and B on `n` pairs: a pair is discordant
//! with probability `d` (one arm succeeded, the other did not), and the success rates
//! differ by `e` = P(A) - P(B), so a discordant pair is won by A with probability
//! q = (d + e) / (2 d); 0 <= e <= d. The test is [`mcnemar_exact`] at level `alpha`,
//! two-sided. A pilot run's observed discordance stands in for `d`.

use crate::error::{Error, Result};
#[cfg(doc)]
use crate::report::stats::mcnemar_exact;

/// Holm's step-down adjusted p-values of one family, in the input's order: the i-th
/// smallest p times (m - i + 1), made non-decreasing along that order, capped at 1.
/// NaN p-values are refused.
pub fn holm(p: &[f64]) -> Result<Vec<f64>> {
    if let Some(bad) = p.iter().find(|v| !(0.0..=1.0).contains(*v)) {
        return Err(Error::Config(format!("holm: p-values must lie in [0, 1], got {bad}")));
    }
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    Ok(out)
}

fn check(n: u64, d: f64, alpha: f64) -> Result<()> {
    if n == 0 || !(d > 0.0 && d <= 1.0) || !(alpha > 0.0 && alpha < 1.0) {
        return Err(Error::Config(format!("power: need n >= 1 pairs, discordance in (0, 1] and alpha in (0, 1); got n {n}, d {d}, alpha {alpha}")));
    }
    Ok(())
}

/// ln of the Binomial(n, p) probabilities of 0..=n (p in [0, 1]).
fn ln_binomial_pmf(n: u64, p: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(n as usize + 1);
    let (lp, lq) = (p.ln(), (1.0 - p).ln());
    let mut ln_c = 0.0; // ln C(n, k), built up term by term
    for k in 0..=n {
        if k > 0 {
            ln_c += ((n - k + 1) as f64).ln() - (k as f64).ln();
        }
        let (a, b) = (if k == 0 { 0.0 } else { k as f64 * lp }, if k == n { 0.0 } else { (n - k) as f64 * lq });
        out.push(ln_c + a + b);
    }
    out
}

/// The largest c < k / 2 whose two-sided exact p, 2 P(X <= c) for X ~ Binomial(k, 1/2)
/// (what [`mcnemar_exact`] gives for c : k - c), is at most alpha: the exact test rejects
/// when the smaller discordant count is at most c. None when no split of k rejects.
fn critical(k: u64, alpha: f64) -> Option<u64> {
    let ln_half = ln_binomial_pmf(k, 0.5);
    let mut cdf = 0.0;
    let mut c = None;
    for w in 0..k.div_ceil(2) {
        cdf += ln_half[w as usize].exp();
        if 2.0 * cdf > alpha {
            break;
        }
        c = Some(w);
    }
    c
}

/// Power of the two-sided exact McNemar test at level `alpha` on `n` pairs with
/// discordance `d` and success-rate difference `e` (see the module docs). Discordant
/// counts k with Binomial(n, d) probability below 1e-18 are left out.
pub fn mcnemar_power(n: u64, d: f64, e: f64, alpha: f64) -> Result<f64> {
    check(n, d, alpha)?;
    if !(0.0..=d).contains(&e.abs()) {
        return Err(Error::Config(format!("power: the effect {e} cannot exceed the discordance {d}")));
    }
    let q = (d + e.abs()) / (2.0 * d);
    let ln_k = ln_binomial_pmf(n, d);
    let mut power = 0.0;
    for k in 1..=n {
        let pk = ln_k[k as usize].exp();
        if pk < 1e-18 {
            continue;
        }
        let Some(c) = critical(k, alpha) else { continue };
        let ln_w = ln_binomial_pmf(k, q);
        // c < k / 2: the two tails (A won at most c, or at least k - c) do not overlap.
        let tails: f64 = (0..=c).map(|w| ln_w[w as usize].exp() + ln_w[(k - w) as usize].exp()).sum();
        power += pk * tails;
    }
    Ok(power.min(1.0))
}

/// The smallest success-rate difference that `n` pairs with discordance `d` detect with
/// the given power at level `alpha` (bisection to 1e-4), or None when even e = d (every
/// discordant pair won) falls short.
pub fn minimum_detectable_effect(n: u64, d: f64, alpha: f64, power: f64) -> Result<Option<f64>> {
    check(n, d, alpha)?;
    if mcnemar_power(n, d, d, alpha)? < power {
        return Ok(None);
    }
    let (mut lo, mut hi) = (0.0, d);
    while hi - lo > 1e-4 {
        let mid = 0.5 * (lo + hi);
        if mcnemar_power(n, d, mid, alpha)? >= power {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(Some(hi))
}

/// The smallest number of pairs (up to `max_pairs`) at which the exact test reaches the
/// given power for effect `e` and discordance `d`, or None beyond `max_pairs`. An exact
/// test's power saw-tooths in n, so a few n just above the answer can fall short again.
pub fn pairs_needed(e: f64, d: f64, alpha: f64, power: f64, max_pairs: u64) -> Result<Option<u64>> {
    check(max_pairs.max(1), d, alpha)?;
    let reaches = |n: u64| mcnemar_power(n, d, e, alpha).map(|p| p >= power);
    let mut hi = 8u64.min(max_pairs);
    while !reaches(hi)? {
        if hi >= max_pairs {
            return Ok(None);
        }
        hi = (hi * 2).min(max_pairs);
    }
    let mut lo = hi / 2;
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if reaches(mid)? {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(Some(hi))
}
