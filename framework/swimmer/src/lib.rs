//! The swimmer shared by every solver: larva geometry, the 12-parameter gait, zero-momentum deformation
//! kinematics and the rigid-body equations of the free-swimming body.
//!
//! The pieces fit together as follows. A [`Gait`] gives joint angles over time; [`Kinematics`] turns them into a
//! [`Shape`] (outline, deformation velocities, mass and moment of inertia) in a frame attached to the head
//! segment and centred on the centre of mass; a solver computes the hydrodynamic force and torque on that shape
//! and [`RigidState::advance`] moves the frame through the world. Because the deformation velocity carries no
//! net linear or angular momentum, a body in vacuum keeps its centre of mass fixed and only turns through the
//! frame spin of the deformation, whatever the solver.

pub mod body;
mod error;
pub mod gait;
pub mod intersect;
pub mod kinematics;
pub mod loads;
pub mod rigid;

pub use body::{BodyConfig, WidthProfile};
pub use error::SwimmerError;
pub use gait::{ControlledGait, Gait, GaitParams, ScheduledGait};
pub use intersect::{check_gait, self_intersection};
pub use kinematics::{Kinematics, Shape};
pub use nalgebra::Vector2;
pub use rigid::RigidState;

/// Number of material points on the body outline handed to solvers and recorded in the lake (the paper's 400
/// sampled surface points).
pub const OUTLINE_POINTS: usize = 400;

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, SwimmerError>;
