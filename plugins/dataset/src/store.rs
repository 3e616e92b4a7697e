//! The dataset on disk: a folder with `manifest.json` (what was sampled, with which solver, the split) and
//! `frames.parquet` (one row per frame of every usable gait), and its loading with every check the models
//! rely on (point counts, finite values, non-empty splits) done up front, naming the file.
//!
//! Per frame: the outline relative to the centre of mass in the body frame (the swimmer's shape frame, turned
//! with its heading), the force on each outline point and the net force in the same frame, such that the
//! forces sum to the load that moved the body (see [`rigid_mode_completion`]), plus the body state in the start frame
//! (the world turned by minus the start heading). In the body frame the outline is the gait's shape alone,
//! which the surrogate knows exactly whatever its trajectory error, and the forces do not depend on which way
//! the swimmer happens to point.

use crate::split::{Split, SplitConfig};
use arrow::array::{
    Array, ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch, UInt32Array,
};
use arrow::datatypes::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wriggler_lake::Frame;
use wriggler_plugin::SolverSpec;
use wriggler_swimmer::GaitParams;
use wriggler_swimmer::loads::{rigid_mode_completion, unrotate};

/// How far a rollout's frames per cycle may differ from the dataset's and still belong to it (the CFD's
/// whole number of lattice steps per frame moves it by a fraction of a percent from gait to gait).
pub const FRAME_RATE_TOLERANCE: f64 = 0.02;

/// The format this code writes and reads.
pub const FORMAT: &str = "wriggler-dataset";
/// The version of [`FORMAT`] (2: outline, forces and net force in the body frame).
pub const FORMAT_VERSION: u32 = 2;
/// Manifest file name.
pub const MANIFEST: &str = "manifest.json";
/// Frames file name.
pub const FRAMES: &str = "frames.parquet";

/// Why a dataset cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Reading or writing failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The content is unusable.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
}

fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn invalid(path: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Invalid {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// One sampled gait and what became of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitEntry {
    /// Index in the sampling order.
    pub index: u32,
    /// The gait.
    pub params: GaitParams,
    /// `complete`, `failed` or `interrupted` (the rollout's status in the lake).
    pub status: String,
    /// Why it failed, if it did.
    pub reason: Option<String>,
    /// Its split (complete gaits only).
    pub split: Option<Split>,
    /// The rollout in the lake.
    pub rollout_id: Option<String>,
    /// The run holding the rollout.
    pub run_id: Option<String>,
    /// Frames in the dataset.
    pub frames: u32,
    /// Where the gait came from when it was not sampled by the dataset's own sweep (e.g. `trust-region
    /// iteration 3, proposal`): a dataset grown by an optimiser lists the origin of every gait it added.
    /// None for the sweep's own gaits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// What a dataset holds and how it was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`] when written.
    pub version: u32,
    /// When it was assembled (RFC 3339).
    pub created_at: String,
    /// The gait the sampling is centred on.
    pub centre: GaitParams,
    /// The sampling settings (JSON, as configured).
    pub sampling: serde_json::Value,
    /// The split fractions.
    pub split: SplitConfig,
    /// The seed of the sampling and the split.
    pub seed: u64,
    /// The solver and its settings.
    pub solver: SolverSpec,
    /// Content hash of the solver and its settings.
    pub solver_config_hash: String,
    /// Rollout length (gait cycles).
    pub cycles: f64,
    /// Outline points per frame.
    pub points: u32,
    /// Recorded frames per gait cycle (the clone steps at this rate).
    pub frames_per_cycle: f64,
    /// How the per-point force targets relate to the solver's output.
    pub force_target: String,
    /// RMS over frames of the force that [`rigid_mode_completion`] added, relative to the RMS net force (how much of
    /// the body's load the outline forces alone miss).
    pub interior_load_ratio: f64,
    /// Every sampled gait, in sampling order.
    pub gaits: Vec<GaitEntry>,
}

impl Manifest {
    /// How many gaits each split holds.
    pub fn split_counts(&self) -> [(Split, usize); 3] {
        Split::ALL.map(|s| (s, self.gaits.iter().filter(|g| g.split == Some(s)).count()))
    }
}

/// The frames of one gait's rollout, ready for a model.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// Index of the gait in the manifest.
    pub gait: u32,
    /// Its split.
    pub split: Split,
    /// Its period (s).
    pub period: f64,
    /// Frame times (s).
    pub time: Vec<f64>,
    /// Per frame: 2 x points coordinates (x0, y0, x1, ...) of the outline relative to the COM, body frame (m).
    pub outline: Vec<f32>,
    /// Per frame: 2 x points force components on the outline points, body frame (N per unit depth).
    pub forces: Vec<f32>,
    /// Per frame: COM position, velocity, heading, heading rate (x, y, vx, vy, heading, heading_rate), start
    /// frame.
    pub state: Vec<[f64; 6]>,
    /// Per frame: the net force (N per unit depth, body frame) and torque (N m per unit depth) that moved the
    /// body.
    pub load: Vec<[f64; 3]>,
}

