//! The plugin registry: typed plugin traits, their type-erased form, and the global list that
//! `inventory` assembles from every linked plugin crate.

use crate::prepared::{PreparedPlugin, PreparedSettings, PreparedSolverStep};
use crate::solver::SolverStepConfig;
use crate::{
    ArtifactType, ConfigIssue, Inputs, Outputs, PluginKind, PreparedSolver, PreparedStep, SlotSpec,
    Solver, SolverError, StepContext, StepError,
};
use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::marker::PhantomData;
use std::sync::{Arc, OnceLock};
use wriggler_swimmer::GaitParams;

/// A pipeline step plugin with a typed configuration.
///
/// The config type is its own documentation: `deny_unknown_fields`, defaults via `#[serde(default)]`, and doc
/// comments on every field (they become the descriptions in `wriggler plugins --json`).
pub trait Plugin: Send + Sync + 'static {
    /// The step's configuration (the `config:` block of the step).
    type Config: DeserializeOwned + Serialize + JsonSchema + Send + Sync;
    /// The plugin's kind.
    const KIND: PluginKind;
    /// The plugin's name within its kind.
    const NAME: &'static str;
    /// One line saying what the plugin does.
    const DESCRIPTION: &'static str;
    /// Whether the step's work is independent units (the rollouts of a sweep) that shard runs deal among
    /// themselves ([`StepContext::unit_shard`]); a following whole run finds them cached and assembles the
    /// step's outputs.
    const SHARDS_UNITS: bool = false;

    /// Input slots the step may connect.
    fn inputs() -> Vec<SlotSpec> {
        Vec::new()
    }

    /// Output slots the step produces.
    fn outputs() -> Vec<SlotSpec> {
        Vec::new()
    }

    /// Checks that go beyond types (ranges, consistency), before anything runs.
    fn check(_config: &Self::Config) -> Result<(), ConfigIssue> {
        Ok(())
    }

    /// Checks that depend on how the pipeline wires the step (`connected`: how many references each
    /// connected input slot has), before anything runs; the issue's path is inside the config.
    fn check_wiring(
        _config: &Self::Config,
        _connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        Ok(())
    }

    /// The step's outputs when its configuration alone determines them (a gait written in the file), so that
    /// the steps that consume them are checked against them before anything runs ([`Plugin::check_inputs`]).
    fn known_outputs(_config: &Self::Config) -> Option<Outputs> {
        None
    }

    /// Checks against the inputs known before anything runs (`known`: the outputs of the producing steps that
    /// have [`Plugin::known_outputs`]; `connected`: references per connected slot, so that a slot left at its
    /// default is told from one whose artifact is not known yet); the issue's path is inside the config.
    fn check_inputs(
        _config: &Self::Config,
        _known: &Inputs,
        _connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        Ok(())
    }

    /// Runs the step.
    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError>;
}

/// A solver plugin: builds a [`Solver`] from its configuration. Registered with [`register_solver!`], it is both
/// a pipeline step (`solver/NAME`, which runs one rollout of its input gait into the lake) and a component that
/// optimisers and dataset builders instantiate through [`DynPlugin::solver_factory`].
pub trait SolverPlugin: Send + Sync + 'static {
    /// The solver's own configuration (the `solver:` block of a solver step).
    type Config: DeserializeOwned + Serialize + JsonSchema + Default + Clone + Send + Sync;
    /// The solver's name (the plugin id is `solver/NAME`).
    const NAME: &'static str;
    /// One line saying what the solver simulates.
    const DESCRIPTION: &'static str;

    /// Checks that go beyond types (stability ranges), before anything runs.
    fn check(_config: &Self::Config) -> Result<(), ConfigIssue> {
        Ok(())
    }

    /// Checks that depend on the gait as well as the settings (a lattice's stability for the gait's speeds),
    /// run before anything runs whenever the gait is known then; the issue's path is inside the settings.
    fn check_gait(_config: &Self::Config, _gait: &GaitParams) -> Result<(), ConfigIssue> {
        Ok(())
    }

    /// Builds a solver, ready for [`Solver::reset`].
    fn build(config: &Self::Config) -> Result<Box<dyn Solver>, SolverError>;

    /// Inputs the solver's pipeline step takes besides `gait` (e.g. a trained model).
    fn extra_inputs() -> Vec<SlotSpec> {
        Vec::new()
    }

    /// Completes the settings from the step's inputs (e.g. the model path from a `model` input) before the
    /// rollout; the completed settings are what the rollout's cache key and the lake record.
    fn bind(_config: &mut Self::Config, _inputs: &Inputs) -> Result<(), StepError> {
        Ok(())
    }

    /// The members of an ensemble, each the settings of a solver of its own (empty: not an ensemble), so
    /// that an optimiser can measure how far they disagree on a gait.
    fn members(_config: &Self::Config) -> Vec<Self::Config> {
        Vec::new()
    }

    /// How many models of an ensemble the solver will have once bound to a step with `connected` references
    /// on each input slot (1: not an ensemble), known before anything runs.
    fn ensemble_size(_config: &Self::Config, _connected: &BTreeMap<String, usize>) -> usize {
        1
    }
}

