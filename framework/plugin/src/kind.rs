//! Plugin kinds: the roles a plugin can play in a pipeline.

use serde::{Deserialize, Serialize};
use std::fmt;

/// What a plugin is for. A pipeline step names its plugin as `kind/name`, e.g. `solver/kinematic`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PluginKind {
    /// Produces a gait (the 12 parameters) for later steps.
    Gait,
    /// Simulates a swimmer: as a step it runs rollouts into the lake; optimisers also drive it step by step.
    Solver,
    /// A trainable force model (the CFD clone).
    Model,
    /// Improves a gait by repeated rollouts.
    Optimiser,
    /// Fits gait parameters to recorded joint angles.
    Fitter,
    /// Builds a dataset from rollouts.
    Dataset,
    /// Reads the lake and summarises, plots or reports.
    Analysis,
}

impl PluginKind {
    /// Every kind, in display order.
    pub const ALL: [PluginKind; 7] = [
        PluginKind::Gait,
        PluginKind::Solver,
        PluginKind::Model,
        PluginKind::Optimiser,
        PluginKind::Fitter,
        PluginKind::Dataset,
        PluginKind::Analysis,
    ];

    /// The lower-case name used in `kind/name`.
    pub fn as_str(self) -> &'static str {
        match self {
            PluginKind::Gait => "gait",
            PluginKind::Solver => "solver",
            PluginKind::Model => "model",
            PluginKind::Optimiser => "optimiser",
            PluginKind::Fitter => "fitter",
            PluginKind::Dataset => "dataset",
            PluginKind::Analysis => "analysis",
        }
    }

    /// Parses a kind name (`"solver"`); `None` for an unknown kind.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == name)
    }
}

impl fmt::Display for PluginKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}
