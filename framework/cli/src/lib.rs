//! The `wriggler` command line: run pipelines, list plugins, query the lake, and whatever commands the
//! linked plugin crates register ([`wriggler_plugin::Tool`]: benchmarks, the report).
//!
//! The front end names no plugin: the binary that links them (`plugins/all`) calls [`main`]. Arguments are
//! parsed by clap, errors are printed once with their context as `wriggler: ...`, and the exit code says
//! what kind of failure it was (2: invalid input, 1: a run failed, 130: interrupted).

mod cluster;

use anyhow::{Context, Result};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use wriggler_lake::query::{OutputFormat, format_frame, list_tables, sql};
use wriggler_lake::{Lake, RunPart};
use wriggler_pipeline::{LoadOptions, PipelineError, RunOptions, StepOutcome};
use wriggler_plugin::{Interrupt, Registry, Shard, Tool, ToolContext, ToolError};

#[derive(Parser)]
#[command(
    name = "wriggler",
    version,
    about = "Fine-tune swimming gaits of a simulated mosquito larva"
)]
struct Cli {
    /// The lake folder (created on first write).
    #[arg(long, global = true, default_value = "lake")]
    lake: PathBuf,
    #[command(subcommand)]
    command: Command,
}

/// The pipeline and how to expand it: what `run` and `check` share.
#[derive(clap::Args)]
struct LoadArgs {
    /// The pipeline file.
    pipeline: PathBuf,
    /// Override a value: `-s steps.sim.config.cycles=4`, `-s sim.cycles=1,2` (sweep), `range(1,4)`.
    #[arg(short = 's', long = "set", value_name = "PATH=VALUE")]
    set: Vec<String>,
    /// Run (or accept) every combination of the sweep.
    #[arg(short = 'm', long)]
    multirun: bool,
    /// The most runs a sweep may expand to.
    #[arg(long, value_name = "N", default_value_t = wriggler_pipeline::DEFAULT_MAX_RUNS)]
    max_runs: usize,
}

impl LoadArgs {
    /// The runs the pipeline expands to.
    fn load(
        &self,
        registry: &Registry,
    ) -> std::result::Result<Vec<wriggler_pipeline::ResolvedRun>, PipelineError> {
        wriggler_pipeline::load(
            &self.pipeline,
            registry,
            &LoadOptions {
                overrides: self.set.clone(),
                multirun: self.multirun,
                max_runs: Some(self.max_runs),
            },
        )
    }
}

/// What `run` takes besides the pipeline.
#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    load: LoadArgs,
    /// Recompute instead of reusing cached steps and rollouts.
    #[arg(long)]
    force: bool,
    /// Run only shard I of N (`--shard 0/4`): of a multirun's runs, or of the units (rollouts) of a single
    /// run's sharded step (dataset/cfd-sweep), as the run `<run>.shard-I-of-N`. Inside a Slurm job array
    /// the task's shard is the default.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Run only the steps before the sharded step, as the run `<run>.prepare`, so that the shards find them
    /// cached (`wriggler submit` runs this first).
    #[arg(long, conflicts_with = "shard")]
    prepare_shards: bool,
    /// Assemble the work of N shard runs: refuse to start unless all N are complete with this
    /// configuration (`wriggler submit` runs this last).
    #[arg(long, value_name = "N", conflicts_with_all = ["shard", "prepare_shards"])]
    after_shards: Option<u32>,
    /// Print no progress lines.
    #[arg(short, long)]
    quiet: bool,
    /// When the runs end (failed ones too), write a Rerun recording of their rollouts to FILE, as
    /// `wriggler view` does.
    #[arg(long, value_name = "FILE")]
    rerun: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline (one run, or one per sweep combination with --multirun).
    Run(RunArgs),
    /// Submit a pipeline to a Slurm cluster as a job array over its independent units (or runs), into one lake.
    Submit(cluster::SubmitArgs),
    /// Where each run of a pipeline stands, and each of its parts (preparation, shards) when it was split.
    Status {
        #[command(flatten)]
        load: LoadArgs,
    },
    /// Check a pipeline and print the runs it expands to, without running anything.
    Check {
        #[command(flatten)]
        load: LoadArgs,
    },
    /// List every registered plugin.
    Plugins {
        /// Machine-readable: kind, name, description, slots, config fields with types and defaults.
        #[arg(long)]
        json: bool,
    },
    /// Run polars SQL over the lake's tables (see `wriggler tables`).
    Query {
        /// The query, e.g. "SELECT run, status, displacement FROM rollouts".
        sql: String,
        /// Output format.
        #[arg(long, value_enum, default_value = "table")]
        format: Format,
    },
    /// List the lake's tables and ready-made views.
    Tables,
    /// Write a Rerun recording (.rrd) of rollouts: outlines, force arrows, trajectories, scalars, vorticity.
    View {
        /// Run ids (every rollout of the run, side by side), run patterns with `*`, or rollout ids.
        #[arg(required = true)]
        targets: Vec<String>,
        /// The .rrd to write (default: <lake>/views/<first target>.rrd).
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// Open the recording in the Rerun viewer (`rerun` on PATH, version 0.36.3).
        #[arg(long)]
        spawn: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Table,
    Csv,
    Json,
}

