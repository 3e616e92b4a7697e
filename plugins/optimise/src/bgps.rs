//! `optimiser/bgps-ppo`: Baseline Guided Policy Search (Hu & Dear) as the paper uses it, and in gait
//! coordinates.
//!
//! Per iteration: PPO trains an agent on the baseline gait for `updates_per_iteration` updates (from
//! `min_updates` on, an iteration may end early once the mean-action episode beats the baseline by
//! `margin`). Its mean-action episode gives the candidate: with `env.action: joints` (the paper's) the
//! augmented angles theta*(s,t) of the last period fitted back to the parameters ([`crate::fitter`]); with
//! `env.action: tangent` the gait of the last decision, which the fit recovers exactly. The fitted step dp
//! from the baseline is searched along (`line_search`: p + alpha dp, the opposite direction included) on the
//! training solver; the points that beat the baseline there are checked on `verify` in order of promise
//! ([`Verification`], at most `verify_per_iteration` per iteration and `verify_budget` per run), and the first
//! one confirmed becomes the new baseline. The agent is then re-centred on it (its mean action shifted by the
//! step it made), so that its next actions start from the new baseline rather than add the step again.
//!
//! Lake records: every PPO episode in `episodes`, every PPO update in `ppo_updates` (losses, explained
//! variance, KL, clip fraction, entropy, action std), every candidate in `bgps_candidates` (the drops
//! between the agent's episode, its last step repeated from rest, the fitted gait and the line search),
//! every gait rollout in `optimiser` with the rollouts spent so far (each training episode counts as one
//! rollout), and the policy checkpoint under `models/`.
//!
//! The search itself is [`bgps_search`], which `optimiser/trust-region` also runs on its clone inside the
//! trust region.

use crate::evaluate::{
    Evaluator, Objective, StepSolvers, Verification, check_disagreement_weight,
    check_disagreement_wiring,
};
use crate::fitter::{FitterConfig, fit_gait};
use crate::ppo::env::{Env, Episode, VecEnv};
use crate::ppo::{Ppo, PpoConfig, UpdateStats};
use crate::space::{GaitSpace, SearchConfig};
use crate::swim::{ActionMode, BaselineProfile, RewardMode, SwimEnv, SwimEnvConfig, run_episode};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::time::Instant;
use wriggler_lake::BatchBuilder;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::error::ArrowError;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    SlotSpec, SolverSpec, StepContext, StepError, input_gait, register_plugin,
};
use wriggler_swimmer::GaitParams;

/// `optimiser/bgps-ppo`.
pub struct BgpsPlugin;

/// Settings of `optimiser/bgps-ppo`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BgpsConfig {
    /// The solver the agent trains on and candidates are evaluated with. Default `solver/ib-lbm`.
    pub solver: SolverSpec,
    /// A second solver that must confirm every improvement before it is accepted (multi-fidelity: train on
    /// `solver/surrogate`, verify on `solver/ib-lbm`). Default none.
    pub verify: Option<SolverSpec>,
    /// Most rollouts on `verify` per run, the start's included. Default 10.
    pub verify_budget: usize,
    /// Most candidates checked on `verify` per iteration. Default 1.
    pub verify_per_iteration: usize,
    /// The RL environment (action mode, episode length, rewards, observation).
    pub env: SwimEnvConfig,
    /// The search box (as the black-box optimisers'): the parameters that move and how far; `tangent`
    /// actions move in it, and every candidate is clamped into it.
    pub search: SearchConfig,
    /// PPO hyperparameters (stable-baselines3 defaults except `n_steps` 200 and `n_envs` 2 here).
    pub ppo: PpoConfig,
    /// Outer iterations: rounds of train, fit, line search, verify, accept. Default 3.
    pub iterations: usize,
    /// PPO updates per iteration at most. Default 20.
    pub updates_per_iteration: usize,
    /// PPO updates before the mean-action episode is first compared with the baseline in an iteration
    /// (set it to `updates_per_iteration` to always train that many). Default 5.
    pub min_updates: usize,
    /// The mean-action episode must beat the baseline's objective by this fraction to end an iteration
    /// early. Default 0.01.
    pub margin: f64,
    /// Multiples alpha of the fitted step dp tried on the training solver, p + alpha dp; negative values
    /// try the opposite direction. Default [1, 0.5, 2, -1].
    pub line_search: Vec<f64>,
    /// The gait fitter. Default: Adam as in `fitter/gait`, fitting `p01`..`p11`; it must fit the
    /// parameters of `search.vary` (`tangent`) or some of them (`joints`).
    pub fitter: FitterConfig,
    /// A saved policy (`policy.json` of an earlier run) to start from instead of a fresh one.
    pub policy: Option<String>,
    /// With an ensemble `solver` (several models): every gait evaluated on it (the start, the line-search
    /// points) is also run by each member alone, and its objective is the ensemble's minus this weight
    /// times the members' standard deviation, so that candidates where the members disagree (where the
    /// clone is guessing) lose. The PPO episodes are not penalised. 0 records the spread only. Default none.
    pub disagreement_weight: Option<f64>,
    /// Rollouts evaluated at once; 0 = one per core. Default 0.
    pub parallel: usize,
}