impl Sequence {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// The mean interval between this rollout's frames (s); NaN for fewer than 2 frames.
    pub fn frame_interval(&self) -> f64 {
        match (self.time.first(), self.time.last()) {
            (Some(first), Some(last)) if self.len() > 1 => (last - first) / (self.len() - 1) as f64,
            _ => f64::NAN,
        }
    }

    /// Frames per gait cycle of this rollout (its period over its mean frame interval; NaN for fewer than 2
    /// frames). The CFD records a whole number of lattice steps per frame, and its time step depends on the
    /// gait, so this differs from the dataset's mean rate ([`Manifest::frames_per_cycle`]) by a fraction of a
    /// percent from gait to gait.
    pub fn frames_per_cycle(&self) -> f64 {
        self.period / self.frame_interval()
    }

    /// The same rollout mirrored about the body's axis at rest (the start frame's x axis): what the CFD gives
    /// for the gait with every joint angle negated, which a mirror-symmetric solver (the IB-LBM is, to about
    /// 1e-9 of the forces) produces exactly. y components, heading, heading rate and torque change sign, and
    /// the outline points are renumbered so that point k is again the k-th counter-clockwise from the head
    /// tip (point k mirrors to point (N - k) mod N).
    pub fn mirrored(&self) -> Sequence {
        let points = self
            .outline
            .len()
            .checked_div(self.len())
            .map_or(0, |w| w / 2);
        let mirror = |values: &[f32]| -> Vec<f32> {
            let mut out = Vec::with_capacity(values.len());
            for frame in values.chunks_exact(2 * points) {
                for k in 0..points {
                    let j = (points - k) % points;
                    out.push(frame[2 * j]);
                    out.push(-frame[2 * j + 1]);
                }
            }
            out
        };
        Sequence {
            gait: self.gait,
            split: self.split,
            period: self.period,
            time: self.time.clone(),
            outline: mirror(&self.outline),
            forces: mirror(&self.forces),
            state: self
                .state
                .iter()
                .map(|s| [s[0], -s[1], s[2], -s[3], -s[4], -s[5]])
                .collect(),
            load: self.load.iter().map(|l| [l[0], -l[1], -l[2]]).collect(),
        }
    }
}

/// A sequence from a rollout's frames: outline relative to the COM, forces and net force, all turned into the
/// body frame of each frame, forces completed by [`rigid_mode_completion`]; the state turned into the start frame
/// (`start_heading`). Returns the sequence and, per frame, the size of the force correction.
pub fn sequence_from_frames(
    gait: u32,
    split: Split,
    period: f64,
    start_heading: f64,
    frames: &[Frame],
) -> Result<(Sequence, Vec<f64>), String> {
    let (sin, cos) = start_heading.sin_cos();
    let points = frames.first().map(|f| f.outline.len()).unwrap_or(0);
    let mut seq = Sequence {
        gait,
        split,
        period,
        time: Vec::new(),
        outline: Vec::new(),
        forces: Vec::new(),
        state: Vec::new(),
        load: Vec::new(),
    };
    let mut corrections = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        if f.outline.len() != points || f.forces.len() != points {
            return Err(format!(
                "frame {k} (t = {} s) has {} outline points and {} forces, the first frame {points}",
                f.time,
                f.outline.len(),
                f.forces.len()
            ));
        }
        let (body_sin, body_cos) = f.heading.sin_cos();
        let centred: Vec<[f64; 2]> = f
            .outline
            .iter()
            .map(|p| unrotate([p[0] - f.x, p[1] - f.y], body_cos, body_sin))
            .collect();
        let forces: Vec<[f64; 2]> = f
            .forces
            .iter()
            .map(|v| unrotate(*v, body_cos, body_sin))
            .collect();
        let net = unrotate(f.net_force, body_cos, body_sin);
        let (target, correction) = rigid_mode_completion(&centred, &forces, net, f.torque);
        seq.time.push(f.time);
        seq.outline
            .extend(centred.iter().flat_map(|p| [p[0] as f32, p[1] as f32]));
        seq.forces
            .extend(target.iter().flat_map(|v| [v[0] as f32, v[1] as f32]));
        let position = unrotate([f.x, f.y], cos, sin);
        let velocity = unrotate([f.vx, f.vy], cos, sin);
        seq.state.push([
            position[0],
            position[1],
            velocity[0],
            velocity[1],
            f.heading - start_heading,
            f.heading_rate,
        ]);
        seq.load.push([net[0], net[1], f.torque]);
        corrections.push(correction);
    }
    Ok((seq, corrections))
}