/// A failure with its exit code.
struct Failure {
    code: u8,
    error: anyhow::Error,
}

impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(error: E) -> Self {
        let error = error.into();
        let code = match error.downcast_ref::<PipelineError>() {
            Some(
                PipelineError::Invalid(_)
                | PipelineError::Read { .. }
                | PipelineError::Shards { .. },
            ) => 2,
            Some(err) if err.is_interrupted() => 130,
            _ => 1,
        };
        Self { code, error }
    }
}

/// The groups registered tools may join, with their help line.
const TOOL_GROUPS: &[(&str, &str)] = &[("bench", "Measure performance (no files are written)")];

/// The whole command line: the built-in commands and every linked [`Tool`].
fn command_line(tools: &[&'static Tool]) -> clap::Command {
    let mut root = Cli::command();
    for tool in tools.iter().filter(|t| t.group.is_none()) {
        root = root.subcommand((tool.command)());
    }
    let mut groups: Vec<&str> = tools.iter().filter_map(|t| t.group).collect();
    groups.dedup();
    for group in groups {
        let about = TOOL_GROUPS
            .iter()
            .find(|(name, _)| *name == group)
            .map_or("Commands of the linked plugins", |(_, about)| about);
        let mut sub = clap::Command::new(group)
            .about(about)
            .subcommand_required(true)
            .arg_required_else_help(true);
        for tool in tools.iter().filter(|t| t.group == Some(group)) {
            sub = sub.subcommand((tool.command)());
        }
        root = root.subcommand(sub);
    }
    root
}

/// Runs the command line of the process; the binary's `main` after it linked the plugin crates.
pub fn main() -> ExitCode {
    let tools = wriggler_plugin::tools();
    let matches = command_line(&tools).get_matches();
    let outcome = match registered_tool(&tools, &matches) {
        Some((tool, tool_matches)) => {
            let lake = matches
                .get_one::<PathBuf>("lake")
                .cloned()
                .unwrap_or_else(|| PathBuf::from("lake"));
            run_tool(tool, tool_matches, &lake)
        }
        None => Cli::from_arg_matches(&matches)
            .map_err(|e| -> Failure { e.exit() })
            .and_then(execute),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("wriggler: {}", describe(&failure.error));
            ExitCode::from(failure.code)
        }
    }
}

