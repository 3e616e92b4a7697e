//! Gaits evaluated as lake rollouts, several at once (rayon, one rollout per core), with a record of every
//! evaluation in the `optimiser` table: the optimiser's progress against the rollouts it has spent.
//!
//! The objective of every optimiser is the same number ([`Objective`]): the displacement of the centre of
//! mass over a rollout of `cycles` periods from rest (the lake's `displacement`), or, with
//! `transient_cycles`, over the periods after the start-up (from the frame at `transient_cycles` periods to
//! the last), since from rest the start-up transient dominates short rollouts. A rollout that fails (a gait
//! that folds the body onto itself, a flow that diverges) is recorded as failed and gives no objective; the
//! optimisers never accept it.

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::time::Instant;
use wriggler_lake::BatchBuilder;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::error::ArrowError;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_plugin::{
    RecordTarget, RolloutPlan, RolloutRef, SolverSpec, StartPose, StepError, record_rollout,
};
use wriggler_swimmer::GaitParams;

/// What every optimiser maximises.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Objective {
    /// Rollout length in periods, from rest.
    pub cycles: f64,
    /// Periods at the start left out of the displacement.
    pub transient_cycles: f64,
}

impl Objective {
    /// Checks `transient_cycles` against `cycles`; the issue names `field`.
    pub fn check(&self, field: &str) -> Result<(), wriggler_plugin::ConfigIssue> {
        if !(self.transient_cycles.is_finite()
            && self.transient_cycles >= 0.0
            && self.transient_cycles < self.cycles)
        {
            return Err(wriggler_plugin::ConfigIssue::at(
                field,
                format!(
                    "must be in [0, cycles = {}), got {}",
                    self.cycles, self.transient_cycles
                ),
            ));
        }
        Ok(())
    }

    /// The objective of a complete rollout of `gait` (its displacement after the transient).
    pub fn of(
        &self,
        lake: &wriggler_lake::Lake,
        r: &RolloutRef,
        gait: &GaitParams,
    ) -> Result<f64, StepError> {
        if self.transient_cycles == 0.0 {
            return Ok(r.displacement);
        }
        let path = lake.mcap_path(&r.run_id, &r.rollout_id);
        let (frames, _) = wriggler_lake::mcap_rec::read_frames(&path)?;
        let from = self.transient_cycles * gait.period();
        let (Some(first), Some(last)) = (
            frames
                .iter()
                .min_by(|a, b| (a.time - from).abs().total_cmp(&(b.time - from).abs())),
            frames.last(),
        ) else {
            return Err(StepError::Other(format!("{}: no frames", path.display())));
        };
        Ok((last.x - first.x).hypot(last.y - first.y))
    }
}

/// Checks an optimiser's `disagreement_weight` (finite, at least 0).
pub fn check_disagreement_weight(weight: Option<f64>) -> Result<(), wriggler_plugin::ConfigIssue> {
    match weight {
        Some(w) if !(w.is_finite() && w >= 0.0) => Err(wriggler_plugin::ConfigIssue::at(
            "disagreement_weight",
            format!("must be a finite number >= 0, got {w}"),
        )),
        _ => Ok(()),
    }
}

/// The solvers a search step names, each under its key in the step's config: an optimiser's `solver` and
/// optional `verify`, the trust-region loop's `clone` and `truth`. They are checked, checked against the start
/// gait and bound to the step's inputs here, with issues at their own keys.
pub struct StepSolvers<'a> {
    /// The solver that scores candidates, with its key.
    pub first: (&'static str, &'a SolverSpec),
    /// The solver that re-scores them (if any), with its key.
    pub second: (&'static str, Option<&'a SolverSpec>),
}

impl<'a> StepSolvers<'a> {
    /// An optimiser's `solver` and `verify`.
    pub fn optimiser(solver: &'a SolverSpec, verify: Option<&'a SolverSpec>) -> Self {
        Self {
            first: ("solver", solver),
            second: ("verify", verify),
        }
    }

