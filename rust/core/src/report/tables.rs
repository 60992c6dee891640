//! Result tables from episode records: success rates (paper Table 1), chains (Table 3),
//! ablation (Table 6), PANet confusion and primitive histograms (Fig. 3), and the
//! inference overhead of guidance; rendered as CSV, Markdown and JSON.

use crate::error::{Error, Result};
use crate::labels::primitive::Taxonomy;
use crate::report::family::{adjust, arm_comparisons, p_value, ArmRef, Comparison, PairedTest, DEFAULT_PRIMARY};
use crate::report::records::EpisodeRecord;
use crate::report::records::{ARMS, CHAIN_LENGTH};
use crate::report::stats::{bootstrap_mean_ci, wilson, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Z95};
use serde::Serialize;
use serde_json::json;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The LIBERO-style suites in the paper's column order, with their column names.
pub const SUITES: [(&str, &str); 4] = [
    ("libero_spatial", "Spatial"),
    ("libero_object", "Object"),
    ("libero_goal", "Goal"),
    ("libero_long", "Long"),
];
pub const CHAINS: &str = "chains";

/// One rendered table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    /// File stem of its CSV.
    pub name: String,
    pub title: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn markdown(&self) -> String {
        let mut s = format!("## {}\n\n| {} |\n|{}\n", self.title, self.header.join(" | "), "---|".repeat(self.header.len()));
        for r in &self.rows {
            s.push_str(&format!("| {} |\n", r.join(" | ")));
        }
        s
    }

    pub fn csv(&self) -> Result<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let io = |e: csv::Error| Error::Records(format!("csv: {e}"));
        w.write_record(&self.header).map_err(io)?;
        for r in &self.rows {
            w.write_record(r).map_err(io)?;
        }
        String::from_utf8(w.into_inner().map_err(|e| Error::Records(e.to_string()))?).map_err(|e| Error::Records(e.to_string()))
    }
}

/// Success counts of a group of episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Rate {
    pub k: u64,
    pub n: u64,
    pub errors: u64,
}

impl Rate {
    fn add(&mut self, r: &EpisodeRecord) {
        if r.is_error() {
            self.errors += 1;
        } else if let Some(s) = r.success {
            self.n += 1;
            self.k += u64::from(s);
        }
    }

    fn cell(&self) -> String {
        if self.n == 0 {
            return "-".into();
        }
        let err = if self.errors > 0 { format!(" ({} err)", self.errors) } else { String::new() };
        format!("{} n={}{err}", wilson_cell(self.k, self.n), self.n)
    }
}

/// `k` of `n` as a percentage with its 95% Wilson interval: `75.0 [64.5, 83.2]`.
fn wilson_cell(k: u64, n: u64) -> String {
    let (lo, hi) = wilson(k, n, Z95);
    format!("{:.1} [{:.1}, {:.1}]", 100.0 * k as f64 / n as f64, 100.0 * lo, 100.0 * hi)
}

fn arm_name(arm: &str) -> &str {
    match arm {
        "nopg" => "w/o PG",
        "pg" => "w/ PG",
        "oracle" => "w/ oracle",
        "placebo" => "w/ placebo",
        other => other,
    }
}

/// The arms with records, in the paper's order: no-PG, PG, then the oracle bound and the
/// placebo (their rows appear only in runs that have them, so a PG / no-PG run renders
/// as it always did).
fn arms(records: &[EpisodeRecord]) -> Vec<&'static str> {
    ARMS.into_iter().filter(|a| matches!(*a, "nopg" | "pg") || records.iter().any(|r| r.arm == *a)).collect()
}

fn policies(records: &[EpisodeRecord]) -> Vec<String> {
    records.iter().map(|r| r.policy.clone()).collect::<BTreeSet<_>>().into_iter().collect()
}

/// Success rate of (suite or all four, policy, arm, taxonomy).
fn rate(records: &[EpisodeRecord], suite: Option<&str>, policy: &str, arm: &str, taxonomy: &str) -> Rate {
    let mut r = Rate::default();
    for e in records {
        let in_suite = match suite {
            Some(s) => e.suite == s,
            None => SUITES.iter().any(|(s, _)| e.suite == *s),
        };
        if in_suite && e.policy == policy && e.arm == arm && (arm == "nopg" || e.taxonomy == taxonomy) {
            r.add(e);
        }
    }
    r
}