/// The tool the parsed command line names, with its own arguments.
fn registered_tool<'m>(
    tools: &[&'static Tool],
    matches: &'m clap::ArgMatches,
) -> Option<(&'static Tool, &'m clap::ArgMatches)> {
    let (name, sub) = matches.subcommand()?;
    if let Some(tool) = tools.iter().find(|t| t.group.is_none() && t.name() == name) {
        return Some((tool, sub));
    }
    let (tool_name, tool_matches) = sub.subcommand()?;
    tools
        .iter()
        .find(|t| t.group == Some(name) && t.name() == tool_name)
        .map(|tool| (*tool, tool_matches))
}

fn run_tool(
    tool: &Tool,
    matches: &clap::ArgMatches,
    lake: &std::path::Path,
) -> std::result::Result<(), Failure> {
    (tool.run)(matches, ToolContext { lake }).map_err(|e| Failure {
        code: if matches!(e, ToolError::Invalid(_)) {
            2
        } else {
            1
        },
        error: e.into(),
    })
}

/// The error and its causes, each cause left out where the text so far already quotes it (the project's
/// errors end with their source's message, so the chain alone would print it twice).
fn describe(error: &anyhow::Error) -> String {
    let mut text = error.to_string();
    for cause in error.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

/// `wriggler view`: every target's rollouts into one .rrd; unknown targets are reported and skipped.
fn view(
    lake_root: &std::path::Path,
    targets: &[String],
    out: Option<PathBuf>,
    spawn: bool,
) -> std::result::Result<(), Failure> {
    let lake = Lake::open_read_only(lake_root)?;
    let mut sources = Vec::new();
    let mut unknown = Vec::new();
    for target in targets {
        match wriggler_view::select(&lake, target) {
            Ok(found) => {
                for source in found {
                    if !sources.contains(&source) {
                        sources.push(source);
                    }
                }
            }
            Err(e @ wriggler_view::ViewError::UnknownTarget { .. }) => {
                eprintln!("wriggler: {e}");
                unknown.push(target.clone());
            }
            Err(e) => return Err(e.into()),
        }
    }
    if sources.is_empty() {
        return Err(Failure {
            code: 2,
            error: anyhow::anyhow!("nothing to record: {} not found", unknown.join(", ")),
        });
    }
    let first = targets
        .iter()
        .find(|t| !unknown.contains(t))
        .unwrap_or(&targets[0]);
    let path = out.unwrap_or_else(|| {
        Lake::output_path(lake_root, "views", first).with_added_extension("rrd")
    });
    let views = wriggler_view::write_recording(&sources, &path, first)?;
    for v in &views {
        let scale = v.force_scale.map_or(String::new(), |s| {
            format!(", arrows 1 mm = {:.3e} N/m", 1e-3 / s)
        });
        println!(
            "{}: {} frames, {} field snapshots{scale}",
            v.rollout_id, v.frames, v.field_snapshots
        );
        for note in &v.notes {
            println!("  note: {note}");
        }
    }
    println!(
        "{} ({} rollouts; open with Rerun {})",
        path.display(),
        views.len(),
        wriggler_view::RERUN_SDK_VERSION
    );
    if spawn {
        match std::process::Command::new("rerun").arg(&path).spawn() {
            Ok(_) => println!("opened in the Rerun viewer"),
            Err(e) => eprintln!(
                "wriggler: cannot start the Rerun viewer `rerun` ({e}); install it with \
                 `pip install rerun-sdk=={}` and open {}",
                wriggler_view::RERUN_SDK_VERSION,
                path.display()
            ),
        }
    }
    if unknown.is_empty() {
        Ok(())
    } else {
        Err(Failure {
            code: 2,
            error: anyhow::anyhow!(
                "recorded the rest, but {} not found in the lake",
                unknown.join(", ")
            ),
        })
    }
}

fn registry() -> Result<&'static Registry> {
    Ok(Registry::global()?)
}