    fn each(&self) -> impl Iterator<Item = (&'static str, &'a SolverSpec)> + use<'a> {
        let (second_key, second) = self.second;
        std::iter::once(self.first).chain(second.map(|s| (second_key, s)))
    }

    /// Checks each solver's settings (defaults filled in once, kept by the spec).
    pub fn check(&self) -> Result<(), wriggler_plugin::ConfigIssue> {
        for (key, solver) in self.each() {
            solver.checked().map_err(|i| i.under(key))?;
        }
        Ok(())
    }

    /// Checks each solver against the step's start gait (its `gait` input, or the larva gait) when that is
    /// known before anything runs: a lattice that cannot run the start gait is refused when the pipeline is
    /// read, not at its first rollout.
    pub fn check_start(
        &self,
        known: &wriggler_plugin::Inputs,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> Result<(), wriggler_plugin::ConfigIssue> {
        let Some(start) = wriggler_plugin::known_gait(known, connected, "gait") else {
            return Ok(());
        };
        for (key, solver) in self.each() {
            solver.check_gait(&start).map_err(|i| i.under(key))?;
        }
        Ok(())
    }

    /// Both solvers completed from the step's inputs (the `model` of a surrogate); a `model` connected while
    /// neither takes one is an input error.
    pub fn bind(
        &self,
        inputs: &wriggler_plugin::Inputs,
    ) -> Result<(SolverSpec, Option<SolverSpec>), StepError> {
        let (first_key, first) = self.first;
        let (second_key, second) = self.second;
        let first = first.bound(first_key, inputs)?;
        let second = second.map(|s| s.bound(second_key, inputs)).transpose()?;
        let mut used = vec![(first_key, &first)];
        used.extend(second.as_ref().map(|s| (second_key, s)));
        wriggler_plugin::check_input_used(inputs, "model", &used)?;
        Ok((first, second))
    }
}

/// Refuses a `disagreement_weight` when the optimiser's `solver` will not be an ensemble in a step wired with
/// `connected` references per input slot (the models of a surrogate).
pub fn check_disagreement_wiring(
    weight: Option<f64>,
    solver: &SolverSpec,
    connected: &std::collections::BTreeMap<String, usize>,
) -> Result<(), wriggler_plugin::ConfigIssue> {
    if weight.is_none() {
        return Ok(());
    }
    let size = solver
        .ensemble_size(connected)
        .map_err(|i| i.under("solver"))?;
    if size < 2 {
        return Err(wriggler_plugin::ConfigIssue::at(
            "disagreement_weight",
            format!(
                "{} here is not an ensemble ({size} model): connect several models to `model`, or leave the penalty out",
                solver.uses()
            ),
        ));
    }
    Ok(())
}

/// The sample standard deviation (0 for fewer than two values).
fn sample_std(values: &[f64]) -> f64 {
    let n = values.len();
    if n < 2 {
        return 0.0;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
}

/// One evaluated gait.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The gait.
    pub gait: GaitParams,
    /// Its displacement (m), None if the rollout failed.
    pub objective: Option<f64>,
    /// Why it failed.
    pub reason: Option<String>,
    /// The rollout in the lake.
    pub rollout_id: Option<String>,
    /// The complete rollout, for the step's outputs.
    pub rollout: Option<RolloutRef>,
    /// With a disagreement penalty: the standard deviation of the ensemble members' objectives, each member
    /// run alone (the objective above is then the ensemble's minus the weight times this).
    pub members_spread: Option<f64>,
}

/// The ensemble-disagreement penalty of [`Evaluator::penalise_disagreement`].
struct Disagreement {
    solver: SolverSpec,
    members: Vec<SolverSpec>,
    weight: f64,
}

struct Row {
    iteration: u64,
    evaluation: u64,
    role: String,
    solver: String,
    objective: Option<f64>,
    best: Option<f64>,
    reason: Option<String>,
    rollout_id: Option<String>,
    seconds: f64,
    accepted: bool,
    params: [f64; 12],
    radius: Option<f64>,
    members_spread: Option<f64>,
}

