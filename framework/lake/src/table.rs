//! Column layouts of the tables the lake itself holds (frames, rollouts, runs, steps), as Arrow batches.
//!
//! `run` and `shard` are never columns: they come from the hive partition folders.

use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use arrow::error::ArrowError;
use arrow::record_batch::RecordBatch;

use crate::frame::Frame;
use crate::mcap_rec::StateMessage;
use crate::rollout::{RolloutMeta, RolloutSummary};

/// Table of every recorded frame: one row per frame.
pub const FRAMES: &str = "frames";
/// Table of every rollout: one row per rollout, whatever its status.
pub const ROLLOUTS: &str = "rollouts";

/// One row of the frames table: a frame's index and its rigid-body state (the state message it is recorded
/// as, so that a killed rollout's rows are recovered from its recording unchanged).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    /// Frame index within the rollout, from 0.
    pub frame: u64,
    /// Time, pose, velocities and net load.
    pub state: StateMessage,
}

impl FrameRow {
    /// The row for frame number `frame`.
    pub fn from_frame(frame: u64, f: &Frame) -> Self {
        Self::from_state(frame, StateMessage::from_frame(f))
    }

    /// The row for a recorded state message (used when recovering a killed rollout).
    pub fn from_state(frame: u64, state: StateMessage) -> Self {
        FrameRow { frame, state }
    }
}

fn f64_field(name: &str) -> Field {
    Field::new(name, DataType::Float64, false)
}

/// Columns of the frames table.
pub fn frames_schema() -> SchemaRef {
    let mut fields = vec![
        Field::new("rollout_id", DataType::Utf8, false),
        Field::new("frame", DataType::UInt64, false),
    ];
    fields.extend(
        [
            "time",
            "x",
            "y",
            "vx",
            "vy",
            "heading",
            "heading_rate",
            "speed",
            "fx",
            "fy",
            "torque",
        ]
        .map(f64_field),
    );
    Arc::new(Schema::new(fields))
}

/// The frames table rows of one rollout.
pub fn frames_batch(rollout_id: &str, rows: &[FrameRow]) -> Result<RecordBatch, ArrowError> {
    let col = |get: fn(&StateMessage) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(
            rows.iter().map(|r| get(&r.state)),
        ))
    };
    RecordBatch::try_new(
        frames_schema(),
        vec![
            Arc::new(StringArray::from_iter_values(std::iter::repeat_n(
                rollout_id,
                rows.len(),
            ))),
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.frame))),
            col(|r| r.time),
            col(|r| r.x),
            col(|r| r.y),
            col(|r| r.vx),
            col(|r| r.vy),
            col(|r| r.heading),
            col(|r| r.heading_rate),
            col(StateMessage::speed),
            col(|s| s.net_force[0]),
            col(|s| s.net_force[1]),
            col(|s| s.torque),
        ],
    )
}

/// Names of the gait parameter columns, `p01`..`p12`, in paper order.
pub fn gait_columns() -> [String; 12] {
    std::array::from_fn(|i| format!("p{:02}", i + 1))
}

/// Columns of the rollouts table.
pub fn rollouts_schema() -> SchemaRef {
    let text = |name: &str| Field::new(name, DataType::Utf8, false);
    let mut fields = vec![
        text("rollout_id"),
        text("step_id"),
        text("solver"),
        text("status"),
        Field::new("reason", DataType::Utf8, true),
        text("config_hash"),
    ];
    fields.extend(gait_columns().iter().map(|n| f64_field(n)));
    fields.push(f64_field("cycles"));
    fields.push(Field::new("frames", DataType::UInt64, false));
    fields.extend(
        [
            "duration",
            "displacement",
            "dx",
            "dy",
            "heading_change",
            "mean_speed",
            "wall_seconds",
        ]
        .map(f64_field),
    );
    fields.push(text("started_at"));
    fields.push(text("mcap"));
    fields.push(Field::new("solver_setup", DataType::Utf8, true));
    Arc::new(Schema::new(fields))
}

/// The rollouts table row of one rollout; `mcap` is the recording's path relative to the
/// lake root.
pub fn rollouts_batch(
    meta: &RolloutMeta,
    summary: &RolloutSummary,
    mcap: &str,
) -> Result<RecordBatch, ArrowError> {
    let text = |s: &str| -> ArrayRef { Arc::new(StringArray::from(vec![s])) };
    let num = |v: f64| -> ArrayRef { Arc::new(Float64Array::from(vec![v])) };
    let mut columns = vec![
        text(&summary.rollout_id),
        text(&meta.step_id),
        text(&meta.solver),
        text(&summary.status),
        Arc::new(StringArray::from(vec![summary.reason.as_deref()])) as ArrayRef,
        text(&meta.config_hash),
    ];
    columns.extend(meta.gait.iter().map(|p| num(*p)));
    columns.push(num(meta.cycles));
    columns.push(Arc::new(UInt64Array::from(vec![summary.frames])));
    columns.extend(
        [
            summary.duration,
            summary.displacement,
            summary.dx,
            summary.dy,
            summary.heading_change,
            summary.mean_speed,
            summary.wall_seconds,
        ]
        .map(num),
    );
    columns.push(text(&crate::rollout::format_time(&meta.started_at)));
    columns.push(text(mcap));
    columns.push(Arc::new(StringArray::from(vec![summary.solver_setup.as_deref()])) as ArrayRef);
    RecordBatch::try_new(rollouts_schema(), columns)
}