fn frames_schema(points: usize) -> Arc<Schema> {
    let list = |name: &str| {
        Field::new(
            name,
            DataType::FixedSizeList(
                Arc::new(Field::new("item", DataType::Float32, false)),
                2 * points as i32,
            ),
            false,
        )
    };
    let f64_field = |name: &str| Field::new(name, DataType::Float64, false);
    let mut fields = vec![
        Field::new("gait", DataType::UInt32, false),
        Field::new("frame", DataType::UInt32, false),
    ];
    for name in STATE_COLUMNS {
        fields.push(f64_field(name));
    }
    fields.push(list("outline"));
    fields.push(list("forces"));
    Arc::new(Schema::new(fields))
}

/// The scalar columns of `frames.parquet` after `gait` and `frame`.
const STATE_COLUMNS: [&str; 10] = [
    "time",
    "x",
    "y",
    "vx",
    "vy",
    "heading",
    "heading_rate",
    "net_force_x",
    "net_force_y",
    "torque",
];

/// Writes a dataset folder: `frames.parquet` then `manifest.json`, each atomically, into `dir` (created).
pub fn write(dir: &Path, manifest: &Manifest, sequences: &[Sequence]) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let points = manifest.points as usize;
    let schema = frames_schema(points);
    let mut gait = Vec::new();
    let mut frame = Vec::new();
    let mut scalars: Vec<Vec<f64>> = vec![Vec::new(); STATE_COLUMNS.len()];
    let (mut outline, mut forces) = (Vec::new(), Vec::new());
    for s in sequences {
        for k in 0..s.len() {
            gait.push(s.gait);
            frame.push(k as u32);
            let st = s.state[k];
            let ld = s.load[k];
            let row = [
                s.time[k], st[0], st[1], st[2], st[3], st[4], st[5], ld[0], ld[1], ld[2],
            ];
            for (column, v) in scalars.iter_mut().zip(row) {
                column.push(v);
            }
        }
        outline.extend_from_slice(&s.outline);
        forces.extend_from_slice(&s.forces);
    }
    let list = |values: Vec<f32>| -> Result<ArrayRef, DatasetError> {
        let item = Arc::new(Field::new("item", DataType::Float32, false));
        FixedSizeListArray::try_new(
            item,
            2 * points as i32,
            Arc::new(Float32Array::from(values)),
            None,
        )
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| invalid(dir, e.to_string()))
    };
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from(gait)),
        Arc::new(UInt32Array::from(frame)),
    ];
    columns.extend(
        scalars
            .into_iter()
            .map(|c| Arc::new(Float64Array::from(c)) as ArrayRef),
    );
    columns.push(list(outline)?);
    columns.push(list(forces)?);
    let batch =
        RecordBatch::try_new(schema.clone(), columns).map_err(|e| invalid(dir, e.to_string()))?;

    let path = dir.join(FRAMES);
    let tmp = dir.join(format!(".{FRAMES}.tmp"));
    let file = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(9).expect("valid zstd level"),
        ))
        // Floats compress far better with their bytes split into streams than as they are.
        .set_dictionary_enabled(false)
        .set_encoding(Encoding::BYTE_STREAM_SPLIT)
        .build();
    let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| io(&tmp, e))?;
    writer.write(&batch).map_err(|e| io(&tmp, e))?;
    writer.close().map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))?;
    wriggler_lake::Lake::write_json_atomic(&dir.join(MANIFEST), manifest)
        .map_err(|e| io(&dir.join(MANIFEST), e))
}

