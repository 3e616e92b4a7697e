//! The validation section: the CFD's validation cases against their references.

use std::fmt::Write as _;

use wriggler_lake::Lake;

use super::{Result, md_table, number, with_plugin};
use crate::Section;
use crate::sources::{StepRef, numbers, query_or_empty, step_filter, texts};

pub(super) fn validation(lake: &Lake, steps: &[&StepRef]) -> Result<Section> {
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