/// The tests of each table's family, computed once per build: Table 1 (success on the
/// four suites and their average), Table 3 (chains) and Table 6 (the taxonomy ablation's
/// averages); the primary comparisons are marked, every other test is Holm-adjusted
/// within its family.
#[derive(Debug, Clone, Default)]
struct Families {
    success: Vec<PairedTest>,
    chains: Vec<PairedTest>,
    ablation: Vec<PairedTest>,
}

impl Families {
    fn new(records: &[EpisodeRecord], primary: &[Comparison]) -> Result<Self> {
        let present = |scope: &dyn Fn(&EpisodeRecord) -> bool, policy: &str| -> Vec<ArmRef> {
            let set: BTreeSet<(usize, String)> = records
                .iter()
                .filter(|e| e.policy == policy && scope(e))
                .map(|e| (ARMS.iter().position(|a| *a == e.arm).unwrap_or(ARMS.len()), if e.arm == "nopg" { "full".into() } else { e.taxonomy.clone() }))
                .collect();
            set.into_iter().map(|(i, t)| ArmRef::new(ARMS.get(i).copied().unwrap_or("?"), &t)).collect()
        };
        let libero = |e: &EpisodeRecord| SUITES.iter().any(|(s, _)| e.suite == *s);
        let chains = |e: &EpisodeRecord| e.suite == CHAINS;
        let scopes: Vec<&str> = SUITES.iter().map(|(s, _)| *s).chain(["average"]).collect();
        let mut f = Families::default();
        for p in policies(records) {
            let full: Vec<ArmRef> = present(&libero, &p).into_iter().filter(|a| a.taxonomy == "full").collect();
            for (a, b) in arm_comparisons(&full) {
                f.success.extend(scopes.iter().map(|s| Comparison::new(&p, a.clone(), b.clone(), s).test(records)));
            }
            let full: Vec<ArmRef> = present(&chains, &p).into_iter().filter(|a| a.taxonomy == "full").collect();
            for (a, b) in arm_comparisons(&full) {
                f.chains.push(Comparison::new(&p, a, b, CHAINS).test(records));
            }
            let guided = present(&libero, &p);
            for target in guided.iter().filter(|a| a.arm != "nopg") {
                if guided.iter().filter(|a| a.arm == target.arm).count() > 1 {
                    f.ablation.push(Comparison::new(&p, target.clone(), ArmRef::new("nopg", "full"), "average").test(records));
                }
            }
        }
        for family in [&mut f.success, &mut f.chains, &mut f.ablation] {
            adjust(family, primary)?;
        }
        Ok(f)
    }

    /// The test of `comparison` in `family`, or one without pairs.
    fn get<'a>(family: &'a [PairedTest], c: &Comparison) -> Option<&'a PairedTest> {
        family.iter().find(|t| t.comparison == *c)
    }
}

fn success_table(records: &[EpisodeRecord], f: &Families) -> Table {
    let mut header = vec!["policy".to_string(), "arm".to_string()];
    header.extend(SUITES.iter().map(|(_, n)| n.to_string()));
    header.push("Average".into());
    let mut rows = Vec::new();
    let suites: Vec<Option<&str>> = SUITES.iter().map(|(s, _)| Some(*s)).chain([None]).collect();
    // A chains-only or Meta-World-only run has no Table 1: no rows of dashes.
    let in_suites = |p: &str| records.iter().any(|e| e.policy == p && SUITES.iter().any(|(s, _)| e.suite == *s));
    for p in policies(records).into_iter().filter(|p| in_suites(p)) {
        for arm in &arms(records) {
            let mut row = vec![p.clone(), arm_name(arm).to_string()];
            row.extend(suites.iter().map(|s| rate(records, *s, &p, arm, "full").cell()));
            rows.push(row);
        }
        let mut shown: Vec<(ArmRef, ArmRef)> = Vec::new();
        for t in f.success.iter().filter(|t| t.comparison.policy == p) {
            let (a, b) = (t.comparison.arm.clone(), t.comparison.base.clone());
            if shown.contains(&(a.clone(), b.clone())) {
                continue;
            }
            let label = format!("McNemar p {a} vs {b} [Holm] (pairs: won / lost)");
            let mut row = vec![p.clone(), label];
            for s in SUITES.iter().map(|(s, _)| *s).chain(["average"]) {
                let c = Comparison::new(&p, a.clone(), b.clone(), s);
                row.push(Families::get(&f.success, &c).map_or("-".into(), PairedTest::cell));
            }
            rows.push(row);
            shown.push((a, b));
        }
    }
    Table {
        name: "success".into(),
        title: format!("Success rate, % [95% Wilson interval] (Average pools the four suites){}", primary_note(&f.success)),
        header,
        rows,
    }
}

