//! Rerun recordings (.rrd) of lake rollouts, for `wriggler view`.
//!
//! - [`select`]: which rollouts a run id or rollout id names, from the lake's `rollouts` table.
//! - [`write_recording`]: reads each rollout's MCAP back and writes one .rrd with one entity subtree per rollout.
//!
//! Entity layout (`<id>` is the rollout id):
//!
//! | entity | archetype | on the `time` timeline |
//! | --- | --- | --- |
//! | `world/<id>` | `Transform3D` (static) | rollouts placed side by side across the swimming direction |
//! | `world/<id>/outline` | `LineStrips2D` | the closed outline, every frame |
//! | `world/<id>/forces` | `Arrows2D` | surface forces at the outline points, `p -> p + scale * f` |
//! | `world/<id>/force_scale` | `Arrows2D` (static) | a scale bar labelled with the force it stands for |
//! | `world/<id>/com` | `Points2D` | the centre of mass |
//! | `world/<id>/com_path` | `LineStrips2D` (static) | the whole centre-of-mass trajectory |
//! | `world/<id>/heading` | `Arrows2D` | the heading, a fifth of a body length long |
//! | `plots/<quantity>/<id>` | `Scalars` | displacement, speed, net force, heading |
//! | `plots/joint_angles/<id>/j<k>` | `Scalars` | joint angles (rad) |
//! | `fields/<id>/vorticity` | `Image` | vorticity snapshots, diverging colour map, symmetric range |
//! | `fields/<id>/outline` | `LineStrips2D` | the outline in the snapshots' pixel coordinates |
//! | `info/<id>` | `TextDocument` (static) | status, reason, solver, gait, force scale, what is missing |
//!
//! Rollouts whose recording is missing, cut short or failed are still written as far as they go, and what
//! is wrong is said in their `info` document and in the returned [`RolloutView::notes`].

mod colour;

use std::path::{Path, PathBuf};

use wriggler_lake::mcap_rec::{RecordingEnd, auto_force_scale, read_frames, read_rollout};
use wriggler_lake::{FieldSnapshot, Frame, Lake, sql, str_column};

pub use colour::{diverging_rgb, rollout_colour};

/// The Rerun SDK version the recordings are written with; an .rrd is only guaranteed to load in the viewer
/// of the same version.
pub const RERUN_SDK_VERSION: &str = "0.36.3";

/// The timeline every temporal entity is logged on: simulation time, seconds.
pub const TIMELINE: &str = "time";

/// What can go wrong before anything is written.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// The lake could not be read.
    #[error(transparent)]
    Lake(#[from] wriggler_lake::LakeError),
    /// Nothing in the lake has this id.
    #[error("no run or rollout {target:?} in the lake {lake}; runs with rollouts: {available}")]
    UnknownTarget {
        /// The id asked for.
        target: String,
        /// The lake root.
        lake: PathBuf,
        /// Runs that have rollouts.
        available: String,
    },
    /// The lake's rollouts table could not be read as expected.
    #[error("the rollouts table of {lake}: {message}")]
    Table {
        /// The lake root.
        lake: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// Rerun refused to create or write the recording.
    #[error("cannot write the Rerun recording {path}: {message}")]
    Rerun {
        /// The .rrd path.
        path: PathBuf,
        /// Rerun's message.
        message: String,
    },
}

/// One rollout to record, as the lake's `rollouts` table lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutSource {
    /// The run that recorded it.
    pub run_id: String,
    /// The rollout id.
    pub rollout_id: String,
    /// `complete`, `failed` or `interrupted`.
    pub status: String,
    /// Why it failed, if it did.
    pub reason: Option<String>,
    /// The solver plugin.
    pub solver: String,
    /// The MCAP recording.
    pub mcap: PathBuf,
}

/// What was written for one rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutView {
    /// The rollout id.
    pub rollout_id: String,
    /// Frames written.
    pub frames: usize,
    /// Field snapshots written.
    pub field_snapshots: usize,
    /// The arrow scale (m per N/m), if the rollout has forces.
    pub force_scale: Option<f64>,
    /// What is missing or wrong (failed rollout, cut-short recording, no forces, no vorticity).
    pub notes: Vec<String>,
}

