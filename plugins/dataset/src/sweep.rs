//! `dataset/cfd-sweep`: gaits sampled around a centre gait, run through any solver in parallel (one rollout
//! per worker, each recorded in the lake like any solver step and reused from it when identical), and
//! assembled into a dataset folder (see [`crate::store`]).

use crate::sampling::SamplingConfig;
use crate::split::SplitConfig;
use crate::store::{self, FORMAT, FORMAT_VERSION, GaitEntry, Manifest, Sequence};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::PathBuf;
use wriggler_plugin::hash::content_hash;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    RolloutPlan, SlotSpec, SolverSpec, StartPose, StepContext, StepError, input_gait,
    record_rollout, register_plugin,
};

/// `dataset/cfd-sweep`.
pub struct CfdSweep;

/// Settings of `dataset/cfd-sweep`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CfdSweepConfig {
    /// Where the gaits lie around the centre (the `gait` input, or the larva gait).
    pub sampling: SamplingConfig,
    /// How the usable gaits are split.
    pub split: SplitConfig,
    /// The solver that produces the forces. Default `solver/ib-lbm` with its defaults.
    pub solver: SolverSpec,
    /// Rollout length in gait cycles, from rest. Default 2.
    pub cycles: f64,
    /// Rollouts run at once; 0 = one per core. Default 0.
    pub parallel: usize,
    /// Folder to write the dataset to (replacing a dataset there), relative to the working directory.
    /// Default: `datasets/<hash>` inside the lake.
    pub output: Option<String>,
}

impl Default for CfdSweepConfig {
    fn default() -> Self {
        Self {
            sampling: SamplingConfig::default(),
            split: SplitConfig::default(),
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            cycles: 2.0,
            parallel: 0,
            output: None,
        }
    }
}

