//! The paired comparisons of a table as one family of tests: each comparison named in
//! one grammar, its exact paired test, the table's primary comparison named before the
//! run, Holm's adjustment of every other one, and the effect each could detect.
//!
//! A comparison reads `POLICY ARM vs BASE on SCOPE`, e.g. `fp pg vs nopg on average`:
//! an arm may carry its taxonomy (`pg/no_hybrid`; `full` otherwise, and `nopg` has
//! none), and the scope is a LIBERO-style suite, `average` (the four pooled) or `chains`.
//! Pairs share their key (suite, task, init state, seed, policy, chain): the same init
//! state, seed and noise. On success the test is the exact McNemar test on the
//! discordant pairs; on chains the exact sign test on the pairs whose lengths differ
//! (the same binomial test: "won" is a longer chain).
//!
//! The primary comparison is tested at its own level; the family (every other
//! comparison of the table) shows Holm's adjusted p beside the raw one.

use crate::error::{Error, Result};
use crate::labels::primitive::Taxonomy;
use crate::report::power::{holm, minimum_detectable_effect};
use crate::report::records::{EpisodeRecord, PairKey, ARMS};
use crate::report::stats::mcnemar_exact;
use crate::report::tables::{CHAINS, SUITES};
use std::collections::BTreeMap;
use std::fmt;

/// The primary comparisons of the paper's tables unless a run names its own: FP guided
/// by PANet against unguided FP, on the LIBERO average (Table 1) and on the chains (Table 3).
pub const DEFAULT_PRIMARY: [&str; 2] = ["fp pg vs nopg on average", "fp pg vs nopg on chains"];

/// Level and power of the minimum detectable effects the tables state.
pub const ALPHA: f64 = 0.05;
pub const POWER: f64 = 0.8;

/// One arm of a comparison: its name and its taxonomy (`full` for `nopg`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ArmRef {
    pub arm: String,
    pub taxonomy: String,
}

impl ArmRef {
    pub fn new(arm: &str, taxonomy: &str) -> Self {
        ArmRef { arm: arm.into(), taxonomy: taxonomy.into() }
    }

    fn parse(s: &str) -> Result<Self> {
        let (arm, taxonomy) = s.split_once('/').unwrap_or((s, "full"));
        if !ARMS.contains(&arm) {
            return Err(Error::Config(format!("comparison: unknown arm {arm:?}; valid: {}", ARMS.join(", "))));
        }
        Taxonomy::parse(taxonomy)?;
        if arm == "nopg" && taxonomy != "full" {
            return Err(Error::Config(format!("comparison: the unguided arm has no taxonomy, got {s:?}")));
        }
        Ok(ArmRef::new(arm, taxonomy))
    }

    /// Whether `e` is an episode of this arm (nopg has one taxonomy-free arm).
    pub fn holds(&self, e: &EpisodeRecord) -> bool {
        e.arm == self.arm && (self.arm == "nopg" || e.taxonomy == self.taxonomy)
    }
}

impl fmt::Display for ArmRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.taxonomy == "full" {
            write!(f, "{}", self.arm)
        } else {
            write!(f, "{}/{}", self.arm, self.taxonomy)
        }
    }
}

/// A paired comparison: `policy`'s `arm` against its `base` twins over `scope`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Comparison {
    pub policy: String,
    pub arm: ArmRef,
    pub base: ArmRef,
    /// A LIBERO-style suite, `average` or `chains`.
    pub scope: String,
}

impl Comparison {
    pub fn new(policy: &str, arm: ArmRef, base: ArmRef, scope: &str) -> Self {
        Comparison { policy: policy.into(), arm, base, scope: scope.into() }
    }

    /// Parses `POLICY ARM vs BASE on SCOPE` (see the module docs).
    pub fn parse(s: &str) -> Result<Self> {
        let w: Vec<&str> = s.split_whitespace().collect();
        let bad = || Error::Config(format!("comparison {s:?}: expected `POLICY ARM vs BASE on SCOPE`, e.g. `{}`", DEFAULT_PRIMARY[0]));
        let [policy, arm, vs, base, on, scope] = w.as_slice() else { return Err(bad()) };
        if *vs != "vs" || *on != "on" {
            return Err(bad());
        }
        let scopes: Vec<&str> = SUITES.iter().map(|(s, _)| *s).chain(["average", CHAINS]).collect();
        if !scopes.contains(scope) {
            return Err(Error::Config(format!("comparison {s:?}: unknown scope {scope:?}; valid: {}", scopes.join(", "))));
        }
        let c = Comparison::new(policy, ArmRef::parse(arm)?, ArmRef::parse(base)?, scope);
        if c.arm == c.base {
            return Err(Error::Config(format!("comparison {s:?}: an arm against itself")));
        }
        Ok(c)
    }

    /// Whether `e` belongs to the comparison's scope.
    fn in_scope(&self, e: &EpisodeRecord) -> bool {
        match self.scope.as_str() {
            "average" => SUITES.iter().any(|(s, _)| e.suite == *s),
            s => e.suite == s,
        }
    }

