//! Runs through the lake, read back by independent readers: the `mcap` crate's reader (every message decoded),
//! polars over the Parquet tables, and the `parquet` crate for file metadata. Also caching, `--force`,
//! interrupted runs resuming, and failed rollouts kept as failed.

use foxglove::Decode;
use polars::prelude::*;
use std::path::{Path, PathBuf};
use wriggler_lake::Lake;
use wriggler_lake::query::sql;
use wriggler_pipeline::{
    LoadOptions, PipelineError, ResolvedRun, RunOptions, StepOutcome, load, run,
};
use wriggler_plugin::Artifact;
use wriggler_tests::{quiet, registry};

fn vacuum(overrides: &[&str]) -> ResolvedRun {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/examples/vacuum.yaml");
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        multirun: false,
        ..LoadOptions::default()
    };
    load(&file, registry(), &options).unwrap().remove(0)
}

fn rollout_of(outcome: &wriggler_pipeline::RunOutcome) -> String {
    match &outcome.outputs["sim"]["rollouts"] {
        Artifact::Rollouts { rollouts } => rollouts[0].rollout_id.clone(),
        other => panic!("{other:?}"),
    }
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            out.extend(mcap_files(&p));
        } else if p.extension().is_some_and(|e| e == "mcap") {
            out.push(p);
        }
    }
    out
}

