//! The `model/lstm`, `model/rnn` and `model/resnet` plugins: train a force network on a dataset, write the
//! checkpoint under the lake's `models/` folder, one row per epoch to the `training` table (flushed at
//! least every few seconds) and one row per model to the `models` table.

use crate::checkpoint::{self, CheckpointMeta, DatasetRef};
use crate::model::Architecture;
use crate::train::{EpochRow, TrainConfig, Trained, train};
use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;
use indicatif::{ProgressBar, ProgressStyle};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use wriggler_dataset::Dataset;
use wriggler_lake::BatchBuilder;
use wriggler_plugin::hash::content_hash;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, register_plugin,
};

/// Rows of the `training` table are written at least this often while a model trains.
const TRAINING_FLUSH: Duration = Duration::from_secs(5);

/// `model/lstm`.
pub struct LstmPlugin;
/// `model/rnn`.
pub struct RnnPlugin;
/// `model/resnet`.
pub struct ResnetPlugin;

/// Settings of `model/lstm` and `model/rnn`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecurrentConfig {
    /// A dataset folder, when the `dataset` input is not connected (e.g. `datasets/larva-small`).
    pub dataset: Option<String>,
    /// Layers (1-8). Default 3 (the paper's choice for the LSTM).
    pub layers: i64,
    /// Hidden units per layer. Default 128.
    pub hidden: i64,
    /// Training settings.
    pub training: TrainConfig,
}

impl Default for RecurrentConfig {
    fn default() -> Self {
        Self {
            dataset: None,
            layers: 3,
            hidden: 128,
            training: TrainConfig::default(),
        }
    }
}

/// Settings of `model/resnet`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ResnetConfig {
    /// A dataset folder, when the `dataset` input is not connected.
    pub dataset: Option<String>,
    /// Residual blocks (1-8). Default 3.
    pub layers: i64,
    /// Units per layer. Default 256.
    pub width: i64,
    /// Previous frames seen besides the current one. Default 3 (the paper's).
    pub history: i64,
    /// Training settings.
    pub training: TrainConfig,
}

impl Default for ResnetConfig {
    fn default() -> Self {
        Self {
            dataset: None,
            layers: 3,
            width: 256,
            history: 3,
            training: TrainConfig::default(),
        }
    }
}

fn slots_in() -> Vec<SlotSpec> {
    vec![
        SlotSpec::optional(
            "dataset",
            ArtifactType::Dataset,
            "the training data (or `dataset:` in the config)",
        ),
        SlotSpec::optional_many(
            MORE_TRAINING,
            ArtifactType::Dataset,
            "more training gaits: every sequence of these datasets trains (e.g. a sweep of a trained \
             surrogate over new gaits, distilling it); validation and test stay the `dataset`'s",
        ),
    ]
}

/// The input of further training datasets.
const MORE_TRAINING: &str = "more_training";

fn slots_out() -> Vec<SlotSpec> {
    vec![SlotSpec::required(
        "model",
        ArtifactType::Model,
        "the checkpoint (checkpoint.json + weights.safetensors)",
    )]
}

fn check_common(architecture: &Architecture, training: &TrainConfig) -> Result<(), ConfigIssue> {
    architecture
        .check()
        .map_err(|(field, message)| ConfigIssue::at(field, message))?;
    training
        .check()
        .map_err(|(field, message)| ConfigIssue::at(&format!("training.{field}"), message))
}

macro_rules! model_plugin {
    ($plugin:ty, $config:ty, $name:literal, $description:literal, $arch:expr) => {
        impl Plugin for $plugin {
            type Config = $config;
            const KIND: PluginKind = PluginKind::Model;
            const NAME: &'static str = $name;
            const DESCRIPTION: &'static str = $description;

            fn inputs() -> Vec<SlotSpec> {
                slots_in()
            }

            fn outputs() -> Vec<SlotSpec> {
                slots_out()
            }

            fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
                let architecture: fn(&$config) -> Architecture = $arch;
                check_common(&architecture(config), &config.training)
            }

            fn run(
                config: &Self::Config,
                inputs: &Inputs,
                ctx: &mut StepContext<'_>,
            ) -> Result<Outputs, StepError> {
                let architecture: fn(&$config) -> Architecture = $arch;
                train_step(
                    &architecture(config),
                    config.dataset.as_deref(),
                    &config.training,
                    inputs,
                    ctx,
                )
            }
        }
        register_plugin!($plugin);
    };
}