    /// The outcome of an episode in this scope: its success (0 / 1) or, on chains, its
    /// completed subtasks.
    fn outcome(&self, e: &EpisodeRecord) -> Option<f64> {
        if self.scope == CHAINS {
            e.completed.map(f64::from)
        } else {
            e.success.map(|s| f64::from(u8::from(s)))
        }
    }

    /// The exact paired test of this comparison on `records` (error records left out).
    pub fn test(&self, records: &[EpisodeRecord]) -> PairedTest {
        let of = |arm: &ArmRef| -> BTreeMap<PairKey, f64> {
            records
                .iter()
                .filter(|e| !e.is_error() && e.policy == self.policy && arm.holds(e) && self.in_scope(e))
                .filter_map(|e| self.outcome(e).map(|v| (e.pair_key(), v)))
                .collect()
        };
        let base = of(&self.base);
        let (mut pairs, mut won, mut lost) = (0, 0, 0);
        for (k, a) in of(&self.arm) {
            if let Some(b) = base.get(&k) {
                pairs += 1;
                won += u64::from(a > *b);
                lost += u64::from(a < *b);
            }
        }
        PairedTest { comparison: self.clone(), pairs, won, lost, p: mcnemar_exact(lost, won), holm: None, primary: false }
    }
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {} vs {} on {}", self.policy, self.arm, self.base, self.scope)
    }
}

/// A comparison's outcome: matched pairs, the discordant ones (won: only the arm did
/// better; lost: only its base did), the exact two-sided p, and Holm's p in its family
/// (None for the primary comparison and before [`adjust`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PairedTest {
    pub comparison: Comparison,
    pub pairs: u64,
    pub won: u64,
    pub lost: u64,
    pub p: f64,
    pub holm: Option<f64>,
    pub primary: bool,
}

impl PairedTest {
    /// The share of pairs whose outcomes differ.
    pub fn discordance(&self) -> f64 {
        if self.pairs == 0 { 0.0 } else { (self.won + self.lost) as f64 / self.pairs as f64 }
    }

    /// The difference (of success rates; on chains, of the shares of longer and shorter
    /// chains) these pairs detect at [`POWER`] and level [`ALPHA`], at their own observed
    /// discordance; None without pairs or discordant pairs, or where no effect is detectable.
    pub fn mde(&self) -> Option<f64> {
        let d = self.discordance();
        if self.pairs == 0 || d == 0.0 {
            return None;
        }
        minimum_detectable_effect(self.pairs, d, ALPHA, POWER).ok().flatten()
    }

    /// `p [Holm p] (pairs: won / lost)`; the primary comparison says so instead of a
    /// Holm p; `-` without pairs.
    pub fn cell(&self) -> String {
        if self.pairs == 0 {
            return "-".into();
        }
        let adj = match (self.primary, self.holm) {
            (true, _) => " primary".to_string(),
            (false, Some(h)) => format!(" [Holm {}]", p_value(h)),
            (false, None) => String::new(),
        };
        format!("{}{adj} ({}: {} / {})", p_value(self.p), self.pairs, self.won, self.lost)
    }
}

/// A p-value with three significant digits.
pub fn p_value(p: f64) -> String {
    if p >= 0.001 {
        format!("{p:.3}")
    } else {
        format!("{p:.2e}")
    }
}

/// Marks the tests that are one of `primary` and gives every other test with pairs its
/// Holm-adjusted p within the family (`tests` is one table's family).
pub fn adjust(tests: &mut [PairedTest], primary: &[Comparison]) -> Result<()> {
    for t in tests.iter_mut() {
        t.primary = primary.contains(&t.comparison);
    }
    let family: Vec<usize> = (0..tests.len()).filter(|&i| !tests[i].primary && tests[i].pairs > 0).collect();
    let adjusted = holm(&family.iter().map(|&i| tests[i].p).collect::<Vec<_>>())?;
    for (i, h) in family.into_iter().zip(adjusted) {
        tests[i].holm = Some(h);
    }
    Ok(())
}

/// The comparisons of a table with guided and placebo arms: each guided arm against the
/// unguided one, and PANet's and the oracle's against the placebo where the records have
/// it (the test that says whether the primitive, not the nudge, moved the outcome).
pub fn arm_comparisons(present: &[ArmRef]) -> Vec<(ArmRef, ArmRef)> {
    let nopg = ArmRef::new("nopg", "full");
    let mut out: Vec<(ArmRef, ArmRef)> = present.iter().filter(|a| a.arm != "nopg").map(|a| (a.clone(), nopg.clone())).collect();
    for placebo in present.iter().filter(|a| a.arm == "placebo") {
        for a in present.iter().filter(|a| (a.arm == "pg" || a.arm == "oracle") && a.taxonomy == placebo.taxonomy) {
            out.push((a.clone(), placebo.clone()));
        }
    }
    out
}
