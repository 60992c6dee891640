//! One family of tests per table: the comparison grammar, the paired counts, the primary
//! comparison outside the family, Holm inside it, the placebo's comparisons and the
//! minimum detectable effect each table states.

use prigo_core::report::family::{adjust, arm_comparisons, ArmRef, Comparison, DEFAULT_PRIMARY};
use prigo_core::report::power::{holm, minimum_detectable_effect};
use prigo_core::report::records::EpisodeRecord;
use prigo_core::report::stats::mcnemar_exact;
use prigo_core::report::tables::build_tables_with;
use serde_json::json;

fn rec(suite: &str, task: i64, init: i64, policy: &str, arm: &str, success: bool) -> EpisodeRecord {
    serde_json::from_value(json!({
        "suite": suite, "task": task, "init_state": init, "seed": 0, "policy": policy, "arm": arm,
        "taxonomy": "full", "success": success,
    }))
    .unwrap()
}

/// fp on libero_goal and libero_object, 40 pairs each: nopg succeeds on i < 20, pg on
/// i < 26 (6 won), placebo on i < 22 (2 won), oracle on i < 30 (10 won); pg also loses
/// init 0 on libero_object (so 12 won, 1 lost on the average).
fn records() -> Vec<EpisodeRecord> {
    let mut v = Vec::new();
    for suite in ["libero_goal", "libero_object"] {
        for i in 0..40 {
            v.push(rec(suite, 0, i, "fp", "nopg", i < 20));
            v.push(rec(suite, 0, i, "fp", "pg", i < 26 && !(suite == "libero_object" && i == 0)));
            v.push(rec(suite, 0, i, "fp", "placebo", i < 22));
            v.push(rec(suite, 0, i, "fp", "oracle", i < 30));
        }
    }
    v
}