model_plugin!(
    LstmPlugin,
    RecurrentConfig,
    "lstm",
    "LSTM sequence model of the surface forces from the outline sequence (the paper's best clone)",
    |c| Architecture::Lstm {
        layers: c.layers,
        hidden: c.hidden
    }
);
model_plugin!(
    RnnPlugin,
    RecurrentConfig,
    "rnn",
    "Elman RNN sequence model of the surface forces from the outline sequence",
    |c| Architecture::Rnn {
        layers: c.layers,
        hidden: c.hidden
    }
);
model_plugin!(
    ResnetPlugin,
    ResnetConfig,
    "resnet",
    "feed-forward residual network of the surface forces from the current and previous outlines",
    |c| Architecture::Resnet {
        layers: c.layers,
        width: c.width,
        history: c.history
    }
);

/// The dataset folder from the input or the config.
pub fn dataset_path(inputs: &Inputs, config: Option<&str>) -> Result<String, StepError> {
    match (inputs.get("dataset"), config) {
        (Some(Artifact::Dataset { path, .. }), None) => Ok(path.clone()),
        (Some(Artifact::Dataset { .. }), Some(_)) => Err(StepError::Input {
            slot: "dataset".into(),
            message:
                "give the dataset as the `dataset` input or as `dataset:` in the config, not both"
                    .into(),
        }),
        (Some(other), _) => Err(StepError::Input {
            slot: "dataset".into(),
            message: format!("expected a dataset, got {}", other.ty()),
        }),
        (None, Some(path)) => Ok(path.to_string()),
        (None, None) => Err(StepError::Input {
            slot: "dataset".into(),
            message: "no dataset: connect the `dataset` input or set `dataset:` in the config"
                .into(),
        }),
    }
}

