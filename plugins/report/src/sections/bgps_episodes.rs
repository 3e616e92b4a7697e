//! The BGPS episodes section: each episode's displacement against the baseline's.

use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use super::{Result, number, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Series, save};
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};
use crate::{Section, embed};

pub(super) fn bgps_episodes(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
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
