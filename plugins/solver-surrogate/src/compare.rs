//! `analysis/clone-vs-cfd`: the surrogate against the CFD on gaits the model never saw (its dataset's test
//! split, or every gait of another dataset of its body and frame interval, such as a fresh sweep with
//! another seed): displacement per cycle and heading after 1 and after `cycles` cycles, from the two rollouts'
//! frames in the lake, and the wall time of one CFD rollout and one surrogate rollout of the same gait, run
//! side by side in this step. Beside each gait's displacements it gives the floor under them: the
//! surrogate's stepping fed the CFD's own recorded forces ([`crate::RecordedForces`]), whose error is the
//! time discretisation at the dataset's frame interval, which no clone can go below. Writes a Markdown
//! report and the `surrogate_accuracy` table.

use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::time::Instant;
use wriggler_dataset::{Dataset, Split};
use wriggler_lake::{BatchBuilder, Frame};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    RolloutPlan, RolloutRef, SlotSpec, SolverError, SolverSpec, StartPose, StepContext, StepError,
    record_rollout, register_plugin,
};
use wriggler_swimmer::{GaitParams, Kinematics};

use crate::speed::{bare_rollout_seconds, median, rollout_into};

wriggler_lake::register_table!(
    "surrogate_accuracy",
    "one row per compared quantity of analysis/clone-vs-cfd: gait, quantity, cycles, CFD and surrogate values, error and its unit (relative or rad), within tolerance, both wall times",
    schema = accuracy_schema,
    added_columns = ["error_unit"]
);

/// `analysis/clone-vs-cfd`.
pub struct CloneVsCfd;

/// Settings of `analysis/clone-vs-cfd`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CloneVsCfdConfig {
    /// Rollout length (cycles); displacement and heading are compared after cycle 1 and after this one.
    /// Default 3.
    pub cycles: u32,
    /// The held-out split whose gaits are compared. Default `test`.
    pub split: Split,
    /// Acceptance: relative error of the displacement per cycle (the issue's target, 5%). Default 0.05.
    pub tolerance: f64,
    /// The CFD to compare against. Default: the solver and settings that made the model's dataset.
    pub cfd: Option<SolverSpec>,
    /// Side-by-side repetitions of the wall-time measurement (each: both solvers recorded, then both bare);
    /// the report gives the median of each. Default 3.
    pub timing_repeats: u32,
}

impl Default for CloneVsCfdConfig {
    fn default() -> Self {
        Self {
            cycles: 3,
            split: Split::Test,
            tolerance: 0.05,
            cfd: None,
            timing_repeats: 3,
        }
    }
}

/// One compared quantity of one gait.
#[derive(Clone, Debug, PartialEq)]
pub struct AccuracyRow {
    /// Gait index in the dataset.
    pub gait: u32,
    /// What is compared.
    pub quantity: String,
    /// After this many cycles.
    pub cycles: u32,
    /// CFD value.
    pub cfd: f64,
    /// Surrogate value.
    pub surrogate: f64,
    /// |surrogate - cfd| / |cfd| (displacements), or the absolute difference (angles, rad).
    pub error: f64,
    /// Whether the error is within the tolerance (displacements only).
    pub within: Option<bool>,
}

impl AccuracyRow {
    /// The unit of [`AccuracyRow::error`]: `relative` for displacements (a fraction of the CFD's), `rad` for
    /// angles.
    pub fn error_unit(&self) -> &'static str {
        if self.within.is_some() {
            wriggler_lake::RELATIVE_ERROR
        } else {
            "rad"
        }
    }
}

/// The quantity of the displacement rows.
pub const DISPLACEMENT: &str = "displacement in the cycle (m)";
/// The quantity of the floor's displacement rows: `surrogate` is the displacement of the surrogate's
/// stepping fed the CFD's recorded forces.
pub const REPLAYED_DISPLACEMENT: &str = "displacement in the cycle, CFD forces replayed (m)";