/// Evaluates gaits for one optimiser step and keeps its `optimiser` table rows.
pub struct Evaluator<'a> {
    target: RecordTarget<'a>,
    optimiser: String,
    plan: RolloutPlan,
    objective: Objective,
    verified: usize,
    pool: rayon::ThreadPool,
    auto_accept: bool,
    spent: u64,
    best: Option<f64>,
    best_params: [f64; 12],
    last_iteration: u64,
    started: Instant,
    rows: Vec<Row>,
    files: usize,
    attempt: String,
    bar: ProgressBar,
    radius: Option<f64>,
    disagreement: Option<Disagreement>,
}

impl<'a> Evaluator<'a> {
    /// An evaluator for the optimiser `optimiser` (its plugin id) recording into `target`, rollouts for
    /// `objective`, `parallel` at once (0: one per core). With `auto_accept` every candidate that
    /// beats the best so far becomes the best (black-box searches); without, only [`Evaluator::accept`]
    /// moves it (BGPS, where an improvement must also pass verification).
    pub fn new(
        target: RecordTarget<'a>,
        optimiser: &str,
        objective: Objective,
        parallel: usize,
        auto_accept: bool,
    ) -> Result<Self, StepError> {
        let pool = wriggler_plugin::rollout_pool(parallel)?;
        let bar = target.progress.add(ProgressBar::new_spinner());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>12} {elapsed_precise} {msg}")
                .expect("valid progress template"),
        );
        bar.set_prefix(target.step_id.to_string());
        Ok(Self {
            target,
            optimiser: optimiser.to_string(),
            plan: RolloutPlan {
                cycles: objective.cycles,
                start: StartPose::default(),
            },
            objective,
            verified: 0,
            pool,
            auto_accept,
            spent: 0,
            best: None,
            best_params: [f64::NAN; 12],
            last_iteration: 0,
            started: Instant::now(),
            rows: Vec::new(),
            files: 0,
            // A retried attempt of the same run must not overwrite the earlier attempt's files.
            attempt: chrono::Utc::now().format("%Y%m%dT%H%M%S%3f").to_string(),
            bar,
            radius: None,
            disagreement: None,
        })
    }

    /// Rollouts spent so far.
    pub fn spent(&self) -> u64 {
        self.spent
    }

    /// The best objective among candidates so far.
    pub fn best(&self) -> Option<f64> {
        self.best
    }

    /// Rollouts run as `verify` so far (checks on the second solver).
    pub fn verified(&self) -> usize {
        self.verified
    }

    /// The trust radius recorded with the evaluations that follow (a trust-region loop's; None otherwise).
    pub fn set_radius(&mut self, radius: Option<f64>) {
        self.radius = radius;
    }

    /// The attempt at the step this evaluator records (UTC start time, as in its table files' names).
    pub fn attempt(&self) -> &str {
        &self.attempt
    }

    /// Counts rollouts spent outside [`Evaluator::evaluate`] (RL episodes).
    pub fn add_spent(&mut self, rollouts: u64) {
        self.spent += rollouts;
    }

    /// Evaluates `gaits` on `solver` in parallel, as `role` (`candidate` counts toward the best; `verify` is a
    /// check on a second solver) in optimiser iteration `iteration`. Errors only for what is not the gait's
    /// fault (the lake, an interrupt).
    pub fn evaluate(
        &mut self,
        solver: &SolverSpec,
        gaits: &[GaitParams],
        iteration: usize,
        role: &str,
    ) -> Result<Vec<Evaluation>, StepError> {
        let outcomes = self.run_all(solver, gaits);
        // Each member of a penalised ensemble runs every gait alone.
        let members: Vec<Vec<Result<f64, String>>> = match &self.disagreement {
            Some(d) if d.solver == *solver => {
                let mut values = Vec::with_capacity(d.members.len());
                for member in &d.members {
                    let runs = self.run_all(member, gaits);
                    values.push(
                        runs.into_iter()
                            .zip(gaits)
                            .map(|(r, gait)| match r {
                                Ok(r) if r.displacement.is_finite() => self
                                    .objective
                                    .of(self.target.lake, &r, gait)
                                    .map_err(|e| e.to_string()),
                                Ok(_) => Err("the displacement is not finite".into()),
                                Err(e) => Err(e.to_string()),
                            })
                            .collect(),
                    );
                }
                values
            }
            _ => Vec::new(),
        };
        self.spent += (members.len() * gaits.len()) as u64;
        let weight = self.disagreement.as_ref().map_or(0.0, |d| d.weight);
        let mut out = Vec::with_capacity(gaits.len());
        for (i, (gait, outcome)) in gaits.iter().zip(outcomes).enumerate() {
            let mut evaluation = match outcome {
                Ok(r) if r.displacement.is_finite() => Evaluation {
                    gait: gait.clone(),
                    objective: Some(self.objective.of(self.target.lake, &r, gait)?),
                    reason: None,
                    rollout_id: Some(r.rollout_id.clone()),
                    rollout: Some(r),
                    members_spread: None,
                },
                Ok(r) => Evaluation {
                    gait: gait.clone(),
                    objective: None,
                    reason: Some("the displacement is not finite".into()),
                    rollout_id: Some(r.rollout_id),
                    rollout: None,
                    members_spread: None,
                },
                Err(StepError::RolloutFailed { rollout_id, source }) => Evaluation {
                    gait: gait.clone(),
                    objective: None,
                    reason: Some(source.to_string()),
                    rollout_id: Some(rollout_id),
                    rollout: None,
                    members_spread: None,
                },
                Err(other) => {
                    // Keep what was measured before the error.
                    self.flush()?;
                    return Err(other);
                }
            };
            if let Some(value) = evaluation.objective
                && !members.is_empty()
            {
                match members
                    .iter()
                    .enumerate()
                    .map(|(j, m)| {
                        m[i].clone()
                            .map_err(|e| format!("ensemble member {j}: {e}"))
                    })
                    .collect::<Result<Vec<f64>, String>>()
                {
                    Ok(values) => {
                        let spread = sample_std(&values);
                        evaluation.members_spread = Some(spread);
                        evaluation.objective = Some(value - weight * spread);
                    }
                    // A member that fails where the ensemble swims disagrees as much as can be.
                    Err(reason) => {
                        evaluation.objective = None;
                        evaluation.reason = Some(reason);
                    }
                }
            }
            self.spent += 1;
            if role == "verify" {
                self.verified += 1;
            }
            let accepted = self.auto_accept
                && role == "candidate"
                && evaluation
                    .objective
                    .is_some_and(|v| self.best.is_none_or(|b| v > b));
            if accepted {
                self.best = evaluation.objective;
                self.best_params = gait.to_vector();
            }
            self.last_iteration = iteration as u64;
            self.rows.push(Row {
                iteration: iteration as u64,
                evaluation: self.spent,
                role: role.to_string(),
                solver: solver.uses().to_string(),
                objective: evaluation.objective,
                best: self.best,
                reason: evaluation.reason.clone(),
                rollout_id: evaluation.rollout_id.clone(),
                seconds: self.started.elapsed().as_secs_f64(),
                accepted,
                params: gait.to_vector(),
                radius: self.radius,
                members_spread: evaluation.members_spread,
            });
            out.push(evaluation);
        }
        self.bar.set_message(format!(
            "iteration {iteration}, {} rollouts, best {}",
            self.spent,
            self.best
                .map_or("-".to_string(), |b| format!("{:.4} mm", b * 1e3))
        ));
        Ok(out)
    }

    /// Rollouts of `gaits` on `solver`, in the pool.
    fn run_all(
        &self,
        solver: &SolverSpec,
        gaits: &[GaitParams],
    ) -> Vec<Result<RolloutRef, StepError>> {
        let target = self.target;
        let plan = &self.plan;
        self.pool.install(|| {
            gaits
                .par_iter()
                .map(|gait| {
                    record_rollout(
                        &target,
                        solver.uses(),
                        solver.config(),
                        || solver.build(),
                        gait,
                        plan,
                    )
                })
                .collect()
        })
    }

    /// Penalises the disagreement of the ensemble `solver` from now on: every gait it evaluates is also run
    /// by each of its members alone (rollouts that count as spent), and the objective becomes the
    /// ensemble's minus `weight` times the members' standard deviation (weight 0: the spread is recorded,
    /// the objective unchanged). An error if `solver` is not an ensemble.
    pub fn penalise_disagreement(
        &mut self,
        solver: &SolverSpec,
        weight: f64,
    ) -> Result<(), String> {
        let members = solver.members().map_err(|e| e.to_string())?;
        if members.len() < 2 {
            return Err(format!(
                "{} here is not an ensemble (one model): connect several models, or leave the penalty out",
                solver.uses()
            ));
        }
        self.disagreement = Some(Disagreement {
            solver: solver.clone(),
            members,
            weight,
        });
        Ok(())
    }

    /// Accepts the most recent candidate (its objective becomes the best).
    pub fn accept(&mut self) {
        self.accept_where("candidate", |_| true);
    }

    /// Accepts the most recent candidate of `gait` among the rows not yet flushed.
    pub fn accept_gait(&mut self, gait: &GaitParams) {
        let p = gait.to_vector();
        self.accept_where("candidate", |params| *params == p);
    }

    /// Accepts the most recent check (`verify` row) of `gait` among the rows not yet flushed: where the
    /// verifying solver itself decides (a trust-region loop's CFD).
    pub fn accept_check(&mut self, gait: &GaitParams) {
        let p = gait.to_vector();
        self.accept_where("verify", |params| *params == p);
    }

    fn accept_where(&mut self, role: &str, matches: impl Fn(&[f64; 12]) -> bool) {
        if let Some(row) = self
            .rows
            .iter_mut()
            .rev()
            .find(|r| r.role == role && matches(&r.params))
        {
            row.accepted = true;
            row.best = row.objective;
            self.best = row.objective;
            self.best_params = row.params;
        }
    }

    /// Writes the pending rows to the `optimiser` table (called after every iteration, so an interrupted
    /// or failed search keeps its history).
    pub fn flush(&mut self) -> Result<(), StepError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let rows = std::mem::take(&mut self.rows);
        let batch = optimiser_batch(self.target.step_id, &self.optimiser, &rows)
            .map_err(|e| StepError::Other(format!("optimiser table: {e}")))?;
        self.target.lake.write_table(
            "optimiser",
            self.target.run_id,
            self.target.shard,
            &format!("{}-{}-{:05}", self.target.step_id, self.attempt, self.files),
            &batch,
            &[],
        )?;
        self.files += 1;
        Ok(())
    }

    /// Finishes: records the total spent (a `final` row carrying the best, so that rollouts spent outside
    /// evaluations, RL episodes, are on record), flushes the rows and clears the progress line.
    pub fn finish(mut self) -> Result<u64, StepError> {
        self.rows.push(Row {
            iteration: self.last_iteration,
            evaluation: self.spent,
            role: "final".into(),
            solver: String::new(),
            objective: self.best,
            best: self.best,
            reason: None,
            rollout_id: None,
            seconds: self.started.elapsed().as_secs_f64(),
            accepted: false,
            params: self.best_params,
            radius: self.radius,
            members_spread: None,
        });
        self.flush()?;
        self.bar.finish_and_clear();
        Ok(self.spent)
    }
}

