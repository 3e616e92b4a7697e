//! Running on a cluster: `wriggler submit --slurm` writes and submits the sbatch scripts of a job array over a
//! pipeline's independent units, and `wriggler status` tells where the parts of its runs stand.
//!
//! wriggler schedules nothing itself. A single run is split into parts that are runs of their own (see
//! [`RunPart`]): a preparation job runs the steps before the sharded one, the array's tasks each run one shard
//! of that step's units, and a finishing job (`afterok` on the array) runs the whole run, which finds every
//! shard's work in the lake's caches, assembles the step and runs the steps after it. A multirun's array
//! tasks each take a share of its runs instead. Each job is a plain `wriggler run`, so a failed or killed
//! part is resubmitted, or run by hand, alone.

use crate::{Failure, LoadArgs};
use anyhow::{Context, anyhow};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use wriggler_lake::{Lake, RunPart, RunStatus};
use wriggler_pipeline::ResolvedRun;
use wriggler_plugin::{Registry, Shard};

/// What `submit` takes.
#[derive(clap::Args)]
pub(crate) struct SubmitArgs {
    #[command(flatten)]
    pub(crate) load: LoadArgs,
    /// Submit to Slurm with sbatch (the scheduler wriggler submits to).
    #[arg(long)]
    pub(crate) slurm: bool,
    /// Tasks of the job array: the number of shards.
    #[arg(long, value_name = "N")]
    pub(crate) array: u32,
    /// The Slurm partition (sbatch --partition).
    #[arg(long)]
    pub(crate) partition: Option<String>,
    /// Wall-time limit of each job (sbatch --time, e.g. 2:00:00).
    #[arg(long)]
    pub(crate) time: Option<String>,
    /// CPUs of each task (sbatch --cpus-per-task); the rollouts of a shard run on them in parallel.
    #[arg(long, value_name = "C")]
    pub(crate) cpus_per_task: Option<u32>,
    /// Print the scripts and submit nothing.
    #[arg(long)]
    pub(crate) dry_run: bool,
    /// Further sbatch options, after `--` (e.g. `-- --account=lab --mem=8G`), added to every job.
    #[arg(last = true, value_name = "SBATCH OPTIONS")]
    pub(crate) sbatch: Vec<String>,
}

/// One job of a submission.
struct Job {
    /// `prepare`, `shards` or `finish`.
    role: &'static str,
    /// The script.
    script: String,
}

/// `wriggler submit`.
pub(crate) fn submit(
    lake_dir: &Path,
    args: SubmitArgs,
    registry: &Registry,
) -> Result<(), Failure> {
    let invalid = |message: String| Failure {
        code: 2,
        error: anyhow!(message),
    };
    if !args.slurm {
        return Err(invalid(
            "name the scheduler: `wriggler submit PIPELINE --slurm --array N` (Slurm is the one supported)"
                .into(),
        ));
    }
    if args.array == 0 {
        return Err(invalid(
            "--array 0: a job array needs at least 1 task".into(),
        ));
    }
    // The pipeline is checked here, before anything is submitted.
    let runs = args.load.load(registry)?;
    let lake_dir = absolute(lake_dir).context("the lake's folder")?;
    let pipeline = absolute(&args.load.pipeline).context("the pipeline file")?;
    if let Some(warning) = node_local(&lake_dir) {
        eprintln!("wriggler: warning: {warning}");
    }
    let exe = std::env::current_exe().context("the path of this wriggler binary")?;
    let workdir = std::env::current_dir().context("the working directory")?;
    let name = &runs[0].name;
    let stamp = chrono::Utc::now().format("%Y%m%dT%H%M%SZ");
    let folder = lake_dir.join("submissions").join(format!("{name}-{stamp}"));
    let jobs = scripts(&ScriptPlan {
        args: &args,
        runs: &runs,
        exe: &exe,
        workdir: &workdir,
        lake: &lake_dir,
        pipeline: &pipeline,
        logs: &folder,
        registry,
    })
    .map_err(invalid)?;
    if args.dry_run {
        for job in &jobs {
            println!("# {}/{}.sbatch", folder.display(), job.role);
            println!("{}", job.script);
        }
        return Ok(());
    }
    let sbatch = which("sbatch").ok_or_else(|| {
        anyhow!(
            "sbatch is not on PATH: `wriggler submit --slurm` needs Slurm's client commands on this machine \
             (`--dry-run` prints the scripts without them)"
        )
    })?;
    let lake = Lake::open(&lake_dir)?;
    lake.ensure_writable(&folder)?;
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot create {}", folder.display()))?;
    let mut ids: Vec<(&str, String)> = Vec::new();
    for job in &jobs {
        let path = folder.join(format!("{}.sbatch", job.role));
        Lake::write_bytes_atomic(&path, job.script.as_bytes())?;
        let mut command = Command::new(&sbatch);
        command.arg("--parsable");
        if let Some((_, previous)) = ids.last() {
            command.arg(format!("--dependency=afterok:{previous}"));
        }
        command.arg(&path);
        match run_sbatch(command) {
            Ok(id) => ids.push((job.role, id)),
            Err(message) => {
                let cancelled = cancel(&ids);
                return Err(anyhow!(
                    "sbatch refused the {} job ({message}){cancelled}; the scripts are in {}",
                    job.role,
                    folder.display()
                )
                .into());
            }
        }
    }
    let record = json!({
        "pipeline": pipeline,
        "overrides": args.load.set,
        "multirun": runs.len() > 1,
        "runs": runs.iter().map(|r| r.run_id.as_str()).collect::<Vec<_>>(),
        "config_hashes": runs.iter().map(|r| r.config_hash.as_str()).collect::<Vec<_>>(),
        "shards": args.array,
        "jobs": ids.iter().map(|(role, id)| (role.to_string(), json!(id))).collect::<serde_json::Map<_, _>>(),
        "submitted_at": chrono::Utc::now().to_rfc3339(),
        "host": wriggler_lake::host_name(),
    });
    Lake::write_json_atomic(&folder.join("submission.json"), &record)?;
    let jobs: Vec<String> = ids
        .iter()
        .map(|(role, id)| format!("{role} {id}"))
        .collect();
    println!(
        "submitted {name} ({} run(s), {} shards): jobs {}",
        runs.len(),
        args.array,
        jobs.join(", ")
    );
    println!("lake {}", lake_dir.display());
    println!("scripts and logs {}", folder.display());
    println!(
        "follow it with: wriggler --lake {} status {}",
        lake_dir.display(),
        args.load.pipeline.display()
    );
    Ok(())
}

