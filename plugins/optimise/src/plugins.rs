//! The black-box optimiser steps (`optimiser/hill-climb`, `optimiser/cmaes`), the fitter step
//! (`fitter/gait`) and the comparison report (`analysis/optimiser-comparison`).

use crate::cmaes::{CmaesConfig, cmaes};
use crate::evaluate::{
    Evaluation, Evaluator, Objective, StepSolvers, Verification, check_disagreement_wiring,
};
use crate::fitter::{AngleSamples, FitterConfig, fit_gait};
use crate::hill_climb::{HillClimbConfig, SearchOutcome, hill_climb};
use crate::space::{GaitSpace, SearchConfig};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use wriggler_lake::{f64_column, sql, str_column};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    SlotSpec, SolverSpec, StepContext, StepError, input_gait, register_plugin,
};
use wriggler_swimmer::{BodyConfig, GaitParams};

/// The settings of a black-box optimiser step: the solver, the objective's rollout, the search box, the
/// budget, and the algorithm's own settings under `algorithm:`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
#[serde(bound(
    serialize = "A: Serialize",
    deserialize = "A: Deserialize<'de> + Default"
))]
#[schemars(bound = "A: JsonSchema + Default + Serialize")]
pub struct BlackBoxConfig<A> {
    /// The solver that evaluates gaits. Default `solver/ib-lbm`.
    pub solver: SolverSpec,
    /// A second solver that confirms gains (multi-fidelity: search on `solver/surrogate`, confirm on
    /// `solver/ib-lbm`): it runs the start, then each new best as the search finds it while more than one of
    /// `verify_budget` checks is left, and the final best with the last; the step outputs the best gait it
    /// confirmed (better than the start and every gait confirmed before), or the start. Default none.
    pub verify: Option<SolverSpec>,
    /// Most rollouts on `verify` per run, the start's included (at least 2). Default 2: the start and the
    /// final best.
    pub verify_budget: usize,
    /// Rollout length in gait periods, from rest. Default 2.
    pub cycles: f64,
    /// Periods at the start of a rollout left out of the objective (the start-up from rest): the objective
    /// is the displacement over the remaining `cycles - transient_cycles`. Default 0.
    pub transient_cycles: f64,
    /// Which parameters move, and how far.
    pub search: SearchConfig,
    /// Largest number of rollouts the search may spend. Default 60.
    pub budget: usize,
    /// Rollouts evaluated at once; 0 = one per core. Default 0.
    pub parallel: usize,
    /// With an ensemble `solver` (several models): every gait is also run by each member alone, and its
    /// objective is the ensemble's minus this weight times the members' standard deviation (0 records the
    /// spread only). Default none.
    pub disagreement_weight: Option<f64>,
    /// The algorithm's own settings.
    pub algorithm: A,
}

impl<A: Default> Default for BlackBoxConfig<A> {
    fn default() -> Self {
        Self {
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            verify: None,
            verify_budget: 2,
            cycles: 2.0,
            transient_cycles: 0.0,
            search: SearchConfig::default(),
            budget: 60,
            parallel: 0,
            disagreement_weight: None,
            algorithm: A::default(),
        }
    }
}

impl<A> BlackBoxConfig<A> {
    fn objective(&self) -> Objective {
        Objective {
            cycles: self.cycles,
            transient_cycles: self.transient_cycles,
        }
    }

    fn solvers(&self) -> StepSolvers<'_> {
        StepSolvers::optimiser(&self.solver, self.verify.as_ref())
    }

    fn check(&self) -> Result<(), ConfigIssue> {
        self.solvers().check()?;
        if !(self.cycles.is_finite() && self.cycles > 0.0 && self.cycles <= 100.0) {
            return Err(ConfigIssue::at("cycles", "must be in (0, 100]"));
        }
        self.objective().check("transient_cycles")?;
        if self.verify_budget < 2 {
            return Err(ConfigIssue::at(
                "verify_budget",
                format!(
                    "must be at least 2 (the start and one gait), got {}",
                    self.verify_budget
                ),
            ));
        }
        self.search.check().map_err(|i| i.under("search"))?;
        if self.budget < 2 {
            return Err(ConfigIssue::at("budget", "must be at least 2 rollouts"));
        }
        crate::evaluate::check_disagreement_weight(self.disagreement_weight)?;
        Ok(())
    }
}

