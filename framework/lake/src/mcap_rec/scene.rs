//! The Foxglove presentation of a rollout: the swimmer's scene (outline and force arrows) and field
//! snapshots as grids.

use foxglove::messages::{
    Color, Grid, KeyValuePair, LinePrimitive, PackedElementField, Point3, Pose, Quaternion,
    SceneEntity, SceneUpdate, Timestamp, Vector2, Vector3, line_primitive, packed_element_field,
};

use foxglove::Decode;

use super::{FIELD_TOPIC_PREFIX, FORCE_SCALE_KEY, SCENE_ENTITY_ID, SCENE_FRAME_ID, time_ns};
use crate::frame::{FieldSnapshot, Frame};

/// Auto-scaled force arrows are at most this fraction of the body's extent long.
const ARROW_FRACTION_OF_BODY: f64 = 0.25;

/// Frame time (s) as a Foxglove timestamp, via [`time_ns`].
fn timestamp(time: f64) -> Timestamp {
    let ns = time_ns(time);
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

/// The channel a field snapshot named `name` is recorded on, e.g. [`TOPIC_VORTICITY`].
pub fn field_topic(name: &str) -> String {
    format!("{FIELD_TOPIC_PREFIX}{name}")
}

/// The arrow scale (m per N) that makes the largest force of `frame` a quarter of the
/// body's extent long; `None` while the frame has no nonzero finite force.
pub fn auto_force_scale(frame: &Frame) -> Option<f64> {
    let max_force = frame
        .forces
        .iter()
        .map(|f| f[0].hypot(f[1]))
        .filter(|m| m.is_finite())
        .fold(0.0_f64, f64::max);
    if max_force <= 0.0 {
        return None;
    }
    let finite = || {
        frame
            .outline
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
    };
    let span = |k: usize| {
        let lo = finite().map(|p| p[k]).fold(f64::INFINITY, f64::min);
        let hi = finite().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
        hi - lo
    };
    let extent = span(0).hypot(span(1));
    let extent = if extent.is_finite() && extent > 0.0 {
        extent
    } else {
        1.0
    };
    Some(ARROW_FRACTION_OF_BODY * extent / max_force)
}

/// The Foxglove scene of one frame: outline loop plus force arrows `p -> p + scale * f`.
pub fn scene_update(frame: &Frame, force_scale: f64) -> SceneUpdate {
    let timestamp = timestamp(frame.time);
    let identity = Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    };
    let point = |p: [f64; 2]| Point3 {
        x: p[0],
        y: p[1],
        z: 0.0,
    };
    let outline = LinePrimitive {
        r#type: line_primitive::Type::LineLoop as i32,
        pose: Some(identity),
        thickness: 2.0,
        scale_invariant: true,
        points: frame.outline.iter().copied().map(point).collect(),
        color: Some(Color {
            r: 0.15,
            g: 0.55,
            b: 0.95,
            a: 1.0,
        }),
        ..Default::default()
    };
    let arrows = LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: Some(identity),
        thickness: 1.0,
        scale_invariant: true,
        points: frame
            .outline
            .iter()
            .zip(&frame.forces)
            .flat_map(|(p, f)| {
                [
                    point(*p),
                    point([p[0] + force_scale * f[0], p[1] + force_scale * f[1]]),
                ]
            })
            .collect(),
        color: Some(Color {
            r: 0.95,
            g: 0.35,
            b: 0.1,
            a: 1.0,
        }),
        ..Default::default()
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp),
            frame_id: SCENE_FRAME_ID.to_string(),
            id: SCENE_ENTITY_ID.to_string(),
            metadata: vec![KeyValuePair {
                key: FORCE_SCALE_KEY.to_string(),
                value: force_scale.to_string(),
            }],
            lines: vec![outline, arrows],
            ..Default::default()
        }],
    }
}

/// Decodes a [`TOPIC_SCENE`] message.
pub fn decode_scene(data: &[u8]) -> std::result::Result<SceneUpdate, String> {
    SceneUpdate::decode(data).map_err(|e| e.to_string())
}

/// Why a field snapshot cannot be recorded, if it cannot: the checks of
/// [`McapRecorder::write_field`].
pub fn check_field(field: &FieldSnapshot) -> std::result::Result<(), String> {
    let what = format!("field {:?} at t={}", field.name, field.time);
    if field.name.is_empty()
        || !field
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "{what}: the name must be non-empty ASCII letters, digits, '_' or '-' (it names the channel)"
        ));
    }
    if field.width == 0 || field.height == 0 {
        return Err(format!(
            "{what}: the grid is {}x{}; width and height must be positive",
            field.width, field.height
        ));
    }
    if u32::try_from(field.width)
        .ok()
        .and_then(|w| w.checked_mul(4))
        .is_none()
    {
        return Err(format!("{what}: width {} is too large", field.width));
    }
    match field.width.checked_mul(field.height) {
        Some(n) if n == field.data.len() => {}
        Some(n) => {
            return Err(format!(
                "{what}: {} values for a {}x{} grid ({n} expected)",
                field.data.len(),
                field.width,
                field.height
            ));
        }
        None => {
            return Err(format!(
                "{what}: a {}x{} grid is too large",
                field.width, field.height
            ));
        }
    }
    if !(field.spacing.is_finite() && field.spacing > 0.0) {
        return Err(format!(
            "{what}: spacing {} must be finite and positive",
            field.spacing
        ));
    }
    if !(field.origin[0].is_finite() && field.origin[1].is_finite()) {
        return Err(format!("{what}: origin {:?} must be finite", field.origin));
    }
    Ok(())
}

/// The Foxglove grid of a field snapshot: one `FLOAT32` field named after it, little-endian,
/// row-major from the lowest y, posed at its origin. Assumes [`check_field`] passed.
pub fn field_grid(field: &FieldSnapshot) -> Grid {
    let width = u32::try_from(field.width).unwrap_or(u32::MAX);
    let data: Vec<u8> = field.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    Grid {
        timestamp: Some(timestamp(field.time)),
        frame_id: SCENE_FRAME_ID.to_string(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: field.origin[0],
                y: field.origin[1],
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        column_count: width,
        cell_size: Some(Vector2 {
            x: field.spacing,
            y: field.spacing,
        }),
        row_stride: width.saturating_mul(4),
        cell_stride: 4,
        fields: vec![PackedElementField {
            name: field.name.clone(),
            offset: 0,
            r#type: packed_element_field::NumericType::Float32 as i32,
        }],
        data: data.into(),
    }
}

/// Decodes a field snapshot message (e.g. on [`TOPIC_VORTICITY`]).
pub fn decode_grid(data: &[u8]) -> std::result::Result<Grid, String> {
    Grid::decode(data).map_err(|e| e.to_string())
}
