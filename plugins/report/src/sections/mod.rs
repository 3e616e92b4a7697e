//! The report's sections: each reads its table(s) for the reported steps and returns Markdown, figures and
//! notes. Sections without data return nothing but a note; lengths are shown in mm.

use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;

use crate::plot::significant;
use crate::sources::StepRef;
use crate::{ReportError, Section};

mod bgps_diagnostics;
mod bgps_episodes;
mod clone_depth;
mod clone_models;
mod optimiser_progress;
mod optimiser_seeds;
mod resolution_gains;
mod stats;
mod surrogate_accuracy;
mod trajectories;
mod validation;

pub use bgps_diagnostics::bgps_diagnostics;
use bgps_episodes::bgps_episodes;
use clone_depth::clone_depth;
use clone_models::clone_models;
use optimiser_progress::optimiser_progress;
pub use optimiser_seeds::optimiser_seeds;
use resolution_gains::resolution_gains;
use surrogate_accuracy::surrogate_accuracy;
use trajectories::trajectories;
use validation::validation;

pub(crate) type Result<T> = std::result::Result<T, ReportError>;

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

pub(crate) fn with_plugin<'a>(steps: &[&'a StepRef], prefix: &str) -> Vec<&'a StepRef> {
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
pub(crate) fn number(value: f64) -> String {
    if value.is_nan() {
        "-".into()
    } else if value.fract() == 0.0 && value.abs() < 1e9 {
        format!("{value:.0}")
    } else {
        significant(value)
    }
}
