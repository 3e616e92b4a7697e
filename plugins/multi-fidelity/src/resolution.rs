//! `analysis/resolution-gain`: optimisers' results run again in the CFD at finer resolutions, with the start
//! gait at each, so that a gain found at a coarse resolution is stated where the CFD has converged. One row
//! per gait and resolution in the `resolution_gain` table, and a Markdown table.

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::fmt::Write as _;
use wriggler_lake::BatchBuilder;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::error::ArrowError;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_optimise::evaluate::Objective;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    RolloutPlan, SlotSpec, SolverSpec, StartPose, StepContext, StepError, input_gait, many_inputs,
    record_rollout, register_plugin,
};
use wriggler_swimmer::GaitParams;

/// Settings of `analysis/resolution-gain`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ResolutionGainConfig {
    /// The CFD and its settings; `grid.cells_per_length` is replaced by each of `cells_per_length`.
    /// Default `solver/ib-lbm`.
    pub solver: SolverSpec,
    /// The resolutions, in cells per body length. Default [48, 96].
    pub cells_per_length: Vec<u32>,
    /// Names of the results in the table, in the order of the `results` input. Default: each gait's label.
    pub names: Vec<String>,
    /// Rollout length in gait periods, from rest. Default 3.
    pub cycles: f64,
    /// Periods at the start left out of the objective. Default 1.
    pub transient_cycles: f64,
    /// Rollouts run at once; 0 = one per core. Default 0.
    pub parallel: usize,
}

impl Default for ResolutionGainConfig {
    fn default() -> Self {
        Self {
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            cells_per_length: vec![48, 96],
            names: Vec::new(),
            cycles: 3.0,
            transient_cycles: 1.0,
            parallel: 0,
        }
    }
}

impl ResolutionGainConfig {
    /// The solver at `cells` cells per body length.
    fn at(&self, cells: u32) -> Result<SolverSpec, ConfigIssue> {
        self.solver
            .at_resolution(cells)
            .map_err(|i| i.under("solver"))
    }
}

/// `analysis/resolution-gain`.
pub struct ResolutionGain;

impl Plugin for ResolutionGain {
    type Config = ResolutionGainConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "resolution-gain";
    const DESCRIPTION: &'static str = "optimised gaits and the start gait run again in the CFD at several resolutions: the gain at each";