/// What a table's title says of its family: its primary comparison, with the effect its
/// pairs detect at 80% power, and that every other p is Holm-adjusted in the family.
fn primary_note(family: &[PairedTest]) -> String {
    if family.is_empty() {
        return String::new();
    }
    let primary: Vec<String> = family
        .iter()
        .filter(|t| t.primary)
        .map(|t| {
            let mde = t.mde().map_or("none detectable".into(), |m| format!("{:.1} points", 100.0 * m));
            format!("{} (n = {}, discordance {:.1}%, detectable at 80% power: {mde})", t.comparison, t.pairs, 100.0 * t.discordance())
        })
        .collect();
    let others = family.iter().filter(|t| !t.primary && t.pairs > 0).count();
    let named = if primary.is_empty() { "no primary comparison".to_string() } else { format!("primary: {}", primary.join("; ")) };
    format!("; {named}; the other {others} tests are one family, Holm-adjusted")
}

/// The chain records of (policy, arm, taxonomy); nopg has one taxonomy-free arm.
fn chains_of<'a>(records: &'a [EpisodeRecord], policy: &'a str, arm: &'a str, taxonomy: &'a str) -> impl Iterator<Item = &'a EpisodeRecord> {
    records.iter().filter(move |e| e.suite == CHAINS && e.policy == policy && e.arm == arm && (arm == "nopg" || e.taxonomy == taxonomy))
}

fn chain_lengths(records: &[EpisodeRecord], policy: &str, arm: &str, taxonomy: &str) -> (Vec<f64>, u64) {
    let mut v = Vec::new();
    let mut errors = 0;
    for e in chains_of(records, policy, arm, taxonomy) {
        match (e.is_error(), e.completed) {
            (true, _) => errors += 1,
            (false, Some(c)) => v.push(c as f64),
            _ => {}
        }
    }
    (v, errors)
}

fn ci_cell(mean: f64, (lo, hi): (f64, f64), scale: f64, digits: usize) -> String {
    format!("{:.d$} [{:.d$}, {:.d$}]", mean * scale, lo * scale, hi * scale, d = digits)
}

/// A guided arm's chains against their no-PG twins (same chain, seed and noise): the
/// per-pair length differences.
fn chain_pairs(records: &[EpisodeRecord], policy: &str, arm: &str, taxonomy: &str) -> Vec<f64> {
    let lengths = |a: &str, t: &str| -> BTreeMap<_, f64> {
        chains_of(records, policy, a, t)
            .filter(|e| !e.is_error())
            .filter_map(|e| e.completed.map(|c| (e.pair_key(), f64::from(c))))
            .collect()
    };
    let base = lengths("nopg", "full");
    lengths(arm, taxonomy).into_iter().filter_map(|(k, g)| base.get(&k).map(|b| g - b)).collect()
}

