//! The study's results files: JSON lines, one discharge per line (MODEL §5.2, §6). This is the contract
//! between the sweep tool that writes them and `granpile analyze` that reads them.
//!
//! ## One line, one discharge
//! ```json
//! {"model":"contact_length","rule":"chord","length":50,"seed":7,"width":3.5,"gap":3.6,"h0":14.2,"h":13.9,
//!  "outcome":"clogged","grains_before":612,"discharged":9,"engine":"native","version":"0.1.0",
//!  "scenario_hash":"9f2c…","variant":"","deposition_wall_s":81.2,"discharge_wall_s":3.4}
//! ```
//! - Required: `model`, `rule` (may be `null`), `length`, `seed`, `width`, `gap` (may be `null`), `h0`, `h`,
//!   `outcome`, `grains_before`, `discharged`, `engine`, `version`, `scenario_hash`. A nullable field must
//!   still be present, so that a writer that forgot it is caught rather than read as "no value". `h0`, `h`,
//!   `grains_before` and `discharged` are `null` only in a failed record (below).
//! - A task whose run stopped with an error (the overlap guard, a NaN or an infinity: MODEL §4.6, §5.1) is
//!   recorded with `"outcome": "failed"` and `"failure": {"stage": "deposition" | "discharge", "error":
//!   "...", "step": 4200, "grains": [17, 254]}` (`step` and `grains` where known). A failed deposition has
//!   one such line per width of its pile, with `h0`, `h`, `grains_before`, `discharged` and `gap` null; a
//!   failed discharge has the pile's `h0` and `grains_before`. Like the time-limit runs, failed ones are
//!   counted and left out of every statistic.
//! - Optional: `variant` (default `""`), `deposition_wall_s`, `discharge_wall_s`, `deposition_cpu_s`,
//!   `discharge_cpu_s` (the task's CPU time on its sweep thread, [`crate::study::cpu`]), `arch` (the clogging arch
//!   of a clogged discharge, `{"grains": 7, "span": 5.2, "height": 3.1}` as the sweep writes it, MODEL §6.4;
//!   `null` or absent when none was found or recorded).
//! - Unknown fields are ignored (forward compatibility: a later sweep tool may add fields).
//! - `model` is `none`, `fixed` or `contact_length` (`contact-length`, the spelling of `granpile deposit
//!   --model`, is accepted too); `rule` is `chord` or `overlap` for `contact_length` and `null` otherwise.
//! - Blank lines are skipped.
//!
//! ## Groups and duplicates
//! Records are grouped by model label ([`ModelLabel`]: model, rule, variant), then substrate length L, then
//! orifice width w. A pile is identified by (label, L, seed) and discharged once per width, so two records
//! with the same (label, L, seed, w) are duplicates: identical ones (every field but the wall-clock times,
//! which measure the machine and not the pile) are counted once, as happens when shards of a sweep overlap;
//! different ones are refused, naming both lines.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The rolling-resistance model of a record (MODEL §3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Model {
    /// No rolling resistance.
    #[serde(rename = "none")]
    None,
    /// A fixed contact length.
    #[serde(rename = "fixed")]
    Fixed,
    /// The contact length read from the contact (see [`Rule`]).
    #[serde(rename = "contact_length", alias = "contact-length")]
    ContactLength,
}

impl Model {
    /// The name in results files and labels.
    pub fn name(self) -> &'static str {
        match self {
            Model::None => "none",
            Model::Fixed => "fixed",
            Model::ContactLength => "contact_length",
        }
    }
}

/// How the contact-length model reads l_c from a contact (MODEL §3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// The overlap chord.
    Chord,
    /// The overlap depth.
    Overlap,
}

impl Rule {
    /// The name in results files and labels.
    pub fn name(self) -> &'static str {
        match self {
            Rule::Chord => "chord",
            Rule::Overlap => "overlap",
        }
    }
}

/// How a discharge ended (MODEL §5.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// An arch holds the remaining pile.
    Clogged,
    /// The pile above the orifice is gone.
    Emptied,
    /// The maximum simulated time was reached: neither; excluded from the statistics.
    TimeLimit,
    /// The run stopped with an error ([`Failure`]): no result; excluded from the statistics.
    Failed,
}

impl Outcome {
    /// Whether the run has a result for the statistics: clogged or emptied (not a time limit, not a
    /// failure).
    pub fn is_result(self) -> bool {
        matches!(self, Outcome::Clogged | Outcome::Emptied)
    }
}

