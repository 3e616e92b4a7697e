//! A single run split into parts by hand, as a cluster's job array runs it: the preparation, shards of the
//! sweep's rollouts (concurrently, and one killed and run again), the whole run that assembles them; and the
//! refusals of `run --shard`, `--after-shards` and `submit`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const SWEEP: &str = "pipelines/examples/sweep-sharded.yaml";

fn command(lake: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_wriggler"));
    command
        .arg("--lake")
        .arg(lake)
        .args(args)
        .current_dir(repo())
        .env_remove("SLURM_ARRAY_TASK_ID");
    command
}

fn wriggler(lake: &Path, args: &[&str]) -> Output {
    command(lake, args)
        .output()
        .expect("the wriggler binary runs")
}

fn spawn(lake: &Path, args: &[&str]) -> Child {
    command(lake, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the wriggler binary starts")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status.code(),
        text(&out.stdout),
        text(&out.stderr)
    );
    text(&out.stdout)
}

fn csv(lake: &Path, sql: &str) -> String {
    ok(&wriggler(lake, &["query", sql, "--format", "csv"]))
}

/// What must be equal between two lakes of the same pipeline: every frame of every rollout, the rollouts'
/// outcomes, and the training that consumed the assembled dataset.
fn results(lake: &Path) -> [String; 3] {
    [
        csv(
            lake,
            "SELECT rollout_id, frame, time, x, y, vx, vy, heading, fx, fy, torque FROM frames \
             ORDER BY rollout_id, frame",
        ),
        csv(
            lake,
            "SELECT rollout_id, status, frames, displacement FROM rollouts ORDER BY rollout_id",
        ),
        csv(
            lake,
            "SELECT epoch, train_loss, validation_loss, test_loss FROM training ORDER BY epoch",
        ),
    ]
}

#[test]
fn shards_of_a_sweep_run_concurrently_and_assemble_into_what_one_process_computes() {
    let tmp = tempfile::tempdir().unwrap();
    let single = tmp.path().join("single");
    ok(&wriggler(&single, &["run", SWEEP, "--quiet"]));

    let sharded = tmp.path().join("sharded");
    ok(&wriggler(
        &sharded,
        &["run", SWEEP, "--prepare-shards", "--quiet"],
    ));
    let shards: Vec<Child> = ["0/2", "1/2"]
        .iter()
        .map(|s| spawn(&sharded, &["run", SWEEP, "--shard", s, "--quiet"]))
        .collect();
    for shard in shards {
        ok(&shard.wait_with_output().unwrap());
    }
    let status = ok(&wriggler(&sharded, &["status", SWEEP]));
    assert!(
        status.contains("shard 0/2") && status.contains("shard 1/2"),
        "{status}"
    );
    assert!(
        status.contains("not run"),
        "the whole run is still to come: {status}"
    );
    let finish = ok(&wriggler(&sharded, &["run", SWEEP, "--after-shards", "2"]));
    assert!(finish.contains("complete"), "{finish}");

    assert_eq!(results(&single), results(&sharded));
    // Every rollout ran once, in the shard that owned it; the whole run took them from the cache.
    let per_run = csv(
        &sharded,
        "SELECT run, count(*) AS n FROM rollouts GROUP BY run ORDER BY run",
    );
    let lines: Vec<&str> = per_run.lines().skip(1).collect();
    assert_eq!(lines.len(), 2, "{per_run}");
    assert!(
        lines[0].ends_with(".shard-0-of-2,4") && lines[1].ends_with(".shard-1-of-2,4"),
        "{per_run}"
    );
    let run_id = finish
        .lines()
        .find_map(|l| {
            l.split(':')
                .next()
                .filter(|id| id.starts_with("sweep-sharded-"))
        })
        .expect("the run id is printed")
        .to_string();
    let record: serde_json::Value = serde_json::from_slice(
        &std::fs::read(sharded.join("runs").join(&run_id).join("run.json")).unwrap(),
    )
    .unwrap();
    let sources: Vec<&str> = record["assembled_from"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["run_id"].as_str().unwrap())
        .collect();
    assert_eq!(
        sources,
        [
            format!("{run_id}.shard-0-of-2"),
            format!("{run_id}.shard-1-of-2")
        ]
    );
    assert!(record["assembled_from"][0]["host"].is_string());
}