/// The COM position and heading at `time`: cubic Hermite interpolation between the two frames around it,
/// from their positions and velocities (headings and heading rates); up to one frame interval after the last
/// frame, the last two frames' cubic carried on (a rollout of whole lattice steps per frame can end just
/// short of its last cycle); the first or last frame's pose further out. Two rollouts' frames fall at different times (the CFD records a whole number of lattice
/// steps per frame, so its frame interval differs from gait to gait by up to half a percent of the period
/// over the frames per cycle), and the body's velocity swings through several times its mean within a cycle:
/// the pose of the nearest frame would put half a frame's swing into each cycle's displacement.
fn pose_at(frames: &[Frame], time: f64) -> Option<([f64; 2], f64)> {
    let after = frames.partition_point(|f| f.time < time);
    let (a, b) = match (after.checked_sub(1).map(|i| &frames[i]), frames.get(after)) {
        (Some(a), Some(b)) if b.time > a.time => (a, b),
        (Some(b), None) if after >= 2 => {
            let a = &frames[after - 2];
            if b.time <= a.time || time > b.time + (b.time - a.time) {
                return Some(([b.x, b.y], b.heading));
            }
            (a, b)
        }
        (_, Some(f)) | (Some(f), None) => return Some(([f.x, f.y], f.heading)),
        (None, None) => return None,
    };
    let h = b.time - a.time;
    let s = (time - a.time) / h;
    let (s2, s3) = (s * s, s * s * s);
    let hermite = |p0: f64, v0: f64, p1: f64, v1: f64| {
        (2.0 * s3 - 3.0 * s2 + 1.0) * p0
            + (s3 - 2.0 * s2 + s) * h * v0
            + (3.0 * s2 - 2.0 * s3) * p1
            + (s3 - s2) * h * v1
    };
    Some((
        [hermite(a.x, a.vx, b.x, b.vx), hermite(a.y, a.vy, b.y, b.vy)],
        hermite(a.heading, a.heading_rate, b.heading, b.heading_rate),
    ))
}

fn wrap(angle: f64) -> f64 {
    (angle + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The floor's rows: the displacement rows of [`compare`] of the CFD and the surrogate's stepping fed the
/// CFD's forces (`replayed`), named [`REPLAYED_DISPLACEMENT`].
pub fn floor(
    gait: u32,
    period: f64,
    cycles: u32,
    tolerance: f64,
    cfd: &[Frame],
    replayed: &[Frame],
) -> Vec<AccuracyRow> {
    cycle_ends(period, cycles, cfd, replayed)
        .map(|ends| ends.displacement_row(gait, REPLAYED_DISPLACEMENT, tolerance))
        .collect()
}

/// Both rollouts' displacements over cycle `k` and their headings at its end.
struct CycleEnds {
    k: u32,
    cfd_displacement: [f64; 2],
    surrogate_displacement: [f64; 2],
    cfd_heading: f64,
    surrogate_heading: f64,
}

impl CycleEnds {
    fn displacement_row(&self, gait: u32, quantity: &str, tolerance: f64) -> AccuracyRow {
        let length = |d: [f64; 2]| d[0].hypot(d[1]);
        let (lc, ls) = (
            length(self.cfd_displacement),
            length(self.surrogate_displacement),
        );
        let error = (ls - lc).abs() / lc.max(f64::MIN_POSITIVE);
        AccuracyRow {
            gait,
            quantity: quantity.into(),
            cycles: self.k,
            cfd: lc,
            surrogate: ls,
            error,
            within: Some(error <= tolerance),
        }
    }
}

/// [`CycleEnds`] after cycle 1 and after cycle `cycles`, where both rollouts reach them.
fn cycle_ends<'a>(
    period: f64,
    cycles: u32,
    cfd: &'a [Frame],
    surrogate: &'a [Frame],
) -> impl Iterator<Item = CycleEnds> + 'a {
    let checkpoints: Vec<u32> = if cycles > 1 { vec![1, cycles] } else { vec![1] };
    checkpoints.into_iter().filter_map(move |k| {
        let (c0, _) = pose_at(cfd, (k - 1) as f64 * period)?;
        let (c1, cfd_heading) = pose_at(cfd, k as f64 * period)?;
        let (s0, _) = pose_at(surrogate, (k - 1) as f64 * period)?;
        let (s1, surrogate_heading) = pose_at(surrogate, k as f64 * period)?;
        Some(CycleEnds {
            k,
            cfd_displacement: [c1[0] - c0[0], c1[1] - c0[1]],
            surrogate_displacement: [s1[0] - s0[0], s1[1] - s0[1]],
            cfd_heading,
            surrogate_heading,
        })
    })
}

