//! The paper's figures and a Markdown report, regenerated from the lake (`wriggler report`, `analysis/report`).
//!
//! - [`sources`]: which runs a report covers and where their steps' rows are (following the step cache).
//! - [`plot`]: charts and outline strips with plotters, each written as PNG and SVG.
//! - [`sections`]: one function per section of the report (clone losses, depth study, surrogate accuracy,
//!   BGPS episodes, optimiser progress, trajectories, outline snapshots, validation), each reading its
//!   table(s) and returning Markdown, figures and notes.
//! - `analysis/report`: the pipeline step (the plugin in this crate).
//!
//! A section without data says so in the report's notes; an unknown run id, a failed rollout or a rollout
//! without forces is noted and the rest of the report is still produced.

pub mod plot;
pub mod sections;
pub mod sources;

mod command;
mod plugin;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use wriggler_lake::{Lake, RunStatus};

pub use plot::Figure;
pub use plugin::{ReportConfig, ReportPlugin};
pub use sources::{RunInfo, StepRef};

/// What can stop a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The lake could not be read.
    #[error(transparent)]
    Lake(#[from] wriggler_lake::LakeError),
    /// No run matched.
    #[error("no run matches {asked} in the lake {lake}; its runs: {available}")]
    NoRuns {
        /// The lake root.
        lake: PathBuf,
        /// The ids and patterns asked for.
        asked: String,
        /// The runs the lake has.
        available: String,
    },
    /// A table had an unexpected shape.
    #[error("table {table}: {message}")]
    Table {
        /// Which table or column.
        table: String,
        /// What was wrong.
        message: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("cannot draw the figure {path}: {message}")]
    Figure {
        /// The figure file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// What one section contributes.
#[derive(Debug, Default)]
pub struct Section {
    /// Markdown (with its heading), empty when the section has no data.
    pub markdown: String,
    /// Figures written.
    pub figures: Vec<Figure>,
    /// What was missing or wrong.
    pub notes: Vec<String>,
}

/// A written report.
#[derive(Debug)]
pub struct Report {
    /// The Markdown file.
    pub markdown: PathBuf,
    /// Every figure written, in report order.
    pub figures: Vec<Figure>,
    /// What was missing or wrong (also in the report).
    pub notes: Vec<String>,
    /// The runs covered.
    pub runs: Vec<String>,
}

/// Writes `report.md` and its figures into `out_dir` for the runs `patterns` name (ids, or patterns with `*`).
pub fn build_report(
    lake: &Lake,
    patterns: &[String],
    out_dir: &Path,
) -> Result<Report, ReportError> {
    let (runs, mut notes) = sources::resolve_runs(lake, patterns)?;
    std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Write {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut md = String::new();
    let _ = writeln!(md, "# wriggler report\n");
    let _ = writeln!(
        md,
        "| run | pipeline | status | steps |\n| --- | --- | --- | --- |"
    );
    for run in &runs {
        let steps: Vec<String> = run
            .steps
            .iter()
            .map(|s| {
                if s.data_run == s.run {
                    format!("{} ({})", s.step, s.plugin)
                } else {
                    format!("{} ({}, from {})", s.step, s.plugin, s.data_run)
                }
            })
            .collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            run.run,
            run.pipeline,
            run.status.map_or("no record", RunStatus::as_str),
            steps.join(", ")
        );
    }
    md.push('\n');
    let steps: Vec<&StepRef> = runs.iter().flat_map(|r| r.steps.iter()).collect();
    let mut figures = Vec::new();
    for (name, section) in sections::all(lake, &steps, out_dir) {
        match section {
            Ok(section) => {
                md.push_str(&section.markdown);
                figures.extend(section.figures);
                notes.extend(section.notes);
            }
            // One broken section (an unreadable table, a figure that cannot be drawn) leaves the others.
            Err(e) => notes.push(format!("section {name} not produced: {e}")),
        }
    }
    if !notes.is_empty() {
        let _ = writeln!(md, "## Notes\n");
        for note in &notes {
            let _ = writeln!(md, "- {note}");
        }
    }
    let markdown = out_dir.join("report.md");
    std::fs::write(&markdown, md).map_err(|source| ReportError::Write {
        path: markdown.clone(),
        source,
    })?;
    Ok(Report {
        markdown,
        figures,
        notes,
        runs: runs.into_iter().map(|r| r.run).collect(),
    })
}

/// Markdown embedding a figure (PNG inline, SVG linked), paths relative to the report.
pub fn embed(figure: &Figure) -> String {
    let file = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    format!(
        "![{}]({})\n\n*{}* ([SVG]({}))\n\n",
        figure.title,
        file(&figure.png),
        figure.title,
        file(&figure.svg)
    )
}