impl Default for BgpsConfig {
    fn default() -> Self {
        Self {
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            verify: None,
            verify_budget: 10,
            verify_per_iteration: 1,
            env: SwimEnvConfig::default(),
            search: SearchConfig::default(),
            ppo: PpoConfig {
                n_steps: 200,
                n_envs: 2,
                ..PpoConfig::default()
            },
            iterations: 3,
            updates_per_iteration: 20,
            min_updates: 5,
            margin: 0.01,
            line_search: vec![1.0, 0.5, 2.0, -1.0],
            fitter: FitterConfig {
                fit: GaitParams::NAMES[..11]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                ..FitterConfig::default()
            },
            policy: None,
            disagreement_weight: None,
            parallel: 0,
        }
    }
}

impl BgpsConfig {
    fn solvers(&self) -> StepSolvers<'_> {
        StepSolvers::optimiser(&self.solver, self.verify.as_ref())
    }

    fn objective(&self) -> Objective {
        Objective {
            cycles: self.env.cycles,
            transient_cycles: self.env.transient_cycles,
        }
    }
}

struct EpisodeRow {
    iteration: u64,
    kind: &'static str,
    episode: u64,
    env: u64,
    total_steps: u64,
    episode_return: f64,
    objective: Option<f64>,
    length: u64,
    baseline_objective: f64,
    failure: Option<String>,
    seconds: f64,
}

struct UpdateRow {
    iteration: u64,
    update: u64,
    stats: UpdateStats,
    reward_std: Option<f64>,
    seconds: f64,
}

/// What became of one iteration's candidate (a row of `bgps_candidates`).
#[derive(Default)]
struct CandidateRow {
    iteration: u64,
    updates: u64,
    baseline_objective: f64,
    episode_objective: f64,
    repeated_objective: Option<f64>,
    fit_rmse: Option<f64>,
    residual_rmse: Option<f64>,
    tangent_fit_error: Option<f64>,
    step_norm: Option<f64>,
    solver_baseline: f64,
    fitted_objective: Option<f64>,
    opposite_objective: Option<f64>,
    line_search: String,
    chosen_alpha: Option<f64>,
    verified_objective: Option<f64>,
    accepted: bool,
    reason: Option<String>,
}

/// The step's `episodes`, `ppo_updates` and `bgps_candidates` rows, written in files of their own at least
/// once per PPO update.
pub struct BgpsLog<'a> {
    target: RecordTarget<'a>,
    episodes: Vec<EpisodeRow>,
    updates: Vec<UpdateRow>,
    candidates: Vec<CandidateRow>,
    files: usize,
    attempt: String,
}

impl<'a> BgpsLog<'a> {
    /// A log of the step `target`, its files named after `attempt`.
    pub fn new(target: RecordTarget<'a>, attempt: String) -> Self {
        Self {
            target,
            episodes: Vec::new(),
            updates: Vec::new(),
            candidates: Vec::new(),
            files: 0,
            attempt,
        }
    }

    fn write(&mut self, table: &str, batch: RecordBatch) -> Result<(), StepError> {
        self.target.lake.write_table(
            table,
            self.target.run_id,
            self.target.shard,
            &format!("{}-{}-{:05}", self.target.step_id, self.attempt, self.files),
            &batch,
            &[],
        )?;
        self.files += 1;
        Ok(())
    }

    /// Writes the rows gathered so far.
    pub fn flush(&mut self) -> Result<(), StepError> {
        let step = self.target.step_id;
        if !self.episodes.is_empty() {
            let rows = std::mem::take(&mut self.episodes);
            let batch = episodes_batch(step, &rows)
                .map_err(|e| StepError::Other(format!("episodes table: {e}")))?;
            self.write("episodes", batch)?;
        }
        if !self.updates.is_empty() {
            let rows = std::mem::take(&mut self.updates);
            let batch = updates_batch(step, &rows)
                .map_err(|e| StepError::Other(format!("ppo_updates table: {e}")))?;
            self.write("ppo_updates", batch)?;
        }
        if !self.candidates.is_empty() {
            let rows = std::mem::take(&mut self.candidates);
            let batch = candidates_batch(step, &rows)
                .map_err(|e| StepError::Other(format!("bgps_candidates table: {e}")))?;
            self.write("bgps_candidates", batch)?;
        }
        Ok(())
    }
}

