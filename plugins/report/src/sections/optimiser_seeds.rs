//! The optimisers-over-seeds section: gains on the training solver and confirmed on the CFD, median and
//! range over runs.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use super::stats::{median_band, percent, spread};
use super::{Result, md_table, number, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Series, save};
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};
use crate::{Section, embed};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sections::stats::median;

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
