//! The report's sections: each reads its table(s) for the reported steps and returns Markdown, figures and
//! notes. Sections without data return nothing but a note; lengths are shown in mm.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;
use wriggler_lake::mcap_rec::read_frames;

use crate::plot::{Chart, Drawing, Mark, Panel, Series, save, significant};
use crate::sources::{StepRef, numbers, query_or_empty, quote, step_filter, texts};
use crate::{ReportError, Section, embed};

type Result<T> = std::result::Result<T, ReportError>;

/// Every section, in report order, by name.
pub fn all(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Vec<(&'static str, Result<Section>)> {
    vec![
        ("clone models", clone_models(lake, steps, dir)),
        ("clone depth", clone_depth(lake, steps, dir)),
        ("surrogate accuracy", surrogate_accuracy(lake, steps)),
        ("BGPS episodes", bgps_episodes(lake, steps, dir)),
        ("optimiser progress", optimiser_progress(lake, steps, dir)),
        ("BGPS diagnostics", bgps_diagnostics(lake, steps)),
        ("optimisers over seeds", optimiser_seeds(lake, steps, dir)),
        ("gains at each resolution", resolution_gains(lake, steps)),
        ("trajectories and outlines", trajectories(lake, steps, dir)),
        ("validation", validation(lake, steps)),
    ]
}

fn with_plugin<'a>(steps: &[&'a StepRef], prefix: &str) -> Vec<&'a StepRef> {
    steps
        .iter()
        .copied()
        .filter(|s| s.plugin.starts_with(prefix))
        .collect()
}

/// A Markdown table.
pub fn md_table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let mut md = format!(
        "| {} |\n|{}|\n",
        headers.join(" | "),
        vec![" --- "; headers.len()].join("|")
    );
    for row in rows {
        let _ = writeln!(md, "| {} |", row.join(" | "));
    }
    md.push('\n');
    md
}

/// A table cell: integers as integers, other values to three significant digits, NaN as `-`.
fn number(value: f64) -> String {
    if value.is_nan() {
        "-".into()
    } else if value.fract() == 0.0 && value.abs() < 1e9 {
        format!("{value:.0}")
    } else {
        significant(value)
    }
}

