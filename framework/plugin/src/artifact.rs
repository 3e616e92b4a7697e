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

#[cfg(test)]
mod tests {
    use super::*;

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