fn gait_outputs(
    gait: GaitParams,
    label: String,
    rollouts: Vec<wriggler_plugin::RolloutRef>,
) -> Outputs {
    let mut out = Outputs::new();
    out.insert(
        "gait".into(),
        Artifact::Gait {
            params: gait,
            label,
        },
    );
    out.insert("rollouts".into(), Artifact::Rollouts { rollouts });
    out
}

/// The optional `model` input of an optimiser: the trained clone (or several, an ensemble) of a
/// `solver/surrogate` named in `solver:` or `verify:` without a `model:` path.
pub fn model_slot() -> SlotSpec {
    SlotSpec::optional_many(
        "model",
        ArtifactType::Model,
        "a trained model (or several: an ensemble) for a solver/surrogate in `solver` or `verify`",
    )
}

fn optimiser_slots() -> (Vec<SlotSpec>, Vec<SlotSpec>) {
    (
        vec![
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "the starting gait (default: the larva gait)",
            ),
            model_slot(),
        ],
        vec![
            SlotSpec::required("gait", ArtifactType::Gait, "the best gait found"),
            SlotSpec::required(
                "rollouts",
                ArtifactType::Rollouts,
                "the rollouts of the start and of the best gait",
            ),
        ],
    )
}

/// The evaluation with the largest objective.
fn best_of(all: &[Evaluation]) -> Option<&Evaluation> {
    all.iter()
        .filter(|e| e.objective.is_some())
        .max_by(|a, b| a.objective.unwrap().total_cmp(&b.objective.unwrap()))
}