#[test]
fn a_killed_shard_is_run_again_alone_and_picks_up_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    ok(&wriggler(
        &lake,
        &["run", SWEEP, "--prepare-shards", "--quiet"],
    ));
    let cached = |lake: &Path| {
        std::fs::read_dir(lake.join("cache/rollouts"))
            .map(|d| d.count())
            .unwrap_or(0)
    };
    let mut shard = spawn(&lake, &["run", SWEEP, "--shard", "1/2", "--quiet"]);
    let started = Instant::now();
    while cached(&lake) < 1 {
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "no rollout finished"
        );
        assert!(shard.try_wait().unwrap().is_none(), "the shard ended early");
        std::thread::sleep(Duration::from_millis(20));
    }
    shard.kill().unwrap();
    shard.wait().unwrap();
    let done_before = cached(&lake);
    assert!(done_before < 4, "killed before its last rollout");
    let status = ok(&wriggler(&lake, &["status", SWEEP]));
    assert!(status.contains("killed during attempt 1"), "{status}");

    let early = wriggler(&lake, &["run", SWEEP, "--after-shards", "2"]);
    assert_eq!(early.status.code(), Some(2), "{}", text(&early.stderr));
    let message = text(&early.stderr);
    assert!(
        message.contains("2 of 2 shard runs are not complete")
            && message.contains("shard 0 has not run")
            && message.contains("shard 1 was killed"),
        "{message}"
    );

    ok(&wriggler(
        &lake,
        &["run", SWEEP, "--shard", "1/2", "--quiet"],
    ));
    ok(&wriggler(
        &lake,
        &["run", SWEEP, "--shard", "0/2", "--quiet"],
    ));
    ok(&wriggler(
        &lake,
        &["run", SWEEP, "--after-shards", "2", "--quiet"],
    ));
    // The rerun ran only what the kill left: the finished rollouts came from the cache, the one cut off is
    // recorded as interrupted and ran again.
    assert_eq!(cached(&lake), 8);
    assert_eq!(
        csv(
            &lake,
            "SELECT count(*) AS n FROM rollouts WHERE status = 'complete'"
        ),
        "n\n8\n"
    );
    // A kill between two rollouts leaves nothing to recover; one inside a rollout leaves it interrupted.
    let interrupted = csv(
        &lake,
        "SELECT count(*) AS n FROM rollouts WHERE status <> 'complete'",
    );
    assert!(
        interrupted == "n\n0\n" || interrupted == "n\n1\n",
        "{interrupted}"
    );
    assert_eq!(
        csv(
            &lake,
            "SELECT count(*) AS n FROM runs WHERE run LIKE '%.shard-1-of-2' AND status = 'complete'"
        ),
        "n\n1\n"
    );
}

