//! MCAP recordings of rollouts: the channels written per frame, and a streaming reader
//! that also reads recordings cut short by a killed process.
//!
//! Channels (message `log_time` = frame time in ns, `sequence` = frame index unless said
//! otherwise):
//! - [`TOPIC_STATE`]: JSON ([`StateMessage`]) with a JSON Schema.
//! - [`TOPIC_JOINTS`]: JSON ([`JointsMessage`]) with a JSON Schema.
//! - [`TOPIC_SURFACE`]: JSON ([`SurfaceMessage`]) with a JSON Schema: the exact outline and
//!   surface forces, for analysis.
//! - [`TOPIC_SCENE`]: protobuf `foxglove.SceneUpdate`, for drawing in Foxglove: one entity
//!   [`SCENE_ENTITY_ID`] in frame [`SCENE_FRAME_ID`] with the outline as a line loop and the
//!   surface forces as a line list of arrows, whose length scale is in the entity metadata
//!   under [`FORCE_SCALE_KEY`].
//! - [`TOPIC_VORTICITY`] (and generally [`field_topic`] of a snapshot's name): protobuf
//!   `foxglove.Grid`, one message per [`FieldSnapshot`] (`sequence` = snapshot index on the
//!   channel): a single `FLOAT32` field named after the snapshot, in frame
//!   [`SCENE_FRAME_ID`], posed at the snapshot's origin; the unit is in the channel
//!   metadata under [`FIELD_UNIT_KEY`]. The channel is added with the first snapshot of its
//!   name, so rollouts without snapshots have none.
//!
//! JSON has no NaN or infinity: non-finite numbers are written as `null` and read back as NaN.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::messages::{
    Color, Grid, KeyValuePair, LinePrimitive, PackedElementField, Point3, Pose, Quaternion,
    SceneEntity, SceneUpdate, Timestamp, Vector2, Vector3, line_primitive, packed_element_field,
};
use foxglove::{Decode, Encode};
use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{WriteOptions, Writer};
use serde::{Deserialize, Serialize};

use crate::error::{LakeError, Result};
use crate::frame::{FieldSnapshot, Frame};

/// Centre-of-mass state channel.
pub const TOPIC_STATE: &str = "/swimmer/state";
/// Joint angle channel.
pub const TOPIC_JOINTS: &str = "/swimmer/joints";
/// Exact outline and surface force channel.
pub const TOPIC_SURFACE: &str = "/swimmer/surface";
/// Foxglove 3D scene channel.
pub const TOPIC_SCENE: &str = "/swimmer/scene";
/// Prefix of field snapshot channels: a snapshot named `n` goes to `/fluid/n`.
pub const FIELD_TOPIC_PREFIX: &str = "/fluid/";
/// Vorticity snapshot channel: [`field_topic`] of `"vorticity"`.
pub const TOPIC_VORTICITY: &str = "/fluid/vorticity";
/// Field snapshot channel metadata key holding the unit of the values.
pub const FIELD_UNIT_KEY: &str = "unit";
/// Name of the metadata record holding the rollout's identity.
pub const METADATA_NAME: &str = "wriggler.rollout";
/// Scene entity metadata key: metres of arrow per newton (per unit depth) of force.
pub const FORCE_SCALE_KEY: &str = "force_scale_m_per_N";
/// Id of the scene entity drawing the swimmer.
pub const SCENE_ENTITY_ID: &str = "swimmer";
/// Coordinate frame the scene is drawn in.
pub const SCENE_FRAME_ID: &str = "world";

/// Auto-scaled force arrows are at most this fraction of the body's extent long.
const ARROW_FRACTION_OF_BODY: f64 = 0.25;
/// A slow solver must not lose more than this much work to a kill: chunks older than
/// this are closed (written to disk) even when not full.
const MAX_UNFLUSHED: Duration = Duration::from_secs(5);

/// A message on [`TOPIC_STATE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Centre of mass, x (m).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub x: f64,
    /// Centre of mass, y (m).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub y: f64,
    /// Centre-of-mass velocity, x (m/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub vx: f64,
    /// Centre-of-mass velocity, y (m/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub vy: f64,
    /// Heading (rad).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub heading: f64,
    /// Heading rate (rad/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub heading_rate: f64,
    /// Net hydrodynamic force (N per unit depth).
    #[serde(deserialize_with = "nan_if_null::pair")]
    pub net_force: [f64; 2],
    /// Hydrodynamic torque about the centre of mass (N m per unit depth).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub torque: f64,
}

