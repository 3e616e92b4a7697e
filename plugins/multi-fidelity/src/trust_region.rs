//! `optimiser/trust-region`: a search that spends its CFD rollouts where the search goes. Each iteration
//! optimises on the clone inside a trust region around the best gait the CFD has confirmed, runs the CFD on
//! the proposal and on a few gaits sampled around it, moves the centre only to a gait the CFD finds better,
//! resizes the region by how well the clone predicted the CFD's gain (at the point the CFD found best), adds the new CFD rollouts to the
//! clone's dataset and fine-tunes the clone on it; until the CFD budget (counting the initial dataset's
//! rollouts) is spent.
//!
//! Everything lands in the lake as it happens: every rollout in the `optimiser` table (role `candidate` on
//! the clone, `verify` on the CFD, with the radius), one `trust_region` row per iteration, each fine-tuned
//! clone as a `models` row with its parent, each grown dataset under `datasets/` with the origin of every
//! gait in its manifest. After every iteration the loop's state is written to
//! `runs/<run>/trust-region/<step>.json`: an interrupted run resumes at the last completed iteration.

use crate::refine::{FineTuneConfig, NewGait, fine_tune_member, grow_dataset};
use crate::region::{RadiusConfig, accept, agreement, samples_around, shifted};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::{Path, PathBuf};
use wriggler_clone::checkpoint;
use wriggler_dataset::{Dataset, store::FRAME_RATE_TOLERANCE};
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::error::ArrowError;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_lake::{BatchBuilder, Lake};
use wriggler_optimise::bgps::{BgpsConfig, BgpsLog, BgpsPlugin, BgpsSearch, bgps_search};
use wriggler_optimise::cmaes::{CmaesConfig, cmaes};
use wriggler_optimise::evaluate::{Evaluation, Evaluator, Objective, StepSolvers};
use wriggler_optimise::hill_climb::{HillClimbConfig, SearchOutcome, hill_climb};
use wriggler_optimise::plugins::model_slot;
use wriggler_optimise::space::{GaitSpace, SearchConfig};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    RolloutRef, SlotSpec, SolverSpec, StartPose, StepContext, StepError, from_lake_path,
    input_gait, register_plugin, to_lake_path,
};
use wriggler_solver_surrogate::{SurrogateConfig, dataset_body};
use wriggler_swimmer::GaitParams;

const ID: &str = "optimiser/trust-region";

/// The optimisers that can run inside the trust region.
const INNER: [&str; 3] = [
    "optimiser/cmaes",
    "optimiser/hill-climb",
    "optimiser/bgps-ppo",
];

/// The settings of `optimiser/bgps-ppo` that the trust region sets itself.
const BGPS_SET_BY_LOOP: [(&str, &str); 7] = [
    ("solver", "the clone is the loop's `clone`"),
    ("verify", "the loop's `truth` confirms"),
    (
        "verify_budget",
        "the loop's `budget` counts the CFD rollouts",
    ),
    ("verify_per_iteration", "the loop's `truth` confirms"),
    (
        "search",
        "the box is the trust region inside the loop's `search`",
    ),
    ("parallel", "the loop's `parallel` sets it"),
    (
        "disagreement_weight",
        "the loop measures the clone's error unpenalised; not supported inside it",
    ),
];

/// The optimiser that runs on the clone inside the trust region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InnerConfig {
    /// `optimiser/cmaes` (default), `optimiser/hill-climb` or `optimiser/bgps-ppo`.
    pub uses: String,
    /// Clone rollouts per iteration (for `optimiser/bgps-ppo`: no BGPS iteration starts once they are
    /// spent, so its last iteration may go beyond). Default 150.
    pub budget: usize,
    /// The optimiser's own settings, lengths relative to the trust radius: CMA-ES's or hill climbing's
    /// `algorithm:`, or BGPS's settings (`env`, `ppo`, `iterations`, `line_search`, `fitter`, ...; not
    /// `solver`, `verify`, `search` or `parallel`, which the loop sets, nor `env.cycles` and
    /// `env.transient_cycles`, which are the loop's `cycles` and `transient_cycles`; `fitter.fit` defaults to
    /// the loop's `search.vary`).
    pub algorithm: serde_json::Value,
}

impl Default for InnerConfig {
    fn default() -> Self {
        Self {
            uses: INNER[0].into(),
            budget: 150,
            algorithm: json!({}),
        }
    }
}

/// The inner search, resolved.
#[derive(Clone, Debug)]
enum Inner {
    BlackBox(BlackBox),
    Bgps(Box<BgpsConfig>),
}

/// An inner search over a batch objective.
#[derive(Clone, Debug)]
enum BlackBox {
    Cmaes(CmaesConfig),
    HillClimb(HillClimbConfig),
}

