//! The contracts every wriggler plugin is written against.
//!
//! - [`PluginKind`]: what a plugin is for (solver, model, optimiser, ...).
//! - [`Plugin`] and [`SolverPlugin`]: the typed traits a plugin implements; [`register_plugin!`] and
//!   [`register_solver!`] put it into the global [`Registry`] (via `inventory`) from the plugin's own crate.
//! - [`PreparedStep`] and [`PreparedSolver`]: a configuration deserialised into its plugin's type and checked
//!   once, at resolution, then held typed until it runs.
//! - [`Artifact`]: what steps hand to each other (a gait, rollouts in the lake, a dataset, a model, a report).
//! - [`Solver`]: the step-wise interface shared by every solver (reset, advance under a joint-angle source,
//!   read state) and [`run_rollout`], the one whole-rollout driver built on it.
//! - [`StepContext`]: what a running step may touch (the lake, its run, seed, shard, interrupt flag, progress).
//! - [`Tool`]: a command a plugin crate adds to the binary (a benchmark, the report), registered with
//!   [`register_tool!`].

mod artifact;
mod context;
mod error;
pub mod hash;
mod kind;
mod path;
mod prepared;
mod registry;
pub mod solver;
mod solver_spec;
mod tool;

pub use artifact::{
    Artifact, ArtifactType, Inputs, LAKE_PREFIX, Outputs, RolloutRef, SlotSpec,
    artifacts_from_lake, artifacts_to_lake, from_lake_path, input_paths, json_to_lake, known_gait,
    many_inputs, many_key, slot_inputs, to_lake_path,
};
pub use context::{InputSource, Interrupt, Shard, StepContext};
pub use error::{ConfigIssue, SolverError, StepError};
pub use kind::PluginKind;
pub use path::{ConfigPath, PathSeg};
pub use prepared::{PreparedSolver, PreparedStep};
pub use registry::{
    DynPlugin, Plugin, PluginAdapter, Registration, Registry, RegistryError, SolverAdapter,
    SolverFactory, SolverPlugin,
};
pub use solver::{
    RecordTarget, RolloutPlan, Solver, SolverStepConfig, StartPose, body_frame, input_gait,
    record_rollout, rollout_pool, run_rollout, unique_rollout_id,
};
pub use solver_spec::{SolverSpec, check_input_used};
pub use tool::{Tool, ToolContext, ToolError, parse_args, print_report, tools};

#[doc(hidden)]
pub use inventory;
