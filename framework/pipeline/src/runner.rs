//! Running a resolved pipeline against the lake.
//!
//! - Every run has a record (`runs/<run>/run.json`): the resolved config and its hash, the git revision, the
//!   seeds, the overrides and one entry per attempt with timestamps and status; step records sit beside it.
//! - A step whose content hash (plugin, config, seed, input artifacts) matches a completed step anywhere in the
//!   lake is served from the cache (`cache/steps/<hash>.json`) unless `--force`.
//! - Re-running a run that was killed resumes it: its run id is the same (it derives from the config hash),
//!   completed steps come from the cache, and partial rollouts left by the kill are recovered as `interrupted`.
//! - `--force` on a completed run starts a new run id (`<run>-2`, ...), so nothing in the lake is overwritten.
//! - Each attempt appends rows to the `runs` and `steps` tables.

use crate::{PipelineError, ResolvedRun, Result};
use arrow::array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::SchemaRef;
use chrono::Utc;
use indicatif::MultiProgress;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;
use wriggler_lake::table::{runs_schema, steps_schema};
use wriggler_lake::{Lake, RunPart, RunStatus, ShardSource};
use wriggler_plugin::hash::content_hash;
use wriggler_plugin::{
    InputSource, Inputs, Interrupt, Outputs, Registry, Shard, StepContext, StepError,
    artifacts_from_lake, artifacts_to_lake,
};

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Recompute every step and rollout instead of reusing cached results.
    pub force: bool,
    /// The lake partition this process writes (the shard of a multirun, or of a sharded step).
    pub shard: Shard,
    /// Which part of the run this process does: the whole run, the steps before the sharded step
    /// ([`RunPart::Prepare`]), or one shard of that step's units ([`RunPart::Shard`]); each part is a run of its
    /// own, `<run>.prepare` or `<run>.shard-<i>-of-<n>`.
    pub part: RunPart,
    /// For a whole run: the number of shard runs whose work it assembles; each must be complete, with the
    /// same configuration, or nothing runs.
    pub after_shards: Option<u32>,
    /// Raised by Ctrl-C.
    pub interrupt: Interrupt,
    /// Where progress bars go.
    pub progress: MultiProgress,
    /// Print no step-by-step lines.
    pub quiet: bool,
}

pub use wriggler_lake::record::{Attempt, RunRecord};

/// The record of one step of a run with its outputs typed as artifacts (see [`wriggler_lake::record`]).
pub type StepRecord = wriggler_lake::record::StepRecord<Outputs>;

/// How a step was satisfied.
#[derive(Clone, Debug, PartialEq)]
pub enum StepOutcome {
    /// Computed now.
    Ran,
    /// Reused from an earlier run.
    Cached {
        /// The run that computed it.
        from_run: String,
    },
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The run id (a new one under `--force`).
    pub run_id: String,
    /// The whole run was already complete and nothing ran.
    pub served_from_cache: bool,
    /// Each step's outcome.
    pub steps: Vec<(String, StepOutcome)>,
    /// Rollouts recovered from a killed earlier attempt.
    pub recovered: usize,
    /// Each step's outputs.
    pub outputs: BTreeMap<String, Outputs>,
}

