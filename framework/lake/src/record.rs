//! The records of runs and steps: `runs/<run>/run.json` and `runs/<run>/steps/<step>.json`.
//!
//! The runner writes them and every reader of a run archive (the report, `wriggler status`) reads them through
//! these types, so their shape is the lake's, not any one writer's. A step record is generic over its outputs:
//! the runner fills in its typed artifacts, a reader that only needs the bookkeeping reads them as JSON.

use crate::{Lake, LakeError, Result, RunStatus};
use chrono::{DateTime, Utc};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One attempt at a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// When it started.
    pub started_at: DateTime<Utc>,
    /// When it ended (missing if the process was killed).
    pub finished_at: Option<DateTime<Utc>>,
    /// Where it stands.
    pub status: RunStatus,
    /// The machine it ran on (missing in records written before hosts were recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
}

/// Which part of a pipeline's run a run is: the whole of it, or one of the parts a cluster job array splits it
/// into. The parts are runs of their own (own id, lock, record and lake partition), so that no two processes
/// write the same file; a following whole run finds their work in the caches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "part", rename_all = "snake_case")]
pub enum RunPart {
    /// Every step (the default).
    #[default]
    Whole,
    /// The steps before the first one that deals its units to shards, so that the shards find them cached.
    Prepare,
    /// Shard `index` of `count` of the units (rollouts) of the first step that deals them to shards.
    Shard {
        /// This shard, `0 <= index < count`.
        index: u32,
        /// Number of shards.
        count: u32,
    },
}

impl RunPart {
    /// Whether this is the whole run.
    pub fn is_whole(&self) -> bool {
        *self == RunPart::Whole
    }

    /// The id of this part of the run `run_id`: `run_id` itself, `<run>.prepare` or `<run>.shard-<i>-of-<n>`.
    pub fn run_id(&self, run_id: &str) -> String {
        match self {
            RunPart::Whole => run_id.to_string(),
            RunPart::Prepare => format!("{run_id}.prepare"),
            RunPart::Shard { index, count } => format!("{run_id}.shard-{index}-of-{count}"),
        }
    }

    /// The run and part an id names (the inverse of [`RunPart::run_id`]).
    pub fn of_run_id(id: &str) -> (&str, RunPart) {
        if let Some(run) = id.strip_suffix(".prepare") {
            return (run, RunPart::Prepare);
        }
        if let Some((run, rest)) = id.rsplit_once(".shard-")
            && let Some((i, n)) = rest.split_once("-of-")
            && let (Ok(index), Ok(count)) = (i.parse(), n.parse())
        {
            return (run, RunPart::Shard { index, count });
        }
        (id, RunPart::Whole)
    }
}

impl std::fmt::Display for RunPart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunPart::Whole => write!(f, "whole run"),
            RunPart::Prepare => write!(f, "preparation"),
            RunPart::Shard { index, count } => write!(f, "shard {index}/{count}"),
        }
    }
}

/// The record of a run, `runs/<run>/run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Run id.
    pub run_id: String,
    /// Pipeline name.
    pub name: String,
    /// The pipeline file.
    pub pipeline: String,
    /// Content hash of the resolved configuration.
    pub config_hash: String,
    /// Git revision of the project (`-dirty` when the work tree had changes), or `unknown`.
    pub git_revision: String,
    /// Master seed and each step's seed.
    pub seeds: BTreeMap<String, u64>,
    /// Overrides as typed.
    pub overrides: Vec<String>,
    /// This run's sweep values.
    pub assignments: Vec<(String, Value)>,
    /// The resolved steps (configs with defaults, inputs, seeds).
    pub resolved: Value,
    /// The latest attempt's status.
    pub status: RunStatus,
    /// Every attempt, oldest first.
    pub attempts: Vec<Attempt>,
    /// Which part of the pipeline's run this run is (missing: the whole run).
    #[serde(default, skip_serializing_if = "RunPart::is_whole")]
    pub part: RunPart,
    /// The shard runs whose work a whole run assembled (`wriggler run --after-shards N`), each with the host
    /// it ran on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub assembled_from: Vec<ShardSource>,
}

/// A shard run a whole run took work from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardSource {
    /// The shard run's id.
    pub run_id: String,
    /// The host its last attempt ran on.
    pub host: Option<String>,
}

/// The record of one step of a run, `runs/<run>/steps/<step>.json`; completed ones double as cache entries
/// (`cache/steps/<hash>.json`). `O` is the type its outputs are read as.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord<O = BTreeMap<String, Value>> {
    /// Run id.
    pub run_id: String,
    /// Step id.
    pub step_id: String,
    /// Plugin id.
    pub plugin: String,
    /// Content hash of plugin, config, seed and inputs.
    pub step_hash: String,
    /// The step's seed.
    pub seed: u64,
    /// `complete`, `failed` or `interrupted`.
    pub status: RunStatus,
    /// The run that computed the outputs (differs from `run_id` when served from cache).
    pub source_run: String,
    /// The outputs.
    pub outputs: O,
    /// Why it failed.
    pub error: Option<String>,
    /// Start time.
    pub started_at: DateTime<Utc>,
    /// End time.
    pub finished_at: DateTime<Utc>,
    /// Wall time spent (s); 0 when cached.
    pub wall_seconds: f64,
}

impl Lake {
    /// Where a run's record lies.
    pub fn run_record_path(&self, run_id: &str) -> PathBuf {
        self.run_dir(run_id).join("run.json")
    }

    /// Where the record of a run's step lies.
    pub fn step_record_path(&self, run_id: &str, step_id: &str) -> PathBuf {
        self.run_dir(run_id)
            .join("steps")
            .join(format!("{step_id}.json"))
    }

    /// The ids of the runs that have records, sorted.
    pub fn run_ids(&self) -> Result<Vec<String>> {
        let dir = self.root().join("runs");
        let entries = match std::fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(source) => return Err(LakeError::Read { path: dir, source }),
        };
        let mut ids: Vec<String> = entries
            .filter_map(std::result::Result::ok)
            .filter(|e| e.path().join("run.json").is_file())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        ids.sort();
        Ok(ids)
    }

    /// A run's record, `None` when the run has none (yet).
    pub fn read_run_record(&self, run_id: &str) -> Result<Option<RunRecord>> {
        Lake::read_json(&self.run_record_path(run_id))
    }

    /// Every step record of a run with its step id (the file's stem), sorted by it; empty when the run has
    /// none.
    pub fn step_records<O: DeserializeOwned>(
        &self,
        run_id: &str,
    ) -> Result<Vec<(String, StepRecord<O>)>> {
        let dir = self.run_dir(run_id).join("steps");
        let entries = match std::fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(source) => return Err(LakeError::Read { path: dir, source }),
        };
        let mut out = Vec::new();
        for entry in entries.filter_map(std::result::Result::ok) {
            let path = entry.path();
            let (Some(stem), Some("json")) = (
                path.file_stem().map(|s| s.to_string_lossy().into_owned()),
                path.extension().and_then(|e| e.to_str()),
            ) else {
                continue;
            };
            if let Some(record) = Lake::read_json::<StepRecord<O>>(&path)? {
                out.push((stem, record));
            }
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }
}
