//! The episode-record schema, version [`RECORD_SCHEMA_VERSION`]: one JSON object per
//! line of `records.jsonl`, written by the benchmark runner and read by the tables and
//! the nightly trend. The core owns it: the Python writer checks each line with
//! [`check_record`] before writing it, and every reader goes through [`parse_lines`].
//!
//! An outcome record holds the episode's key (`suite`, `task`, `init_state`, `seed`,
//! `policy`, `arm`, `taxonomy`, `chain`), exactly one outcome (`success` for the LIBERO
//! suites, `completed` for chains) and the runner's statistics. An error record (the
//! episode raised) holds the key, `error` and `wall_s`. Unknown fields are errors, so a
//! misspelt field cannot silently drop out of the tables; the statistics stay optional
//! because the tables need only the key and the outcome.

use crate::error::{Error, Result};
use crate::labels::primitive::{Primitive, Taxonomy};
use serde::{Deserialize, Serialize};
use serde_json::error::Category;
use std::collections::BTreeMap;

/// Version of the schema below; bump it with any change a reader must know about.
pub const RECORD_SCHEMA_VERSION: u32 = 1;

/// Subtasks per chain: `completed` counts at most this many in a row.
pub const CHAIN_LENGTH: u32 = 5;

/// The arms of a paired comparison: without primitive guidance, guided by PANet, guided
/// by the oracle target (the expert's intended primitive), and guided toward a primitive
/// drawn at random per chunk (the placebo: the same nudge without the primitive). `oracle`
/// and `placebo` are new in schema version 1 without a bump: older records never carry them.
pub const ARMS: [&str; 4] = ["nopg", "pg", "oracle", "placebo"];

/// Entries of `label_hist`, and rows and columns of `confusion`: the full taxonomy.
const N_LABELS: usize = Primitive::ALL.len();

/// Why an episode produced no outcome: the Python exception it raised.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordError {
    #[serde(rename = "type")]
    pub kind: String,
    pub message: String,
    pub traceback: String,
}

/// Per executed action: its hard label and, for guided full-taxonomy episodes, PANet's
/// argmax (empty otherwise); for the oracle arm also the oracle's class (its guidance
/// target), so PANet's accuracy on visited states is read from the same record, and for
/// the placebo arm the class it was guided toward.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timeline {
    pub labels: Vec<u8>,
    pub panet: Vec<u8>,
    /// Optional, so records written before the oracle arm still parse (schema v1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<Vec<u8>>,
    /// The placebo arm's drawn class per executed action (optional like `oracle`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placebo: Option<Vec<u8>>,
}

