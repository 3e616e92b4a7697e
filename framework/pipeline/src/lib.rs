//! Declarative YAML pipelines.
//!
//! A pipeline file names steps; each step uses one registered plugin (`kind/name`) with its config and may
//! consume the outputs of earlier steps by reference (`inputs: {gait: baseline.gait}`). Loading goes through
//! fixed stages, each in its own module:
//!
//! 1. [`source`]: read the file, parse YAML, index every value's line and column.
//! 2. [`overrides`]: apply Hydra-style `-s path=value` overrides; comma lists, `range(..)` and the file's
//!    `sweep:` block become sweep axes.
//! 3. [`resolve`]: expand the sweep into runs and check each completely (plugins, typed configs, references,
//!    cycles) before anything runs, reporting every problem with file, line and column.
//! 4. [`runner`]: run a resolved pipeline against the lake, reusing cached steps and resuming killed runs.

mod error;
pub mod overrides;
pub mod resolve;
pub mod runner;
pub mod source;
pub mod spec;

pub use error::{Diagnostic, Origin, PipelineError};
pub use resolve::{DEFAULT_MAX_RUNS, LoadOptions, ResolvedRun, ResolvedStep, load};
pub use runner::{
    RunOptions, RunOutcome, RunRecord, StepOutcome, StepRecord, check_part, run, sharded_step,
};

/// Result of pipeline operations.
pub type Result<T> = std::result::Result<T, PipelineError>;