/// Which rollouts `target` names: every rollout of the run `target` (or of every run matching it, with `*`
/// for any text), or the one rollout `target`, in run and rollout-id order. A rollout that several runs list
/// (reused from the rollout cache) is recorded once.
pub fn select(lake: &Lake, target: &str) -> Result<Vec<RolloutSource>, ViewError> {
    let quoted = target.replace('\'', "''");
    let condition = if target.contains('*') {
        format!("run LIKE '{}'", quoted.replace('*', "%"))
    } else {
        format!("run = '{quoted}' OR rollout_id = '{quoted}'")
    };
    let table_error = |message: String| ViewError::Table {
        lake: lake.root().to_path_buf(),
        message,
    };
    let frame = sql(
        lake,
        &format!(
            "SELECT run, rollout_id, status, reason, solver, mcap FROM rollouts \
             WHERE {condition} ORDER BY run, rollout_id"
        ),
    )?;
    let column = |name: &str| str_column(&frame, name).map_err(table_error);
    let (runs, ids, statuses, reasons, solvers, mcaps) = (
        column("run")?,
        column("rollout_id")?,
        column("status")?,
        column("reason")?,
        column("solver")?,
        column("mcap")?,
    );
    let mut out: Vec<RolloutSource> = Vec::new();
    for i in 0..frame.height() {
        let rollout_id = ids[i].clone().unwrap_or_default();
        // A rollout id named directly may be listed under several runs (cache reuse): record it once.
        if out.iter().any(|s| s.rollout_id == rollout_id) {
            continue;
        }
        out.push(RolloutSource {
            run_id: runs[i].clone().unwrap_or_default(),
            rollout_id,
            status: statuses[i].clone().unwrap_or_default(),
            reason: reasons[i].clone(),
            solver: solvers[i].clone().unwrap_or_default(),
            mcap: lake.root().join(mcaps[i].clone().unwrap_or_default()),
        });
    }
    if out.is_empty() {
        let runs = sql(lake, "SELECT DISTINCT run FROM rollouts ORDER BY run")?;
        let available: Vec<String> = str_column(&runs, "run")
            .map_err(table_error)?
            .into_iter()
            .flatten()
            .collect();
        return Err(ViewError::UnknownTarget {
            target: target.to_string(),
            lake: lake.root().to_path_buf(),
            available: if available.is_empty() {
                "none".into()
            } else {
                available.join(", ")
            },
        });
    }
    Ok(out)
}

/// A rollout's contents read back from its MCAP, with what went wrong on the way.
struct LoadedRollout {
    frames: Vec<Frame>,
    fields: Vec<FieldSnapshot>,
    force_scale: Option<f64>,
    /// The colour range of the field snapshots, see [`symmetric_range`] (`None` without snapshots).
    field_range: Option<f64>,
    notes: Vec<String>,
}

fn load(source: &RolloutSource) -> LoadedRollout {
    let mut notes = Vec::new();
    if source.status != "complete" {
        notes.push(match &source.reason {
            Some(reason) => format!("rollout {}: {reason}", source.status),
            None => format!("rollout {}", source.status),
        });
    }
    let (frames, fields, end) = match read_rollout(&source.mcap) {
        Ok(read) => read,
        // A snapshot that does not decode leaves the frames readable on their own.
        Err(field_error) => match read_frames(&source.mcap) {
            Ok((frames, end)) => {
                notes.push(format!("field snapshots not readable: {field_error}"));
                (frames, Vec::new(), end)
            }
            Err(e) => {
                notes.push(format!("recording not readable: {e}"));
                return LoadedRollout {
                    frames: Vec::new(),
                    fields: Vec::new(),
                    force_scale: None,
                    field_range: None,
                    notes,
                };
            }
        },
    };
    if let RecordingEnd::Truncated(why) = end {
        notes.push(format!(
            "recording {} is cut short ({why}); written up to the cut",
            source.mcap.display()
        ));
    }
    // The recorder's own rule (first frame with forces), so arrows match the MCAP scene's; `None` when no
    // frame has a nonzero force.
    let force_scale = frames.iter().find_map(auto_force_scale);
    if frames.is_empty() {
        notes.push("no frames recorded".into());
    } else if force_scale.is_none() {
        notes.push(format!(
            "no surface forces ({} computes none)",
            source.solver
        ));
    }
    if fields.is_empty() {
        notes.push("no vorticity snapshots".into());
    }
    let field_range = (!fields.is_empty()).then(|| symmetric_range(&fields));
    LoadedRollout {
        frames,
        fields,
        force_scale,
        field_range,
        notes,
    }
}

