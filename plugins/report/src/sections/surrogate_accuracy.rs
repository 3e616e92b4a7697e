//! The surrogate accuracy section: the clone against the CFD on held-out gaits.

use std::fmt::Write as _;

use wriggler_lake::Lake;

use super::{Result, md_table, number, with_plugin};
use crate::Section;
use crate::plot::significant;
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};

pub(super) fn surrogate_accuracy(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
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
