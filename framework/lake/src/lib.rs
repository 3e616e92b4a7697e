//! The wriggler data lake: every rollout as an MCAP recording (for Foxglove and exact
//! analysis) plus hive-partitioned Parquet tables, and polars SQL over those tables.
//!
//! - [`layout`]: where files go, and atomic JSON / Parquet writes.
//! - [`frame`]: what a solver records each instant, and field snapshots.
//! - [`mcap_rec`]: the MCAP channels, writer and streaming reader.
//! - [`table`]: the frames and rollouts table columns.
//! - [`rollout`]: recording a rollout end to end, and recovering killed ones.
//! - [`query`]: SQL over the tables and text rendering of results.

pub mod frame;
pub mod layout;
pub mod mcap_rec;
pub mod query;
pub mod rollout;
pub mod table;

mod error;

#[cfg(test)]
mod tests;

pub use error::{LakeError, Result};
pub use frame::{DiscardFrames, FieldSnapshot, Frame, FrameSink};
pub use layout::Lake;
pub use query::{
    OutputFormat, RELATIVE_ERROR, TABLES, TableInfo, VIEWS, View, f64_column, format_error,
    format_frame, list_tables, scan_table, sql, str_column,
};
pub use rollout::{
    RolloutMeta, RolloutStatus, RolloutSummary, RolloutWriter, recover_partial_rollouts,
};
pub use table::BatchBuilder;

/// Re-exported so users of the lake build batches and read results with the same versions.
pub use arrow;
/// Re-exported so users of the lake build batches and read results with the same versions.
pub use polars;
