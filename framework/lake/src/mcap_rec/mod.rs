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

//!
//! The module's parts: [`messages`] (the JSON messages and their schemas), [`scene`] (the Foxglove
//! presentation: scene and grid messages), [`writer`] (the recorder, generic over its sink, and the
//! rewriting of a killed recording) and [`reader`] (the streaming reader and frame assembly).

pub mod messages;
pub mod reader;
pub mod scene;
pub mod writer;

pub use messages::*;
pub use reader::*;
pub use scene::*;
pub use writer::*;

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