/// Runs one resolved run.
pub fn run(
    resolved: &ResolvedRun,
    lake: &Lake,
    registry: &Registry,
    options: &RunOptions,
) -> Result<RunOutcome> {
    let sharded = check_part(resolved, registry, options.part)?;
    let assembled_from = match options.after_shards {
        Some(count) => shards_done(resolved, lake, count)?,
        None => Vec::new(),
    };
    let mut run_id = options.part.run_id(&resolved.run_id);
    // One process per run: a second one stops here, naming the holder.
    let mut _lock = lake.lock_run(&run_id)?;
    let mut existing: Option<RunRecord> = Lake::read_json(&lake.run_record_path(&run_id))?;
    if let Some(record) = existing.as_mut()
        && record
            .attempts
            .last()
            .is_some_and(|a| a.status == RunStatus::Running)
    {
        close_killed_attempt(lake, record, options.shard.index)?;
    }
    if let Some(record) = &existing
        && record.status == RunStatus::Complete
    {
        if !options.force {
            return served_from_cache(lake, record);
        }
        let mut n = 2;
        while lake.run_dir(&format!("{run_id}-{n}")).exists() {
            n += 1;
        }
        run_id = format!("{run_id}-{n}");
        // Taken while the original's lock is held, so two forced runs never pick the same id.
        _lock = lake.lock_run(&run_id)?;
        existing = None;
    }
    let recovered = if existing.is_some() {
        wriggler_lake::recover_partial_rollouts(lake, &run_id)?.len()
    } else {
        0
    };
    let mut record = existing.unwrap_or_else(|| new_record(resolved, &run_id, options.part));
    record.status = RunStatus::Running;
    record.assembled_from = assembled_from;
    record.attempts.push(Attempt {
        started_at: Utc::now(),
        finished_at: None,
        status: RunStatus::Running,
        host: Some(wriggler_lake::host_name()),
    });
    let attempt = record.attempts.len();
    Lake::write_json_atomic(&lake.run_record_path(&run_id), &record)?;
    say(
        options,
        &format!(
            "run {run_id} ({}/{}) attempt {attempt}",
            resolved.index + 1,
            resolved.total
        ),
    );
    if recovered > 0 {
        say(
            options,
            &format!(
                "  recovered {recovered} partial rollout(s) of the killed attempt as `interrupted`"
            ),
        );
    }

    let mut outputs: BTreeMap<String, Outputs> = BTreeMap::new();
    let mut outcomes = Vec::new();
    let mut step_records = Vec::new();
    for (index, step) in resolved.steps.iter().enumerate() {
        let plugin = registry
            .get(&step.plugin)
            .expect("resolved plugins are registered");
        let at_sharded_step = sharded == Some(index);
        if at_sharded_step && options.part == RunPart::Prepare {
            say(
                options,
                &format!("  {:<12} {:<24} left to the shards", step.id, step.plugin),
            );
            break;
        }
        let unit_shard = match options.part {
            RunPart::Shard { index, count } if at_sharded_step => Some(Shard { index, count }),
            _ => None,
        };
        let mut inputs = Inputs::new();
        for (slot, (producer, output)) in &step.inputs {
            let artifact = outputs
                .get(producer)
                .and_then(|o| o.get(output))
                .cloned()
                .ok_or_else(|| PipelineError::StepFailed {
                    run_id: run_id.clone(),
                    step: step.id.clone(),
                    source: Box::new(StepError::Input {
                        slot: slot.clone(),
                        message: format!("step `{producer}` did not produce output `{output}`"),
                    }),
                })?;
            inputs.insert(slot.clone(), artifact);
        }
        // Paths inside the lake enter the hash relative to it, so that a moved lake keeps its cache.
        let hash_of = |inputs: &Inputs| {
            content_hash(&json!({
                "plugin": step.plugin, "config": step.config, "seed": step.seed, "inputs": inputs,
            }))
        };
        let step_hash = hash_of(&artifacts_to_lake(&inputs, lake.root()));
        let cache_path = lake.cache_path("steps", &step_hash);
        // Lakes written before paths were lake-relative keyed their steps by the absolute paths.
        let legacy_path = lake.cache_path("steps", &hash_of(&inputs));
        let started_at = Utc::now();
        let cached = match Lake::read_json::<StepRecord>(&cache_path)? {
            Some(found) => Some(found),
            None if legacy_path != cache_path => {
                let found = Lake::read_json::<StepRecord>(&legacy_path)?;
                if let Some(rec) = &found {
                    // Keyed anew, the entry survives the lake's moving.
                    write_step_record(lake, &cache_path, rec)?;
                }
                found
            }
            None => None,
        };
        if !options.force
            && let Some(cached) = cached
            && cached.status == RunStatus::Complete
        {
            let rec = StepRecord {
                run_id: run_id.clone(),
                started_at,
                finished_at: Utc::now(),
                wall_seconds: 0.0,
                step_hash: step_hash.clone(),
                outputs: artifacts_from_lake(&cached.outputs, lake.root()),
                ..cached.clone()
            };
            write_step_record(lake, &lake.step_record_path(&run_id, &step.id), &rec)?;
            say(
                options,
                &format!(
                    "  {:<12} {:<24} cached (from {})",
                    step.id, step.plugin, cached.source_run
                ),
            );
            outputs.insert(step.id.clone(), rec.outputs.clone());
            outcomes.push((
                step.id.clone(),
                StepOutcome::Cached {
                    from_run: cached.source_run.clone(),
                },
            ));
            step_records.push((rec, true));
            if at_sharded_step && unit_shard.is_some() {
                break;
            }
            continue;
        }
        let clock = Instant::now();
        let result = if options.interrupt.is_raised() {
            Err(StepError::Interrupted)
        } else {
            let input_sources: BTreeMap<String, InputSource> = step
                .inputs
                .iter()
                .map(|(slot, (producer, _))| {
                    let run = step_records
                        .iter()
                        .find(|(r, _)| &r.step_id == producer)
                        .map_or_else(|| run_id.clone(), |(r, _)| r.source_run.clone());
                    let source = InputSource {
                        step: producer.clone(),
                        run,
                    };
                    (slot.clone(), source)
                })
                .collect();
            let mut ctx = StepContext {
                lake,
                run_id: &run_id,
                step_id: &step.id,
                shard: options.shard,
                unit_shard,
                seed: step.seed,
                force: options.force,
                interrupt: &options.interrupt,
                progress: &options.progress,
                input_sources: &input_sources,
            };
            step.prepared.run(&inputs, &mut ctx).and_then(|out| {
                if unit_shard.is_some() {
                    // A shard's share of the units: the whole run assembles the outputs.
                    return Ok(out);
                }
                let missing: Vec<&str> = plugin
                    .outputs()
                    .iter()
                    .map(|s| s.name)
                    .filter(|n| !out.contains_key(*n))
                    .collect();
                if missing.is_empty() {
                    Ok(out)
                } else {
                    Err(StepError::Other(format!(
                        "plugin {} did not produce outputs {missing:?}",
                        step.plugin
                    )))
                }
            })
        };
        let wall_seconds = clock.elapsed().as_secs_f64();
        let (status, error, out) = match &result {
            Ok(out) => (RunStatus::Complete, None, out.clone()),
            Err(StepError::Interrupted) => (
                RunStatus::Interrupted,
                Some("interrupted".to_string()),
                Outputs::new(),
            ),
            Err(err) => (RunStatus::Failed, Some(err.to_string()), Outputs::new()),
        };
        let rec = StepRecord {
            run_id: run_id.clone(),
            step_id: step.id.clone(),
            plugin: step.plugin.clone(),
            step_hash: step_hash.clone(),
            seed: step.seed,
            status,
            source_run: run_id.clone(),
            outputs: out.clone(),
            error,
            started_at,
            finished_at: Utc::now(),
            wall_seconds,
        };
        write_step_record(lake, &lake.step_record_path(&run_id, &step.id), &rec)?;
        step_records.push((rec.clone(), false));
        match result {
            Ok(_) if unit_shard.is_some() => {
                say(
                    options,
                    &format!(
                        "  {:<12} {:<24} {} done in {wall_seconds:.2} s; a whole run assembles the step",
                        step.id, step.plugin, options.part
                    ),
                );
                outcomes.push((step.id.clone(), StepOutcome::Ran));
                break;
            }
            Ok(_) => {
                // Only whole runs and preparations fill the step cache: shard runs would write the same entry
                // from several processes.
                if !matches!(options.part, RunPart::Shard { .. }) {
                    write_step_record(lake, &cache_path, &rec)?;
                }
                say(
                    options,
                    &format!(
                        "  {:<12} {:<24} done in {wall_seconds:.2} s",
                        step.id, step.plugin
                    ),
                );
                outputs.insert(step.id.clone(), out);
                outcomes.push((step.id.clone(), StepOutcome::Ran));
            }
            Err(source) => {
                say(
                    options,
                    &format!("  {:<12} {:<24} {status}: {source}", step.id, step.plugin),
                );
                finish(
                    lake,
                    &mut record,
                    status,
                    attempt,
                    options.shard.index,
                    &step_records,
                )?;
                return Err(PipelineError::StepFailed {
                    run_id,
                    step: step.id.clone(),
                    source: Box::new(source),
                });
            }
        }
    }
    finish(
        lake,
        &mut record,
        RunStatus::Complete,
        attempt,
        options.shard.index,
        &step_records,
    )?;
    Ok(RunOutcome {
        run_id,
        served_from_cache: false,
        steps: outcomes,
        recovered,
        outputs,
    })
}

