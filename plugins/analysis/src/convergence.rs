//! `analysis/convergence`: one gait run in the CFD at several resolutions, each gait period's displacement
//! and the net displacement at each, the observed order of convergence and the Richardson estimate of the
//! converged value from the three finest resolutions. One row per resolution and quantity in the
//! `convergence` table, and a Markdown table.

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::fmt::Write as _;
use wriggler_lake::BatchBuilder;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::error::ArrowError;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_lake::frame::Frame;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, RecordTarget,
    RolloutPlan, SlotSpec, SolverSpec, StartPose, StepContext, StepError, input_gait,
    record_rollout, register_plugin,
};

/// Settings of `analysis/convergence`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ConvergenceConfig {
    /// The CFD and its settings; `grid.cells_per_length` is replaced by each of `cells_per_length`.
    /// Default `solver/ib-lbm`.
    pub solver: SolverSpec,
    /// The resolutions, in cells per body length, at least three for an extrapolation. Default
    /// [48, 64, 96].
    pub cells_per_length: Vec<u32>,
    /// Rollout length in whole gait periods, from rest. Default 3.
    pub cycles: u32,
    /// Two resolutions agree when their values differ by less than this fraction of the finer one's.
    /// Default 0.02.
    pub tolerance: f64,
    /// Rollouts run at once; 0 = one per core. Default 0.
    pub parallel: usize,
}

impl Default for ConvergenceConfig {
    fn default() -> Self {
        Self {
            solver: SolverSpec::new("solver/ib-lbm", json!({})),
            cells_per_length: vec![48, 64, 96],
            cycles: 3,
            tolerance: 0.02,
            parallel: 0,
        }
    }
}

impl ConvergenceConfig {
    /// The solver at `cells` cells per body length.
    fn at(&self, cells: u32) -> Result<SolverSpec, ConfigIssue> {
        self.solver
            .at_resolution(cells)
            .map_err(|i| i.under("solver"))
    }
}

/// The observed order and the extrapolated value of a quantity from three resolutions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Richardson {
    /// Observed order p of f(h) = f0 + C h^p.
    pub order: f64,
    /// The extrapolated f0.
    pub value: f64,
}

/// Fits f(h) = f0 + C h^p through three values `f` at grid spacings `h` (any order of resolutions, any
/// ratios): p from (f1 - f2) / (f2 - f3) = (h1^p - h2^p) / (h2^p - h3^p), solved by bisection over
/// p in [0.05, 10] (the right side grows with p). None when the differences change sign (the values are not
/// monotone in h, so no single power fits) or p falls outside that range.
pub fn richardson(h: [f64; 3], f: [f64; 3]) -> Option<Richardson> {
    let mut points: Vec<(f64, f64)> = h.into_iter().zip(f).collect();
    points.sort_by(|a, b| b.0.total_cmp(&a.0));
    let [(h1, f1), (h2, f2), (h3, f3)] = [points[0], points[1], points[2]];
    if !(h1 > h2 && h2 > h3 && h3 > 0.0) {
        return None;
    }
    let ratio = (f1 - f2) / (f2 - f3);
    if !(ratio.is_finite() && ratio > 0.0) {
        return None;
    }
    let model = |p: f64| (h1.powf(p) - h2.powf(p)) / (h2.powf(p) - h3.powf(p));
    let (mut low, mut high) = (0.05, 10.0);
    if !(model(low) <= ratio && ratio <= model(high)) {
        return None;
    }
    for _ in 0..200 {
        let mid = 0.5 * (low + high);
        if model(mid) < ratio {
            low = mid;
        } else {
            high = mid;
        }
    }
    let order = 0.5 * (low + high);
    let c = (f2 - f3) / (h2.powf(order) - h3.powf(order));
    Some(Richardson {
        order,
        value: f3 - c * h3.powf(order),
    })
}

/// The displacement of the centre of mass over each whole gait period of `frames`, from the frames nearest
/// to t = k `period` (within half the frames' mean spacing, else None for the periods it bounds).
pub fn period_displacements(frames: &[Frame], period: f64, cycles: u32) -> Vec<Option<f64>> {
    let spacing = match frames {
        [first, .., last] => (last.time - first.time) / (frames.len() - 1) as f64,
        _ => return vec![None; cycles as usize],
    };
    let at = |t: f64| {
        frames
            .iter()
            .min_by(|a, b| (a.time - t).abs().total_cmp(&(b.time - t).abs()))
            .filter(|f| (f.time - t).abs() <= 0.5 * spacing + 1e-9 * period)
            .map(|f| (f.x, f.y))
    };
    let ends: Vec<Option<(f64, f64)>> = (0..=cycles).map(|k| at(k as f64 * period)).collect();
    ends.windows(2)
        .map(|w| {
            let ((x0, y0), (x1, y1)) = (w[0]?, w[1]?);
            Some((x1 - x0).hypot(y1 - y0))
        })
        .collect()
}