/// Runs a black-box search over the normalised gait space and records it; `search` gets the start point,
/// the box half-width, the budget and the batch objective.
fn run_black_box<A>(
    id: &str,
    config: &BlackBoxConfig<A>,
    inputs: &Inputs,
    ctx: &mut StepContext<'_>,
    search: impl FnOnce(&[f64], f64, usize, &mut BatchObjective<'_>) -> Result<SearchOutcome, StepError>,
) -> Result<Outputs, StepError> {
    let start = input_gait(inputs)?;
    let (solver, verify) = config.solvers().bind(inputs)?;
    let space = GaitSpace::new(&start, &config.search)
        .map_err(|e| StepError::Config(ConfigIssue::at("search.vary", e)))?;
    let started = std::time::Instant::now();
    let mut evaluator = Evaluator::new(
        RecordTarget::of(ctx),
        id,
        config.objective(),
        config.parallel,
        true,
    )?;
    if let Some(weight) = config.disagreement_weight {
        evaluator
            .penalise_disagreement(&solver, weight)
            .map_err(|e| StepError::Config(ConfigIssue::at("disagreement_weight", e)))?;
    }
    let mut verification = verify
        .clone()
        .map(|v| Verification::new(v, config.verify_budget));
    if let Some(v) = &mut verification {
        v.check_start(&mut evaluator, &space.gait(&vec![0.0; space.dim()]))?;
    }
    let mut all: Vec<Evaluation> = Vec::new();
    let mut iteration = 0;
    // The training solver's objective of the last gait sent to the verifying solver.
    let mut last_checked = f64::NEG_INFINITY;
    let interrupt = ctx.interrupt;
    let outcome = search(
        &vec![0.0; space.dim()],
        space.bound(),
        config.budget,
        &mut |points: &[Vec<f64>]| {
            if interrupt.is_raised() {
                return Err(StepError::Interrupted);
            }
            let gaits: Vec<GaitParams> = points.iter().map(|x| space.gait(x)).collect();
            let evals = evaluator.evaluate(&solver, &gaits, iteration, "candidate")?;
            let scores = evals.iter().map(|e| e.objective).collect();
            all.extend(evals);
            // A new best is checked while more than the check reserved for the final best is left.
            if let Some(v) = &mut verification
                && let Some(best) = best_of(&all)
                && best.objective.is_some_and(|b| b > last_checked)
                && v.remaining(&evaluator) > 1
                && iteration > 0
            {
                last_checked = best.objective.unwrap_or(f64::NEG_INFINITY);
                let gait = best.gait.clone();
                v.check(&mut evaluator, &gait, iteration)?;
            }
            evaluator.flush()?;
            iteration += 1;
            Ok(scores)
        },
    );
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            evaluator.finish()?;
            return Err(e);
        }
    };
    let start_eval = all.first().cloned();
    let best_eval = best_of(&all).cloned();
    let (Some(start_eval), Some(best_eval)) = (start_eval, best_eval) else {
        evaluator.finish()?;
        return Err(StepError::Other(format!(
            "{id}: no gait could be evaluated (the start gait fails on {})",
            solver.uses()
        )));
    };
    let mut chosen = best_eval.clone();
    let mut verified = String::new();
    if let Some(v) = &mut verification {
        if best_eval.objective.is_some_and(|b| b > last_checked) {
            v.check(&mut evaluator, &best_eval.gait, iteration)?;
        }
        let mm = |v: Option<f64>| v.map_or("failed".to_string(), |v| format!("{:.4} mm", v * 1e3));
        let _ = write!(
            verified,
            "; on {}: start {}, best confirmed {} ({} checks)",
            v.uses(),
            mm(v.start()),
            v.best()
                .map_or("none: output is the start gait".to_string(), |b| mm(
                    b.objective
                )),
            evaluator.verified()
        );
        chosen = v.best().cloned().unwrap_or_else(|| start_eval.clone());
    }
    let spent = evaluator.finish()?;
    let start_value = start_eval.objective.unwrap_or(f64::NAN);
    eprintln!(
        "{}: displacement {:.4} -> {:.4} mm ({:+.2}%) in {spent} rollouts, {} iterations, {:.0} s{verified}",
        ctx.step_id,
        start_value * 1e3,
        outcome.best_value * 1e3,
        100.0 * (outcome.best_value / start_value - 1.0),
        outcome.iterations,
        started.elapsed().as_secs_f64()
    );
    let rollouts = [&start_eval, &chosen]
        .iter()
        .filter_map(|e| e.rollout.clone())
        .collect();
    Ok(gait_outputs(
        chosen.gait.clone(),
        format!("{id} best of {spent} rollouts"),
        rollouts,
    ))
}

/// The objective a black-box search maximises: a batch of points in, one value each out (none: failed).
pub type BatchObjective<'a> = dyn FnMut(&[Vec<f64>]) -> Result<Vec<Option<f64>>, StepError> + 'a;

/// The one thing a black-box optimiser step does its own way: its search. The step around it (inputs,
/// checks, solvers, verification, records) is [`BlackBoxPlugin`]'s, the same for every search.
pub trait BlackBoxSearch:
    Default + Serialize + serde::de::DeserializeOwned + JsonSchema + Send + Sync + 'static
{
    /// The plugin's name (`optimiser/NAME`).
    const NAME: &'static str;
    /// One line saying what the search does.
    const DESCRIPTION: &'static str;

    /// Checks the search's own settings (`algorithm:`); the issue's path is inside them.
    fn check_settings(&self) -> Result<(), ConfigIssue>;

    /// Maximises `evaluate` from `start` inside the box of half-width `bound` in `budget` evaluations.
    fn search(
        &self,
        start: &[f64],
        bound: f64,
        budget: usize,
        seed: u64,
        evaluate: &mut BatchObjective<'_>,
    ) -> Result<SearchOutcome, StepError>;
}

impl BlackBoxSearch for HillClimbConfig {
    const NAME: &'static str = "hill-climb";
    const DESCRIPTION: &'static str =
        "finite-difference hill climbing over the gait parameters (the paper's baseline)";

    fn check_settings(&self) -> Result<(), ConfigIssue> {
        self.check()
    }

