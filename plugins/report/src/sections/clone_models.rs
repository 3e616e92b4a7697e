//! The clone models section: test-loss curves and the table of every trained model.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use super::{Result, md_table, number, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Series, save, significant};
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};
use crate::{Section, embed};

/// Learning curves of one group of model steps (`label` of a (run, step) row), test loss per epoch.
pub(super) fn loss_curves(
    lake: &Lake,
    steps: &[&StepRef],
    label: impl Fn(&str, i64, i64) -> String,
) -> Result<Vec<Series>> {
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT run, step, kind, layers, width, epoch, test_loss, validation_loss FROM last_training \
             WHERE {} ORDER BY run, step, epoch",
            step_filter(steps, "step")
        ),
    )?
    else {
        return Ok(Vec::new());
    };
    let (runs, ids, kinds) = (
        texts(&frame, "run")?,
        texts(&frame, "step")?,
        texts(&frame, "kind")?,
    );
    let (layers, widths) = (numbers(&frame, "layers")?, numbers(&frame, "width")?);
    let (epochs, test, validation) = (
        numbers(&frame, "epoch")?,
        numbers(&frame, "test_loss")?,
        numbers(&frame, "validation_loss")?,
    );
    let mut groups: BTreeMap<(String, String), Series> = BTreeMap::new();
    for i in 0..ids.len() {
        let key = (runs[i].clone(), ids[i].clone());
        let colour = groups.len();
        let series = groups.entry(key).or_insert_with(|| Series {
            label: label(&kinds[i], layers[i] as i64, widths[i] as i64),
            points: Vec::new(),
            mark: Mark::Line,
            colour,
        });
        let loss = if test[i].is_finite() {
            test[i]
        } else {
            validation[i]
        };
        series.points.push((epochs[i], loss));
    }
    Ok(groups.into_values().collect())
}

/// Final metrics of a model step from the `models` table.
#[derive(Clone)]
pub(super) struct ModelRow {
    pub(super) kind: String,
    pub(super) layers: i64,
    pub(super) width: i64,
    pub(super) epochs: f64,
    pub(super) test_loss: f64,
    pub(super) cosine: f64,
    pub(super) force_error: f64,
    pub(super) torque_error: f64,
}

pub(super) fn model_rows(lake: &Lake, steps: &[&StepRef]) -> Result<Vec<ModelRow>> {
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT kind, layers, width, epochs, test_loss, cosine_similarity, net_force_relative_error, \
             torque_relative_error FROM models WHERE {} ORDER BY kind, layers",
            step_filter(steps, "step")
        ),
    )?
    else {
        return Ok(Vec::new());
    };
    let kinds = texts(&frame, "kind")?;
    let cols: Vec<Vec<f64>> = [
        "layers",
        "width",
        "epochs",
        "test_loss",
        "cosine_similarity",
        "net_force_relative_error",
        "torque_relative_error",
    ]
    .iter()
    .map(|c| numbers(&frame, c))
    .collect::<Result<_>>()?;
    Ok((0..kinds.len())
        .map(|i| ModelRow {
            kind: kinds[i].clone(),
            layers: cols[0][i] as i64,
            width: cols[1][i] as i64,
            epochs: cols[2][i],
            test_loss: cols[3][i],
            cosine: cols[4][i],
            force_error: cols[5][i],
            torque_error: cols[6][i],
        })
        .collect())
}

pub(super) fn model_table<'a>(rows: impl IntoIterator<Item = &'a ModelRow>) -> String {
    let body: Vec<Vec<String>> = rows
        .into_iter()
        .map(|r| {
            vec![
                r.kind.clone(),
                r.layers.to_string(),
                r.width.to_string(),
                number(r.epochs),
                number(r.test_loss),
                number(r.cosine),
                format!("{:.1}%", 100.0 * r.force_error),
                format!("{:.1}%", 100.0 * r.torque_error),
            ]
        })
        .collect();
    md_table(
        &[
            "model",
            "layers",
            "width",
            "epochs",
            "test loss",
            "cosine similarity",
            "net force error",
            "torque error",
        ],
        &body,
    )
}

/// LSTM vs RNN vs ResNet (the paper's figure of test losses): the models at the most common depth.
pub(super) fn clone_models(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let models = with_plugin(steps, "model/");
    let mut section = Section::default();
    if models.is_empty() {
        section
            .notes
            .push("no model/* steps: no clone loss curves".into());
        return Ok(section);
    }
    let rows = model_rows(lake, &models)?;
    // The comparison is at one depth: the paper's 3 when present, else the most common.
    let depth = if rows.iter().any(|r| r.layers == 3) {
        3
    } else {
        let mut counts: BTreeMap<i64, usize> = BTreeMap::new();
        for r in &rows {
            *counts.entry(r.layers).or_default() += 1;
        }
        counts
            .into_iter()
            .max_by_key(|(_, n)| *n)
            .map_or(0, |(d, _)| d)
    };
    let at_depth: Vec<&ModelRow> = rows.iter().filter(|r| r.layers == depth).collect();
    let kinds: Vec<&str> = {
        let mut k: Vec<&str> = at_depth.iter().map(|r| r.kind.as_str()).collect();
        k.dedup();
        k
    };
    let curves: Vec<Series> = loss_curves(lake, &models, |kind, layers, width| {
        format!("{kind} {layers}x{width}")
    })?
    .into_iter()
    .filter(|s| {
        s.label
            .split(' ')
            .nth(1)
            .is_some_and(|l| l.starts_with(&format!("{depth}x")))
    })
    .collect();
    let _ = writeln!(section.markdown, "## Clone: test loss by model\n");
    if !curves.is_empty() {
        let chart = Chart {
            title: format!("Clone test loss per epoch ({depth} layers)"),
            x_label: "epoch".into(),
            y_label: "test loss (MSE + cosine, normalised)".into(),
            log_y: true,
            equal_aspect: false,
            series: curves,
        };
        let figure = save(
            dir,
            "clone-loss-by-model",
            "Clone test loss per epoch by model type (log scale)",
            &Drawing::Chart(chart),
        )?;
        section.markdown.push_str(&embed(&figure));
        section.figures.push(figure);
    } else {
        section
            .notes
            .push("no training curves for the model steps".into());
    }
    section
        .markdown
        .push_str(&model_table(at_depth.iter().copied()));
    if kinds.len() >= 2 {
        let mut best: Vec<(&str, f64)> = kinds
            .iter()
            .map(|k| {
                let loss = at_depth
                    .iter()
                    .filter(|r| r.kind == *k)
                    .map(|r| r.test_loss)
                    .fold(f64::INFINITY, f64::min);
                (*k, loss)
            })
            .collect();
        best.sort_by(|a, b| a.1.total_cmp(&b.1));
        let order: Vec<String> = best
            .iter()
            .map(|(k, l)| format!("{k} ({})", significant(*l)))
            .collect();
        let paper = ["lstm", "rnn", "resnet"];
        let ours: Vec<&str> = best
            .iter()
            .map(|(k, _)| *k)
            .filter(|k| paper.contains(k))
            .collect();
        let expected: Vec<&str> = paper.iter().copied().filter(|k| ours.contains(k)).collect();
        let verdict = if ours == expected {
            "agrees with"
        } else {
            "differs from"
        };
        let _ = writeln!(
            section.markdown,
            "Test loss order here: {}. The paper found LSTM < RNN < ResNet; this {verdict} it.\n",
            order.join(" < ")
        );
    }
    Ok(section)
}