/// Columns of the runs table: one row per attempt at a run. `overrides` are the overrides as typed (a
/// multirun's sweeps whole, the same in each of its runs), `assignments` this run's own sweep values
/// (`steps.<step>.config.<path>=value`, the full path, separated by spaces; empty outside a sweep), which
/// tell the runs of one sweep apart.
pub fn runs_schema() -> SchemaRef {
    let text = |name: &str| Field::new(name, DataType::Utf8, false);
    Arc::new(Schema::new(vec![
        text("name"),
        text("pipeline"),
        text("config_hash"),
        text("git_revision"),
        Field::new("seed", DataType::UInt64, false),
        text("status"),
        Field::new("attempt", DataType::UInt64, false),
        text("started_at"),
        text("finished_at"),
        text("overrides"),
        text("assignments"),
    ]))
}

/// Columns of the steps table: one row per step of an attempt (`error` is null for a step that did not fail).
pub fn steps_schema() -> SchemaRef {
    let text = |name: &str| Field::new(name, DataType::Utf8, false);
    Arc::new(Schema::new(vec![
        text("step_id"),
        text("plugin"),
        text("step_hash"),
        Field::new("seed", DataType::UInt64, false),
        text("status"),
        Field::new("cached", DataType::Boolean, false),
        text("source_run"),
        Field::new("error", DataType::Utf8, true),
        text("started_at"),
        text("finished_at"),
        Field::new("wall_seconds", DataType::Float64, false),
        Field::new("attempt", DataType::UInt64, false),
    ]))
}

/// Builds a batch column by column, for plugins that write their own tables (`optimiser`, `episodes`,
/// `validation`, ...).
#[derive(Default)]
pub struct BatchBuilder {
    fields: Vec<Field>,
    columns: Vec<ArrayRef>,
}

impl BatchBuilder {
    /// An empty batch.
    pub fn new() -> Self {
        Self::default()
    }

    /// A nullable text column.
    pub fn text<S: AsRef<str>>(
        mut self,
        name: &str,
        values: impl IntoIterator<Item = Option<S>>,
    ) -> Self {
        let values: Vec<Option<String>> = values
            .into_iter()
            .map(|v| v.map(|s| s.as_ref().to_string()))
            .collect();
        self.fields.push(Field::new(name, DataType::Utf8, true));
        self.columns.push(Arc::new(StringArray::from(values)));
        self
    }

    /// A text column without nulls.
    pub fn text_required<S: AsRef<str>>(
        mut self,
        name: &str,
        values: impl IntoIterator<Item = S>,
    ) -> Self {
        let values: Vec<String> = values.into_iter().map(|s| s.as_ref().to_string()).collect();
        self.fields.push(Field::new(name, DataType::Utf8, false));
        self.columns.push(Arc::new(StringArray::from(values)));
        self
    }

    /// A float column without nulls.
    pub fn float_required(mut self, name: &str, values: impl IntoIterator<Item = f64>) -> Self {
        self.fields.push(Field::new(name, DataType::Float64, false));
        self.columns
            .push(Arc::new(Float64Array::from_iter_values(values)));
        self
    }

    /// A nullable float column.
    pub fn float(mut self, name: &str, values: impl IntoIterator<Item = Option<f64>>) -> Self {
        self.fields.push(Field::new(name, DataType::Float64, true));
        self.columns.push(Arc::new(Float64Array::from_iter(values)));
        self
    }

    /// A signed integer column without nulls.
    pub fn int(mut self, name: &str, values: impl IntoIterator<Item = i64>) -> Self {
        self.fields.push(Field::new(name, DataType::Int64, false));
        self.columns
            .push(Arc::new(arrow::array::Int64Array::from_iter_values(values)));
        self
    }

    /// An unsigned integer column.
    pub fn uint(mut self, name: &str, values: impl IntoIterator<Item = u64>) -> Self {
        self.fields.push(Field::new(name, DataType::UInt64, false));
        self.columns
            .push(Arc::new(UInt64Array::from_iter_values(values)));
        self
    }

    /// A boolean column.
    pub fn boolean(mut self, name: &str, values: impl IntoIterator<Item = bool>) -> Self {
        self.fields.push(Field::new(name, DataType::Boolean, false));
        self.columns.push(Arc::new(arrow::array::BooleanArray::from(
            values.into_iter().collect::<Vec<_>>(),
        )));
        self
    }

    /// A nullable boolean column.
    pub fn boolean_nullable(
        mut self,
        name: &str,
        values: impl IntoIterator<Item = Option<bool>>,
    ) -> Self {
        self.fields.push(Field::new(name, DataType::Boolean, true));
        self.columns.push(Arc::new(arrow::array::BooleanArray::from(
            values.into_iter().collect::<Vec<_>>(),
        )));
        self
    }

    /// The batch; errors if the columns differ in length.
    pub fn build(self) -> Result<RecordBatch, ArrowError> {
        RecordBatch::try_new(Arc::new(Schema::new(self.fields)), self.columns)
    }
}
