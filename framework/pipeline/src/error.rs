//! Pipeline errors: diagnostics that point at a file, line and column (or the command-line override that
//! introduced the value), and failures while running.

use std::fmt;
use std::path::PathBuf;
use wriggler_lake::LakeError;
use wriggler_plugin::StepError;

/// Where a value came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Origin {
    /// A place in a pipeline file (1-based line and column).
    File {
        /// The file.
        path: PathBuf,
        /// Line, from 1.
        line: usize,
        /// Column, from 1.
        column: usize,
    },
    /// A command-line override.
    Override(String),
    /// The file as a whole (the value is missing from it).
    Whole(PathBuf),
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File { path, line, column } => write!(f, "{}:{line}:{column}", path.display()),
            Origin::Override(text) => write!(f, "override `-s {text}`"),
            Origin::Whole(path) => write!(f, "{}", path.display()),
        }
    }
}

/// One problem found while checking a pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnostic {
    /// Where.
    pub origin: Origin,
    /// The path of the offending value (`steps.sim.config.cycles`), empty for the document.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}: {}", self.origin, self.message)
        } else {
            write!(f, "{}: {}: {}", self.origin, self.path, self.message)
        }
    }
}

/// What can go wrong with a pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The pipeline file cannot be read.
    #[error("cannot read pipeline {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pipeline (with its overrides) is invalid; nothing ran.
    #[error("{}", render(.0))]
    Invalid(Vec<Diagnostic>),
    /// A step failed while running; the run is recorded as failed (or interrupted) in the lake.
    #[error("run {run_id}: step `{step}` failed: {source}")]
    StepFailed {
        /// The run.
        run_id: String,
        /// The step.
        step: String,
        /// Why.
        source: Box<StepError>,
    },
    /// A part of the run (`--prepare-shards`, `--shard` of a single run) or the assembly of shards
    /// (`--after-shards`) cannot be done as asked; nothing ran.
    #[error("run {run_id}: {message}")]
    Shards {
        /// The run.
        run_id: String,
        /// Why.
        message: String,
    },
    /// The plugin registry is broken (a plugin registered twice).
    #[error(transparent)]
    Registry(#[from] wriggler_plugin::RegistryError),
    /// Reading or writing the lake failed.
    #[error(transparent)]
    Lake(Box<LakeError>),
}

impl From<LakeError> for PipelineError {
    fn from(err: LakeError) -> Self {
        Self::Lake(Box::new(err))
    }
}

impl PipelineError {
    /// Whether the run stopped because the user interrupted it.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, PipelineError::StepFailed { source, .. } if matches!(**source, StepError::Interrupted))
    }
}

fn render(diagnostics: &[Diagnostic]) -> String {
    let mut out = format!(
        "pipeline is invalid ({} problem{}; nothing was run):",
        diagnostics.len(),
        if diagnostics.len() == 1 { "" } else { "s" }
    );
    for d in diagnostics {
        out.push_str("\n  ");
        out.push_str(&d.to_string());
    }
    out
}
