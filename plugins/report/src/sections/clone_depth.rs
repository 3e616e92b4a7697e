//! The clone depth section: the LSTM's test loss against its depth, one curve per depth.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use super::clone_models::{ModelRow, loss_curves, model_rows, model_table};
use super::{Result, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Series, save, significant};
use crate::sources::StepRef;
use crate::{Section, embed};

/// LSTM depth study: one curve per depth and the final test loss against depth.
pub(super) fn clone_depth(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let lstm = with_plugin(steps, "model/lstm");
    let mut section = Section::default();
    let all = model_rows(lake, &lstm)?;
    // The study compares depths at one width: the width trained at the most depths.
    let mut depths_at: BTreeMap<i64, Vec<i64>> = BTreeMap::new();
    for r in &all {
        let depths = depths_at.entry(r.width).or_default();
        if !depths.contains(&r.layers) {
            depths.push(r.layers);
        }
    }
    let width = depths_at
        .iter()
        .max_by_key(|(_, d)| d.len())
        .map_or(0, |(w, _)| *w);
    let rows: Vec<ModelRow> = all.into_iter().filter(|r| r.width == width).collect();
    let mut depths: Vec<i64> = rows.iter().map(|r| r.layers).collect();
    depths.sort_unstable();
    depths.dedup();
    if depths.len() < 2 {
        section
            .notes
            .push("fewer than two LSTM depths: no depth study".into());
        return Ok(section);
    }
    let _ = writeln!(section.markdown, "## Clone: LSTM depth ({width} units)\n");
    let mut curves = loss_curves(lake, &lstm, |_, layers, width| {
        format!(
            "{layers} layer{} x{width}",
            if layers == 1 { "" } else { "s" }
        )
    })?;
    curves.retain(|s| s.label.ends_with(&format!("x{width}")));
    curves.sort_by_key(|s| {
        s.label
            .split(' ')
            .next()
            .and_then(|d| d.parse::<i64>().ok())
    });
    for (i, c) in curves.iter_mut().enumerate() {
        c.colour = i;
    }
    if !curves.is_empty() {
        let chart = Chart {
            title: format!("LSTM clone ({width} units) test loss per epoch by depth"),
            x_label: "epoch".into(),
            y_label: "test loss".into(),
            log_y: true,
            equal_aspect: false,
            series: curves,
        };
        let figure = save(
            dir,
            "clone-loss-by-depth",
            "LSTM test loss per epoch by depth (log scale)",
            &Drawing::Chart(chart),
        )?;
        section.markdown.push_str(&embed(&figure));
        section.figures.push(figure);
    }
    // The best (lowest) test loss at each depth, when a depth was trained more than once.
    let best_at = |d: i64| {
        rows.iter()
            .filter(|r| r.layers == d)
            .map(|r| r.test_loss)
            .fold(f64::INFINITY, f64::min)
    };
    let points: Vec<(f64, f64)> = depths.iter().map(|&d| (d as f64, best_at(d))).collect();
    let chart = Chart {
        title: "LSTM clone: final test loss against depth".into(),
        x_label: "layers".into(),
        y_label: "test loss".into(),
        log_y: false,
        equal_aspect: false,
        series: vec![
            Series {
                label: "test loss".into(),
                points: points.clone(),
                mark: Mark::Line,
                colour: 0,
            },
            Series {
                label: String::new(),
                points: points.clone(),
                mark: Mark::Dots,
                colour: 0,
            },
        ],
    };
    let figure = save(
        dir,
        "clone-depth",
        "LSTM final test loss against depth",
        &Drawing::Chart(chart),
    )?;
    section.markdown.push_str(&embed(&figure));
    section.figures.push(figure);
    section.markdown.push_str(&model_table(&rows));
    let mean = |f: &dyn Fn(i64) -> bool| {
        let v: Vec<f64> = points
            .iter()
            .filter(|(d, _)| f(*d as i64))
            .map(|p| p.1)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    match (mean(&|d| d <= 2), mean(&|d| d >= 3)) {
        (Some(shallow), Some(deep)) => {
            let verdict = if shallow > deep { "agrees with" } else { "differs from" };
            let _ = writeln!(
                section.markdown,
                "Mean test loss at 1-2 layers {}, at 3 or more {}. The paper found 1-2 layers worse and 3+ \
                 alike (and chose 3); this {verdict} the first part.\n",
                significant(shallow),
                significant(deep)
            );
        }
        _ => section.notes.push(
            "the depth study lacks depths on one side of 3: the paper's finding (1-2 layers worse than 3+) is not tested"
                .into(),
        ),
    }
    Ok(section)
}