fn chains_table(records: &[EpisodeRecord], f: &Families) -> Table {
    let mut header = vec!["policy".to_string(), "arm".to_string()];
    header.extend((1..=CHAIN_LENGTH).map(|k| format!("{k}/{CHAIN_LENGTH} (%)")));
    header.extend(["Avg. Len.".to_string(), "n".to_string(), "vs w/o PG: len. diff. [95% paired bootstrap]".to_string(),
                   "longer / shorter, sign test p [Holm]".to_string()]);
    let mut rows = Vec::new();
    for p in policies(records) {
        for arm in arms(records) {
            let (lens, errors) = chain_lengths(records, &p, arm, "full");
            if lens.is_empty() {
                continue;
            }
            let mut row = vec![p.clone(), arm_name(arm).to_string()];
            // Each column's interval has its own seed, k, so the columns' resamples differ.
            for k in 1..=CHAIN_LENGTH {
                let hits: Vec<f64> = lens.iter().map(|l| f64::from(*l >= f64::from(k))).collect();
                let m = hits.iter().sum::<f64>() / hits.len() as f64;
                row.push(ci_cell(m, bootstrap_mean_ci(&hits, BOOTSTRAP_RESAMPLES, u64::from(k)), 100.0, 1));
            }
            let m = lens.iter().sum::<f64>() / lens.len() as f64;
            row.push(ci_cell(m, bootstrap_mean_ci(&lens, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED), 1.0, 2));
            row.push(if errors > 0 { format!("{} ({errors} err)", lens.len()) } else { lens.len().to_string() });
            // Paired: the mean length difference to the unguided twin, and the exact sign
            // test on the pairs whose lengths differ (ties carry no sign).
            let diffs = if arm == "nopg" { Vec::new() } else { chain_pairs(records, &p, arm, "full") };
            let test = Families::get(&f.chains, &Comparison::new(&p, ArmRef::new(arm, "full"), ArmRef::new("nopg", "full"), CHAINS));
            match (diffs.is_empty(), test) {
                (false, Some(t)) => {
                    let m = diffs.iter().sum::<f64>() / diffs.len() as f64;
                    row.push(format!("{} (n={})", ci_cell(m, bootstrap_mean_ci(&diffs, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED), 1.0, 2), diffs.len()));
                    let adj = if t.primary { " primary".into() } else { t.holm.map_or(String::new(), |h| format!(" [Holm {}]", p_value(h))) };
                    row.push(format!("{} / {}, {}{adj}", t.won, t.lost, p_value(t.p)));
                }
                _ => row.extend(["-".to_string(), "-".to_string()]),
            }
            rows.push(row);
        }
    }
    Table {
        name: "chains".into(),
        title: format!("Chains: tasks completed in a row, % [95% bootstrap interval], average length, and the paired comparison with the unguided twins{}", primary_note(&f.chains)),
        header,
        rows,
    }
}

/// Paper Table 6: success per taxonomy variant of each guided target (PANet `pg`, and
/// the `oracle` bound where the run has it), per suite and on the average, beside the
/// unguided arm; then the average's paired McNemar p of each variant against no-PG.
fn ablation_table(records: &[EpisodeRecord], f: &Families) -> Table {
    let variants = [("no_push_pull", "w/o PP"), ("no_hybrid", "w/o HP"), ("full", "FULL")];
    let header: Vec<String> = ["policy", "target", "suite", "w/o PG"]
        .iter()
        .map(|s| s.to_string())
        .chain(variants.iter().map(|(_, n)| n.to_string()))
        .collect();
    let mut rows = Vec::new();
    let suites: Vec<(Option<&str>, &str)> = SUITES.iter().map(|(s, n)| (Some(*s), *n)).chain([(None, "Average")]).collect();
    for p in policies(records) {
        for target in arms(records).into_iter().filter(|a| *a != "nopg") {
            let mut shown = false;
            for (suite, name) in &suites {
                let cells: Vec<Rate> = variants.iter().map(|(t, _)| rate(records, *suite, &p, target, t)).collect();
                if cells.iter().filter(|c| c.n > 0).count() > 1 {
                    let base = rate(records, *suite, &p, "nopg", "full");
                    rows.push([p.clone(), target.to_string(), name.to_string(), base.cell()].into_iter().chain(cells.iter().map(Rate::cell)).collect());
                    shown = suite.is_none();
                }
            }
            if shown {
                let ps = variants.iter().map(|(t, _)| {
                    let c = Comparison::new(&p, ArmRef::new(target, t), ArmRef::new("nopg", "full"), "average");
                    Families::get(&f.ablation, &c).map_or("-".into(), PairedTest::cell)
                });
                rows.push([p.clone(), target.to_string(), "Average: McNemar p vs w/o PG [Holm] (pairs: won / lost)".to_string(), String::new()].into_iter().chain(ps).collect());
            }
            // The average chain length of an arm, or "-" without chains.
            let avg_len = |arm: &str, t: &str| {
                let (v, _) = chain_lengths(records, &p, arm, t);
                if v.is_empty() { "-".to_string() } else { format!("{:.2}", v.iter().sum::<f64>() / v.len() as f64) }
            };
            let lens: Vec<String> = variants.iter().map(|(t, _)| avg_len(target, t)).collect();
            if lens.iter().filter(|l| *l != "-").count() > 1 {
                rows.push([p.clone(), target.to_string(), "Chains (avg. len.)".to_string(), avg_len("nopg", "full")].into_iter().chain(lens).collect());
            }
        }
    }
    Table {
        name: "ablation".into(),
        title: format!("Ablation of the primitive taxonomy (Table 6): success % [95% Wilson] per guided target; Average pools the four suites{}", primary_note(&f.ablation)),
        header,
        rows,
    }
}