fn train_step(
    architecture: &Architecture,
    dataset: Option<&str>,
    training: &TrainConfig,
    inputs: &Inputs,
    ctx: &mut StepContext<'_>,
) -> Result<Outputs, StepError> {
    let path = dataset_path(inputs, dataset)?;
    let open = |path: &str| {
        Dataset::open(std::path::Path::new(path)).map_err(|e| StepError::Other(e.to_string()))
    };
    let data = open(&path)?;
    let more_paths = wriggler_plugin::input_paths(inputs, MORE_TRAINING, ArtifactType::Dataset)?;
    let more = more_paths
        .iter()
        .map(|p| open(p))
        .collect::<Result<Vec<_>, _>>()?;
    let bar = ctx.progress.add(ProgressBar::new(training.epochs as u64));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>12} [{bar:30}] epoch {pos}/{len} {msg} {elapsed_precise}",
        )
        .expect("valid progress template")
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("{} {}", ctx.step_id, architecture.kind()));
    let mut pending: Vec<EpochRow> = Vec::new();
    let mut last_flush = Instant::now();
    let mut flush_error = None;
    let mut files = 0usize;
    // A retried attempt of the same run trains again: its files must not collide with the earlier ones, and
    // its rows carry the attempt (UTC start time, sortable) so that readers can take the last one.
    let attempt = chrono::Utc::now().format("%Y%m%dT%H%M%S%3f").to_string();
    let lake = ctx.lake;
    let (run_id, step_id, shard) = (
        ctx.run_id.to_string(),
        ctx.step_id.to_string(),
        ctx.shard.index,
    );
    let flush = |rows: &mut Vec<EpochRow>, files: &mut usize| -> Result<(), StepError> {
        if rows.is_empty() {
            return Ok(());
        }
        let batch = training_batch(&step_id, &attempt, architecture, rows);
        lake.write_table(
            "training",
            &run_id,
            shard,
            &format!("{step_id}-{attempt}-{:05}", *files),
            &batch,
            &[],
        )?;
        *files += 1;
        rows.clear();
        Ok(())
    };
    let interrupt = ctx.interrupt;
    let trained: Trained = train(
        &data,
        &more,
        architecture,
        training,
        ctx.seed,
        |row| {
            bar.set_position(row.epoch as u64);
            bar.set_message(format!(
                "train {:.4} val {:.4}",
                row.train_loss, row.validation_loss
            ));
            pending.push(row.clone());
            if last_flush.elapsed() >= TRAINING_FLUSH {
                if let Err(e) = flush(&mut pending, &mut files) {
                    flush_error.get_or_insert(e);
                }
                last_flush = Instant::now();
            }
        },
        || interrupt.is_raised(),
    )
    .map_err(|e| StepError::Other(format!("{path}: {e}")))?;
    bar.finish_and_clear();
    flush(&mut pending, &mut files)?;
    if let Some(e) = flush_error {
        return Err(e);
    }
    if trained.interrupted {
        return Err(StepError::Interrupted);
    }
    let seconds = trained.history.last().map_or(0.0, |r| r.seconds);
    let mut meta = CheckpointMeta::of(&trained, architecture, &data, &path, training, ctx.seed);
    meta.more_training = more
        .iter()
        .zip(&more_paths)
        .map(|(d, p)| DatasetRef::of(d, p))
        .collect();
    let dir = ctx
        .lake
        .root()
        .join("models")
        .join(format!("run={}", ctx.run_id))
        .join(ctx.step_id);
    let file =
        checkpoint::save(&dir, &meta, &trained.vs).map_err(|e| StepError::Other(e.to_string()))?;
    record_model(
        &ModelRecord {
            lake: ctx.lake,
            run_id: ctx.run_id,
            shard: ctx.shard.index,
            step: ctx.step_id,
            attempt: &attempt,
            file_key: &format!("{}-{attempt}", ctx.step_id),
            parent: None,
        },
        &meta,
        seconds,
        &trained.vs.device(),
        &file,
    )?;
    let mut out = Outputs::new();
    out.insert(
        "model".into(),
        Artifact::Model {
            path: file.display().to_string(),
            content_hash: content_hash(&meta),
        },
    );
    Ok(out)
}

/// The `training` table's columns.
pub(crate) fn training_schema() -> SchemaRef {
    // No rows: the architecture only fills them.
    let any = Architecture::Lstm {
        layers: 1,
        hidden: 1,
    };
    training_batch("", "", &any, &[]).schema()
}

/// The `models` table's columns.
pub(crate) fn models_schema() -> SchemaRef {
    models_rows(&[]).schema()
}

/// The `training` table's rows for `rows` of one attempt at training step `step`.
fn training_batch(
    step: &str,
    attempt: &str,
    architecture: &Architecture,
    rows: &[EpochRow],
) -> RecordBatch {
    let n = rows.len();
    let each = |value: String| std::iter::repeat_n(value, n);
    BatchBuilder::new()
        .text_required("step", each(step.to_string()))
        .text_required("attempt", each(attempt.to_string()))
        .text_required("model", each(architecture.to_string()))
        .text_required("kind", each(architecture.kind().to_string()))
        .int("layers", std::iter::repeat_n(architecture.layers(), n))
        .int("width", std::iter::repeat_n(architecture.width(), n))
        .uint("epoch", rows.iter().map(|r| r.epoch as u64))
        .float_required("train_loss", rows.iter().map(|r| r.train_loss))
        .float_required("validation_loss", rows.iter().map(|r| r.validation_loss))
        .float_required("test_loss", rows.iter().map(|r| r.test_loss))
        .float_required("seconds", rows.iter().map(|r| r.seconds))
        .build()
        .expect("columns of one length")
}