/// Prepares solvers from an untyped solver configuration (the `solver:` block).
pub trait SolverFactory: Sync {
    /// Deserialises and checks a solver configuration into its typed, defaulted form.
    fn prepare_solver(&self, config: &Value) -> Result<Arc<dyn PreparedSolver>, ConfigIssue>;
}

/// A plugin with its types erased, as the registry holds it.
pub trait DynPlugin: Sync {
    /// The kind.
    fn kind(&self) -> PluginKind;
    /// The name within the kind.
    fn name(&self) -> &'static str;
    /// One-line description.
    fn description(&self) -> &'static str;
    /// JSON Schema of the step configuration.
    fn config_schema(&self) -> Value;
    /// Input slots.
    fn inputs(&self) -> Vec<SlotSpec>;
    /// Output slots.
    fn outputs(&self) -> Vec<SlotSpec>;
    /// Whether shard runs deal the step's units among themselves ([`Plugin::SHARDS_UNITS`]).
    fn shards_units(&self) -> bool {
        false
    }
    /// Deserialises and checks a step configuration into the plugin's type, once: the prepared step holds it
    /// with every default filled in (what gets hashed and stored) and runs it; or the first problem with its
    /// path inside the config.
    fn prepare(&self, config: &Value) -> Result<Arc<dyn PreparedStep>, ConfigIssue>;
    /// For solvers: the factory that builds solver instances.
    fn solver_factory(&self) -> Option<&dyn SolverFactory> {
        None
    }

    /// `kind/name`.
    fn id(&self) -> String {
        format!("{}/{}", self.kind(), self.name())
    }
}

fn schema_of<C: JsonSchema>() -> Value {
    schemars::schema_for!(C).to_value()
}

/// Type-erases a [`Plugin`]; [`register_plugin!`] registers one.
pub struct PluginAdapter<P>(PhantomData<fn() -> P>);

impl<P> PluginAdapter<P> {
    /// The adapter value the registry points at.
    pub const INSTANCE: Self = Self(PhantomData);
}

impl<P: Plugin> DynPlugin for PluginAdapter<P> {
    fn kind(&self) -> PluginKind {
        P::KIND
    }
    fn name(&self) -> &'static str {
        P::NAME
    }
    fn description(&self) -> &'static str {
        P::DESCRIPTION
    }
    fn config_schema(&self) -> Value {
        schema_of::<P::Config>()
    }
    fn inputs(&self) -> Vec<SlotSpec> {
        P::inputs()
    }
    fn outputs(&self) -> Vec<SlotSpec> {
        P::outputs()
    }
    fn shards_units(&self) -> bool {
        P::SHARDS_UNITS
    }
    fn prepare(&self, config: &Value) -> Result<Arc<dyn PreparedStep>, ConfigIssue> {
        PreparedPlugin::<P>::prepare(config)
    }
}

/// Type-erases a [`SolverPlugin`]; [`register_solver!`] registers one.
pub struct SolverAdapter<S>(PhantomData<fn() -> S>);

impl<S> SolverAdapter<S> {
    /// The adapter value the registry points at.
    pub const INSTANCE: Self = Self(PhantomData);
}

