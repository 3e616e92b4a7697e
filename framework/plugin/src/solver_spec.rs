//! A solver named inside another plugin's config (`solver: {uses: solver/ib-lbm, config: {...}}`), so that
//! datasets, optimisers and comparisons run on any registered solver.

use crate::{ConfigIssue, Inputs, Registry, Solver, SolverFactory, StepError};
use schemars::JsonSchema;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};
use serde_json::Value;

/// A registered solver and its settings.
///
/// It serialises with the settings as they will run (defaults filled in by the solver, see
/// [`SolverSpec::checked`]), so the resolved config of a step that names a solver, and the run's hash, cover
/// the nested solver's defaults; settings the solver refuses (or an unknown solver) serialise as written, and
/// resolution reports them.
#[derive(Clone, Debug, PartialEq, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// The solver plugin, `solver/NAME` (see `wriggler plugins`).
    pub uses: String,
    /// The solver's own settings (what goes under `solver:` in its pipeline step); defaults where omitted.
    #[serde(default = "empty_object")]
    pub config: Value,
}

fn empty_object() -> Value {
    Value::Object(serde_json::Map::new())
}

impl Serialize for SolverSpec {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let completed = self.checked().ok();
        let config = completed.as_ref().map_or(&self.config, |spec| &spec.config);
        let mut out = serializer.serialize_struct("SolverSpec", 2)?;
        out.serialize_field("uses", &self.uses)?;
        out.serialize_field("config", config)?;
        out.end()
    }
}

impl SolverSpec {
    /// A spec for `uses` with the given settings.
    pub fn new(uses: impl Into<String>, config: Value) -> Self {
        Self {
            uses: uses.into(),
            config,
        }
    }

    /// The solver's factory from the global registry; the issue is at `uses`.
    pub fn factory(&self) -> Result<&'static dyn SolverFactory, ConfigIssue> {
        let registry = Registry::global().map_err(|e| ConfigIssue::at("uses", e.to_string()))?;
        let plugin = registry.get(&self.uses).ok_or_else(|| {
            let solvers: Vec<String> = registry
                .ids()
                .into_iter()
                .filter(|id| id.starts_with("solver/"))
                .collect();
            ConfigIssue::at(
                "uses",
                format!(
                    "unknown solver `{}` (solvers: {})",
                    self.uses,
                    solvers.join(", ")
                ),
            )
        })?;
        plugin
            .solver_factory()
            .ok_or_else(|| ConfigIssue::at("uses", format!("`{}` is not a solver", self.uses)))
    }

    /// This spec with the settings checked and defaults filled in; issues are at `uses` or `config.<path>`.
    pub fn checked(&self) -> Result<SolverSpec, ConfigIssue> {
        let config = self
            .factory()?
            .check_solver_config(&self.config)
            .map_err(|issue| issue.under("config"))?;
        Ok(Self::new(self.uses.clone(), config))
    }

    /// This spec checked and completed from a step's inputs (a surrogate's `model` input); issues are at
    /// `<key>.uses` or `<key>.config.<path>`.
    pub fn bound(&self, key: &str, inputs: &Inputs) -> Result<SolverSpec, StepError> {
        let checked = self
            .checked()
            .map_err(|i| StepError::Config(i.under(key)))?;
        let config = checked
            .factory()
            .map_err(|i| StepError::Config(i.under(key)))?
            .bind_solver_config(&checked.config, inputs)
            .map_err(|e| match e {
                StepError::Config(i) => StepError::Config(i.under("config").under(key)),
                other => other,
            })?;
        Ok(Self::new(self.uses.clone(), config))
    }

    /// Checks the settings against `gait` ([`crate::SolverPlugin::check_gait`]: e.g. the lattice's stability
    /// for its speeds); the issue is at `uses` or `config.<path>`.
    pub fn check_gait(&self, gait: &wriggler_swimmer::GaitParams) -> Result<(), ConfigIssue> {
        self.factory()?
            .check_solver_gait(&self.config, gait)
            .map_err(|issue| issue.under("config"))
    }

    /// Whether this solver's pipeline step takes the input `slot` (e.g. a surrogate's `model`); false for a
    /// solver the registry does not have.
    pub fn takes_input(&self, slot: &str) -> bool {
        Registry::global()
            .ok()
            .and_then(|registry| registry.get(&self.uses))
            .is_some_and(|plugin| plugin.inputs().iter().any(|s| s.name == slot))
    }

    /// A new solver instance.
    pub fn build(&self) -> Result<Box<dyn Solver>, StepError> {
        self.factory()
            .map_err(StepError::Config)?
            .build_solver(&self.config)
    }

    /// How many models the solver's ensemble will have in a step wired with `connected` references per input
    /// slot (1: not an ensemble); the issue is at `uses` or `config.<path>`.
    pub fn ensemble_size(
        &self,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> Result<usize, ConfigIssue> {
        self.factory()?
            .ensemble_size(&self.config, connected)
            .map_err(|issue| issue.under("config"))
    }

    /// The members of an ensemble solver, each a solver of its own (empty: not an ensemble).
    pub fn members(&self) -> Result<Vec<SolverSpec>, StepError> {
        Ok(self
            .factory()
            .map_err(StepError::Config)?
            .member_configs(&self.config)?
            .into_iter()
            .map(|config| Self::new(self.uses.clone(), config))
            .collect())
    }
}

/// An input error at `slot` when the step's `inputs` connect it but none of the step's `solvers` (each with
/// its key in the step's config) takes it: a model connected for solvers that run none would be ignored.
pub fn check_input_used(
    inputs: &Inputs,
    slot: &str,
    solvers: &[(&str, &SolverSpec)],
) -> Result<(), StepError> {
    if crate::artifact::slot_inputs(inputs, slot).is_empty()
        || solvers.iter().any(|(_, solver)| solver.takes_input(slot))
    {
        return Ok(());
    }
    let named: Vec<String> = solvers
        .iter()
        .map(|(key, solver)| format!("`{key}` is {}", solver.uses))
        .collect();
    Err(StepError::Input {
        slot: slot.into(),
        message: format!(
            "connected, but no solver of this step takes it ({})",
            named.join(", ")
        ),
    })
}
