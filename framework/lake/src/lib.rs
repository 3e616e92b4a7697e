//! The wriggler data lake: every rollout as an MCAP recording (for Foxglove and exact
//! analysis) plus hive-partitioned Parquet tables, and polars SQL over those tables.
//!
//! - [`layout`]: where files go, and atomic JSON / Parquet writes.
//! - [`lock`]: one process per run ([`Lake::lock_run`]).
//! - [`frame`]: what a solver records each instant, and field snapshots.
//! - [`mcap_rec`]: the MCAP channels, writer and streaming reader.
//! - [`table`]: the frames and rollouts table columns.
//! - [`rollout`]: recording a rollout end to end, and recovering killed ones.
//! - [`record`]: the records of runs and steps (`run.json`, `steps/<step>.json`).
//! - [`query`]: the registry of tables and views ([`register_table!`], [`register_view!`]), SQL over them and
//!   text rendering of results.
//!
//! # Commit protocol
//!
//! Every file is written under a temporary name and renamed into place, so a file the lake names is whole.
//! What a kill can leave between the renames, and what the next run of the same run does with it:
//!
//! | written so far | left by a kill | next run |
//! | --- | --- | --- |
//! | `mcap/.../<rollout>.mcap.partial` | a recording without summary | [`recover_partial_rollouts`]: rewritten up to its last chunk, tables written, status `interrupted` |
//! | `<rollout>.mcap`, maybe its `frames` file | a recording without its `rollouts` row | its tables written from the recording, status `interrupted` |
//! | the rollout's `rollouts` row | a complete rollout without its cache entry | [`find_complete_rollout`]: adopted, the cache entry written, not simulated again |
//! | a step's outputs, record and cache entry | an attempt still `running` in `run.json` | the attempt closed as `interrupted` (a `runs` row says so), completed steps served from the cache |
//! | the attempt's `steps` rows, then its `runs` row | `run.json` still `running` | the `runs` row is the truth: `run.json` follows it (a complete run is then served whole) |
//! | `run.json` closed | nothing | served from the cache |
//!
//! A run's writer holds [`Lake::lock_run`] throughout, so no second process interleaves with this.

pub mod frame;
pub mod layout;
pub mod lock;
pub mod mcap_rec;
pub mod query;
pub mod record;
pub mod rollout;
pub mod table;

mod error;

#[cfg(test)]
mod tests;

pub use error::{LakeError, Result};
pub use frame::{DiscardFrames, FieldSnapshot, Frame, FrameSink};
pub use layout::Lake;
pub use lock::{RunLock, host_name};
pub use query::{
    OutputFormat, RELATIVE_ERROR, TableDoc, TableInfo, View, f64_column, format_error,
    format_frame, list_tables, scan_table, sql, str_column, tables, views,
};
pub use record::{RunPart, ShardSource};
pub use rollout::{
    CompleteRollout, RolloutMeta, RolloutStatus, RolloutSummary, RolloutWriter, RunStatus,
    find_complete_rollout, recover_partial_rollouts, remove_stale_temporaries,
};
pub use table::BatchBuilder;

#[doc(hidden)]
pub use inventory;

/// Re-exported so users of the lake build batches and read results with the same versions.
pub use arrow;
/// Re-exported so users of the lake build batches and read results with the same versions.
pub use polars;
