//! The pipeline file as written: the spec types that YAML deserialises into, before resolution.

use indexmap::IndexMap;
use serde::Deserialize;
use serde_json::Value;
use std::collections::BTreeMap;

/// A pipeline file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineSpec {
    /// Pipeline name; the run id starts with it. Default: the file name without extension.
    #[serde(default)]
    pub name: Option<String>,
    /// What the pipeline is for.
    #[serde(default)]
    pub description: Option<String>,
    /// Master seed; every step's seed derives from it and the step id unless the step sets its own.
    #[serde(default)]
    pub seed: u64,
    /// Sweep axes: `path: [v1, v2]`, `path: "a,b,c"` or `path: "range(start, stop[, step])"`; one run per
    /// combination (requires `--multirun`).
    #[serde(default)]
    pub sweep: IndexMap<String, Value>,
    /// The steps, in file order; references may point only at earlier or later steps as long as there is no cycle.
    pub steps: IndexMap<String, StepSpec>,
}

/// One step of a pipeline.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// The plugin, `kind/name`.
    pub uses: String,
    /// What the step is for.
    #[serde(default)]
    pub description: Option<String>,
    /// The plugin's configuration (checked against the plugin's typed config).
    #[serde(default = "empty_object")]
    pub config: Value,
    /// Inputs by slot name: `slot: step.output` (or just `step` when that step has one output); a slot that
    /// takes several takes a list, `slot: [a.output, b.output]`.
    #[serde(default)]
    pub inputs: BTreeMap<String, InputRefs>,
    /// This step's seed, instead of the derived one.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn empty_object() -> Value {
    Value::Object(serde_json::Map::new())
}

/// The value of one `inputs:` entry.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum InputRefs {
    /// `slot: step.output`.
    One(String),
    /// `slot: [a.output, b.output]`.
    Many(Vec<String>),
}

impl InputRefs {
    /// How many references: 1, or the list's length.
    pub fn len(&self) -> usize {
        match self {
            InputRefs::One(_) => 1,
            InputRefs::Many(list) => list.len(),
        }
    }

    /// Whether it is an empty list.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