/// Writes the dataset beside `dir` and moves it into place, so that a reader never sees half a dataset and a
/// failure leaves the previous one intact.
pub fn write_replacing(
    dir: &Path,
    manifest: &Manifest,
    sequences: &[Sequence],
) -> Result<(), DatasetError> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "dataset".into());
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| io(parent, e))?;
    let staging = parent.join(format!(".{name}.writing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    write(&staging, manifest, sequences)?;
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| io(dir, e))?;
    }
    std::fs::rename(&staging, dir).map_err(|e| io(dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// A gait to add to a dataset: its manifest entry (its `index` is assigned by [`Dataset::extended`]) and,
/// when its rollout is usable, its frames.
#[derive(Clone, Debug)]
pub struct Addition {
    /// The entry; `source` says where the gait came from.
    pub entry: GaitEntry,
    /// Its frames (None for a failed rollout, which is listed but adds no frames).
    pub sequence: Option<Sequence>,
}

/// A dataset read from disk and checked.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// Content hash of the manifest.
    pub content_hash: String,
    /// One sequence per usable gait, in manifest order.
    pub sequences: Vec<Sequence>,
}

impl Manifest {
    /// Reads and checks a dataset folder's manifest alone (format, version, fields), without its frames.
    /// Returns it with its content hash.
    pub fn read(dir: &Path) -> Result<(Manifest, String), DatasetError> {
        let manifest_path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| io(&manifest_path, e))?;
        let raw: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| invalid(&manifest_path, format!("not JSON: {e}")))?;
        if raw.get("format").and_then(|v| v.as_str()) != Some(FORMAT) {
            return Err(invalid(
                &manifest_path,
                format!("not a {FORMAT} manifest (field `format`)"),
            ));
        }
        let version = raw.get("version").and_then(|v| v.as_u64());
        if version != Some(FORMAT_VERSION as u64) {
            return Err(invalid(
                &manifest_path,
                format!(
                    "dataset format version {version:?}, this wriggler reads version {FORMAT_VERSION}: regenerate it"
                ),
            ));
        }
        let manifest: Manifest = serde_path_to_error::deserialize(&raw).map_err(|e| {
            invalid(
                &manifest_path,
                format!("field `{}`: {}", e.path(), e.inner()),
            )
        })?;
        if manifest.points == 0 {
            return Err(invalid(&manifest_path, "field `points` is 0"));
        }
        Ok((manifest, wriggler_plugin::hash::content_hash(&raw)))
    }
}

