//! The clone refined where the search went: the CFD rollouts of an iteration appended to the clone's dataset
//! (each gait with where it came from), and every member of the clone fine-tuned from its last checkpoint on
//! the grown dataset (warm start, the member's own training settings, a few epochs).

use std::path::{Path, PathBuf};
use wriggler_clone::checkpoint::{self, CheckpointMeta};
use wriggler_clone::train::{Batch, TrainConfig, evaluate, fine_tune};
use wriggler_dataset::store::{self, Addition, GaitEntry};
use wriggler_dataset::{Dataset, Sequence, Split};
use wriggler_lake::Lake;
use wriggler_plugin::hash::content_hash;
use wriggler_plugin::{RolloutRef, StepError};
use wriggler_swimmer::GaitParams;

/// A gait the CFD ran in an iteration.
#[derive(Clone, Debug)]
pub struct NewGait {
    /// The gait.
    pub gait: GaitParams,
    /// Its complete rollout (None when it failed).
    pub rollout: Option<RolloutRef>,
    /// Its rollout id, complete or not.
    pub rollout_id: Option<String>,
    /// Why it failed.
    pub reason: Option<String>,
    /// Where it came from (`trust-region iteration 3, proposal`).
    pub source: String,
}

/// The dataset `base` with `added` appended as training gaits (failed rollouts listed with their reason,
/// without frames), written under the lake's `datasets/` (named by its content hash) and read back checked.
/// `start_heading` is the rollouts' start heading. The sequences of the added gaits are returned too.
pub fn grow_dataset(
    lake: &Lake,
    base: &Dataset,
    added: &[NewGait],
    start_heading: f64,
) -> Result<(Dataset, Vec<Sequence>), StepError> {
    let mut additions = Vec::new();
    for g in added {
        let sequence = match &g.rollout {
            Some(r) => {
                let path = lake.mcap_path(&r.run_id, &r.rollout_id);
                let (frames, _) = wriggler_lake::mcap_rec::read_frames(&path)?;
                let (s, _) = store::sequence_from_frames(
                    0,
                    Split::Train,
                    g.gait.period(),
                    start_heading,
                    &frames,
                )
                .map_err(|e| StepError::Other(format!("{}: {e}", path.display())))?;
                Some(s)
            }
            None => None,
        };
        additions.push(Addition {
            entry: GaitEntry {
                index: 0,
                params: g.gait.clone(),
                status: if g.rollout.is_some() {
                    "complete".into()
                } else {
                    "failed".into()
                },
                reason: g.reason.clone(),
                split: g.rollout.as_ref().map(|_| Split::Train),
                rollout_id: g.rollout_id.clone(),
                run_id: g.rollout.as_ref().map(|r| r.run_id.clone()),
                frames: 0,
                source: Some(g.source.clone()),
            },
            sequence,
        });
    }
    let (manifest, all) = base
        .extended(additions)
        .map_err(|e| StepError::Other(e.to_string()))?;
    let dir = lake
        .root()
        .join("datasets")
        .join(&content_hash(&manifest)[..16]);
    store::write_replacing(&dir, &manifest, &all).map_err(|e| StepError::Other(e.to_string()))?;
    let grown = Dataset::open(&dir).map_err(|e| StepError::Other(e.to_string()))?;
    // Gait indices were assigned by `extended`: take the added sequences as read back.
    let first_new = base.manifest.gaits.len();
    let new_indices: Vec<u32> = grown.manifest.gaits[first_new..]
        .iter()
        .filter(|g| g.split.is_some())
        .map(|g| g.index)
        .collect();
    let added_sequences = grown
        .sequences
        .iter()
        .filter(|s| new_indices.contains(&s.gait))
        .cloned()
        .collect();
    Ok((grown, added_sequences))
}

/// How the clone is fine-tuned after an iteration.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FineTuneConfig {
    /// Epochs over the grown dataset's training gaits. Default 20.
    pub epochs: usize,
    /// Learning rate; default (None) the member's own training rate.
    pub learning_rate: Option<f64>,
}

impl Default for FineTuneConfig {
    fn default() -> Self {
        Self {
            epochs: 20,
            learning_rate: None,
        }
    }
}

impl FineTuneConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), wriggler_plugin::ConfigIssue> {
        if self.epochs == 0 || self.epochs > 100_000 {
            return Err(wriggler_plugin::ConfigIssue::at(
                "epochs",
                format!("must be in 1..=100000, got {}", self.epochs),
            ));
        }
        if let Some(lr) = self.learning_rate
            && !(lr.is_finite() && lr > 0.0)
        {
            return Err(wriggler_plugin::ConfigIssue::at(
                "learning_rate",
                format!("must be positive, got {lr}"),
            ));
        }
        Ok(())
    }
}

/// A fine-tuned member.
#[derive(Clone, Debug)]
pub struct Refined {
    /// Its checkpoint file.
    pub checkpoint: PathBuf,
    /// Its description (the grown dataset as its dataset).
    pub meta: CheckpointMeta,
    /// The loss (as trained) on the new gaits before and after fine-tuning.
    pub new_gaits_loss: [f64; 2],
    /// Seconds spent fine-tuning.
    pub seconds: f64,
}

/// Fine-tunes the checkpoint `parent` on `data` (the grown dataset) as `settings` say, with `seed`, into the
/// folder `dir`; `new` are the gaits added since the parent was trained, whose loss is measured before and
/// after. `stop` is the interrupt.
pub fn fine_tune_member(
    parent: &Path,
    data: &Dataset,
    new: &[Sequence],
    settings: &FineTuneConfig,
    seed: u64,
    dir: &Path,
    stop: impl Fn() -> bool,
) -> Result<Refined, String> {
    let file = checkpoint::checkpoint_file(parent);
    let (_, meta) = checkpoint::read_meta(&file).map_err(|e| e.to_string())?;
    let device = meta.training.device.device()?;
    let model = checkpoint::load(&file, device).map_err(|e| e.to_string())?;
    let config = TrainConfig {
        epochs: settings.epochs,
        learning_rate: settings
            .learning_rate
            .unwrap_or(model.meta.training.learning_rate),
        ..model.meta.training.clone()
    };
    let architecture = model.meta.architecture.clone();
    let parent_meta = model.meta.clone();
    let new_refs: Vec<&Sequence> = new.iter().collect();
    let loss_on_new = |net: &wriggler_clone::ForceNet,
                       norm: &wriggler_clone::norm::Normalisation| {
        if new_refs.is_empty() {
            return f64::NAN;
        }
        let batch = Batch::new(&new_refs, norm, device);
        evaluate(net, &batch, norm, &config.loss).0.loss
    };
    let before = loss_on_new(&model.net, &model.meta.normalisation);
    let started = std::time::Instant::now();
    let trained = fine_tune(model, data, &config, seed, |_| {}, stop)?;
    let after = loss_on_new(&trained.net, &trained.norm);
    let mut meta = CheckpointMeta::of(
        &trained,
        &architecture,
        data,
        &data.dir.display().to_string(),
        &config,
        seed,
    );
    meta.more_training = parent_meta.more_training;
    let checkpoint = checkpoint::save(dir, &meta, &trained.vs).map_err(|e| e.to_string())?;
    Ok(Refined {
        checkpoint,
        meta,
        new_gaits_loss: [before, after],
        seconds: started.elapsed().as_secs_f64(),
    })
}
