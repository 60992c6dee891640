//! Tables from synthetic records: counts, intervals, pairing, files.

use prigo_core::report::records::{check_record, parse_records, EpisodeRecord, RecordError};
use prigo_core::report::family::p_value;
use prigo_core::report::power::holm;
use prigo_core::report::stats::{mcnemar_exact, wilson, Z95};
use prigo_core::report::tables::{build_tables, guided_cells, loss_rise_warnings, write_tables};
use serde_json::json;

fn rec(suite: &str, init: i64, policy: &str, arm: &str, taxonomy: &str, success: bool) -> EpisodeRecord {
    serde_json::from_value(json!({
        "suite": suite, "task": 0, "init_state": init, "seed": 7, "policy": policy, "arm": arm,
        "taxonomy": taxonomy, "success": success,
        "label_hist": [1, 2, 3, 4, 0, 0, 0, 0], "sample_ms": if arm == "pg" { 2.2 } else { 2.0 }, "chunks": 10,
        "confusion": (0..8).map(|i| (0..8).map(|j| u64::from(i == j) * 3 + u64::from(j == 0)).collect::<Vec<_>>()).collect::<Vec<_>>(),
    }))
    .unwrap()
}

fn chain(i: i64, policy: &str, arm: &str, taxonomy: &str, completed: u32) -> EpisodeRecord {
    serde_json::from_value(json!({
        "suite": "chains", "task": 0, "init_state": 0, "seed": 0, "chain": i, "policy": policy,
        "arm": arm, "taxonomy": taxonomy, "completed": completed,
    }))
    .unwrap()
}

fn records() -> Vec<EpisodeRecord> {
    let mut v = Vec::new();
    // libero_goal, dp: 20 paired episodes; no-PG succeeds on 0..10, PG on 0..16.
    for i in 0..20 {
        v.push(rec("libero_goal", i, "dp", "nopg", "full", i < 10));
        v.push(rec("libero_goal", i, "dp", "pg", "full", i < 16));
        v.push(rec("libero_goal", i, "dp", "pg", "no_hybrid", i < 12));
    }
    let mut err = rec("libero_goal", 99, "dp", "pg", "full", false);
    err.error = Some(RecordError { kind: "SimulationError".into(), message: "boom".into(), traceback: "...".into() });
    v.push(err);
    for i in 0..40 {
        v.push(chain(i, "dp", "nopg", "full", (i % 6) as u32));
        v.push(chain(i, "dp", "pg", "full", ((i + 1) % 6) as u32));
    }
    v
}

#[test]
fn success_table_counts_intervals_and_pairs() {
    let t = build_tables(&records());
    let s = t.iter().find(|t| t.name == "success").unwrap();
    let goal = s.header.iter().position(|h| h == "Goal").unwrap();
    let row = |arm: &str| s.rows.iter().find(|r| r[0] == "dp" && r[1] == arm).unwrap()[goal].clone();
    let (lo, hi) = wilson(16, 20, Z95);
    assert_eq!(row("w/ PG"), format!("80.0 [{:.1}, {:.1}] n=20 (1 err)", 100.0 * lo, 100.0 * hi));
    assert!(row("w/o PG").starts_with("50.0 ["));
    // Discordant pairs: 6 where only PG succeeded, 0 the other way. No primary comparison
    // (the default names fp's): Goal and the average are a family of two, Holm-adjusted.
    let p = mcnemar_exact(0, 6);
    assert_eq!(row("McNemar p pg vs nopg [Holm] (pairs: won / lost)"), format!("{} [Holm {}] (20: 6 / 0)", p_value(p), p_value(2.0 * p)));
    assert!(s.title.ends_with("; no primary comparison; the other 2 tests are one family, Holm-adjusted"), "{}", s.title);
    assert_eq!(s.rows.iter().find(|r| r[1] == "w/o PG").unwrap()[1 + 1], "-");
}

