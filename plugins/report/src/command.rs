//! `wriggler report RUN...`: the report of runs of the lake, written where the user asks.

use std::path::PathBuf;
use wriggler_lake::Lake;
use wriggler_plugin::{ToolContext, ToolError, parse_args};

use crate::{ReportError, build_report};

/// The arguments of `wriggler report`.
#[derive(clap::Args)]
struct ReportArgs {
    /// Run ids, or patterns with `*` (e.g. `clone-depth-*`).
    #[arg(required = true)]
    runs: Vec<String>,
    /// The folder to write into (default: <lake>/reports/<first run>).
    #[arg(short, long)]
    out: Option<PathBuf>,
}

fn report_command() -> clap::Command {
    use clap::Args;
    ReportArgs::augment_args(clap::Command::new("report"))
        .about("Write the paper's figures (PNG + SVG) and a Markdown report for runs of the lake")
}

fn run_report(matches: &clap::ArgMatches, context: ToolContext<'_>) -> Result<(), ToolError> {
    let args: ReportArgs = parse_args(matches)?;
    let lake = Lake::open_read_only(context.lake).map_err(|e| ToolError::Failed(e.to_string()))?;
    let out = args
        .out
        .unwrap_or_else(|| Lake::output_path(context.lake, "reports", &args.runs[0]));
    let report = build_report(&lake, &args.runs, &out).map_err(|e| match e {
        ReportError::NoRuns { .. } => ToolError::Invalid(e.to_string()),
        e => ToolError::Failed(e.to_string()),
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

wriggler_plugin::register_tool!(None, report_command, run_report);
