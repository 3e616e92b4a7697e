//! Which runs a report covers, and where each of their steps' rows live in the lake's tables.
//!
//! A step served from the step cache wrote nothing itself: its rows are those of the step (same step hash)
//! in the run that computed it (the step record's `source_run`). Reports follow that link, so a pipeline whose clone was
//! trained by an earlier run still plots the clone's learning curve.

use std::collections::BTreeMap;

use wriggler_lake::polars::prelude::DataFrame;
use wriggler_lake::record::StepRecord;
use wriggler_lake::{Lake, LakeError, RunStatus, f64_column, sql, str_column};

use crate::ReportError;

/// SQL string literal.
pub fn quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', "''"))
}

/// One step of a reported run, and where its rows are.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRef {
    /// The run the report covers.
    pub run: String,
    /// The step id in that run.
    pub step: String,
    /// The plugin, e.g. `model/lstm`.
    pub plugin: String,
    /// The run whose table partitions hold the step's rows.
    pub data_run: String,
    /// The step id there.
    pub data_step: String,
}

/// A run the report covers.
#[derive(Clone, Debug, PartialEq)]
pub struct RunInfo {
    /// Run id.
    pub run: String,
    /// The pipeline file it came from.
    pub pipeline: String,
    /// Status of its latest attempt (none: the run has no record).
    pub status: Option<RunStatus>,
    /// Its steps, in step-id order.
    pub steps: Vec<StepRef>,
}

fn column(frame: &DataFrame, name: &str) -> Result<Vec<String>, ReportError> {
    str_column(frame, name)
        .map(|c| c.into_iter().map(Option::unwrap_or_default).collect())
        .map_err(|message| ReportError::Table {
            table: name.into(),
            message,
        })
}

/// The ids of the lake's runs (folders under `runs/` with a `run.json`), sorted.
fn run_ids(lake: &Lake) -> Result<Vec<String>, ReportError> {
    let dir = lake.root().join("runs");
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(LakeError::Read { path: dir, source }.into()),
    };
    let mut ids: Vec<String> = entries
        .filter_map(Result::ok)
        .filter(|e| e.path().join("run.json").is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    ids.sort();
    Ok(ids)
}

/// Resolves run ids and patterns (`*` matches anything) to runs of the lake. Patterns that match nothing are
/// returned as notes; if nothing matches at all, the error lists the lake's runs.
///
/// Runs and steps come from the run folders' records (`runs/<run>/run.json`, `runs/<run>/steps/*.json`), not
/// the `runs` / `steps` tables, so that a report step sees the run it is part of.
pub fn resolve_runs(
    lake: &Lake,
    patterns: &[String],
) -> Result<(Vec<RunInfo>, Vec<String>), ReportError> {
    let all = run_ids(lake)?;
    let mut notes = Vec::new();
    let mut chosen: Vec<String> = Vec::new();
    for pattern in patterns {
        let matched: Vec<&String> = all.iter().filter(|run| matches(pattern, run)).collect();
        if matched.is_empty() {
            notes.push(format!(
                "no run {pattern:?} in the lake {}",
                lake.root().display()
            ));
        }
        for run in matched {
            if !chosen.contains(run) {
                chosen.push(run.clone());
            }
        }
    }
    if chosen.is_empty() {
        return Err(ReportError::NoRuns {
            lake: lake.root().to_path_buf(),
            asked: patterns.join(", "),
            available: if all.is_empty() {
                "none".into()
            } else {
                all.join(", ")
            },
        });
    }
    let mut out = Vec::new();
    for run in chosen {
        let record = lake.read_run_record(&run)?;
        let (pipeline, status) =
            record.map_or_else(Default::default, |r| (r.pipeline, Some(r.status)));
        let steps = steps_of(lake, &run)?;
        out.push(RunInfo {
            run,
            pipeline,
            status,
            steps,
        });
    }
    Ok((out, notes))
}