impl StateMessage {
    /// The state part of a frame.
    pub fn from_frame(frame: &Frame) -> Self {
        StateMessage {
            time: frame.time,
            x: frame.x,
            y: frame.y,
            vx: frame.vx,
            vy: frame.vy,
            heading: frame.heading,
            heading_rate: frame.heading_rate,
            net_force: frame.net_force,
            torque: frame.torque,
        }
    }
}

/// A message on [`TOPIC_JOINTS`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointsMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Joint angles (rad), head to tail.
    #[serde(deserialize_with = "nan_if_null::list")]
    pub angles: Vec<f64>,
}

/// A message on [`TOPIC_SURFACE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfaceMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Outline points, world frame (m).
    #[serde(deserialize_with = "nan_if_null::pairs")]
    pub points: Vec<[f64; 2]>,
    /// Force on each outline point, world frame (N per unit depth); empty if not computed.
    #[serde(deserialize_with = "nan_if_null::pairs")]
    pub forces: Vec<[f64; 2]>,
}

/// serde_json writes non-finite floats as `null`; these read such nulls back as NaN.
mod nan_if_null {
    use serde::{Deserialize, Deserializer};

    fn v(x: Option<f64>) -> f64 {
        x.unwrap_or(f64::NAN)
    }

    pub fn scalar<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Option::<f64>::deserialize(d).map(v)
    }

    pub fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
        <[Option<f64>; 2]>::deserialize(d).map(|[a, b]| [v(a), v(b)])
    }

    pub fn list<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Option<f64>>::deserialize(d).map(|xs| xs.into_iter().map(v).collect())
    }

    pub fn pairs<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
        Vec::<[Option<f64>; 2]>::deserialize(d)
            .map(|xs| xs.into_iter().map(|[a, b]| [v(a), v(b)]).collect())
    }
}

fn number(description: &str) -> serde_json::Value {
    serde_json::json!({"type": ["number", "null"], "description": description})
}

fn vec2(description: &str) -> serde_json::Value {
    serde_json::json!({
        "type": "array", "description": description, "minItems": 2, "maxItems": 2,
        "items": {"type": ["number", "null"]}
    })
}

/// JSON Schema of [`StateMessage`].
pub fn state_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerState",
        "description": "Centre-of-mass state of the swimmer; null stands for a non-finite number",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "x": number("centre of mass x (m)"),
            "y": number("centre of mass y (m)"),
            "vx": number("centre of mass velocity x (m/s)"),
            "vy": number("centre of mass velocity y (m/s)"),
            "heading": number("heading (rad)"),
            "heading_rate": number("heading rate (rad/s)"),
            "net_force": vec2("net hydrodynamic force [fx, fy] (N per unit depth)"),
            "torque": number("hydrodynamic torque about the centre of mass (N m per unit depth)"),
        },
        "required": ["time", "x", "y", "vx", "vy", "heading", "heading_rate", "net_force", "torque"],
    })
}

/// JSON Schema of [`JointsMessage`].
pub fn joints_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerJoints",
        "description": "Joint angles of the swimmer, head to tail",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "angles": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint angles (rad)"},
        },
        "required": ["time", "angles"],
    })
}

/// JSON Schema of [`SurfaceMessage`].
pub fn surface_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerSurface",
        "description": "Outline of the swimmer and the hydrodynamic force on each outline point",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "points": {"type": "array", "items": vec2("outline point [x, y], world frame (m)")},
            "forces": {"type": "array", "items": vec2("force [fx, fy] on the point, world frame (N per unit depth)")},
        },
        "required": ["time", "points", "forces"],
    })
}

/// Frame time (s) as MCAP nanoseconds; negative or non-finite times clamp to 0.
pub fn time_ns(time: f64) -> u64 {
    if time.is_finite() && time > 0.0 {
        (time * 1e9).round() as u64
    } else {
        0
    }
}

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

/// A field snapshot channel of a recorder, added with its first snapshot.
struct FieldChannel {
    id: u16,
    unit: String,
    sequence: u32,
}