/// The `optimiser` table's rows of step `step_id`, searched by `optimiser`.
fn optimiser_batch(
    step_id: &str,
    optimiser: &str,
    rows: &[Row],
) -> Result<RecordBatch, ArrowError> {
    let n = rows.len();
    let mut b = BatchBuilder::new()
        .text("step", vec![Some(step_id); n])
        .text("optimiser", vec![Some(optimiser); n])
        .uint("iteration", rows.iter().map(|r| r.iteration))
        .uint("evaluation", rows.iter().map(|r| r.evaluation))
        .text("role", rows.iter().map(|r| Some(r.role.as_str())))
        .text("solver", rows.iter().map(|r| Some(r.solver.as_str())))
        .float("objective", rows.iter().map(|r| r.objective))
        .float("best", rows.iter().map(|r| r.best))
        .text(
            "status",
            rows.iter().map(|r| {
                Some(if r.objective.is_some() {
                    "complete"
                } else {
                    "failed"
                })
            }),
        )
        .boolean("accepted", rows.iter().map(|r| r.accepted))
        .text("reason", rows.iter().map(|r| r.reason.as_deref()))
        .text("rollout_id", rows.iter().map(|r| r.rollout_id.as_deref()))
        .float("seconds", rows.iter().map(|r| Some(r.seconds)))
        .float("radius", rows.iter().map(|r| r.radius))
        .float("members_spread", rows.iter().map(|r| r.members_spread));
    for (k, name) in GaitParams::NAMES.iter().enumerate() {
        b = b.float(name, rows.iter().map(|r| Some(r.params[k])));
    }
    b.build()
}