/// Displacement-per-cycle and heading comparisons of two rollouts of one gait.
pub fn compare(
    gait: u32,
    period: f64,
    cycles: u32,
    tolerance: f64,
    cfd: &[Frame],
    surrogate: &[Frame],
) -> Vec<AccuracyRow> {
    let direction = |d: [f64; 2]| d[1].atan2(d[0]);
    let angle_row = |k: u32, quantity: &str, cfd: f64, surrogate: f64| AccuracyRow {
        gait,
        quantity: quantity.into(),
        cycles: k,
        cfd,
        surrogate,
        error: wrap(surrogate - cfd).abs(),
        within: None,
    };
    cycle_ends(period, cycles, cfd, surrogate)
        .flat_map(|ends| {
            [
                ends.displacement_row(gait, DISPLACEMENT, tolerance),
                angle_row(
                    ends.k,
                    "direction of the cycle's displacement (rad)",
                    direction(ends.cfd_displacement),
                    direction(ends.surrogate_displacement),
                ),
                angle_row(
                    ends.k,
                    "heading at the end of the cycle (rad)",
                    ends.cfd_heading,
                    ends.surrogate_heading,
                ),
            ]
        })
        .collect()
}

impl Plugin for CloneVsCfd {
    type Config = CloneVsCfdConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "clone-vs-cfd";
    const DESCRIPTION: &'static str = "surrogate vs CFD on held-out gaits: displacement per cycle, heading, and wall-time speed-up";

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::many(
                "model",
                ArtifactType::Model,
                "the trained clone, or several of one body (an ensemble: their forces averaged each frame)",
            ),
            SlotSpec::optional(
                "dataset",
                ArtifactType::Dataset,
                "gaits to compare on instead of the model's own held-out split (e.g. a fresh sweep with another \
                 seed): every usable gait of it, which must be of the model's body and frame interval; the \
                 model's own dataset here means its `split` as without the input",
            ),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown report",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if config.cycles == 0 || config.cycles > 100 {
            return Err(ConfigIssue::at(
                "cycles",
                format!("must be in 1..=100, got {}", config.cycles),
            ));
        }
        if !(config.tolerance.is_finite() && config.tolerance > 0.0) {
            return Err(ConfigIssue::at("tolerance", "must be positive"));
        }
        if config.timing_repeats == 0 || config.timing_repeats > 100 {
            return Err(ConfigIssue::at(
                "timing_repeats",
                format!("must be in 1..=100, got {}", config.timing_repeats),
            ));
        }
        if let Some(cfd) = &config.cfd {
            cfd.checked().map_err(|i| i.under("cfd"))?;
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let models = crate::model_paths(inputs, "model")?;
        let Some((path, ensemble)) = models.split_first() else {
            return Err(StepError::Input {
                slot: "model".into(),
                message: "expected a model".into(),
            });
        };
        let (_, meta) = wriggler_clone::checkpoint::read_meta(std::path::Path::new(path))
            .map_err(|e| StepError::Other(e.to_string()))?;
        let dataset_path = match inputs.get("dataset") {
            Some(Artifact::Dataset { path, .. }) => path.clone(),
            Some(other) => {
                return Err(StepError::Input {
                    slot: "dataset".into(),
                    message: format!("expected a dataset, got {}", other.ty()),
                });
            }
            None => meta.dataset.path.clone(),
        };
        let data = Dataset::open(std::path::Path::new(&dataset_path))
            .map_err(|e| StepError::Other(e.to_string()))?;
        // The model's own dataset: its held-out split. Another: all of it, if the model can answer for it.
        let own = data.content_hash == meta.dataset.content_hash;
        let compared: Option<Split> = if own {
            members_share_the_dataset(&meta, ensemble, config.split)?;
            Some(config.split)
        } else {
            same_body_and_interval(&meta, path, &data)?;
            None
        };
        let in_comparison =
            |split: Option<Split>| split.is_some() && (compared.is_none() || split == compared);
        let gaits: Vec<(u32, GaitParams)> = data
            .manifest
            .gaits
            .iter()
            .filter(|g| in_comparison(g.split))
            .map(|g| (g.index, g.params.clone()))
            .collect();
        if gaits.is_empty() {
            return Err(StepError::Other(format!(
                "{}: {} no usable gait",
                data.dir.display(),
                compared.map_or("has".to_string(), |s| format!("the {s} split has"))
            )));
        }
        let cfd = match &config.cfd {
            Some(spec) => spec.checked().map_err(StepError::Config)?,
            None => data.manifest.solver.clone(),
        };
        let surrogate = SolverSpec::new(
            "solver/surrogate",
            serde_json::json!({"model": path, "ensemble": ensemble}),
        )
        .checked()
        .map_err(StepError::Config)?;
        let plan = RolloutPlan {
            cycles: config.cycles as f64,
            start: StartPose::default(),
        };
        let target = RecordTarget::of(ctx);
        let frames_of =
            |r: &RolloutRef| -> Result<Vec<Frame>, StepError> {
                Ok(wriggler_lake::mcap_rec::read_frames(
                    &ctx.lake.mcap_path(&r.run_id, &r.rollout_id),
                )?
                .0)
            };
        let run = |spec: &SolverSpec,
                   gait: &GaitParams,
                   force: bool|
         -> Result<(RolloutRef, f64), StepError> {
            let started = Instant::now();
            let target = RecordTarget { force, ..target };
            let r = record_rollout(
                &target,
                spec.uses(),
                spec.config(),
                || spec.build(),
                gait,
                &plan,
            )?;
            Ok((r, started.elapsed().as_secs_f64()))
        };

        // Speed: one gait through both, fresh, one after the other; recorded to the lake, and the solvers
        // alone (frames dropped); each repeated, the medians reported.
        let bare =
            |spec: &SolverSpec| bare_rollout_seconds(spec, &gaits[0].1, &plan, ctx.interrupt);
        let mut samples = Vec::new();
        for _ in 0..config.timing_repeats {
            let (_, cfd_wall) = run(&cfd, &gaits[0].1, true)?;
            let (_, surrogate_wall) = run(&surrogate, &gaits[0].1, true)?;
            samples.push([cfd_wall, surrogate_wall, bare(&cfd)?, bare(&surrogate)?]);
        }
        let median = |i: usize| median(&samples.iter().map(|s| s[i]).collect::<Vec<_>>());
        let timing = Timing {
            cfd_wall: median(0),
            surrogate_wall: median(1),
            cfd_bare: median(2),
            surrogate_bare: median(3),
            repeats: config.timing_repeats,
        };

        // The floor needs the dataset's own CFD rollouts, as long as the comparison's.
        let replay = (config.cfd.is_none() && data.manifest.cycles >= config.cycles as f64)
            .then(|| -> Result<_, StepError> {
                let body = crate::dataset_body(data.manifest.solver.config(), &data.dir)?;
                let sequences: std::collections::HashMap<u32, &wriggler_dataset::Sequence> = data
                    .sequences
                    .iter()
                    .filter(|s| in_comparison(Some(s.split)))
                    .map(|s| (s.gait, s))
                    .collect();
                Ok((
                    Kinematics::new(&body).map_err(SolverError::from)?,
                    sequences,
                ))
            })
            .transpose()?;
        let mut rows = Vec::new();
        for (index, gait) in &gaits {
            let (c, _) = run(&cfd, gait, false)?;
            let (s, _) = run(&surrogate, gait, false)?;
            let cfd_frames = frames_of(&c)?;
            rows.extend(compare(
                *index,
                gait.period(),
                config.cycles,
                config.tolerance,
                &cfd_frames,
                &frames_of(&s)?,
            ));
            if let Some((kinematics, sequences)) = &replay
                && let Some(sequence) = sequences.get(index)
            {
                // At the rollout's own frame interval: the recorded forces are means over its intervals.
                let mut solver = crate::SurrogateSolver::with_model(
                    kinematics.clone(),
                    sequence.frames_per_cycle(),
                    Box::new(crate::RecordedForces::of(
                        sequence,
                        data.manifest.points as usize,
                    )),
                );
                let mut replayed: Vec<Frame> = Vec::new();
                rollout_into(&mut solver, gait, &plan, &mut replayed, ctx.interrupt)?;
                rows.extend(floor(
                    *index,
                    gait.period(),
                    config.cycles,
                    config.tolerance,
                    &cfd_frames,
                    &replayed,
                ));
            }
        }
        let clone = match ensemble.len() {
            0 => meta.architecture.to_string(),
            n => format!(
                "ensemble of {} clones, the first {}",
                n + 1,
                meta.architecture
            ),
        };
        let md = markdown(config, &clone, cfd.uses(), &rows, &timing, &gaits);
        let report = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        ctx.lake.write_table(
            "surrogate_accuracy",
            ctx.run_id,
            ctx.shard.index,
            ctx.step_id,
            &batch(ctx.step_id, &rows, &timing),
            &[],
        )?;
        eprintln!("{}", md);
        Ok(Artifact::report_outputs(&report))
    }
}