/// Which stage of a task failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The pile's deposition: no discharge of that pile ran.
    Deposition,
    /// The discharge at this width.
    Discharge,
}

/// Why a task failed: the error that stopped its run (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Failure {
    /// The stage that failed.
    pub stage: Stage,
    /// The error's text (it names the step, the time, the grains and the fix).
    pub error: String,
    /// The engine's step count when the run stopped, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    /// The grains at fault (the non-finite one; the pair beyond the overlap guard), where known.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grains: Vec<u32>,
}

/// The clogging arch of a discharge (MODEL §6.4; [`crate::protocol::arch`]), as a sweep record carries it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArchRecord {
    /// Grains in the arch, foot to foot.
    pub grains: usize,
    /// Edge-to-edge span, in d.
    pub span: f64,
    /// Highest grain top of the arch, in d above the substrate's centre line.
    pub height: f64,
}

/// One discharge: one line of a results file (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Rolling-resistance model.
    pub model: Model,
    /// Contact-length reading (`contact_length` only, else `null`).
    #[serde(deserialize_with = "Option::deserialize")]
    pub rule: Option<Rule>,
    /// Substrate length L, in d.
    pub length: f64,
    /// Seed of the deposition: with (label, L) it names the pile.
    pub seed: u64,
    /// Requested orifice width w, in d.
    pub width: f64,
    /// Actual free gap between the remaining substrate disks, in d (`null` when a side has none left).
    #[serde(deserialize_with = "Option::deserialize")]
    pub gap: Option<f64>,
    /// Height over the centre before the discharge, in d (`null` for a failed deposition).
    #[serde(deserialize_with = "Option::deserialize")]
    pub h0: Option<f64>,
    /// Height over the centre after the discharge, in d (the order parameter, MODEL §6); `null` for a failed
    /// run.
    #[serde(deserialize_with = "Option::deserialize")]
    pub h: Option<f64>,
    /// How the discharge ended.
    pub outcome: Outcome,
    /// Free grains before the discharge (`null` for a failed deposition).
    #[serde(deserialize_with = "Option::deserialize")]
    pub grains_before: Option<usize>,
    /// Grains that left through the orifice (`null` for a failed run).
    #[serde(deserialize_with = "Option::deserialize")]
    pub discharged: Option<usize>,
    /// Engine that ran it.
    pub engine: String,
    /// granpile version that ran it.
    pub version: String,
    /// Fingerprint of the scenario (laws, protocol settings) that ran it.
    pub scenario_hash: String,
    /// Name of a parameter variation ("" for the reference parameters).
    #[serde(default)]
    pub variant: String,
    /// Wall time of the deposition, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deposition_wall_s: Option<f64>,
    /// Wall time of the discharge, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discharge_wall_s: Option<f64>,
    /// CPU time of the deposition, s (on its sweep thread; absent when the pile was resumed or reused).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deposition_cpu_s: Option<f64>,
    /// CPU time of the discharge, s (on its sweep thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discharge_cpu_s: Option<f64>,
    /// The clogging arch, for a clogged discharge whose sweep found one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arch: Option<ArchRecord>,
    /// Why the run failed, for `outcome: failed` (module docs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<Failure>,
}

impl Record {
    /// The model label of the record's group.
    pub fn label(&self) -> ModelLabel {
        ModelLabel {
            model: self.model,
            rule: self.rule,
            variant: self.variant.clone(),
        }
    }

