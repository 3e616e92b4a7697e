//! The solver interface shared by every solver, the whole-rollout driver built on it, and the generic
//! pipeline step that runs one rollout of a gait into the lake.

use crate::hash::content_hash;
use crate::{
    Artifact, ConfigIssue, Inputs, Outputs, RolloutRef, SolverError, SolverPlugin, StepContext,
    StepError,
};
use indicatif::{ProgressBar, ProgressStyle};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::time::Instant;
use wriggler_lake::{Frame, FrameSink, RolloutMeta, RolloutStatus, RolloutSummary, RolloutWriter};
use wriggler_swimmer::{Gait, GaitParams, Kinematics, RigidState, check_gait};

/// Where and how a rollout starts: the swimmer at rest, straight-ish in the gait's t = 0 shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StartPose {
    /// COM x position (m).
    pub x: f64,
    /// COM y position (m).
    pub y: f64,
    /// Heading: the direction the head points (rad, 0 = +x).
    pub heading: f64,
}

impl Default for StartPose {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
        }
    }
}

/// The configuration of a solver used as a pipeline step: how long to simulate, from where, and the solver's
/// own settings under `solver:`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
#[serde(bound(
    serialize = "C: Serialize",
    deserialize = "C: Deserialize<'de> + Default"
))]
#[schemars(bound = "C: JsonSchema + Default + Serialize")]
pub struct SolverStepConfig<C> {
    /// Duration of the rollout in swimming cycles (periods of the gait). Default 2.
    pub cycles: f64,
    /// Initial pose of the swimmer.
    pub start: StartPose,
    /// The solver's own settings.
    pub solver: C,
}

impl<C: Default> Default for SolverStepConfig<C> {
    fn default() -> Self {
        Self {
            cycles: 2.0,
            start: StartPose::default(),
            solver: C::default(),
        }
    }
}

impl<C> SolverStepConfig<C> {
    /// Range checks of the rollout settings.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if !(self.cycles.is_finite() && self.cycles > 0.0 && self.cycles <= 10_000.0) {
            return Err(ConfigIssue::at(
                "cycles",
                format!("must be in (0, 10000], got {}", self.cycles),
            ));
        }
        for (name, v) in [
            ("start.x", self.start.x),
            ("start.y", self.start.y),
            ("start.heading", self.start.heading),
        ] {
            if !v.is_finite() {
                return Err(ConfigIssue::at(name, "must be finite"));
            }
        }
        Ok(())
    }

    /// The rollout plan these settings describe.
    pub fn plan(&self) -> RolloutPlan {
        RolloutPlan {
            cycles: self.cycles,
            start: self.start.clone(),
        }
    }
}

/// How long to run a rollout and from where.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutPlan {
    /// Duration in periods of the gait.
    pub cycles: f64,
    /// Initial pose.
    pub start: StartPose,
}

/// A swimmer simulation, advanced step by step.
///
/// The joint angles come from a [`Gait`] passed to every call, so a controller (an RL policy adding residuals
/// per control interval) drives the solver by updating its gait between calls to [`Solver::advance`]; a whole
/// rollout of a parametric gait is [`run_rollout`].
pub trait Solver: Send {
    /// The plugin id (`solver/NAME`).
    fn name(&self) -> &str;
    /// The body the solver simulates.
    fn kinematics(&self) -> &Kinematics;
    /// Puts the swimmer at rest at `start` in the shape of `gait` at t = 0 and the clock at 0.
    fn reset(&mut self, gait: &dyn Gait, start: &StartPose) -> Result<(), SolverError>;
    /// Advances the simulation by `duration` seconds (rounded to whole solver time steps) with joint angles
    /// from `gait`, recording frames into `sink` at the solver's recording interval.
    fn advance(
        &mut self,
        gait: &dyn Gait,
        duration: f64,
        sink: &mut dyn FrameSink,
    ) -> Result<(), SolverError>;
    /// Tells the solver that the caller will advance it with `gait` up to `until` seconds (unless
    /// interrupted), so that it can prepare work for many steps at once (the surrogate evaluates part of its
    /// network for all those frames in one pass). A hint only: advancing with another gait afterwards must
    /// give what it gives without the hint. Default: ignored.
    fn lookahead(&mut self, _gait: &dyn Gait, _until: f64) {}
    /// Simulated time (s).
    fn time(&self) -> f64;
    /// The rigid-body state of the swimmer now.
    fn state(&self) -> &RigidState;
    /// The current instant as a lake frame (outline, forces, state).
    fn frame(&self) -> Frame;
    /// What the solver derived from its settings and the gait at the last reset (grid, time step, stability
    /// numbers), recorded with the rollout; None if there is nothing beyond the config.
    fn setup(&self) -> Option<serde_json::Value> {
        None
    }
}

