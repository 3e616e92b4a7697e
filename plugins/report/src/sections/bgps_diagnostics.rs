//! The BGPS diagnostics section: where the agent's gain goes between episode, fitted gait and line search.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use wriggler_lake::Lake;

use super::stats::{percent, spread};
use super::{Result, md_table, with_plugin};
use crate::Section;
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};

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