fn execute(cli: Cli) -> std::result::Result<(), Failure> {
    match cli.command {
        Command::Run(args) => run_pipeline(&cli.lake, args),
        Command::Submit(args) => cluster::submit(&cli.lake, args, registry()?),
        Command::Status { load } => cluster::status(&cli.lake, &load, registry()?),
        Command::Check { load } => check_pipeline(&load),
        Command::Plugins { json } => list_plugins(json),
        Command::Query { sql, format } => query_lake(&cli.lake, &sql, format),
        Command::View {
            targets,
            out,
            spawn,
        } => view(&cli.lake, &targets, out, spawn),
        Command::Tables => list_lake_tables(&cli.lake),
    }
}

/// `wriggler run`: the runs of a pipeline this shard owns, one after the other.
fn run_pipeline(lake_dir: &std::path::Path, args: RunArgs) -> std::result::Result<(), Failure> {
    let RunArgs {
        load,
        force,
        shard,
        prepare_shards,
        after_shards,
        quiet,
        rerun,
    } = args;
    let registry = registry()?;
    let invalid = |message: String| Failure {
        code: 2,
        error: anyhow::anyhow!(message),
    };
    let shard = match &shard {
        Some(text) => Shard::parse(text).map_err(invalid)?,
        None if !prepare_shards && after_shards.is_none() => cluster::slurm_array_shard()
            .map_err(invalid)?
            .unwrap_or_default(),
        None => Shard::default(),
    };
    let runs = load.load(registry)?;
    let pipeline = load.pipeline;
    if runs.len() > 1 && (prepare_shards || after_shards.is_some()) {
        return Err(invalid(format!(
            "{} expands to {} runs: a multirun's shards are its runs (`--shard I/N` alone); --prepare-shards \
             and --after-shards split the units of a single run",
            pipeline.display(),
            runs.len()
        )));
    }
    // One run split by its units, or a multirun dealt by runs.
    let part = if prepare_shards {
        RunPart::Prepare
    } else if runs.len() == 1 && shard.count > 1 {
        RunPart::Shard {
            index: shard.index,
            count: shard.count,
        }
    } else {
        RunPart::Whole
    };
    for run in &runs {
        wriggler_pipeline::check_part(run, registry, part)?;
    }
    let lake = Lake::open(lake_dir)?;
    let interrupt = Interrupt::new();
    let handler = interrupt.clone();
    ctrlc::set_handler(move || {
        if handler.is_raised() {
            std::process::exit(130);
        }
        eprintln!(
            "wriggler: interrupting; partial results are kept (Ctrl-C again to quit at once)"
        );
        handler.raise();
    })
    .context("cannot install the Ctrl-C handler")?;
    let options = RunOptions {
        force,
        shard,
        part,
        after_shards,
        interrupt,
        quiet,
        ..RunOptions::default()
    };
    let deals_runs = part.is_whole();
    if deals_runs && !(0..runs.len()).any(|unit| shard.owns(unit)) {
        // Not an error: a job array may have more tasks than a sweep has runs.
        eprintln!(
            "wriggler: shard {}/{} owns none of the {} run(s) of {}; only shards 0 to {} have work",
            shard.index,
            shard.count,
            runs.len(),
            pipeline.display(),
            (shard.count as usize).min(runs.len()).saturating_sub(1)
        );
        return Ok(());
    }
    let mut failures = Vec::new();
    let mut failure = None;
    let mut ran = Vec::new();
    for (unit, run) in runs.iter().enumerate() {
        if deals_runs && !shard.owns(unit) {
            continue;
        }
        ran.push(part.run_id(&run.run_id));
        match wriggler_pipeline::run(run, &lake, registry, &options) {
            Ok(outcome) => {
                let cached = outcome
                    .steps
                    .iter()
                    .filter(|(_, o)| matches!(o, StepOutcome::Cached { .. }))
                    .count();
                if outcome.served_from_cache {
                    println!(
                        "{}: complete (served from cache; --force to recompute)",
                        outcome.run_id
                    );
                } else {
                    println!(
                        "{}: complete ({} steps, {cached} from cache)",
                        outcome.run_id,
                        outcome.steps.len()
                    );
                }
            }
            Err(err) if err.is_interrupted() => return Err(err.into()),
            Err(err) if runs.len() > 1 => {
                eprintln!("wriggler: {err:#}");
                failures.push(run.run_id.clone());
            }
            Err(err) => failure = Some(err),
        }
    }
    if let Some(path) = rerun
        && let Err(e) = view(lake_dir, &ran, Some(path), false)
    {
        eprintln!("wriggler: no complete Rerun recording: {:#}", e.error);
    }
    if let Some(err) = failure {
        return Err(err.into());
    }
    if !failures.is_empty() {
        return Err(anyhow::anyhow!(
            "{} of {} runs failed: {}",
            failures.len(),
            runs.len(),
            failures.join(", ")
        )
        .into());
    }
    Ok(())
}