/// Writes a step record with the paths of its outputs relative to the lake (see
/// [`wriggler_plugin::LAKE_PREFIX`]).
fn write_step_record(lake: &Lake, path: &Path, rec: &StepRecord) -> Result<()> {
    let on_disk = StepRecord {
        outputs: artifacts_to_lake(&rec.outputs, lake.root()),
        ..rec.clone()
    };
    Ok(Lake::write_json_atomic(path, &on_disk)?)
}

fn say(options: &RunOptions, line: &str) {
    if !options.quiet {
        options.progress.suspend(|| eprintln!("{line}"));
    }
}

/// Refuses a part of `resolved` that does not exist: a preparation or a shard of a run none of whose steps
/// deals its units to shards. Returns the index of the sharded step, if any ([`sharded_step`]).
pub fn check_part(
    resolved: &ResolvedRun,
    registry: &Registry,
    part: RunPart,
) -> Result<Option<usize>> {
    let sharded = sharded_step(resolved, registry);
    if part.is_whole() || sharded.is_some() {
        return Ok(sharded);
    }
    Err(PipelineError::Shards {
        run_id: resolved.run_id.clone(),
        message: format!(
            "no step deals its units to shards, so there is no {part} to run (steps that do: {})",
            sharding_plugins(registry)
        ),
    })
}

