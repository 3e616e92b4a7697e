//! Prepared configurations: a step's or a solver's settings deserialised into the plugin's own type and
//! checked once, when the pipeline is resolved, and held typed from then on. Resolution checks the wiring and
//! the known inputs against the prepared step and the runner runs that same typed value; a solver named inside
//! another plugin's config ([`crate::SolverSpec`]) keeps its prepared settings, so building a solver for each
//! rollout neither parses nor checks them again.

use crate::solver::{SolverStepConfig, run_solver_step};
use crate::{
    ConfigIssue, ConfigPath, Inputs, Outputs, Plugin, Solver, SolverError, SolverPlugin,
    StepContext, StepError,
};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::Arc;
use wriggler_swimmer::GaitParams;

/// A step whose configuration has been deserialised into its plugin's type and checked
/// ([`crate::DynPlugin::prepare`]).
pub trait PreparedStep: Send + Sync {
    /// The configuration with every default filled in, nested solvers' included: what the run records and
    /// hashes.
    fn config(&self) -> &Value;
    /// Checks against the step's wiring ([`Plugin::check_wiring`]).
    fn check_wiring(&self, connected: &BTreeMap<String, usize>) -> Result<(), ConfigIssue>;
    /// The outputs the configuration alone determines ([`Plugin::known_outputs`]).
    fn known_outputs(&self) -> Option<Outputs>;
    /// Checks against the inputs known before anything runs ([`Plugin::check_inputs`]).
    fn check_inputs(
        &self,
        known: &Inputs,
        connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue>;
    /// Runs the step.
    fn run(&self, inputs: &Inputs, ctx: &mut StepContext<'_>) -> Result<Outputs, StepError>;
}

/// A solver's settings deserialised into the solver's type and checked ([`crate::SolverFactory::prepare_solver`]).
pub trait PreparedSolver: Send + Sync {
    /// The settings with every default filled in.
    fn settings(&self) -> &Value;
    /// Checks the settings against a gait ([`SolverPlugin::check_gait`]).
    fn check_gait(&self, gait: &GaitParams) -> Result<(), ConfigIssue>;
    /// A new solver instance.
    fn build(&self) -> Result<Box<dyn Solver>, SolverError>;
    /// The settings completed from a step's inputs ([`SolverPlugin::bind`]: e.g. the model of a surrogate) and
    /// checked again, since binding changes them.
    fn bind(&self, inputs: &Inputs) -> Result<Arc<dyn PreparedSolver>, StepError>;
    /// The members of an ensemble ([`SolverPlugin::members`]), each prepared.
    fn members(&self) -> Result<Vec<Arc<dyn PreparedSolver>>, StepError>;
    /// The ensemble's size once bound to a step wired with `connected` references per input slot
    /// ([`SolverPlugin::ensemble_size`]).
    fn ensemble_size(&self, connected: &BTreeMap<String, usize>) -> usize;
}

/// Deserialises a typed configuration, reporting the path of the first bad value.
pub(crate) fn typed_config<C: DeserializeOwned>(value: &Value) -> Result<C, ConfigIssue> {
    serde_path_to_error::deserialize(value).map_err(|err| {
        let path = ConfigPath::from_serde(err.path());
        ConfigIssue {
            path,
            message: err.into_inner().to_string(),
        }
    })
}

fn normalised<C: Serialize>(config: &C) -> Value {
    serde_json::to_value(config).expect("plugin configs serialise to JSON")
}

/// A [`Plugin`]'s prepared step.
pub(crate) struct PreparedPlugin<P: Plugin> {
    typed: P::Config,
    resolved: Value,
}

impl<P: Plugin> PreparedPlugin<P> {
    pub(crate) fn prepare(config: &Value) -> Result<Arc<dyn PreparedStep>, ConfigIssue> {
        let typed: P::Config = typed_config(config)?;
        P::check(&typed)?;
        let resolved = normalised(&typed);
        Ok(Arc::new(Self { typed, resolved }))
    }
}

impl<P: Plugin> PreparedStep for PreparedPlugin<P> {
    fn config(&self) -> &Value {
        &self.resolved
    }
    fn check_wiring(&self, connected: &BTreeMap<String, usize>) -> Result<(), ConfigIssue> {
        P::check_wiring(&self.typed, connected)
    }
    fn known_outputs(&self) -> Option<Outputs> {
        P::known_outputs(&self.typed)
    }
    fn check_inputs(
        &self,
        known: &Inputs,
        connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        P::check_inputs(&self.typed, known, connected)
    }
    fn run(&self, inputs: &Inputs, ctx: &mut StepContext<'_>) -> Result<Outputs, StepError> {
        P::run(&self.typed, inputs, ctx)
    }
}

/// A [`SolverPlugin`]'s prepared pipeline step (`solver/NAME`: one rollout of its input gait).
pub(crate) struct PreparedSolverStep<S: SolverPlugin> {
    typed: SolverStepConfig<S::Config>,
    resolved: Value,
}

impl<S: SolverPlugin> PreparedSolverStep<S> {
    pub(crate) fn prepare(config: &Value) -> Result<Arc<dyn PreparedStep>, ConfigIssue> {
        let typed: SolverStepConfig<S::Config> = typed_config(config)?;
        typed.check()?;
        S::check(&typed.solver).map_err(|issue| issue.under("solver"))?;
        let resolved = normalised(&typed);
        Ok(Arc::new(Self { typed, resolved }))
    }
}

impl<S: SolverPlugin> PreparedStep for PreparedSolverStep<S> {
    fn config(&self) -> &Value {
        &self.resolved
    }
    fn check_wiring(&self, _connected: &BTreeMap<String, usize>) -> Result<(), ConfigIssue> {
        Ok(())
    }
    fn known_outputs(&self) -> Option<Outputs> {
        None
    }
    fn check_inputs(
        &self,
        known: &Inputs,
        connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        match crate::artifact::known_gait(known, connected, "gait") {
            Some(gait) => {
                S::check_gait(&self.typed.solver, &gait).map_err(|issue| issue.under("solver"))
            }
            None => Ok(()),
        }
    }
    fn run(&self, inputs: &Inputs, ctx: &mut StepContext<'_>) -> Result<Outputs, StepError> {
        run_solver_step::<S>(&self.typed, inputs, ctx)
    }
}

/// A [`SolverPlugin`]'s prepared settings.
pub(crate) struct PreparedSettings<S: SolverPlugin> {
    typed: S::Config,
    resolved: Value,
}

impl<S: SolverPlugin> PreparedSettings<S> {
    fn from_typed(typed: S::Config) -> Result<Arc<dyn PreparedSolver>, ConfigIssue> {
        S::check(&typed)?;
        let resolved = normalised(&typed);
        Ok(Arc::new(Self { typed, resolved }))
    }

    pub(crate) fn prepare(config: &Value) -> Result<Arc<dyn PreparedSolver>, ConfigIssue> {
        Self::from_typed(typed_config(config)?)
    }
}

impl<S: SolverPlugin> PreparedSolver for PreparedSettings<S> {
    fn settings(&self) -> &Value {
        &self.resolved
    }
    fn check_gait(&self, gait: &GaitParams) -> Result<(), ConfigIssue> {
        S::check_gait(&self.typed, gait)
    }
    fn build(&self) -> Result<Box<dyn Solver>, SolverError> {
        S::build(&self.typed)
    }
    fn bind(&self, inputs: &Inputs) -> Result<Arc<dyn PreparedSolver>, StepError> {
        let mut bound = self.typed.clone();
        S::bind(&mut bound, inputs)?;
        Self::from_typed(bound).map_err(StepError::Config)
    }
    fn members(&self) -> Result<Vec<Arc<dyn PreparedSolver>>, StepError> {
        S::members(&self.typed)
            .into_iter()
            .map(|member| Self::from_typed(member).map_err(StepError::Config))
            .collect()
    }
    fn ensemble_size(&self, connected: &BTreeMap<String, usize>) -> usize {
        S::ensemble_size(&self.typed, connected)
    }
}
