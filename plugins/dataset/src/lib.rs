//! `dataset/*` plugins: force datasets for the CFD clone.
//!
//! - [`sampling`]: gaits around a centre gait (Latin hypercube or grid, relative ranges, seeded).
//! - [`split`]: train / validation / test by whole gaits, reproducible.
//! - [`store`]: the dataset folder (`manifest.json` + `frames.parquet`), writing and checked loading.
//! - [`sweep`]: `dataset/cfd-sweep`, which runs the sampled gaits through any solver in parallel and assembles
//!   the dataset.

pub mod sampling;
pub mod split;
pub mod store;
pub mod sweep;

pub use sampling::{Method, SamplingConfig};
pub use split::{Split, SplitConfig};
pub use store::{Dataset, DatasetError, Manifest, Sequence};
pub use sweep::{CfdSweep, CfdSweepConfig};