    fn search(
        &self,
        start: &[f64],
        bound: f64,
        budget: usize,
        _seed: u64,
        evaluate: &mut BatchObjective<'_>,
    ) -> Result<SearchOutcome, StepError> {
        hill_climb(self, start, bound, budget, evaluate)
    }
}

impl BlackBoxSearch for CmaesConfig {
    const NAME: &'static str = "cmaes";
    const DESCRIPTION: &'static str =
        "CMA-ES over the gait parameters inside a box (the standard gait-optimisation baseline)";

    fn check_settings(&self) -> Result<(), ConfigIssue> {
        self.check()
    }

    fn search(
        &self,
        start: &[f64],
        bound: f64,
        budget: usize,
        seed: u64,
        evaluate: &mut BatchObjective<'_>,
    ) -> Result<SearchOutcome, StepError> {
        cmaes(self, start, bound, budget, seed, evaluate)
    }
}

/// A black-box optimiser step, `optimiser/<A::NAME>`, over the search `A`.
pub struct BlackBoxPlugin<A>(std::marker::PhantomData<fn() -> A>);

/// `optimiser/hill-climb`.
pub type HillClimbPlugin = BlackBoxPlugin<HillClimbConfig>;

/// `optimiser/cmaes`.
pub type CmaesPlugin = BlackBoxPlugin<CmaesConfig>;

impl<A: BlackBoxSearch> Plugin for BlackBoxPlugin<A> {
    type Config = BlackBoxConfig<A>;
    const KIND: PluginKind = PluginKind::Optimiser;
    const NAME: &'static str = A::NAME;
    const DESCRIPTION: &'static str = A::DESCRIPTION;

    fn inputs() -> Vec<SlotSpec> {
        optimiser_slots().0
    }

    fn outputs() -> Vec<SlotSpec> {
        optimiser_slots().1
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.check()?;
        config
            .algorithm
            .check_settings()
            .map_err(|i| i.under("algorithm"))
    }

    fn check_wiring(
        config: &Self::Config,
        connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        check_disagreement_wiring(config.disagreement_weight, &config.solver, connected)
    }

    fn check_inputs(
        config: &Self::Config,
        known: &Inputs,
        connected: &BTreeMap<String, usize>,
    ) -> Result<(), ConfigIssue> {
        config.solvers().check_start(known, connected)
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let seed = ctx.seed;
        run_black_box(
            &format!("optimiser/{}", A::NAME),
            config,
            inputs,
            ctx,
            |x0, bound, budget, eval| config.algorithm.search(x0, bound, budget, seed, eval),
        )
    }
}

register_plugin!(HillClimbPlugin);
register_plugin!(CmaesPlugin);

/// `fitter/gait`.
pub struct GaitFitterPlugin;

/// Settings of `fitter/gait`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GaitFitterStepConfig {
    /// The fitter.
    pub fitter: FitterConfig,
    /// The body whose joints the recorded angles belong to (its joint positions). Default: the larva.
    pub body: BodyConfig,
}