/// Writes one rollout's MCAP file as frames arrive.
///
/// Chunks are assembled in memory and written whole, so a process killed at any moment
/// leaves a file readable up to its last complete chunk. Dropping a recorder without
/// [`McapRecorder::finish`] leaves the file as a kill would: no summary, no footer.
pub struct McapRecorder {
    path: PathBuf,
    writer: Option<Writer<File>>,
    state: u16,
    joints: u16,
    surface: u16,
    scene: u16,
    sequence: u32,
    fields: HashMap<String, FieldChannel>,
    field_count: u64,
    force_scale: Option<f64>,
    last_flush: Instant,
}

impl McapRecorder {
    /// Creates `path` (which must not exist) and writes the header, the channels and the
    /// metadata record [`METADATA_NAME`] with `metadata`.
    pub fn create(path: &Path, metadata: &BTreeMap<String, String>) -> Result<Self> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|source| match source.kind() {
                io::ErrorKind::AlreadyExists => LakeError::AlreadyExists {
                    path: path.to_path_buf(),
                },
                _ => LakeError::Write {
                    path: path.to_path_buf(),
                    source,
                },
            })?;
        let wrap = |source| LakeError::WriteMcap {
            path: path.to_path_buf(),
            source,
        };
        // disable_seeking buffers each chunk in memory and writes it in one piece, which
        // is what makes a killed recording readable up to its last chunk; no compression
        // threads, because rollouts already run one per core.
        let mut writer = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .use_chunks(true)
            .disable_seeking(true)
            .compression_threads(0)
            .library(format!("wriggler-lake {}", env!("CARGO_PKG_VERSION")))
            .create(file)
            .map_err(wrap)?;

        let mut json_channel = |topic: &str, name: &str, schema: serde_json::Value| {
            let data = serde_json::to_vec(&schema).expect("a json! literal always serialises");
            let schema_id = writer.add_schema(name, "jsonschema", &data)?;
            writer.add_channel(schema_id, topic, "json", &BTreeMap::new())
        };
        let state =
            json_channel(TOPIC_STATE, "wriggler.SwimmerState", state_schema()).map_err(wrap)?;
        let joints =
            json_channel(TOPIC_JOINTS, "wriggler.SwimmerJoints", joints_schema()).map_err(wrap)?;
        let surface = json_channel(TOPIC_SURFACE, "wriggler.SwimmerSurface", surface_schema())
            .map_err(wrap)?;
        let scene_schema =
            SceneUpdate::get_schema().expect("foxglove well-known types carry their schema");
        let scene_schema_id = writer
            .add_schema(
                &scene_schema.name,
                &scene_schema.encoding,
                &scene_schema.data,
            )
            .map_err(wrap)?;
        let scene = writer
            .add_channel(
                scene_schema_id,
                TOPIC_SCENE,
                &SceneUpdate::get_message_encoding(),
                &BTreeMap::new(),
            )
            .map_err(wrap)?;
        writer
            .write_metadata(&Metadata {
                name: METADATA_NAME.to_string(),
                metadata: metadata.clone(),
            })
            .map_err(wrap)?;
        writer.flush().map_err(wrap)?;
        Ok(McapRecorder {
            path: path.to_path_buf(),
            writer: Some(writer),
            state,
            joints,
            surface,
            scene,
            sequence: 0,
            fields: HashMap::new(),
            field_count: 0,
            force_scale: None,
            last_flush: Instant::now(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Fixes the force arrow scale (m per N); otherwise it is chosen from the first frame
    /// with forces (see [`auto_force_scale`]) and kept, so arrows compare across frames.
    pub fn set_force_scale(&mut self, scale: f64) {
        self.force_scale = Some(scale);
    }

    /// The force arrow scale in use, once known.
    pub fn force_scale(&self) -> Option<f64> {
        self.force_scale
    }

    /// Frames written so far.
    pub fn frames(&self) -> u32 {
        self.sequence
    }

    /// Field snapshots written so far, all channels together.
    pub fn field_snapshots(&self) -> u64 {
        self.field_count
    }

    fn writer(&mut self) -> &mut Writer<File> {
        self.writer
            .as_mut()
            .expect("the writer is only taken by finish and drop, which consume the recorder")
    }

    fn wrap(&self) -> impl Fn(mcap::McapError) -> LakeError + '_ {
        |source| LakeError::WriteMcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes one frame on all four channels.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        if !frame.forces.is_empty() && frame.forces.len() != frame.outline.len() {
            return Err(LakeError::InvalidFrame {
                path: self.path.clone(),
                message: format!(
                    "frame at t={} has {} forces for {} outline points",
                    frame.time,
                    frame.forces.len(),
                    frame.outline.len()
                ),
            });
        }
        if self.force_scale.is_none() {
            self.force_scale = auto_force_scale(frame);
        }
        let scale = self.force_scale.unwrap_or(0.0);
        let state = to_json(&StateMessage::from_frame(frame));
        let joints = to_json(&JointsMessage {
            time: frame.time,
            angles: frame.joint_angles.clone(),
        });
        let surface = to_json(&SurfaceMessage {
            time: frame.time,
            points: frame.outline.clone(),
            forces: frame.forces.clone(),
        });
        let scene_msg = scene_update(frame, scale);
        let mut scene = Vec::with_capacity(scene_msg.encoded_len().unwrap_or(0));
        scene_msg
            .encode(&mut scene)
            .map_err(|e| LakeError::InvalidFrame {
                path: self.path.clone(),
                message: format!("cannot encode scene at t={}: {e}", frame.time),
            })?;

        let log_time = time_ns(frame.time);
        let sequence = self.sequence;
        let channels = [self.state, self.joints, self.surface, self.scene];
        let payloads = [state, joints, surface, scene];
        for (channel_id, data) in channels.into_iter().zip(&payloads) {
            let header = MessageHeader {
                channel_id,
                sequence,
                log_time,
                publish_time: log_time,
            };
            let result = self.writer().write_to_known_channel(&header, data);
            result.map_err(self.wrap())?;
        }
        self.sequence += 1;
        if self.last_flush.elapsed() >= MAX_UNFLUSHED {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes one field snapshot as a `foxglove.Grid` on [`field_topic`] of its name (see
    /// [`field_grid`]), adding that channel with the first snapshot of the name.
    ///
    /// Fails with [`LakeError::InvalidField`] if [`check_field`] rejects the snapshot
    /// (data length not `width * height`, an empty grid, spacing not finite and positive,
    /// ...) or its unit differs from earlier snapshots of the same name.
    pub fn write_field(&mut self, field: &FieldSnapshot) -> Result<()> {
        let invalid = |message: String| LakeError::InvalidField {
            path: self.path.clone(),
            message,
        };
        check_field(field).map_err(invalid)?;
        if let Some(channel) = self.fields.get(&field.name)
            && channel.unit != field.unit
        {
            return Err(invalid(format!(
                "field {:?} at t={} has unit {:?}, earlier snapshots have {:?}",
                field.name, field.time, field.unit, channel.unit
            )));
        }
        let grid = field_grid(field);
        let mut data = Vec::with_capacity(grid.encoded_len().unwrap_or(0));
        grid.encode(&mut data).map_err(|e| {
            invalid(format!(
                "cannot encode field {:?} at t={}: {e}",
                field.name, field.time
            ))
        })?;

        if !self.fields.contains_key(&field.name) {
            let schema = Grid::get_schema().expect("foxglove well-known types carry their schema");
            let metadata = BTreeMap::from([(FIELD_UNIT_KEY.to_string(), field.unit.clone())]);
            let topic = field_topic(&field.name);
            let writer = self.writer();
            let id = writer
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .and_then(|schema_id| {
                    writer.add_channel(schema_id, &topic, &Grid::get_message_encoding(), &metadata)
                });
            let id = id.map_err(self.wrap())?;
            self.fields.insert(
                field.name.clone(),
                FieldChannel {
                    id,
                    unit: field.unit.clone(),
                    sequence: 0,
                },
            );
        }
        let channel = self
            .fields
            .get_mut(&field.name)
            .expect("the channel was added above");
        let log_time = time_ns(field.time);
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: channel.sequence,
            log_time,
            publish_time: log_time,
        };
        channel.sequence += 1;
        let result = self.writer().write_to_known_channel(&header, &data);
        result.map_err(self.wrap())?;
        self.field_count += 1;
        if self.last_flush.elapsed() >= MAX_UNFLUSHED {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the chunk being assembled to disk, so a kill after this loses nothing before it.
    pub fn flush(&mut self) -> Result<()> {
        let result = self.writer().flush();
        result.map_err(self.wrap())?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Writes the summary and footer and fsyncs; returns the file's path.
    pub fn finish(mut self) -> Result<PathBuf> {
        let mut writer = self
            .writer
            .take()
            .expect("the writer is present until finish or drop");
        let path = self.path.clone();
        writer.finish().map_err(|source| LakeError::WriteMcap {
            path: path.clone(),
            source,
        })?;
        let file = writer.into_inner();
        file.sync_all().map_err(|source| LakeError::Write {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

impl Drop for McapRecorder {
    fn drop(&mut self) {
        // mcap's Writer finishes the file when dropped; into_inner hands the file back
        // without doing so, which keeps an abandoned recording exactly as a kill would
        // leave it (the chunk in memory is lost, earlier chunks are on disk).
        if let Some(writer) = self.writer.take() {
            drop(writer.into_inner());
        }
    }
}

fn to_json<T: Serialize>(message: &T) -> Vec<u8> {
    // Plain structs of floats and float lists: serde_json cannot fail on them.
    serde_json::to_vec(message).expect("message structs always serialise")
}

/// The schema of a recorded channel.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedSchema {
    /// Schema name, e.g. `foxglove.SceneUpdate`.
    pub name: String,
    /// Schema encoding, e.g. `jsonschema` or `protobuf`.
    pub encoding: String,
    /// Schema bytes.
    pub data: Vec<u8>,
}

/// A channel of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedChannel {
    /// Channel id in the file.
    pub id: u16,
    /// Topic, e.g. [`TOPIC_STATE`].
    pub topic: String,
    /// Message encoding, e.g. `json` or `protobuf`.
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
    /// The channel's schema, if it has one.
    pub schema: Option<Arc<RecordedSchema>>,
}

/// One message read from a recording.
#[derive(Clone, Debug)]
pub struct RecordedMessage {
    /// The channel it was written on.
    pub channel: Arc<RecordedChannel>,
    /// Sequence number (the frame index for lake recordings).
    pub sequence: u32,
    /// Log time (ns).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// Encoded payload.
    pub data: Vec<u8>,
}

/// What a recording holds, in file order.
#[derive(Clone, Debug)]
pub enum RecordingItem {
    /// A metadata record.
    Metadata(Metadata),
    /// A message.
    Message(RecordedMessage),
}

/// How reading a recording ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RecordingEnd {
    /// The file is a finished MCAP (footer and end magic read).
    Complete,
    /// The file stops early (a killed writer); everything up to the last complete chunk
    /// was delivered. Holds what the reader reported at the cut.
    Truncated(String),
}

/// Streams a recording through `visit`, item by item, without loading the file.
///
/// A file cut short is not an error: reading stops at the last complete chunk (chunk CRCs
/// are checked before any of a chunk's messages are delivered) and
/// [`RecordingEnd::Truncated`] says so. A file that is not MCAP at all is an error.
pub fn read_recording(
    path: &Path,
    mut visit: impl FnMut(RecordingItem) -> Result<()>,
) -> Result<RecordingEnd> {
    let mut file = File::open(path).map_err(|source| LakeError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let corrupt = |message: String| LakeError::CorruptMcap {
        path: path.to_path_buf(),
        message,
    };
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_summary_section_crc(true),
    );
    let mut schemas: HashMap<u16, Arc<RecordedSchema>> = HashMap::new();
    let mut channels: HashMap<u16, Arc<RecordedChannel>> = HashMap::new();
    let mut seen_header = false;
    let mut seen_footer = false;
    while let Some(event) = reader.next_event() {
        let record = match event {
            Err(e) if seen_header => return Ok(RecordingEnd::Truncated(e.to_string())),
            Err(e) => return Err(corrupt(format!("not a readable MCAP file: {e}"))),
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let read = loop {
                    match file.read(reader.insert(need)) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                        Err(source) => {
                            return Err(LakeError::Read {
                                path: path.to_path_buf(),
                                source,
                            });
                        }
                    }
                };
                reader.notify_read(read);
                continue;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                match mcap::parse_record(opcode, data) {
                    Ok(r) => r.into_owned(),
                    Err(e) if seen_header => return Ok(RecordingEnd::Truncated(e.to_string())),
                    Err(e) => return Err(corrupt(format!("bad record: {e}"))),
                }
            }
        };
        match record {
            Record::Header(_) => seen_header = true,
            Record::Footer(_) => seen_footer = true,
            Record::Schema { header, data } => {
                schemas.insert(
                    header.id,
                    Arc::new(RecordedSchema {
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    }),
                );
            }
            Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => None,
                    id => Some(schemas.get(&id).cloned().ok_or_else(|| {
                        corrupt(format!("channel {} refers to unknown schema {id}", c.topic))
                    })?),
                };
                channels.insert(
                    c.id,
                    Arc::new(RecordedChannel {
                        id: c.id,
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                        metadata: c.metadata,
                        schema,
                    }),
                );
            }
            Record::Message { header, data } => {
                let channel = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                    corrupt(format!(
                        "message {} on unknown channel {}",
                        header.sequence, header.channel_id
                    ))
                })?;
                visit(RecordingItem::Message(RecordedMessage {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                }))?;
            }
            Record::Metadata(m) => visit(RecordingItem::Metadata(m))?,
            _ => {}
        }
    }
    if seen_footer {
        Ok(RecordingEnd::Complete)
    } else {
        Ok(RecordingEnd::Truncated("no footer".to_string()))
    }
}

/// Collects the per-frame messages of a recording (state, joint angles, surface) by frame index.
#[derive(Default)]
struct FrameAssembler {
    state: BTreeMap<u32, StateMessage>,
    joints: HashMap<u32, JointsMessage>,
    surface: HashMap<u32, SurfaceMessage>,
}

impl FrameAssembler {
    /// Takes `m` if it is a frame message; other topics are ignored.
    fn take(&mut self, path: &Path, m: &RecordedMessage) -> Result<()> {
        fn decode<T: serde::de::DeserializeOwned>(path: &Path, m: &RecordedMessage) -> Result<T> {
            serde_json::from_slice(&m.data).map_err(|e| LakeError::CorruptMcap {
                path: path.to_path_buf(),
                message: format!("message {} on {}: {e}", m.sequence, m.channel.topic),
            })
        }
        match m.channel.topic.as_str() {
            TOPIC_STATE => {
                self.state.insert(m.sequence, decode(path, m)?);
            }
            TOPIC_JOINTS => {
                self.joints.insert(m.sequence, decode(path, m)?);
            }
            TOPIC_SURFACE => {
                self.surface.insert(m.sequence, decode(path, m)?);
            }
            _ => {}
        }
        Ok(())
    }

    /// The complete frames, in frame-index order.
    fn frames(mut self) -> Vec<Frame> {
        std::mem::take(&mut self.state)
            .into_iter()
            .filter_map(|(sequence, s)| {
                let j = self.joints.remove(&sequence)?;
                let f = self.surface.remove(&sequence)?;
                Some(Frame {
                    time: s.time,
                    x: s.x,
                    y: s.y,
                    vx: s.vx,
                    vy: s.vy,
                    heading: s.heading,
                    heading_rate: s.heading_rate,
                    joint_angles: j.angles,
                    outline: f.points,
                    forces: f.forces,
                    net_force: s.net_force,
                    torque: s.torque,
                })
            })
            .collect()
    }
}

/// The field snapshot a message on a [`FIELD_TOPIC_PREFIX`] channel holds (the inverse of [`field_grid`],
/// the unit from the channel's [`FIELD_UNIT_KEY`]); `None` for other topics.
fn field_snapshot(path: &Path, m: &RecordedMessage) -> Result<Option<FieldSnapshot>> {
    let Some(name) = m.channel.topic.strip_prefix(FIELD_TOPIC_PREFIX) else {
        return Ok(None);
    };
    let corrupt = |message: String| LakeError::CorruptMcap {
        path: path.to_path_buf(),
        message: format!("message {} on {}: {message}", m.sequence, m.channel.topic),
    };
    let grid = decode_grid(&m.data).map_err(corrupt)?;
    let width = grid.column_count as usize;
    if grid.cell_stride != 4
        || grid.row_stride as usize != 4 * width
        || grid.data.len() % (4 * width.max(1)) != 0
    {
        return Err(corrupt(format!(
            "not a packed FLOAT32 grid ({} columns, cell stride {}, row stride {}, {} bytes)",
            width,
            grid.cell_stride,
            grid.row_stride,
            grid.data.len()
        )));
    }
    let data: Vec<f32> = grid
        .data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let origin = grid
        .pose
        .and_then(|p| p.position)
        .map_or([0.0, 0.0], |p| [p.x, p.y]);
    Ok(Some(FieldSnapshot {
        time: m.log_time as f64 * 1e-9,
        name: name.to_string(),
        unit: m
            .channel
            .metadata
            .get(FIELD_UNIT_KEY)
            .cloned()
            .unwrap_or_default(),
        origin,
        spacing: grid.cell_size.map_or(1.0, |c| c.x),
        width,
        height: data.len() / width.max(1),
        data,
    }))
}

/// Reads the frames of a lake recording back: state, joint angles, outline and surface forces, joined by
/// frame index (the message sequence), in time order. A recording cut short gives the frames up to the cut
/// (see [`RecordingEnd`]); a frame whose channels are incomplete at the cut is left out.
pub fn read_frames(path: &Path) -> Result<(Vec<Frame>, RecordingEnd)> {
    let mut frames = FrameAssembler::default();
    let end = read_recording(path, |item| match item {
        RecordingItem::Message(m) => frames.take(path, &m),
        RecordingItem::Metadata(_) => Ok(()),
    })?;
    Ok((frames.frames(), end))
}

/// Reads the frames (as [`read_frames`]) and the field snapshots (every channel under
/// [`FIELD_TOPIC_PREFIX`], in file order) of a lake recording in one pass over the file. A snapshot that does
/// not decode is an error naming it.
pub fn read_rollout(path: &Path) -> Result<(Vec<Frame>, Vec<FieldSnapshot>, RecordingEnd)> {
    let mut frames = FrameAssembler::default();
    let mut fields = Vec::new();
    let end = read_recording(path, |item| {
        let RecordingItem::Message(m) = item else {
            return Ok(());
        };
        frames.take(path, &m)?;
        fields.extend(field_snapshot(path, &m)?);
        Ok(())
    })?;
    Ok((frames.frames(), fields, end))
}

/// Copies everything [`read_recording`] delivers from `src` into a new, finished MCAP at
/// `dst` (which is overwritten), showing each item to `observe` on the way and appending
/// metadata record `extra` if given. Returns how the source ended.
///
/// This turns a killed recording into one with a summary and indexes, which every MCAP
/// tool opens without complaint.
pub fn rewrite_recording(
    src: &Path,
    dst: &Path,
    extra: Option<Metadata>,
    mut observe: impl FnMut(&RecordingItem) -> Result<()>,
) -> Result<RecordingEnd> {
    let file = File::create(dst).map_err(|source| LakeError::Write {
        path: dst.to_path_buf(),
        source,
    })?;
    let wrap = |source| LakeError::WriteMcap {
        path: dst.to_path_buf(),
        source,
    };
    let mut writer = WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .library(format!("wriggler-lake {}", env!("CARGO_PKG_VERSION")))
        .create(io::BufWriter::new(file))
        .map_err(wrap)?;
    let mut channel_ids: HashMap<u16, u16> = HashMap::new();
    let end = read_recording(src, |item| {
        observe(&item)?;
        match item {
            RecordingItem::Metadata(m) => writer.write_metadata(&m).map_err(wrap)?,
            RecordingItem::Message(m) => {
                let id = match channel_ids.get(&m.channel.id) {
                    Some(id) => *id,
                    None => {
                        let schema_id = match &m.channel.schema {
                            Some(s) => writer
                                .add_schema(&s.name, &s.encoding, &s.data)
                                .map_err(wrap)?,
                            None => 0,
                        };
                        let id = writer
                            .add_channel(
                                schema_id,
                                &m.channel.topic,
                                &m.channel.message_encoding,
                                &m.channel.metadata,
                            )
                            .map_err(wrap)?;
                        channel_ids.insert(m.channel.id, id);
                        id
                    }
                };
                let header = MessageHeader {
                    channel_id: id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                };
                writer
                    .write_to_known_channel(&header, &m.data)
                    .map_err(wrap)?;
            }
        }
        Ok(())
    })?;
    if let Some(extra) = extra {
        writer.write_metadata(&extra).map_err(wrap)?;
    }
    writer.finish().map_err(wrap)?;
    let file = writer
        .into_inner()
        .into_inner()
        .map_err(|e| LakeError::Write {
            path: dst.to_path_buf(),
            source: e.into_error(),
        })?;
    file.sync_all().map_err(|source| LakeError::Write {
        path: dst.to_path_buf(),
        source,
    })?;
    Ok(end)
}