#[test]
fn vacuum_pipeline_writes_mcap_and_parquet_that_independent_readers_decode() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let resolved = vacuum(&[]);
    let outcome = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert_eq!(outcome.steps.len(), 3);
    let rollout = rollout_of(&outcome);

    // MCAP: every message on every channel decodes.
    let files = mcap_files(&lake.root().join("mcap"));
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let topic = message.channel.topic.clone();
        match message.channel.message_encoding.as_str() {
            "json" => {
                let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
                if topic == "/swimmer/surface" {
                    assert_eq!(value["points"].as_array().unwrap().len(), 400);
                    assert_eq!(value["forces"].as_array().unwrap().len(), 400);
                }
            }
            "protobuf" => {
                let scene = foxglove::schemas::SceneUpdate::decode(&message.data[..]).unwrap();
                assert_eq!(scene.entities.len(), 1);
                assert_eq!(scene.entities[0].lines[0].points.len(), 400);
            }
            other => panic!("unexpected encoding {other} on {topic}"),
        }
        *counts.entry(topic).or_insert(0usize) += 1;
    }
    // 2 cycles at 50 frames per cycle, plus the initial frame, on each of the four channels.
    for topic in [
        "/swimmer/state",
        "/swimmer/joints",
        "/swimmer/surface",
        "/swimmer/scene",
    ] {
        assert_eq!(counts.get(topic), Some(&101), "{topic}: {counts:?}");
    }

    // Parquet through polars SQL.
    let rollouts = sql(
        &lake,
        "SELECT run, rollout_id, status, frames, displacement, p12 FROM rollouts",
    )
    .unwrap();
    assert_eq!(rollouts.height(), 1);
    let status = rollouts
        .column("status")
        .unwrap()
        .str()
        .unwrap()
        .get(0)
        .unwrap()
        .to_string();
    assert_eq!(status, "complete");
    assert_eq!(
        rollouts
            .column("run")
            .unwrap()
            .str()
            .unwrap()
            .get(0)
            .unwrap(),
        outcome.run_id
    );
    assert_eq!(
        rollouts
            .column("frames")
            .unwrap()
            .cast(&DataType::UInt64)
            .unwrap()
            .u64()
            .unwrap()
            .get(0),
        Some(101)
    );
    let omega = rollouts
        .column("p12")
        .unwrap()
        .f64()
        .unwrap()
        .get(0)
        .unwrap();
    assert!((omega - wriggler_swimmer::GaitParams::larva_default().omega).abs() < 1e-12);
    // In vacuum the COM does not move.
    let displacement = rollouts
        .column("displacement")
        .unwrap()
        .f64()
        .unwrap()
        .get(0)
        .unwrap();
    assert!(displacement.abs() < 1e-12, "displacement {displacement}");
    let frames = sql(
        &lake,
        &format!("SELECT time FROM frames WHERE rollout_id = '{rollout}' ORDER BY time"),
    )
    .unwrap();
    assert_eq!(frames.height(), 101);
    let runs = sql(&lake, "SELECT run, status, config_hash FROM runs").unwrap();
    assert_eq!(runs.height(), 1);
    assert_eq!(
        runs.column("config_hash")
            .unwrap()
            .str()
            .unwrap()
            .get(0)
            .unwrap(),
        resolved.config_hash
    );
    let steps = sql(&lake, "SELECT step_id, status FROM steps ORDER BY step_id").unwrap();
    assert_eq!(steps.height(), 3);

    // The config hash sits in every Parquet file's metadata (read with the parquet crate).
    let run_table = lake
        .table_dir("runs", &outcome.run_id, 0)
        .join("attempt-1.parquet");
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(
        std::fs::File::open(&run_table).unwrap(),
    )
    .unwrap();
    use parquet::file::reader::FileReader;
    let kv = reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap();
    assert!(kv.iter().any(|k| k.key == "wriggler.config_hash"
        && k.value.as_deref() == Some(resolved.config_hash.as_str())));

    // The resolved config, git revision, seeds and timestamps are stored with the run.
    let record: serde_json::Value = serde_json::from_slice(
        &std::fs::read(lake.run_dir(&outcome.run_id).join("run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(record["config_hash"], resolved.config_hash.as_str());
    assert!(record["git_revision"].as_str().is_some());
    assert!(record["seeds"]["sim"].as_u64().is_some());
    assert!(record["attempts"][0]["finished_at"].as_str().is_some());
}

#[test]
fn identical_rerun_is_served_from_cache_and_force_starts_a_new_run() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let resolved = vacuum(&["sim.cycles=1"]);
    let first = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert!(first.steps.iter().all(|(_, o)| *o == StepOutcome::Ran));
    let again = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert!(again.served_from_cache);
    assert_eq!(again.run_id, first.run_id);
    assert_eq!(rollout_of(&again), rollout_of(&first));

    // A different pipeline (another seed) with the same gait and sim steps reuses them step by step.
    let other = vacuum(&["sim.cycles=1", "seed=5", "steps.summary.config.print=false"]);
    assert_ne!(other.run_id, first.run_id);

    let forced = run(
        &resolved,
        &lake,
        registry(),
        &RunOptions {
            force: true,
            ..quiet()
        },
    )
    .unwrap();
    assert_eq!(forced.run_id, format!("{}-2", first.run_id));
    assert!(forced.steps.iter().all(|(_, o)| *o == StepOutcome::Ran));
    // Nothing was overwritten: both runs' rollouts are in the lake.
    let rows = sql(&lake, "SELECT run FROM rollouts").unwrap();
    assert_eq!(rows.height(), 2);
}

#[test]
fn the_runs_of_a_sweep_carry_their_own_values_beside_the_overrides_as_typed() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/examples/vacuum.yaml");
    let options = LoadOptions {
        overrides: vec!["sim.cycles=1,2".into(), "seed=3".into()],
        multirun: true,
        ..LoadOptions::default()
    };
    let runs = load(&file, registry(), &options).unwrap();
    assert_eq!(runs.len(), 2);
    for resolved in &runs {
        run(resolved, &lake, registry(), &quiet()).unwrap();
    }
    let query = "SELECT overrides, assignments FROM runs ORDER BY assignments";
    let overrides = column_strs(&lake, query, "overrides");
    let assignments = column_strs(&lake, query, "assignments");
    assert_eq!(
        overrides,
        ["sim.cycles=1,2 seed=3", "sim.cycles=1,2 seed=3"]
    );
    // The values under their full paths, as the resolved pipeline has them.
    assert_eq!(
        assignments,
        ["steps.sim.config.cycles=1", "steps.sim.config.cycles=2"]
    );
    // Outside a sweep the column is empty.
    let single = vacuum(&["sim.cycles=1"]);
    run(&single, &lake, registry(), &quiet()).unwrap();
    let query = format!(
        "SELECT assignments FROM runs WHERE run = '{}'",
        single.run_id
    );
    assert_eq!(column_strs(&lake, &query, "assignments"), [""]);
}