impl Dataset {
    /// Reads and checks a dataset folder: the manifest's format and version, the frames file's columns, the
    /// point count of every frame against the manifest, finite values everywhere, contiguous frames per
    /// gait, and a non-empty training split. Every error names the file and the gait, frame or column.
    pub fn open(dir: &Path) -> Result<Dataset, DatasetError> {
        let (manifest, content_hash) = Manifest::read(dir)?;
        let manifest_path = dir.join(MANIFEST);
        let points = manifest.points as usize;
        let path = dir.join(FRAMES);
        let file = std::fs::File::open(&path).map_err(|e| io(&path, e))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(|b| b.build())
            .map_err(|e| invalid(&path, format!("not a readable Parquet file: {e}")))?;
        let mut by_gait: std::collections::BTreeMap<u32, Sequence> = Default::default();
        let entries: std::collections::HashMap<u32, &GaitEntry> =
            manifest.gaits.iter().map(|g| (g.index, g)).collect();
        for batch in reader {
            let batch = batch.map_err(|e| invalid(&path, e.to_string()))?;
            read_batch(&path, &batch, points, &entries, &mut by_gait)?;
        }
        for entry in &manifest.gaits {
            let Some(split) = entry.split else { continue };
            let frames = by_gait.get(&entry.index).map(Sequence::len).unwrap_or(0);
            if frames != entry.frames as usize || frames == 0 {
                return Err(invalid(
                    &path,
                    format!(
                        "gait {} ({split}) has {frames} frames, the manifest says {}",
                        entry.index, entry.frames
                    ),
                ));
            }
        }
        let sequences: Vec<Sequence> = by_gait.into_values().collect();
        if !sequences.iter().any(|s| s.split == Split::Train) {
            return Err(invalid(&manifest_path, "the training split is empty"));
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
            content_hash,
            sequences,
        })
    }

    /// This dataset with `additions` appended (gait indices continue after the largest, in order; their
    /// sequences keep the split their entry gives), and its content hash: the manifest and the sequences
    /// to [`write_replacing`]. The frame interval and point count of every addition must be the dataset's.
    pub fn extended(
        &self,
        additions: Vec<Addition>,
    ) -> Result<(Manifest, Vec<Sequence>), DatasetError> {
        let mut manifest = self.manifest.clone();
        let mut sequences = self.sequences.clone();
        let first = manifest
            .gaits
            .iter()
            .map(|g| g.index + 1)
            .max()
            .unwrap_or(0);
        let width = 2 * manifest.points as usize;
        for (
            index,
            Addition {
                mut entry,
                sequence,
            },
        ) in (first..).zip(additions)
        {
            entry.index = index;
            if let Some(mut s) = sequence {
                let what = entry
                    .source
                    .clone()
                    .unwrap_or_else(|| "an added gait".into());
                if s.outline.len() != s.len() * width || s.forces.len() != s.len() * width {
                    return Err(invalid(
                        &self.dir.join(MANIFEST),
                        format!(
                            "{what}: {} values per frame, the dataset has {} points",
                            s.outline.len() / s.len().max(1),
                            manifest.points
                        ),
                    ));
                }
                let rate = s.frames_per_cycle();
                if !(rate.is_finite()
                    && (rate / manifest.frames_per_cycle - 1.0).abs() < FRAME_RATE_TOLERANCE)
                {
                    return Err(invalid(
                        &self.dir.join(MANIFEST),
                        format!(
                            "{what}: {rate:.3} frames per cycle, the dataset has {:.3}",
                            manifest.frames_per_cycle
                        ),
                    ));
                }
                s.gait = entry.index;
                if let Some(split) = entry.split {
                    s.split = split;
                }
                entry.split = Some(s.split);
                entry.frames = s.len() as u32;
                sequences.push(s);
            } else {
                entry.split = None;
                entry.frames = 0;
            }
            manifest.gaits.push(entry);
        }
        manifest.created_at = chrono::Utc::now().to_rfc3339();
        Ok((manifest, sequences))
    }

    /// The sequences of one split.
    pub fn split(&self, split: Split) -> Vec<&Sequence> {
        self.sequences.iter().filter(|s| s.split == split).collect()
    }

    /// The manifest's entry of gait `index` (a sequence's `gait`).
    pub fn gait(&self, index: u32) -> Option<&GaitEntry> {
        self.manifest.gaits.iter().find(|g| g.index == index)
    }

    /// The sequences of one split, or an error naming the dataset when there are none.
    pub fn nonempty_split(&self, split: Split) -> Result<Vec<&Sequence>, DatasetError> {
        let found = self.split(split);
        if found.is_empty() {
            return Err(invalid(
                &self.dir.join(MANIFEST),
                format!("the {split} split is empty"),
            ));
        }
        Ok(found)
    }
}

fn column<'a, T: 'static>(
    path: &Path,
    batch: &'a RecordBatch,
    name: &str,
) -> Result<&'a T, DatasetError> {
    batch
        .column_by_name(name)
        .ok_or_else(|| invalid(path, format!("column `{name}` is missing")))?
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| invalid(path, format!("column `{name}` has the wrong type")))
}