impl InnerConfig {
    /// The inner optimiser's settings, checked, for a loop of `cycles` periods (`transient_cycles` left
    /// out) in the box `search`.
    fn resolve(
        &self,
        cycles: f64,
        transient_cycles: f64,
        search: &SearchConfig,
    ) -> Result<Inner, ConfigIssue> {
        fn parse<T: serde::de::DeserializeOwned>(v: &serde_json::Value) -> Result<T, ConfigIssue> {
            serde_json::from_value(v.clone())
                .map_err(|e| ConfigIssue::at("algorithm", e.to_string()))
        }
        let inner = match self.uses.as_str() {
            "optimiser/cmaes" => {
                let c: CmaesConfig = parse(&self.algorithm)?;
                c.check().map_err(|i| i.under("algorithm"))?;
                Inner::BlackBox(BlackBox::Cmaes(c))
            }
            "optimiser/hill-climb" => {
                let c: HillClimbConfig = parse(&self.algorithm)?;
                c.check().map_err(|i| i.under("algorithm"))?;
                Inner::BlackBox(BlackBox::HillClimb(c))
            }
            "optimiser/bgps-ppo" => {
                for (key, why) in BGPS_SET_BY_LOOP {
                    if self.algorithm.get(key).is_some() {
                        return Err(ConfigIssue::at(
                            &format!("algorithm.{key}"),
                            format!("is set by the trust region ({why}): leave it out"),
                        ));
                    }
                }
                for key in ["cycles", "transient_cycles"] {
                    if self.algorithm.pointer(&format!("/env/{key}")).is_some() {
                        return Err(ConfigIssue::at(
                            &format!("algorithm.env.{key}"),
                            format!("is the trust region's `{key}`: set it there"),
                        ));
                    }
                }
                let mut c: BgpsConfig = parse(&self.algorithm)?;
                c.env.cycles = cycles;
                c.env.transient_cycles = transient_cycles;
                c.search = search.clone();
                // The fit recovers the parameters the loop varies unless told otherwise.
                if self.algorithm.pointer("/fitter/fit").is_none() {
                    c.fitter.fit = search.vary.clone();
                }
                <BgpsPlugin as Plugin>::check(&c).map_err(|i| i.under("algorithm"))?;
                Inner::Bgps(Box::new(c))
            }
            other => {
                let registered = wriggler_plugin::Registry::global()
                    .ok()
                    .is_some_and(|r| r.get(other).is_some());
                let why = if registered {
                    format!("{other} cannot run inside the trust region")
                } else {
                    format!("no optimiser `{other}` is registered")
                };
                return Err(ConfigIssue::at(
                    "uses",
                    format!("{why}; the inner optimiser is one of {}", INNER.join(", ")),
                ));
            }
        };
        if self.budget < 2 {
            return Err(ConfigIssue::at(
                "budget",
                format!("must be at least 2 clone rollouts, got {}", self.budget),
            ));
        }
        Ok(inner)
    }
}

/// Settings of `optimiser/trust-region`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrustRegionConfig {
    /// The clone the search runs on (its model from the `model` input). Default `solver/surrogate`.
    pub clone: SolverSpec,
    /// The solver whose answer counts, and whose rollouts refine the clone. Default `solver/ib-lbm`.
    pub truth: SolverSpec,
    /// The optimiser that runs on the clone inside the trust region.
    pub inner: InnerConfig,
    /// CFD rollouts in all, the initial dataset's included: the loop stops when they are spent. Default 100.
    pub budget: usize,
    /// New gaits sampled around each proposal and run in the CFD with it (uniform in a box of half-width
    /// `spread` times the radius, seeded). Default 1.
    pub samples: usize,
    /// Half-width of the samples' box as a fraction of the trust radius. Default 0.5.
    pub spread: f64,
    /// The trust radius.
    pub radius: RadiusConfig,
    /// How the clone is fine-tuned on the grown dataset after every iteration.
    pub fine_tune: FineTuneConfig,
    /// Iterations at most (an iteration whose clone predicts no gain spends no CFD rollout). Default 100.
    pub max_iterations: usize,
    /// Rollout length in gait periods, from rest. Default 3.
    pub cycles: f64,
    /// Periods at the start left out of the objective. Default 1.
    pub transient_cycles: f64,
    /// Which parameters move, and the search box (the trust region never leaves it). Default: p01..p11
    /// within +-0.2.
    pub search: SearchConfig,
    /// Rollouts evaluated at once; 0 = one per core. Default 0.
    pub parallel: usize,
}

impl Default for TrustRegionConfig {
    fn default() -> Self {
        Self {
            clone: SolverSpec::new("solver/surrogate", json!({})),
            truth: SolverSpec::new("solver/ib-lbm", json!({})),
            inner: InnerConfig::default(),
            budget: 100,
            samples: 1,
            spread: 0.5,
            radius: RadiusConfig::default(),
            fine_tune: FineTuneConfig::default(),
            max_iterations: 100,
            cycles: 3.0,
            transient_cycles: 1.0,
            search: SearchConfig::default(),
            parallel: 0,
        }
    }
}