/// `analysis/convergence`.
pub struct Convergence;

impl Plugin for Convergence {
    type Config = ConvergenceConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "convergence";
    const DESCRIPTION: &'static str = "one gait in the CFD at several resolutions: each period's displacement, the observed order and the Richardson estimate";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::optional(
            "gait",
            ArtifactType::Gait,
            "the gait (default: the larva gait)",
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
        if config.cells_per_length.len() < 2 {
            return Err(ConfigIssue::at(
                "cells_per_length",
                "name at least two resolutions (three for an extrapolation)",
            ));
        }
        for (i, &n) in config.cells_per_length.iter().enumerate() {
            if config.cells_per_length[..i].contains(&n) {
                return Err(ConfigIssue::at(
                    &format!("cells_per_length[{i}]"),
                    format!("{n} is named twice"),
                ));
            }
            config.at(n).map_err(|issue| {
                ConfigIssue::at(&format!("cells_per_length[{i}]"), issue.message)
            })?;
        }
        if !(1..=100).contains(&config.cycles) {
            return Err(ConfigIssue::at(
                "cycles",
                format!("must be in 1..=100, got {}", config.cycles),
            ));
        }
        if !(config.tolerance.is_finite() && config.tolerance > 0.0) {
            return Err(ConfigIssue::at(
                "tolerance",
                format!("must be a positive fraction, got {}", config.tolerance),
            ));
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let gait = input_gait(inputs)?;
        let mut cells = config.cells_per_length.clone();
        cells.sort_unstable();
        let solvers = cells
            .iter()
            .map(|&n| config.at(n))
            .collect::<Result<Vec<_>, _>>()
            .map_err(StepError::Config)?;
        let plan = RolloutPlan {
            cycles: f64::from(config.cycles),
            start: StartPose::default(),
        };
        let pool = wriggler_plugin::rollout_pool(config.parallel)?;
        let target = RecordTarget::of(ctx);
        // The finest (longest) first.
        let outcomes: Vec<_> = pool.install(|| {
            solvers
                .par_iter()
                .rev()
                .map(|solver| {
                    record_rollout(
                        &target,
                        solver.uses(),
                        solver.config(),
                        || solver.build(),
                        &gait,
                        &plan,
                    )
                })
                .collect()
        });
        if ctx.interrupt.is_raised() {
            return Err(StepError::Interrupted);
        }
        let quantities: Vec<String> = (1..=config.cycles)
            .map(|k| format!("cycle {k}"))
            .chain(["net".to_string()])
            .collect();
        // values[r][q] for resolution r (coarsest first) and quantity q, and each resolution's rollout.
        let mut values = vec![vec![None; quantities.len()]; cells.len()];
        let mut runs: Vec<(String, Option<String>, Option<String>)> = Vec::new();
        for (r, outcome) in outcomes.into_iter().rev().enumerate() {
            match outcome {
                Ok(rollout) if rollout.status == "complete" => {
                    let path = ctx.lake.mcap_path(&rollout.run_id, &rollout.rollout_id);
                    let (frames, _) = wriggler_lake::mcap_rec::read_frames(&path)?;
                    let per_period = period_displacements(&frames, gait.period(), config.cycles);
                    for (q, v) in per_period.iter().enumerate() {
                        values[r][q] = *v;
                    }
                    values[r][quantities.len() - 1] = Some(rollout.displacement);
                    runs.push(("complete".into(), None, Some(rollout.rollout_id)));
                }
                Ok(rollout) => runs.push((
                    rollout.status.clone(),
                    Some(format!("the rollout is {}", rollout.status)),
                    Some(rollout.rollout_id),
                )),
                Err(StepError::RolloutFailed { rollout_id, source }) => {
                    runs.push(("failed".into(), Some(source.to_string()), Some(rollout_id)))
                }
                Err(other) => return Err(other),
            }
        }
        let estimates: Vec<Option<Richardson>> = (0..quantities.len())
            .map(|q| finest_three(&cells, &values, q))
            .collect();
        let rows: Vec<ConvergenceRow<'_>> = (0..cells.len())
            .flat_map(|r| (0..quantities.len()).map(move |q| (r, q)))
            .map(|(r, q)| {
                let value = values[r][q];
                let finer = values.get(r + 1).and_then(|v| v[q]);
                let estimate = estimates[q];
                ConvergenceRow {
                    cells_per_length: cells[r],
                    quantity: &quantities[q],
                    value,
                    change_to_finer: relative(value, finer),
                    within_tolerance: relative(value, finer).map(|c| c.abs() < config.tolerance),
                    extrapolated: estimate.map(|e| e.value),
                    order: estimate.map(|e| e.order),
                    error_to_extrapolated: relative(value, estimate.map(|e| e.value)),
                    status: &runs[r].0,
                    reason: runs[r].1.as_deref(),
                    rollout_id: runs[r].2.as_deref(),
                }
            })
            .collect();
        let batch = convergence_batch(ctx.step_id, &rows)
            .map_err(|e| StepError::Other(format!("convergence table: {e}")))?;
        ctx.lake.write_table(
            "convergence",
            ctx.run_id,
            ctx.shard.index,
            ctx.step_id,
            &batch,
            &[],
        )?;
        let md = report(ctx.run_id, config, &cells, &quantities, &values, &estimates);
        let path = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        ctx.progress.suspend(|| eprintln!("{md}"));
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(Convergence);

/// (value - reference) / reference.
fn relative(value: Option<f64>, reference: Option<f64>) -> Option<f64> {
    let (v, r) = (value?, reference?);
    (r != 0.0).then(|| (v - r) / r)
}

/// The Richardson estimate of quantity `q` from the three finest resolutions that have it.
fn finest_three(cells: &[u32], values: &[Vec<Option<f64>>], q: usize) -> Option<Richardson> {
    let known: Vec<(f64, f64)> = cells
        .iter()
        .zip(values)
        .filter_map(|(&n, v)| v[q].map(|value| (1.0 / f64::from(n), value)))
        .collect();
    let [.., a, b, c] = known[..] else {
        return None;
    };
    richardson([a.0, b.0, c.0], [a.1, b.1, c.1])
}

/// The Markdown table: a row per resolution, a column per quantity (mm), the extrapolation and each
/// resolution's error against it.
fn report(
    run_id: &str,
    config: &ConvergenceConfig,
    cells: &[u32],
    quantities: &[String],
    values: &[Vec<Option<f64>>],
    estimates: &[Option<Richardson>],
) -> String {
    let mm = |v: Option<f64>| v.map_or("failed".into(), |v| format!("{:.3}", v * 1e3));
    let mut md = String::new();
    let _ = writeln!(md, "# Convergence in resolution ({run_id})\n");
    let _ = writeln!(
        md,
        "Displacement of the centre of mass over each gait period and in all ({} periods from rest) in {}, \
         in mm. The extrapolation fits f0 + C h^p through the three finest resolutions; in brackets each \
         value's difference from it. Neighbouring resolutions agree when they differ by less than {:.1}%.\n",
        config.cycles,
        config.solver.uses(),
        100.0 * config.tolerance
    );
    let _ = writeln!(md, "| cells per L | {} |", quantities.join(" | "));
    let _ = writeln!(md, "|{}", " --- |".repeat(1 + quantities.len()));
    for (r, &n) in cells.iter().enumerate() {
        let mut line = format!("| {n} |");
        for (q, value) in values[r].iter().enumerate() {
            let error = relative(*value, estimates[q].map(|e| e.value));
            let _ = write!(
                line,
                " {}{} |",
                mm(*value),
                error.map_or(String::new(), |e| format!(" ({:+.1}%)", 100.0 * e))
            );
        }
        let _ = writeln!(md, "{line}");
    }
    let mut line = "| extrapolated (order) |".to_string();
    for estimate in estimates {
        let _ = write!(
            line,
            " {} |",
            estimate.map_or("not monotone".into(), |e| format!(
                "{} ({:.2})",
                mm(Some(e.value)),
                e.order
            ))
        );
    }
    let _ = writeln!(md, "{line}");
    let _ = writeln!(md, "\nChange from each resolution to the next finer one:\n");
    let _ = writeln!(md, "| from - to | {} |", quantities.join(" | "));
    let _ = writeln!(md, "|{}", " --- |".repeat(1 + quantities.len()));
    for (r, pair) in values.windows(2).enumerate() {
        let mut line = format!("| {} - {} |", cells[r], cells[r + 1]);
        for (&value, &finer) in pair[0].iter().zip(&pair[1]) {
            let change = relative(value, finer);
            let _ = write!(
                line,
                " {} |",
                change.map_or("-".into(), |c| format!(
                    "{:+.1}%{}",
                    100.0 * c,
                    if c.abs() < config.tolerance {
                        " ok"
                    } else {
                        ""
                    }
                ))
            );
        }
        let _ = writeln!(md, "{line}");
    }
    md
}

/// One `convergence` row: a quantity at one resolution.
struct ConvergenceRow<'a> {
    cells_per_length: u32,
    quantity: &'a str,
    value: Option<f64>,
    change_to_finer: Option<f64>,
    within_tolerance: Option<bool>,
    extrapolated: Option<f64>,
    order: Option<f64>,
    error_to_extrapolated: Option<f64>,
    status: &'a str,
    reason: Option<&'a str>,
    rollout_id: Option<&'a str>,
}

/// The `convergence` rows of step `step_id`.
fn convergence_batch(
    step_id: &str,
    rows: &[ConvergenceRow<'_>],
) -> Result<RecordBatch, ArrowError> {
    BatchBuilder::new()
        .text("step", vec![Some(step_id); rows.len()])
        .uint(
            "cells_per_length",
            rows.iter().map(|r| u64::from(r.cells_per_length)),
        )
        .text("quantity", rows.iter().map(|r| Some(r.quantity)))
        .float("value", rows.iter().map(|r| r.value))
        .float("change_to_finer", rows.iter().map(|r| r.change_to_finer))
        .boolean_nullable("within_tolerance", rows.iter().map(|r| r.within_tolerance))
        .float("extrapolated", rows.iter().map(|r| r.extrapolated))
        .float("order", rows.iter().map(|r| r.order))
        .float(
            "error_to_extrapolated",
            rows.iter().map(|r| r.error_to_extrapolated),
        )
        .text("status", rows.iter().map(|r| Some(r.status)))
        .text("reason", rows.iter().map(|r| r.reason))
        .text("rollout_id", rows.iter().map(|r| r.rollout_id))
        .build()
}

/// The `convergence` table's columns.
pub(crate) fn convergence_schema() -> SchemaRef {
    convergence_batch("", &[])
        .expect("an empty batch has consistent columns")
        .schema()
}

wriggler_lake::register_table!(
    "convergence",
    "one row per resolution and quantity of analysis/convergence: step, cells per body length, quantity (cycle k: the displacement over gait period k; net: over the rollout), value (m), relative change to the next finer resolution and whether it is within the tolerance, the Richardson estimate from the three finest resolutions and its observed order, the value's relative error against it, status and reason, rollout",
    schema = convergence_schema
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn richardson_recovers_the_order_and_limit_of_a_power_law() {
        let f = |h: f64| 5.0 + 2.0 * h.powf(1.3);
        let h = [1.0 / 48.0, 1.0 / 64.0, 1.0 / 128.0];
        let fit = richardson(h, h.map(f)).unwrap();
        assert!((fit.order - 1.3).abs() < 1e-9, "{fit:?}");
        assert!((fit.value - 5.0).abs() < 1e-12, "{fit:?}");
        // The same from a decreasing sequence in any order, and the classical ratio-2 formula.
        let g = |h: f64| 1.0 - 0.5 * h * h;
        let h2 = [1.0 / 96.0, 1.0 / 48.0, 1.0 / 192.0];
        let fit = richardson(h2, h2.map(g)).unwrap();
        assert!((fit.order - 2.0).abs() < 1e-9 && (fit.value - 1.0).abs() < 1e-14);
    }

    #[test]
    fn richardson_refuses_values_that_are_not_monotone() {
        let h = [0.1, 0.05, 0.025];
        assert_eq!(richardson(h, [1.0, 1.1, 1.05]), None);
        assert_eq!(richardson(h, [1.0, 1.0, 1.0]), None);
        assert_eq!(richardson([0.1, 0.1, 0.05], [1.0, 2.0, 3.0]), None);
    }

    fn frame(time: f64, x: f64, y: f64) -> Frame {
        Frame {
            time,
            x,
            y,
            ..Frame::default()
        }
    }

    #[test]
    fn period_displacements_take_the_frames_at_whole_periods() {
        // Ten frames per period of 0.5 s; the body moves along x by k^2 mm by period k, and sideways within
        // each period so that only the frames at whole periods give these numbers.
        let frames: Vec<Frame> = (0..=30)
            .map(|i| {
                let t = i as f64 * 0.05;
                let k = t / 0.5;
                frame(t, 1e-3 * k * k, 1e-3 * (std::f64::consts::TAU * k).sin())
            })
            .collect();
        let d = period_displacements(&frames, 0.5, 3);
        for (got, want) in d.iter().zip([1e-3, 3e-3, 5e-3]) {
            assert!((got.unwrap() - want).abs() < 1e-12, "{d:?}");
        }
        // A rollout cut short has no displacement for the periods it does not reach.
        let d = period_displacements(&frames[..25], 0.5, 3);
        assert!(d[0].is_some() && d[1].is_some() && d[2].is_none(), "{d:?}");
    }
}
