//! The trajectories section: centre-of-mass paths and outline strips of recorded rollouts.

use std::fmt::Write as _;
use std::path::Path;

use wriggler_lake::Lake;
use wriggler_lake::mcap_rec::read_frames;

use super::{Result, with_plugin};
use crate::plot::{Chart, Drawing, Mark, Panel, Series, save, significant};
use crate::sources::{StepRef, numbers, query_or_empty, quote, step_filter, texts};
use crate::{Section, embed};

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

pub(super) fn trajectories(lake: &Lake, steps: &[&StepRef], dir: &Path) -> Result<Section> {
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