/// The first step whose units shard runs deal among themselves ([`wriggler_plugin::Plugin::SHARDS_UNITS`]).
pub fn sharded_step(resolved: &ResolvedRun, registry: &Registry) -> Option<usize> {
    resolved.steps.iter().position(|step| {
        registry
            .get(&step.plugin)
            .is_some_and(|plugin| plugin.shards_units())
    })
}

fn sharding_plugins(registry: &Registry) -> String {
    let ids: Vec<String> = registry
        .plugins()
        .filter(|p| p.shards_units())
        .map(|p| p.id())
        .collect();
    if ids.is_empty() {
        "none is linked".into()
    } else {
        ids.join(", ")
    }
}

/// The `count` shard runs of `resolved`, each complete; otherwise which are not, and whether shards of the
/// same pipeline ran with another configuration.
fn shards_done(resolved: &ResolvedRun, lake: &Lake, count: u32) -> Result<Vec<ShardSource>> {
    let refuse = |message: String| PipelineError::Shards {
        run_id: resolved.run_id.clone(),
        message,
    };
    if count == 0 {
        return Err(refuse("--after-shards needs at least 1 shard".into()));
    }
    let mut sources = Vec::new();
    let mut missing = Vec::new();
    for index in 0..count {
        let shard_run = RunPart::Shard { index, count }.run_id(&resolved.run_id);
        match lake.read_run_record(&shard_run)? {
            Some(record) if record.status == RunStatus::Complete => sources.push(ShardSource {
                host: record.attempts.last().and_then(|a| a.host.clone()),
                run_id: shard_run,
            }),
            Some(record) => {
                let held = lake.run_holder(&shard_run)?.is_some();
                missing.push(match record.status {
                    _ if held => format!("shard {index} is running"),
                    RunStatus::Running => format!("shard {index} was killed"),
                    status => format!("shard {index} is {status}"),
                });
            }
            None => missing.push(format!("shard {index} has not run")),
        }
    }
    if missing.is_empty() {
        return Ok(sources);
    }
    // Shards of the same pipeline under another run id ran another configuration.
    let other = lake.run_ids()?.into_iter().find(|id| {
        let (run, part) = RunPart::of_run_id(id);
        run != resolved.run_id
            && matches!(part, RunPart::Shard { count: c, .. } if c == count)
            && lake
                .read_run_record(id)
                .ok()
                .flatten()
                .is_some_and(|r| r.name == resolved.name)
    });
    let changed = match &other {
        Some(other) => format!(
            "; shards of pipeline `{}` ran with another configuration ({}): the pipeline or its overrides \
             changed since they ran",
            resolved.name,
            RunPart::of_run_id(other).0
        ),
        None => String::new(),
    };
    Err(refuse(format!(
        "{} of {count} shard runs are not complete ({}){changed}; nothing ran",
        missing.len(),
        missing.join(", ")
    )))
}