/// The `optimiser` table's columns.
pub(crate) fn optimiser_schema() -> SchemaRef {
    optimiser_batch("", "", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}

/// The rule by which every optimiser confirms its gains on a second solver (the CFD behind a clone): the start
/// gait is checked first, then new bests as the optimiser finds them, at most `budget` checks per run (the
/// start's included). A gait is confirmed when the verifying solver finds it better than the start and than
/// every gait confirmed before it; the optimiser's result is the last confirmed gait (or the start).
pub struct Verification {
    solver: SolverSpec,
    budget: usize,
    start: Option<f64>,
    best: Option<Evaluation>,
}

impl Verification {
    /// Checks on `solver`, at most `budget` of them.
    pub fn new(solver: SolverSpec, budget: usize) -> Self {
        Self {
            solver,
            budget,
            start: None,
            best: None,
        }
    }

    /// The verifying solver's plugin id.
    pub fn uses(&self) -> &str {
        self.solver.uses()
    }

    /// Checks left.
    pub fn remaining(&self, evaluator: &Evaluator<'_>) -> usize {
        self.budget.saturating_sub(evaluator.verified())
    }

    /// Runs the start gait on the verifying solver; its objective is what later gaits must beat.
    pub fn check_start(
        &mut self,
        evaluator: &mut Evaluator<'_>,
        start: &GaitParams,
    ) -> Result<Option<f64>, StepError> {
        let e = evaluator.evaluate(&self.solver, std::slice::from_ref(start), 0, "verify")?;
        self.start = e[0].objective;
        Ok(self.start)
    }

    /// The objective a gait must beat to be confirmed: the best confirmed one's, or the start's.
    pub fn to_beat(&self) -> Option<f64> {
        self.best.as_ref().and_then(|b| b.objective).or(self.start)
    }

    /// Checks `gait` if a check is left; returns its objective on the verifying solver and whether that
    /// confirms it (it then becomes the best confirmed gait). None when no check is left.
    pub fn check(
        &mut self,
        evaluator: &mut Evaluator<'_>,
        gait: &GaitParams,
        iteration: usize,
    ) -> Result<Option<(Option<f64>, bool)>, StepError> {
        if self.remaining(evaluator) == 0 {
            return Ok(None);
        }
        let e = evaluator.evaluate(
            &self.solver,
            std::slice::from_ref(gait),
            iteration,
            "verify",
        )?;
        let value = e[0].objective;
        let confirmed = matches!((value, self.to_beat()), (Some(v), Some(b)) if v > b);
        if confirmed {
            self.best = Some(e[0].clone());
        }
        Ok(Some((value, confirmed)))
    }

    /// The start's objective on the verifying solver.
    pub fn start(&self) -> Option<f64> {
        self.start
    }

    /// The best confirmed gait, if any was.
    pub fn best(&self) -> Option<&Evaluation> {
        self.best.as_ref()
    }
}
