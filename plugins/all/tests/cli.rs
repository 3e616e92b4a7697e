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
    let ids: Vec<&str> = plugins
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    for id in [
        "gait/parametric",
        "solver/kinematic",
        "solver/ib-lbm",
        "analysis/summary",
    ] {
        assert_eq!(
            ids.iter().filter(|i| **i == id).count(),
            1,
            "{id} in {ids:?}"
        );
    }
    let table = wriggler(tmp.path(), &["plugins"]);
    assert!(text(&table.stdout).contains("solver/kinematic"));
}

#[test]
fn vacuum_pipeline_runs_is_cached_and_answers_queries() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let out = wriggler(
        &lake,
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=1",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains(": complete (3 steps, 0 from cache)"),
        "{}",
        text(&out.stdout)
    );
    let again = wriggler(
        &lake,
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=1",
            "--quiet",
        ],
    );
    assert!(
        text(&again.stdout).contains("served from cache"),
        "{}",
        text(&again.stdout)
    );

    let csv = wriggler(
        &lake,
        &[
            "query",
            "SELECT status, frames FROM rollouts",
            "--format",
            "csv",
        ],
    );
    assert!(csv.status.success(), "{}", text(&csv.stderr));
    assert_eq!(text(&csv.stdout).trim(), "status,frames\ncomplete,51");
    let json = wriggler(
        &lake,
        &[
            "query",
            "SELECT count(*) AS n FROM frames",
            "--format",
            "json",
        ],
    );
    let rows: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(rows[0]["n"], 51);
    let tables = wriggler(&lake, &["tables"]);
    assert!(text(&tables.stdout).contains("rollouts"));
}

#[test]
fn a_sweep_runs_once_per_combination() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wriggler(
        tmp.path(),
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5,1",
            "--quiet",
        ],
    );
    assert_eq!(
        out.status.code(),
        Some(2),
        "a sweep without --multirun is refused"
    );
    assert!(
        text(&out.stderr).contains("pass --multirun"),
        "{}",
        text(&out.stderr)
    );
    let out = wriggler(
        tmp.path(),
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5,1",
            "--multirun",
            "--quiet",
        ],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let q = wriggler(
        tmp.path(),
        &[
            "query",
            "SELECT cycles FROM rollouts ORDER BY cycles",
            "--format",
            "csv",
        ],
    );
    assert_eq!(text(&q.stdout).trim(), "cycles\n0.5\n1");
}

#[test]
fn an_invalid_pipeline_exits_2_with_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let out = wriggler(
        tmp.path(),
        &["run", "tests/fixtures/invalid-unknown-field.yaml"],
    );
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.starts_with("wriggler: pipeline is invalid"), "{err}");
    assert!(
        err.contains("tests/fixtures/invalid-unknown-field.yaml:6:7"),
        "{err}"
    );
    assert!(!tmp.path().join("runs").exists(), "nothing ran");
}

#[test]
fn an_unwritable_lake_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let lake = file.join("lake");
    let out = wriggler(&lake, &["run", "pipelines/examples/vacuum.yaml", "--quiet"]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(
        err.contains(&lake.display().to_string()) || err.contains(&file.display().to_string()),
        "{err}"
    );
}