#[test]
fn chains_ablation_primitives_overhead() {
    let t = build_tables(&records());
    let names: Vec<&str> = t.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["success", "chains", "ablation", "primitive_histogram", "confusion_libero_goal", "overhead", "tests"]);
    let c = &t[1];
    let pg = c.rows.iter().find(|r| r[1] == "w/ PG").unwrap();
    // completed = (i + 1) % 6 over 40 chains: 34 of 40 complete >= 1; mean 2.5 - small shift.
    assert!(pg[2].starts_with("85.0 ["), "{}", pg[2]);
    let mean: f64 = (0..40).map(|i| ((i + 1) % 6) as f64).sum::<f64>() / 40.0;
    assert!(pg[7].starts_with(&format!("{mean:.2} [")), "{}", pg[7]);
    // Paired with the nopg twins (completed i % 6): +1 on 34 chains, -5 on 6 (i % 6 == 5).
    assert!(pg[9].starts_with("0.10 [") && pg[9].ends_with("(n=40)"), "{}", pg[9]);
    // The chains' family holds this one test: Holm leaves it as it is.
    assert_eq!(pg[10], format!("34 / 6, {:.2e} [Holm {:.2e}]", mcnemar_exact(6, 34), mcnemar_exact(6, 34)));
    let nopg = c.rows.iter().find(|r| r[1] == "w/o PG").unwrap();
    assert_eq!(nopg[9..], ["-", "-"]);
    // A chains-only run has no Table 1 rows.
    let chains_only: Vec<EpisodeRecord> = records().into_iter().filter(|r| r.suite == "chains").collect();
    assert!(build_tables(&chains_only).iter().all(|t| t.name != "success"));
    // Table 6: dp's pg target on Goal and on the average, beside no-PG (10 of 20), then
    // the average's paired p per variant: no_hybrid 12 vs 10 (2 discordant pairs: p 0.5).
    let ab = &t[2];
    assert_eq!(ab.header, ["policy", "target", "suite", "w/o PG", "w/o PP", "w/o HP", "FULL"]);
    assert_eq!(ab.rows[0][..3], ["dp", "pg", "Goal"]);
    assert!(ab.rows[0][3].starts_with("50.0") && ab.rows[0][4] == "-", "{:?}", ab.rows[0]);
    assert!(ab.rows[0][5].starts_with("60.0") && ab.rows[0][6].starts_with("80.0"), "{:?}", ab.rows[0]);
    assert_eq!(ab.rows[1][2], "Average");
    assert_eq!(ab.rows[2][2..], ["Average: McNemar p vs w/o PG [Holm] (pairs: won / lost)", "", "-", "0.500 [Holm 0.500] (20: 2 / 0)",
                                 &format!("0.031 [Holm {}] (20: 6 / 0)", p_value(2.0 * mcnemar_exact(0, 6)))]);
    let conf = &t[4];
    assert_eq!(conf.rows[0][1], "100.0"); // idle row: 3 + 1 on the diagonal, all in column 0
    assert_eq!(conf.rows[1][1], "25.0");
    let o = &t[5];
    assert_eq!(o.rows[0], vec!["dp", "2.00", "2.20", "1.100"]);
}

#[test]
fn files_round_trip() {
    let dir = std::env::temp_dir().join(format!("prigo-tables-{}", std::process::id()));
    let t = build_tables(&records());
    write_tables(&t, &dir).unwrap();
    let csv = std::fs::read_to_string(dir.join("success.csv")).unwrap();
    assert!(csv.lines().next().unwrap().starts_with("policy,arm,Spatial"));
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    assert!(md.contains("## Success rate"));
    assert!(md.lines().all(|l| !l.ends_with("||")), "{md}");
    let js: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("tables.json")).unwrap()).unwrap();
    assert_eq!(js.as_array().unwrap().len(), t.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn records_from_text() {
    let text: String = records().iter().map(|r| serde_json::to_string(r).unwrap() + "\n").collect();
    assert_eq!(parse_records(&text).unwrap().len(), records().len());
}

/// Every records file committed under results/ loads under the current schema, line by
/// line (no torn lines either).
#[test]
fn committed_records_follow_the_schema() {
    fn files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                files(&path, out);
            } else if path.file_name().is_some_and(|n| n == "records.jsonl") {
                out.push(path);
            }
        }
    }
    let mut found = Vec::new();
    files(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../results"), &mut found);
    assert!(!found.is_empty(), "no committed records under results/");
    for path in found {
        let text = std::fs::read_to_string(&path).unwrap();
        for (i, line) in text.lines().enumerate() {
            if let Err(e) = check_record(line) {
                panic!("{}:{}: {e}", path.display(), i + 1);
            }
        }
        assert!(!parse_records(&text).unwrap().is_empty(), "{}", path.display());
    }
}

/// `k` of `n` as the tables print it: a percentage with its 95% Wilson interval.
fn pct(k: u64, n: u64) -> String {
    let (lo, hi) = wilson(k, n, Z95);
    format!("{:.1} [{:.1}, {:.1}]", 100.0 * k as f64 / n as f64, 100.0 * lo, 100.0 * hi)
}

#[test]
fn an_oracle_arm_gets_its_rows_its_mcnemar_and_panets_online_accuracy() {
    let mut v = records();
    let without: Vec<String> = build_tables(&v).iter().map(|t| t.markdown()).collect();
    assert!(!without.concat().contains("oracle"), "no oracle rows without oracle records");
    // Oracle succeeds on 0..19 of the 20 paired episodes; PANet agrees with it on 3 of 4 steps.
    for i in 0..20 {
        let mut r = rec("libero_goal", i, "dp", "oracle", "full", i < 19);
        r.confusion = None;
        r.timeline = serde_json::from_value(json!({"labels": [3, 3, 4, 4], "panet": [3, 3, 4, 0], "oracle": [3, 3, 4, 4]})).unwrap();
        v.push(r);
    }
    let tables = build_tables(&v);
    let success = tables.iter().find(|t| t.name == "success").unwrap();
    let row = success.rows.iter().find(|r| r[1] == "w/ oracle").expect("an oracle row");
    assert!(row[4].starts_with("95.0 "), "{row:?}");
    let p = success.rows.iter().find(|r| r[1] == "McNemar p oracle vs nopg [Holm] (pairs: won / lost)").expect("its McNemar row");
    // 9 pairs won, none lost: 0.0039; one family with pg's two tests (Goal, average).
    let (po, pp) = (mcnemar_exact(0, 9), mcnemar_exact(0, 6));
    let adjusted = holm(&[po, po, pp, pp]).unwrap();
    assert_eq!(p[4], format!("{} [Holm {}] (20: 9 / 0)", p_value(po), p_value(adjusted[0])));
    let online = tables.iter().find(|t| t.name == "panet_online").unwrap();
    // The executed labels equal the oracle's on every step; PANet's one miss (pull -> idle)
    // is no push / pull swap.
    assert_eq!(online.rows, vec![vec!["libero_goal".to_string(), "dp".into(), pct(60, 80), pct(80, 80), "0.0".into(), "80".into()]]);
    // The records without the oracle render exactly as before.
    let again: Vec<String> = build_tables(&records()).iter().map(|t| t.markdown()).collect();
    assert_eq!(again, without);
}