/// The `episodes` rows of step `step_id`.
fn episodes_batch(step_id: &str, rows: &[EpisodeRow]) -> Result<RecordBatch, ArrowError> {
    let n = rows.len();
    BatchBuilder::new()
        .text("step", vec![Some(step_id); n])
        .uint("iteration", rows.iter().map(|r| r.iteration))
        .text("kind", rows.iter().map(|r| Some(r.kind)))
        .uint("episode", rows.iter().map(|r| r.episode))
        .uint("env", rows.iter().map(|r| r.env))
        .uint("total_steps", rows.iter().map(|r| r.total_steps))
        .float("return", rows.iter().map(|r| Some(r.episode_return)))
        .float("displacement", rows.iter().map(|r| r.objective))
        .uint("length", rows.iter().map(|r| r.length))
        .float(
            "baseline_return",
            rows.iter().map(|r| Some(r.baseline_objective)),
        )
        .text(
            "status",
            rows.iter().map(|r| {
                Some(if r.failure.is_some() {
                    "failed"
                } else {
                    "complete"
                })
            }),
        )
        .text("reason", rows.iter().map(|r| r.failure.as_deref()))
        .float("seconds", rows.iter().map(|r| Some(r.seconds)))
        .build()
}

/// The `ppo_updates` rows of step `step_id`.
fn updates_batch(step_id: &str, rows: &[UpdateRow]) -> Result<RecordBatch, ArrowError> {
    let n = rows.len();
    let f = |g: fn(&UpdateStats) -> f64| rows.iter().map(move |r| Some(g(&r.stats)));
    BatchBuilder::new()
        .text("step", vec![Some(step_id); n])
        .uint("iteration", rows.iter().map(|r| r.iteration))
        .uint("update", rows.iter().map(|r| r.update))
        .uint(
            "total_steps",
            rows.iter().map(|r| r.stats.total_steps as u64),
        )
        .float("policy_loss", f(|s| s.policy_loss))
        .float("value_loss", f(|s| s.value_loss))
        .float("entropy", f(|s| s.entropy))
        .float("approx_kl", f(|s| s.approx_kl))
        .float("clip_fraction", f(|s| s.clip_fraction))
        .float("explained_variance", f(|s| s.explained_variance))
        .float("action_std", f(|s| s.action_std))
        .float("reward_std", rows.iter().map(|r| r.reward_std))
        .float("seconds", rows.iter().map(|r| Some(r.seconds)))
        .build()
}

/// The `bgps_candidates` rows of step `step_id`.
fn candidates_batch(step_id: &str, rows: &[CandidateRow]) -> Result<RecordBatch, ArrowError> {
    let n = rows.len();
    BatchBuilder::new()
        .text("step", vec![Some(step_id); n])
        .uint("iteration", rows.iter().map(|r| r.iteration))
        .uint("updates", rows.iter().map(|r| r.updates))
        .float(
            "baseline_objective",
            rows.iter().map(|r| Some(r.baseline_objective)),
        )
        .float(
            "episode_objective",
            rows.iter().map(|r| Some(r.episode_objective)),
        )
        .float(
            "repeated_objective",
            rows.iter().map(|r| r.repeated_objective),
        )
        .float("fit_rmse", rows.iter().map(|r| r.fit_rmse))
        .float("residual_rmse", rows.iter().map(|r| r.residual_rmse))
        .float(
            "tangent_fit_error",
            rows.iter().map(|r| r.tangent_fit_error),
        )
        .float("step_norm", rows.iter().map(|r| r.step_norm))
        .float(
            "solver_baseline",
            rows.iter().map(|r| Some(r.solver_baseline)),
        )
        .float("fitted_objective", rows.iter().map(|r| r.fitted_objective))
        .float(
            "opposite_objective",
            rows.iter().map(|r| r.opposite_objective),
        )
        .text(
            "line_search",
            rows.iter().map(|r| Some(r.line_search.as_str())),
        )
        .float("chosen_alpha", rows.iter().map(|r| r.chosen_alpha))
        .float(
            "verified_objective",
            rows.iter().map(|r| r.verified_objective),
        )
        .boolean("accepted", rows.iter().map(|r| r.accepted))
        .text("reason", rows.iter().map(|r| r.reason.as_deref()))
        .build()
}

