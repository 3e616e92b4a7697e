//! Gaits evaluated as lake rollouts, several at once (rayon, one rollout per core), with a record of every
//! evaluation in the `optimiser` table: the optimiser's progress against the rollouts it has spent.
//!
//! The objective of every optimiser is the same number: the displacement of the centre of mass over a
//! rollout of `cycles` periods from rest (the lake's `displacement`). A rollout that fails (a gait that
//! folds the body onto itself, a flow that diverges) is recorded as failed and gives no objective; the
//! optimisers never accept it.

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::time::Instant;
use wriggler_lake::BatchBuilder;
use wriggler_plugin::{
    RecordTarget, RolloutPlan, RolloutRef, SolverSpec, StartPose, StepError, record_rollout,
};
use wriggler_swimmer::GaitParams;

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
}

/// Evaluates gaits for one optimiser step and keeps its `optimiser` table rows.
pub struct Evaluator<'a> {
    target: RecordTarget<'a>,
    optimiser: String,
    plan: RolloutPlan,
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
}

impl<'a> Evaluator<'a> {
    /// An evaluator for the optimiser `optimiser` (its plugin id) recording into `target`, rollouts of
    /// `cycles` periods, `parallel` at once (0: one per core). With `auto_accept` every candidate that
    /// beats the best so far becomes the best (black-box searches); without, only [`Evaluator::accept`]
    /// moves it (BGPS, where an improvement must also pass verification).
    pub fn new(
        target: RecordTarget<'a>,
        optimiser: &str,
        cycles: f64,
        parallel: usize,
        auto_accept: bool,
    ) -> Result<Self, StepError> {
        let threads = match parallel {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| StepError::Other(format!("thread pool: {e}")))?;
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
                cycles,
                start: StartPose::default(),
            },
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
        let target = self.target;
        let plan = &self.plan;
        let outcomes: Vec<Result<RolloutRef, StepError>> = self.pool.install(|| {
            gaits
                .par_iter()
                .map(|gait| {
                    record_rollout(
                        &target,
                        &solver.uses,
                        &solver.config,
                        || solver.build(),
                        gait,
                        plan,
                    )
                })
                .collect()
        });
        let mut out = Vec::with_capacity(gaits.len());
        for (gait, outcome) in gaits.iter().zip(outcomes) {
            let evaluation = match outcome {
                Ok(r) if r.displacement.is_finite() => Evaluation {
                    gait: gait.clone(),
                    objective: Some(r.displacement),
                    reason: None,
                    rollout_id: Some(r.rollout_id.clone()),
                    rollout: Some(r),
                },
                Ok(r) => Evaluation {
                    gait: gait.clone(),
                    objective: None,
                    reason: Some("the displacement is not finite".into()),
                    rollout_id: Some(r.rollout_id),
                    rollout: None,
                },
                Err(StepError::RolloutFailed { rollout_id, source }) => Evaluation {
                    gait: gait.clone(),
                    objective: None,
                    reason: Some(source.to_string()),
                    rollout_id: Some(rollout_id),
                    rollout: None,
                },
                Err(other) => {
                    // Keep what was measured before the error.
                    self.flush()?;
                    return Err(other);
                }
            };
            self.spent += 1;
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
                solver: solver.uses.clone(),
                objective: evaluation.objective,
                best: self.best,
                reason: evaluation.reason.clone(),
                rollout_id: evaluation.rollout_id.clone(),
                seconds: self.started.elapsed().as_secs_f64(),
                accepted,
                params: gait.to_vector(),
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

    /// Accepts the most recent candidate (its objective becomes the best).
    pub fn accept(&mut self) {
        if let Some(row) = self.rows.iter_mut().rev().find(|r| r.role == "candidate") {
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
        let n = rows.len();
        let mut b = BatchBuilder::new()
            .text("step", vec![Some(self.target.step_id); n])
            .text("optimiser", vec![Some(self.optimiser.as_str()); n])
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
            .float("seconds", rows.iter().map(|r| Some(r.seconds)));
        for (k, name) in GaitParams::NAMES.iter().enumerate() {
            b = b.float(name, rows.iter().map(|r| Some(r.params[k])));
        }
        let batch = b
            .build()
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
        });
        self.flush()?;
        self.bar.finish_and_clear();
        Ok(self.spent)
    }
}
