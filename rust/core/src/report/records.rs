//! Episode records (one JSON object per line, written by the benchmark runner) and
//! their keys. Field names follow the project's design card: `suite`, `task`,
//! `init_state`, `seed`, `policy`, `arm` (`pg` / `nopg`), `taxonomy`, and for chains
//! `chain`; then the outcome and optional statistics.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

fn full() -> String {
    "full".to_string()
}

/// One episode (or one chain) of one arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub suite: String,
    /// Task id or name, as the runner wrote it.
    pub task: serde_json::Value,
    pub init_state: i64,
    pub seed: i64,
    pub policy: String,
    pub arm: String,
    #[serde(default = "full")]
    pub taxonomy: String,
    #[serde(default)]
    pub chain: Option<i64>,
    /// Suites: did the episode succeed.
    #[serde(default)]
    pub success: Option<bool>,
    /// Chains: subtasks completed in a row, 0..=5.
    #[serde(default)]
    pub completed: Option<u32>,
    /// Set when the episode raised; such records count as errors, not failures.
    #[serde(default)]
    pub error: Option<serde_json::Value>,
    /// Counts of the executed actions' hard labels (full taxonomy, 8 entries).
    #[serde(default)]
    pub label_hist: Option<Vec<u64>>,
    /// PANet argmax vs executed hard label counts, rows true (8 x 8).
    #[serde(default)]
    pub confusion: Option<Vec<Vec<u64>>>,
    /// Mean milliseconds per sampled chunk, and the number of chunks.
    #[serde(default)]
    pub sample_ms: Option<f64>,
    #[serde(default)]
    pub chunks: Option<u64>,
}

impl EpisodeRecord {
    /// The episode's identity without the arm: what pairs a PG episode with its twin.
    pub fn pair_key(&self) -> (String, String, i64, i64, String, Option<i64>) {
        (self.suite.clone(), self.task.to_string(), self.init_state, self.seed, self.policy.clone(), self.chain)
    }

    pub fn is_error(&self) -> bool {
        self.error.as_ref().is_some_and(|e| !e.is_null())
    }
}

/// Parses JSON lines. A last line without its newline that does not parse is the
/// trace of a killed writer and is skipped; any other bad line is an error naming it.
/// Later records with the same key (arm and taxonomy included) replace earlier ones.
pub fn parse_records(text: &str) -> Result<Vec<EpisodeRecord>> {
    let mut by_key: BTreeMap<(String, String, i64, i64, String, Option<i64>, String, String), usize> = BTreeMap::new();
    let mut out: Vec<EpisodeRecord> = Vec::new();
    let lines: Vec<&str> = text.split('\n').collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let rec: EpisodeRecord = match serde_json::from_str(line) {
            Ok(r) => r,
            Err(_) if i == lines.len() - 1 => continue,
            Err(e) => return Err(Error::Records(format!("line {}: {e}", i + 1))),
        };
        let (s, t, init, seed, p, c) = rec.pair_key();
        let key = (s, t, init, seed, p, c, rec.arm.clone(), rec.taxonomy.clone());
        match by_key.get(&key) {
            Some(&j) => out[j] = rec,
            None => {
                by_key.insert(key, out.len());
                out.push(rec);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: &str = r#"{"suite":"libero_goal","task":3,"init_state":0,"seed":1,"policy":"dp","arm":"pg","success":true}"#;

    #[test]
    fn parses_skips_a_torn_tail_and_dedupes() {
        let text = format!("{A}\n{}\n{{\"suite\":\"libero_go", A.replace("true", "false"));
        let r = parse_records(&text).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].success, Some(false));
        assert_eq!(r[0].taxonomy, "full");
    }

    #[test]
    fn a_bad_middle_line_is_an_error() {
        let text = format!("{A}\nnot json\n{A}\n");
        match parse_records(&text) {
            Err(Error::Records(m)) => assert!(m.starts_with("line 2"), "{m}"),
            other => panic!("{other:?}"),
        }
    }
}