impl TrustRegionConfig {
    fn solvers(&self) -> StepSolvers<'_> {
        StepSolvers {
            first: ("clone", &self.clone),
            second: ("truth", Some(&self.truth)),
        }
    }

    fn objective(&self) -> Objective {
        Objective {
            cycles: self.cycles,
            transient_cycles: self.transient_cycles,
        }
    }
}

/// One iteration's record, in the state file and the `trust_region` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// 1-based.
    pub iteration: usize,
    /// The trust radius the iteration searched in.
    pub radius: f64,
    /// The radius after it.
    pub next_radius: f64,
    /// The centre's objective in the CFD (m).
    pub centre_cfd: f64,
    /// The centre's objective on the clone (m).
    pub centre_clone: Option<f64>,
    /// The proposal's objective on the clone (m).
    pub proposal_clone: f64,
    /// The proposal's objective in the CFD (None: failed, or not run because the clone predicted no gain).
    pub proposal_cfd: Option<f64>,
    /// The samples' objectives in the CFD.
    pub samples_cfd: Vec<Option<f64>>,
    /// The samples' objectives on the clone.
    #[serde(default)]
    pub samples_clone: Vec<Option<f64>>,
    /// The CFD's gain over the clone's predicted gain at the point (proposal or sample) the CFD found best
    /// (NaN: nothing to compare).
    pub ratio: f64,
    /// Where the ratio was measured: `proposal` or `sample N`.
    #[serde(default)]
    pub ratio_at: Option<String>,
    /// Which CFD gait became the centre: `proposal`, `sample N`, or none.
    pub accepted: Option<String>,
    /// CFD rollouts spent so far, the initial dataset's included.
    pub cfd_spent: usize,
    /// Clone rollouts of the iteration's inner search.
    pub clone_rollouts: usize,
    /// The proposal's coordinates.
    pub proposal: Vec<f64>,
    /// The centre after the iteration.
    pub centre: Vec<f64>,
    /// The centre's CFD objective after the iteration.
    pub best_cfd: f64,
    /// The centre's complete CFD rollout after the iteration.
    pub best_rollout: Option<RolloutRef>,
    /// The dataset after the iteration (lake-relative where inside the lake).
    pub dataset: String,
    /// The clone's members after the iteration (lake-relative checkpoint paths).
    pub members: Vec<String>,
    /// Mean over members of the loss on the iteration's new gaits, before and after fine-tuning.
    pub new_gaits_loss: Option<[f64; 2]>,
    /// Seconds since the step started (this attempt).
    pub seconds: f64,
}

/// What a resumed run needs: the start's CFD check and every completed iteration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct LoopState {
    start_cfd: f64,
    start_rollout: Option<RolloutRef>,
    /// Optimiser rollouts (clone and CFD) spent by earlier attempts.
    rollouts_spent: u64,
    iterations: Vec<IterationRecord>,
}

fn state_path(lake: &Lake, run_id: &str, step_id: &str) -> PathBuf {
    lake.root()
        .join("runs")
        .join(run_id)
        .join("trust-region")
        .join(format!("{step_id}.json"))
}

/// `optimiser/trust-region`.
pub struct TrustRegionPlugin;

impl Plugin for TrustRegionPlugin {
    type Config = TrustRegionConfig;
    const KIND: PluginKind = PluginKind::Optimiser;
    const NAME: &'static str = "trust-region";
    const DESCRIPTION: &'static str = "multi-fidelity search: an optimiser on the clone inside a trust region, gains confirmed in the CFD, the clone refined on every new CFD rollout";

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "the starting gait (default: the larva gait)",
            ),
            model_slot(),
            SlotSpec::optional(
                "dataset",
                ArtifactType::Dataset,
                "the clone's dataset, grown by the loop (default: the one its checkpoint names)",
            ),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::required(
                "gait",
                ArtifactType::Gait,
                "the best gait the CFD confirmed",
            ),
            SlotSpec::required(
                "rollouts",
                ArtifactType::Rollouts,
                "the CFD rollouts of the start and of the best gait",
            ),
            SlotSpec::required(
                "model",
                ArtifactType::Model,
                "the last refined clone (the first member's checkpoint)",
            ),
            SlotSpec::required("dataset", ArtifactType::Dataset, "the grown dataset"),
        ]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.solvers().check()?;
        if config.clone.uses() != "solver/surrogate" {
            return Err(ConfigIssue::at(
                "clone.uses",
                format!(
                    "the loop fine-tunes its clone, so it must be solver/surrogate, got {}",
                    config.clone.uses()
                ),
            ));
        }
        config
            .inner
            .resolve(config.cycles, config.transient_cycles, &config.search)
            .map_err(|i| i.under("inner"))?;
        config.search.check().map_err(|i| i.under("search"))?;
        config
            .radius
            .check(config.search.bound)
            .map_err(|i| i.under("radius"))?;
        config.fine_tune.check().map_err(|i| i.under("fine_tune"))?;
        if !(config.cycles.is_finite() && config.cycles > 0.0 && config.cycles <= 100.0) {
            return Err(ConfigIssue::at("cycles", "must be in (0, 100]"));
        }
        config.objective().check("transient_cycles")?;
        if !(config.spread.is_finite() && config.spread > 0.0 && config.spread <= 2.0) {
            return Err(ConfigIssue::at(
                "spread",
                format!("must be in (0, 2], got {}", config.spread),
            ));
        }
        if config.budget < 2 {
            return Err(ConfigIssue::at("budget", "must be at least 2 CFD rollouts"));
        }
        if config.max_iterations == 0 {
            return Err(ConfigIssue::at("max_iterations", "must be at least 1"));
        }
        Ok(())
    }

    fn check_inputs(
        config: &Self::Config,
        known: &Inputs,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        config.solvers().check_start(known, connected)
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        run_loop(config, inputs, ctx)
    }
}

