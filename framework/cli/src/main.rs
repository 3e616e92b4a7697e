//! `wriggler`: run pipelines, list plugins, query the lake.
//!
//! A thin binary over the library crates: arguments are parsed by clap, errors are printed once with their
//! context as `wriggler: ...`, and the exit code says what kind of failure it was (2: invalid input, 1: a
//! run failed, 130: interrupted).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use wriggler_lake::Lake;
use wriggler_lake::query::{OutputFormat, format_frame, list_tables, sql};
use wriggler_pipeline::{LoadOptions, PipelineError, RunOptions, StepOutcome};
use wriggler_plugin::{Interrupt, Registry, Shard};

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

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline (one run, or one per sweep combination with --multirun).
    Run {
        /// The pipeline file.
        pipeline: PathBuf,
        /// Override a value: `-s steps.sim.config.cycles=4`, `-s sim.cycles=1,2` (sweep), `range(1,4)`.
        #[arg(short = 's', long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Run every combination of the sweep.
        #[arg(short = 'm', long)]
        multirun: bool,
        /// Recompute instead of reusing cached steps and rollouts.
        #[arg(long)]
        force: bool,
        /// Run only shard I of N of the independent runs (`--shard 0/4`).
        #[arg(long, value_name = "I/N", default_value = "0/1")]
        shard: String,
        /// Print no progress lines.
        #[arg(short, long)]
        quiet: bool,
        /// When the runs end (failed ones too), write a Rerun recording of their rollouts to FILE, as
        /// `wriggler view` does.
        #[arg(long, value_name = "FILE")]
        rerun: Option<PathBuf>,
    },
    /// Check a pipeline and print the runs it expands to, without running anything.
    Check {
        /// The pipeline file.
        pipeline: PathBuf,
        /// Overrides, as for `run`.
        #[arg(short = 's', long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Accept sweeps.
        #[arg(short = 'm', long)]
        multirun: bool,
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
    /// Write the paper's figures (PNG + SVG) and a Markdown report for runs of the lake.
    Report {
        /// Run ids, or patterns with `*` (e.g. `clone-depth-*`).
        #[arg(required = true)]
        runs: Vec<String>,
        /// The folder to write into (default: <lake>/reports/<first run>).
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Report the linked libtorch and whether CUDA is usable.
    Doctor,
    /// Measure performance (no files are written).
    Bench {
        /// What to measure.
        #[command(subcommand)]
        target: BenchTarget,
    },
}

#[derive(Subcommand)]
enum BenchTarget {
    /// Lattice MLUPS against the measured memory bandwidth, and the swimmer rollout throughput.
    Lbm {
        /// Nodes along x of the periodic benchmark domain.
        #[arg(long, default_value_t = 1024)]
        nx: usize,
        /// Nodes along y.
        #[arg(long, default_value_t = 1024)]
        ny: usize,
        /// Time steps per repetition.
        #[arg(long, default_value_t = 40)]
        steps: usize,
        /// Repetitions; the best counts.
        #[arg(long, default_value_t = 8)]
        repeats: usize,
        /// Thread counts to measure, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Cells per body length of the swimmer measurement (0 skips it).
        #[arg(long, default_value_t = 64)]
        swimmer_cells: u32,
        /// Gait cycles the swimmer measurement runs.
        #[arg(long, default_value_t = 0.25)]
        swimmer_cycles: f64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Bare rollouts of a trained clone as `solver/surrogate` (frames dropped): time per rollout and per
    /// frame, and against the CFD that made its dataset, on the dataset's first test gait.
    Surrogate {
        /// The checkpoint folder or its checkpoint.json; repeated, an ensemble of the models (their forces
        /// averaged each frame).
        #[arg(long, required = true)]
        model: Vec<PathBuf>,
        /// Rollout length, gait cycles from rest.
        #[arg(long, default_value_t = 3.0)]
        cycles: f64,
        /// Surrogate rollouts; the median counts.
        #[arg(long, default_value_t = 20)]
        repeats: usize,
        /// CFD rollouts of the same gait (0 skips the CFD); the median counts.
        #[arg(long, default_value_t = 1)]
        cfd_repeats: usize,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// PPO parity on Pendulum-v1 with the rl-baselines3-zoo hyperparameters (without gSDE): mean return per
    /// seed against the published stable-baselines3 result, and environment steps per second.
    Ppo {
        /// Seeds to train, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        seeds: Vec<u64>,
        /// Environment steps per seed.
        #[arg(long, default_value_t = 100_000)]
        steps: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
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
            Some(PipelineError::Invalid(_) | PipelineError::Read { .. }) => 2,
            Some(err) if err.is_interrupted() => 130,
            _ => 1,
        };
        Self { code, error }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match execute(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("wriggler: {}", describe(&failure.error));
            ExitCode::from(failure.code)
        }
    }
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

/// A run id or pattern as a file name: `*` and `/` become `_`.
fn file_stem(target: &str) -> String {
    target.replace(['*', '/'], "_")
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
        lake_root
            .join("views")
            .join(format!("{}.rrd", file_stem(first)))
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
    wriggler_plugins::link_all();
    Ok(Registry::global()?)
}

fn execute(cli: Cli) -> std::result::Result<(), Failure> {
    match cli.command {
        Command::Run {
            pipeline,
            set,
            multirun,
            force,
            shard,
            quiet,
            rerun,
        } => {
            let registry = registry()?;
            let shard = Shard::parse(&shard).map_err(|m| Failure {
                code: 2,
                error: anyhow::anyhow!(m),
            })?;
            let runs = wriggler_pipeline::load(
                &pipeline,
                registry,
                &LoadOptions {
                    overrides: set,
                    multirun,
                },
            )?;
            let lake = Lake::open(&cli.lake)?;
            let interrupt = Interrupt::new();
            let handler = interrupt.clone();
            ctrlc::set_handler(move || {
                if handler.is_raised() {
                    std::process::exit(130);
                }
                eprintln!("wriggler: interrupting; partial results are kept (Ctrl-C again to quit at once)");
                handler.raise();
            })
            .context("cannot install the Ctrl-C handler")?;
            let options = RunOptions {
                force,
                shard,
                interrupt,
                quiet,
                ..RunOptions::default()
            };
            let mut failures = Vec::new();
            let mut failure = None;
            let mut ran = Vec::new();
            for (unit, run) in runs.iter().enumerate() {
                if !shard.owns(unit) {
                    continue;
                }
                ran.push(run.run_id.clone());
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
                && let Err(e) = view(&cli.lake, &ran, Some(path), false)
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
        Command::Check {
            pipeline,
            set,
            multirun,
        } => {
            let runs = wriggler_pipeline::load(
                &pipeline,
                registry()?,
                &LoadOptions {
                    overrides: set,
                    multirun,
                },
            )?;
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
        Command::Plugins { json } => {
            let registry = registry()?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&registry.describe())
                        .context("serialising plugins")?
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
        Command::Query { sql: query, format } => {
            let lake = Lake::open_read_only(&cli.lake)?;
            let frame = sql(&lake, &query)?;
            let format = match format {
                Format::Table => OutputFormat::Table,
                Format::Csv => OutputFormat::Csv,
                Format::Json => OutputFormat::Json,
            };
            print!("{}", format_frame(&frame, format)?);
            Ok(())
        }
        Command::View {
            targets,
            out,
            spawn,
        } => view(&cli.lake, &targets, out, spawn),
        Command::Report { runs, out } => {
            let lake = Lake::open_read_only(&cli.lake)?;
            let out = out.unwrap_or_else(|| cli.lake.join("reports").join(file_stem(&runs[0])));
            let report =
                wriggler_report::build_report(&lake, &runs, &out).map_err(|e| Failure {
                    code: if matches!(e, wriggler_report::ReportError::NoRuns { .. }) {
                        2
                    } else {
                        1
                    },
                    error: e.into(),
                })?;
            for note in &report.notes {
                eprintln!("wriggler: note: {note}");
            }
            for figure in &report.figures {
                println!("{}", figure.png.display());
            }
            println!(
                "{} ({} runs, {} figures as PNG + SVG)",
                report.markdown.display(),
                report.runs.len(),
                report.figures.len()
            );
            Ok(())
        }
        Command::Tables => {
            let lake = Lake::open_read_only(&cli.lake)?;
            for table in list_tables(&lake)? {
                println!(
                    "{:<10} {:>5} files  {}",
                    table.name, table.files, table.description
                );
            }
            for view in wriggler_lake::VIEWS {
                println!(
                    "{:<18} view over {}: {}",
                    view.name,
                    view.tables.join(", "),
                    view.description
                );
            }
            Ok(())
        }
        Command::Doctor => {
            let probe = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]).sum(tch::Kind::Float);
            println!("libtorch:     {}", env!("WRIGGLER_LIBTORCH_LIB"));
            println!("tensor check: sum(1, 2, 3) = {}", probe.double_value(&[]));
            println!(
                "cuda:         {} (devices: {})",
                tch::Cuda::is_available(),
                tch::Cuda::device_count()
            );
            println!("device:       {:?}", tch::Device::cuda_if_available());
            Ok(())
        }
        Command::Bench {
            target:
                BenchTarget::Lbm {
                    nx,
                    ny,
                    steps,
                    repeats,
                    threads,
                    swimmer_cells,
                    swimmer_cycles,
                    json,
                },
        } => {
            use wriggler_plugins::ib_lbm::bench;
            if nx < 3 || ny < 3 || steps == 0 || threads.contains(&0) {
                return Err(Failure {
                    code: 2,
                    error: anyhow::anyhow!(
                        "--nx and --ny must be at least 3, --steps and every --threads value at least 1"
                    ),
                });
            }
            let lattice = bench::run(nx, ny, steps, repeats, &threads);
            let swimmer = (swimmer_cells > 0)
                .then(|| bench::swimmer_throughput(swimmer_cells, swimmer_cycles))
                .transpose()
                .map_err(|e| anyhow::anyhow!("swimmer benchmark: {e}"))?;
            let value = serde_json::json!({ "lattice": lattice, "swimmer": swimmer });
            print_report(json, &value, || {
                bench::format_report(&lattice, swimmer.as_ref())
            })
        }
        Command::Bench {
            target:
                BenchTarget::Surrogate {
                    model,
                    cycles,
                    repeats,
                    cfd_repeats,
                    json,
                },
        } => {
            use wriggler_plugins::surrogate::speed;
            if repeats == 0 || !(cycles.is_finite() && cycles > 0.0) {
                return Err(Failure {
                    code: 2,
                    error: anyhow::anyhow!("--repeats must be at least 1 and --cycles positive"),
                });
            }
            let files: Vec<PathBuf> = model
                .iter()
                .map(|m| wriggler_plugins::clone::checkpoint::checkpoint_file(m))
                .collect();
            let measured = speed::measure(&files, cycles, repeats, cfd_repeats)
                .map_err(|e| anyhow::anyhow!("{}: {e}", files[0].display()))?;
            print_report(json, &measured, || speed::format_report(&measured))
        }
        Command::Bench {
            target: BenchTarget::Ppo { seeds, steps, json },
        } => {
            use wriggler_plugins::optimise::ppo::pendulum;
            let rows = pendulum::parity(&seeds, steps).map_err(|e| anyhow::anyhow!(e))?;
            print_report(json, &rows, || pendulum::format_parity(&rows))
        }
    }
}

/// Prints a measurement: `value` as pretty JSON when `json`, else the text `report` gives.
fn print_report<T: serde::Serialize>(
    json: bool,
    value: &T,
    report: impl FnOnce() -> String,
) -> Result<(), Failure> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(value).context("serialising")?
        );
    } else {
        print!("{}", report());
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