fn percent_rows(counts: &[u64]) -> Vec<String> {
    let total: u64 = counts.iter().sum();
    counts.iter().map(|c| if total == 0 { "-".into() } else { format!("{:.1}", 100.0 * *c as f64 / total as f64) }).collect()
}

fn primitive_tables(records: &[EpisodeRecord]) -> Vec<Table> {
    let names = Taxonomy::Full.class_names();
    let mut hist: BTreeMap<(String, String), Vec<u64>> = BTreeMap::new();
    let mut conf: BTreeMap<String, Vec<Vec<u64>>> = BTreeMap::new();
    for e in records.iter().filter(|e| !e.is_error()) {
        let arm = if e.arm == "nopg" { e.arm.clone() } else { format!("{}/{}", e.arm, e.taxonomy) };
        if let Some(h) = e.label_hist.as_ref().filter(|h| h.len() == 8) {
            let acc = hist.entry((e.suite.clone(), arm)).or_insert_with(|| vec![0; 8]);
            acc.iter_mut().zip(h).for_each(|(a, b)| *a += b);
        }
        if let Some(m) = e.confusion.as_ref().filter(|m| m.len() == 8 && m.iter().all(|r| r.len() == 8)) {
            let acc = conf.entry(e.suite.clone()).or_insert_with(|| vec![vec![0; 8]; 8]);
            for (ra, rb) in acc.iter_mut().zip(m) {
                ra.iter_mut().zip(rb).for_each(|(a, b)| *a += b);
            }
        }
    }
    let mut h_rows = Vec::new();
    for ((suite, arm), counts) in &hist {
        h_rows.push([suite.clone(), arm.clone()].into_iter().chain(percent_rows(counts)).collect());
    }
    let mut tables = vec![Table {
        name: "primitive_histogram".into(),
        title: "Primitive histogram of executed actions per arm, % (hard labels, full taxonomy)".into(),
        header: ["suite", "arm"].iter().map(|s| s.to_string()).chain(names.iter().map(|s| s.to_string())).collect(),
        rows: h_rows,
    }];
    for (suite, m) in conf {
        tables.push(Table {
            name: format!("confusion_{suite}"),
            title: format!("PANet vs executed hard label, {suite} (rows true, % of row)"),
            header: ["true \\ predicted".to_string()].into_iter().chain(names.iter().map(|s| s.to_string())).collect(),
            rows: m.iter().enumerate().map(|(i, r)| [names[i].to_string()].into_iter().chain(percent_rows(r)).collect()).collect(),
        });
    }
    tables
}

fn overhead_table(records: &[EpisodeRecord]) -> Table {
    let mut rows = Vec::new();
    for p in policies(records) {
        let mean = |arm: &str| {
            let (mut ms, mut n) = (0.0, 0u64);
            for e in records.iter().filter(|e| e.policy == p && e.arm == arm && (arm == "nopg" || e.taxonomy == "full")) {
                if let (Some(m), Some(c)) = (e.sample_ms, e.chunks) {
                    ms += m * c as f64;
                    n += c;
                }
            }
            (n > 0).then(|| ms / n as f64)
        };
        if let (Some(a), Some(b)) = (mean("nopg"), mean("pg")) {
            rows.push(vec![p.clone(), format!("{a:.2}"), format!("{b:.2}"), format!("{:.3}", b / a)]);
        }
    }
    Table {
        name: "overhead".into(),
        title: "Inference overhead: ms per sampled chunk".into(),
        header: ["policy", "w/o PG (ms)", "w/ PG (ms)", "ratio"].iter().map(|s| s.to_string()).collect(),
        rows,
    }
}

