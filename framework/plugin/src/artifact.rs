//! Artifacts: the typed values that pipeline steps produce and consume by reference.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use wriggler_swimmer::GaitParams;

/// The type of an artifact, as declared by a plugin's input and output slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArtifactType {
    /// A gait: the 12 parameters of the paper's Eq. 2.
    Gait,
    /// Rollouts stored in the lake.
    Rollouts,
    /// A dataset on disk.
    Dataset,
    /// A trained model checkpoint on disk.
    Model,
    /// A generated report (Markdown, figures).
    Report,
}

impl fmt::Display for ArtifactType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ArtifactType::Gait => "gait",
            ArtifactType::Rollouts => "rollouts",
            ArtifactType::Dataset => "dataset",
            ArtifactType::Model => "model",
            ArtifactType::Report => "report",
        })
    }
}

/// A rollout stored in the lake (the run that holds it may be an earlier run when it was served from cache).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutRef {
    /// Rollout id, unique in the lake (derived from its content hash).
    pub rollout_id: String,
    /// The run whose partition holds the rollout's files.
    pub run_id: String,
    /// `complete`, `failed` or `interrupted`.
    pub status: String,
    /// Displacement of the COM over the rollout (m).
    pub displacement: f64,
}

/// A value handed from one step to another. Serialisable, so a cached step's outputs can be restored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Artifact {
    /// A gait.
    Gait {
        /// The parameters.
        params: GaitParams,
        /// Where it came from (free text).
        label: String,
    },
    /// Rollouts in the lake.
    Rollouts {
        /// The rollouts, in the order the step ran them.
        rollouts: Vec<RolloutRef>,
    },
    /// A dataset folder with its manifest.
    Dataset {
        /// Folder of the dataset.
        path: String,
        /// Content hash of the manifest.
        content_hash: String,
    },
    /// A model checkpoint.
    Model {
        /// Checkpoint file.
        path: String,
        /// Content hash of the checkpoint.
        content_hash: String,
    },
    /// A report file.
    Report {
        /// The report's main file.
        path: String,
    },
}

impl Artifact {
    /// The outputs of a step whose one output `report` is the Markdown file at `path`.
    pub fn report_outputs(path: &std::path::Path) -> Outputs {
        let mut out = Outputs::new();
        out.insert(
            "report".into(),
            Artifact::Report {
                path: path.display().to_string(),
            },
        );
        out
    }

    /// The artifact with `f` applied to each file path it holds.
    pub fn map_paths(&self, f: &impl Fn(&str) -> String) -> Artifact {
        match self {
            Artifact::Dataset { path, content_hash } => Artifact::Dataset {
                path: f(path),
                content_hash: content_hash.clone(),
            },
            Artifact::Model { path, content_hash } => Artifact::Model {
                path: f(path),
                content_hash: content_hash.clone(),
            },
            Artifact::Report { path } => Artifact::Report { path: f(path) },
            other => other.clone(),
        }
    }

    /// The artifact's type.
    pub fn ty(&self) -> ArtifactType {
        match self {
            Artifact::Gait { .. } => ArtifactType::Gait,
            Artifact::Rollouts { .. } => ArtifactType::Rollouts,
            Artifact::Dataset { .. } => ArtifactType::Dataset,
            Artifact::Model { .. } => ArtifactType::Model,
            Artifact::Report { .. } => ArtifactType::Report,
        }
    }
}

/// A declared input or output of a plugin.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlotSpec {
    /// Slot name, as used in a step's `inputs:` map and in references `step.slot`.
    pub name: &'static str,
    /// The artifact type the slot carries.
    #[serde(rename = "type")]
    pub ty: ArtifactType,
    /// Whether a step must connect this input (outputs are always produced).
    pub required: bool,
    /// Whether the input takes a list of references (`slot: [a.out, b.out]`); the step then receives them
    /// as `slot[0]`, `slot[1]`, ... (see [`many_inputs`]).
    pub many: bool,
    /// What the slot is.
    pub description: &'static str,
}

impl SlotSpec {
    /// A required slot.
    pub const fn required(name: &'static str, ty: ArtifactType, description: &'static str) -> Self {
        Self {
            name,
            ty,
            required: true,
            many: false,
            description,
        }
    }