impl<S: SolverPlugin> DynPlugin for SolverAdapter<S> {
    fn kind(&self) -> PluginKind {
        PluginKind::Solver
    }
    fn name(&self) -> &'static str {
        S::NAME
    }
    fn description(&self) -> &'static str {
        S::DESCRIPTION
    }
    fn config_schema(&self) -> Value {
        schema_of::<SolverStepConfig<S::Config>>()
    }
    fn inputs(&self) -> Vec<SlotSpec> {
        let mut slots = vec![SlotSpec::optional(
            "gait",
            ArtifactType::Gait,
            "the gait to simulate (default: the larva gait)",
        )];
        slots.extend(S::extra_inputs());
        slots
    }
    fn outputs(&self) -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "rollouts",
            ArtifactType::Rollouts,
            "the rollout, in the lake",
        )]
    }
    fn prepare(&self, config: &Value) -> Result<Arc<dyn PreparedStep>, ConfigIssue> {
        PreparedSolverStep::<S>::prepare(config)
    }
    fn solver_factory(&self) -> Option<&dyn SolverFactory> {
        Some(self)
    }
}

impl<S: SolverPlugin> SolverFactory for SolverAdapter<S> {
    fn prepare_solver(&self, config: &Value) -> Result<Arc<dyn PreparedSolver>, ConfigIssue> {
        PreparedSettings::<S>::prepare(config)
    }
}

/// One plugin submitted to the registry by its crate.
pub struct Registration {
    /// The plugin.
    pub plugin: &'static dyn DynPlugin,
    /// The crate that registered it (`CARGO_PKG_NAME`), so tests can prove every plugin crate is linked.
    pub crate_name: &'static str,
}

inventory::collect!(Registration);

/// Registers a [`Plugin`] from the crate that defines it.
#[macro_export]
macro_rules! register_plugin {
    ($plugin:ty) => {
        $crate::inventory::submit! {
            $crate::Registration {
                plugin: &$crate::PluginAdapter::<$plugin>::INSTANCE,
                crate_name: env!("CARGO_PKG_NAME"),
            }
        }
    };
}

/// Registers a [`SolverPlugin`] from the crate that defines it.
#[macro_export]
macro_rules! register_solver {
    ($solver:ty) => {
        $crate::inventory::submit! {
            $crate::Registration {
                plugin: &$crate::SolverAdapter::<$solver>::INSTANCE,
                crate_name: env!("CARGO_PKG_NAME"),
            }
        }
    };
}

/// The registry could not be assembled.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RegistryError {
    /// Two registrations share a `kind/name`.
    #[error("plugin {id} is registered twice (by crates {first} and {second})")]
    Duplicate {
        /// `kind/name`.
        id: String,
        /// The first crate.
        first: &'static str,
        /// The second crate.
        second: &'static str,
    },
}

/// Every plugin the binary links, sorted by kind and name.
pub struct Registry {
    entries: Vec<&'static Registration>,
}

impl Registry {
    /// The registry of every linked plugin crate. Registering a `kind/name` twice is an error, not an
    /// overwrite.
    pub fn global() -> Result<&'static Registry, RegistryError> {
        static GLOBAL: OnceLock<Result<Registry, RegistryError>> = OnceLock::new();
        GLOBAL
            .get_or_init(|| Registry::from_registrations(inventory::iter::<Registration>))
            .as_ref()
            .map_err(Clone::clone)
    }

    /// Builds a registry from registrations.
    pub fn from_registrations(
        registrations: impl IntoIterator<Item = &'static Registration>,
    ) -> Result<Self, RegistryError> {
        let mut by_id: BTreeMap<(PluginKind, &'static str), &'static Registration> =
            BTreeMap::new();
        for reg in registrations {
            let key = (reg.plugin.kind(), reg.plugin.name());
            if let Some(first) = by_id.insert(key, reg) {
                return Err(RegistryError::Duplicate {
                    id: reg.plugin.id(),
                    first: first.crate_name,
                    second: reg.crate_name,
                });
            }
        }
        Ok(Self {
            entries: by_id.into_values().collect(),
        })
    }

    /// The plugin `kind/name`, if registered.
    pub fn get(&self, id: &str) -> Option<&'static dyn DynPlugin> {
        let (kind, name) = id.split_once('/')?;
        let kind = PluginKind::parse(kind)?;
        self.entries
            .iter()
            .find(|r| r.plugin.kind() == kind && r.plugin.name() == name)
            .map(|r| r.plugin)
    }

    /// Every plugin, sorted by kind and name.
    pub fn plugins(&self) -> impl Iterator<Item = &'static dyn DynPlugin> + '_ {
        self.entries.iter().map(|r| r.plugin)
    }

    /// Every `kind/name`.
    pub fn ids(&self) -> Vec<String> {
        self.plugins().map(|p| p.id()).collect()
    }

    /// The crates that registered plugins.
    pub fn crates(&self) -> BTreeSet<&'static str> {
        self.entries.iter().map(|r| r.crate_name).collect()
    }

    /// The crate that registered `kind/name`.
    pub fn crate_of(&self, id: &str) -> Option<&'static str> {
        self.entries
            .iter()
            .find(|r| r.plugin.id() == id)
            .map(|r| r.crate_name)
    }

    /// A machine-readable description of every plugin: kind, name, description, slots and config fields
    /// (name, type, default, description, required) plus the full JSON Schema.
    pub fn describe(&self) -> Value {
        Value::Array(
            self.entries
                .iter()
                .map(|r| {
                    let p = r.plugin;
                    let schema = p.config_schema();
                    json!({
                        "id": p.id(),
                        "kind": p.kind(),
                        "name": p.name(),
                        "description": p.description(),
                        "crate": r.crate_name,
                        "inputs": p.inputs(),
                        "outputs": p.outputs(),
                        "config": config_fields(&schema, &schema, ""),
                        "schema": schema,
                    })
                })
                .collect(),
        )
    }
}