#[test]
fn an_interrupted_run_resumes_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let resolved = vacuum(&["sim.cycles=1"]);
    let interrupted = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    interrupted.interrupt.raise();
    match run(&resolved, &lake, registry(), &interrupted) {
        Err(err @ PipelineError::StepFailed { .. }) if err.is_interrupted() => {
            assert!(err.to_string().contains("step `gait`"), "{err}")
        }
        other => panic!("expected an interrupted run, got {other:?}"),
    }
    let record: serde_json::Value = serde_json::from_slice(
        &std::fs::read(lake.run_dir(&resolved.run_id).join("run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(record["status"], "interrupted");

    let resumed = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert_eq!(resumed.run_id, resolved.run_id);
    assert!(!resumed.served_from_cache);
    let record: serde_json::Value = serde_json::from_slice(
        &std::fs::read(lake.run_dir(&resolved.run_id).join("run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(record["status"], "complete");
    assert_eq!(record["attempts"].as_array().unwrap().len(), 2);
    let runs = sql(&lake, "SELECT status FROM runs ORDER BY attempt").unwrap();
    let status = runs.column("status").unwrap().str().unwrap().clone();
    let statuses: Vec<_> = (0..status.len()).filter_map(|i| status.get(i)).collect();
    assert_eq!(statuses, vec!["interrupted", "complete"]);
}

#[test]
fn a_failing_rollout_is_recorded_as_failed_with_its_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    // Ten times the larva's amplitude curls the body through itself.
    let resolved = vacuum(&["gait.amplitude=[0, 0, 22.5, -15, 0, 0]", "sim.cycles=1"]);
    let err = run(&resolved, &lake, registry(), &quiet()).unwrap_err();
    assert!(err.to_string().contains("step `sim` failed"), "{err}");
    let rows = sql(&lake, "SELECT status, reason FROM rollouts").unwrap();
    assert_eq!(rows.height(), 1);
    assert_eq!(
        rows.column("status").unwrap().str().unwrap().get(0),
        Some("failed")
    );
    let reason = rows
        .column("reason")
        .unwrap()
        .str()
        .unwrap()
        .get(0)
        .unwrap()
        .to_string();
    assert!(reason.contains("self-intersect"), "{reason}");
    let steps = sql(
        &lake,
        "SELECT step_id, status FROM steps WHERE status = 'failed'",
    )
    .unwrap();
    assert_eq!(steps.height(), 1);
}

#[test]
fn quickstart_cfd_writes_outline_forces_and_vorticity_to_the_lake() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/quickstart.yaml");
    // A fifth of a cycle of the quickstart as written: two vorticity snapshots, eleven frames.
    let options = LoadOptions {
        overrides: vec!["sim.cycles=0.2".into()],
        multirun: false,
        ..LoadOptions::default()
    };
    let resolved = load(&file, registry(), &options).unwrap().remove(0);
    let outcome = run(&resolved, &lake, registry(), &quiet()).unwrap();
    let rollout = rollout_of(&outcome);
    let files = mcap_files(&lake.root().join("mcap"));
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    let (mut grids, mut surfaces) = (0, 0);
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        match message.channel.topic.as_str() {
            "/fluid/vorticity" => {
                let grid = foxglove::messages::Grid::decode(&message.data[..]).unwrap();
                assert_eq!(
                    message.channel.schema.as_ref().unwrap().name,
                    "foxglove.Grid"
                );
                // 5 x 4 body lengths at 48 cells, every second node.
                assert_eq!(grid.column_count, 120);
                assert_eq!(grid.data.len(), 120 * 96 * 4);
                let values: Vec<f32> = grid
                    .data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                assert!(values.iter().all(|v| v.is_finite()));
                assert!(
                    values.iter().any(|v| v.abs() > 1.0),
                    "the swimmer sheds vorticity"
                );
                grids += 1;
            }
            "/swimmer/surface" => {
                let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
                let forces = value["forces"].as_array().unwrap();
                assert_eq!(forces.len(), 400);
                surfaces += 1;
            }
            _ => {}
        }
    }
    assert_eq!(grids, 2);
    assert_eq!(surfaces, 11);
    let rows = sql(
        &lake,
        &format!("SELECT status, frames, solver, solver_setup FROM rollouts WHERE rollout_id = '{rollout}'"),
    )
    .unwrap();
    assert_eq!(
        rows.column("solver").unwrap().str().unwrap().get(0),
        Some("solver/ib-lbm")
    );
    assert_eq!(
        rows.column("status").unwrap().str().unwrap().get(0),
        Some("complete")
    );
    // The lattice the solver derived is recorded with the rollout: 48 cells per body length, stable tau.
    let setup: serde_json::Value = serde_json::from_str(
        rows.column("solver_setup")
            .unwrap()
            .str()
            .unwrap()
            .get(0)
            .unwrap(),
    )
    .unwrap();
    assert_eq!(setup["lattice"]["nodes"], serde_json::json!([240, 192]));
    let tau = setup["lattice"]["tau"].as_f64().unwrap();
    assert!(tau > 0.503 && tau < 0.51, "{tau}");
}

/// Every file under `dir` (relative), sorted.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

fn run_record(lake: &Lake, run_id: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(lake.run_dir(run_id).join("run.json")).unwrap()).unwrap()
}

/// Puts the run's record back to what it was while its last attempt was running: the state a kill leaves
/// after whatever was written later than the record's opening.
fn reopen_last_attempt(lake: &Lake, run_id: &str) {
    let path = lake.run_dir(run_id).join("run.json");
    let mut record = run_record(lake, run_id);
    record["status"] = "running".into();
    let last = record["attempts"]
        .as_array_mut()
        .unwrap()
        .last_mut()
        .unwrap();
    last["status"] = "running".into();
    last["finished_at"] = serde_json::Value::Null;
    std::fs::write(&path, serde_json::to_vec_pretty(&record).unwrap()).unwrap();
}

fn column_strs(lake: &Lake, query: &str, column: &str) -> Vec<String> {
    let df = sql(lake, query).unwrap();
    let values = wriggler_lake::str_column(&df, column).unwrap();
    values.into_iter().map(Option::unwrap).collect()
}

#[test]
fn a_kill_between_a_rollouts_row_and_its_cache_entry_adopts_the_rollout() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let resolved = vacuum(&["sim.cycles=1"]);
    let first = run(&resolved, &lake, registry(), &quiet()).unwrap();
    let rollout = rollout_of(&first);
    // The kill's window: the rollout's MCAP and rows are written; nothing after them is (its cache entry,
    // the step's record and cache entry, the attempt's rows and closed record).
    for kind in ["rollouts", "steps"] {
        std::fs::remove_dir_all(tmp.path().join("cache").join(kind)).unwrap();
    }
    std::fs::remove_dir_all(lake.run_dir(&first.run_id).join("steps")).unwrap();
    for table in ["runs", "steps"] {
        std::fs::remove_dir_all(lake.table_root(table)).unwrap();
    }
    reopen_last_attempt(&lake, &first.run_id);

    let resumed = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert_eq!(
        rollout_of(&resumed),
        rollout,
        "the rollout was simulated again"
    );
    let rows = column_strs(&lake, "SELECT rollout_id FROM rollouts", "rollout_id");
    assert_eq!(
        rows,
        std::slice::from_ref(&rollout),
        "one complete row per rollout"
    );
    assert_eq!(mcap_files(&tmp.path().join("mcap")).len(), 1);
    let statuses = column_strs(&lake, "SELECT status FROM runs ORDER BY attempt", "status");
    assert_eq!(statuses, ["interrupted", "complete"]);
    // And the adopted rollout is cached again: a third run is served whole.
    assert!(
        run(&resolved, &lake, registry(), &quiet())
            .unwrap()
            .served_from_cache
    );
}