#[test]
fn bench_surrogate_names_a_missing_model_and_rejects_zero_repeats() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("no-such-model");
    let model = missing.to_str().unwrap();
    let out = wriggler(
        tmp.path(),
        &["bench", "surrogate", "--model", model, "--cfd-repeats", "0"],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("no-such-model"),
        "{}",
        text(&out.stderr)
    );
    let out = wriggler(
        tmp.path(),
        &["bench", "surrogate", "--model", model, "--repeats", "0"],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--repeats"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn querying_a_missing_lake_or_a_corrupt_file_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let out = wriggler(&missing, &["query", "SELECT 1"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("nope"), "{}", text(&out.stderr));

    let lake = tmp.path().join("lake");
    assert!(
        wriggler(
            &lake,
            &[
                "run",
                "pipelines/examples/vacuum.yaml",
                "-s",
                "sim.cycles=0.5",
                "--quiet"
            ]
        )
        .status
        .success()
    );
    let bad_dir = lake.join("tables/rollouts/run=broken/shard=0");
    std::fs::create_dir_all(&bad_dir).unwrap();
    std::fs::write(bad_dir.join("junk.parquet"), b"not parquet at all").unwrap();
    let out = wriggler(&lake, &["query", "SELECT * FROM rollouts"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("junk.parquet"),
        "{}",
        text(&out.stderr)
    );
}

fn partial_mcap(dir: &Path) -> Option<PathBuf> {
    for entry in std::fs::read_dir(dir).ok()?.filter_map(Result::ok) {
        let path = entry.path();
        if path.is_dir() {
            if let Some(found) = partial_mcap(&path) {
                return Some(found);
            }
        } else if path.to_string_lossy().ends_with(".mcap.partial")
            && std::fs::metadata(&path).is_ok_and(|m| m.len() > 50_000)
        {
            return Some(path);
        }
    }
    None
}

#[test]
fn a_killed_run_resumes_and_keeps_the_partial_rollout_as_interrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let args = [
        "run",
        "pipelines/examples/vacuum.yaml",
        "-s",
        "sim.cycles=300",
        "-s",
        "sim.solver.record_every=20",
        "--quiet",
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_wriggler"))
        .arg("--lake")
        .arg(&lake)
        .args(args)
        .current_dir(repo())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it (SIGKILL: no chance to clean up) once whole chunks of the rollout are on disk.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while partial_mcap(&lake.join("mcap")).is_none() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run finished before it could be killed"
        );
        assert!(
            std::time::Instant::now() < deadline,
            "no partial MCAP appeared"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();

    let out = wriggler(&lake, &args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let q = wriggler(
        &lake,
        &[
            "query",
            "SELECT status, frames FROM rollouts ORDER BY status",
            "--format",
            "csv",
        ],
    );
    let csv = text(&q.stdout);
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert_eq!(rows[1], "complete,3001");
    let interrupted: Vec<&str> = rows[2].split(',').collect();
    assert_eq!(interrupted[0], "interrupted");
    assert!(
        interrupted[1].parse::<u64>().unwrap() > 0,
        "the killed rollout kept its frames: {csv}"
    );
    let runs = wriggler(
        &lake,
        &[
            "query",
            "SELECT status FROM runs ORDER BY attempt",
            "--format",
            "csv",
        ],
    );
    // The killed attempt is recorded as interrupted when the run resumes.
    assert_eq!(text(&runs.stdout).trim(), "status\ninterrupted\ncomplete");
}

#[test]
fn shards_split_a_multirun_and_the_lake_reads_them_as_one() {
    let tmp = tempfile::tempdir().unwrap();
    for shard in ["0/2", "1/2"] {
        let out = wriggler(
            tmp.path(),
            &[
                "run",
                "pipelines/examples/vacuum.yaml",
                "-s",
                "sim.cycles=0.5,1",
                "--multirun",
                "--shard",
                shard,
                "--quiet",
            ],
        );
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert_eq!(
            text(&out.stdout).lines().count(),
            1,
            "one run per shard: {}",
            text(&out.stdout)
        );
    }
    let q = wriggler(
        tmp.path(),
        &[
            "query",
            "SELECT shard, cycles FROM rollouts ORDER BY cycles",
            "--format",
            "csv",
        ],
    );
    assert_eq!(text(&q.stdout).trim(), "shard,cycles\n0,0.5\n1,1");
}

#[test]
fn view_and_report_write_their_files_and_unknown_ids_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let run = wriggler(
        &lake,
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5",
            "--quiet",
        ],
    );
    assert!(run.status.success(), "{}", text(&run.stderr));

    // `run --rerun` writes the recording when the run ends (here served from the cache).
    let recorded = tmp.path().join("run.rrd");
    let again = wriggler(
        &lake,
        &[
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5",
            "--quiet",
            "--rerun",
            recorded.to_str().unwrap(),
        ],
    );
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert_eq!(&std::fs::read(&recorded).unwrap()[..4], b"RRF2");

    let view = wriggler(&lake, &["view", "vacuum-*"]);
    assert!(view.status.success(), "{}", text(&view.stderr));
    let stdout = text(&view.stdout);
    assert!(
        stdout.contains("no surface forces") && stdout.contains("1 rollouts"),
        "{stdout}"
    );
    let rrd = lake.join("views/vacuum-_.rrd");
    // Rerun's file header: the magic "RRF2".
    assert_eq!(
        &std::fs::read(&rrd).unwrap()[..4],
        b"RRF2",
        "{}",
        rrd.display()
    );

    // An unknown id next to a known one: the known one is still recorded, and the exit code says 2.
    let out = tmp.path().join("both.rrd");
    let partly = wriggler(
        &lake,
        &[
            "view",
            "vacuum-*",
            "no-such-run",
            "-o",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(partly.status.code(), Some(2));
    assert!(
        text(&partly.stderr).contains("no-such-run"),
        "{}",
        text(&partly.stderr)
    );
    assert!(out.is_file());

    let dir = tmp.path().join("report");
    let report = wriggler(&lake, &["report", "vacuum-*", "-o", dir.to_str().unwrap()]);
    assert!(report.status.success(), "{}", text(&report.stderr));
    assert!(dir.join("report.md").is_file() && dir.join("trajectories.png").is_file());
    assert!(
        text(&report.stderr).contains("note: no model/* steps"),
        "{}",
        text(&report.stderr)
    );
    let missing = wriggler(&lake, &["report", "no-such-run"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        text(&missing.stderr).contains("its runs: vacuum-"),
        "{}",
        text(&missing.stderr)
    );
}

#[test]
fn a_shard_that_owns_no_run_says_so_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let args = |shard| {
        [
            "run",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5,1",
            "--multirun",
            "--shard",
            shard,
        ]
    };
    let out = wriggler(&lake, &args("4/5"));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("shard 4/5 owns none of the 2 run(s)") && stderr.contains("shards 0 to 1"),
        "{stderr}"
    );
    assert!(!lake.join("runs").exists());
}

#[test]
fn a_sweep_beyond_the_bound_is_refused_by_count_before_it_is_expanded() {
    let tmp = tempfile::tempdir().unwrap();
    // Refused from the counts alone: expanded, the first grew past 19 GB in 80 s.
    let out = wriggler(
        tmp.path(),
        &[
            "check",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.solver.record_every=range(1,100000000)",
            "--multirun",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("99999999 values"), "{stderr}");
    let out = wriggler(
        tmp.path(),
        &[
            "check",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=range(1,200)",
            "-s",
            "seed=range(0,100)",
            "--multirun",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("would make 19900 runs") && stderr.contains("--max-runs"),
        "{stderr}"
    );
    let out = wriggler(
        tmp.path(),
        &[
            "check",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=1,2,3",
            "--multirun",
            "--max-runs",
            "3",
        ],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).starts_with("pipelines/examples/vacuum.yaml: 3 run(s)"));
}