/// PANet's accuracy online: its argmax against the oracle's on every executed step of
/// the oracle arm (full taxonomy), i.e. on the states a guided policy visits, which are
/// not the experts' states its held-out accuracy was measured on. Beside it the hard label
/// of the action the policy executed against the same oracle class (how often the policy's
/// own action already is the target), and the share of PANet's misses that swap push and
/// pull (the sign of x1, Eq. 2), its most common confusion on these states.
fn online_accuracy_table(records: &[EpisodeRecord]) -> Table {
    // (PANet hits, executed-label hits, push/pull swaps among PANet's misses, steps)
    let mut acc: BTreeMap<(String, String), [u64; 4]> = BTreeMap::new();
    let swap = |p: u8, o: u8| matches!((p, o), (3, 4) | (4, 3) | (6, 7) | (7, 6));
    for e in records.iter().filter(|e| e.arm == "oracle" && e.taxonomy == "full" && !e.is_error()) {
        let Some((t, oracle)) = e.timeline.as_ref().and_then(|t| t.oracle.as_ref().map(|o| (t, o))) else { continue };
        let a = acc.entry((e.suite.clone(), e.policy.clone())).or_default();
        for (i, (&p, &o)) in t.panet.iter().zip(oracle).enumerate() {
            a[0] += u64::from(p == o);
            a[1] += u64::from(t.labels.get(i) == Some(&o));
            a[2] += u64::from(swap(p, o));
            a[3] += 1;
        }
    }
    let rows = acc
        .into_iter()
        .filter(|(_, a)| a[3] > 0)
        .map(|((suite, policy), [hit, own, swaps, n])| {
            let misses = n - hit;
            let swapped = if misses > 0 { format!("{:.1}", 100.0 * swaps as f64 / misses as f64) } else { "-".into() };
            vec![suite, policy, wilson_cell(hit, n), wilson_cell(own, n), swapped, n.to_string()]
        })
        .collect();
    Table {
        name: "panet_online".into(),
        title: "PANet's online accuracy: its argmax vs the oracle's on the oracle arm's steps, % [95% Wilson interval]; beside it the policy's executed action's hard label vs the oracle's, and the % of PANet's misses that swap push and pull".into(),
        header: ["suite", "policy", "accuracy", "executed label", "misses push <-> pull (%)", "steps"].iter().map(|s| s.to_string()).collect(),
        rows,
    }
}

/// What the guided updates of one (suite, policy, arm/taxonomy) cell did to their own
/// objective, summed over its episodes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GuidedCell {
    pub suite: String,
    pub policy: String,
    /// `arm/taxonomy`, e.g. `pg/full`.
    pub arm: String,
    pub episodes: u64,
    /// Sums over episodes of the mean loss at the clean estimate before / after an update.
    pub loss_before: f64,
    pub loss_after: f64,
    /// Guided updates, and those that raised the loss.
    pub updates: u64,
    pub rises: u64,
}

/// The guided cells of the records with at least one update, in key order: one
/// aggregation for the table and for the run's overshoot warning.
pub fn guided_cells(records: &[EpisodeRecord]) -> Vec<GuidedCell> {
    let mut acc: BTreeMap<(String, String, String), GuidedCell> = BTreeMap::new();
    for e in records.iter().filter(|e| e.arm != "nopg" && !e.is_error()) {
        let (Some(b), Some(a), Some(n), Some(r)) = (e.loss_before, e.loss_after, e.guided_steps, e.loss_rises) else { continue };
        let key = (e.suite.clone(), e.policy.clone(), format!("{}/{}", e.arm, e.taxonomy));
        let c = acc.entry(key.clone()).or_insert_with(|| GuidedCell { suite: key.0, policy: key.1, arm: key.2, ..Default::default() });
        c.loss_before += b;
        c.loss_after += a;
        c.episodes += 1;
        c.updates += n;
        c.rises += r;
    }
    acc.into_values().filter(|c| c.updates > 0).collect()
}

/// One line per guided cell in which more than `fraction` of the updates raised the
/// guidance loss at the clean estimate: the step overshot, so guidance there pushed the
/// chunk away from its own target.
pub fn loss_rise_warnings(records: &[EpisodeRecord], fraction: f64) -> Vec<String> {
    guided_cells(records)
        .into_iter()
        .filter(|c| c.rises as f64 > fraction * c.updates as f64)
        .map(|c| {
            format!(
                "warning: {} {} {}: {} of {} guided updates ({:.0}%) raised the guidance loss (more than {:.0}%); \
                 the step overshoots: try --guidance step_rule=backtracking or a smaller eta",
                c.suite, c.policy, c.arm, c.rises, c.updates, 100.0 * c.rises as f64 / c.updates as f64, 100.0 * fraction
            )
        })
        .collect()
}

