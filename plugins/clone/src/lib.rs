//! The CFD clone: neural networks that predict the force on every outline point from the outline, trained
//! on CFD datasets, used by `solver/surrogate` in place of the CFD.
//!
//! - [`norm`]: input and output normalisation (training split only, stored with the model).
//! - [`model`]: the LSTM, Elman RNN and residual networks.
//! - [`loss`]: MSE + cosine-similarity loss on the per-point forces, plus the net-load term.
//! - [`train`]: minibatches of sequences, truncated backpropagation through time, early stopping, metrics.
//! - [`checkpoint`]: saving, checked loading, and frame-by-frame inference ([`checkpoint::SteppedClone`]).
//! - [`native`]: the networks' single-frame forward pass in plain Rust, which frame-by-frame inference uses
//!   on the CPU.
//! - [`plugins`]: `model/lstm`, `model/rnn`, `model/resnet`.
//! - [`report`]: `analysis/clone-report`, test metrics and loss curves of trained clones.

pub mod checkpoint;
pub mod loss;
pub mod model;
pub mod native;
pub mod norm;
pub mod plugins;
pub mod report;
pub mod train;

mod tables;

pub use checkpoint::{CheckpointMeta, LoadedModel, load};
pub use model::{Architecture, ForceNet};
pub use plugins::{LstmPlugin, ResnetPlugin, RnnPlugin};
pub use train::{Metrics, TrainConfig};

#[cfg(test)]
mod tests;
