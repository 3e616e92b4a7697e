//! A solver named inside another plugin's config (`solver: {uses: solver/ib-lbm, config: {...}}`), so that
//! datasets, optimisers and comparisons run on any registered solver.

use crate::{ConfigIssue, Inputs, PreparedSolver, Registry, Solver, SolverFactory, StepError};
use schemars::JsonSchema;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};
use serde_json::Value;
use std::sync::{Arc, OnceLock};

/// A registered solver and its settings.
///
/// The settings are deserialised into the solver's type and checked once, the first time they are needed (the
/// resolution of the step that names them), and held prepared from then on: building a solver for each rollout
/// does not parse or check them again. It serialises with the settings as they will run (defaults filled in by
/// the solver), so the resolved config of a step that names a solver, and the run's hash, cover the nested
/// solver's defaults; settings the solver refuses (or an unknown solver) serialise as written, and resolution
/// reports them.
#[derive(Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// The solver plugin, `solver/NAME` (see `wriggler plugins`).
    uses: String,
    /// The solver's own settings (what goes under `solver:` in its pipeline step); defaults where omitted.
    #[serde(default = "empty_object")]
    config: Value,
    #[serde(skip)]
    #[schemars(skip)]
    prepared: OnceLock<Result<Arc<dyn PreparedSolver>, ConfigIssue>>,
}

fn empty_object() -> Value {
    Value::Object(serde_json::Map::new())
}

impl std::fmt::Debug for SolverSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverSpec")
            .field("uses", &self.uses)
            .field("config", &self.config)
            .finish()
    }
}

/// Two specs are equal when they name the same solver with the same settings as written.
impl PartialEq for SolverSpec {
    fn eq(&self, other: &Self) -> bool {
        self.uses == other.uses && self.config == other.config
    }
}

impl Serialize for SolverSpec {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let config = self
            .prepared()
            .map_or(&self.config, |prepared| prepared.settings());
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
            prepared: OnceLock::new(),
        }
    }

    fn from_prepared(uses: &str, prepared: Arc<dyn PreparedSolver>) -> Self {
        let spec = Self::new(uses, prepared.settings().clone());
        let _ = spec.prepared.set(Ok(prepared));
        spec
    }

    /// The solver plugin, `solver/NAME`.
    pub fn uses(&self) -> &str {
        &self.uses
    }

    /// The settings as held: as written, or with every default filled in for a spec from
    /// [`SolverSpec::checked`] or [`SolverSpec::bound`].
    pub fn config(&self) -> &Value {
        &self.config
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

    /// The settings prepared by the solver (deserialised into its type and checked, the first time only);
    /// issues are at `uses` or `config.<path>`.
    fn prepared(&self) -> Result<&Arc<dyn PreparedSolver>, ConfigIssue> {
        self.prepared
            .get_or_init(|| {
                self.factory()?
                    .prepare_solver(&self.config)
                    .map_err(|issue| issue.under("config"))
            })
            .as_ref()
            .map_err(Clone::clone)
    }

    /// This spec with the settings checked and defaults filled in; issues are at `uses` or `config.<path>`.
    pub fn checked(&self) -> Result<SolverSpec, ConfigIssue> {
        Ok(Self::from_prepared(&self.uses, self.prepared()?.clone()))
    }

    /// This spec, checked, at `cells` cells per body length: a lattice CFD's `grid.cells_per_length` replaced
    /// (the resolution studies' one knob); an issue at `uses` for a solver without one. Issues are relative
    /// to the spec (`uses`, `config.<path>`).
    pub fn at_resolution(&self, cells: u32) -> Result<SolverSpec, ConfigIssue> {
        let checked = self.checked()?;
        let mut config = checked.config().clone();
        let Some(grid) = config.get_mut("grid").and_then(|g| g.as_object_mut()) else {
            return Err(ConfigIssue::at(
                "uses",
                format!(
                    "{} has no grid.cells_per_length to vary: name a lattice CFD (solver/ib-lbm)",
                    checked.uses()
                ),
            ));
        };
        grid.insert("cells_per_length".into(), serde_json::json!(cells));
        SolverSpec::new(checked.uses(), config).checked()
    }

    /// This spec completed from a step's inputs (a surrogate's `model` input) and checked; issues are at
    /// `<key>.uses` or `<key>.config.<path>`.
    pub fn bound(&self, key: &str, inputs: &Inputs) -> Result<SolverSpec, StepError> {
        let prepared = self
            .prepared()
            .map_err(|i| StepError::Config(i.under(key)))?;
        let bound = prepared.bind(inputs).map_err(|e| match e {
            StepError::Config(i) => StepError::Config(i.under("config").under(key)),
            other => other,
        })?;
        Ok(Self::from_prepared(&self.uses, bound))
    }

    /// Checks the settings against `gait` ([`crate::SolverPlugin::check_gait`]: e.g. the lattice's stability
    /// for its speeds); the issue is at `uses` or `config.<path>`.
    pub fn check_gait(&self, gait: &wriggler_swimmer::GaitParams) -> Result<(), ConfigIssue> {
        self.prepared()?
            .check_gait(gait)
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
        Ok(self.prepared().map_err(StepError::Config)?.build()?)
    }

    /// How many models the solver's ensemble will have in a step wired with `connected` references per input
    /// slot (1: not an ensemble); the issue is at `uses` or `config.<path>`.
    pub fn ensemble_size(
        &self,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> Result<usize, ConfigIssue> {
        Ok(self.prepared()?.ensemble_size(connected))
    }

    /// The members of an ensemble solver, each a solver of its own (empty: not an ensemble).
    pub fn members(&self) -> Result<Vec<SolverSpec>, StepError> {
        Ok(self
            .prepared()
            .map_err(StepError::Config)?
            .members()?
            .into_iter()
            .map(|member| Self::from_prepared(&self.uses, member))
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