    /// The fields in which two records differ, ignoring the wall-clock times (module docs).
    pub fn differences(&self, other: &Record) -> Vec<&'static str> {
        let mut d = Vec::new();
        let mut check = |same: bool, name| {
            if !same {
                d.push(name)
            }
        };
        check(self.model == other.model, "model");
        check(self.rule == other.rule, "rule");
        check(self.length == other.length, "length");
        check(self.seed == other.seed, "seed");
        check(self.width == other.width, "width");
        check(self.gap == other.gap, "gap");
        check(self.h0 == other.h0, "h0");
        check(self.h == other.h, "h");
        check(self.outcome == other.outcome, "outcome");
        check(self.grains_before == other.grains_before, "grains_before");
        check(self.discharged == other.discharged, "discharged");
        check(self.engine == other.engine, "engine");
        check(self.version == other.version, "version");
        check(self.scenario_hash == other.scenario_hash, "scenario_hash");
        check(self.variant == other.variant, "variant");
        check(self.arch == other.arch, "arch");
        check(self.failure == other.failure, "failure");
        d
    }

    /// Checks the values serde cannot: finite, positive lengths; the rule that goes with the model.
    fn validate(&self) -> std::result::Result<(), (&'static str, String)> {
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((name, format!("must be a finite number > 0 (in d), got {v}")))
            }
        };
        let non_negative = |name: &'static str, v: f64, unit: &str| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((
                    name,
                    format!("must be a finite number ≥ 0 ({unit}), got {v}"),
                ))
            }
        };
        positive("length", self.length)?;
        positive("width", self.width)?;
        if let Some(g) = self.gap {
            non_negative("gap", g, "in d")?;
        }
        match (self.outcome, &self.failure) {
            (Outcome::Failed, None) => {
                return Err((
                    "failure",
                    "a failed record says why: {\"stage\": ..., \"error\": ...}".into(),
                ))
            }
            (Outcome::Failed, Some(_)) => {}
            (o, Some(_)) => {
                return Err((
                    "failure",
                    format!("only a failed record has one; this one's outcome is {o:?}"),
                ))
            }
            (_, None) => {
                for (name, missing) in [
                    ("h0", self.h0.is_none()),
                    ("h", self.h.is_none()),
                    ("grains_before", self.grains_before.is_none()),
                    ("discharged", self.discharged.is_none()),
                ] {
                    if missing {
                        return Err((name, "null only in a failed record: give the value".into()));
                    }
                }
            }
        }
        if let Some(h0) = self.h0 {
            non_negative("h0", h0, "in d")?;
        }
        if let Some(h) = self.h {
            non_negative("h", h, "in d")?;
        }
        if let Some(t) = self.deposition_wall_s {
            non_negative("deposition_wall_s", t, "s")?;
        }
        if let Some(t) = self.discharge_wall_s {
            non_negative("discharge_wall_s", t, "s")?;
        }
        if let Some(t) = self.deposition_cpu_s {
            non_negative("deposition_cpu_s", t, "s")?;
        }
        if let Some(t) = self.discharge_cpu_s {
            non_negative("discharge_cpu_s", t, "s")?;
        }
        if let Some(a) = &self.arch {
            if a.grains == 0 {
                return Err((
                    "arch.grains",
                    "an arch has at least one grain, got 0".into(),
                ));
            }
            non_negative("arch.span", a.span, "in d")?;
            non_negative("arch.height", a.height, "in d")?;
        }
        if let (Some(out), Some(before)) = (self.discharged, self.grains_before) {
            if out > before {
                return Err((
                    "discharged",
                    format!(
                        "{out} grains discharged out of {before} (grains_before): cannot be more"
                    ),
                ));
            }
        }
        match (self.model, self.rule) {
            (Model::ContactLength, None) => Err((
                "rule",
                "the contact_length model needs its reading of l_c: \"chord\" or \"overlap\"".into(),
            )),
            (m @ (Model::None | Model::Fixed), Some(r)) => Err((
                "rule",
                format!(
                    "\"{}\" is a reading of the contact_length model; the {} model has none: give null",
                    r.name(),
                    m.name()
                ),
            )),
            _ => Ok(()),
        }
    }
}

/// A model label: model, contact-length rule and parameter variant, the first level of grouping.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ModelLabel {
    /// Rolling-resistance model.
    pub model: Model,
    /// Contact-length reading.
    pub rule: Option<Rule>,
    /// Parameter variant ("" for none).
    pub variant: String,
}

impl fmt::Display for ModelLabel {
    /// `model[/rule][:variant]`, e.g. `contact_length/chord`, `fixed:mu0.3`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.model.name())?;
        if let Some(r) = self.rule {
            write!(f, "/{}", r.name())?;
        }
        if !self.variant.is_empty() {
            write!(f, ":{}", self.variant)?;
        }
        Ok(())
    }
}

/// Where a record came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Source {
    /// The file.
    pub path: PathBuf,
    /// 1-based line number.
    pub line: usize,
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.path.display(), self.line)
    }
}

/// What was read from one file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FileSummary {
    /// The file.
    pub path: PathBuf,
    /// Records read (blank lines not counted).
    pub records: usize,
    /// Records that duplicated an identical earlier one and were counted once.
    pub duplicates: usize,
}

/// The records of all input files, duplicates merged.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Distinct records in reading order.
    pub records: Vec<Record>,
    /// Where each record was first read.
    pub sources: Vec<Source>,
    /// Per input file.
    pub files: Vec<FileSummary>,
}