    /// An optional slot.
    pub const fn optional(name: &'static str, ty: ArtifactType, description: &'static str) -> Self {
        Self {
            name,
            ty,
            required: false,
            many: false,
            description,
        }
    }

    /// An optional slot that takes one or more references.
    pub const fn optional_many(
        name: &'static str,
        ty: ArtifactType,
        description: &'static str,
    ) -> Self {
        Self {
            name,
            ty,
            required: false,
            many: true,
            description,
        }
    }

    /// A required slot that takes one or more references.
    pub const fn many(name: &'static str, ty: ArtifactType, description: &'static str) -> Self {
        Self {
            name,
            ty,
            required: true,
            many: true,
            description,
        }
    }
}

/// The input key of element `index` of a list-valued slot.
pub fn many_key(slot: &str, index: usize) -> String {
    format!("{slot}[{index}]")
}

/// The artifacts a list-valued slot received, in the order the pipeline listed them.
pub fn many_inputs<'a>(inputs: &'a Inputs, slot: &str) -> Vec<&'a Artifact> {
    let mut found: Vec<(usize, &Artifact)> = inputs
        .iter()
        .filter_map(|(key, artifact)| {
            let index = key
                .strip_prefix(slot)?
                .strip_prefix('[')?
                .strip_suffix(']')?;
            Some((index.parse().ok()?, artifact))
        })
        .collect();
    found.sort_by_key(|(i, _)| *i);
    found.into_iter().map(|(_, a)| a).collect()
}

/// The artifacts connected to input `slot`: the one reference, or the list in the pipeline's order.
pub fn slot_inputs<'a>(inputs: &'a Inputs, slot: &str) -> Vec<&'a Artifact> {
    inputs
        .get(slot)
        .into_iter()
        .chain(many_inputs(inputs, slot))
        .collect()
}

/// The files or folders of the artifacts connected to input `slot` ([`slot_inputs`]), each of which must be
/// of type `ty` (a dataset, model or report): an input error at `slot` otherwise.
pub fn input_paths(
    inputs: &Inputs,
    slot: &str,
    ty: ArtifactType,
) -> Result<Vec<String>, crate::StepError> {
    slot_inputs(inputs, slot)
        .into_iter()
        .map(|artifact| match artifact {
            Artifact::Dataset { path, .. }
            | Artifact::Model { path, .. }
            | Artifact::Report { path }
                if artifact.ty() == ty =>
            {
                Ok(path.clone())
            }
            other => Err(crate::StepError::Input {
                slot: slot.into(),
                message: format!("expected a {ty}, got {}", other.ty()),
            }),
        })
        .collect()
}

/// The artifacts a step receives, by input slot name.
pub type Inputs = BTreeMap<String, Artifact>;
/// The artifacts a step produces, by output slot name.
pub type Outputs = BTreeMap<String, Artifact>;

/// The gait a step will get at `slot`, if it is known before anything runs: the known artifact of a
/// producing step ([`crate::Plugin::known_outputs`]), or the larva gait when the slot is not connected (what
/// solver-like steps default to); `None` when the producer's gait is known only once it has run, or when
/// the known gait is itself invalid (its own step reports that).
pub fn known_gait(
    known: &Inputs,
    connected: &BTreeMap<String, usize>,
    slot: &str,
) -> Option<GaitParams> {
    let gait = match known.get(slot) {
        Some(Artifact::Gait { params, .. }) => params.clone(),
        Some(_) => return None,
        None if connected.contains_key(slot) => return None,
        None => GaitParams::larva_default(),
    };
    gait.validate().ok().map(|()| gait)
}

/// How a path inside the lake is written in the lake's own records (step records, cache entries, content
/// hashes): `lake:<path relative to the root>`, so that a lake can be moved or copied and its records and
/// hashes do not depend on where it lies. Paths outside the lake (a committed dataset) stay as they are.
pub const LAKE_PREFIX: &str = "lake:";

/// `path` as the lake's records write it: `lake:<relative>` when it lies under `root`.
pub fn to_lake_path(path: &str, root: &std::path::Path) -> String {
    match std::path::Path::new(path).strip_prefix(root) {
        Ok(rel) if !rel.as_os_str().is_empty() => format!("{LAKE_PREFIX}{}", rel.display()),
        _ => path.to_string(),
    }
}