fn read_batch(
    path: &Path,
    batch: &RecordBatch,
    points: usize,
    entries: &std::collections::HashMap<u32, &GaitEntry>,
    by_gait: &mut std::collections::BTreeMap<u32, Sequence>,
) -> Result<(), DatasetError> {
    let gait = column::<UInt32Array>(path, batch, "gait")?;
    let frame = column::<UInt32Array>(path, batch, "frame")?;
    let scalars: Vec<&Float64Array> = STATE_COLUMNS
        .iter()
        .map(|name| column::<Float64Array>(path, batch, name))
        .collect::<Result<_, _>>()?;
    let mut lists = Vec::new();
    for name in ["outline", "forces"] {
        let list = column::<FixedSizeListArray>(path, batch, name)?;
        if list.value_length() as usize != 2 * points {
            return Err(invalid(
                path,
                format!(
                    "column `{name}` has {} points per frame, the manifest says {points}",
                    list.value_length() / 2
                ),
            ));
        }
        let values = list
            .values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .ok_or_else(|| invalid(path, format!("column `{name}` is not float32")))?;
        lists.push(values);
    }
    for row in 0..batch.num_rows() {
        let g = gait.value(row);
        let k = frame.value(row);
        let entry = entries
            .get(&g)
            .ok_or_else(|| invalid(path, format!("row {row}: gait {g} is not in the manifest")))?;
        let split = entry.split.ok_or_else(|| {
            invalid(
                path,
                format!("row {row}: gait {g} has no split in the manifest"),
            )
        })?;
        let v: Vec<f64> = scalars.iter().map(|c| c.value(row)).collect();
        if let Some(bad) = v.iter().position(|x| !x.is_finite()) {
            return Err(invalid(
                path,
                format!(
                    "gait {g} frame {k}: column `{}` is {}",
                    STATE_COLUMNS[bad], v[bad]
                ),
            ));
        }
        let range = row * 2 * points..(row + 1) * 2 * points;
        let outline = &lists[0].values()[range.clone()];
        let forces = &lists[1].values()[range];
        for (name, values) in [("outline", outline), ("forces", forces)] {
            if let Some(bad) = values.iter().position(|x| !x.is_finite()) {
                return Err(invalid(
                    path,
                    format!(
                        "gait {g} frame {k}: column `{name}` point {} is {}",
                        bad / 2,
                        values[bad]
                    ),
                ));
            }
        }
        let seq = by_gait.entry(g).or_insert_with(|| Sequence {
            gait: g,
            split,
            period: entry.params.period(),
            time: Vec::new(),
            outline: Vec::new(),
            forces: Vec::new(),
            state: Vec::new(),
            load: Vec::new(),
        });
        if k as usize != seq.len() {
            return Err(invalid(
                path,
                format!("gait {g}: frame {k} follows frame {}", seq.len() as i64 - 1),
            ));
        }
        seq.time.push(v[0]);
        seq.state.push([v[1], v[2], v[3], v[4], v[5], v[6]]);
        seq.load.push([v[7], v[8], v[9]]);
        seq.outline.extend_from_slice(outline);
        seq.forces.extend_from_slice(forces);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(points: u32, splits: &[Split]) -> Manifest {
        Manifest {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            created_at: "2026-01-01T00:00:00Z".into(),
            centre: GaitParams::larva_default(),
            sampling: serde_json::json!({}),
            split: SplitConfig::default(),
            seed: 0,
            solver: SolverSpec::new("solver/kinematic", serde_json::json!({})),
            solver_config_hash: "h".into(),
            cycles: 1.0,
            points,
            frames_per_cycle: 4.0,
            force_target: "test".into(),
            interior_load_ratio: 0.0,
            gaits: splits
                .iter()
                .enumerate()
                .map(|(i, s)| GaitEntry {
                    index: i as u32,
                    params: GaitParams::larva_default(),
                    status: "complete".into(),
                    reason: None,
                    split: Some(*s),
                    rollout_id: None,
                    run_id: None,
                    frames: 5,
                    source: None,
                })
                .collect(),
        }
    }

    fn sequence(gait: u32, split: Split, points: usize) -> Sequence {
        let frames = 5;
        Sequence {
            gait,
            split,
            period: 0.2,
            time: (0..frames).map(|k| k as f64 * 0.05).collect(),
            outline: (0..frames * 2 * points).map(|i| i as f32 * 1e-4).collect(),
            forces: (0..frames * 2 * points)
                .map(|i| (i % 7) as f32 * 1e-3)
                .collect(),
            state: vec![[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]; frames],
            load: vec![[0.1, 0.2, 0.3]; frames],
        }
    }

    /// A rollout's own frame rate: 4 frames 0.05 s apart over a period of 0.2 s, 4 per cycle, whatever the
    /// dataset's mean; one frame has none.
    #[test]
    fn a_rollout_knows_its_frames_per_cycle() {
        let mut seq = sequence(0, Split::Train, 3);
        assert!((seq.frames_per_cycle() - 4.0).abs() < 1e-12);
        seq.time = seq.time.iter().map(|t| t * 1.004).collect();
        assert!((seq.frames_per_cycle() - 4.0 / 1.004).abs() < 1e-12);
        seq.time.truncate(1);
        assert!(seq.frames_per_cycle().is_nan());
    }

    /// A recorded CFD rollout mirrored: the outline is the body's shape under the negated gait at every
    /// frame (so the points are renumbered right), the forces still add up to the mirrored net force and
    /// torque, and mirroring twice gives the rollout back.
    #[test]
    fn a_mirrored_rollout_is_the_rollout_of_the_negated_gait() {
        use wriggler_swimmer::{BodyConfig, Gait, Kinematics};
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/larva-small");
        let data = Dataset::open(&dir).unwrap();
        let seq = &data.sequences[0];
        let mirrored = seq.mirrored();
        assert_eq!(mirrored.mirrored(), *seq);
        let entry = data.gait(seq.gait).unwrap();
        let mut negated = entry.params.clone();
        negated.amplitude.iter_mut().for_each(|a| *a = -*a);
        let body: BodyConfig = data
            .manifest
            .solver
            .config()
            .get("body")
            .map(|b| serde_json::from_value(b.clone()).unwrap())
            .unwrap_or_default();
        let kinematics = Kinematics::new(&body).unwrap();
        let n = kinematics.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        let mut shape = kinematics.straight_shape();
        let w = 2 * data.manifest.points as usize;
        let mut worst: f64 = 0.0;
        for (k, &t) in mirrored.time.iter().enumerate() {
            negated.joint_angles(t, kinematics.joint_positions(), &mut angles, &mut rates);
            kinematics.shape_into(&angles, &rates, &mut shape);
            for (p, q) in shape
                .outline
                .iter()
                .zip(mirrored.outline[k * w..(k + 1) * w].chunks(2))
            {
                worst = worst.max((p.x - q[0] as f64).hypot(p.y - q[1] as f64));
            }
        }
        let length = body.length;
        assert!(worst < 1e-5 * length, "outline off by {worst} m");
        for k in 0..mirrored.len() {
            let (mut fx, mut fy, mut tz) = (0.0f64, 0.0f64, 0.0f64);
            for (r, f) in mirrored.outline[k * w..(k + 1) * w]
                .chunks(2)
                .zip(mirrored.forces[k * w..(k + 1) * w].chunks(2))
            {
                let (r, f) = ([r[0] as f64, r[1] as f64], [f[0] as f64, f[1] as f64]);
                fx += f[0];
                fy += f[1];
                tz += r[0] * f[1] - r[1] * f[0];
            }
            let l = mirrored.load[k];
            let scale = seq
                .load
                .iter()
                .map(|l| l[0].hypot(l[1]))
                .fold(0.0, f64::max);
            assert!(
                (fx - l[0]).abs() + (fy - l[1]).abs() < 1e-3 * scale,
                "frame {k}"
            );
            let tscale = seq.load.iter().map(|l| l[2].abs()).fold(0.0, f64::max);
            assert!(
                (tz - l[2]).abs() < 1e-2 * tscale,
                "frame {k}: {tz} vs {}",
                l[2]
            );
        }
    }

    #[test]
    fn a_written_dataset_reads_back_identically() {
        let dir = tempfile::tempdir().unwrap();
        let seqs = vec![sequence(0, Split::Train, 6), sequence(1, Split::Test, 6)];
        write(
            dir.path(),
            &manifest(6, &[Split::Train, Split::Test]),
            &seqs,
        )
        .unwrap();
        let back = Dataset::open(dir.path()).unwrap();
        assert_eq!(back.sequences, seqs);
        assert_eq!(back.split(Split::Test).len(), 1);
        let err = back
            .nonempty_split(Split::Validation)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("validation split is empty") && err.contains("manifest.json"),
            "{err}"
        );
    }

    /// Added gaits continue the indices, keep their origin, enter their split with their frames, and a
    /// failed one is listed without frames; an addition at another frame rate is refused, naming it.
    #[test]
    fn an_extended_dataset_lists_its_additions_with_their_origin() {
        let dir = tempfile::tempdir().unwrap();
        let seqs = vec![sequence(0, Split::Train, 6), sequence(1, Split::Test, 6)];
        write(
            dir.path(),
            &manifest(6, &[Split::Train, Split::Test]),
            &seqs,
        )
        .unwrap();
        let base = Dataset::open(dir.path()).unwrap();
        let entry = |source: &str| GaitEntry {
            index: 99,
            params: GaitParams::larva_default(),
            status: "complete".into(),
            reason: None,
            split: Some(Split::Train),
            rollout_id: Some("r".into()),
            run_id: Some("run".into()),
            frames: 0,
            source: Some(source.into()),
        };
        let failed = GaitEntry {
            status: "failed".into(),
            reason: Some("diverged".into()),
            ..entry("iteration 1, sample 1")
        };
        let (manifest, all) = base
            .extended(vec![
                Addition {
                    entry: entry("iteration 1, proposal"),
                    sequence: Some(sequence(7, Split::Validation, 6)),
                },
                Addition {
                    entry: failed,
                    sequence: None,
                },
            ])
            .unwrap();
        let grown_dir = dir.path().join("grown");
        write_replacing(&grown_dir, &manifest, &all).unwrap();
        let grown = Dataset::open(&grown_dir).unwrap();
        let added = &grown.manifest.gaits[2..];
        assert_eq!((added[0].index, added[1].index), (2, 3));
        assert_eq!(added[0].source.as_deref(), Some("iteration 1, proposal"));
        assert_eq!((added[0].split, added[0].frames), (Some(Split::Train), 5));
        assert_eq!((added[1].split, added[1].frames), (None, 0));
        assert_eq!(added[1].reason.as_deref(), Some("diverged"));
        assert_eq!(grown.split(Split::Train).len(), 2);
        assert_eq!(grown.sequences[2].gait, 2);
        // The base's own gaits carry no origin and serialise as before.
        assert!(
            !serde_json::to_string(&base.manifest)
                .unwrap()
                .contains("source")
        );

        let mut slow = sequence(0, Split::Train, 6);
        for t in &mut slow.time {
            *t *= 2.0;
        }
        let err = base
            .extended(vec![Addition {
                entry: entry("iteration 2, proposal"),
                sequence: Some(slow),
            }])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("iteration 2, proposal") && err.contains("frames per cycle"),
            "{err}"
        );
    }

    #[test]
    fn bad_datasets_are_refused_naming_the_file_and_place() {
        let dir = tempfile::tempdir().unwrap();
        // Point count in the manifest differs from the data.
        write(
            dir.path(),
            &manifest(6, &[Split::Train]),
            &[sequence(0, Split::Train, 6)],
        )
        .unwrap();
        let path = dir.path().join(MANIFEST);
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("\"points\": 6", "\"points\": 5");
        std::fs::write(&path, text).unwrap();
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("frames.parquet")
                && err.contains("6 points per frame, the manifest says 5"),
            "{err}"
        );

        // NaN in the forces.
        let mut bad = sequence(0, Split::Train, 6);
        bad.forces[13] = f32::NAN;
        write(dir.path(), &manifest(6, &[Split::Train]), &[bad]).unwrap();
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("gait 0 frame 1") && err.contains("`forces` point 0"),
            "{err}"
        );

        // No training gait.
        write(
            dir.path(),
            &manifest(6, &[Split::Test]),
            &[sequence(0, Split::Test, 6)],
        )
        .unwrap();
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains("training split is empty"), "{err}");

        // Another format version.
        let mut m = manifest(6, &[Split::Train]);
        m.version = FORMAT_VERSION + 1;
        write(dir.path(), &m, &[sequence(0, Split::Train, 6)]).unwrap();
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("version") && err.contains("regenerate"),
            "{err}"
        );
    }

    #[test]
    fn frames_without_a_force_per_outline_point_are_refused() {
        let frame = |forces: usize| Frame {
            outline: vec![[0.0, 0.0]; 4],
            forces: vec![[0.0, 0.0]; forces],
            ..Frame::default()
        };
        let err =
            sequence_from_frames(0, Split::Train, 0.2, 0.0, &[frame(4), frame(0)]).unwrap_err();
        assert!(
            err.contains("frame 1") && err.contains("4 outline points and 0 forces"),
            "{err}"
        );
    }
}
