//! `analysis/report`: the report as the last step of a pipeline (`pipelines/paper.yaml`).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::{
    Artifact, ArtifactType, Inputs, Outputs, Plugin, PluginKind, SlotSpec, StepContext, StepError,
    register_plugin,
};

use crate::build_report;

/// `analysis/report`.
pub struct ReportPlugin;

/// Settings of `analysis/report`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReportConfig {
    /// Further runs (ids, or patterns with `*`) to cover besides this one, e.g. `["clone-depth-*"]`.
    pub runs: Vec<String>,
    /// Also print the report to the terminal. Default false.
    pub print: bool,
}

impl Plugin for ReportPlugin {
    type Config = ReportConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "report";
    const DESCRIPTION: &'static str = "The paper's figures (PNG + SVG) and a Markdown report of this run (and `runs`) from the lake";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::many(
            "after",
            ArtifactType::Report,
            "reports of the steps to cover (they run first; their Markdown is linked)",
        )]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown report",
        )]
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let mut runs = vec![ctx.run_id.to_string()];
        runs.extend(config.runs.iter().cloned());
        let dir = ctx
            .lake
            .run_dir(ctx.run_id)
            .join("reports")
            .join(ctx.step_id);
        ctx.lake.ensure_writable(&dir.join("report.md"))?;
        let report =
            build_report(ctx.lake, &runs, &dir).map_err(|e| StepError::Other(e.to_string()))?;
        if config.print {
            let text = std::fs::read_to_string(&report.markdown).unwrap_or_default();
            ctx.progress.suspend(|| eprintln!("{text}"));
        }
        Ok(Artifact::report_outputs(&report.markdown))
    }
}

register_plugin!(ReportPlugin);