/// Extent (m) of the bounding box of every outline of a rollout, for spacing rollouts side by side.
fn extent(frames: &[Frame]) -> f64 {
    let points = frames.iter().flat_map(|f| f.outline.iter());
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if span.is_finite() { span } else { 0.0 }
}

fn point(p: [f64; 2]) -> [f32; 2] {
    [p[0] as f32, p[1] as f32]
}

/// A closed strip through `points` (the first point repeated at the end).
fn closed(points: impl IntoIterator<Item = [f32; 2]>) -> Vec<[f32; 2]> {
    let mut strip: Vec<[f32; 2]> = points.into_iter().collect();
    if let Some(first) = strip.first().copied() {
        strip.push(first);
    }
    strip
}

/// A force with a round number of significant digits, for the scale bar's label.
fn round_force(value: f64) -> f64 {
    if value <= 0.0 || !value.is_finite() {
        return value;
    }
    let magnitude = 10f64.powf(value.log10().floor());
    let leading = value / magnitude;
    let nice = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .find(|n| leading <= *n)
        .unwrap_or(10.0);
    nice * magnitude
}

/// Writes one .rrd holding `sources` side by side (see the crate docs for the entity layout).
///
/// A rollout that cannot be read is still listed (its `info` entity and notes say why); only a failure to
/// write the file itself is an error.
pub fn write_recording(
    sources: &[RolloutSource],
    path: &Path,
    name: &str,
) -> Result<Vec<RolloutView>, ViewError> {
    let rerun_error = |e: &dyn std::fmt::Display| ViewError::Rerun {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| rerun_error(&e))?;
    }
    let rec = rerun::RecordingStreamBuilder::new("wriggler")
        .save(path)
        .map_err(|e| rerun_error(&e))?;
    rec.send_recording_name(name).map_err(|e| rerun_error(&e))?;

    let loaded: Vec<LoadedRollout> = sources.iter().map(load).collect();
    let spacing = 1.5
        * loaded
            .iter()
            .map(|l| extent(&l.frames))
            .fold(0.0_f64, f64::max);
    let mut views = Vec::with_capacity(sources.len());
    for (index, (source, rollout)) in sources.iter().zip(&loaded).enumerate() {
        let offset = [0.0, -(index as f32) * spacing as f32, 0.0];
        write_rollout(&rec, source, rollout, index, offset).map_err(|e| rerun_error(&e))?;
        views.push(RolloutView {
            rollout_id: source.rollout_id.clone(),
            frames: rollout.frames.len(),
            field_snapshots: rollout.fields.len(),
            force_scale: rollout.force_scale,
            notes: rollout.notes.clone(),
        });
    }
    rec.flush_blocking().map_err(|e| rerun_error(&e))?;
    Ok(views)
}

