//! The gains-at-each-resolution section: the best gains re-measured at every verified resolution.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use wriggler_lake::Lake;

use super::stats::{percent, spread};
use super::{Result, md_table, with_plugin};
use crate::Section;
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};

/// Optimised gaits run again at several CFD resolutions (`analysis/resolution-gain`): the objective and the
/// gain over the start at each resolution, median and range over the runs.
pub(super) fn resolution_gains(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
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