#[test]
fn shard_and_submit_refusals_name_what_is_wrong_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let refused = |args: &[&str], needle: &str| {
        let out = wriggler(&lake, args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            text(&out.stderr)
        );
        assert!(
            text(&out.stderr).contains(needle),
            "{args:?}: {}",
            text(&out.stderr)
        );
    };
    refused(&["run", SWEEP, "--shard", "2/2"], "need 0 <= index < count");
    refused(&["run", SWEEP, "--shard", "one/2"], "is not a number");
    refused(
        &["run", "pipelines/examples/vacuum.yaml", "--prepare-shards"],
        "no step deals its units to shards",
    );
    refused(
        &["submit", SWEEP, "--slurm", "--array", "0"],
        "needs at least 1 task",
    );
    refused(&["submit", SWEEP, "--array", "2"], "--slurm");
    refused(
        &[
            "submit",
            "pipelines/examples/vacuum.yaml",
            "--slurm",
            "--array",
            "2",
        ],
        "none of its steps deals its units to shards",
    );
    assert!(!lake.exists(), "a refusal writes nothing");

    // A pipeline changed between the shards and the finishing run.
    let small = ["-s", "steps.sweep.config.sampling.samples=3"];
    ok(&wriggler(
        &lake,
        &[&["run", SWEEP, "--prepare-shards", "-q"], &small[..]].concat(),
    ));
    ok(&wriggler(
        &lake,
        &[&["run", SWEEP, "--shard", "0/2", "-q"], &small[..]].concat(),
    ));
    // Inside a job array the task's shard is the default.
    ok(
        &command(&lake, &[&["run", SWEEP, "-q"], &small[..]].concat())
            .env("SLURM_ARRAY_TASK_ID", "11")
            .env("SLURM_ARRAY_TASK_MIN", "10")
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .output()
            .unwrap(),
    );
    let runs = csv(&lake, "SELECT DISTINCT run FROM runs ORDER BY run");
    assert!(runs.contains(".shard-1-of-2"), "{runs}");
    refused(
        &[
            "run",
            SWEEP,
            "-s",
            "steps.sweep.config.sampling.samples=4",
            "--after-shards",
            "2",
        ],
        "ran with another configuration",
    );
    ok(&wriggler(
        &lake,
        &[&["run", SWEEP, "--after-shards", "2", "-q"], &small[..]].concat(),
    ));

    // sbatch missing: a clear error, nothing submitted.
    let empty = tmp.path().join("empty-path");
    std::fs::create_dir_all(&empty).unwrap();
    let out = command(&lake, &["submit", SWEEP, "--slurm", "--array", "2"])
        .env("PATH", &empty)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("sbatch is not on PATH"),
        "{}",
        text(&out.stderr)
    );
    assert!(!lake.join("submissions").exists());

    // The scripts of a single run: preparation, the array over the shards, the finish after it.
    let dry = ok(&wriggler(
        &lake,
        &[
            "submit",
            SWEEP,
            "--slurm",
            "--array",
            "4",
            "--partition",
            "short",
            "--time",
            "0:30:00",
            "--cpus-per-task",
            "2",
            "--dry-run",
            "--",
            "--mem=2G",
        ],
    ));
    for needle in [
        "prepare.sbatch",
        "--prepare-shards",
        "#SBATCH --array=0-3",
        "--shard \"$SLURM_ARRAY_TASK_ID/4\"",
        "--after-shards 4",
        "#SBATCH --partition=short",
        "#SBATCH --time=0:30:00",
        "#SBATCH --cpus-per-task=2",
        "#SBATCH --mem=2G",
    ] {
        assert!(dry.contains(needle), "{needle} in\n{dry}");
    }
    // A multirun's array takes its runs; no preparation.
    let dry = ok(&wriggler(
        &lake,
        &[
            "submit",
            "pipelines/examples/vacuum.yaml",
            "-s",
            "sim.cycles=0.5,1",
            "--multirun",
            "--slurm",
            "--array",
            "2",
            "--dry-run",
        ],
    ));
    assert!(
        !dry.contains("--prepare-shards") && dry.contains("--multirun"),
        "{dry}"
    );
}

/// Where `name` is installed: on PATH, or in the system folders daemons go to.
fn program(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/usr/local/sbin", "/usr/bin"].map(PathBuf::from))
        .map(|dir| dir.join(name))
        .find(|candidate| candidate.is_file())
}

/// A single-node Slurm cluster of this machine's own daemons (slurmctld and slurmd, auth/none, state, spool
/// and logs in a temporary folder, on free ports), stopped when dropped.
struct Cluster {
    dir: tempfile::TempDir,
    daemons: Vec<Child>,
}