/// Learning curves of one group of model steps (`label` of a (run, step) row), test loss per epoch.
fn loss_curves(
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
struct ModelRow {
    kind: String,
    layers: i64,
    width: i64,
    epochs: f64,
    test_loss: f64,
    cosine: f64,
    force_error: f64,
    torque_error: f64,
}

fn model_rows(lake: &Lake, steps: &[&StepRef]) -> Result<Vec<ModelRow>> {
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

fn model_table<'a>(rows: impl IntoIterator<Item = &'a ModelRow>) -> String {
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
fn clone_models(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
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

/// LSTM depth study: one curve per depth and the final test loss against depth.
fn clone_depth(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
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

fn surrogate_accuracy(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
    let compare = with_plugin(steps, "analysis/clone-vs-cfd");
    let mut section = Section::default();
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT gait, quantity, cycles, cfd, surrogate, error, error_unit, within, cfd_wall_seconds, \
             surrogate_wall_seconds \
             FROM surrogate_accuracy WHERE {} ORDER BY gait, cycles, quantity",
            step_filter(&compare, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no analysis/clone-vs-cfd rows: no surrogate accuracy table".into());
        return Ok(section);
    };
    let (quantities, units, within) = (
        texts(&frame, "quantity")?,
        texts(&frame, "error_unit")?,
        texts(&frame, "within").unwrap_or_default(),
    );
    let cols: Vec<Vec<f64>> = [
        "gait",
        "cycles",
        "cfd",
        "surrogate",
        "error",
        "cfd_wall_seconds",
        "surrogate_wall_seconds",
    ]
    .iter()
    .map(|c| numbers(&frame, c))
    .collect::<Result<_>>()?;
    let rows: Vec<Vec<String>> = (0..quantities.len())
        .map(|i| {
            vec![
                number(cols[0][i]),
                quantities[i].clone(),
                number(cols[1][i]),
                number(cols[2][i]),
                number(cols[3][i]),
                wriggler_lake::format_error(cols[4][i], &units[i]),
                within.get(i).cloned().unwrap_or_default(),
            ]
        })
        .collect();
    let _ = writeln!(
        section.markdown,
        "## Clone against the CFD on held-out gaits\n"
    );
    section.markdown.push_str(&md_table(
        &[
            "gait",
            "quantity",
            "cycles",
            "CFD",
            "clone",
            "error",
            "within 5%",
        ],
        &rows,
    ));
    let (cfd, clone) = (cols[5][0], cols[6][0]);
    let _ = writeln!(
        section.markdown,
        "Wall time of one rollout, side by side: CFD {} s, clone {} s ({}x). Issue target: 5% displacement \
         per cycle and 1000x.\n",
        significant(cfd),
        significant(clone),
        significant(cfd / clone)
    );
    Ok(section)
}

fn bgps_episodes(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let bgps = with_plugin(steps, "optimiser/bgps");
    let mut section = Section::default();
    if bgps.is_empty() {
        section
            .notes
            .push("no optimiser/bgps-ppo steps: no BGPS episode figure".into());
        return Ok(section);
    }
    let _ = writeln!(section.markdown, "## BGPS: displacement per episode\n");
    for step in bgps {
        let Some(frame) = query_or_empty(
            lake,
            &format!(
                "SELECT iteration, kind, total_steps, env, episode, displacement, baseline_return FROM episodes \
                 WHERE {} ORDER BY total_steps, kind, env, episode",
                step_filter(&[step], "step")
            ),
        )?
        else {
            section
                .notes
                .push(format!("BGPS step {}: no episodes recorded", step.step));
            continue;
        };
        let kinds = texts(&frame, "kind")?;
        // The displacement each episode reached (its return in metres, or derived from a relative return).
        let (returns, baselines) = (
            numbers(&frame, "displacement")?,
            numbers(&frame, "baseline_return")?,
        );
        let mut series = vec![
            Series {
                label: "training episode".into(),
                points: Vec::new(),
                mark: Mark::Dots,
                colour: 0,
            },
            Series {
                label: "mean action (deterministic)".into(),
                points: Vec::new(),
                mark: Mark::Dots,
                colour: 1,
            },
            Series {
                label: "baseline gait".into(),
                points: Vec::new(),
                mark: Mark::Reference,
                colour: 2,
            },
        ];
        for i in 0..kinds.len() {
            let x = (i + 1) as f64;
            let k = usize::from(kinds[i] != "training");
            if returns[i].is_finite() {
                series[k].points.push((x, 1e3 * returns[i]));
            }
            series[2].points.push((x, 1e3 * baselines[i]));
        }
        let best = series[1]
            .points
            .iter()
            .map(|p| p.1)
            .fold(f64::NEG_INFINITY, f64::max);
        let start = series[2].points.first().map_or(f64::NAN, |p| p.1);
        let name = format!("bgps-episodes-{}", step.step);
        let chart = Chart {
            title: format!("BGPS ({}): displacement per episode", step.step),
            x_label: "episode".into(),
            y_label: "displacement along the baseline's direction (mm)".into(),
            log_y: false,
            equal_aspect: false,
            series,
        };
        let figure = save(
            dir,
            &name,
            &format!("BGPS displacement per episode ({})", step.step),
            &Drawing::Chart(chart),
        )?;
        section.markdown.push_str(&embed(&figure));
        section.figures.push(figure);
        let _ = writeln!(
            section.markdown,
            "{} episodes; start baseline {} mm, best mean-action episode {} mm.\n",
            kinds.len(),
            number(start),
            number(best)
        );
    }
    Ok(section)
}

fn optimiser_progress(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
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

/// One complete rollout of the reported steps.
struct RolloutRow {
    step: String,
    rollout: String,
    solver: String,
    displacement: f64,
    cycles: f64,
    duration: f64,
    mcap: String,
}

fn trajectories(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let mut section = Section::default();
    // An optimiser's rollouts served from the rollout cache are listed in `rollouts` under the run that
    // computed them; the optimiser table names them.
    let evaluated = match query_or_empty(
        lake,
        &format!(
            "SELECT DISTINCT rollout_id FROM optimiser WHERE ({}) AND rollout_id IS NOT NULL",
            step_filter(&with_plugin(steps, "optimiser/"), "step")
        ),
    )? {
        Some(frame) => texts(&frame, "rollout_id")?,
        None => Vec::new(),
    };
    let also = if evaluated.is_empty() {
        String::new()
    } else {
        let ids: Vec<String> = evaluated.iter().map(|id| quote(id)).collect();
        format!(" OR rollout_id IN ({})", ids.join(", "))
    };
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT step_id, rollout_id, solver, status, reason, displacement, cycles, duration, mcap FROM rollouts \
             WHERE {}{also} ORDER BY displacement DESC",
            step_filter(steps, "step_id")
        ),
    )?
    else {
        section.notes.push("no rollouts: no trajectories".into());
        return Ok(section);
    };
    let (step_ids, ids, solvers, statuses, reasons, mcaps) = (
        texts(&frame, "step_id")?,
        texts(&frame, "rollout_id")?,
        texts(&frame, "solver")?,
        texts(&frame, "status")?,
        texts(&frame, "reason")?,
        texts(&frame, "mcap")?,
    );
    let (displacements, cycles, durations) = (
        numbers(&frame, "displacement")?,
        numbers(&frame, "cycles")?,
        numbers(&frame, "duration")?,
    );
    let mut complete = Vec::new();
    let mut failed = Vec::new();
    for i in 0..ids.len() {
        if statuses[i] == "complete" {
            if !complete.iter().any(|r: &RolloutRow| r.rollout == ids[i]) {
                complete.push(RolloutRow {
                    step: step_ids[i].clone(),
                    rollout: ids[i].clone(),
                    solver: solvers[i].clone(),
                    displacement: displacements[i],
                    cycles: cycles[i],
                    duration: durations[i],
                    mcap: mcaps[i].clone(),
                });
            }
        } else {
            failed.push(format!(
                "{} ({}, step {}): {}",
                ids[i], statuses[i], step_ids[i], reasons[i]
            ));
        }
    }
    if !failed.is_empty() {
        section.notes.push(format!(
            "{} rollout(s) did not complete and are left out of the figures: {}{}",
            failed.len(),
            failed
                .iter()
                .take(10)
                .cloned()
                .collect::<Vec<_>>()
                .join("; "),
            if failed.len() > 10 { "; ..." } else { "" }
        ));
    }
    if complete.is_empty() {
        section
            .notes
            .push("no complete rollouts: no trajectories".into());
        return Ok(section);
    }
    let _ = writeln!(section.markdown, "## Swimmer trajectories\n");
    // The farthest rollout of each step first (so that every optimiser's best gait is drawn), then the next
    // farthest overall, up to eight; `complete` is sorted by displacement.
    let mut shown: Vec<&RolloutRow> = Vec::new();
    for r in &complete {
        if shown.len() < 8 && !shown.iter().any(|s| s.step == r.step) {
            shown.push(r);
        }
    }
    for r in &complete {
        if shown.len() < 8 && !shown.iter().any(|s| s.rollout == r.rollout) {
            shown.push(r);
        }
    }
    shown.sort_by(|a, b| b.displacement.total_cmp(&a.displacement));
    let list: Vec<String> = shown.iter().map(|r| quote(&r.rollout)).collect();
    if let Some(frames) = query_or_empty(
        lake,
        &format!(
            "SELECT DISTINCT rollout_id, frame, x, y FROM frames WHERE rollout_id IN ({}) ORDER BY rollout_id, frame",
            list.join(", ")
        ),
    )? {
        let (rid, x, y) = (
            texts(&frames, "rollout_id")?,
            numbers(&frames, "x")?,
            numbers(&frames, "y")?,
        );
        let series: Vec<Series> = shown
            .iter()
            .enumerate()
            .map(|(k, r)| Series {
                label: format!(
                    "{} {} ({} mm)",
                    r.step,
                    &r.rollout[..r.rollout.len().min(8)],
                    significant(1e3 * r.displacement)
                ),
                points: (0..rid.len())
                    .filter(|&i| rid[i] == r.rollout)
                    .map(|i| (1e3 * x[i], 1e3 * y[i]))
                    .collect(),
                mark: Mark::Line,
                colour: k,
            })
            .collect();
        let chart = Chart {
            title: format!(
                "Centre-of-mass trajectories ({} of {} rollouts: each step's farthest, then the farthest)",
                shown.len(),
                complete.len()
            ),
            x_label: "x (mm)".into(),
            y_label: "y (mm)".into(),
            log_y: false,
            equal_aspect: true,
            series,
        };
        let figure = save(
            dir,
            "trajectories",
            "Centre-of-mass trajectories, farthest swimmers",
            &Drawing::Chart(chart),
        )?;
        section.markdown.push_str(&embed(&figure));
        section.figures.push(figure);
    }
    // The outline strip shows the CFD when it can: its forces are the physics the clone imitates.
    let rank = |r: &RolloutRow| match r.solver.as_str() {
        "solver/ib-lbm" => 0,
        "solver/surrogate" => 1,
        _ => 2,
    };
    let chosen = complete
        .iter()
        .min_by(|a, b| {
            rank(a)
                .cmp(&rank(b))
                .then(b.displacement.total_cmp(&a.displacement))
        })
        .expect("complete is not empty");
    match outline_strip(lake, chosen, dir) {
        Ok((figure, notes)) => {
            section.markdown.push_str(&embed(&figure));
            section.figures.push(figure);
            section.notes.extend(notes);
        }
        Err(e) => section
            .notes
            .push(format!("outline strip of {}: {e}", chosen.rollout)),
    }
    Ok(section)
}

/// Six outlines over the last gait cycle of `rollout`, with the surface forces as arrows.
fn outline_strip(
    lake: &Lake,
    rollout: &RolloutRow,
    dir: &Path,
) -> Result<(crate::Figure, Vec<String>)> {
    const SNAPSHOTS: usize = 6;
    let path = lake.root().join(&rollout.mcap);
    let (frames, _) = read_frames(&path)?;
    let mut notes = Vec::new();
    let period = if rollout.cycles > 0.0 {
        rollout.duration / rollout.cycles
    } else {
        rollout.duration
    };
    let last = frames.last().map_or(0.0, |f| f.time);
    let picked: Vec<&wriggler_lake::Frame> = (0..SNAPSHOTS)
        .filter_map(|k| {
            let t = last - period + period * k as f64 / SNAPSHOTS as f64;
            frames
                .iter()
                .min_by(|a, b| (a.time - t).abs().total_cmp(&(b.time - t).abs()))
        })
        .collect();
    let body = picked
        .iter()
        .flat_map(|f| f.outline.iter())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[0]), hi.max(p[0]))
        });
    let extent = (body.1 - body.0).max(f64::MIN_POSITIVE);
    let max_force = picked
        .iter()
        .flat_map(|f| f.forces.iter())
        .map(|f| f[0].hypot(f[1]))
        .filter(|m| m.is_finite())
        .fold(0.0_f64, f64::max);
    if max_force == 0.0 {
        notes.push(format!(
            "rollout {} ({}) records no surface forces: outlines only",
            rollout.rollout, rollout.solver
        ));
    }
    // The largest force of the strip a sixth of the body's span long.
    let scale = if max_force > 0.0 {
        extent / 6.0 / max_force
    } else {
        0.0
    };
    let panels: Vec<Panel> = picked
        .iter()
        .map(|f| {
            let mm = |p: [f64; 2]| (1e3 * p[0], 1e3 * p[1]);
            Panel {
                title: format!("t = {:.2} T", f.time / period),
                outlines: vec![f.outline.iter().map(|p| mm(*p)).collect()],
                arrows: f
                    .outline
                    .iter()
                    .zip(&f.forces)
                    .enumerate()
                    .filter(|(i, _)| i % 4 == 0)
                    .map(|(_, (p, force))| {
                        (
                            mm(*p),
                            mm([p[0] + scale * force[0], p[1] + scale * force[1]]),
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    let title = format!(
        "Outlines over the last cycle of {} ({}, {} mm), force arrows (every 4th point; longest = {} N/m)",
        rollout.rollout,
        rollout.solver,
        significant(1e3 * rollout.displacement),
        significant(max_force)
    );
    let figure = save(dir, "outline-strip", &title, &Drawing::Strip(panels))?;
    Ok((figure, notes))
}

fn validation(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
    let cases = with_plugin(steps, "analysis/lbm-validation");
    let mut section = Section::default();
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT step, \"case\", quantity, resolution, value, reference, relative_error, lower, upper, within \
             FROM validation WHERE {} ORDER BY \"case\", step, quantity, resolution",
            step_filter(&cases, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no analysis/lbm-validation rows: no validation table".into());
        return Ok(section);
    };
    let (step, case, quantity, within) = (
        texts(&frame, "step")?,
        texts(&frame, "case")?,
        texts(&frame, "quantity")?,
        texts(&frame, "within")?,
    );
    let cols: Vec<Vec<f64>> = [
        "resolution",
        "value",
        "reference",
        "relative_error",
        "lower",
        "upper",
    ]
    .iter()
    .map(|c| numbers(&frame, c))
    .collect::<Result<_>>()?;
    let rows: Vec<Vec<String>> = (0..case.len())
        .map(|i| {
            vec![
                step[i].clone(),
                case[i].clone(),
                quantity[i].clone(),
                number(cols[0][i]),
                number(cols[1][i]),
                number(cols[2][i]),
                if cols[3][i].is_nan() {
                    "-".into()
                } else {
                    format!("{:.2}%", 100.0 * cols[3][i])
                },
                format!("[{}, {}]", number(cols[4][i]), number(cols[5][i])),
                if within[i].is_empty() {
                    "-".into()
                } else {
                    within[i].clone()
                },
            ]
        })
        .collect();
    let _ = writeln!(section.markdown, "## CFD validation against references\n");
    section.markdown.push_str(&md_table(
        &[
            "step",
            "case",
            "quantity",
            "resolution",
            "value",
            "reference",
            "error",
            "accepted interval",
            "within",
        ],
        &rows,
    ));
    Ok(section)
}

/// The median of `values` (NaN for none).
fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `median [min, max]` of `values`, formatted by `f`.
fn spread(values: &[f64], f: impl Fn(f64) -> String) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return "-".into();
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{} [{}, {}]", f(median(&finite)), f(lo), f(hi))
}

fn percent(v: f64) -> String {
    format!("{v:+.1}%")
}

/// The value at `x` of a step function given by its (sorted) jump points; `before` left of the first.
fn step_value(points: &[(f64, f64)], x: f64, before: f64) -> f64 {
    points
        .iter()
        .take_while(|p| p.0 <= x)
        .last()
        .map_or(before, |p| p.1)
}

/// One optimiser step of one run, as gains over its start.
#[derive(Default)]
struct GainTrace {
    optimiser: String,
    /// The training solver (the candidates' solver).
    training_solver: String,
    /// (solver rollouts spent, best gain so far in %) on the training solver.
    solver: Vec<(f64, f64)>,
    /// (verify rollouts so far, best confirmed gain so far in %) on the verifying solver.
    verified: Vec<(f64, f64)>,
    start: f64,
    verify_start: f64,
}

impl GainTrace {
    fn final_solver(&self) -> f64 {
        self.solver.last().map_or(f64::NAN, |p| p.1)
    }

    fn final_verified(&self) -> f64 {
        self.confirmed().0.last().map_or(f64::NAN, |p| p.1)
    }

    /// Gains the CFD confirmed against the CFD rollouts spent, and whether the clone's dataset is a cost on
    /// top: the verifying solver's checks, or for a search that ran on the CFD itself (no clone, no checks),
    /// its own candidates.
    fn confirmed(&self) -> (&Vec<(f64, f64)>, bool) {
        if self.verified.is_empty() && self.training_solver != "solver/surrogate" {
            (&self.solver, false)
        } else {
            (&self.verified, true)
        }
    }

    /// Rollouts on the confirming solver: the checks (failed ones included), or a CFD search's own rollouts.
    fn confirming_rollouts(&self) -> f64 {
        self.confirmed().0.last().map_or(0.0, |p| p.0)
    }

    /// Solver rollouts until the best gain reached `gain` (%), if it did.
    fn rollouts_to(&self, gain: f64) -> f64 {
        self.solver
            .iter()
            .find(|p| p.1 >= gain - 1e-12)
            .map_or(f64::NAN, |p| p.0)
    }
}

/// Median and range over runs of step functions, sampled at every x where one of them jumps.
fn median_band(traces: &[&Vec<(f64, f64)>], offset: f64) -> [Vec<(f64, f64)>; 3] {
    let mut xs: Vec<f64> = traces.iter().flat_map(|t| t.iter().map(|p| p.0)).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut out = [Vec::new(), Vec::new(), Vec::new()];
    for x in xs {
        let values: Vec<f64> = traces.iter().map(|t| step_value(t, x, 0.0)).collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        out[0].push((x + offset, median(&values)));
        out[1].push((x + offset, lo));
        out[2].push((x + offset, hi));
    }
    out
}

/// The optimisers over several runs (a seed sweep of one pipeline): gains on the training solver and
/// confirmed on the verifying solver against the rollouts each cost, median and range over the runs, and
/// the table of the comparison.
pub fn optimiser_seeds(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
    let optimisers = with_plugin(steps, "optimiser/");
    let mut section = Section::default();
    let mut runs_per_step: BTreeMap<&str, usize> = BTreeMap::new();
    for s in &optimisers {
        *runs_per_step.entry(s.step.as_str()).or_default() += 1;
    }
    if runs_per_step.values().all(|&n| n < 2) {
        section.notes.push(
            "no optimiser step in two or more runs: no comparison over seeds (run a seed sweep)"
                .into(),
        );
        return Ok(section);
    }
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT run, step, optimiser, evaluation, role, solver, objective FROM optimiser \
             WHERE {} ORDER BY run, step, evaluation",
            step_filter(&optimisers, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no optimiser rows: no comparison over seeds".into());
        return Ok(section);
    };
    // The CFD rollouts of the datasets the clones learnt from (failed ones too: they cost as much), a cost
    // every clone-based search shares.
    let datasets = with_plugin(steps, "dataset/");
    let offset = query_or_empty(
        lake,
        &format!(
            "SELECT count(DISTINCT rollout_id) AS n FROM rollouts WHERE ({})",
            step_filter(&datasets, "step_id")
        ),
    )?
    .map_or(Ok(vec![0.0]), |f| numbers(&f, "n"))?
    .first()
    .copied()
    .unwrap_or(0.0);
    let (runs, ids, names, roles, solvers) = (
        texts(&frame, "run")?,
        texts(&frame, "step")?,
        texts(&frame, "optimiser")?,
        texts(&frame, "role")?,
        texts(&frame, "solver")?,
    );
    let (evaluations, objectives) = (
        numbers(&frame, "evaluation")?,
        numbers(&frame, "objective")?,
    );
    // Step id -> run -> trace. A step served from another run's cache is that run's data.
    let data_runs: BTreeMap<(&str, &str), &str> = optimisers
        .iter()
        .map(|s| ((s.data_run.as_str(), s.data_step.as_str()), s.step.as_str()))
        .collect();
    let mut traces: BTreeMap<String, BTreeMap<String, GainTrace>> = BTreeMap::new();
    for i in 0..ids.len() {
        let Some(step) = data_runs.get(&(runs[i].as_str(), ids[i].as_str())) else {
            continue;
        };
        let t = traces
            .entry(step.to_string())
            .or_default()
            .entry(runs[i].clone())
            .or_insert_with(|| GainTrace {
                optimiser: names[i].clone(),
                start: f64::NAN,
                verify_start: f64::NAN,
                ..GainTrace::default()
            });
        if !objectives[i].is_finite() {
            // A failed check still costs a CFD rollout: it counts, and the best stays.
            if roles[i] == "verify" && !t.verified.is_empty() {
                let k = t.verified.len() as f64 + 1.0;
                let best = t.final_verified();
                t.verified.push((k, best));
            }
            continue;
        }
        match roles[i].as_str() {
            "candidate" => {
                if t.start.is_nan() {
                    t.start = objectives[i];
                    t.training_solver = solvers[i].clone();
                }
                let gain = 100.0 * (objectives[i] / t.start - 1.0);
                let best = t.final_solver().max(gain);
                t.solver
                    .push((evaluations[i], if best.is_nan() { gain } else { best }));
            }
            "verify" => {
                if t.verify_start.is_nan() {
                    t.verify_start = objectives[i];
                }
                let gain = 100.0 * (objectives[i] / t.verify_start - 1.0);
                let best = t.final_verified().max(gain).max(0.0);
                let k = t.verified.len() as f64 + 1.0;
                t.verified.push((k, best));
            }
            _ => {}
        }
    }
    let _ = writeln!(
        section.markdown,
        "## Optimisers over seeds: gains confirmed on the verifying solver\n\n\
         Each optimiser step over {} runs: median (thick) and range (thin) of the best gain over the start \
         gait. The verifying solver's rollouts are counted from the {} CFD rollouts of the clone's dataset, a \
         cost the clone-based searches share; a gain there is the best the verifying solver confirmed (better \
         than the start and every gait confirmed before). A search that ran on the CFD itself has no checks: its \
         own rollouts are its confirmed gains, counted from zero.\n",
        traces.values().map(|r| r.len()).max().unwrap_or(0),
        number(offset)
    );
    for (name, title, x_label, verified) in [
        (
            "optimiser-seeds-cfd",
            "Gain confirmed on the verifying solver",
            "verifying-solver rollouts, the dataset's included",
            true,
        ),
        (
            "optimiser-seeds-clone",
            "Gain on the training solver",
            "training-solver rollouts",
            false,
        ),
    ] {
        let mut series = Vec::new();
        for (k, (step, by_run)) in traces.iter().enumerate() {
            let curves: Vec<(&Vec<(f64, f64)>, bool)> = by_run
                .values()
                .map(|t| {
                    if verified {
                        t.confirmed()
                    } else {
                        (&t.solver, false)
                    }
                })
                .filter(|c| !c.0.is_empty())
                .collect();
            if curves.is_empty() {
                continue;
            }
            let shared = curves.iter().any(|c| c.1);
            let curves: Vec<&Vec<(f64, f64)>> = curves.into_iter().map(|c| c.0).collect();
            let [mid, lo, hi] = median_band(&curves, if shared { offset } else { 0.0 });
            series.push(Series {
                label: format!("{step} (median of {})", curves.len()),
                points: mid,
                mark: Mark::Line,
                colour: k,
            });
            for band in [lo, hi] {
                series.push(Series {
                    label: String::new(),
                    points: band,
                    mark: Mark::Reference,
                    colour: k,
                });
            }
        }
        if series.is_empty() {
            section.notes.push(format!("{title}: no rows"));
            continue;
        }
        let chart = Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: "best gain over the start gait (%)".into(),
            log_y: false,
            equal_aspect: false,
            series,
        };
        let figure = save(dir, name, title, &Drawing::Chart(chart))?;
        section.markdown.push_str(&embed(&figure));
        section.figures.push(figure);
    }
    // Hill climbing's final gain in the same run, the paper's yardstick.
    let hill: BTreeMap<&str, (f64, f64)> = traces
        .values()
        .flat_map(|r| r.iter())
        .filter(|(_, t)| t.optimiser.contains("hill-climb"))
        .map(|(run, t)| {
            (
                run.as_str(),
                (t.final_solver(), t.solver.last().map_or(f64::NAN, |p| p.0)),
            )
        })
        .collect();
    let mut rows = Vec::new();
    for (step, by_run) in &traces {
        let pick = |f: &dyn Fn(&GainTrace) -> f64| by_run.values().map(f).collect::<Vec<f64>>();
        let first = by_run.values().next().map_or("", |t| t.optimiser.as_str());
        let to_hill: Vec<f64> = by_run
            .iter()
            .map(|(run, t)| {
                hill.get(run.as_str())
                    .map_or(f64::NAN, |(gain, _)| t.rollouts_to(*gain))
            })
            .collect();
        let reached = to_hill.iter().filter(|x| x.is_finite()).count();
        rows.push(vec![
            step.clone(),
            first.to_string(),
            by_run.len().to_string(),
            spread(&pick(&|t| t.final_solver()), percent),
            spread(&pick(&|t| t.final_verified()), percent),
            spread(&pick(&|t| t.rollouts_to(0.5 * t.final_solver())), number),
            spread(&pick(&|t| t.rollouts_to(0.9 * t.final_solver())), number),
            spread(
                &pick(&|t| t.solver.last().map_or(f64::NAN, |p| p.0)),
                number,
            ),
            if hill.is_empty() {
                "-".into()
            } else {
                format!(
                    "{} ({reached} of {})",
                    spread(&to_hill, number),
                    by_run.len()
                )
            },
            spread(&pick(&|t| t.confirming_rollouts()), number),
            spread(
                &pick(&|t| t.final_verified() / t.confirming_rollouts().max(1.0)),
                |v| format!("{v:+.2}%"),
            ),
        ]);
    }
    section.markdown.push_str(&md_table(
        &[
            "step",
            "optimiser",
            "runs",
            "training-solver gain",
            "confirmed gain",
            "rollouts to 50%",
            "rollouts to 90%",
            "rollouts",
            "rollouts to hill climbing's final gain",
            "verify rollouts",
            "confirmed gain per verify rollout",
        ],
        &rows,
    ));
    let _ = writeln!(
        section.markdown,
        "Cells: median [min, max] over the runs. Rollouts to 50% / 90%: training-solver rollouts until the \
         best gain reached that fraction of the run's final gain; rollouts to hill climbing's final gain: until \
         the gain of hill climbing's last gait in the same run (runs that never reached it are left out of the \
         median, their count is given).\n"
    );
    Ok(section)
}

/// Optimised gaits run again at several CFD resolutions (`analysis/resolution-gain`): the objective and the
/// gain over the start at each resolution, median and range over the runs.
fn resolution_gains(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
    let checks = with_plugin(steps, "analysis/resolution-gain");
    let mut section = Section::default();
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT run, gait, cells_per_length, objective, gain_percent FROM resolution_gain \
             WHERE {} ORDER BY gait, cells_per_length",
            step_filter(&checks, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no resolution_gain rows: no gains at other resolutions".into());
        return Ok(section);
    };
    let (gaits, cells) = (texts(&frame, "gait")?, numbers(&frame, "cells_per_length")?);
    let (objectives, gains) = (
        numbers(&frame, "objective")?,
        numbers(&frame, "gain_percent")?,
    );
    let mut groups: BTreeMap<(String, u64), (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for i in 0..gaits.len() {
        let g = groups
            .entry((gaits[i].clone(), cells[i] as u64))
            .or_default();
        g.0.push(objectives[i] * 1e3);
        g.1.push(gains[i]);
    }
    let rows: Vec<Vec<String>> = groups
        .iter()
        .map(|((gait, n), (objective, gain))| {
            vec![
                gait.clone(),
                n.to_string(),
                objective.len().to_string(),
                spread(objective, |v| format!("{v:.3}")),
                if gait == "start" {
                    "-".into()
                } else {
                    spread(gain, percent)
                },
            ]
        })
        .collect();
    let _ = writeln!(
        section.markdown,
        "## Gains at each CFD resolution\n\n\
         The start gait and the optimisers' results run again in the CFD at each resolution; the gain is over the \
         start at the same resolution, and the finest resolution's is the one that counts. Cells: median [min, \
         max] over the runs; failed rollouts are left out.\n"
    );
    section.markdown.push_str(&md_table(
        &["gait", "cells per length", "runs", "objective (mm)", "gain"],
        &rows,
    ));
    Ok(section)
}

/// BGPS's candidates: where the agent's gain goes between its episode, its last cycle repeated from rest,
/// the fitted gait and the line search; how PPO's value function did.
pub fn bgps_diagnostics(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
    let bgps = with_plugin(steps, "optimiser/bgps");
    let mut section = Section::default();
    let Some(frame) = query_or_empty(
        lake,
        &format!(
            "SELECT run, step, iteration, baseline_objective, episode_objective, repeated_objective, \
             fit_rmse, residual_rmse, solver_baseline, fitted_objective, opposite_objective, accepted \
             FROM bgps_candidates WHERE {} ORDER BY run, step, iteration",
            step_filter(&bgps, "step")
        ),
    )?
    else {
        section
            .notes
            .push("no bgps_candidates rows: no BGPS diagnostics".into());
        return Ok(section);
    };
    let data_steps: BTreeMap<(&str, &str), &str> = bgps
        .iter()
        .map(|s| ((s.data_run.as_str(), s.data_step.as_str()), s.step.as_str()))
        .collect();
    let (runs, ids) = (texts(&frame, "run")?, texts(&frame, "step")?);
    let col = |name: &str| numbers(&frame, name);
    let (base, episode, repeated) = (
        col("baseline_objective")?,
        col("episode_objective")?,
        col("repeated_objective")?,
    );
    let (fit, residual, solver_base, fitted, opposite) = (
        col("fit_rmse")?,
        col("residual_rmse")?,
        col("solver_baseline")?,
        col("fitted_objective")?,
        col("opposite_objective")?,
    );
    let accepted = texts(&frame, "accepted")?;
    let mut groups: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for i in 0..ids.len() {
        if let Some(step) = data_steps.get(&(runs[i].as_str(), ids[i].as_str())) {
            groups.entry(step).or_default().push(i);
        }
    }
    let late_ev = query_or_empty(
        lake,
        &format!(
            "SELECT run, step, update, iteration, explained_variance FROM ppo_updates WHERE {} \
             ORDER BY run, step, iteration, update",
            step_filter(&bgps, "step")
        ),
    )?;
    let mut explained: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    if let Some(f) = &late_ev {
        let (r, s, ev) = (
            texts(f, "run")?,
            texts(f, "step")?,
            numbers(f, "explained_variance")?,
        );
        let mut per_run: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
        for i in 0..r.len() {
            per_run
                .entry((r[i].clone(), s[i].clone()))
                .or_default()
                .push(ev[i]);
        }
        // The last quarter of each run's updates: the value function late in training.
        for ((run, step), values) in &per_run {
            if let Some(name) = data_steps.get(&(run.as_str(), step.as_str())) {
                let from = values.len() - values.len().div_ceil(4);
                explained.entry(name).or_default().extend(&values[from..]);
            }
        }
    }
    let gain = |a: f64, b: f64| 100.0 * (a / b - 1.0);
    let rows: Vec<Vec<String>> = groups
        .iter()
        .map(|(step, rows)| {
            let pick = |f: &dyn Fn(usize) -> f64| rows.iter().map(|&i| f(i)).collect::<Vec<_>>();
            vec![
                step.to_string(),
                rows.len().to_string(),
                spread(&pick(&|i| gain(episode[i], base[i])), percent),
                spread(&pick(&|i| gain(repeated[i], base[i])), percent),
                spread(&pick(&|i| gain(fitted[i], solver_base[i])), percent),
                spread(&pick(&|i| gain(opposite[i], solver_base[i])), percent),
                spread(&pick(&|i| 100.0 * fit[i] / residual[i]), |v| {
                    format!("{v:.2}%")
                }),
                format!(
                    "{} of {}",
                    rows.iter().filter(|&&i| accepted[i] == "true").count(),
                    rows.len()
                ),
                explained
                    .get(step)
                    .map_or("-".into(), |v| spread(v, |x| format!("{x:.2}"))),
            ]
        })
        .collect();
    let _ = writeln!(
        section.markdown,
        "## BGPS diagnostics: where the agent's gain goes\n\n\
         Per candidate (one per iteration), gains over the baseline: the agent's mean-action episode and its \
         last cycle repeated from rest (in the RL environment), then the fitted gait p + dp and p - dp as \
         rollouts on the training solver; the fit's RMS error in percent of the residual it fits (theta* minus \
         the baseline); PPO's explained variance over the last quarter of its updates.\n"
    );
    section.markdown.push_str(&md_table(
        &[
            "step",
            "candidates",
            "episode",
            "last cycle repeated",
            "p + dp",
            "p - dp",
            "fit RMS / residual",
            "accepted",
            "explained variance, late",
        ],
        &rows,
    ));
    Ok(section)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_band_of_step_functions_is_sampled_where_any_jumps() {
        // Three runs' best-gain curves: jumps at different rollout counts.
        let a = vec![(1.0, 0.0), (3.0, 5.0)];
        let b = vec![(1.0, 0.0), (2.0, 2.0), (4.0, 8.0)];
        let c = vec![(1.0, 0.0), (5.0, 1.0)];
        let [mid, lo, hi] = median_band(&[&a, &b, &c], 10.0);
        let xs: Vec<f64> = mid.iter().map(|p| p.0).collect();
        assert_eq!(xs, vec![11.0, 12.0, 13.0, 14.0, 15.0]);
        // At x = 4: a = 5, b = 8, c = 0.
        assert_eq!((mid[3].1, lo[3].1, hi[3].1), (5.0, 0.0, 8.0));
        // At x = 2: a = 0, b = 2, c = 0.
        assert_eq!((mid[1].1, lo[1].1, hi[1].1), (0.0, 0.0, 2.0));
        assert_eq!(median(&[3.0, f64::NAN, 1.0, 2.0, 10.0]), 2.5);
        assert_eq!(spread(&[1.0, 3.0, 2.0], |v| format!("{v}")), "2 [1, 3]");
        let trace = GainTrace {
            solver: vec![(1.0, 0.0), (13.0, 4.0), (25.0, 9.0)],
            ..GainTrace::default()
        };
        assert_eq!(trace.rollouts_to(4.5), 25.0);
        assert_eq!(trace.rollouts_to(4.0), 13.0);
        assert!(trace.rollouts_to(9.5).is_nan());
    }
}