register_plugin!(TrustRegionPlugin);

/// The clone's members (checkpoint paths) from its bound settings.
fn members_of(clone: &SolverSpec) -> Result<(SurrogateConfig, Vec<String>), StepError> {
    let settings: SurrogateConfig = serde_json::from_value(clone.config().clone())
        .map_err(|e| StepError::Config(ConfigIssue::at("clone.config", e.to_string())))?;
    if settings.model.is_empty() {
        return Err(StepError::Input {
            slot: "model".into(),
            message: "the loop needs a clone: connect the `model` input".into(),
        });
    }
    let mut members = vec![settings.model.clone()];
    members.extend(settings.ensemble.iter().cloned());
    Ok((settings, members))
}

/// The clone solver with `members` as its model and ensemble.
fn clone_with(settings: &SurrogateConfig, members: &[String]) -> Result<SolverSpec, StepError> {
    let mut s = settings.clone();
    s.model = members[0].clone();
    s.ensemble = members[1..].to_vec();
    SolverSpec::new(
        "solver/surrogate",
        serde_json::to_value(&s).expect("serialisable"),
    )
    .checked()
    .map_err(|i| StepError::Config(i.under("clone")))
}

/// The clone must be of the truth's body and frame interval: it steps at its dataset's frame rate, and its
/// forces are of its dataset's body.
fn check_compatible(
    meta: &checkpoint::CheckpointMeta,
    file: &Path,
    truth: &SolverSpec,
) -> Result<(), StepError> {
    let issue = |field: &str, message: String| StepError::Config(ConfigIssue::at(field, message));
    let clone_body = dataset_body(meta.dataset.solver.config(), file)
        .map_err(|e| StepError::Other(e.to_string()))?;
    let truth_body = dataset_body(truth.config(), Path::new("truth"))
        .map_err(|e| StepError::Other(e.to_string()))?;
    if clone_body != truth_body {
        return Err(issue(
            "truth.config.body",
            format!(
                "the clone {} was trained on another body than the truth's: the clone's {:?}, the truth's {:?}",
                file.display(),
                clone_body,
                truth_body
            ),
        ));
    }
    if let Some(rate) = truth
        .config()
        .pointer("/record/frames_per_cycle")
        .and_then(|v| v.as_f64())
        && (rate / meta.dataset.frames_per_cycle - 1.0).abs() > FRAME_RATE_TOLERANCE
    {
        return Err(issue(
            "truth.config.record.frames_per_cycle",
            format!(
                "is {rate}, the clone {} steps {:.3} frames per cycle (its dataset's): its new data must be \
                 recorded at the same interval",
                file.display(),
                meta.dataset.frames_per_cycle
            ),
        ));
    }
    Ok(())
}

/// A batch of points in, each one's objective (None: failed) out.
type BatchObjective<'a> = dyn FnMut(&[Vec<f64>]) -> Result<Vec<Option<f64>>, StepError> + 'a;

/// The inner search on the clone from the centre (step zero) in a box of half-width `radius` in `dim`
/// coordinates.
fn inner_search(
    inner: &BlackBox,
    dim: usize,
    radius: f64,
    budget: usize,
    seed: u64,
    eval: &mut BatchObjective<'_>,
) -> Result<SearchOutcome, StepError> {
    let zero = vec![0.0; dim];
    match inner {
        BlackBox::Cmaes(c) => cmaes(c, &zero, radius, budget, seed, eval),
        BlackBox::HillClimb(c) => hill_climb(c, &zero, radius, budget, eval),
    }
}