#[test]
fn comparisons_parse_print_and_refuse_what_they_cannot_name() {
    let c = Comparison::parse("fp pg vs nopg on average").unwrap();
    assert_eq!((c.policy.as_str(), c.arm.arm.as_str(), c.arm.taxonomy.as_str(), c.scope.as_str()), ("fp", "pg", "full", "average"));
    assert_eq!(c.to_string(), "fp pg vs nopg on average");
    let a = Comparison::parse("dp  pg/no_hybrid vs placebo/no_hybrid on chains").unwrap();
    assert_eq!(a.to_string(), "dp pg/no_hybrid vs placebo/no_hybrid on chains");
    assert_eq!(Comparison::parse(&a.to_string()).unwrap(), a);
    for p in DEFAULT_PRIMARY {
        assert_eq!(Comparison::parse(p).unwrap().to_string(), p);
    }
    for (bad, says) in [
        ("fp pg nopg average", "expected `POLICY ARM vs BASE on SCOPE`"),
        ("fp pg vs nopg on libero_90", "unknown scope"),
        ("fp pgg vs nopg on average", "unknown arm"),
        ("fp pg/fulll vs nopg on average", "no_hybrid"),
        ("fp nopg/no_hybrid vs pg on average", "no taxonomy"),
        ("fp pg vs pg on average", "against itself"),
    ] {
        let e = Comparison::parse(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
}

#[test]
fn a_comparison_counts_its_pairs_over_its_scope() {
    let v = records();
    let t = Comparison::parse("fp pg vs nopg on average").unwrap().test(&v);
    assert_eq!((t.pairs, t.won, t.lost), (80, 12, 1));
    assert_eq!(t.p, mcnemar_exact(1, 12));
    assert!((t.discordance() - 13.0 / 80.0).abs() < 1e-12);
    let g = Comparison::parse("fp pg vs placebo on libero_goal").unwrap().test(&v);
    assert_eq!((g.pairs, g.won, g.lost), (40, 4, 0));
    // Pairs need both twins: another policy or suite has none.
    assert_eq!(Comparison::parse("dp pg vs nopg on average").unwrap().test(&v).pairs, 0);
    assert_eq!(Comparison::parse("fp pg vs nopg on libero_long").unwrap().test(&v).pairs, 0);
    // The MDE is the power module's at the observed discordance.
    assert_eq!(t.mde(), minimum_detectable_effect(80, 13.0 / 80.0, 0.05, 0.8).unwrap());
}

#[test]
fn the_placebo_is_compared_with_pg_and_the_oracle() {
    let present: Vec<ArmRef> = ["nopg", "pg", "oracle", "placebo"].iter().map(|a| ArmRef::new(a, "full")).collect();
    let names: Vec<String> = arm_comparisons(&present).iter().map(|(a, b)| format!("{a} vs {b}")).collect();
    assert_eq!(names, ["pg vs nopg", "oracle vs nopg", "placebo vs nopg", "pg vs placebo", "oracle vs placebo"]);
    // Without a placebo only the arms against nopg.
    assert_eq!(arm_comparisons(&present[..3]).len(), 2);
}

#[test]
fn the_primary_stands_alone_and_the_rest_are_holm_adjusted() {
    let v = records();
    let mut tests: Vec<_> = ["fp pg vs nopg on average", "fp pg vs nopg on libero_goal", "fp oracle vs placebo on average", "fp pg vs nopg on libero_long"]
        .iter()
        .map(|c| Comparison::parse(c).unwrap().test(&v))
        .collect();
    adjust(&mut tests, &[Comparison::parse(DEFAULT_PRIMARY[0]).unwrap()]).unwrap();
    assert!(tests[0].primary && tests[0].holm.is_none());
    assert!(tests[0].cell().contains(" primary ("), "{}", tests[0].cell());
    // The family: the two other tests with pairs (libero_long has none, so no p of its own).
    let h = holm(&[tests[1].p, tests[2].p]).unwrap();
    assert_eq!((tests[1].holm, tests[2].holm, tests[3].holm), (Some(h[0]), Some(h[1]), None));
    assert_eq!(tests[3].cell(), "-");
}

#[test]
fn tables_name_their_primary_its_mde_and_list_every_test() {
    let v = records();
    let primary: Vec<Comparison> = DEFAULT_PRIMARY.iter().map(|c| Comparison::parse(c).unwrap()).collect();
    let tables = build_tables_with(&v, &primary).unwrap();
    let success = tables.iter().find(|t| t.name == "success").unwrap();
    let avg = Comparison::parse(DEFAULT_PRIMARY[0]).unwrap().test(&v);
    let mde = 100.0 * avg.mde().unwrap();
    assert!(success.title.contains(&format!("primary: fp pg vs nopg on average (n = 80, discordance {:.1}%, detectable at 80% power: {mde:.1} points)", 100.0 * avg.discordance())),
            "{}", success.title);
    // Five comparisons (three against nopg, two against the placebo) x five scopes with
    // pairs on two suites and the average: 15 tests, one of them primary.
    assert!(success.title.ends_with("the other 14 tests are one family, Holm-adjusted"), "{}", success.title);
    let labels: Vec<&str> = success.rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(labels, ["w/o PG", "w/ PG", "w/ oracle", "w/ placebo", "McNemar p pg vs nopg [Holm] (pairs: won / lost)",
                        "McNemar p oracle vs nopg [Holm] (pairs: won / lost)", "McNemar p placebo vs nopg [Holm] (pairs: won / lost)",
                        "McNemar p pg vs placebo [Holm] (pairs: won / lost)", "McNemar p oracle vs placebo [Holm] (pairs: won / lost)"]);
    let tests = tables.iter().find(|t| t.name == "tests").unwrap();
    assert_eq!(tests.rows.len(), 15);
    let row = tests.rows.iter().find(|r| r[1] == "fp pg vs nopg on average").unwrap();
    assert_eq!(row[..7], ["Table 1 (success)", "fp pg vs nopg on average", "80", "12 / 1", &format!("{:.1}", 100.0 * avg.discordance()), &format!("{:.3}", avg.p), "primary"]);
    assert_eq!(row[7], format!("{mde:.1}"));
    // A placebo with the same successes as pg: pg vs placebo has no discordant pair.
    let mut same = v.clone();
    for r in same.iter_mut().filter(|r| r.arm == "placebo") {
        let pg = v.iter().find(|p| p.arm == "pg" && p.pair_key() == r.pair_key()).unwrap();
        r.success = pg.success;
    }
    let t = Comparison::parse("fp pg vs placebo on average").unwrap().test(&same);
    assert_eq!((t.won, t.lost, t.p, t.mde()), (0, 0, 1.0, None));
}
