//! `optimiser/bgps-ppo`: Baseline Guided Policy Search (Hu & Dear) as the paper uses it.
//!
//! Per iteration: PPO trains an agent that adds joint-angle residuals to the baseline gait until its
//! deterministic (mean-action) episode travels further along the baseline's direction than the baseline
//! itself; the augmented angles theta*(s,t) of that episode's last period are fitted back to the 12
//! parameters ([`crate::fitter`]); the fitted gait is run as a rollout, and becomes the new baseline only if
//! it really travels further — and, with `verify:`, if a second solver (the CFD behind a surrogate) confirms
//! it. The agent keeps its weights across iterations; its residuals then apply to the new baseline.
//!
//! Lake records: every PPO episode in `episodes` (the paper's Fig. 6), every gait rollout (baseline,
//! fitted candidates, verifications) in `optimiser` with the rollouts spent so far (each training episode
//! counts as one rollout), the accepted baselines flagged, and the policy checkpoint under `models/`.

use crate::evaluate::{Evaluation, Evaluator};
use crate::fitter::{AngleSamples, FitterConfig, fit_gait};
use crate::ppo::env::{Episode, VecEnv};
use crate::ppo::{Ppo, PpoConfig};
use crate::swim::{SwimEnv, SwimEnvConfig, run_episode};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::time::Instant;
use wriggler_lake::BatchBuilder;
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
    /// The RL environment (episode length, control interval, residual scale, observation).
    pub env: SwimEnvConfig,
    /// PPO hyperparameters (stable-baselines3 defaults except `n_steps` 200 and `n_envs` 2 here, so that an
    /// update costs 400 episode steps, 10 episodes at the default 40 control steps per episode).
    pub ppo: PpoConfig,
    /// Outer iterations: rounds of train, fit, evaluate, accept. Default 3.
    pub iterations: usize,
    /// PPO updates allowed per iteration for the augmented policy to beat the baseline. Default 20.
    pub updates_per_iteration: usize,
    /// PPO updates before the augmented policy is first checked against the baseline in an iteration, so
    /// that a lucky first update does not end the iteration with a negligible gain. Default 5.
    pub min_updates: usize,
    /// The augmented policy must beat the baseline's return by this fraction of it. Default 0.01.
    pub margin: f64,
    /// The gait fitter. Default: Adam as in `fitter/gait`, fitting `p01`..`p11` (omega stays: a surrogate
    /// trained at one frequency has not seen others, and the residuals do not change the beat period).
    pub fitter: FitterConfig,
    /// A saved policy (`policy.json` of an earlier run) to start from instead of a fresh one.
    pub policy: Option<String>,
    /// Rollouts evaluated at once; 0 = one per core. Default 0.
    pub parallel: usize,
}

impl Default for BgpsConfig {
    fn default() -> Self {
        Self {
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            verify: None,
            env: SwimEnvConfig::default(),
            ppo: PpoConfig {
                n_steps: 200,
                n_envs: 2,
                ..PpoConfig::default()
            },
            iterations: 3,
            updates_per_iteration: 20,
            min_updates: 5,
            margin: 0.01,
            fitter: FitterConfig {
                fit: GaitParams::NAMES[..11]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                ..FitterConfig::default()
            },
            policy: None,
            parallel: 0,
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
    length: u64,
    baseline_return: f64,
    failure: Option<String>,
    seconds: f64,
}

/// Writes `episodes` rows in files of their own, at least once per PPO update.
struct EpisodeLog<'a> {
    target: RecordTarget<'a>,
    rows: Vec<EpisodeRow>,
    files: usize,
    attempt: String,
}

impl EpisodeLog<'_> {
    fn flush(&mut self) -> Result<(), StepError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let rows = std::mem::take(&mut self.rows);
        let n = rows.len();
        let batch = BatchBuilder::new()
            .text("step", vec![Some(self.target.step_id); n])
            .uint("iteration", rows.iter().map(|r| r.iteration))
            .text("kind", rows.iter().map(|r| Some(r.kind)))
            .uint("episode", rows.iter().map(|r| r.episode))
            .uint("env", rows.iter().map(|r| r.env))
            .uint("total_steps", rows.iter().map(|r| r.total_steps))
            .float("return", rows.iter().map(|r| Some(r.episode_return)))
            .float("displacement", rows.iter().map(|r| Some(r.episode_return)))
            .uint("length", rows.iter().map(|r| r.length))
            .float(
                "baseline_return",
                rows.iter().map(|r| Some(r.baseline_return)),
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
            .map_err(|e| StepError::Other(format!("episodes table: {e}")))?;
        self.target.lake.write_table(
            "episodes",
            self.target.run_id,
            self.target.shard,
            &format!("{}-{}-{:05}", self.target.step_id, self.attempt, self.files),
            &batch,
            &[],
        )?;
        self.files += 1;
        Ok(())
    }
}