fn new_record(resolved: &ResolvedRun, run_id: &str, part: RunPart) -> RunRecord {
    let mut seeds = BTreeMap::new();
    seeds.insert("pipeline".to_string(), resolved.seed);
    for step in &resolved.steps {
        seeds.insert(step.id.clone(), step.seed);
    }
    let dir = resolved
        .file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    RunRecord {
        run_id: run_id.to_string(),
        name: resolved.name.clone(),
        pipeline: resolved.file.display().to_string(),
        config_hash: resolved.config_hash.clone(),
        git_revision: git_revision(dir),
        seeds,
        overrides: resolved.overrides.clone(),
        assignments: resolved.assignments.clone(),
        resolved: serde_json::to_value(&resolved.steps).expect("steps serialise"),
        status: RunStatus::Running,
        attempts: Vec::new(),
        part,
        assembled_from: Vec::new(),
    }
}

fn served_from_cache(lake: &Lake, record: &RunRecord) -> Result<RunOutcome> {
    let mut steps = Vec::new();
    let mut outputs = BTreeMap::new();
    if let Some(resolved) = record.resolved.as_array() {
        for step in resolved {
            let id = step["id"].as_str().unwrap_or_default().to_string();
            if let Some(rec) =
                Lake::read_json::<StepRecord>(&lake.step_record_path(&record.run_id, &id))?
            {
                outputs.insert(id.clone(), artifacts_from_lake(&rec.outputs, lake.root()));
                steps.push((
                    id,
                    StepOutcome::Cached {
                        from_run: rec.source_run,
                    },
                ));
            }
        }
    }
    Ok(RunOutcome {
        run_id: record.run_id.clone(),
        served_from_cache: true,
        steps,
        recovered: 0,
        outputs,
    })
}

/// Closes an attempt: run record, then one `runs` row and the attempt's `steps` rows.
fn finish(
    lake: &Lake,
    record: &mut RunRecord,
    status: RunStatus,
    attempt: usize,
    shard: u32,
    steps: &[(StepRecord, bool)],
) -> Result<()> {
    record.status = status;
    let last = record.attempts.last_mut().expect("an attempt is open");
    last.status = status;
    last.finished_at = Some(Utc::now());
    // The rows first, the record last: a record that says an attempt ended always has its rows.
    write_attempt_tables(lake, record, attempt, shard, status, steps)?;
    Ok(Lake::write_json_atomic(
        &lake.run_record_path(&record.run_id),
        record,
    )?)
}

/// The last attempt of `record` is still `running`, so its process died. If it had written its `runs` row
/// (killed between its rows and its record), that row is the truth and the record follows it; otherwise it
/// is closed as `interrupted` with a row saying so.
fn close_killed_attempt(lake: &Lake, record: &mut RunRecord, shard: u32) -> Result<()> {
    let attempt = record.attempts.len();
    let written = attempt_row_status(lake, &record.run_id, attempt)?;
    let status = written.unwrap_or(RunStatus::Interrupted);
    record.attempts[attempt - 1].status = status;
    record.status = status;
    if written.is_none() {
        write_attempt_tables(lake, record, attempt, shard, status, &[])?;
    }
    Ok(Lake::write_json_atomic(
        &lake.run_record_path(&record.run_id),
        record,
    )?)
}