/// The lake frame of a swimmer at `time`: its rigid state, joint angles and world outline (from `shape`),
/// with the hydrodynamic loads a solver computed (`forces` per outline point, or empty).
pub fn body_frame(
    time: f64,
    state: &RigidState,
    shape: &wriggler_swimmer::Shape,
    joint_angles: &[f64],
    forces: Vec<[f64; 2]>,
    net_force: [f64; 2],
    torque: f64,
) -> Frame {
    let mut outline = Vec::new();
    state.world_outline(shape, &mut outline);
    Frame {
        time,
        x: state.position.x,
        y: state.position.y,
        vx: state.velocity.x,
        vy: state.velocity.y,
        heading: state.heading,
        heading_rate: state.heading_rate,
        joint_angles: joint_angles.to_vec(),
        outline: outline.iter().map(|p| [p.x, p.y]).collect(),
        forces,
        net_force,
        torque,
    }
}

/// How a rollout ended.
#[derive(Debug)]
pub enum RolloutEnd {
    /// Ran the whole plan.
    Complete,
    /// The solver stopped with an error.
    Failed(SolverError),
    /// The interrupt flag was raised.
    Interrupted,
}

/// Chunks per cycle at which the driver polls the interrupt flag and moves the progress bar.
const CHUNKS_PER_CYCLE: f64 = 20.0;

/// Runs a whole rollout: checks that the gait's outline never self-intersects over a period, resets the solver,
/// records the initial frame, then advances in chunks, polling `interrupt` between them.
pub fn run_rollout(
    solver: &mut dyn Solver,
    gait: &dyn Gait,
    plan: &RolloutPlan,
    sink: &mut dyn FrameSink,
    interrupt: &crate::Interrupt,
    progress: &ProgressBar,
) -> RolloutEnd {
    if let Err(err) = check_gait(solver.kinematics(), gait, 64) {
        return RolloutEnd::Failed(err.into());
    }
    if let Err(err) = solver.reset(gait, &plan.start) {
        return RolloutEnd::Failed(err);
    }
    if let Err(err) = sink.record(&solver.frame()) {
        return RolloutEnd::Failed(err.into());
    }
    let period = gait.period();
    let chunks = (plan.cycles * CHUNKS_PER_CYCLE).ceil().max(1.0) as u64;
    let end_time = plan.cycles * period;
    solver.lookahead(gait, end_time);
    progress.set_length(chunks);
    for chunk in 1..=chunks {
        if interrupt.is_raised() {
            return RolloutEnd::Interrupted;
        }
        let target = end_time * chunk as f64 / chunks as f64;
        if let Err(err) = solver.advance(gait, target - solver.time(), sink) {
            return RolloutEnd::Failed(err);
        }
        progress.set_position(chunk);
    }
    RolloutEnd::Complete
}

/// The cached record of a complete rollout, keyed by the rollout's content hash.
#[derive(Serialize, Deserialize)]
struct CachedRollout {
    rollout: RolloutRef,
}

/// Where a rollout is recorded and how the work around it behaves: the lake partition, the step that asks
/// for it, whether to recompute a cached rollout, the interrupt flag and the progress bars. Shared by the
/// solver step and by steps that run many rollouts (datasets, optimisers), from several threads at once.
#[derive(Clone, Copy)]
pub struct RecordTarget<'a> {
    /// The lake.
    pub lake: &'a wriggler_lake::Lake,
    /// The run whose partition receives the rollout.
    pub run_id: &'a str,
    /// The step that runs it.
    pub step_id: &'a str,
    /// The shard index of the partition.
    pub shard: u32,
    /// Recompute instead of reusing an identical complete rollout.
    pub force: bool,
    /// Raised when the user interrupts.
    pub interrupt: &'a crate::Interrupt,
    /// Where the rollout's progress bar goes.
    pub progress: &'a indicatif::MultiProgress,
}