impl Dataset {
    /// Identical duplicates counted once, over all files.
    pub fn duplicates(&self) -> usize {
        self.files.iter().map(|f| f.duplicates).sum()
    }
}

/// The identity of a discharge: (label, L, seed, w), with the lengths by their bits.
type Key = (ModelLabel, u64, u64, u64);

fn key(r: &Record) -> Key {
    (r.label(), r.length.to_bits(), r.seed, r.width.to_bits())
}

/// Reads one record from a line, or says which field is at fault.
pub fn parse_line(line: &str) -> std::result::Result<Record, (String, String)> {
    let de = &mut serde_json::Deserializer::from_str(line);
    let record: Record = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let full = inner.to_string();
        let suffix = format!(" at line {} column {}", inner.line(), inner.column());
        let message = match full.strip_suffix(&suffix) {
            Some(m) => format!("{m} (column {})", inner.column()),
            None => full,
        };
        // serde reports a missing field at the enclosing object: take the name from the message.
        // A syntax error leaves the path unknown ("?"): no field to name, the column says where.
        let missing = message
            .split_once("missing field `")
            .and_then(|(_, rest)| rest.split_once('`'))
            .map(|(name, _)| name.to_string());
        let field = if path.contains('?') {
            String::new()
        } else if path == "." || path.is_empty() {
            missing.unwrap_or_default()
        } else {
            match missing {
                // A field missing in a nested object (`arch`): name it by its full path.
                Some(name) => format!("{path}.{name}"),
                None => path,
            }
        };
        (field, message)
    })?;
    record
        .validate()
        .map_err(|(f, m)| (f.to_string(), m.to_string()))?;
    Ok(record)
}

fn at(source: &Source, field: &str) -> String {
    if field.is_empty() {
        source.to_string()
    } else {
        format!("{source}: field `{field}`")
    }
}

/// Reads and merges results files (module docs). Errors name file:line and the field; a file that cannot
/// be read is an I/O error.
pub fn load(paths: &[PathBuf]) -> Result<Dataset> {
    let mut set = Dataset {
        records: Vec::new(),
        sources: Vec::new(),
        files: Vec::new(),
    };
    let mut seen: HashMap<Key, usize> = HashMap::new();
    for path in paths {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let summary = read_into(&mut set, &mut seen, path, &bytes)?;
        set.files.push(summary);
    }
    if set.records.is_empty() {
        return Err(Error::input(
            "RESULTS",
            "no record in the results files: give JSON-lines files with one discharge per line",
        ));
    }
    Ok(set)
}