fn write_rollout(
    rec: &rerun::RecordingStream,
    source: &RolloutSource,
    rollout: &LoadedRollout,
    index: usize,
    offset: [f32; 3],
) -> rerun::RecordingStreamResult<()> {
    let id = &source.rollout_id;
    let colour = rollout_colour(index);
    let world = format!("world/{id}");
    rec.log_static(
        world.as_str(),
        &rerun::Transform3D::from_translation(offset),
    )?;
    rec.log_static(
        format!("info/{id}"),
        &rerun::TextDocument::from_markdown(info_markdown(source, rollout)),
    )?;
    for quantity in ["displacement", "speed", "net_force", "heading"] {
        rec.log_static(
            format!("plots/{quantity}/{id}"),
            &rerun::SeriesLines::new()
                .with_colors([colour])
                .with_names([id.as_str()]),
        )?;
    }
    let Some(first) = rollout.frames.first() else {
        return Ok(());
    };
    let body_length = extent(std::slice::from_ref(first)).max(f64::MIN_POSITIVE);
    let com_path: Vec<[f32; 2]> = rollout.frames.iter().map(|f| point([f.x, f.y])).collect();
    rec.log_static(
        format!("{world}/com_path"),
        &rerun::LineStrips2D::new([com_path]).with_colors([colour]),
    )?;
    if let Some(scale) = rollout.force_scale {
        // A bar a quarter of a body length long, below the start, labelled with the force it stands for.
        let force = round_force(0.25 * body_length / scale);
        let start = [first.x - 0.5 * body_length, first.y - 0.6 * body_length];
        rec.log_static(
            format!("{world}/force_scale"),
            &rerun::Arrows2D::from_vectors([[(force * scale) as f32, 0.0]])
                .with_origins([point(start)])
                .with_labels([format!("{force:.3e} N/m")]),
        )?;
    }

    let joint_count = first.joint_angles.len();
    for frame in &rollout.frames {
        rec.set_duration_secs(TIMELINE, frame.time);
        rec.log(
            format!("{world}/outline"),
            &rerun::LineStrips2D::new([closed(frame.outline.iter().copied().map(point))])
                .with_colors([colour]),
        )?;
        if let Some(scale) = rollout.force_scale
            && frame.forces.len() == frame.outline.len()
        {
            let vectors = frame
                .forces
                .iter()
                .map(|f| point([f[0] * scale, f[1] * scale]));
            rec.log(
                format!("{world}/forces"),
                &rerun::Arrows2D::from_vectors(vectors)
                    .with_origins(frame.outline.iter().copied().map(point)),
            )?;
        }
        rec.log(
            format!("{world}/com"),
            &rerun::Points2D::new([point([frame.x, frame.y])]).with_colors([colour]),
        )?;
        let heading = 0.2 * body_length;
        rec.log(
            format!("{world}/heading"),
            &rerun::Arrows2D::from_vectors([point([
                heading * frame.heading.cos(),
                heading * frame.heading.sin(),
            ])])
            .with_origins([point([frame.x, frame.y])])
            .with_colors([colour]),
        )?;
        let displacement = (frame.x - first.x).hypot(frame.y - first.y);
        let net_force = frame.net_force[0].hypot(frame.net_force[1]);
        for (quantity, value) in [
            ("displacement", displacement),
            ("speed", frame.speed()),
            ("net_force", net_force),
            ("heading", frame.heading),
        ] {
            rec.log(
                format!("plots/{quantity}/{id}"),
                &rerun::Scalars::single(value),
            )?;
        }
        for (k, angle) in frame.joint_angles.iter().enumerate().take(joint_count) {
            rec.log(
                format!("plots/joint_angles/{id}/j{k:02}"),
                &rerun::Scalars::single(*angle),
            )?;
        }
    }
    write_fields(rec, id, rollout)
}