impl<'a> RecordTarget<'a> {
    /// The target of the running step `ctx`.
    pub fn of(ctx: &'a StepContext<'_>) -> Self {
        Self {
            lake: ctx.lake,
            run_id: ctx.run_id,
            step_id: ctx.step_id,
            shard: ctx.shard.index,
            force: ctx.force,
            interrupt: ctx.interrupt,
            progress: ctx.progress,
        }
    }
}

/// Runs one rollout of `gait` with the solver `solver_id` (settings `solver_config`, already checked and
/// normalised) into the lake, or returns the identical complete rollout recorded before (unless
/// `target.force`). The cache key is the solver, its settings, the gait and the plan. A failed or interrupted
/// rollout is recorded with that status and returned as the error.
pub fn record_rollout(
    target: &RecordTarget<'_>,
    solver_id: &str,
    solver_config: &serde_json::Value,
    build: impl FnOnce() -> Result<Box<dyn Solver>, StepError>,
    gait: &GaitParams,
    plan: &RolloutPlan,
) -> Result<RolloutRef, StepError> {
    let identity = |config: &serde_json::Value| {
        content_hash(&json!({
            "solver": solver_id,
            "config": config,
            "gait": gait,
            "cycles": plan.cycles,
            "start": plan.start,
        }))
    };
    // Paths inside the lake (a model's checkpoint) enter the hash relative to it: a rollout's identity does
    // not depend on where the lake lies.
    let hash = identity(&crate::json_to_lake(solver_config, target.lake.root()));
    let cache_path = target.lake.cache_path("rollouts", &hash);
    // Lakes written before keyed such rollouts by the absolute paths.
    let legacy_path = target.lake.cache_path("rollouts", &identity(solver_config));
    let cached = match wriggler_lake::Lake::read_json::<CachedRollout>(&cache_path)? {
        Some(found) => Some(found),
        None if legacy_path != cache_path => {
            wriggler_lake::Lake::read_json::<CachedRollout>(&legacy_path)?
        }
        None => None,
    };
    if !target.force
        && let Some(cached) = cached
        // A recording removed from the lake by hand is recomputed, not handed out.
        && target
            .lake
            .mcap_path(&cached.rollout.run_id, &cached.rollout.rollout_id)
            .exists()
    {
        return Ok(cached.rollout);
    }
    let id_base = format!("r{}", &hash[..16]);
    if !target.force
        && let Some(done) =
            wriggler_lake::find_complete_rollout(target.lake, target.run_id, &id_base, &hash)?
    {
        // Killed after the rollout's tables, before its cache entry: adopt it, finish the protocol.
        let rollout = RolloutRef {
            rollout_id: done.rollout_id,
            run_id: target.run_id.to_string(),
            status: RolloutStatus::Complete.as_str().to_string(),
            displacement: done.displacement,
        };
        let cached = CachedRollout { rollout };
        wriggler_lake::Lake::write_json_atomic(&cache_path, &cached)?;
        return Ok(cached.rollout);
    }

    let mut solver = build()?;
    let rollout_id = unique_rollout_id(target.lake, &id_base);
    let meta = RolloutMeta {
        run_id: target.run_id.to_string(),
        shard: target.shard,
        rollout_id: rollout_id.clone(),
        step_id: target.step_id.to_string(),
        solver: solver_id.to_string(),
        config_hash: hash.clone(),
        gait: gait.to_vector(),
        cycles: plan.cycles,
        started_at: chrono::Utc::now(),
    };
    let mut writer = RolloutWriter::create(target.lake, meta)?;
    let bar = target.progress.add(ProgressBar::new(1));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>12} [{bar:30}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("valid progress template")
        .progress_chars("=> "),
    );
    let short_name = solver_id.strip_prefix("solver/").unwrap_or(solver_id);
    bar.set_prefix(format!("{} {short_name}", target.step_id));
    let started = Instant::now();
    let end = run_rollout(
        solver.as_mut(),
        gait,
        plan,
        &mut writer,
        target.interrupt,
        &bar,
    );
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    if let Some(setup) = solver.setup() {
        writer.set_solver_setup(setup.to_string());
    }
    let (status, failure) = match end {
        RolloutEnd::Complete => (RolloutStatus::Complete, None),
        RolloutEnd::Failed(err) => (
            RolloutStatus::Failed(err.to_string()),
            Some(StepError::RolloutFailed {
                rollout_id,
                source: err,
            }),
        ),
        RolloutEnd::Interrupted => (
            RolloutStatus::Interrupted("interrupted by the user".into()),
            Some(StepError::Interrupted),
        ),
    };
    let summary = writer.finish(status, wall)?;
    if let Some(err) = failure {
        return Err(err);
    }
    let rollout = rollout_ref(&summary);
    wriggler_lake::Lake::write_json_atomic(
        &cache_path,
        &CachedRollout {
            rollout: rollout.clone(),
        },
    )?;
    Ok(rollout)
}