/// What the scripts are made of.
struct ScriptPlan<'a> {
    args: &'a SubmitArgs,
    runs: &'a [ResolvedRun],
    exe: &'a Path,
    workdir: &'a Path,
    lake: &'a Path,
    pipeline: &'a Path,
    logs: &'a Path,
    registry: &'a Registry,
}

/// The jobs of a submission, in submission order (each after the one before it).
fn scripts(plan: &ScriptPlan<'_>) -> Result<Vec<Job>, String> {
    let n = plan.args.array;
    let multirun = plan.runs.len() > 1;
    let mut base = vec![
        quote(&plan.exe.display().to_string()),
        "--lake".into(),
        quote(&plan.lake.display().to_string()),
        "run".into(),
        quote(&plan.pipeline.display().to_string()),
        "--quiet".into(),
    ];
    for set in &plan.args.load.set {
        base.push("-s".into());
        base.push(quote(set));
    }
    if multirun {
        base.push("--multirun".into());
        base.push(format!("--max-runs {}", plan.args.load.max_runs));
    }
    let command = |extra: &str| {
        let mut parts = base.clone();
        if !extra.is_empty() {
            parts.push(extra.to_string());
        }
        parts.join(" ")
    };
    let header = |role: &str, array: bool| {
        let mut out = String::from("#!/bin/bash\n");
        let name = &plan.runs[0].name;
        let _ = writeln!(out, "#SBATCH --job-name=wriggler-{name}-{role}");
        let log = if array {
            format!("{role}-%A_%a.log")
        } else {
            format!("{role}-%j.log")
        };
        let _ = writeln!(
            out,
            "#SBATCH --output={}",
            quote(&plan.logs.join(log).display().to_string())
        );
        if array {
            let _ = writeln!(out, "#SBATCH --array=0-{}", n - 1);
        }
        if let Some(p) = &plan.args.partition {
            let _ = writeln!(out, "#SBATCH --partition={p}");
        }
        if let Some(t) = &plan.args.time {
            let _ = writeln!(out, "#SBATCH --time={t}");
        }
        if let Some(c) = plan.args.cpus_per_task {
            let _ = writeln!(out, "#SBATCH --cpus-per-task={c}");
        }
        for option in &plan.args.sbatch {
            let _ = writeln!(out, "#SBATCH {option}");
        }
        let _ = writeln!(out, "set -euo pipefail");
        let _ = writeln!(out, "cd {}", quote(&plan.workdir.display().to_string()));
        out
    };
    let shard = format!("--shard \"$SLURM_ARRAY_TASK_ID/{n}\"");
    if multirun {
        return Ok(vec![
            Job {
                role: "shards",
                script: format!("{}{}\n", header("shards", true), command(&shard)),
            },
            Job {
                role: "finish",
                script: format!("{}{}\n", header("finish", false), command("")),
            },
        ]);
    }
    let run = &plan.runs[0];
    if wriggler_pipeline::sharded_step(run, plan.registry).is_none() {
        return Err(format!(
            "{} is one run and none of its steps deals its units to shards (dataset/cfd-sweep does): there \
             is nothing to spread over a job array (a sweep of runs, --multirun, spreads its runs)",
            plan.pipeline.display()
        ));
    }
    Ok(vec![
        Job {
            role: "prepare",
            script: format!(
                "{}{}\n",
                header("prepare", false),
                command("--prepare-shards")
            ),
        },
        Job {
            role: "shards",
            script: format!("{}{}\n", header("shards", true), command(&shard)),
        },
        Job {
            role: "finish",
            script: format!(
                "{}{}\n",
                header("finish", false),
                command(&format!("--after-shards {n}"))
            ),
        },
    ])
}