/// The `episodes` table's columns.
pub(crate) fn episodes_schema() -> SchemaRef {
    episodes_batch("", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}

/// The `ppo_updates` table's columns.
pub(crate) fn ppo_updates_schema() -> SchemaRef {
    updates_batch("", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}

/// The `bgps_candidates` table's columns.
pub(crate) fn bgps_candidates_schema() -> SchemaRef {
    candidates_batch("", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}

fn other(e: String) -> StepError {
    StepError::Other(e)
}

/// The index, in an episode of `n` steps of `per` steps per cycle, of the last cycle's step at the phase of
/// step `k` (the last cycle's actions repeated from rest).
fn last_cycle_step(n: usize, per: usize, k: usize) -> usize {
    let first = n.saturating_sub(per);
    (first..n).find(|i| i % per == k % per).unwrap_or(n - 1)
}

impl Plugin for BgpsPlugin {
    type Config = BgpsConfig;
    const KIND: PluginKind = PluginKind::Optimiser;
    const NAME: &'static str = "bgps-ppo";
    const DESCRIPTION: &'static str = "Baseline Guided Policy Search: PPO on the baseline gait (joint residuals or gait-coordinate steps), fitted back, line-searched, accepted when the verifying solver confirms";

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "the starting baseline gait (default: the larva gait)",
            ),
            crate::plugins::model_slot(),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::required("gait", ArtifactType::Gait, "the last accepted baseline"),
            SlotSpec::required(
                "rollouts",
                ArtifactType::Rollouts,
                "the rollouts of the starting and of every accepted baseline",
            ),
        ]
    }

    fn check_wiring(
        config: &Self::Config,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        check_disagreement_wiring(config.disagreement_weight, &config.solver, connected)
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.solvers().check()?;
        config.env.check().map_err(|i| i.under("env"))?;
        config.search.check().map_err(|i| i.under("search"))?;
        config.ppo.check().map_err(|i| i.under("ppo"))?;
        config.fitter.check().map_err(|i| i.under("fitter"))?;
        let fits_all = config
            .search
            .vary
            .iter()
            .all(|p| config.fitter.fit.contains(p));
        let within = config
            .fitter
            .fit
            .iter()
            .all(|p| config.search.vary.contains(p));
        match config.env.action {
            ActionMode::Tangent if !(fits_all && within) => {
                return Err(ConfigIssue::at(
                    "env.action",
                    format!(
                        "`tangent` moves the parameters of search.vary [{}], so fitter.fit must name the same ones, not [{}]",
                        config.search.vary.join(", "),
                        config.fitter.fit.join(", ")
                    ),
                ));
            }
            ActionMode::Tangent if config.search.vary.iter().any(|p| p == "p12") => {
                return Err(ConfigIssue::at(
                    "env.action",
                    "`tangent` cannot move p12 (omega): a new omega mid-episode would jump the phase; leave p12 out of search.vary",
                ));
            }
            ActionMode::Joints if !within => {
                return Err(ConfigIssue::at(
                    "fitter.fit",
                    format!(
                        "fits parameters outside search.vary [{}]: the fitted gait must stay in the search box",
                        config.search.vary.join(", ")
                    ),
                ));
            }
            _ => {}
        }
        if config.iterations == 0 || config.updates_per_iteration == 0 {
            return Err(ConfigIssue::at(
                if config.iterations == 0 {
                    "iterations"
                } else {
                    "updates_per_iteration"
                },
                "must be at least 1",
            ));
        }
        if config.min_updates > config.updates_per_iteration {
            return Err(ConfigIssue::at(
                "min_updates",
                format!(
                    "must not exceed updates_per_iteration ({})",
                    config.updates_per_iteration
                ),
            ));
        }
        if !(config.margin.is_finite() && config.margin >= 0.0) {
            return Err(ConfigIssue::at("margin", "must be >= 0"));
        }
        if config.line_search.is_empty() {
            return Err(ConfigIssue::at(
                "line_search",
                "name at least one multiple alpha of the fitted step (e.g. [1, 0.5, 2, -1])",
            ));
        }
        if let Some((k, a)) = config
            .line_search
            .iter()
            .enumerate()
            .find(|(_, a)| !(a.is_finite() && **a != 0.0))
        {
            return Err(ConfigIssue::at(
                &format!("line_search[{k}]"),
                format!("must be finite and not 0 (0 is the baseline itself), got {a}"),
            ));
        }
        if config.verify.is_some() && config.verify_budget < 2 {
            return Err(ConfigIssue::at(
                "verify_budget",
                format!(
                    "must be at least 2 (the start and one candidate), got {}",
                    config.verify_budget
                ),
            ));
        }
        check_disagreement_weight(config.disagreement_weight)?;
        if config.verify_per_iteration == 0 {
            return Err(ConfigIssue::at(
                "verify_per_iteration",
                "must be at least 1",
            ));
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
        let start = input_gait(inputs)?;
        let (solver, verify) = config.solvers().bind(inputs)?;
        let space = GaitSpace::new(&start, &config.search)
            .map_err(|e| StepError::Config(ConfigIssue::at("search.vary", e)))?;
        let target = RecordTarget::of(ctx);
        let started = Instant::now();
        let mut evaluator = Evaluator::new(
            target,
            "optimiser/bgps-ppo",
            config.objective(),
            config.parallel,
            false,
        )?;
        if let Some(weight) = config.disagreement_weight {
            evaluator
                .penalise_disagreement(&solver, weight)
                .map_err(|e| StepError::Config(ConfigIssue::at("disagreement_weight", e)))?;
        }
        let mut log = BgpsLog::new(
            target,
            chrono::Utc::now().format("%Y%m%dT%H%M%S%3f").to_string(),
        );
        let mut verification = verify
            .clone()
            .map(|v| Verification::new(v, config.verify_budget));
        let search = BgpsSearch {
            config,
            solver: &solver,
            space: &space,
            seed: ctx.seed,
            evaluator_iteration: None,
            iteration_offset: 0,
            rollout_budget: None,
            marks_best: true,
            policy_dir: ctx
                .lake
                .root()
                .join("models")
                .join(format!("run={}", ctx.run_id))
                .join(ctx.step_id),
            step_id: ctx.step_id,
            interrupt: ctx.interrupt,
        };
        let outcome = match bgps_search(
            &search,
            &start,
            &mut evaluator,
            verification.as_mut(),
            &mut log,
        ) {
            Ok(o) => o,
            Err(e) => {
                log.flush()?;
                evaluator.finish()?;
                return Err(e);
            }
        };
        let verified = verification.as_ref().map(|v| {
            format!(
                " (on {}: start {}, best confirmed {}, {} checks)",
                v.uses(),
                v.start()
                    .map_or("-".into(), |x| format!("{:.4} mm", x * 1e3)),
                v.best()
                    .and_then(|b| b.objective)
                    .map_or("none".into(), |x| format!("{:.4} mm", x * 1e3)),
                evaluator.verified()
            )
        });
        let spent = evaluator.finish()?;
        eprintln!(
            "{}: {} accepted of {} iterations, displacement {:.4} mm{}, {spent} rollouts ({} episodes), {:.0} s{}",
            ctx.step_id,
            outcome.accepted,
            config.iterations,
            outcome.baseline_objective * 1e3,
            verified.unwrap_or_default(),
            outcome.episodes,
            started.elapsed().as_secs_f64(),
            outcome
                .stop_reason
                .map_or(String::new(), |r| format!("; stopped: {r}")),
        );
        let mut out = Outputs::new();
        out.insert(
            "gait".into(),
            Artifact::Gait {
                params: outcome.baseline,
                label: format!("bgps-ppo ({} accepted)", outcome.accepted),
            },
        );
        out.insert(
            "rollouts".into(),
            Artifact::Rollouts {
                rollouts: outcome.accepted_rollouts,
            },
        );
        Ok(out)
    }
}

/// What a BGPS search is given besides its settings: the solver it trains on, the box it moves in, and where
/// and under which numbers its records go. `optimiser/bgps-ppo` gives it the step's; an enclosing loop (the
/// trust region of `optimiser/trust-region`) gives it a clone, a region around its centre and a budget.
pub struct BgpsSearch<'a> {
    /// The settings (`solver`, `verify`, `verify_budget`, `search` and `parallel` are the caller's business).
    pub config: &'a BgpsConfig,
    /// The solver the agent trains on and the line search runs on.
    pub solver: &'a SolverSpec,
    /// The box the gaits move in (`tangent` actions are steps of `env.tangent_step` times its `bound()`).
    pub space: &'a GaitSpace,
    /// Seeds the agent's initial weights, its action noise and its environments.
    pub seed: u64,
    /// The iteration written in `optimiser` rows instead of BGPS's own (an enclosing loop's).
    pub evaluator_iteration: Option<usize>,
    /// BGPS's iterations are numbered from `iteration_offset + 1` in its own tables (`episodes`,
    /// `ppo_updates`, `bgps_candidates`), so that the rounds of an enclosing loop do not share numbers.
    pub iteration_offset: usize,
    /// No new iteration starts once the search has spent this many rollouts.
    pub rollout_budget: Option<u64>,
    /// Whether accepted baselines become the best of the `optimiser` table (false where an enclosing loop
    /// decides what counts, as the trust region does with the CFD).
    pub marks_best: bool,
    /// Where the policy checkpoint is saved after every iteration.
    pub policy_dir: std::path::PathBuf,
    /// The step, for progress messages.
    pub step_id: &'a str,
    /// Stops the search between PPO updates.
    pub interrupt: &'a wriggler_plugin::Interrupt,
}