/// `wriggler check`: the runs a pipeline expands to and their steps, without running anything.
fn check_pipeline(load: &LoadArgs) -> std::result::Result<(), Failure> {
    let runs = load.load(registry()?)?;
    println!("{}: {} run(s)", load.pipeline.display(), runs.len());
    for run in &runs {
        let sweep: Vec<String> = run
            .assignments
            .iter()
            .map(|(p, v)| format!("{p}={v}"))
            .collect();
        println!(
            "{} [{}/{}] {}",
            run.run_id,
            run.index + 1,
            run.total,
            sweep.join(" ")
        );
        for step in &run.steps {
            let inputs: Vec<String> = step
                .inputs
                .iter()
                .map(|(s, (t, o))| format!("{s}<-{t}.{o}"))
                .collect();
            println!("  {:<12} {:<24} {}", step.id, step.plugin, inputs.join(" "));
        }
    }
    Ok(())
}

/// `wriggler plugins`: every registered plugin, as a table or as JSON.
fn list_plugins(json: bool) -> std::result::Result<(), Failure> {
    let registry = registry()?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&registry.describe()).context("serialising plugins")?
        );
    } else {
        println!("{:<22} {:<26} DESCRIPTION", "PLUGIN", "CRATE");
        for p in registry.plugins() {
            let id = p.id();
            println!(
                "{:<22} {:<26} {}",
                id,
                registry.crate_of(&id).unwrap_or("?"),
                p.description()
            );
        }
    }
    Ok(())
}

/// `wriggler query`: polars SQL over the lake's tables.
fn query_lake(
    lake_dir: &std::path::Path,
    query: &str,
    format: Format,
) -> std::result::Result<(), Failure> {
    let lake = Lake::open_read_only(lake_dir)?;
    let frame = sql(&lake, query)?;
    let format = match format {
        Format::Table => OutputFormat::Table,
        Format::Csv => OutputFormat::Csv,
        Format::Json => OutputFormat::Json,
    };
    print!("{}", format_frame(&frame, format)?);
    Ok(())
}

/// `wriggler tables`: the lake's tables and the registered views.
fn list_lake_tables(lake_dir: &std::path::Path) -> std::result::Result<(), Failure> {
    let lake = Lake::open_read_only(lake_dir)?;
    for table in list_tables(&lake)? {
        println!(
            "{:<10} {:>5} files  {}",
            table.name, table.files, table.description
        );
    }
    for view in wriggler_lake::views() {
        println!(
            "{:<18} view over {}: {}",
            view.name,
            view.tables.join(", "),
            view.description
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_the_message_quotes_is_printed_once_and_a_context_gets_its_cause() {
        #[derive(Debug)]
        struct Quoting {
            source: std::io::Error,
        }
        impl std::fmt::Display for Quoting {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "step failed: {}", self.source)
            }
        }
        impl std::error::Error for Quoting {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.source)
            }
        }
        let quoted = anyhow::Error::new(Quoting {
            source: std::io::Error::other("disk full"),
        });
        assert_eq!(describe(&quoted), "step failed: disk full");
        let context = anyhow::Error::new(std::io::Error::other("disk full")).context("serialising");
        assert_eq!(describe(&context), "serialising: disk full");
    }
}