/// What the guided updates did to their own objective, per cell: the mean loss at the
/// clean estimate before and after an update, and the share of updates that raised it
/// (a step that overshoots jumps across Eq. 2's thresholds into other classes).
fn guided_steps_table(records: &[EpisodeRecord]) -> Table {
    let rows = guided_cells(records)
        .into_iter()
        .map(|c| {
            let k = c.episodes as f64;
            vec![c.suite, c.policy, c.arm, format!("{:.3}", c.loss_before / k), format!("{:.3}", c.loss_after / k), c.updates.to_string(),
                 wilson_cell(c.rises, c.updates)]
        })
        .collect();
    Table {
        name: "guided_steps".into(),
        title: "Guided updates: mean loss at the clean estimate before / after, and % of updates that raised it [95% Wilson]".into(),
        header: ["suite", "policy", "arm", "loss before", "loss after", "updates", "loss rose (%)"].iter().map(|s| s.to_string()).collect(),
        rows,
    }
}

/// Every test of the three families: its comparison, pairs, discordance, raw and
/// Holm-adjusted p, and the effect its pairs detect at 80% power (the minimum detectable
/// effect at the observed discordance; on chains a difference of the shares of longer
/// and shorter chains).
fn tests_table(f: &Families) -> Table {
    let mut rows = Vec::new();
    for (name, family) in [("Table 1 (success)", &f.success), ("Table 3 (chains)", &f.chains), ("Table 6 (ablation)", &f.ablation)] {
        for t in family.iter().filter(|t| t.pairs > 0) {
            let holm = if t.primary { "primary".into() } else { t.holm.map_or("-".into(), p_value) };
            let mde = t.mde().map_or("-".into(), |m| format!("{:.1}", 100.0 * m));
            rows.push(vec![name.to_string(), t.comparison.to_string(), t.pairs.to_string(), format!("{} / {}", t.won, t.lost),
                           format!("{:.1}", 100.0 * t.discordance()), p_value(t.p), holm, mde]);
        }
    }
    Table {
        name: "tests".into(),
        title: "The paired tests of each table: one family per table, its primary comparison at its own level, every other \
                Holm-adjusted; the effect each detects at 80% power (points) from its own discordance".into(),
        header: ["family", "comparison", "pairs", "won / lost", "discordant (%)", "p", "Holm p", "MDE 80% (points)"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        rows,
    }
}

/// Every table the records support (empty ones are dropped), with the paper's primary
/// comparisons ([`DEFAULT_PRIMARY`]).
pub fn build_tables(records: &[EpisodeRecord]) -> Vec<Table> {
    let primary: Vec<Comparison> = DEFAULT_PRIMARY.iter().map(|c| Comparison::parse(c).expect("the default comparisons parse")).collect();
    build_tables_with(records, &primary).expect("the default family adjusts")
}

/// Every table the records support, each family's primary comparison among `primary`
/// (a comparison the records lack marks nothing: its table's tests are all one family).
pub fn build_tables_with(records: &[EpisodeRecord], primary: &[Comparison]) -> Result<Vec<Table>> {
    let f = Families::new(records, primary)?;
    let mut t = vec![success_table(records, &f), chains_table(records, &f), ablation_table(records, &f)];
    t.extend(primitive_tables(records));
    t.push(online_accuracy_table(records));
    t.push(guided_steps_table(records));
    t.push(overhead_table(records));
    t.push(tests_table(&f));
    t.retain(|t| !t.rows.is_empty());
    Ok(t)
}

/// Writes `<name>.csv` for each table, `tables.md` and `tables.json` into `dir`
/// (each file written to a temporary name first, then renamed).
pub fn write_tables(tables: &[Table], dir: &Path) -> Result<()> {
    let io = |e: std::io::Error| Error::Records(format!("{}: {e}", dir.display()));
    std::fs::create_dir_all(dir).map_err(io)?;
    let write = |name: &str, text: &str| -> Result<()> {
        let tmp = dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, dir.join(name)).map_err(io)
    };
    for t in tables {
        write(&format!("{}.csv", t.name), &t.csv()?)?;
    }
    let md: Vec<String> = tables.iter().map(Table::markdown).collect();
    write("tables.md", &md.join("\n"))?;
    let js = json!(tables);
    write("tables.json", &serde_json::to_string_pretty(&js).map_err(|e| Error::Records(e.to_string()))?)
}