register_plugin!(CloneVsCfd);

/// Whether the model `meta` (at `path`) can answer for the gaits of `data`: the same body as its own
/// dataset's, and the same frame interval (the clone steps at its dataset's rate); an input error at
/// `dataset` otherwise.
fn same_body_and_interval(
    meta: &wriggler_clone::CheckpointMeta,
    path: &str,
    data: &Dataset,
) -> Result<(), StepError> {
    let here = data.dir.join(wriggler_dataset::store::MANIFEST);
    let model_body = crate::dataset_body(meta.dataset.solver.config(), std::path::Path::new(path))?;
    let body = crate::dataset_body(data.manifest.solver.config(), &here)?;
    let problem = if body != model_body {
        Some(format!(
            "{}: another body than the model {path} was trained on",
            here.display()
        ))
    } else if (data.manifest.frames_per_cycle / meta.dataset.frames_per_cycle - 1.0).abs()
        > wriggler_dataset::store::FRAME_RATE_TOLERANCE
    {
        Some(format!(
            "{}: {:.3} frames per cycle, the model {path} steps {:.3} (its dataset's)",
            here.display(),
            data.manifest.frames_per_cycle,
            meta.dataset.frames_per_cycle
        ))
    } else {
        None
    };
    match problem {
        Some(message) => Err(StepError::Input {
            slot: "dataset".into(),
            message,
        }),
        None => Ok(()),
    }
}

