//! The `wriggler` binary end to end: exit codes, messages, and the lake it writes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn wriggler(lake: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wriggler"))
        .arg("--lake")
        .arg(lake)
        .args(args)
        .current_dir(repo())
        .output()
        .expect("the wriggler binary runs")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn plugins_json_lists_every_plugin_with_config_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wriggler(tmp.path(), &["plugins", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let plugins: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ids: Vec<&str> = plugins.as_array().unwrap().iter().map(|p| p["id"].as_str().unwrap()).collect();
    assert_eq!(ids, vec!["gait/parametric", "solver/kinematic", "analysis/summary"]);
    let table = wriggler(tmp.path(), &["plugins"]);
    assert!(text(&table.stdout).contains("solver/kinematic"));
}

#[test]
fn quickstart_runs_is_cached_and_answers_queries() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let out = wriggler(&lake, &["run", "pipelines/quickstart.yaml", "-s", "sim.cycles=1", "--quiet"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(": complete (3 steps, 0 from cache)"), "{}", text(&out.stdout));
    let again = wriggler(&lake, &["run", "pipelines/quickstart.yaml", "-s", "sim.cycles=1", "--quiet"]);
    assert!(text(&again.stdout).contains("served from cache"), "{}", text(&again.stdout));

    let csv = wriggler(&lake, &["query", "SELECT status, frames FROM rollouts", "--format", "csv"]);
    assert!(csv.status.success(), "{}", text(&csv.stderr));
    assert_eq!(text(&csv.stdout).trim(), "status,frames\ncomplete,51");
    let json = wriggler(&lake, &["query", "SELECT count(*) AS n FROM frames", "--format", "json"]);
    let rows: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(rows[0]["n"], 51);
    let tables = wriggler(&lake, &["tables"]);
    assert!(text(&tables.stdout).contains("rollouts"));
}

#[test]
fn a_sweep_runs_once_per_combination() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wriggler(tmp.path(), &["run", "pipelines/quickstart.yaml", "-s", "sim.cycles=0.5,1", "--quiet"]);
    assert_eq!(out.status.code(), Some(2), "a sweep without --multirun is refused");
    assert!(text(&out.stderr).contains("pass --multirun"), "{}", text(&out.stderr));
    let out = wriggler(tmp.path(), &["run", "pipelines/quickstart.yaml", "-s", "sim.cycles=0.5,1", "--multirun", "--quiet"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let q = wriggler(tmp.path(), &["query", "SELECT cycles FROM rollouts ORDER BY cycles", "--format", "csv"]);
    assert_eq!(text(&q.stdout).trim(), "cycles\n0.5\n1");
}

#[test]
fn an_invalid_pipeline_exits_2_with_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wriggler(tmp.path(), &["run", "tests/fixtures/invalid-unknown-field.yaml"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.starts_with("wriggler: pipeline is invalid"), "{err}");
    assert!(err.contains("tests/fixtures/invalid-unknown-field.yaml:6:7"), "{err}");
    assert!(!tmp.path().join("runs").exists(), "nothing ran");
}

#[test]
fn an_unwritable_lake_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let lake = file.join("lake");
    let out = wriggler(&lake, &["run", "pipelines/quickstart.yaml", "--quiet"]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(err.contains(&lake.display().to_string()) || err.contains(&file.display().to_string()), "{err}");
}

#[test]
fn querying_a_missing_lake_or_a_corrupt_file_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let out = wriggler(&missing, &["query", "SELECT 1"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("nope"), "{}", text(&out.stderr));

    let lake = tmp.path().join("lake");
    assert!(wriggler(&lake, &["run", "pipelines/quickstart.yaml", "-s", "sim.cycles=0.5", "--quiet"]).status.success());
    let bad_dir = lake.join("tables/rollouts/run=broken/shard=0");
    std::fs::create_dir_all(&bad_dir).unwrap();
    std::fs::write(bad_dir.join("junk.parquet"), b"not parquet at all").unwrap();
    let out = wriggler(&lake, &["query", "SELECT * FROM rollouts"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("junk.parquet"), "{}", text(&out.stderr));
}