/// Vorticity snapshots as images (symmetric colour range over the rollout) with the outline overlaid in the
/// images' pixel coordinates.
fn write_fields(
    rec: &rerun::RecordingStream,
    id: &str,
    rollout: &LoadedRollout,
) -> rerun::RecordingStreamResult<()> {
    let (Some(geometry), Some(range)) = (rollout.fields.first(), rollout.field_range) else {
        return Ok(());
    };
    for field in &rollout.fields {
        rec.set_duration_secs(TIMELINE, field.time);
        // Snapshots store row 0 at the lowest y; images put row 0 at the top.
        let mut rgb = Vec::with_capacity(field.width * field.height * 3);
        for row in (0..field.height).rev() {
            for value in &field.data[row * field.width..(row + 1) * field.width] {
                rgb.extend_from_slice(&diverging_rgb(*value as f64 / range));
            }
        }
        rec.log(
            format!("fields/{id}/{}", field.name),
            &rerun::Image::from_rgb24(rgb, [field.width as u32, field.height as u32]),
        )?;
    }
    let to_pixels = |p: &[f64; 2]| {
        [
            ((p[0] - geometry.origin[0]) / geometry.spacing) as f32,
            (geometry.height as f64 - 1.0 - (p[1] - geometry.origin[1]) / geometry.spacing) as f32,
        ]
    };
    for frame in &rollout.frames {
        rec.set_duration_secs(TIMELINE, frame.time);
        let strip = closed(frame.outline.iter().map(to_pixels));
        rec.log(
            format!("fields/{id}/outline"),
            &rerun::LineStrips2D::new([strip]).with_colors([rerun::Color::from_rgb(0, 0, 0)]),
        )?;
    }
    Ok(())
}

/// The colour range +-r of a rollout's snapshots: the 99th percentile of |value|, so that the few extreme
/// values at the body's surface do not wash out the wake.
pub fn symmetric_range(fields: &[FieldSnapshot]) -> f64 {
    let mut magnitudes: Vec<f32> = fields
        .iter()
        .flat_map(|f| f.data.iter().map(|v| v.abs()))
        .filter(|v| v.is_finite())
        .collect();
    if magnitudes.is_empty() {
        return 1.0;
    }
    let k = ((magnitudes.len() - 1) as f64 * 0.99).round() as usize;
    let (_, value, _) = magnitudes.select_nth_unstable_by(k, f32::total_cmp);
    if *value > 0.0 { *value as f64 } else { 1.0 }
}

fn info_markdown(source: &RolloutSource, rollout: &LoadedRollout) -> String {
    let mut text = format!(
        "# Rollout {}\n\n- run: {}\n- solver: {}\n- status: {}\n",
        source.rollout_id, source.run_id, source.solver, source.status
    );
    if let Some(reason) = &source.reason {
        text.push_str(&format!("- reason: {reason}\n"));
    }
    text.push_str(&format!(
        "- frames: {}, vorticity snapshots: {}\n",
        rollout.frames.len(),
        rollout.fields.len()
    ));
    if let Some(scale) = rollout.force_scale {
        text.push_str(&format!(
            "- force arrows: 1 mm of arrow = {:.3e} N/m\n",
            1e-3 / scale
        ));
    }
    if let Some(range) = rollout.field_range {
        text.push_str(&format!(
            "- vorticity colours: blue -{range:.3e} .. white 0 .. red +{range:.3e} 1/s\n"
        ));
    }
    text.push_str(&format!(
        "- recording: {} (Rerun SDK {RERUN_SDK_VERSION})\n",
        source.mcap.display()
    ));
    for note in &rollout.notes {
        text.push_str(&format!("- note: {note}\n"));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_scale_labels_are_round_numbers_at_or_above_the_value() {
        for (value, expected) in [
            (0.013, 0.02),
            (3.0, 5.0),
            (7.2e-6, 1e-5),
            (1.0, 1.0),
            (0.0, 0.0),
        ] {
            let got = round_force(value);
            assert!(
                (got - expected).abs() <= 1e-12 * expected.max(1.0),
                "{value}: {got}"
            );
        }
    }

    #[test]
    fn symmetric_range_ignores_the_extreme_percent() {
        let mut data: Vec<f32> = (0..1000).map(|i| i as f32 / 1000.0).collect();
        data[999] = 1e6;
        let field = FieldSnapshot {
            width: 1000,
            height: 1,
            data,
            ..FieldSnapshot::default()
        };
        let r = symmetric_range(&[field]);
        assert!((r - 0.989).abs() < 1e-3, "{r}");
    }

    #[test]
    fn closed_outline_repeats_its_first_point() {
        let strip = closed([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        assert_eq!(strip.len(), 4);
        assert_eq!(strip[0], strip[3]);
    }
}