fn other(e: String) -> StepError {
    StepError::Other(e)
}

/// The baseline episode (zero residual) of `env`: its displacement vector, and its length, which is the
/// baseline's return once the reward direction is the displacement's own.
fn baseline_episode(env: &mut SwimEnv) -> Result<([f64; 2], f64), StepError> {
    let n = crate::ppo::env::Env::action_size(env);
    let result = run_episode(env, &mut |_| vec![0.0; n]).map_err(other)?;
    if let Some(reason) = result.failure {
        return Err(StepError::Other(format!(
            "the baseline gait fails in the RL environment: {reason}"
        )));
    }
    let [dx, dy] = result.displacement;
    Ok((result.displacement, dx.hypot(dy)))
}

/// The samples of the last `period` seconds of a recording.
fn last_period(samples: &AngleSamples, period: f64) -> AngleSamples {
    let end = samples.times.last().copied().unwrap_or(0.0);
    let keep: Vec<usize> = (0..samples.times.len())
        .filter(|&k| samples.times[k] >= end - period + 1e-12)
        .collect();
    AngleSamples {
        joints: samples.joints.clone(),
        times: keep.iter().map(|&k| samples.times[k]).collect(),
        angles: keep.iter().map(|&k| samples.angles[k].clone()).collect(),
    }
}

impl Plugin for BgpsPlugin {
    type Config = BgpsConfig;
    const KIND: PluginKind = PluginKind::Optimiser;
    const NAME: &'static str = "bgps-ppo";
    const DESCRIPTION: &'static str = "Baseline Guided Policy Search: PPO residuals on the baseline gait, fitted back to the 12 parameters, accepted when the solver confirms";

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

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.solver.checked().map_err(|i| i.under("solver"))?;
        if let Some(v) = &config.verify {
            v.checked().map_err(|i| i.under("verify"))?;
        }
        config.env.check().map_err(|i| i.under("env"))?;
        config.ppo.check().map_err(|i| i.under("ppo"))?;
        config.fitter.check().map_err(|i| i.under("fitter"))?;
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
        Ok(())
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let mut baseline = input_gait(inputs)?;
        let (solver, verify) =
            crate::plugins::bind_solvers(&config.solver, config.verify.as_ref(), inputs)?;
        let target = RecordTarget::of(ctx);
        let started = Instant::now();
        let mut evaluator = Evaluator::new(
            target,
            "optimiser/bgps-ppo",
            config.env.cycles,
            config.parallel,
            false,
        )?;
        let mut log = EpisodeLog {
            target,
            rows: Vec::new(),
            files: 0,
            attempt: chrono::Utc::now().format("%Y%m%dT%H%M%S%3f").to_string(),
        };