#[test]
fn a_kill_between_an_attempts_rows_and_its_record_keeps_the_rows_as_the_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let resolved = vacuum(&["sim.cycles=1"]);
    let first = run(&resolved, &lake, registry(), &quiet()).unwrap();
    let complete = files_under(tmp.path());
    // Window: every row of the attempt written, its record not yet closed.
    reopen_last_attempt(&lake, &first.run_id);
    let again = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert!(
        again.served_from_cache,
        "the attempt's rows say it completed"
    );
    assert_eq!(run_record(&lake, &first.run_id)["status"], "complete");
    assert_eq!(files_under(tmp.path()), complete, "nothing written twice");

    // Window: the steps rows written, the runs row not: the attempt is closed as interrupted and the run
    // completes in a second attempt, keeping the first attempt's step rows.
    let runs_file = lake
        .table_dir("runs", &first.run_id, 0)
        .join("attempt-1.parquet");
    std::fs::remove_file(&runs_file).unwrap();
    reopen_last_attempt(&lake, &first.run_id);
    let resumed = run(&resolved, &lake, registry(), &quiet()).unwrap();
    assert!(!resumed.served_from_cache);
    let statuses = column_strs(&lake, "SELECT status FROM runs ORDER BY attempt", "status");
    assert_eq!(statuses, ["interrupted", "complete"]);
    let record = run_record(&lake, &first.run_id);
    assert_eq!(record["status"], "complete");
    assert_eq!(record["attempts"].as_array().unwrap().len(), 2);
    let rollouts = column_strs(&lake, "SELECT rollout_id FROM rollouts", "rollout_id");
    assert_eq!(rollouts.len(), 1);
}