/// Declares [`EpisodeRecord`] and, from the same field list, `field_type_error`, which
/// finds the field whose value has the wrong type: serde_json's own message for that
/// case names the expected type but not the field.
macro_rules! record_struct {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* pub $f:ident: $t:ty,)* }) => {
        $(#[$m])*
        pub struct $name { $($(#[$fm])* pub $f: $t,)* }

        impl $name {
            fn field_type_error(obj: &serde_json::Map<String, serde_json::Value>) -> Option<String> {
                $(if let Some(Err(e)) = obj.get(stringify!($f)).map(<$t as Deserialize>::deserialize) {
                    return Some(format!("field `{}`: {e}", stringify!($f)));
                })*
                None
            }
        }
    };
}

fn full() -> String {
    Taxonomy::Full.name().to_string()
}

record_struct! {
    /// One episode (or one chain) of one arm.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct EpisodeRecord {
        pub suite: String,
        pub task: i64,
        pub init_state: i64,
        pub seed: i64,
        pub policy: String,
        /// One of [`ARMS`].
        pub arm: String,
        /// A taxonomy name; records older than the ablation have none and mean `full`.
        #[serde(default = "full")]
        pub taxonomy: String,
        /// The chain's index (chains only).
        #[serde(default)]
        pub chain: Option<i64>,
        /// Suites: did the episode succeed.
        #[serde(default)]
        pub success: Option<bool>,
        /// Chains: subtasks completed in a row, 0..=[`CHAIN_LENGTH`].
        #[serde(default)]
        pub completed: Option<u32>,
        /// Set when the episode raised; such records count as errors, not failures.
        #[serde(default)]
        pub error: Option<RecordError>,
        /// Executed actions (policy steps).
        #[serde(default)]
        pub steps: Option<u64>,
        /// Sampled chunks, and the mean milliseconds per chunk.
        #[serde(default)]
        pub chunks: Option<u64>,
        #[serde(default)]
        pub sample_ms: Option<f64>,
        /// Counts of the executed actions' hard labels (full taxonomy, 8 entries).
        #[serde(default)]
        pub label_hist: Option<Vec<u64>>,
        #[serde(default)]
        pub timeline: Option<Timeline>,
        /// Executed hard label (rows) vs PANet argmax (columns) counts, 8 x 8; guided
        /// full-taxonomy episodes only.
        #[serde(default)]
        pub confusion: Option<Vec<Vec<u64>>>,
        /// Mean guidance loss before and after the guided updates (guided episodes).
        #[serde(default)]
        pub loss_before: Option<f64>,
        #[serde(default)]
        pub loss_after: Option<f64>,
        /// Wall-clock seconds of the episode.
        #[serde(default)]
        pub wall_s: Option<f64>,
        /// MuJoCo's warnings during the episode (`mjWARN_...` name -> count), present only
        /// when there was one. Added within version 1: an optional field, so every earlier
        /// record still parses (and one written from Rust without it has no such key).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub mujoco_warnings: Option<BTreeMap<String, u64>>,
        /// Guided updates applied in the episode (chunks x guided denoising steps), and how
        /// many of them left the guidance loss at the clean estimate higher than before
        /// (the step overshot). Guided episodes; added within version 1 (optional).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub guided_steps: Option<u64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub loss_rises: Option<u64>,
        /// Guided updates whose step the backtracking rule halved, and those it rejected
        /// (the sample did not move); the mean largest move of one action per update, in
        /// physical units (issue 15 §0). Guided episodes; optional within version 1.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub steps_shrunk: Option<u64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub steps_rejected: Option<u64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub step_len: Option<f64>,
        /// Mean entropy (nats) of the guidance's soft distribution over the executed
        /// actions: near ln(classes) the objective cannot tell primitives apart.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub soft_entropy: Option<f64>,
        /// The executed actions of the first chunk (k x A). An arm's first chunk and its
        /// twin's start from one state and one noise, so their difference is exactly what
        /// guidance changed.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pub first_chunk: Option<Vec<Vec<f64>>>,
    }
}

/// An episode's identity without the arm and taxonomy: what pairs a PG episode with its
/// no-PG twin.
pub type PairKey = (String, i64, i64, i64, String, Option<i64>);

impl EpisodeRecord {
    pub fn pair_key(&self) -> PairKey {
        (self.suite.clone(), self.task, self.init_state, self.seed, self.policy.clone(), self.chain)
    }

    pub fn is_error(&self) -> bool {
        self.error.is_some()
    }

    /// The checks beyond types (for a record built in Rust; parsing runs them too).
    pub fn validate(&self) -> Result<()> {
        self.check().map_err(Error::Records)
    }

    /// The first rule of the schema this record breaks, naming the field.
    fn check(&self) -> std::result::Result<(), String> {
        if !ARMS.contains(&self.arm.as_str()) {
            return Err(format!("field `arm`: {:?} is not one of {}", self.arm, ARMS.join(", ")));
        }
        Taxonomy::parse(&self.taxonomy).map_err(|e| format!("field `taxonomy`: {e}"))?;
        match (self.success, self.completed) {
            (Some(_), Some(_)) => return Err("fields `success` and `completed` are both set; a record has one outcome".into()),
            (None, None) if !self.is_error() => {
                return Err("no outcome: an episode sets `success`, a chain `completed` (or the record is an `error`)".into())
            }
            _ => {}
        }
        if let Some(c) = self.completed.filter(|c| *c > CHAIN_LENGTH) {
            return Err(format!("field `completed`: {c} exceeds the chain length {CHAIN_LENGTH}"));
        }
        if let Some(h) = self.label_hist.as_ref().filter(|h| h.len() != N_LABELS) {
            return Err(format!("field `label_hist`: expected {N_LABELS} counts, got {}", h.len()));
        }
        if let Some(m) = &self.confusion {
            if m.len() != N_LABELS || m.iter().any(|r| r.len() != N_LABELS) {
                let rows: Vec<usize> = m.iter().map(Vec::len).collect();
                return Err(format!("field `confusion`: expected {N_LABELS} x {N_LABELS} counts, got rows of {rows:?}"));
            }
        }
        if let Some(t) = &self.timeline {
            let empty = Vec::new();
            for (what, ids) in [("labels", &t.labels), ("panet", &t.panet), ("oracle", t.oracle.as_ref().unwrap_or(&empty)),
                                ("placebo", t.placebo.as_ref().unwrap_or(&empty))] {
                if let Some(bad) = ids.iter().find(|i| usize::from(**i) >= N_LABELS) {
                    return Err(format!("field `timeline.{what}`: label {bad} is not a primitive id 0..{N_LABELS}"));
                }
            }
        }
        if let (Some(r), n) = (self.loss_rises, self.guided_steps.unwrap_or(0)) {
            if r > n {
                return Err(format!("field `loss_rises`: {r} exceeds `guided_steps` ({n})"));
            }
        }
        for (name, v) in [("steps_shrunk", self.steps_shrunk), ("steps_rejected", self.steps_rejected)] {
            if let Some(v) = v.filter(|v| *v > self.guided_steps.unwrap_or(0)) {
                return Err(format!("field `{name}`: {v} exceeds `guided_steps` ({})", self.guided_steps.unwrap_or(0)));
            }
        }
        if let Some(bad) = self.first_chunk.iter().flatten().flatten().find(|v| !v.is_finite()) {
            return Err(format!("field `first_chunk`: {bad} is not finite"));
        }
        let floats = [
            ("sample_ms", self.sample_ms),
            ("loss_before", self.loss_before),
            ("loss_after", self.loss_after),
            ("wall_s", self.wall_s),
            ("step_len", self.step_len),
            ("soft_entropy", self.soft_entropy),
        ];
        if let Some((name, v)) = floats.iter().find_map(|(n, v)| v.filter(|v| !v.is_finite()).map(|v| (n, v))) {
            return Err(format!("field `{name}`: {v} is not finite"));
        }
        Ok(())
    }
}

/// Why one line is not a record.
enum LineError {
    /// Not complete JSON: a killed writer's torn line when it is the last one.
    Malformed(String),
    /// JSON, but not a valid record.
    Invalid(String),
}

/// Python's `json` writes non-finite floats as the bare tokens NaN / Infinity, which are
/// not JSON; name them (and the field they are the value of) instead of failing on a
/// "syntax error".
fn non_finite_token(line: &str, column: usize) -> Option<String> {
    let at = column.checked_sub(1)?;
    let token = ["NaN", "Infinity"].into_iter().find(|t| line.get(at..).is_some_and(|s| s.starts_with(t)))?;
    let before = line[..at].trim_end_matches('-').trim_end();
    let field = before.strip_suffix(':').map(str::trim_end).and_then(|s| s.strip_suffix('"')).and_then(|s| s.rsplit_once('"')).map(|(_, f)| f);
    Some(match field {
        Some(f) => format!("field `{f}`: {token} is not finite (and not JSON)"),
        None => format!("{token} at column {column} is not finite (and not JSON)"),
    })
}

fn parse_line(line: &str) -> std::result::Result<EpisodeRecord, LineError> {
    match serde_json::from_str::<EpisodeRecord>(line) {
        Ok(rec) => rec.check().map(|()| rec).map_err(LineError::Invalid),
        Err(e) if matches!(e.classify(), Category::Syntax | Category::Eof) => match non_finite_token(line, e.column()) {
            Some(msg) => Err(LineError::Invalid(msg)),
            None => Err(LineError::Malformed(e.to_string())),
        },
        // A type error: find the field (missing and unknown fields are named already).
        Err(e) => {
            let obj: Option<serde_json::Map<String, serde_json::Value>> = serde_json::from_str(line).ok();
            Err(LineError::Invalid(obj.as_ref().and_then(EpisodeRecord::field_type_error).unwrap_or_else(|| e.to_string())))
        }
    }
}

/// Checks one line (without its newline) against the schema; the error says why not.
pub fn check_record(line: &str) -> Result<EpisodeRecord> {
    parse_line(line).map_err(|(LineError::Malformed(m) | LineError::Invalid(m))| Error::Records(m))
}

/// The records of a JSON-lines text with the lines they came from, in file order.
///
/// A last line that is not complete JSON (no newline after it) is the trace of a killed
/// writer and is skipped; any other bad line is an error naming the line and the field.
/// A later record with the same key (arm and taxonomy included) replaces an earlier one
/// in its place, so a resumed or re-run episode counts once.
pub fn parse_lines(text: &str) -> Result<Vec<(&str, EpisodeRecord)>> {
    let mut by_key: BTreeMap<(PairKey, String, String), usize> = BTreeMap::new();
    let mut out: Vec<(&str, EpisodeRecord)> = Vec::new();
    let lines: Vec<&str> = text.split('\n').collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let rec = match parse_line(line) {
            Ok(r) => r,
            Err(LineError::Malformed(_)) if i == lines.len() - 1 => continue,
            Err(LineError::Malformed(m) | LineError::Invalid(m)) => return Err(Error::Records(format!("line {}: {m}", i + 1))),
        };
        let key = (rec.pair_key(), rec.arm.clone(), rec.taxonomy.clone());
        match by_key.get(&key) {
            Some(&j) => out[j] = (line, rec),
            None => {
                by_key.insert(key, out.len());
                out.push((line, rec));
            }
        }
    }
    Ok(out)
}

/// [`parse_lines`] without the lines.
pub fn parse_records(text: &str) -> Result<Vec<EpisodeRecord>> {
    Ok(parse_lines(text)?.into_iter().map(|(_, r)| r).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: &str = r#"{"suite":"libero_goal","task":3,"init_state":0,"seed":1,"policy":"dp","arm":"pg","success":true}"#;

    fn err_of(line: &str) -> String {
        match check_record(line) {
            Err(Error::Records(m)) => m,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn parses_skips_a_torn_tail_and_dedupes() {
        let text = format!("{A}\n{}\n{{\"suite\":\"libero_go", A.replace("true", "false"));
        let r = parse_lines(&text).unwrap();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].1.success, Some(false));
        assert_eq!(r[0].0, A.replace("true", "false"));
        assert_eq!(r[0].1.taxonomy, "full");
        // Torn inside a number: not JSON either.
        assert_eq!(parse_records(&format!("{A}\n{{\"suite\":\"libero_goal\",\"wall_s\":2.")).unwrap().len(), 1);
    }

    #[test]
    fn a_bad_middle_line_is_an_error() {
        for bad in ["not json", &A.replace("\"seed\":1", "\"seed\":\"1\"")] {
            match parse_records(&format!("{A}\n{bad}\n{A}\n")) {
                Err(Error::Records(m)) => assert!(m.starts_with("line 2: "), "{m}"),
                other => panic!("{other:?}"),
            }
        }
        // A complete last line that breaks the schema is not torn.
        assert!(parse_records(&format!("{A}\n{}", A.replace("true", "1"))).is_err());
    }

    #[test]
    fn errors_name_the_field() {
        assert!(err_of(&A.replace("\"seed\"", "\"sed\"")).contains("unknown field `sed`"));
        assert!(err_of(&A.replace("\"seed\":1,", "")).contains("missing field `seed`"));
        assert!(err_of(&A.replace("\"seed\":1", "\"seed\":\"1\"")).starts_with("field `seed`: invalid type"));
        let hist = A.replace('}', r#","label_hist":[1,2,3,4,5,6,7]}"#);
        assert!(err_of(&hist).starts_with("field `label_hist`: expected 8"));
        let conf = A.replace('}', r#","confusion":[[0,0,0,0,0,0,0,0]]}"#);
        assert!(err_of(&conf).starts_with("field `confusion`"));
        assert!(err_of(&A.replace('}', r#","completed":2}"#)).contains("both set"));
        assert!(err_of(&A.replace("\"success\":true", "\"completed\":6")).starts_with("field `completed`: 6 exceeds"));
        assert!(err_of(&A.replace("\"success\":true", "\"steps\":3")).starts_with("no outcome"));
        assert!(err_of(&A.replace('}', r#","sample_ms":NaN}"#)).starts_with("field `sample_ms`: NaN"));
        assert!(err_of(&A.replace('}', r#","wall_s": -Infinity}"#)).starts_with("field `wall_s`: Infinity"));
        assert!(err_of(&A.replace("\"pg\"", "\"guided\"")).starts_with("field `arm`"));
        assert!(err_of(&A.replace('}', r#","timeline":{"labels":[9],"panet":[]}}"#)).starts_with("field `timeline.labels`"));
        let bad_error = A.replace("\"success\":true", r#""error":{"type":"X","message":"m"}"#);
        assert!(err_of(&bad_error).starts_with("field `error`: missing field `traceback`"));
    }

    #[test]
    fn mujoco_warnings_are_optional_counts() {
        let w = A.replace('}', r#","mujoco_warnings":{"mjWARN_CNSTRFULL":60,"mjWARN_CONTACTFULL":2}}"#);
        let r = check_record(&w).unwrap();
        assert_eq!(r.mujoco_warnings.as_ref().unwrap()["mjWARN_CNSTRFULL"], 60);
        assert_eq!(check_record(A).unwrap().mujoco_warnings, None);
        assert!(!serde_json::to_string(&check_record(A).unwrap()).unwrap().contains("mujoco_warnings"));
        assert!(err_of(&A.replace('}', r#","mujoco_warnings":{"mjWARN_BADQACC":-1}}"#)).starts_with("field `mujoco_warnings`"));
    }

    #[test]
    fn error_records_need_no_outcome() {
        let e = A.replace("\"success\":true", r#""error":{"type":"X","message":"m","traceback":"t"},"wall_s":0.5"#);
        assert!(check_record(&e).unwrap().is_error());
        assert!(!check_record(&A.replace('}', r#","error":null}"#)).unwrap().is_error());
        // A record built in Rust is checked by the same rules.
        let mut r = check_record(A).unwrap();
        r.validate().unwrap();
        r.completed = Some(1);
        assert!(matches!(r.validate(), Err(Error::Records(m)) if m.contains("both set")));
    }
}