#[test]
fn the_online_table_counts_the_policys_own_labels_and_panets_push_pull_swaps() {
    // PANet takes the push for a pull on step 1 and a pull for an idle on step 3; the policy
    // executed pushes where the oracle says pull on steps 1 and 2.
    let v: Vec<_> = (0..10)
        .map(|i| {
            let mut r = rec("libero_long", i, "fp", "oracle", "full", i < 5);
            r.confusion = None;
            r.timeline = serde_json::from_value(json!({"labels": [3, 3, 3, 0], "panet": [3, 3, 4, 4], "oracle": [3, 4, 4, 0]})).unwrap();
            r
        })
        .collect();
    let online = build_tables(&v).into_iter().find(|t| t.name == "panet_online").unwrap();
    // PANet: steps 0 and 2 right (20 / 40); the policy: steps 0 and 3 (20 / 40); of PANet's
    // 20 misses, the 10 of step 1 swap pull for push.
    assert_eq!(online.rows, vec![vec!["libero_long".to_string(), "fp".into(), pct(20, 40), pct(20, 40), "50.0".into(), "40".into()]]);
}

#[test]
fn guided_steps_table_counts_updates_that_raised_the_loss() {
    let mut v = records();
    assert!(build_tables(&v).iter().all(|t| t.name != "guided_steps"), "no table without the counts");
    // 20 guided episodes of 30 updates each; 3 of them raised the loss in every episode.
    for r in v.iter_mut().filter(|r| r.suite == "libero_goal" && r.arm == "pg" && r.taxonomy == "full" && !r.is_error()) {
        r.loss_before = Some(2.0);
        r.loss_after = Some(1.5);
        r.guided_steps = Some(30);
        r.loss_rises = Some(3);
    }
    let tables = build_tables(&v);
    let t = tables.iter().find(|t| t.name == "guided_steps").expect("the table");
    let (lo, hi) = wilson(60, 600, Z95);
    assert_eq!(t.rows, vec![vec!["libero_goal".to_string(), "dp".into(), "pg/full".into(), "2.000".into(), "1.500".into(),
                                 "600".into(), format!("10.0 [{:.1}, {:.1}]", 100.0 * lo, 100.0 * hi)]]);
    // More rises than updates is not a record.
    let mut bad = serde_json::to_value(&v[1]).unwrap();
    bad["loss_rises"] = json!(31);
    let err = check_record(&bad.to_string()).unwrap_err().to_string();
    assert!(err.contains("loss_rises"), "{err}");
}

fn guided(arm: &str, taxonomy: &str, updates: u64, rises: u64) -> EpisodeRecord {
    let mut r = rec("libero_goal", 0, "fp", arm, taxonomy, true);
    (r.guided_steps, r.loss_rises, r.loss_before, r.loss_after) = (Some(updates), Some(rises), Some(2.0), Some(1.0));
    r
}

#[test]
fn loss_rise_warnings_share_the_guided_steps_aggregation() {
    // pg/full: 3 of 20 updates rose (15%); oracle/full: 1 of 20 (5%); nopg is never guided.
    let v = vec![guided("pg", "full", 10, 1), guided("pg", "full", 10, 2), guided("oracle", "full", 20, 1), guided("nopg", "full", 0, 0)];
    assert!(loss_rise_warnings(&v, 0.2).is_empty());
    let w = loss_rise_warnings(&v, 0.1);
    assert_eq!(w.len(), 1);
    assert!(w[0].starts_with("warning: libero_goal fp pg/full: 3 of 20 guided updates (15%) raised the guidance loss"), "{}", w[0]);
    assert_eq!(loss_rise_warnings(&v, 0.0).len(), 2);
    let cells = guided_cells(&v);
    assert_eq!(cells.iter().map(|c| (c.arm.as_str(), c.updates, c.rises, c.episodes)).collect::<Vec<_>>(),
               vec![("oracle/full", 20, 1, 1), ("pg/full", 20, 3, 2)]);
    let table = build_tables(&v).into_iter().find(|t| t.name == "guided_steps").unwrap();
    assert_eq!(table.rows.len(), 2);
    assert_eq!(table.rows[1][3..6], ["2.000", "1.000", "20"]);
}