    fn inputs() -> Vec<SlotSpec> {
        vec![
            SlotSpec::optional(
                "gait",
                ArtifactType::Gait,
                "the start gait the gains are measured against (default: the larva gait)",
            ),
            SlotSpec::many("results", ArtifactType::Gait, "the optimisers' gaits"),
        ]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "Markdown table",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if config.cells_per_length.is_empty() {
            return Err(ConfigIssue::at(
                "cells_per_length",
                "name at least one resolution",
            ));
        }
        for (i, &n) in config.cells_per_length.iter().enumerate() {
            config.at(n).map_err(|issue| {
                ConfigIssue::at(&format!("cells_per_length[{i}]"), issue.message)
            })?;
        }
        if !(config.cycles.is_finite() && config.cycles > 0.0 && config.cycles <= 100.0) {
            return Err(ConfigIssue::at("cycles", "must be in (0, 100]"));
        }
        Objective {
            cycles: config.cycles,
            transient_cycles: config.transient_cycles,
        }
        .check("transient_cycles")
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let start = input_gait(inputs)?;
        let results = many_inputs(inputs, "results");
        if !config.names.is_empty() && config.names.len() != results.len() {
            return Err(StepError::Config(ConfigIssue::at(
                "names",
                format!("{} names for {} results", config.names.len(), results.len()),
            )));
        }
        let mut gaits: Vec<(String, GaitParams)> = vec![("start".into(), start)];
        for (i, artifact) in results.iter().enumerate() {
            let Artifact::Gait { params, label } = artifact else {
                return Err(StepError::Input {
                    slot: format!("results[{i}]"),
                    message: format!("expected a gait, got {}", artifact.ty()),
                });
            };
            let name = config
                .names
                .get(i)
                .cloned()
                .unwrap_or_else(|| label.clone());
            gaits.push((name, params.clone()));
        }
        let objective = Objective {
            cycles: config.cycles,
            transient_cycles: config.transient_cycles,
        };
        let plan = RolloutPlan {
            cycles: config.cycles,
            start: StartPose::default(),
        };
        let solvers = config
            .cells_per_length
            .iter()
            .map(|&n| config.at(n).map(|s| (n, s)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(StepError::Config)?;
        let jobs: Vec<(usize, usize)> = (0..solvers.len())
            .flat_map(|r| (0..gaits.len()).map(move |g| (r, g)))
            .collect();
        let pool = wriggler_plugin::rollout_pool(config.parallel)?;
        let target = RecordTarget::of(ctx);
        // Finest last in the job list, but started first: the longest rollouts should not be left for the end.
        let outcomes: Vec<Result<wriggler_plugin::RolloutRef, StepError>> = pool.install(|| {
            jobs.par_iter()
                .rev()
                .map(|&(r, g)| {
                    let solver = &solvers[r].1;
                    record_rollout(
                        &target,
                        solver.uses(),
                        solver.config(),
                        || solver.build(),
                        &gaits[g].1,
                        &plan,
                    )
                })
                .collect()
        });
        let mut outcomes: Vec<_> = outcomes.into_iter().rev().collect();
        if ctx.interrupt.is_raised() {
            return Err(StepError::Interrupted);
        }
        // objective[r][g], and why it is missing.
        let mut values = vec![vec![None; gaits.len()]; solvers.len()];
        let mut rows = Vec::new();
        for (&(r, g), outcome) in jobs.iter().zip(outcomes.drain(..)) {
            let (value, status, reason, rollout_id) = match outcome {
                Ok(rollout) if rollout.displacement.is_finite() => {
                    let v = objective.of(ctx.lake, &rollout, &gaits[g].1)?;
                    (Some(v), "complete", None, Some(rollout.rollout_id))
                }
                Ok(rollout) => (
                    None,
                    "failed",
                    Some("the displacement is not finite".to_string()),
                    Some(rollout.rollout_id),
                ),
                Err(StepError::RolloutFailed { rollout_id, source }) => {
                    (None, "failed", Some(source.to_string()), Some(rollout_id))
                }
                Err(other) => return Err(other),
            };
            values[r][g] = value;
            rows.push((r, g, status, reason, rollout_id));
        }
        let gain = |r: usize, g: usize| gain_percent(values[r][g], values[r][0]);
        let table_rows: Vec<GainRow<'_>> = rows
            .iter()
            .map(|(r, g, status, reason, rollout_id)| GainRow {
                gait: &gaits[*g].0,
                cells_per_length: solvers[*r].0,
                objective: values[*r][*g],
                start_objective: values[*r][0],
                status,
                reason: reason.as_deref(),
                rollout_id: rollout_id.as_deref(),
                params: gaits[*g].1.to_vector(),
            })
            .collect();
        let batch = gain_batch(ctx.step_id, &table_rows)
            .map_err(|e| StepError::Other(format!("resolution_gain table: {e}")))?;
        ctx.lake.write_table(
            "resolution_gain",
            ctx.run_id,
            ctx.shard.index,
            ctx.step_id,
            &batch,
            &[],
        )?;

        let mut md = String::new();
        let _ = writeln!(md, "# Gains at each CFD resolution ({})\n", ctx.run_id);
        let _ = writeln!(
            md,
            "Objective: displacement over periods {}-{} of a {}-period rollout from rest, in {}; the gain is \
             against the start gait at the same resolution. The finest resolution's gain is the one that counts.\n",
            config.transient_cycles,
            config.cycles,
            config.cycles,
            config.solver.uses()
        );
        let mut header = "| gait |".to_string();
        for (n, _) in &solvers {
            let _ = write!(header, " {n} cells/L (mm) | gain at {n} |");
        }
        let _ = writeln!(md, "{header}");
        let _ = writeln!(md, "|{}", " --- |".repeat(1 + 2 * solvers.len()));
        for (g, (name, _)) in gaits.iter().enumerate() {
            let mut line = format!("| {name} |");
            for (r, at) in values.iter().enumerate() {
                let _ = write!(
                    line,
                    " {} | {} |",
                    at[g].map_or("failed".into(), |v| format!("{:.4}", v * 1e3)),
                    if g == 0 {
                        "-".to_string()
                    } else {
                        gain(r, g).map_or("-".into(), |v| format!("{v:+.2}%"))
                    }
                );
            }
            let _ = writeln!(md, "{line}");
        }
        let path = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        eprintln!("{md}");
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(ResolutionGain);

/// The gain in percent of `objective` over the start gait's `start` at the same resolution.
fn gain_percent(objective: Option<f64>, start: Option<f64>) -> Option<f64> {
    Some(100.0 * (objective? / start? - 1.0))
}

/// One `resolution_gain` row: a gait at one resolution.
struct GainRow<'a> {
    gait: &'a str,
    cells_per_length: u32,
    objective: Option<f64>,
    start_objective: Option<f64>,
    status: &'a str,
    reason: Option<&'a str>,
    rollout_id: Option<&'a str>,
    params: [f64; 12],
}

/// The `resolution_gain` rows of step `step_id`; the gain is against the start gait at the same resolution.
fn gain_batch(step_id: &str, rows: &[GainRow<'_>]) -> Result<RecordBatch, ArrowError> {
    let mut b = BatchBuilder::new()
        .text("step", vec![Some(step_id); rows.len()])
        .text("gait", rows.iter().map(|r| Some(r.gait)))
        .uint(
            "cells_per_length",
            rows.iter().map(|r| u64::from(r.cells_per_length)),
        )
        .float("objective", rows.iter().map(|r| r.objective))
        .float("start_objective", rows.iter().map(|r| r.start_objective))
        .float(
            "gain_percent",
            rows.iter()
                .map(|r| gain_percent(r.objective, r.start_objective)),
        )
        .text("status", rows.iter().map(|r| Some(r.status)))
        .text("reason", rows.iter().map(|r| r.reason))
        .text("rollout_id", rows.iter().map(|r| r.rollout_id));
    for (k, name) in GaitParams::NAMES.iter().enumerate() {
        b = b.float(name, rows.iter().map(|r| Some(r.params[k])));
    }
    b.build()
}

/// The `resolution_gain` table's columns.
pub(crate) fn resolution_gain_schema() -> SchemaRef {
    gain_batch("", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}