        // The starting baseline, in the lake and on the verifying solver.
        let first = evaluator.evaluate(&solver, std::slice::from_ref(&baseline), 0, "candidate")?;
        let Evaluation {
            objective: Some(mut baseline_objective),
            rollout: Some(first_rollout),
            ..
        } = first[0].clone()
        else {
            evaluator.finish()?;
            return Err(StepError::Other(format!(
                "the starting gait fails on {}: {}",
                solver.uses,
                first[0].reason.clone().unwrap_or_default()
            )));
        };
        evaluator.accept();
        let mut verified_objective = match &verify {
            Some(v) => {
                let e = evaluator.evaluate(v, std::slice::from_ref(&baseline), 0, "verify")?;
                Some(e[0].objective.ok_or_else(|| {
                    StepError::Other(format!(
                        "the starting gait fails on the verifying solver {}: {}",
                        v.uses,
                        e[0].reason.clone().unwrap_or_default()
                    ))
                })?)
            }
            None => None,
        };
        let mut accepted_rollouts = vec![first_rollout];

        // The environments: n_envs for training and one for the deterministic check.
        let make_env = |direction: [f64; 2]| -> Result<SwimEnv, StepError> {
            SwimEnv::new(solver.build()?, &baseline, &config.env, direction).map_err(other)
        };
        let mut check_env = make_env([1.0, 0.0])?;
        let (direction, mut baseline_return) = baseline_episode(&mut check_env)?;
        evaluator.add_spent(1);
        check_env
            .set_baseline(&baseline, direction)
            .map_err(other)?;
        let envs = (0..config.ppo.n_envs)
            .map(|_| make_env(direction))
            .collect::<Result<Vec<_>, _>>()?;
        let observation = check_env.observation_names();
        let mut ppo = Ppo::new(
            &config.ppo,
            VecEnv::new(envs, ctx.seed).map_err(other)?,
            ctx.seed,
        )
        .map_err(other)?;
        if let Some(path) = &config.policy {
            ppo.load(std::path::Path::new(path), &observation)
                .map_err(|e| StepError::Config(ConfigIssue::at("policy", e)))?;
        }

