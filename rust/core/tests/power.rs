//! Holm's adjustment and the exact McNemar test's power against values computed by hand.

use prigo_core::report::power::{holm, mcnemar_power, minimum_detectable_effect, pairs_needed};

#[test]
fn holm_matches_the_hand_computed_step_down() {
    // Sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max.
    let adj = holm(&[0.01, 0.04, 0.03, 0.005]).unwrap();
    let want = [0.03, 0.06, 0.06, 0.02];
    for (a, w) in adj.iter().zip(want) {
        assert!((a - w).abs() < 1e-12, "{adj:?}");
    }
    assert_eq!(holm(&[0.6, 0.9]).unwrap(), vec![1.0, 1.0]);
    assert_eq!(holm(&[]).unwrap(), Vec::<f64>::new());
    assert!(holm(&[0.1, f64::NAN]).is_err() && holm(&[1.5]).is_err());
}

#[test]
fn power_matches_small_cases_by_hand() {
    // Every pair discordant (d = 1): k = 6 always. The exact test rejects 6 : 0 and 0 : 6
    // (p = 2 / 64) but not 5 : 1 (p = 14 / 64). With q = 0.9 (e = 0.8): 0.9^6 + 0.1^6.
    let p = mcnemar_power(6, 1.0, 0.8, 0.05).unwrap();
    assert!((p - (0.9f64.powi(6) + 0.1f64.powi(6))).abs() < 1e-12, "{p}");
    // Two pairs can never reject (2 : 0 has p = 0.5).
    assert_eq!(mcnemar_power(2, 1.0, 1.0, 0.05).unwrap(), 0.0);
    // No effect: the power is the test's size, at most alpha.
    let size = mcnemar_power(400, 0.1, 0.0, 0.05).unwrap();
    assert!(size > 0.02 && size <= 0.05, "{size}");
    // More pairs, more power; a larger effect, more power.
    let (a, b) = (mcnemar_power(100, 0.1, 0.05, 0.05).unwrap(), mcnemar_power(400, 0.1, 0.05, 0.05).unwrap());
    assert!(a < b && mcnemar_power(400, 0.1, 0.08, 0.05).unwrap() > b);
    assert!(mcnemar_power(100, 0.1, 0.2, 0.05).is_err() && mcnemar_power(0, 0.1, 0.0, 0.05).is_err());
}

#[test]
fn minimum_detectable_effect_and_pairs_needed_agree() {
    // The paper set's average: n = 400 pairs at 7.5-10% discordance -> about 4-4.6 points.
    for d in [0.075, 0.10] {
        let mde = minimum_detectable_effect(400, d, 0.05, 0.8).unwrap().unwrap();
        assert!((0.035..0.05).contains(&mde), "d {d}: {mde}");
        assert!(mcnemar_power(400, d, mde, 0.05).unwrap() >= 0.8);
        assert!(mcnemar_power(400, d, mde - 2e-3, 0.05).unwrap() < 0.8);
        // The pairs an effect of that size needs come back near 400.
        let n = pairs_needed(mde, d, 0.05, 0.8, 100_000).unwrap().unwrap();
        assert!((300..=420).contains(&n), "d {d}: {n} pairs");
    }
    // 10 pairs at 5% discordance detect nothing.
    assert_eq!(minimum_detectable_effect(10, 0.05, 0.05, 0.8).unwrap(), None);
    assert_eq!(pairs_needed(0.001, 0.5, 0.05, 0.8, 1000).unwrap(), None);
}

#[test]
fn the_rejection_region_is_the_exact_mcnemar_tests() {
    // Power at q = 1 (every discordant pair won) with d = 1 is 1 exactly when k : 0 rejects.
    use prigo_core::report::stats::mcnemar_exact;
    for k in 1..40u64 {
        let rejects = mcnemar_exact(k, 0) <= 0.05;
        assert_eq!(mcnemar_power(k, 1.0, 1.0, 0.05).unwrap() > 0.5, rejects, "k {k}");
    }
}

#[test]
fn power_is_the_probability_of_the_splits_mcnemar_rejects() {
    // d = 1: exactly k = n discordant pairs; sum the Binomial(n, q) probability of every
    // split w : n - w that mcnemar_exact itself rejects.
    use prigo_core::report::stats::mcnemar_exact;
    for (n, q) in [(15u64, 0.7f64), (24, 0.6), (33, 0.85)] {
        let choose = |n: u64, k: u64| (1..=k).fold(1.0f64, |acc, i| acc * (n - k + i) as f64 / i as f64);
        let want: f64 = (0..=n)
            .filter(|&w| mcnemar_exact(w, n - w) <= 0.05)
            .map(|w| choose(n, w) * q.powi(w as i32) * (1.0 - q).powi((n - w) as i32))
            .sum();
        let got = mcnemar_power(n, 1.0, 2.0 * q - 1.0, 0.05).unwrap();
        assert!((got - want).abs() < 1e-9, "n {n}, q {q}: {got} vs {want}");
    }
}