/// Where a row of the `models` table goes and what it is derived from.
pub struct ModelRecord<'a> {
    /// The lake.
    pub lake: &'a wriggler_lake::Lake,
    /// The run.
    pub run_id: &'a str,
    /// The run's shard.
    pub shard: u32,
    /// The step that saved the checkpoint.
    pub step: &'a str,
    /// The attempt at the step (UTC start time).
    pub attempt: &'a str,
    /// Name of the table file within the run (unique per checkpoint).
    pub file_key: &'a str,
    /// The checkpoint this one was fine-tuned from, if it was.
    pub parent: Option<&'a str>,
}

/// Writes the `models` row of the checkpoint `file` (described by `meta`, trained in `seconds` on `device`).
pub fn record_model(
    record: &ModelRecord<'_>,
    meta: &CheckpointMeta,
    seconds: f64,
    device: &tch::Device,
    file: &std::path::Path,
) -> Result<(), StepError> {
    let batch = models_batch(
        record.step,
        record.attempt,
        meta,
        seconds,
        device,
        file,
        record.parent,
    );
    record.lake.write_table(
        "models",
        record.run_id,
        record.shard,
        record.file_key,
        &batch,
        &[],
    )?;
    Ok(())
}

/// The `models` table's row for the checkpoint `file` that attempt `attempt` at step `step` saved.
fn models_batch(
    step: &str,
    attempt: &str,
    meta: &CheckpointMeta,
    seconds: f64,
    device: &tch::Device,
    file: &std::path::Path,
    parent: Option<&str>,
) -> RecordBatch {
    models_rows(&[ModelRow {
        step,
        attempt,
        meta,
        seconds,
        device: format!("{device:?}"),
        checkpoint: file.display().to_string(),
        parent,
    }])
}

/// One row of the `models` table.
struct ModelRow<'a> {
    step: &'a str,
    attempt: &'a str,
    meta: &'a CheckpointMeta,
    seconds: f64,
    device: String,
    checkpoint: String,
    parent: Option<&'a str>,
}

fn models_rows(rows: &[ModelRow<'_>]) -> RecordBatch {
    let test = |f: fn(&ModelRow<'_>) -> f64| rows.iter().map(f).collect::<Vec<_>>();
    BatchBuilder::new()
        .text_required("step", rows.iter().map(|r| r.step))
        .text_required("attempt", rows.iter().map(|r| r.attempt))
        .text_required(
            "model",
            rows.iter().map(|r| r.meta.architecture.to_string()),
        )
        .text_required("kind", rows.iter().map(|r| r.meta.architecture.kind()))
        .int("layers", rows.iter().map(|r| r.meta.architecture.layers()))
        .int("width", rows.iter().map(|r| r.meta.architecture.width()))
        .int(
            "history",
            rows.iter().map(|r| match r.meta.architecture {
                Architecture::Resnet { history, .. } => history,
                _ => 0,
            }),
        )
        .int("parameters", rows.iter().map(|r| r.meta.parameters))
        .uint("epochs", rows.iter().map(|r| r.meta.epochs as u64))
        .uint("best_epoch", rows.iter().map(|r| r.meta.best_epoch as u64))
        .float_required("test_loss", test(|r| r.meta.test.loss))
        .float_required("test_mse", test(|r| r.meta.test.mse))
        .float_required("test_mse_physical", test(|r| r.meta.test.mse_physical))
        .float_required("cosine_similarity", test(|r| r.meta.test.cosine_similarity))
        .float_required(
            "net_force_relative_error",
            test(|r| r.meta.test.net_force_relative_error),
        )
        .float_required(
            "torque_relative_error",
            test(|r| r.meta.test.torque_relative_error),
        )
        .float_required("train_seconds", rows.iter().map(|r| r.seconds))
        .text_required("device", rows.iter().map(|r| r.device.as_str()))
        .text_required(
            "dataset_hash",
            rows.iter().map(|r| r.meta.dataset.content_hash.as_str()),
        )
        .text_required("checkpoint", rows.iter().map(|r| r.checkpoint.as_str()))
        .text("parent", rows.iter().map(|r| r.parent))
        .build()
        .expect("columns of one length")
}