/// The input gait of a solver-like step: the `gait` input, or the larva gait when none is connected; checked.
pub fn input_gait(inputs: &Inputs) -> Result<GaitParams, StepError> {
    let gait = match inputs.get("gait") {
        None => GaitParams::larva_default(),
        Some(Artifact::Gait { params, .. }) => params.clone(),
        Some(other) => {
            return Err(StepError::Input {
                slot: "gait".into(),
                message: format!("expected a gait, got {}", other.ty()),
            });
        }
    };
    gait.validate().map_err(|e| StepError::Input {
        slot: "gait".into(),
        message: e.to_string(),
    })?;
    Ok(gait)
}

/// The pipeline step of a solver plugin: one rollout of the input gait (default: the larva gait) into the lake,
/// reused from the lake when an identical complete rollout exists (unless `--force`).
pub(crate) fn run_solver_step<S: SolverPlugin>(
    config: &SolverStepConfig<S::Config>,
    inputs: &Inputs,
    ctx: &mut StepContext<'_>,
) -> Result<Outputs, StepError> {
    let gait = input_gait(inputs)?;
    let mut bound = config.solver.clone();
    S::bind(&mut bound, inputs)?;
    S::check(&bound).map_err(|issue| StepError::Config(issue.under("solver")))?;
    let solver_config = serde_json::to_value(&bound).expect("solver configs serialise");
    let rollout = record_rollout(
        &RecordTarget::of(ctx),
        &format!("solver/{}", S::NAME),
        &solver_config,
        || Ok(S::build(&bound)?),
        &gait,
        &config.plan(),
    )?;
    Ok(rollouts_output(rollout))
}

/// A rollout id not yet used anywhere in the lake: `base`, or `base-2`, `base-3`, ... when an identical
/// rollout was recorded before (a forced recomputation, or a retry after a failed or interrupted attempt).
/// `base`, or `base` with the first free suffix `-2`, `-3`, ... when a recording of that name is in the lake
/// already, so that a rollout recorded again (forced) keeps the earlier one.
pub fn unique_rollout_id(lake: &wriggler_lake::Lake, base: &str) -> String {
    let mcap_root = lake.root().join("mcap");
    let taken: Vec<String> = std::fs::read_dir(&mcap_root)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .flat_map(|run| {
            std::fs::read_dir(run.path())
                .into_iter()
                .flatten()
                .filter_map(Result::ok)
        })
        .filter_map(|f| {
            f.file_name()
                .to_str()
                .and_then(|n| n.split('.').next())
                .map(str::to_string)
        })
        .filter(|stem| stem.starts_with(base))
        .collect();
    let mut id = base.to_string();
    let mut n = 1;
    while taken.contains(&id) {
        n += 1;
        id = format!("{base}-{n}");
    }
    id
}

fn rollout_ref(summary: &RolloutSummary) -> RolloutRef {
    RolloutRef {
        rollout_id: summary.rollout_id.clone(),
        run_id: summary.run_id.clone(),
        status: summary.status.clone(),
        displacement: summary.displacement,
    }
}

fn rollouts_output(rollout: RolloutRef) -> Outputs {
    let mut out = Outputs::new();
    out.insert(
        "rollouts".into(),
        Artifact::Rollouts {
            rollouts: vec![rollout],
        },
    );
    out
}

/// The thread pool a step runs its rollouts in: `parallel` at once, 0 meaning one per core.
pub fn rollout_pool(parallel: usize) -> Result<rayon::ThreadPool, StepError> {
    let threads = match parallel {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| StepError::Other(format!("thread pool: {e}")))
}