#[test]
fn a_run_held_by_another_process_is_refused_and_other_runs_go_on() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path()).unwrap();
    let resolved = vacuum(&["sim.cycles=1"]);
    let held = lake.lock_run(&resolved.run_id).unwrap();
    let err = run(&resolved, &lake, registry(), &quiet()).unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains(&resolved.run_id)
            && message.contains(&format!("pid {}", std::process::id())),
        "{message}"
    );
    assert!(!lake.run_dir(&resolved.run_id).join("run.json").exists());
    // Another run of the same lake is not held up.
    let other = vacuum(&["sim.cycles=1", "seed=5"]);
    assert_ne!(other.run_id, resolved.run_id);
    run(&other, &lake, registry(), &quiet()).unwrap();
    // Released, the run goes ahead.
    drop(held);
    run(&resolved, &lake, registry(), &quiet()).unwrap();
}

#[test]
fn the_convergence_pipeline_gives_each_period_at_each_resolution_from_the_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    wriggler_tests::run_pipeline(
        &lake,
        "pipelines/validation/swimmer-convergence.yaml",
        &[
            "steps.convergence.config.cells_per_length=[28, 24, 32]",
            "steps.convergence.config.cycles=1",
        ],
    )
    .unwrap();
    let table = sql(
        &lake,
        "SELECT cells_per_length, quantity, value, change_to_finer, extrapolated, \"order\", status \
         FROM convergence ORDER BY cells_per_length, quantity",
    )
    .unwrap();
    assert_eq!(table.height(), 6, "{table}");
    let floats = |name: &str| -> Vec<Option<f64>> {
        let column = table.column(name).unwrap().f64().unwrap();
        (0..column.len()).map(|i| column.get(i)).collect()
    };
    let cells: Vec<Option<u64>> = {
        let column = table.column("cells_per_length").unwrap().u64().unwrap();
        (0..column.len()).map(|i| column.get(i)).collect()
    };
    assert_eq!(
        cells,
        [24, 24, 28, 28, 32, 32].map(Some).to_vec(),
        "sorted coarse to fine"
    );
    let (value, change) = (floats("value"), floats("change_to_finer"));
    let rollouts = sql(
        &lake,
        "SELECT displacement FROM rollouts ORDER BY displacement",
    )
    .unwrap();
    assert_eq!(rollouts.height(), 3);
    for r in 0..3 {
        // One period from rest: the period's displacement, from the frames at t = 0 and t = T, is the
        // rollout's net displacement.
        let (period, net) = (value[2 * r].unwrap(), value[2 * r + 1].unwrap());
        assert!(
            (period - net).abs() < 1e-12 * net && net > 0.0,
            "{period} {net}"
        );
    }
    for q in 0..2 {
        let expected = (value[q].unwrap() - value[2 + q].unwrap()) / value[2 + q].unwrap();
        assert!((change[q].unwrap() - expected).abs() < 1e-12);
        assert_eq!(change[4 + q], None, "the finest has no finer resolution");
    }
    // The extrapolation is the same for every resolution of a quantity, with its order, or absent for both.
    let (extrapolated, order) = (floats("extrapolated"), floats("order"));
    for q in 0..2 {
        assert!(extrapolated[q] == extrapolated[2 + q] && extrapolated[q] == extrapolated[4 + q]);
        assert_eq!(extrapolated[q].is_some(), order[q].is_some());
    }
}

#[test]
fn the_convergence_analysis_refuses_a_resolution_named_twice() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let options = LoadOptions {
        overrides: vec!["steps.convergence.config.cells_per_length=[16, 24, 16]".into()],
        ..LoadOptions::default()
    };
    let file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../pipelines/validation/swimmer-convergence.yaml");
    let message = match load(&file, registry(), &options) {
        Err(e) => e.to_string(),
        Ok(runs) => match run(&runs[0], &lake, registry(), &quiet()) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a repeated resolution ran"),
        },
    };
    assert!(
        message.contains("cells_per_length[2]") && message.contains("named twice"),
        "{message}"
    );
}
