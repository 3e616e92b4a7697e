//! Writing a rollout's MCAP recording as frames arrive, and rewriting a killed one whole.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{self, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use foxglove::Encode;
use foxglove::messages::{Grid, SceneUpdate};
use mcap::records::{MessageHeader, Metadata};
use mcap::{WriteOptions, Writer};

use super::messages::to_json;
use super::{
    FIELD_UNIT_KEY, JointsMessage, METADATA_NAME, RecordingEnd, RecordingItem, StateMessage,
    SurfaceMessage, TOPIC_JOINTS, TOPIC_SCENE, TOPIC_STATE, TOPIC_SURFACE, auto_force_scale,
    check_field, field_grid, field_topic, joints_schema, read_recording, scene_update,
    state_schema, surface_schema, time_ns,
};
use crate::error::{LakeError, Result};
use crate::frame::{FieldSnapshot, Frame};

/// A slow solver must not lose more than this much work to a kill: chunks older than
/// this are closed (written to disk) even when not full.
const MAX_UNFLUSHED: Duration = Duration::from_secs(5);

/// A field snapshot channel of a recorder, added with its first snapshot.
struct FieldChannel {
    id: u16,
    unit: String,
    sequence: u32,
}

/// Writes one rollout's MCAP recording as frames arrive, into a file ([`McapRecorder::create`]) or any
/// seekable sink ([`McapRecorder::new`]; the `mcap` crate's writer needs `Seek`, although with chunks written
/// whole it only asks for the position).
///
/// Chunks are assembled in memory and written whole, so a process killed at any moment
/// leaves a file readable up to its last complete chunk. Dropping a recorder without
/// finishing leaves the file as a kill would: no summary, no footer.
pub struct McapRecorder<W: Write + Seek = File> {
    path: PathBuf,
    writer: Option<Writer<W>>,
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

impl McapRecorder<File> {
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
        McapRecorder::new(file, path, metadata)
    }

    /// Writes the summary and footer and fsyncs; returns the file's path.
    pub fn finish(self) -> Result<PathBuf> {
        let path = self.path.clone();
        let file = self.finish_into()?;
        file.sync_all().map_err(|source| LakeError::Write {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

impl<W: Write + Seek> McapRecorder<W> {
    /// Writes the header, the channels and the metadata record [`METADATA_NAME`] with `metadata` into
    /// `sink`; `name` is what errors call the recording.
    pub fn new(sink: W, name: &Path, metadata: &BTreeMap<String, String>) -> Result<Self> {
        let path = name;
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
            .create(sink)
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

    fn writer(&mut self) -> &mut Writer<W> {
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

    /// Writes the summary and footer and hands the sink back.
    pub fn finish_into(mut self) -> Result<W> {
        let mut writer = self
            .writer
            .take()
            .expect("the writer is present until finish or drop");
        writer.finish().map_err(|source| LakeError::WriteMcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(writer.into_inner())
    }
}

impl<W: Write + Seek> Drop for McapRecorder<W> {
    fn drop(&mut self) {
        // mcap's Writer finishes the file when dropped; into_inner hands the file back
        // without doing so, which keeps an abandoned recording exactly as a kill would
        // leave it (the chunk in memory is lost, earlier chunks are on disk).
        if let Some(writer) = self.writer.take() {
            drop(writer.into_inner());
        }
    }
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