/// Flattens a JSON Schema's properties into `{name, type, default, description, required}` rows, descending
/// into nested objects (`solver.body.length`).
fn config_fields(root: &Value, schema: &Value, prefix: &str) -> Vec<Value> {
    let schema = deref(root, schema);
    let required: BTreeSet<&str> = schema
        .get("required")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let mut rows = Vec::new();
    let Some(props) = schema.get("properties").and_then(Value::as_object) else {
        return rows;
    };
    for (name, prop) in props {
        let full = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        let target = deref(root, prop);
        let description = prop
            .get("description")
            .or_else(|| target.get("description"))
            .cloned()
            .unwrap_or(Value::Null);
        rows.push(json!({
            "name": full,
            "type": type_name(root, prop),
            "default": prop.get("default").cloned().unwrap_or(Value::Null),
            "required": required.contains(name.as_str()),
            "description": description,
        }));
        if target.get("properties").is_some() {
            rows.extend(config_fields(root, target, &full));
        }
    }
    rows
}

fn deref<'a>(root: &'a Value, schema: &'a Value) -> &'a Value {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let pointer = r.trim_start_matches('#');
        if let Some(target) = root.pointer(pointer) {
            return target;
        }
    }
    if let Some(first) = schema
        .get("allOf")
        .and_then(Value::as_array)
        .and_then(|a| a.first())
    {
        return deref(root, first);
    }
    schema
}

fn type_name(root: &Value, schema: &Value) -> String {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        return r.rsplit('/').next().unwrap_or(r).to_string();
    }
    let target = deref(root, schema);
    if !std::ptr::eq(target, schema) {
        return type_name(root, target);
    }
    if let Some(variants) = schema
        .get("oneOf")
        .or_else(|| schema.get("anyOf"))
        .and_then(Value::as_array)
    {
        let names: Vec<String> = variants.iter().map(|v| type_name(root, v)).collect();
        return names.join(" | ");
    }
    if let Some(values) = schema.get("enum").and_then(Value::as_array) {
        let names: Vec<String> = values.iter().map(|v| v.to_string()).collect();
        return names.join(" | ");
    }
    match schema.get("type") {
        Some(Value::String(t)) if t == "array" => {
            let item = schema
                .get("items")
                .map(|i| type_name(root, i))
                .unwrap_or_else(|| "any".into());
            match (schema.get("minItems"), schema.get("maxItems")) {
                (Some(min), Some(max)) if min == max => format!("[{item}; {min}]"),
                _ => format!("[{item}]"),
            }
        }
        Some(Value::String(t)) => t.clone(),
        Some(Value::Array(ts)) => ts
            .iter()
            .filter_map(Value::as_str)
            .collect::<Vec<_>>()
            .join(" | "),
        _ => "any".to_string(),
    }
}