impl Plugin for GaitFitterPlugin {
    type Config = GaitFitterStepConfig;
    const KIND: PluginKind = PluginKind::Fitter;
    const NAME: &'static str = "gait";
    const DESCRIPTION: &'static str =
        "fits the 12 gait parameters to the joint angles of a recorded rollout's last period";

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::required(
                "rollouts",
                ArtifactType::Rollouts,
                "the rollout whose joint angles are fitted (the first one)",
            ),
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "where the fit starts (default: the larva gait)",
            ),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "gait",
            ArtifactType::Gait,
            "the fitted gait",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.fitter.check().map_err(|i| i.under("fitter"))?;
        config
            .body
            .validate()
            .map_err(|e| ConfigIssue::from(e).under("body"))
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let start = input_gait(inputs)?;
        let Some(Artifact::Rollouts { rollouts }) = inputs.get("rollouts") else {
            return Err(StepError::Input {
                slot: "rollouts".into(),
                message: "expected rollouts".into(),
            });
        };
        let rollout = rollouts.first().ok_or_else(|| StepError::Input {
            slot: "rollouts".into(),
            message: "no rollout to fit".into(),
        })?;
        let path = ctx.lake.mcap_path(&rollout.run_id, &rollout.rollout_id);
        let (frames, _) = wriggler_lake::mcap_rec::read_frames(&path)?;
        let joints = config.body.joint_positions();
        let period = start.period();
        let end = frames.last().map_or(0.0, |f| f.time);
        let last: Vec<_> = frames
            .iter()
            .filter(|f| f.time > end - period + 1e-12)
            .collect();
        if last.len() < 2 || end < period * (1.0 - 1e-9) {
            return Err(StepError::Input {
                slot: "rollouts".into(),
                message: format!(
                    "{}: needs at least one period ({period:.4} s) of frames, has {end:.4} s",
                    path.display()
                ),
            });
        }
        if let Some(f) = last.iter().find(|f| f.joint_angles.len() != joints.len()) {
            return Err(StepError::Input {
                slot: "rollouts".into(),
                message: format!(
                    "{}: frame at t = {} has {} joint angles, the body has {} joints",
                    path.display(),
                    f.time,
                    f.joint_angles.len(),
                    joints.len()
                ),
            });
        }
        let samples = AngleSamples {
            joints,
            times: last.iter().map(|f| f.time).collect(),
            angles: last.iter().map(|f| f.joint_angles.clone()).collect(),
        };
        let fit = fit_gait(&start, &samples, &config.fitter)
            .map_err(|e| StepError::Other(format!("{}: {e}", path.display())))?;
        eprintln!(
            "{}: RMS angle error {:.3e} rad (start {:.3e}) over {} frames",
            ctx.step_id,
            fit.rmse,
            fit.initial_rmse,
            samples.times.len()
        );
        let mut out = Outputs::new();
        out.insert(
            "gait".into(),
            Artifact::Gait {
                params: fit.params,
                label: format!(
                    "fitted to {} (RMS {:.2e} rad)",
                    rollout.rollout_id, fit.rmse
                ),
            },
        );
        Ok(out)
    }
}

register_plugin!(GaitFitterPlugin);

/// `analysis/optimiser-comparison`.
pub struct OptimiserComparison;

/// Settings of `analysis/optimiser-comparison`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ComparisonConfig {
    /// Fractions of each optimiser's final improvement at which to report the rollouts spent. Default
    /// [0.5, 0.9].
    pub milestones: Option<Vec<f64>>,
}

