//! `analysis/clone-report`: compares trained clones from the lake's `models` and `training` tables: a
//! Markdown table of their test metrics, sorted by test loss, and an SVG plot of the test loss against the
//! epoch (log scale), as in the paper's figures. The models are the `models` input, or with `pipeline:` every
//! model trained by any run of that pipeline (the runs of a sweep).

use polars::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use wriggler_lake::query::sql;
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, many_inputs, register_plugin,
};

/// `analysis/clone-report`.
pub struct CloneReport;

/// Settings of `analysis/clone-report`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CloneReportConfig {
    /// Also include every model trained by runs of this pipeline (run ids `<pipeline>-...`), e.g. the runs of
    /// a `--multirun` sweep over depth.
    pub pipeline: Option<String>,
    /// Print the table to the terminal. Default false.
    pub print: bool,
}

impl Plugin for CloneReport {
    type Config = CloneReportConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "clone-report";
    const DESCRIPTION: &'static str =
        "test metrics and test-loss curves of trained clones, from the lake";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::many(
            "models",
            ArtifactType::Model,
            "the trained clones to compare",
        )]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown report (with an SVG plot beside it)",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if let Some(p) = &config.pipeline
            && (p.is_empty() || p.contains('\''))
        {
            return Err(ConfigIssue::at(
                "pipeline",
                "a pipeline name without quotes",
            ));
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let mut keys: Vec<String> = Vec::new();
        for artifact in many_inputs(inputs, "models") {
            let Artifact::Model { path, .. } = artifact else {
                return Err(StepError::Input {
                    slot: "models".into(),
                    message: "expected models".into(),
                });
            };
            // `<lake>/models/run=<run>/<step>/checkpoint.json`.
            let p = std::path::Path::new(path);
            let step = p
                .parent()
                .and_then(|d| d.file_name())
                .map(|s| s.to_string_lossy().to_string());
            let run = p
                .parent()
                .and_then(|d| d.parent())
                .and_then(|d| d.file_name())
                .and_then(|s| s.to_str())
                .and_then(|s| s.strip_prefix("run="))
                .map(str::to_string);
            match (run, step) {
                (Some(run), Some(step)) => {
                    keys.push(format!("(run = '{run}' AND step = '{step}')"))
                }
                _ => {
                    return Err(StepError::Other(format!(
                        "{path}: not a checkpoint in a lake's models folder"
                    )));
                }
            }
        }
        if let Some(pipeline) = &config.pipeline {
            keys.push(format!("run LIKE '{pipeline}-%'"));
        }
        let filter = keys.join(" OR ");
        let models = sql(
            ctx.lake,
            &format!(
                "SELECT run, step, model, parameters, epochs, best_epoch, test_loss, test_mse, cosine_similarity, \
                 net_force_relative_error, torque_relative_error, train_seconds FROM models WHERE {filter} ORDER BY test_loss"
            ),
        )?;
        let curves = sql(
            ctx.lake,
            &format!(
                "SELECT run, step, model, epoch, test_loss FROM last_training WHERE {filter} ORDER BY run, step, epoch"
            ),
        )?;
        let mut md = String::new();
        let _ = writeln!(md, "# Clone comparison ({})\n", ctx.run_id);
        let _ = writeln!(
            md,
            "| model | run / step | parameters | epochs (best) | test loss | per-point MSE | cosine | net force error | torque error | train s |"
        );
        let _ = writeln!(
            md,
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        );
        let col = |name: &str| {
            models
                .column(name)
                .map_err(|e| StepError::Other(e.to_string()))
        };
        let text = |name: &str| -> Result<Vec<String>, StepError> {
            Ok(col(name)?
                .str()
                .map_err(|e| StepError::Other(e.to_string()))?
                .iter()
                .map(|v| v.unwrap_or("").to_string())
                .collect())
        };
        let num = |name: &str| -> Result<Vec<f64>, StepError> {
            let c = col(name)?
                .cast(&DataType::Float64)
                .map_err(|e| StepError::Other(e.to_string()))?;
            Ok(c.f64()
                .map_err(|e| StepError::Other(e.to_string()))?
                .iter()
                .map(|v| v.unwrap_or(f64::NAN))
                .collect())
        };
        let (run, step, model) = (text("run")?, text("step")?, text("model")?);
        let (params, epochs, best) = (num("parameters")?, num("epochs")?, num("best_epoch")?);
        let (loss, mse, cos, force, torque, secs) = (
            num("test_loss")?,
            num("test_mse")?,
            num("cosine_similarity")?,
            num("net_force_relative_error")?,
            num("torque_relative_error")?,
            num("train_seconds")?,
        );
        for i in 0..models.height() {
            let _ = writeln!(
                md,
                "| {} | {} / {} | {} | {} ({}) | {:.4} | {:.4} | {:.3} | {:.1}% | {:.1}% | {:.0} |",
                model[i],
                run[i],
                step[i],
                params[i],
                epochs[i],
                best[i],
                loss[i],
                mse[i],
                cos[i],
                100.0 * force[i],
                100.0 * torque[i],
                secs[i]
            );
        }
        let svg = loss_plot(&curves).map_err(|e| StepError::Other(e.to_string()))?;
        let report = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        let svg_path = report.with_extension("svg");
        wriggler_lake::Lake::write_bytes_atomic(&svg_path, svg.as_bytes())?;
        let _ = writeln!(md, "\nTest loss against epoch: {}", svg_path.display());
        let report = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        if config.print {
            eprintln!("{md}");
        }
        Ok(Artifact::report_outputs(&report))
    }
}