        let policy_dir = ctx
            .lake
            .root()
            .join("models")
            .join(format!("run={}", ctx.run_id))
            .join(ctx.step_id);
        let mut episodes = 0u64;
        let mut accepted = 0usize;
        let mut stop_reason = None;
        'outer: for iteration in 1..=config.iterations {
            let mut beaten = None;
            for update in 1..=config.updates_per_iteration {
                if ctx.interrupt.is_raised() {
                    log.flush()?;
                    evaluator.finish()?;
                    return Err(StepError::Interrupted);
                }
                let mut finished: Vec<Episode> = Vec::new();
                ppo.iterate(&mut |e| finished.push(e.clone()))
                    .map_err(other)?;
                let total_steps = ppo.total_steps() as u64;
                for e in finished {
                    episodes += 1;
                    log.rows.push(EpisodeRow {
                        iteration: iteration as u64,
                        kind: "training",
                        episode: e.index as u64,
                        env: e.env as u64,
                        total_steps,
                        episode_return: e.episode_return,
                        length: e.length as u64,
                        baseline_return,
                        failure: e.failure,
                        seconds: started.elapsed().as_secs_f64(),
                    });
                    evaluator.add_spent(1);
                }
                if update < config.min_updates {
                    log.flush()?;
                    continue;
                }
                check_env.record_angles(true);
                let result = run_episode(&mut check_env, &mut |obs| ppo.act(obs)).map_err(other)?;
                evaluator.add_spent(1);
                log.rows.push(EpisodeRow {
                    iteration: iteration as u64,
                    kind: "deterministic",
                    episode: episodes,
                    env: config.ppo.n_envs as u64,
                    total_steps,
                    episode_return: result.episode_return,
                    length: config.env.episode_steps() as u64,
                    baseline_return,
                    failure: result.failure.clone(),
                    seconds: started.elapsed().as_secs_f64(),
                });
                log.flush()?;
                if result.failure.is_none()
                    && result.episode_return
                        > baseline_return + config.margin * baseline_return.abs()
                {
                    beaten = check_env.recorded().cloned();
                    break;
                }
            }
            check_env.record_angles(false);
            let Some(recorded) = beaten else {
                stop_reason = Some(format!(
                    "iteration {iteration}: no augmented policy beat the baseline in {} PPO updates",
                    config.updates_per_iteration
                ));
                break 'outer;
            };
            let samples = last_period(&recorded, baseline.period());
            let fit = match fit_gait(&baseline, &samples, &config.fitter) {
                Ok(f) => {
                    eprintln!(
                        "{}: iteration {iteration}: theta* fitted to RMS {:.2e} rad (baseline {:.2e} rad from it)",
                        ctx.step_id, f.rmse, f.initial_rmse
                    );
                    f
                }
                Err(e) => {
                    eprintln!("{}: iteration {iteration}: fit failed: {e}", ctx.step_id);
                    continue;
                }
            };
            let candidate = evaluator.evaluate(
                &solver,
                std::slice::from_ref(&fit.params),
                iteration,
                "candidate",
            )?;
            let mut improved = candidate[0]
                .objective
                .is_some_and(|v| v > baseline_objective);
            if improved && let (Some(v), Some(base)) = (&verify, verified_objective) {
                let check = evaluator.evaluate(
                    v,
                    std::slice::from_ref(&fit.params),
                    iteration,
                    "verify",
                )?;
                improved = check[0].objective.is_some_and(|x| x > base);
                if improved {
                    verified_objective = check[0].objective;
                }
            }
            if improved {
                evaluator.accept();
                accepted += 1;
                baseline = fit.params.clone();
                baseline_objective = candidate[0].objective.expect("improved");
                if let Some(r) = candidate[0].rollout.clone() {
                    accepted_rollouts.push(r);
                }
                check_env
                    .set_baseline(&baseline, [1.0, 0.0])
                    .map_err(other)?;
                let (direction, ret) = baseline_episode(&mut check_env)?;
                evaluator.add_spent(1);
                baseline_return = ret;
                check_env
                    .set_baseline(&baseline, direction)
                    .map_err(other)?;
                for env in ppo.envs_mut().envs_mut() {
                    env.set_baseline(&baseline, direction).map_err(other)?;
                }
                ppo.reset_envs().map_err(other)?;
            }
            evaluator.flush()?;
            let meta = ppo.meta(
                observation.clone(),
                json!({"baseline": baseline, "iteration": iteration, "env": config.env}),
            );
            ppo.save(&policy_dir, &meta).map_err(other)?;
        }
        let meta = ppo.meta(
            observation.clone(),
            json!({"baseline": baseline, "env": config.env, "stopped": stop_reason}),
        );
        ppo.save(&policy_dir, &meta).map_err(other)?;
        log.flush()?;
        let spent = evaluator.finish()?;
        let summary = format!(
            "{}: {accepted} accepted of {} iterations, displacement {:.4} mm{}, {spent} rollouts ({} episodes), {:.0} s{}",
            ctx.step_id,
            config.iterations,
            baseline_objective * 1e3,
            verified_objective.map_or(String::new(), |v| format!(" (verified {:.4} mm)", v * 1e3)),
            episodes,
            started.elapsed().as_secs_f64(),
            stop_reason.map_or(String::new(), |r| format!("; stopped: {r}")),
        );
        eprintln!("{summary}");
        let mut out = Outputs::new();
        out.insert(
            "gait".into(),
            Artifact::Gait {
                params: baseline,
                label: format!("bgps-ppo ({accepted} accepted)"),
            },
        );
        out.insert(
            "rollouts".into(),
            Artifact::Rollouts {
                rollouts: accepted_rollouts,
            },
        );
        Ok(out)
    }
}

register_plugin!(BgpsPlugin);