/// Whether every checkpoint in `members` was trained on the dataset of `first` (the first model's): the
/// gaits compared are that dataset's `split`, and a member trained on another dataset may have trained on them.
fn members_share_the_dataset(
    first: &wriggler_clone::checkpoint::CheckpointMeta,
    members: &[String],
    split: Split,
) -> Result<(), StepError> {
    for member in members {
        let (file, other) = wriggler_clone::checkpoint::read_meta(std::path::Path::new(member))
            .map_err(|e| StepError::Other(e.to_string()))?;
        if other.dataset.content_hash != first.dataset.content_hash {
            return Err(StepError::Input {
                slot: "model".into(),
                message: format!(
                    "{}: trained on the dataset {}, not on the first model's {}; the comparison runs on the \
                     first model's {split} split, which another dataset may have trained on",
                    file.display(),
                    other.dataset.path,
                    first.dataset.path,
                ),
            });
        }
    }
    Ok(())
}

/// Wall times (s) of one rollout of the same gait by each solver.
struct Timing {
    cfd_wall: f64,
    surrogate_wall: f64,
    cfd_bare: f64,
    surrogate_bare: f64,
    repeats: u32,
}

fn markdown(
    config: &CloneVsCfdConfig,
    model: &str,
    cfd: &str,
    rows: &[AccuracyRow],
    timing: &Timing,
    gaits: &[(u32, GaitParams)],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Surrogate ({model}) vs {cfd}\n");
    let _ = writeln!(
        md,
        "{} gaits of the {} split, {} cycles from rest. Tolerance on the displacement per cycle: {:.0}%.\n",
        gaits.len(),
        config.split,
        config.cycles,
        100.0 * config.tolerance
    );
    let _ = writeln!(
        md,
        "| gait | after cycle | quantity | CFD | surrogate | error |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    for r in rows {
        let error = wriggler_lake::format_error(r.error, r.error_unit());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.5} | {:.5} | {} |",
            r.gait, r.cycles, r.quantity, r.cfd, r.surrogate, error
        );
    }
    let errors = |quantity: &str, k: u32| -> Vec<&AccuracyRow> {
        rows.iter()
            .filter(|r| r.quantity == quantity && r.cycles == k)
            .collect()
    };
    let mean_max = |at: &[&AccuracyRow]| {
        let mean = at.iter().map(|r| r.error).sum::<f64>() / at.len() as f64;
        let max = at.iter().map(|r| r.error).fold(0.0, f64::max);
        (100.0 * mean, 100.0 * max)
    };
    for k in [1, config.cycles] {
        let at = errors(DISPLACEMENT, k);
        if at.is_empty() {
            continue;
        }
        let within = at.iter().filter(|r| r.within == Some(true)).count();
        let (mean, max) = mean_max(&at);
        let _ = write!(
            md,
            "\nCycle {k}: displacement error mean {mean:.1}%, max {max:.1}%; {within} of {} gaits within {:.0}%.",
            at.len(),
            100.0 * config.tolerance
        );
        let floor = errors(REPLAYED_DISPLACEMENT, k);
        if !floor.is_empty() {
            let (mean, max) = mean_max(&floor);
            let _ = write!(
                md,
                " Floor (the surrogate's stepping fed the CFD's own forces): mean {mean:.1}%, max {max:.1}%."
            );
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(
        md,
        "\nWall time of one {}-cycle rollout of gait {}, run side by side (median of {}): recorded to the lake, \
         CFD {:.2} s, surrogate {:.4} s, speed-up {:.0}x; the solvers alone (frames dropped), CFD {:.2} s, \
         surrogate {:.4} s, speed-up {:.0}x.",
        config.cycles,
        gaits[0].0,
        timing.repeats,
        timing.cfd_wall,
        timing.surrogate_wall,
        timing.cfd_wall / timing.surrogate_wall,
        timing.cfd_bare,
        timing.surrogate_bare,
        timing.cfd_bare / timing.surrogate_bare,
    );
    md
}

/// The `surrogate_accuracy` table's columns.
fn accuracy_schema() -> SchemaRef {
    let no_time = Timing {
        cfd_wall: 0.0,
        surrogate_wall: 0.0,
        cfd_bare: 0.0,
        surrogate_bare: 0.0,
        repeats: 0,
    };
    batch("", &[], &no_time).schema()
}

fn batch(step: &str, rows: &[AccuracyRow], timing: &Timing) -> RecordBatch {
    let n = rows.len();
    let each = |value: f64| std::iter::repeat_n(value, n);
    BatchBuilder::new()
        .text_required("step", std::iter::repeat_n(step, n))
        .uint("gait", rows.iter().map(|r| r.gait as u64))
        .text_required("quantity", rows.iter().map(|r| r.quantity.as_str()))
        .uint("cycles", rows.iter().map(|r| r.cycles as u64))
        .float_required("cfd", rows.iter().map(|r| r.cfd))
        .float_required("surrogate", rows.iter().map(|r| r.surrogate))
        .float_required("error", rows.iter().map(|r| r.error))
        .text_required("error_unit", rows.iter().map(AccuracyRow::error_unit))
        .boolean_nullable("within", rows.iter().map(|r| r.within))
        .float_required("cfd_wall_seconds", each(timing.cfd_wall))
        .float_required("surrogate_wall_seconds", each(timing.surrogate_wall))
        .float_required("cfd_solver_seconds", each(timing.cfd_bare))
        .float_required("surrogate_solver_seconds", each(timing.surrogate_bare))
        .build()
        .expect("columns of one length")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Members trained on the first model's dataset pass; one trained on another is an input error that
    /// names its file and both datasets.
    #[test]
    fn an_ensemble_is_compared_only_on_its_common_dataset() {
        let (saved, _) = crate::tests::tiny_clone(false);
        let (_, first) = wriggler_clone::checkpoint::read_meta(saved.path()).unwrap();
        let same = saved.path().display().to_string();
        members_share_the_dataset(&first, &[same.clone(), same], Split::Test).unwrap();

        let other = tempfile::tempdir().unwrap();
        let file = |dir: &std::path::Path| dir.join(wriggler_clone::checkpoint::CHECKPOINT);
        let mut meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(file(saved.path())).unwrap()).unwrap();
        meta["dataset"]["content_hash"] = "another".into();
        meta["dataset"]["path"] = "datasets/another".into();
        std::fs::write(file(other.path()), meta.to_string()).unwrap();
        let error =
            members_share_the_dataset(&first, &[other.path().display().to_string()], Split::Test)
                .unwrap_err()
                .to_string();
        assert!(
            error.contains(&other.path().display().to_string())
                && error.contains("datasets/another")
                && error.contains(&first.dataset.path)
                && error.contains("test split"),
            "{error}"
        );
    }

    /// Frames of a body moving along x at `speed` m/s, heading 0, every 0.1 s for 3 s.
    fn straight(speed: f64) -> Vec<Frame> {
        (0..=30)
            .map(|k| Frame {
                time: 0.1 * k as f64,
                x: speed * 0.1 * k as f64,
                vx: speed,
                ..Frame::default()
            })
            .collect()
    }

    /// Between frames 1/40 of a cycle apart, the pose of a body that sways (x = 0.01 t + 0.02 sin(wt), a
    /// swing of 2.5x the mean speed, heading 0.6 sin(wt)) is interpolated to 2e-5 of the sway's amplitude,
    /// where the nearest frame's would be off by up to 8%, and carried on half a frame past the last frame
    /// to 1e-3; further outside the frames it is the end frame's.
    #[test]
    fn poses_between_frames_are_interpolated() {
        let w = std::f64::consts::TAU / 0.2;
        let dt = 0.2 / 40.3;
        let frames: Vec<Frame> = (0..=130)
            .map(|k| {
                let t = k as f64 * dt;
                Frame {
                    time: t,
                    x: 0.01 * t + 0.02 * (w * t).sin(),
                    vx: 0.01 + 0.02 * w * (w * t).cos(),
                    heading: 0.6 * (w * t).sin(),
                    heading_rate: 0.6 * w * (w * t).cos(),
                    ..Frame::default()
                }
            })
            .collect();
        let mut worst: f64 = 0.0;
        for k in 0..300 {
            let t = 0.6 * k as f64 / 300.0;
            let ([x, y], heading) = pose_at(&frames, t).unwrap();
            worst = worst
                .max((x - 0.01 * t - 0.02 * (w * t).sin()).abs() / 0.02)
                .max((heading - 0.6 * (w * t).sin()).abs() / 0.6);
            assert_eq!(y, 0.0);
        }
        assert!(worst < 2e-5, "off by {worst} of the amplitude");
        let last = frames.last().unwrap();
        let t = last.time + 0.5 * dt;
        let ([x, _], heading) = pose_at(&frames, t).unwrap();
        assert!(
            (x - 0.01 * t - 0.02 * (w * t).sin()).abs() < 1e-3 * 0.02,
            "x {x}"
        );
        assert!(
            (heading - 0.6 * (w * t).sin()).abs() < 1e-3 * 0.6,
            "heading {heading}"
        );
        assert_eq!(pose_at(&frames, 10.0), Some(([last.x, 0.0], last.heading)));
        assert_eq!(pose_at(&frames, -1.0), Some(([0.0, 0.0], 0.0)));
        assert_eq!(pose_at(&[], 0.0), None);
    }

    /// A surrogate 10% fast is 10% off in every cycle's displacement, outside a 5% tolerance; the floor's
    /// rows are the displacement rows of the replayed frames under their own name, and the report gives
    /// their mean beside the surrogate's.
    #[test]
    fn displacement_errors_and_the_floor() {
        let (cfd, surrogate, replayed) = (straight(1.0), straight(1.1), straight(1.02));
        let mut rows = compare(7, 1.0, 3, 0.05, &cfd, &surrogate);
        let displacement: Vec<&AccuracyRow> =
            rows.iter().filter(|r| r.quantity == DISPLACEMENT).collect();
        assert_eq!(displacement.len(), 2);
        for r in &displacement {
            assert!(
                (r.cfd - 1.0).abs() < 1e-12 && (r.error - 0.1).abs() < 1e-9,
                "{r:?}"
            );
            assert_eq!(r.within, Some(false));
            assert_eq!(r.error_unit(), "relative");
        }
        // The angles' errors are absolute, in radians (a straight path: no error).
        for r in rows.iter().filter(|r| r.quantity != DISPLACEMENT) {
            assert_eq!((r.error_unit(), r.within), ("rad", None), "{r:?}");
            assert!(r.error.abs() < 1e-12, "{r:?}");
        }
        let floor_rows = floor(7, 1.0, 3, 0.05, &cfd, &replayed);
        assert_eq!(floor_rows.len(), 2);
        for r in &floor_rows {
            assert_eq!(r.quantity, REPLAYED_DISPLACEMENT);
            assert!((r.error - 0.02).abs() < 1e-9, "{r:?}");
            assert_eq!(r.within, Some(true));
        }
        rows.extend(floor_rows);
        let timing = Timing {
            cfd_wall: 10.0,
            surrogate_wall: 0.1,
            cfd_bare: 9.0,
            surrogate_bare: 0.01,
            repeats: 1,
        };
        let md = markdown(
            &CloneVsCfdConfig::default(),
            "lstm",
            "solver/ib-lbm",
            &rows,
            &timing,
            &[(7, GaitParams::larva_default())],
        );
        assert!(
            md.contains(
                "Cycle 3: displacement error mean 10.0%, max 10.0%; 0 of 1 gaits within 5%. Floor (the \
                 surrogate's stepping fed the CFD's own forces): mean 2.0%, max 2.0%."
            ),
            "{md}"
        );
    }
}