/// A path from the lake's records as a path to open: `lake:<relative>` joined to `root`.
pub fn from_lake_path(path: &str, root: &std::path::Path) -> String {
    match path.strip_prefix(LAKE_PREFIX) {
        Some(rel) => root.join(rel).display().to_string(),
        None => path.to_string(),
    }
}

/// Artifacts (a step's inputs or outputs) as the lake's records write them (see [`LAKE_PREFIX`]).
pub fn artifacts_to_lake(
    artifacts: &BTreeMap<String, Artifact>,
    root: &std::path::Path,
) -> BTreeMap<String, Artifact> {
    artifacts
        .iter()
        .map(|(k, a)| (k.clone(), a.map_paths(&|p| to_lake_path(p, root))))
        .collect()
}

/// Artifacts read from the lake's records, with their paths to open under `root`.
pub fn artifacts_from_lake(
    artifacts: &BTreeMap<String, Artifact>,
    root: &std::path::Path,
) -> BTreeMap<String, Artifact> {
    artifacts
        .iter()
        .map(|(k, a)| (k.clone(), a.map_paths(&|p| from_lake_path(p, root))))
        .collect()
}

/// A JSON value (a solver's settings) with every string that is a path inside the lake written as
/// [`LAKE_PREFIX`] paths: what content hashes are taken of.
pub fn json_to_lake(value: &serde_json::Value, root: &std::path::Path) -> serde_json::Value {
    use serde_json::Value;
    match value {
        Value::String(s) => Value::String(to_lake_path(s, root)),
        Value::Array(items) => Value::Array(items.iter().map(|v| json_to_lake(v, root)).collect()),
        Value::Object(map) => Value::Object(
            map.iter()
                .map(|(k, v)| (k.clone(), json_to_lake(v, root)))
                .collect(),
        ),
        other => other.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_inside_the_lake_are_recorded_relative_and_reopened_under_any_root() {
        let root = std::path::Path::new("/data/lake");
        let model = Artifact::Model {
            path: "/data/lake/models/m1/checkpoint.json".into(),
            content_hash: "h".into(),
        };
        let outside = Artifact::Dataset {
            path: "datasets/larva-small".into(),
            content_hash: "d".into(),
        };
        let mut outputs = Outputs::new();
        outputs.insert("model".into(), model);
        outputs.insert("data".into(), outside.clone());
        let recorded = artifacts_to_lake(&outputs, root);
        assert_eq!(
            recorded["model"],
            Artifact::Model {
                path: "lake:models/m1/checkpoint.json".into(),
                content_hash: "h".into(),
            }
        );
        assert_eq!(recorded["data"], outside);
        let moved = artifacts_from_lake(&recorded, std::path::Path::new("/elsewhere/copy"));
        match &moved["model"] {
            Artifact::Model { path, .. } => {
                assert_eq!(path, "/elsewhere/copy/models/m1/checkpoint.json")
            }
            other => panic!("{other:?}"),
        }
        let config = serde_json::json!({"model": "/data/lake/models/m1", "n": 3, "list": ["/data/lakeside"]});
        assert_eq!(
            json_to_lake(&config, root),
            serde_json::json!({"model": "lake:models/m1", "n": 3, "list": ["/data/lakeside"]})
        );
    }

    #[test]
    fn input_paths_take_one_artifact_or_a_list_in_order_and_name_a_wrong_type() {
        let dataset = |path: &str| Artifact::Dataset {
            path: path.into(),
            content_hash: String::new(),
        };
        let mut inputs = Inputs::new();
        inputs.insert(many_key("data", 1), dataset("b"));
        inputs.insert(many_key("data", 0), dataset("a"));
        inputs.insert("one".into(), dataset("c"));
        assert_eq!(
            input_paths(&inputs, "data", ArtifactType::Dataset).unwrap(),
            ["a", "b"]
        );
        assert_eq!(
            input_paths(&inputs, "one", ArtifactType::Dataset).unwrap(),
            ["c"]
        );
        assert!(
            input_paths(&inputs, "none", ArtifactType::Dataset)
                .unwrap()
                .is_empty()
        );
        match input_paths(&inputs, "data", ArtifactType::Model) {
            Err(crate::StepError::Input { slot, message }) => {
                assert_eq!(slot, "data");
                assert_eq!(message, "expected a model, got dataset");
            }
            other => panic!("{other:?}"),
        }
    }
}
