//! The optimiser progress section: each optimiser's best objective against solver rollouts.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use super::{Result, md_table, number, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Series, save};
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};
use crate::{Section, embed};

pub(super) fn optimiser_progress(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let optimisers = with_plugin(steps, "optimiser/");
    let mut section = Section::default();
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT run, step, optimiser, evaluation, role, objective, best, accepted, status FROM optimiser \
             WHERE {} ORDER BY run, step, evaluation",
            step_filter(&optimisers, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no optimiser rows: no optimiser progress figure".into());
        return Ok(section);
    };
    let (runs, ids, names, roles, accepted) = (
        texts(&frame, "run")?,
        texts(&frame, "step")?,
        texts(&frame, "optimiser")?,
        texts(&frame, "role")?,
        texts(&frame, "accepted").unwrap_or_default(),
    );
    let (evaluations, objectives, best) = (
        numbers(&frame, "evaluation")?,
        numbers(&frame, "objective")?,
        numbers(&frame, "best")?,
    );
    #[derive(Default)]
    struct Progress {
        optimiser: String,
        points: Vec<(f64, f64)>,
        start: f64,
        verify: Vec<f64>,
        spent: f64,
        accepted: usize,
    }
    let mut groups: BTreeMap<(String, String), Progress> = BTreeMap::new();
    for i in 0..ids.len() {
        let p = groups
            .entry((runs[i].clone(), ids[i].clone()))
            .or_insert_with(|| Progress {
                optimiser: names[i].clone(),
                start: f64::NAN,
                ..Progress::default()
            });
        p.spent = p.spent.max(evaluations[i]);
        match roles[i].as_str() {
            "candidate" => {
                let first = p.start.is_nan();
                if first {
                    p.start = objectives[i];
                }
                if best[i].is_finite() {
                    p.points.push((evaluations[i], 1e3 * best[i]));
                }
                // The start is accepted by definition; count the improvements.
                if !first && accepted.get(i).is_some_and(|a| a == "true") {
                    p.accepted += 1;
                }
            }
            "verify" if objectives[i].is_finite() => {
                // A search that decides in the verifying solver (the trust region) accepts there.
                if !p.verify.is_empty() && accepted.get(i).is_some_and(|a| a == "true") {
                    p.accepted += 1;
                }
                p.verify.push(objectives[i]);
            }
            _ => {}
        }
    }
    let _ = writeln!(
        section.markdown,
        "## Optimisers: best displacement against rollouts spent\n"
    );
    let series: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(i, ((_, step), p))| Series {
            label: format!("{} ({step})", p.optimiser),
            points: p.points.clone(),
            mark: Mark::Line,
            colour: i,
        })
        .collect();
    let chart = Chart {
        title: "Optimiser progress".into(),
        x_label: "solver rollouts spent".into(),
        y_label: "best displacement so far (mm)".into(),
        log_y: false,
        equal_aspect: false,
        series,
    };
    let figure = save(
        dir,
        "optimiser-progress",
        "Best displacement against solver rollouts spent, per optimiser",
        &Drawing::Chart(chart),
    )?;
    section.markdown.push_str(&embed(&figure));
    section.figures.push(figure);
    let rows: Vec<Vec<String>> = groups
        .iter()
        .map(|((_, step), p)| {
            let best = p.points.last().map_or(f64::NAN, |q| q.1);
            let start = 1e3 * p.start;
            // The output is the best gait the verifying solver confirmed (better than the start), or the start.
            let verify = match p.verify.first() {
                Some(a) if p.verify.len() > 1 => {
                    let confirmed = p.verify.iter().copied().fold(*a, f64::max);
                    format!("{} -> {}", number(1e3 * a), number(1e3 * confirmed))
                }
                Some(a) => number(1e3 * a),
                None => "-".into(),
            };
            vec![
                step.clone(),
                p.optimiser.clone(),
                number(start),
                number(best),
                format!("{:+.1}%", 100.0 * (best / start - 1.0)),
                number(p.spent),
                p.accepted.to_string(),
                verify,
            ]
        })
        .collect();
    section.markdown.push_str(&md_table(
        &[
            "step",
            "optimiser",
            "start (mm)",
            "best (mm)",
            "gain",
            "rollouts",
            "improvements accepted",
            "verify solver: start -> best confirmed (mm)",
        ],
        &rows,
    ));
    // Relative gain per rollout spent, the measure behind the paper's claim.
    let rate = |name: &str| {
        groups
            .values()
            .find(|p| p.optimiser.contains(name))
            .map(|p| {
                let best = p.points.last().map_or(f64::NAN, |q| q.1 / 1e3);
                ((best / p.start - 1.0), p.spent)
            })
    };
    match (rate("bgps"), rate("hill-climb")) {
        (Some((bgps, bgps_spent)), Some((hc, hc_spent))) if bgps_spent > 0.0 && hc_spent > 0.0 => {
            let supports = bgps / bgps_spent > hc / hc_spent;
            let _ = writeln!(
                section.markdown,
                "The paper's claim: BGPS needs fewer simulations per improvement than hill climbing (O(12) per \
                 step). Here BGPS gained {:+.1}% in {} rollouts and hill climbing {:+.1}% in {}: {}.\n",
                100.0 * bgps,
                number(bgps_spent),
                100.0 * hc,
                number(hc_spent),
                if supports {
                    "this supports the claim"
                } else {
                    "this does not support the claim"
                }
            );
        }
        _ => section.notes.push(
            "BGPS and hill climbing are not both in these runs: the paper's claim is not tested"
                .into(),
        ),
    }
    Ok(section)
}