fn read_into(
    set: &mut Dataset,
    seen: &mut HashMap<Key, usize>,
    path: &Path,
    bytes: &[u8],
) -> Result<FileSummary> {
    let mut summary = FileSummary {
        path: path.to_path_buf(),
        records: 0,
        duplicates: 0,
    };
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let source = Source {
            path: path.to_path_buf(),
            line: i + 1,
        };
        let line = std::str::from_utf8(raw).map_err(|e| {
            Error::input(
                source.to_string(),
                format!("not UTF-8 text (byte {})", e.valid_up_to() + 1),
            )
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let record = parse_line(line)
            .map_err(|(field, message)| Error::input(at(&source, &field), message))?;
        summary.records += 1;
        match seen.get(&key(&record)) {
            Some(&j) => {
                let first = &set.records[j];
                let diff = record.differences(first);
                if !diff.is_empty() {
                    return Err(Error::input(
                        source.to_string(),
                        format!(
                            "duplicate of {} (model {}, L = {}, seed {}, w = {}) with a different {}: a pile \
                             is discharged once per width, so one of the two is wrong (or belongs to another \
                             variant: give it a `variant` name)",
                            set.sources[j],
                            record.label(),
                            record.length,
                            record.seed,
                            record.width,
                            diff.join(", ")
                        ),
                    ));
                }
                summary.duplicates += 1;
            }
            None => {
                seen.insert(key(&record), set.records.len());
                set.records.push(record);
                set.sources.push(source);
            }
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: &str = r#"{"model":"contact_length","rule":"chord","length":50,"seed":7,"width":3.5,"gap":3.6,"h0":14.2,"h":13.9,"outcome":"clogged","grains_before":612,"discharged":9,"engine":"native","version":"0.1.0","scenario_hash":"abc"}"#;

    fn with(field: &str, value: &str) -> String {
        let mut v: serde_json::Value = serde_json::from_str(LINE).unwrap();
        if value == "<remove>" {
            v.as_object_mut().unwrap().remove(field);
        } else {
            v[field] = serde_json::from_str(value).unwrap();
        }
        v.to_string()
    }

    #[test]
    fn reads_the_documented_line_and_ignores_unknown_fields() {
        let r = parse_line(LINE).unwrap();
        assert_eq!(r.model, Model::ContactLength);
        assert_eq!(r.rule, Some(Rule::Chord));
        assert_eq!(r.variant, "");
        assert_eq!(r.label().to_string(), "contact_length/chord");
        assert!(parse_line(&with("new_field", "[1,2]")).is_ok());
        let r = parse_line(&with("model", "\"contact-length\"")).unwrap();
        assert_eq!(r.model, Model::ContactLength);
        let r = parse_line(&with("variant", "\"mu0.3\"")).unwrap();
        assert_eq!(r.label().to_string(), "contact_length/chord:mu0.3");
    }

    #[test]
    fn names_the_field_at_fault() {
        let field = |line: &str| parse_line(line).unwrap_err().0;
        assert_eq!(field(&with("h0", "<remove>")), "h0");
        assert_eq!(field(&with("h0", "\"tall\"")), "h0");
        assert_eq!(field(&with("outcome", "\"stuck\"")), "outcome");
        assert_eq!(field(&with("model", "\"soft\"")), "model");
        assert_eq!(field(&with("seed", "-1")), "seed");
        // Nullable but required.
        assert_eq!(field(&with("gap", "<remove>")), "gap");
        assert!(parse_line(&with("gap", "null")).is_ok());
        assert_eq!(field(&with("width", "0")), "width");
        assert_eq!(field(&with("h", "-0.5")), "h");
        assert_eq!(field(&with("rule", "null")), "rule");
        assert_eq!(field(&with("discharged", "1000")), "discharged");
        let fixed_with_rule = with("model", "\"fixed\"");
        assert_eq!(field(&fixed_with_rule), "rule");
        assert_eq!(field("{\"model\": \"none\""), "");
    }

    #[test]
    fn a_failed_record_says_why_and_only_it_may_lack_a_result() {
        let failure = r#"{"stage": "deposition", "error": "deposition.overlap_guard.fixed: at step 9", "step": 9, "grains": [3, 1]}"#;
        let mut v: serde_json::Value = serde_json::from_str(LINE).unwrap();
        for k in ["h0", "h", "grains_before", "discharged", "gap"] {
            v[k] = serde_json::Value::Null;
        }
        v["outcome"] = "failed".into();
        v["failure"] = serde_json::from_str(failure).unwrap();
        let r = parse_line(&v.to_string()).unwrap();
        assert_eq!(r.outcome, Outcome::Failed);
        assert!(!r.outcome.is_result());
        let f = r.failure.as_ref().unwrap();
        assert_eq!(
            (f.stage, f.step, f.grains.clone()),
            (Stage::Deposition, Some(9), vec![3, 1])
        );
        assert_eq!(parse_line(&serde_json::to_string(&r).unwrap()).unwrap(), r);
        // Without its failure, or a result without its values, or a failure on a result: named.
        let field = |v: &serde_json::Value| parse_line(&v.to_string()).unwrap_err().0;
        let mut no_why = v.clone();
        no_why.as_object_mut().unwrap().remove("failure");
        assert_eq!(field(&no_why), "failure");
        let mut not_failed = v.clone();
        not_failed["outcome"] = "clogged".into();
        assert_eq!(field(&not_failed), "failure");
        not_failed.as_object_mut().unwrap().remove("failure");
        assert_eq!(field(&not_failed), "h0");
        assert_eq!(
            field(&serde_json::from_str(&with("h", "null")).unwrap()),
            "h"
        );
        let mut bad_stage = v.clone();
        bad_stage["failure"]["stage"] = "rain".into();
        assert_eq!(field(&bad_stage), "failure.stage");
    }

    #[test]
    fn differences_ignore_wall_times_only() {
        let a = parse_line(LINE).unwrap();
        let mut b = a.clone();
        b.discharge_wall_s = Some(3.0);
        assert!(a.differences(&b).is_empty());
        b.h = Some(1.0);
        b.version = "0.2.0".into();
        assert_eq!(a.differences(&b), vec!["h", "version"]);
    }
}