/// The status in the `runs` row of attempt `attempt` of the run, in whichever shard holds it.
fn attempt_row_status(lake: &Lake, run_id: &str, attempt: usize) -> Result<Option<RunStatus>> {
    let run_dir = lake.table_root("runs").join(format!("run={run_id}"));
    let Ok(shards) = std::fs::read_dir(&run_dir) else {
        return Ok(None);
    };
    for shard in shards.flatten() {
        let file = shard.path().join(format!("attempt-{attempt}.parquet"));
        if file.exists() {
            let status = wriggler_lake::layout::read_string_column(&file, "status")?;
            return Ok(status
                .into_iter()
                .flatten()
                .next()
                .and_then(|s| RunStatus::parse(&s)));
        }
    }
    Ok(None)
}

/// A run's sweep values as the `runs` table's `assignments` column holds them: `path=value` (the value as
/// compact JSON) separated by spaces.
fn assignments_text(assignments: &[(String, serde_json::Value)]) -> String {
    let each = assignments
        .iter()
        .map(|(path, value)| format!("{path}={value}"));
    each.collect::<Vec<_>>().join(" ")
}

/// The `steps` rows of attempt `attempt` (1-based), then its `runs` row, in the shard's partition.
fn write_attempt_tables(
    lake: &Lake,
    record: &RunRecord,
    attempt: usize,
    shard: u32,
    status: RunStatus,
    steps: &[(StepRecord, bool)],
) -> Result<()> {
    let last = record.attempts[attempt - 1].clone();

    let meta = vec![(
        "wriggler.config_hash".to_string(),
        record.config_hash.clone(),
    )];
    let stem = format!("attempt-{attempt}");
    let s = |v: &str| Arc::new(StringArray::from(vec![v.to_string()])) as ArrayRef;
    let runs = batch(
        runs_schema(),
        vec![
            s(&record.name),
            s(&record.pipeline),
            s(&record.config_hash),
            s(&record.git_revision),
            Arc::new(UInt64Array::from(vec![
                record.seeds.get("pipeline").copied().unwrap_or(0),
            ])),
            s(status.as_str()),
            Arc::new(UInt64Array::from(vec![attempt as u64])),
            s(&last.started_at.to_rfc3339()),
            s(&last.finished_at.map(|t| t.to_rfc3339()).unwrap_or_default()),
            s(&record.overrides.join(" ")),
            s(&assignments_text(&record.assignments)),
        ],
    );
    if !steps.is_empty() {
        let col = |f: &dyn Fn(&StepRecord) -> String| {
            Arc::new(StringArray::from(
                steps.iter().map(|(r, _)| f(r)).collect::<Vec<_>>(),
            )) as ArrayRef
        };
        let step_batch = batch(
            steps_schema(),
            vec![
                col(&|r| r.step_id.clone()),
                col(&|r| r.plugin.clone()),
                col(&|r| r.step_hash.clone()),
                Arc::new(UInt64Array::from(
                    steps.iter().map(|(r, _)| r.seed).collect::<Vec<_>>(),
                )),
                col(&|r| r.status.to_string()),
                Arc::new(BooleanArray::from(
                    steps.iter().map(|(_, c)| *c).collect::<Vec<_>>(),
                )),
                col(&|r| r.source_run.clone()),
                Arc::new(StringArray::from(
                    steps
                        .iter()
                        .map(|(r, _)| r.error.clone())
                        .collect::<Vec<_>>(),
                )),
                col(&|r| r.started_at.to_rfc3339()),
                col(&|r| r.finished_at.to_rfc3339()),
                Arc::new(Float64Array::from(
                    steps
                        .iter()
                        .map(|(r, _)| r.wall_seconds)
                        .collect::<Vec<_>>(),
                )),
                Arc::new(UInt64Array::from(vec![attempt as u64; steps.len()])),
            ],
        );
        lake.write_table("steps", &record.run_id, shard, &stem, &step_batch, &meta)?;
    }
    // The runs row last: its presence says the attempt's rows are all written.
    lake.write_table("runs", &record.run_id, shard, &stem, &runs, &meta)?;
    Ok(())
}

fn batch(schema: SchemaRef, columns: Vec<ArrayRef>) -> RecordBatch {
    RecordBatch::try_new(schema, columns).expect("columns match the schema")
}

/// The git revision of the project holding `dir`, with `-dirty` when its work tree has changes.
pub fn git_revision(dir: &Path) -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(rev) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        None => "unknown".to_string(),
    }
}