register_plugin!(CloneReport);

/// An SVG line plot of test loss (log scale) against epoch, one line per (run, step).
fn loss_plot(curves: &DataFrame) -> PolarsResult<String> {
    let run = curves.column("run")?.str()?.clone();
    let step = curves.column("step")?.str()?.clone();
    let model = curves.column("model")?.str()?.clone();
    let epoch = curves.column("epoch")?.cast(&DataType::Float64)?;
    let epoch = epoch.f64()?;
    let loss = curves.column("test_loss")?.f64()?.clone();
    let mut lines: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for i in 0..curves.height() {
        let key = format!(
            "{} ({})",
            model.get(i).unwrap_or(""),
            step.get(i).unwrap_or("")
        );
        let full = format!("{}/{}", run.get(i).unwrap_or(""), key);
        let (Some(e), Some(l)) = (epoch.get(i), loss.get(i)) else {
            continue;
        };
        if !(l.is_finite() && l > 0.0) {
            continue;
        }
        match lines.last_mut() {
            Some((k, points)) if *k == full => points.push((e, l.log10())),
            _ => lines.push((full, vec![(e, l.log10())])),
        }
    }
    let (w, h, m) = (720.0, 420.0, 60.0);
    let all = lines.iter().flat_map(|(_, p)| p.iter());
    let (mut x1, mut y0, mut y1) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in all {
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let px = |x: f64| m + (x - 1.0) / (x1 - 1.0).max(1.0) * (w - 2.0 * m);
    let py = |y: f64| h - m - (y - y0) / (y1 - y0) * (h - 2.0 * m);
    let colours = [
        "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
        "#17becf",
    ];
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <line x1=\"{m}\" y1=\"{b}\" x2=\"{r}\" y2=\"{b}\" stroke=\"black\"/><line x1=\"{m}\" y1=\"{m}\" x2=\"{m}\" y2=\"{b}\" stroke=\"black\"/>\n\
         <text x=\"{cx}\" y=\"{t}\" text-anchor=\"middle\">epoch (1 to {x1})</text>\n\
         <text x=\"14\" y=\"{cy}\" transform=\"rotate(-90 14 {cy})\" text-anchor=\"middle\">test loss (log10)</text>\n",
        b = h - m,
        r = w - m,
        cx = w / 2.0,
        t = h - 20.0,
        cy = h / 2.0,
    );
    let mut decade = y0;
    while decade <= y1 {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{}</text>",
            m - 6.0,
            py(decade) + 4.0,
            decade as i64
        );
        decade += 1.0;
    }
    for (k, (name, points)) in lines.iter().enumerate() {
        let colour = colours[k % colours.len()];
        let path: Vec<String> = points
            .iter()
            .map(|(x, y)| format!("{:.1},{:.1}", px(*x), py(*y)))
            .collect();
        let _ = writeln!(
            svg,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\" points=\"{}\"/>",
            path.join(" ")
        );
        let label = name.rsplit('/').next().unwrap_or(name);
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" fill=\"{colour}\">{label}</text>",
            w - m - 150.0,
            m + 14.0 * k as f64
        );
    }
    svg.push_str("</svg>\n");
    Ok(svg)
}
