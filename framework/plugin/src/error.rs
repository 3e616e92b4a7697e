//! Errors of plugins, solvers and steps.

use crate::ConfigPath;
use std::fmt;
use wriggler_lake::LakeError;
use wriggler_swimmer::SwimmerError;

/// A problem with one value of a plugin's configuration, found before anything runs.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigIssue {
    /// Where in the plugin's config (relative to its `config:` block).
    pub path: ConfigPath,
    /// What is wrong, in words.
    pub message: String,
}

impl ConfigIssue {
    /// An issue at `path` (dotted, as in [`ConfigPath::parse`]).
    pub fn at(path: &str, message: impl Into<String>) -> Self {
        Self {
            path: ConfigPath::parse(path),
            message: message.into(),
        }
    }

    /// This issue of a nested block, moved to its place under `key` in the enclosing config.
    pub fn under(self, key: &str) -> Self {
        Self {
            path: ConfigPath::root().key(key).join(&self.path),
            message: self.message,
        }
    }
}

impl fmt::Display for ConfigIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.path, self.message)
        }
    }
}

impl std::error::Error for ConfigIssue {}

/// A rejected value is reported at its field (`omega`, `amplitude[2]`, `width.knots[3]`); other rejections
/// at the config's root.
impl From<SwimmerError> for ConfigIssue {
    fn from(err: SwimmerError) -> Self {
        match err {
            SwimmerError::Invalid {
                field,
                value,
                reason,
            } => Self {
                path: ConfigPath::parse(&field),
                message: format!("{reason}, got {value}"),
            },
            other => Self {
                path: ConfigPath::root(),
                message: other.to_string(),
            },
        }
    }
}

/// Why a solver stopped.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// A value became NaN or infinite: the rollout is recorded as failed.
    #[error("non-finite {what} at t = {time:.6} s")]
    NonFinite {
        /// Simulated time (s).
        time: f64,
        /// Which quantity.
        what: String,
    },
    /// The gait or body is unusable (self-intersecting outline, bad parameters).
    #[error(transparent)]
    Swimmer(#[from] SwimmerError),
    /// The solver's parameters leave its valid range.
    #[error("{0}")]
    Invalid(String),
    /// Writing the rollout failed.
    #[error(transparent)]
    Lake(#[from] LakeError),
}

/// Why a pipeline step failed.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The step's configuration is unusable.
    #[error("invalid config: {0}")]
    Config(ConfigIssue),
    /// A required input was not connected or had the wrong type.
    #[error("input `{slot}`: {message}")]
    Input {
        /// The input slot.
        slot: String,
        /// What is wrong.
        message: String,
    },
    /// A solver stopped; its rollout is recorded in the lake with status `failed`.
    #[error("rollout {rollout_id} failed: {source}")]
    RolloutFailed {
        /// The failed rollout.
        rollout_id: String,
        /// Why.
        source: SolverError,
    },
    /// Solver set-up failed before any rollout started.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The user interrupted the run; partial data is recorded as `interrupted`.
    #[error("interrupted")]
    Interrupted,
    /// Reading or writing the lake failed.
    #[error(transparent)]
    Lake(#[from] LakeError),
    /// Anything else, in words.
    #[error("{0}")]
    Other(String),
}