/// Glob match with `*` only.
pub fn matches(pattern: &str, text: &str) -> bool {
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == text;
    }
    let mut rest = text;
    for (i, part) in parts.iter().enumerate() {
        if i == 0 {
            let Some(r) = rest.strip_prefix(part) else {
                return false;
            };
            rest = r;
        } else if i == parts.len() - 1 {
            return rest.ends_with(part);
        } else {
            let Some(at) = rest.find(part) else {
                return false;
            };
            rest = &rest[at + part.len()..];
        }
    }
    true
}

fn steps_of(lake: &Lake, run: &str) -> Result<Vec<StepRef>, ReportError> {
    let mut out = Vec::new();
    // Several steps often come from one earlier run: its records are read once.
    let mut sources: BTreeMap<String, Vec<(String, StepRecord)>> = BTreeMap::new();
    let records: Vec<(String, StepRecord)> = lake.step_records(run)?;
    for (step, record) in records {
        let (data_run, data_step) = if record.source_run == run {
            (run.to_string(), step.clone())
        } else {
            if !sources.contains_key(&record.source_run) {
                let records = lake.step_records(&record.source_run)?;
                sources.insert(record.source_run.clone(), records);
            }
            // The computing run's record of the same step hash names the step its rows are filed under.
            let source = sources[&record.source_run]
                .iter()
                .find(|(_, r)| r.step_hash == record.step_hash && r.source_run == record.source_run)
                .map_or(record.step_id.clone(), |(id, _)| id.clone());
            (record.source_run.clone(), source)
        };
        out.push(StepRef {
            run: run.to_string(),
            step,
            plugin: record.plugin,
            data_run,
            data_step,
        });
    }
    Ok(out)
}

/// The SQL condition selecting `steps`' rows of a table whose step column is `step_column`.
pub fn step_filter(steps: &[&StepRef], step_column: &str) -> String {
    if steps.is_empty() {
        return "FALSE".into();
    }
    steps
        .iter()
        .map(|s| {
            format!(
                "(run = {} AND {step_column} = {})",
                quote(&s.data_run),
                quote(&s.data_step)
            )
        })
        .collect::<Vec<_>>()
        .join(" OR ")
}

/// Runs `query`, treating a table the lake does not have as no rows.
pub fn query_or_empty(lake: &Lake, query: &str) -> Result<Option<DataFrame>, ReportError> {
    match sql(lake, query) {
        Ok(frame) if frame.height() > 0 => Ok(Some(frame)),
        Ok(_) | Err(LakeError::UnknownTable { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// A text column of a query result (nulls as empty).
pub fn texts(frame: &DataFrame, name: &str) -> Result<Vec<String>, ReportError> {
    column(frame, name)
}

/// A numeric column of a query result (nulls as NaN).
pub fn numbers(frame: &DataFrame, name: &str) -> Result<Vec<f64>, ReportError> {
    f64_column(frame, name)
        .map(|c| c.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        .map_err(|message| ReportError::Table {
            table: name.into(),
            message,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glob_patterns_match_prefixes_suffixes_and_middles() {
        assert!(matches("clone-depth-*", "clone-depth-06c0d048d3"));
        assert!(!matches("clone-depth-*", "clone-models-3d2b"));
        assert!(matches("*-3d2b", "clone-models-3d2b"));
        assert!(matches("c*e*b", "clone-models-3d2b"));
        assert!(matches("exact", "exact"));
        assert!(!matches("exact", "exactly"));
        assert!(matches("*", "anything"));
    }

    #[test]
    fn step_filters_quote_their_values() {
        let step = StepRef {
            run: "r".into(),
            step: "s".into(),
            plugin: "p".into(),
            data_run: "o'run".into(),
            data_step: "s".into(),
        };
        assert_eq!(
            step_filter(&[&step], "step"),
            "(run = 'o''run' AND step = 's')"
        );
        assert_eq!(step_filter(&[], "step"), "FALSE");
    }
}