/// `wriggler status`: where each run of a pipeline and each of its parts stand.
pub(crate) fn status(lake_dir: &Path, load: &LoadArgs, registry: &Registry) -> Result<(), Failure> {
    let runs = load.load(registry)?;
    let lake = Lake::open_read_only(lake_dir)?;
    let ids = lake.run_ids()?;
    for run in &runs {
        println!("{}  {}", run.run_id, describe_run(&lake, &run.run_id)?);
        let mut parts: Vec<(RunPart, String)> = ids
            .iter()
            .filter_map(|id| {
                let (of, part) = RunPart::of_run_id(id);
                (of == run.run_id && !part.is_whole()).then(|| (part, id.clone()))
            })
            .collect();
        parts.sort_by_key(|(part, _)| match part {
            RunPart::Prepare => (0, 0, 0),
            RunPart::Shard { index, count } => (1, *count, *index),
            RunPart::Whole => (2, 0, 0),
        });
        for (part, id) in &parts {
            println!("  {:<14} {}", part.to_string(), describe_run(&lake, id)?);
        }
        for (count, missing) in missing_shards(&parts) {
            println!("  {missing} of {count} shards have not started");
        }
    }
    if let Some(jobs) = latest_submission(&lake, &runs) {
        println!("latest submission: {jobs}");
    }
    Ok(())
}

/// `complete on HOST`, `running (pid ... on HOST since ...)`, `killed: rerun it`, ...
fn describe_run(lake: &Lake, run_id: &str) -> anyhow::Result<String> {
    let Some(record) = lake.read_run_record(run_id)? else {
        return Ok("not run".into());
    };
    let host = record
        .attempts
        .last()
        .and_then(|a| a.host.as_deref())
        .map(|h| format!(" on {h}"))
        .unwrap_or_default();
    let attempts = record.attempts.len();
    Ok(match (record.status, lake.run_holder(run_id)?) {
        (_, Some(holder)) => format!("running ({holder})"),
        (RunStatus::Running, None) => format!(
            "killed during attempt {attempts}{host}: run the same command again to resume it"
        ),
        (status, None) => format!("{status}{host} (attempt {attempts})"),
    })
}

/// For each shard count seen, how many of its shards have no run yet.
fn missing_shards(parts: &[(RunPart, String)]) -> Vec<(u32, usize)> {
    let mut counts: Vec<u32> = parts
        .iter()
        .filter_map(|(p, _)| match p {
            RunPart::Shard { count, .. } => Some(*count),
            _ => None,
        })
        .collect();
    counts.dedup();
    counts
        .into_iter()
        .filter_map(|count| {
            let seen = parts
                .iter()
                .filter(|(p, _)| matches!(p, RunPart::Shard { count: c, .. } if *c == count))
                .count();
            (seen < count as usize).then_some((count, count as usize - seen))
        })
        .collect()
}