impl Plugin for CfdSweep {
    type Config = CfdSweepConfig;
    const KIND: PluginKind = PluginKind::Dataset;
    const NAME: &'static str = "cfd-sweep";
    const DESCRIPTION: &'static str = "gaits sampled around a centre gait, run through a solver in parallel, assembled into a force dataset";
    const SHARDS_UNITS: bool = true;

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "the centre gait (default: the larva gait)",
            ),
            SlotSpec::optional_many(
                "model",
                ArtifactType::Model,
                "a trained model (or several: an ensemble) for a solver/surrogate in `solver` without a \
                 `model:` path (a dataset of the surrogate's forces, e.g. to distil an ensemble)",
            ),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "dataset",
            ArtifactType::Dataset,
            "the dataset folder (manifest.json, frames.parquet)",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.sampling.check().map_err(|i| i.under("sampling"))?;
        config.split.check().map_err(|i| i.under("split"))?;
        config.solver.checked().map_err(|i| i.under("solver"))?;
        if !(config.cycles.is_finite() && config.cycles > 0.0 && config.cycles <= 1000.0) {
            return Err(ConfigIssue::at(
                "cycles",
                format!("must be in (0, 1000], got {}", config.cycles),
            ));
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let centre = input_gait(inputs)?;
        let solver = config.solver.bound("solver", inputs)?;
        wriggler_plugin::check_input_used(inputs, "model", &[("solver", &solver)])?;
        let gaits = config.sampling.sample(&centre, ctx.seed);
        let plan = RolloutPlan {
            cycles: config.cycles,
            start: StartPose::default(),
        };
        // A shard run takes its share of the gaits; the whole run after it finds them in the rollout cache.
        let owned = ctx.owned_units(gaits.len());
        let pool = wriggler_plugin::rollout_pool(config.parallel)?;
        let overall = ctx.progress.add(ProgressBar::new(owned.len() as u64));
        overall.set_style(
            ProgressStyle::with_template(
                "{prefix:>12} [{bar:30}] {pos}/{len} gaits {elapsed_precise} eta {eta}",
            )
            .expect("valid progress template")
            .progress_chars("=> "),
        );
        overall.set_prefix(format!("{} gaits", ctx.step_id));
        let target = RecordTarget::of(ctx);
        let outcomes: Vec<Result<wriggler_plugin::RolloutRef, StepError>> = pool.install(|| {
            owned
                .par_iter()
                .map(|&unit| {
                    let result = record_rollout(
                        &target,
                        solver.uses(),
                        solver.config(),
                        || solver.build(),
                        &gaits[unit],
                        &plan,
                    );
                    overall.inc(1);
                    result
                })
                .collect()
        });
        overall.finish_and_clear();
        if ctx.interrupt.is_raised() {
            return Err(StepError::Interrupted);
        }
        if ctx.unit_shard.is_some() {
            // Failed rollouts are in the lake as failed; the whole run retries them, as a rerun would.
            return match outcomes.into_iter().find_map(Result::err) {
                Some(StepError::RolloutFailed { .. }) | None => Ok(Outputs::new()),
                Some(other) => Err(other),
            };
        }

        let mut entries = Vec::new();
        let mut usable = Vec::new();
        for (index, (gait, outcome)) in gaits.iter().zip(outcomes).enumerate() {
            let mut entry = GaitEntry {
                index: index as u32,
                params: gait.clone(),
                status: "complete".into(),
                reason: None,
                split: None,
                rollout_id: None,
                run_id: None,
                frames: 0,
                source: None,
            };
            match outcome {
                Ok(rollout) => {
                    entry.rollout_id = Some(rollout.rollout_id.clone());
                    entry.run_id = Some(rollout.run_id.clone());
                    usable.push(entries.len());
                }
                Err(StepError::RolloutFailed { rollout_id, source }) => {
                    entry.status = "failed".into();
                    entry.reason = Some(source.to_string());
                    entry.rollout_id = Some(rollout_id);
                }
                Err(StepError::Interrupted) => return Err(StepError::Interrupted),
                Err(other) => return Err(other),
            }
            entries.push(entry);
        }
        let splits = config
            .split
            .assign(usable.len(), ctx.seed.wrapping_add(SPLIT_SEED_OFFSET))
            .map_err(|e| {
                StepError::Other(format!(
                    "{} of {} sampled gaits ran: {e}",
                    usable.len(),
                    gaits.len()
                ))
            })?;

        let mut sequences: Vec<Sequence> = Vec::new();
        let mut corrections = Vec::new();
        let mut net = Vec::new();
        let mut intervals = Vec::new();
        for (&i, split) in usable.iter().zip(splits) {
            let entry = &mut entries[i];
            let (run_id, rollout_id) = (
                entry.run_id.clone().unwrap(),
                entry.rollout_id.clone().unwrap(),
            );
            let path = ctx.lake.mcap_path(&run_id, &rollout_id);
            let (frames, _) = wriggler_lake::mcap_rec::read_frames(&path)?;
            let (seq, c) = store::sequence_from_frames(
                entry.index,
                split,
                entry.params.period(),
                plan.start.heading,
                &frames,
            )
            .map_err(|e| StepError::Other(format!("{}: {e}", path.display())))?;
            if seq.len() < 2 {
                return Err(StepError::Other(format!(
                    "{}: {} frames, need at least 2",
                    path.display(),
                    seq.len()
                )));
            }
            intervals.push(seq.frame_interval() / seq.period);
            corrections.extend(c);
            net.extend(seq.load.iter().map(|l| l[0].hypot(l[1])));
            entry.split = Some(split);
            entry.frames = seq.len() as u32;
            sequences.push(seq);
        }
        let points = sequences
            .first()
            .map(|s| s.outline.len() / s.len() / 2)
            .unwrap_or(0);
        if let Some(bad) = sequences
            .iter()
            .find(|s| s.outline.len() != s.len() * 2 * points)
        {
            return Err(StepError::Other(format!(
                "gait {} has {} outline points per frame, gait {} has {points}",
                bad.gait,
                bad.outline.len() / bad.len() / 2,
                sequences[0].gait
            )));
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
        let manifest = Manifest {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            created_at: chrono::Utc::now().to_rfc3339(),
            centre,
            sampling: serde_json::to_value(&config.sampling).expect("serialisable"),
            split: config.split.clone(),
            seed: ctx.seed,
            solver_config_hash: content_hash(&solver),
            solver,
            cycles: config.cycles,
            points: points as u32,
            frames_per_cycle: intervals.len() as f64 / intervals.iter().sum::<f64>(),
            force_target: "solver forces on the outline points (interval means for solver/ib-lbm) plus the \
                           smallest rigid-mode field that makes them sum to the net force and torque that moved the body"
                .into(),
            interior_load_ratio: rms(&corrections) / rms(&net).max(f64::MIN_POSITIVE),
            gaits: entries,
        };
        let dir = match &config.output {
            Some(path) => PathBuf::from(path),
            None => ctx
                .lake
                .root()
                .join("datasets")
                .join(&content_hash(&manifest)[..16]),
        };
        store::write_replacing(&dir, &manifest, &sequences)
            .map_err(|e| StepError::Other(e.to_string()))?;
        let mut out = Outputs::new();
        out.insert(
            "dataset".into(),
            Artifact::Dataset {
                path: dir.display().to_string(),
                content_hash: content_hash(&manifest),
            },
        );
        Ok(out)
    }
}

register_plugin!(CfdSweep);

/// Added to the step seed for the split, so that the split does not reuse the sampling's random stream.
const SPLIT_SEED_OFFSET: u64 = 0x9e37_79b9_7f4a_7c15;
