//! `analysis/*` plugins: steps that read rollouts back from the lake and summarise them.
//!
//! - `analysis/summary`: a Markdown table of the input rollouts (status, displacement, displacement per
//!   cycle, mean speed, heading change), read from the lake's `rollouts` table with polars SQL.
//! - `analysis/convergence` ([`convergence`]): one gait in the CFD at several resolutions, each gait
//!   period's displacement, the observed order and the Richardson estimate.

pub mod convergence;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use wriggler_lake::query::{OutputFormat, format_frame, sql};
use wriggler_plugin::{
    Artifact, ArtifactType, Inputs, Outputs, Plugin, PluginKind, SlotSpec, StepContext, StepError,
    register_plugin,
};

/// `analysis/summary`.
pub struct Summary;

/// Settings of `analysis/summary`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SummaryConfig {
    /// Also print the table to the terminal. Default false.
    pub print: bool,
}

impl Plugin for Summary {
    type Config = SummaryConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "summary";
    const DESCRIPTION: &'static str =
        "Markdown summary of rollouts (displacement, speed, heading) from the lake";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "rollouts",
            ArtifactType::Rollouts,
            "the rollouts to summarise",
        )]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown summary",
        )]
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let Some(Artifact::Rollouts { rollouts }) = inputs.get("rollouts") else {
            return Err(StepError::Input {
                slot: "rollouts".into(),
                message: "expected rollouts".into(),
            });
        };
        let ids: Vec<String> = rollouts
            .iter()
            .map(|r| format!("'{}'", r.rollout_id.replace('\'', "''")))
            .collect();
        let query = format!(
            "SELECT rollout_id, solver, status, cycles, displacement, displacement / cycles AS displacement_per_cycle, \
             mean_speed, heading_change, frames FROM rollouts WHERE rollout_id IN ({}) ORDER BY rollout_id",
            ids.join(", ")
        );
        let frame = sql(ctx.lake, &query)?;
        if frame.height() != rollouts.len() {
            return Err(StepError::Other(format!(
                "the lake holds {} of the {} input rollouts",
                frame.height(),
                rollouts.len()
            )));
        }
        let table = format_frame(&frame, OutputFormat::Csv)?;
        let mut md = String::new();
        let _ = writeln!(md, "# Rollout summary ({})\n", ctx.run_id);
        let mut lines = table.lines();
        if let Some(header) = lines.next() {
            let cols: Vec<&str> = header.split(',').collect();
            let _ = writeln!(md, "| {} |", cols.join(" | "));
            let _ = writeln!(md, "|{}|", vec!["---"; cols.len()].join("|"));
        }
        for line in lines {
            let _ = writeln!(
                md,
                "| {} |",
                line.split(',').collect::<Vec<_>>().join(" | ")
            );
        }
        let path = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        if config.print {
            ctx.progress.suspend(|| eprintln!("{md}"));
        }
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(Summary);