impl Plugin for OptimiserComparison {
    type Config = ComparisonConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "optimiser-comparison";
    const DESCRIPTION: &'static str = "displacement reached against rollouts spent and wall time, for the optimisers connected to `results` (or all of this run's)";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::many(
            "results",
            ArtifactType::Gait,
            "the optimisers' best gaits (to run after them)",
        )]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "Markdown table",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if let Some(m) = &config.milestones
            && m.iter().any(|v| !(*v > 0.0 && *v <= 1.0))
        {
            return Err(ConfigIssue::at("milestones", "fractions in (0, 1]"));
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let milestones = config.milestones.clone().unwrap_or_else(|| vec![0.5, 0.9]);
        // The optimisers connected to `results`, each in the run that computed it (another run's when the
        // step was served from that run's cache); without any, this run's optimisers.
        let quote = |text: &str| format!("'{}'", text.replace('\'', "''"));
        let sources: Vec<String> = ctx
            .input_sources
            .iter()
            .filter(|(slot, _)| slot.starts_with("results"))
            .map(|(_, s)| format!("(run = {} AND step = {})", quote(&s.run), quote(&s.step)))
            .collect();
        let filter = if sources.is_empty() {
            format!("run = {}", quote(ctx.run_id))
        } else {
            sources.join(" OR ")
        };
        let df = sql(
            ctx.lake,
            &format!(
                "SELECT step, optimiser, iteration, evaluation, role, solver, objective, best, accepted, seconds FROM optimiser \
                 WHERE {filter} ORDER BY step, evaluation"
            ),
        )?;
        let err = StepError::Other;
        let steps = str_column(&df, "step").map_err(err)?;
        let optimisers = str_column(&df, "optimiser").map_err(err)?;
        let roles = str_column(&df, "role").map_err(err)?;
        let solvers = str_column(&df, "solver").map_err(err)?;
        let evaluation = f64_column(&df, "evaluation").map_err(err)?;
        let iteration = f64_column(&df, "iteration").map_err(err)?;
        let objective = f64_column(&df, "objective").map_err(err)?;
        let best = f64_column(&df, "best").map_err(err)?;
        let seconds = f64_column(&df, "seconds").map_err(err)?;
        let mut names: Vec<String> = steps.iter().flatten().cloned().collect();
        names.dedup();
        let mut md = String::new();
        let _ = writeln!(md, "# Optimiser comparison ({})\n", ctx.run_id);
        let _ = writeln!(
            md,
            "Objective: displacement of the centre of mass over a rollout from rest. Rollouts spent count every \
             simulation an optimiser asked for (for BGPS, every PPO episode too); an improvement counts as reached \
             once the whole batch (iteration) it came from has been spent. Verify rollouts: every optimiser \
             checks the start, then new bests as it finds them (BGPS: the line-search points that beat its \
             baseline), at most `verify_budget` per run.\n"
        );
        let mut header =
            "| step | optimiser | solver | start (mm) | best (mm) | improvement | rollouts |"
                .to_string();
        for m in &milestones {
            let _ = write!(header, " rollouts to {:.0}% |", m * 100.0);
        }
        let _ = writeln!(md, "{header} wall s | verify rollouts, in order (mm) |");
        let _ = writeln!(md, "|{}", " --- |".repeat(9 + milestones.len()));
        for name in &names {
            let rows: Vec<usize> = (0..df.height())
                .filter(|&i| steps[i].as_deref() == Some(name))
                .collect();
            let candidates: Vec<usize> = rows
                .iter()
                .copied()
                .filter(|&i| roles[i].as_deref() == Some("candidate"))
                .collect();
            let Some(&first) = candidates.first() else {
                continue;
            };
            let start = objective[first].unwrap_or(f64::NAN);
            let final_best = candidates
                .iter()
                .filter_map(|&i| best[i])
                .fold(f64::NEG_INFINITY, f64::max);
            let spent = rows
                .iter()
                .filter_map(|&i| evaluation[i])
                .fold(0.0, f64::max);
            let wall = rows.iter().filter_map(|&i| seconds[i]).fold(0.0, f64::max);
            let mut line = format!(
                "| {name} | {} | {} | {:.4} | {:.4} | {:+.2}% | {spent:.0} |",
                optimisers[first].as_deref().unwrap_or(""),
                solvers[first].as_deref().unwrap_or(""),
                start * 1e3,
                final_best * 1e3,
                100.0 * (final_best / start - 1.0)
            );
            for m in &milestones {
                let goal = start + m * (final_best - start);
                // A batch is evaluated together, so an improvement is known only once its whole iteration
                // has been spent.
                let reached = candidates
                    .iter()
                    .filter(|_| final_best > start)
                    .find(|&&i| best[i].is_some_and(|b| b >= goal - 1e-15))
                    .and_then(|&i| {
                        rows.iter()
                            .filter(|&&r| iteration[r] == iteration[i])
                            .filter_map(|&r| evaluation[r])
                            .reduce(f64::max)
                    });
                let _ = write!(
                    line,
                    " {} |",
                    reached.map_or("-".to_string(), |r| format!("{r:.0}"))
                );
            }
            let verified: Vec<String> = rows
                .iter()
                .filter(|&&i| roles[i].as_deref() == Some("verify"))
                .map(|&i| objective[i].map_or("failed".into(), |v| format!("{:.4}", v * 1e3)))
                .collect();
            let _ = writeln!(
                md,
                "{line} {wall:.0} | {} |",
                if verified.is_empty() {
                    "-".to_string()
                } else {
                    verified.join(" / ")
                }
            );
        }
        let path = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        eprintln!("{md}");
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(OptimiserComparison);