/// Where a BGPS search ended.
pub struct BgpsOutcome {
    /// The starting gait's objective on the training solver.
    pub start_objective: f64,
    /// The last accepted baseline (the start if none was).
    pub baseline: GaitParams,
    /// Its objective on the training solver.
    pub baseline_objective: f64,
    /// Candidates accepted.
    pub accepted: usize,
    /// The training solver's rollouts of the start and of every accepted baseline.
    pub accepted_rollouts: Vec<wriggler_plugin::RolloutRef>,
    /// PPO episodes run.
    pub episodes: u64,
    /// Why the search stopped before its last iteration, if it did.
    pub stop_reason: Option<String>,
}

/// Runs BGPS from `start`: the start on the training solver (and on the verifying one, with a
/// `verification`), then `config.iterations` rounds of train, fit, line search, verify, accept, re-centre.
/// Rollouts go through `evaluator`, PPO's records into `log` (flushed as they come).
pub fn bgps_search(
    search: &BgpsSearch<'_>,
    start: &GaitParams,
    evaluator: &mut Evaluator<'_>,
    mut verification: Option<&mut Verification>,
    log: &mut BgpsLog<'_>,
) -> Result<BgpsOutcome, StepError> {
    let config = search.config;
    let solver = search.solver;
    let space = search.space;
    let started = Instant::now();
    let spent_before = evaluator.spent();
    let own = |iteration: usize| search.evaluator_iteration.unwrap_or(iteration);
    let label = |iteration: usize| (search.iteration_offset + iteration) as u64;

    // The starting baseline, in the lake and on the verifying solver.
    let mut baseline = start.clone();
    let first = evaluator.evaluate(solver, std::slice::from_ref(&baseline), own(0), "candidate")?;
    let (Some(start_objective), Some(first_rollout)) =
        (first[0].objective, first[0].rollout.clone())
    else {
        return Err(StepError::Other(format!(
            "the starting gait fails on {}: {}",
            solver.uses(),
            first[0].reason.clone().unwrap_or_default()
        )));
    };
    let mut baseline_objective = start_objective;
    if search.marks_best {
        evaluator.accept();
    }
    if let Some(v) = verification.as_deref_mut()
        && v.check_start(evaluator, &baseline)?.is_none()
    {
        return Err(StepError::Other(format!(
            "the starting gait fails on the verifying solver {}",
            v.uses()
        )));
    }
    let mut accepted_rollouts = vec![first_rollout];

    // The environments: n_envs for training and one for the mean-action episodes and diagnostics.
    let make_env = |gait: &GaitParams, profile: BaselineProfile| -> Result<SwimEnv, StepError> {
        SwimEnv::new(solver.build()?, gait, &config.env, space, profile).map_err(other)
    };
    let mut check_env = make_env(&baseline, BaselineProfile::unmeasured())?;
    let mut profile = check_env.measure_baseline().map_err(other)?;
    evaluator.add_spent(1);
    check_env.set_profile(profile.clone()).map_err(other)?;
    let envs = (0..config.ppo.n_envs)
        .map(|_| make_env(&baseline, profile.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let observation = check_env.observation_names();
    let mut ppo = Ppo::new(
        &config.ppo,
        VecEnv::new(envs, search.seed).map_err(other)?,
        search.seed,
    )
    .map_err(other)?;
    if let Some(path) = &config.policy {
        ppo.load(std::path::Path::new(path), &observation)
            .map_err(|e| StepError::Config(ConfigIssue::at("policy", e)))?;
    }
    let unit = config.env.tangent_step * space.bound();
    let per_cycle = config.env.steps_per_cycle();

    let mut episodes = 0u64;
    let mut accepted = 0usize;
    let mut stop_reason = None;
    for iteration in 1..=config.iterations {
        if let Some(v) = verification.as_deref()
            && v.remaining(evaluator) == 0
        {
            stop_reason = Some(format!(
                "the verify budget ({} rollouts on {}) is spent",
                config.verify_budget,
                v.uses()
            ));
            break;
        }
        if let Some(budget) = search.rollout_budget
            && evaluator.spent() - spent_before >= budget
        {
            stop_reason = Some(format!("the budget of {budget} rollouts is spent"));
            break;
        }
        // Train, then the mean-action episode (recorded for the fit).
        let mut outcome = None;
        for update in 1..=config.updates_per_iteration {
            if search.interrupt.is_raised() {
                return Err(StepError::Interrupted);
            }
            let mut finished: Vec<Episode> = Vec::new();
            let stats = ppo
                .iterate(&mut |e| finished.push(e.clone()))
                .map_err(other)?;
            let total_steps = ppo.total_steps() as u64;
            for e in finished {
                episodes += 1;
                log.episodes.push(EpisodeRow {
                    iteration: label(iteration),
                    kind: "training",
                    episode: e.index as u64,
                    env: e.env as u64,
                    total_steps,
                    episode_return: e.episode_return,
                    // The objective follows from the return: the sum of relative rewards is the
                    // percent gain over the baseline's rewarded displacement.
                    objective: e.failure.is_none().then(|| match config.env.reward {
                        RewardMode::Relative => profile.rewarded * (1.0 + e.episode_return / 100.0),
                        RewardMode::Displacement => e.episode_return,
                    }),
                    length: e.length as u64,
                    baseline_objective: profile.rewarded,
                    failure: e.failure,
                    seconds: started.elapsed().as_secs_f64(),
                });
                evaluator.add_spent(1);
            }
            log.updates.push(UpdateRow {
                iteration: label(iteration),
                update: update as u64,
                stats,
                reward_std: ppo.reward_normaliser().map(|n| n.stats().var.sqrt()),
                seconds: started.elapsed().as_secs_f64(),
            });
            let last = update == config.updates_per_iteration;
            if update < config.min_updates && !last {
                log.flush()?;
                continue;
            }
            check_env.record_angles(true);
            let result = run_episode(&mut check_env, &mut |obs, _| ppo.act(obs)).map_err(other)?;
            evaluator.add_spent(1);
            log.episodes.push(EpisodeRow {
                iteration: label(iteration),
                kind: "deterministic",
                episode: episodes,
                env: config.ppo.n_envs as u64,
                total_steps,
                episode_return: result.episode_return,
                objective: Some(result.objective),
                length: config.env.episode_steps() as u64,
                baseline_objective: profile.rewarded,
                failure: result.failure.clone(),
                seconds: started.elapsed().as_secs_f64(),
            });
            log.flush()?;
            let beats = result.failure.is_none()
                && result.objective > profile.rewarded + config.margin * profile.rewarded.abs();
            if beats || last {
                outcome = Some((update, result));
                break;
            }
        }
        let (updates, result) = outcome.expect("the last update always ends the loop");
        let samples = check_env.fitted_samples();
        let actions = check_env.applied_actions().to_vec();
        let last_gait = check_env.last_gait().cloned();
        check_env.record_angles(false);
        let mut row = CandidateRow {
            iteration: label(iteration),
            updates: updates as u64,
            baseline_objective: profile.rewarded,
            episode_objective: result.objective,
            solver_baseline: baseline_objective,
            ..CandidateRow::default()
        };
        if let Some(reason) = result.failure {
            row.reason = Some(format!("the mean-action episode failed: {reason}"));
            log.candidates.push(row);
            log.flush()?;
            continue;
        }

        // Fit theta* back to the parameters; the step dp from the baseline in the search coordinates.
        let fit = match samples
            .ok_or_else(|| "no angles recorded".to_string())
            .and_then(|s| fit_gait(&baseline, &s, &config.fitter))
        {
            Ok(f) => f,
            Err(e) => {
                row.reason = Some(format!("fit failed: {e}"));
                log.candidates.push(row);
                log.flush()?;
                continue;
            }
        };
        row.fit_rmse = Some(fit.rmse);
        row.residual_rmse = Some(fit.initial_rmse);
        let centre = space.coordinates(&baseline);
        let mut fitted = space.coordinates(&fit.params);
        space.clamp(&mut fitted);
        // The tangent agent's last gait against its fit, in units of each parameter's scale.
        if let Some(g) = &last_gait {
            let want = space.coordinates(g);
            row.tangent_fit_error = Some(
                fitted
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max),
            );
        }
        let dp: Vec<f64> = fitted.iter().zip(&centre).map(|(f, c)| f - c).collect();
        row.step_norm = Some(dp.iter().map(|d| d * d).sum::<f64>().sqrt());
        eprintln!(
            "{}: BGPS iteration {}: mean-action episode {:.4} mm against the baseline's {:.4} mm; theta* fitted to RMS {:.2e} rad (residual {:.2e} rad), step {:.3} box units",
            search.step_id,
            label(iteration),
            result.objective * 1e3,
            profile.rewarded * 1e3,
            fit.rmse,
            fit.initial_rmse,
            row.step_norm.unwrap_or(0.0) / space.bound(),
        );

        // The last cycle of actions repeated from rest: what the episode's end is worth as a gait.
        let n = actions.len();
        let repeated = run_episode(&mut check_env, &mut |_, k| {
            actions[last_cycle_step(n, per_cycle, k)].clone()
        })
        .map_err(other)?;
        evaluator.add_spent(1);
        row.repeated_objective = repeated.failure.is_none().then_some(repeated.objective);

        // The line search along dp on the training solver.
        let points: Vec<GaitParams> = config
            .line_search
            .iter()
            .map(|&alpha| {
                let x: Vec<f64> = centre.iter().zip(&dp).map(|(c, d)| c + alpha * d).collect();
                space.gait(&x)
            })
            .collect();
        let evals = evaluator.evaluate(solver, &points, own(iteration), "candidate")?;
        let of_alpha = |want: f64| {
            config
                .line_search
                .iter()
                .position(|&a| a == want)
                .and_then(|i| evals[i].objective)
        };
        row.fitted_objective = of_alpha(1.0);
        row.opposite_objective = of_alpha(-1.0);
        row.line_search = config
            .line_search
            .iter()
            .zip(&evals)
            .map(|(a, e)| {
                format!(
                    "{a}: {}",
                    e.objective
                        .map_or("failed".to_string(), |v| format!("{:.4} mm", v * 1e3))
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        let mut order: Vec<usize> = (0..points.len())
            .filter(|&i| evals[i].objective.is_some_and(|v| v > baseline_objective))
            .collect();
        order.sort_by(|&a, &b| {
            evals[b]
                .objective
                .unwrap()
                .total_cmp(&evals[a].objective.unwrap())
        });
        let chosen = match verification.as_deref_mut() {
            Some(v) => {
                let mut chosen = None;
                for &i in order.iter().take(config.verify_per_iteration) {
                    let Some((value, confirmed)) =
                        v.check(evaluator, &points[i], own(iteration))?
                    else {
                        break;
                    };
                    row.verified_objective = value;
                    if confirmed {
                        chosen = Some(i);
                        break;
                    }
                }
                chosen
            }
            None => order.first().copied(),
        };
        if order.is_empty() {
            row.reason =
                Some("no line-search point beat the baseline on the training solver".into());
        } else if chosen.is_none() && verification.is_some() {
            row.reason = Some("not confirmed on the verifying solver".into());
        }
        if let Some(i) = chosen {
            let alpha = config.line_search[i];
            if search.marks_best {
                evaluator.accept_gait(&points[i]);
            }
            accepted += 1;
            row.accepted = true;
            row.chosen_alpha = Some(alpha);
            baseline = points[i].clone();
            baseline_objective = evals[i].objective.expect("an improving point");
            accepted_rollouts.extend(evals[i].rollout.clone());
            // Re-centre the agent: its mean action already made the step now in the baseline.
            let shift: Vec<f64> = match config.env.action {
                ActionMode::Tangent => dp.iter().map(|d| alpha * d / unit).collect(),
                ActionMode::Joints => {
                    let period = &actions[n.saturating_sub(per_cycle)..];
                    (0..check_env.action_size())
                        .map(|j| {
                            alpha * period.iter().map(|a| a[j]).sum::<f64>()
                                / period.len().max(1) as f64
                        })
                        .collect()
                }
            };
            ppo.shift_action_mean(&shift).map_err(other)?;
            check_env
                .set_baseline(&baseline, BaselineProfile::unmeasured())
                .map_err(other)?;
            profile = check_env.measure_baseline().map_err(other)?;
            evaluator.add_spent(1);
            check_env.set_profile(profile.clone()).map_err(other)?;
            for env in ppo.envs_mut().envs_mut() {
                env.set_baseline(&baseline, profile.clone())
                    .map_err(other)?;
            }
            ppo.reset_envs().map_err(other)?;
        }
        log.candidates.push(row);
        log.flush()?;
        evaluator.flush()?;
        let meta = ppo.meta(
            observation.clone(),
            json!({"baseline": baseline, "iteration": iteration, "env": config.env}),
        );
        ppo.save(&search.policy_dir, &meta).map_err(other)?;
    }
    let meta = ppo.meta(
        observation.clone(),
        json!({"baseline": baseline, "env": config.env, "stopped": stop_reason}),
    );
    ppo.save(&search.policy_dir, &meta).map_err(other)?;
    log.flush()?;
    Ok(BgpsOutcome {
        start_objective,
        baseline,
        baseline_objective,
        accepted,
        accepted_rollouts,
        episodes,
        stop_reason,
    })
}

register_plugin!(BgpsPlugin);
