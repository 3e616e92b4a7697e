//! Multi-fidelity search: the clone proposes, the CFD decides, and the clone learns where the search goes.
//!
//! - [`region`]: the trust radius and its update, the acceptance rule, the seeded samples around a proposal.
//! - [`refine`]: the CFD rollouts of an iteration appended to the clone's dataset with their origin, and the
//!   clone fine-tuned from its last checkpoint on the grown dataset.
//! - [`trust_region`]: `optimiser/trust-region`, the loop, with its lake records and its resume.
//! - [`resolution`]: `analysis/resolution-gain`, optimised gaits run again at finer CFD resolutions.

pub mod refine;
pub mod region;
pub mod resolution;
pub mod trust_region;

mod tables;

pub use resolution::ResolutionGain;
pub use trust_region::TrustRegionPlugin;