/// The job ids of the latest submission of any of `runs`, from its `submission.json`.
fn latest_submission(lake: &Lake, runs: &[ResolvedRun]) -> Option<String> {
    let dir = lake.root().join("submissions");
    let mut folders: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    folders.sort();
    folders.iter().rev().find_map(|folder| {
        let record: serde_json::Value =
            serde_json::from_slice(&std::fs::read(folder.join("submission.json")).ok()?).ok()?;
        let ids = record.get("runs")?.as_array()?;
        if !runs
            .iter()
            .any(|r| ids.iter().any(|id| id.as_str() == Some(&r.run_id)))
        {
            return None;
        }
        let jobs: Vec<String> = record
            .get("jobs")?
            .as_object()?
            .iter()
            .map(|(role, id)| format!("{role} job {}", id.as_str().unwrap_or("?")))
            .collect();
        Some(format!("{} ({})", jobs.join(", "), folder.display()))
    })
}

/// The shard of a job-array task, from Slurm's environment (`SLURM_ARRAY_TASK_ID` counted from
/// `SLURM_ARRAY_TASK_MIN`, of `SLURM_ARRAY_TASK_COUNT`); `None` outside an array.
pub(crate) fn slurm_array_shard() -> Result<Option<Shard>, String> {
    let Ok(id) = std::env::var("SLURM_ARRAY_TASK_ID") else {
        return Ok(None);
    };
    let number = |name: &str| -> Result<u32, String> {
        let value = std::env::var(name).map_err(|_| format!("{name} is not set"))?;
        value
            .trim()
            .parse()
            .map_err(|_| format!("{name}={value} is not a number"))
    };
    let id: u32 = id
        .trim()
        .parse()
        .map_err(|_| format!("SLURM_ARRAY_TASK_ID={id} is not a number"))?;
    let min = number("SLURM_ARRAY_TASK_MIN").unwrap_or(0);
    let count = number("SLURM_ARRAY_TASK_COUNT")?;
    let index = id
        .checked_sub(min)
        .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}"))?;
    Shard::parse(&format!("{index}/{count}"))
        .map(Some)
        .map_err(|e| format!("from Slurm's array variables: {e}"))
}

/// Why a lake at `path` may be invisible to other nodes: node-local temporary storage.
fn node_local(path: &Path) -> Option<String> {
    let mut local: Vec<PathBuf> = ["/tmp", "/var/tmp", "/dev/shm", "/run"]
        .iter()
        .map(PathBuf::from)
        .collect();
    if let Ok(tmp) = std::env::var("TMPDIR") {
        local.push(PathBuf::from(tmp));
    }
    local
        .iter()
        .find(|dir| path.starts_with(dir))
        .map(|dir| {
            format!(
                "the lake {} is under {}, which is usually local to each node: compute nodes other than this \
                 one may not see it (put the lake on a file system every node mounts)",
                path.display(),
                dir.display()
            )
        })
}

fn absolute(path: &Path) -> anyhow::Result<PathBuf> {
    Ok(std::path::absolute(path)?)
}

fn which(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|dir| dir.join(program))
            .find(|candidate| candidate.is_file())
    })
}

/// Runs `sbatch --parsable ...`: the job id, or why it failed.
fn run_sbatch(mut command: Command) -> Result<String, String> {
    let out = command.output().map_err(|e| e.to_string())?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(format!(
            "{}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    // `--parsable` prints `id` or `id;cluster`.
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(format!("sbatch printed no job id (`{}`)", stdout.trim()));
    }
    Ok(id)
}

/// Cancels the jobs submitted before one that failed; says what it did.
fn cancel(submitted: &[(&str, String)]) -> String {
    if submitted.is_empty() {
        return String::new();
    }
    let ids: Vec<&str> = submitted.iter().map(|(_, id)| id.as_str()).collect();
    match Command::new("scancel").args(&ids).status() {
        Ok(s) if s.success() => format!(
            "; cancelled the jobs submitted before it ({})",
            ids.join(", ")
        ),
        _ => format!(
            "; could not cancel the jobs submitted before it: scancel {}",
            ids.join(" ")
        ),
    }
}

/// `text` as one shell word.
fn quote(text: &str) -> String {
    if !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=+:,@%".contains(c))
    {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_with_shell_characters_are_quoted_once() {
        assert_eq!(quote("pipelines/a.yaml"), "pipelines/a.yaml");
        assert_eq!(
            quote("steps.x.config.cycles=1,2"),
            "steps.x.config.cycles=1,2"
        );
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }

    #[test]
    fn a_lake_under_tmp_is_flagged_as_node_local_and_a_home_folder_is_not() {
        assert!(node_local(Path::new("/tmp/lake")).is_some());
        assert!(node_local(Path::new("/dev/shm/x/lake")).is_some());
        if std::env::var("TMPDIR").is_err() {
            assert!(node_local(Path::new("/home/me/lake")).is_none());
        }
    }
}