/// Where iteration `k` keeps its models (the fine-tuned members, BGPS's policy).
fn iteration_dir(lake: &Lake, run_id: &str, step_id: &str, k: usize) -> PathBuf {
    lake.root()
        .join("models")
        .join(format!("run={run_id}"))
        .join(step_id)
        .join(format!("iteration-{k:03}"))
}

/// A seed for iteration `k` and purpose `salt`, from the step's seed.
fn derived(seed: u64, k: usize, salt: u64) -> u64 {
    let mut x = seed ^ (k as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ salt;
    // splitmix64 finaliser
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

fn run_loop(
    config: &TrustRegionConfig,
    inputs: &Inputs,
    ctx: &mut StepContext<'_>,
) -> Result<Outputs, StepError> {
    let started = std::time::Instant::now();
    let inner = config
        .inner
        .resolve(config.cycles, config.transient_cycles, &config.search)
        .map_err(|i| StepError::Config(i.under("inner")))?;
    let start = input_gait(inputs)?;
    let (clone0, truth) = config.solvers().bind(inputs)?;
    let truth = truth.expect("the loop always has its truth");
    let (settings, mut members) = members_of(&clone0)?;
    let first = checkpoint::checkpoint_file(Path::new(&members[0]));
    let (_, meta) = checkpoint::read_meta(&first).map_err(|e| StepError::Other(e.to_string()))?;
    check_compatible(&meta, &first, &truth)?;
    let lake = ctx.lake;
    let root = lake.root().to_path_buf();
    let dataset_dir = match inputs.get("dataset") {
        Some(Artifact::Dataset { path, .. }) => path.clone(),
        Some(other) => {
            return Err(StepError::Input {
                slot: "dataset".into(),
                message: format!("expected a dataset, got {}", other.ty()),
            });
        }
        None => meta.dataset.path.clone(),
    };
    let open = |p: &str| {
        Dataset::open(Path::new(&from_lake_path(p, &root)))
            .map_err(|e| StepError::Other(e.to_string()))
    };
    let mut data = open(&dataset_dir)?;
    let initial = data.manifest.gaits.len();
    if config.budget < initial + 2 {
        return Err(StepError::Config(ConfigIssue::at(
            "budget",
            format!(
                "{} CFD rollouts cannot pay for the initial dataset's {initial} ({}), the start's check and one \
                 proposal: make it at least {}",
                config.budget,
                data.dir.display(),
                initial + 2
            ),
        )));
    }
    let space = GaitSpace::new(&start, &config.search)
        .map_err(|e| StepError::Config(ConfigIssue::at("search.vary", e)))?;
    let bound = space.bound();
    let objective = config.objective();
    let mut evaluator =
        Evaluator::new(RecordTarget::of(ctx), ID, objective, config.parallel, false)?;
    let state_file = state_path(lake, ctx.run_id, ctx.step_id);
    let mut state: LoopState = if ctx.force {
        LoopState::default()
    } else {
        Lake::read_json(&state_file)?.unwrap_or_default()
    };
    let resumed = !state.iterations.is_empty();
    if resumed {
        let last = state.iterations.last().expect("not empty");
        members = last
            .members
            .iter()
            .map(|m| from_lake_path(m, &root))
            .collect();
        data = open(&last.dataset)?;
        evaluator.add_spent(state.rollouts_spent);
        eprintln!(
            "{}: resuming after iteration {} ({} CFD rollouts spent)",
            ctx.step_id, last.iteration, last.cfd_spent
        );
    } else {
        evaluator.set_radius(Some(config.radius.initial));
        let e = evaluator.evaluate(&truth, std::slice::from_ref(&start), 0, "verify")?;
        evaluator.flush()?;
        let Some(value) = e[0].objective else {
            evaluator.finish()?;
            return Err(StepError::Other(format!(
                "{ID}: the start gait fails in {} ({}): nothing to improve on",
                truth.uses(),
                e[0].reason.as_deref().unwrap_or("no displacement")
            )));
        };
        state.start_cfd = value;
        state.start_rollout = e[0].rollout.clone();
    }
    let (mut centre, mut centre_cfd, mut centre_rollout, mut radius, mut cfd_spent) =
        match state.iterations.last() {
            Some(last) => (
                last.centre.clone(),
                last.best_cfd,
                last.best_rollout.clone(),
                last.next_radius,
                last.cfd_spent,
            ),
            None => (
                vec![0.0; space.dim()],
                state.start_cfd,
                state.start_rollout.clone(),
                config.radius.initial,
                initial + 1,
            ),
        };
    let interrupt = ctx.interrupt;
    let target_table = (
        ctx.run_id.to_string(),
        ctx.step_id.to_string(),
        ctx.shard.index,
    );
    for k in state.iterations.len() + 1..=config.max_iterations {
        if cfd_spent >= config.budget {
            break;
        }
        if interrupt.is_raised() {
            evaluator.finish()?;
            return Err(StepError::Interrupted);
        }
        let clone = clone_with(&settings, &members)?;
        evaluator.set_radius(Some(radius));
        // 1. On the clone, inside the trust region around the centre.
        let mut centre_clone = None;
        let mut clone_rollouts = 0usize;
        let searched = match &inner {
            Inner::Bgps(b) => {
                let region = space.region(&centre, radius);
                let spent_before = evaluator.spent();
                let search = BgpsSearch {
                    config: b,
                    solver: &clone,
                    space: &region,
                    seed: derived(ctx.seed, k, 1),
                    evaluator_iteration: Some(k),
                    iteration_offset: (k - 1) * b.iterations,
                    rollout_budget: Some(config.inner.budget as u64),
                    marks_best: false,
                    policy_dir: iteration_dir(lake, ctx.run_id, ctx.step_id, k).join("policy"),
                    step_id: ctx.step_id,
                    interrupt,
                };
                let mut log = BgpsLog::new(
                    RecordTarget::of(ctx),
                    format!("{}-{k:03}", evaluator.attempt()),
                );
                let start = region.gait(&vec![0.0; region.dim()]);
                let outcome = bgps_search(&search, &start, &mut evaluator, None, &mut log);
                clone_rollouts = (evaluator.spent() - spent_before) as usize;
                outcome.map(|o| {
                    centre_clone = Some(o.start_objective);
                    (space.coordinates(&o.baseline), o.baseline_objective)
                })
            }
            Inner::BlackBox(black_box) => inner_search(
                black_box,
                space.dim(),
                radius,
                config.inner.budget,
                derived(ctx.seed, k, 1),
                &mut |steps: &[Vec<f64>]| {
                    if interrupt.is_raised() {
                        return Err(StepError::Interrupted);
                    }
                    let gaits: Vec<GaitParams> = steps
                        .iter()
                        .map(|y| space.gait(&shifted(&centre, y, bound)))
                        .collect();
                    let evals = evaluator.evaluate(&clone, &gaits, k, "candidate")?;
                    clone_rollouts += evals.len();
                    for (y, e) in steps.iter().zip(&evals) {
                        if centre_clone.is_none() && y.iter().all(|v| *v == 0.0) {
                            centre_clone = e.objective;
                        }
                    }
                    Ok(evals.iter().map(|e| e.objective).collect())
                },
            )
            .map(|o| (shifted(&centre, &o.best, bound), o.best_value)),
        };
        let (proposal, proposal_clone) = match searched {
            Ok(o) => o,
            Err(e) => {
                evaluator.finish()?;
                return Err(e);
            }
        };
        let predicts_gain = centre_clone.is_some_and(|c| proposal_clone > c);
        // 2. In the CFD: the proposal and samples around it, as the budget allows.
        let mut points = Vec::new();
        if predicts_gain {
            let left = config.budget - cfd_spent;
            points.push(proposal.clone());
            points.extend(samples_around(
                &proposal,
                config.spread * radius,
                config.samples.min(left - 1),
                bound,
                derived(ctx.seed, k, 2),
            ));
        }
        let gaits: Vec<GaitParams> = points.iter().map(|x| space.gait(x)).collect();
        let checks: Vec<Evaluation> = if gaits.is_empty() {
            Vec::new()
        } else {
            evaluator.evaluate(&truth, &gaits, k, "verify")?
        };
        cfd_spent += checks.len();
        let values: Vec<Option<f64>> = checks.iter().map(|e| e.objective).collect();
        // The clone's answers for the samples too (the proposal's is the inner search's best), so that the
        // agreement can be measured where the CFD found the most.
        let samples_clone: Vec<Option<f64>> = if gaits.len() > 1 {
            evaluator
                .evaluate(&clone, &gaits[1..], k, "candidate")?
                .iter()
                .map(|e| e.objective)
                .collect()
        } else {
            Vec::new()
        };
        let clone_values: Vec<Option<f64>> = std::iter::once(Some(proposal_clone))
            .chain(samples_clone.iter().copied())
            .collect();
        // 3. Accept only what the CFD confirms; resize by the agreement at the CFD's best point.
        let best_point = values
            .iter()
            .enumerate()
            .filter_map(|(i, v)| v.map(|v| (i, v)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        let ratio = best_point.map_or(f64::NAN, |i| {
            clone_values[i].map_or(f64::NAN, |m| {
                agreement(centre_cfd, values[i], centre_clone, m)
            })
        });
        let point_name = |i: usize| {
            if i == 0 {
                "proposal".to_string()
            } else {
                format!("sample {i}")
            }
        };
        let chosen = accept(centre_cfd, &values);
        let accepted = chosen.map(point_name);
        let ratio_at = best_point.map(point_name);
        let before = centre_cfd;
        if let Some(i) = chosen {
            centre = points[i].clone();
            centre_cfd = values[i].expect("accepted values are complete");
            centre_rollout = checks[i].rollout.clone();
            evaluator.accept_check(&gaits[i]);
        }
        let next_radius = config.radius.update(radius, ratio, bound);
        evaluator.flush()?;
        // 4. The new CFD rollouts refine the clone, while there is budget left to use it.
        let mut new_gaits_loss = None;
        if !checks.is_empty() && cfd_spent < config.budget {
            let added: Vec<NewGait> = checks
                .iter()
                .enumerate()
                .map(|(i, e)| NewGait {
                    gait: e.gait.clone(),
                    rollout: e.rollout.clone(),
                    rollout_id: e.rollout_id.clone(),
                    reason: e.reason.clone(),
                    source: format!("{ID} {} iteration {k}, {}", ctx.step_id, point_name(i)),
                })
                .collect();
            let (grown, new) = grow_dataset(lake, &data, &added, StartPose::default().heading)?;
            data = grown;
            if !new.is_empty() {
                let mut refined = Vec::new();
                let mut losses = [0.0; 2];
                for (j, parent) in members.iter().enumerate() {
                    let dir =
                        iteration_dir(lake, ctx.run_id, ctx.step_id, k).join(format!("member-{j}"));
                    let r = fine_tune_member(
                        Path::new(parent),
                        &data,
                        &new,
                        &config.fine_tune,
                        derived(ctx.seed, k, 3 + j as u64),
                        &dir,
                        || interrupt.is_raised(),
                    )
                    .map_err(|e| StepError::Other(format!("fine-tuning {parent}: {e}")))?;
                    if interrupt.is_raised() {
                        evaluator.finish()?;
                        return Err(StepError::Interrupted);
                    }
                    let attempt = evaluator.attempt().to_string();
                    wriggler_clone::plugins::record_model(
                        &wriggler_clone::plugins::ModelRecord {
                            lake,
                            run_id: &target_table.0,
                            shard: target_table.2,
                            step: &target_table.1,
                            attempt: &attempt,
                            file_key: &format!("{}-{attempt}-{k:03}-{j}", target_table.1),
                            parent: Some(parent),
                        },
                        &r.meta,
                        r.seconds,
                        &tch::Device::Cpu,
                        &r.checkpoint,
                    )?;
                    losses[0] += r.new_gaits_loss[0] / members.len() as f64;
                    losses[1] += r.new_gaits_loss[1] / members.len() as f64;
                    refined.push(r.checkpoint.display().to_string());
                }
                members = refined;
                new_gaits_loss = Some(losses);
            }
        }
        let record = IterationRecord {
            iteration: k,
            radius,
            next_radius,
            centre_cfd: before,
            centre_clone,
            proposal_clone,
            proposal_cfd: values.first().copied().flatten(),
            samples_cfd: values.iter().skip(1).copied().collect(),
            samples_clone,
            ratio,
            ratio_at,
            accepted,
            cfd_spent,
            clone_rollouts,
            proposal: proposal.clone(),
            centre: centre.clone(),
            best_cfd: centre_cfd,
            best_rollout: centre_rollout.clone(),
            dataset: to_lake_path(&data.dir.display().to_string(), &root),
            members: members.iter().map(|m| to_lake_path(m, &root)).collect(),
            new_gaits_loss,
            seconds: started.elapsed().as_secs_f64(),
        };
        write_iteration(lake, &target_table, evaluator.attempt(), &record, &space)?;
        eprintln!(
            "{} iteration {k}: radius {radius:.3} -> {next_radius:.3}, clone {:+.2}% predicted, CFD {}, best {:.4} mm ({:+.2}% on the start), {cfd_spent}/{} CFD rollouts",
            ctx.step_id,
            centre_clone.map_or(f64::NAN, |c| 100.0 * (proposal_clone / c - 1.0)),
            match record.proposal_cfd {
                Some(v) => format!("{:+.2}%", 100.0 * (v / before - 1.0)),
                // The reason is in the `optimiser` table's row of the proposal.
                None if predicts_gain => "failed on the proposal".to_string(),
                None => "not run".to_string(),
            },
            centre_cfd * 1e3,
            100.0 * (centre_cfd / state.start_cfd - 1.0),
            config.budget
        );
        state.iterations.push(record);
        state.rollouts_spent = evaluator.spent();
        Lake::write_json_atomic(&state_file, &state)?;
        radius = next_radius;
        if !predicts_gain && radius <= config.radius.min {
            eprintln!(
                "{}: the clone predicts no gain within the smallest trust region ({}): stopping",
                ctx.step_id, config.radius.min
            );
            break;
        }
    }
    evaluator.finish()?;
    let best = space.gait(&centre);
    let rollouts = [state.start_rollout.clone(), centre_rollout]
        .into_iter()
        .flatten()
        .collect();
    let mut out = Outputs::new();
    out.insert(
        "gait".into(),
        Artifact::Gait {
            params: best,
            label: format!(
                "{ID} best confirmed in {} after {cfd_spent} CFD rollouts ({:+.2}%)",
                truth.uses(),
                100.0 * (centre_cfd / state.start_cfd - 1.0)
            ),
        },
    );
    out.insert("rollouts".into(), Artifact::Rollouts { rollouts });
    let model_file = checkpoint::checkpoint_file(Path::new(&members[0]));
    let (_, last_meta) =
        checkpoint::read_meta(&model_file).map_err(|e| StepError::Other(e.to_string()))?;
    out.insert(
        "model".into(),
        Artifact::Model {
            path: model_file.display().to_string(),
            content_hash: wriggler_plugin::hash::content_hash(&last_meta),
        },
    );
    out.insert(
        "dataset".into(),
        Artifact::Dataset {
            path: data.dir.display().to_string(),
            content_hash: data.content_hash.clone(),
        },
    );
    Ok(out)
}

/// The `trust_region` table's row of one iteration.
fn write_iteration(
    lake: &Lake,
    (run_id, step_id, shard): &(String, String, u32),
    attempt: &str,
    r: &IterationRecord,
    space: &GaitSpace,
) -> Result<(), StepError> {
    let proposal = space.gait(&r.proposal).to_vector();
    let batch = iteration_batch(step_id, attempt, &[(r, proposal)])
        .map_err(|e| StepError::Other(format!("trust_region table: {e}")))?;
    lake.write_table(
        "trust_region",
        run_id,
        *shard,
        &format!("{step_id}-{attempt}-{:05}", r.iteration),
        &batch,
        &[],
    )?;
    Ok(())
}

/// The `trust_region` rows of iterations (each with its proposal's 12 parameters) of step `step_id`.
fn iteration_batch(
    step_id: &str,
    attempt: &str,
    rows: &[(&IterationRecord, [f64; 12])],
) -> Result<RecordBatch, ArrowError> {
    let n = rows.len();
    let col = |get: fn(&IterationRecord) -> Option<f64>| rows.iter().map(move |(r, _)| get(r));
    let mut b = BatchBuilder::new()
        .text("step", vec![Some(step_id); n])
        .text("attempt", vec![Some(attempt); n])
        .uint("iteration", rows.iter().map(|(r, _)| r.iteration as u64))
        .float("radius", col(|r| Some(r.radius)))
        .float("next_radius", col(|r| Some(r.next_radius)))
        .float("centre_cfd", col(|r| Some(r.centre_cfd)))
        .float("centre_clone", col(|r| r.centre_clone))
        .float("proposal_clone", col(|r| Some(r.proposal_clone)))
        .float("proposal_cfd", col(|r| r.proposal_cfd))
        .float(
            "best_sample_cfd",
            col(|r| r.samples_cfd.iter().flatten().copied().reduce(f64::max)),
        )
        .float(
            "clone_error",
            col(|r| r.proposal_cfd.map(|cfd| (r.proposal_clone - cfd) / cfd)),
        )
        .float("ratio", col(|r| Some(r.ratio).filter(|v| v.is_finite())))
        .text("ratio_at", rows.iter().map(|(r, _)| r.ratio_at.as_deref()))
        .text("accepted", rows.iter().map(|(r, _)| r.accepted.as_deref()))
        .float("best_cfd", col(|r| Some(r.best_cfd)))
        .uint("cfd_spent", rows.iter().map(|(r, _)| r.cfd_spent as u64))
        .uint(
            "clone_rollouts",
            rows.iter().map(|(r, _)| r.clone_rollouts as u64),
        )
        .float(
            "new_gaits_loss_before",
            col(|r| r.new_gaits_loss.map(|l| l[0])),
        )
        .float(
            "new_gaits_loss_after",
            col(|r| r.new_gaits_loss.map(|l| l[1])),
        )
        .text(
            "model",
            rows.iter()
                .map(|(r, _)| r.members.first().map(String::as_str)),
        )
        .text(
            "dataset",
            rows.iter().map(|(r, _)| Some(r.dataset.as_str())),
        )
        .float("seconds", col(|r| Some(r.seconds)));
    for (k, name) in GaitParams::NAMES.iter().enumerate() {
        b = b.float(name, rows.iter().map(|(_, p)| Some(p[k])));
    }
    b.build()
}

/// The `trust_region` table's columns.
pub(crate) fn trust_region_schema() -> SchemaRef {
    iteration_batch("", "", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}