impl Cluster {
    /// Starts the cluster, or says why it cannot (no Slurm installed, not root) and returns None.
    fn start() -> Option<Self> {
        let missing: Vec<&str> = [
            "slurmctld",
            "slurmd",
            "sbatch",
            "squeue",
            "sinfo",
            "scontrol",
        ]
        .into_iter()
        .filter(|p| program(p).is_none())
        .collect();
        if !missing.is_empty() {
            eprintln!(
                "skipped: the Slurm test needs {} (Debian: apt-get install slurm-wlm; CI installs it)",
                missing.join(", ")
            );
            return None;
        }
        let uid = text(&Command::new("id").arg("-u").output().unwrap().stdout);
        if uid.trim() != "0" {
            eprintln!("skipped: the Slurm test starts slurmd, which runs as root");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let port = || {
            std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        };
        let (ctld_port, slurmd_port) = (port(), port());
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let d = dir.path().display();
        for sub in ["state", "spool", "logs"] {
            std::fs::create_dir_all(dir.path().join(sub)).unwrap();
        }
        let conf = format!(
            "ClusterName=wriggler-test\nSlurmctldHost=localhost\nSlurmctldPort={ctld_port}\n\
             SlurmdPort={slurmd_port}\nAuthType=auth/none\nCredType=cred/none\nSlurmUser=root\n\
             SlurmdUser=root\nProctrackType=proctrack/pgid\nTaskPlugin=task/none\n\
             JobAcctGatherType=jobacct_gather/none\nMpiDefault=none\nSchedulerType=sched/builtin\n\
             SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nReturnToService=2\n\
             StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\n\
             SlurmdPidFile={d}/slurmd.pid\nSlurmctldLogFile={d}/logs/slurmctld.log\n\
             SlurmdLogFile={d}/logs/slurmd.log\n\
             NodeName=wriggler-node NodeHostname=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=1000 \
             State=UNKNOWN\nPartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n"
        );
        std::fs::write(dir.path().join("slurm.conf"), conf).unwrap();
        let mut cluster = Cluster {
            dir,
            daemons: Vec::new(),
        };
        let conf = cluster.conf();
        for args in [
            vec!["slurmctld", "-D", "-c", "-f"],
            vec!["slurmd", "-D", "-N", "wriggler-node", "-f"],
        ] {
            let child = Command::new(program(args[0]).unwrap())
                .args(&args[1..])
                .arg(&conf)
                .env("SLURM_CONF", &conf)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("the Slurm daemon starts");
            cluster.daemons.push(child);
        }
        let started = Instant::now();
        loop {
            let out = cluster.client("sinfo", &["-h", "-o", "%t"]);
            if text(&out.stdout).trim() == "idle" {
                return Some(cluster);
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "the test cluster did not come up: {}{}",
                text(&out.stderr),
                std::fs::read_to_string(cluster.dir.path().join("logs/slurmctld.log"))
                    .unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }

    fn client(&self, name: &str, args: &[&str]) -> Output {
        Command::new(program(name).unwrap())
            .args(args)
            .env("SLURM_CONF", self.conf())
            .output()
            .expect("the Slurm client runs")
    }

    /// Waits until none of `jobs` is queued or running.
    fn wait(&self, jobs: &[String], limit: Duration) {
        let started = Instant::now();
        loop {
            let out = self.client("squeue", &["-h", "-j", &jobs.join(","), "-o", "%i %t"]);
            if text(&out.stdout).trim().is_empty() {
                return;
            }
            assert!(
                started.elapsed() < limit,
                "jobs still queued after {limit:?}: {}",
                text(&out.stdout)
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for daemon in &mut self.daemons {
            let _ = Command::new("kill").arg(daemon.id().to_string()).status();
            let _ = daemon.wait();
        }
    }
}

#[test]
fn a_slurm_job_array_of_four_shards_writes_the_lake_one_process_writes() {
    let Some(cluster) = Cluster::start() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    // Slurm refuses the array (more tasks than MaxArraySize) after the preparation was queued: that job is
    // cancelled, nothing is left queued.
    let refused = command(
        &lake,
        &[
            "submit",
            SWEEP,
            "--slurm",
            "--array",
            "100000",
            "--",
            "--begin=now+1hour",
        ],
    )
    .env("SLURM_CONF", cluster.conf())
    .output()
    .unwrap();
    let message = text(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{message}");
    assert!(
        message.contains("sbatch refused the shards job")
            && message.contains("cancelled the jobs submitted before it"),
        "{message}"
    );
    let queued = cluster.client("squeue", &["-h", "-t", "PENDING,RUNNING"]);
    assert_eq!(text(&queued.stdout).trim(), "", "nothing left queued");

    let submitted = ok(
        &command(&lake, &["submit", SWEEP, "--slurm", "--array", "4"])
            .env("SLURM_CONF", cluster.conf())
            .output()
            .unwrap(),
    );
    let jobs: Vec<String> = submitted
        .lines()
        .find_map(|l| l.split_once("jobs "))
        .expect("the job ids are printed")
        .1
        .split(", ")
        .map(|job| job.rsplit(' ').next().unwrap().to_string())
        .collect();
    assert_eq!(jobs.len(), 3, "{submitted}");
    cluster.wait(&jobs, Duration::from_secs(900));
    let finish = cluster.client("scontrol", &["show", "job", &jobs[2]]);
    let logs: String = std::fs::read_dir(lake.join("submissions"))
        .unwrap()
        .flat_map(|d| std::fs::read_dir(d.unwrap().path()).unwrap())
        .map(|f| f.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "log"))
        .map(|p| format!("{}:\n{}", p.display(), std::fs::read_to_string(&p).unwrap()))
        .collect();
    assert!(
        text(&finish.stdout).contains("JobState=COMPLETED"),
        "{}\n{logs}",
        text(&finish.stdout)
    );
    let status = ok(&wriggler(&lake, &["status", SWEEP]));
    assert_eq!(
        status.matches("complete on").count(),
        6,
        "whole run, preparation, 4 shards: {status}"
    );
    assert!(status.contains("latest submission"), "{status}");

    let single = tmp.path().join("single");
    ok(&wriggler(&single, &["run", SWEEP, "--quiet"]));
    assert_eq!(results(&single), results(&lake));
}
