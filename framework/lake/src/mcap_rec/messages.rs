//! The JSON messages of the state, joints and surface channels, and their JSON Schemas.

use serde::{Deserialize, Serialize};

use crate::frame::Frame;

/// A message on [`TOPIC_STATE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Centre of mass, x (m).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub x: f64,
    /// Centre of mass, y (m).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub y: f64,
    /// Centre-of-mass velocity, x (m/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub vx: f64,
    /// Centre-of-mass velocity, y (m/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub vy: f64,
    /// Heading (rad).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub heading: f64,
    /// Heading rate (rad/s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub heading_rate: f64,
    /// Net hydrodynamic force (N per unit depth).
    #[serde(deserialize_with = "nan_if_null::pair")]
    pub net_force: [f64; 2],
    /// Hydrodynamic torque about the centre of mass (N m per unit depth).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub torque: f64,
}

impl StateMessage {
    /// The state part of a frame.
    pub fn from_frame(frame: &Frame) -> Self {
        StateMessage {
            time: frame.time,
            x: frame.x,
            y: frame.y,
            vx: frame.vx,
            vy: frame.vy,
            heading: frame.heading,
            heading_rate: frame.heading_rate,
            net_force: frame.net_force,
            torque: frame.torque,
        }
    }

    /// The frame this state belongs to, given its per-point parts (the inverse of [`StateMessage::from_frame`]
    /// with the joints and surface messages).
    pub fn into_frame(
        self,
        joint_angles: Vec<f64>,
        outline: Vec<[f64; 2]>,
        forces: Vec<[f64; 2]>,
    ) -> Frame {
        Frame {
            time: self.time,
            x: self.x,
            y: self.y,
            vx: self.vx,
            vy: self.vy,
            heading: self.heading,
            heading_rate: self.heading_rate,
            joint_angles,
            outline,
            forces,
            net_force: self.net_force,
            torque: self.torque,
        }
    }

    /// Magnitude of the centre-of-mass velocity (m/s).
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }
}

/// A message on [`TOPIC_JOINTS`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointsMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Joint angles (rad), head to tail.
    #[serde(deserialize_with = "nan_if_null::list")]
    pub angles: Vec<f64>,
}

/// A message on [`TOPIC_SURFACE`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurfaceMessage {
    /// Simulation time (s).
    #[serde(deserialize_with = "nan_if_null::scalar")]
    pub time: f64,
    /// Outline points, world frame (m).
    #[serde(deserialize_with = "nan_if_null::pairs")]
    pub points: Vec<[f64; 2]>,
    /// Force on each outline point, world frame (N per unit depth); empty if not computed.
    #[serde(deserialize_with = "nan_if_null::pairs")]
    pub forces: Vec<[f64; 2]>,
}

/// serde_json writes non-finite floats as `null`; these read such nulls back as NaN.
mod nan_if_null {
    use serde::{Deserialize, Deserializer};

    fn v(x: Option<f64>) -> f64 {
        x.unwrap_or(f64::NAN)
    }

    pub fn scalar<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Option::<f64>::deserialize(d).map(v)
    }

    pub fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
        <[Option<f64>; 2]>::deserialize(d).map(|[a, b]| [v(a), v(b)])
    }

    pub fn list<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Option<f64>>::deserialize(d).map(|xs| xs.into_iter().map(v).collect())
    }

    pub fn pairs<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
        Vec::<[Option<f64>; 2]>::deserialize(d)
            .map(|xs| xs.into_iter().map(|[a, b]| [v(a), v(b)]).collect())
    }
}

fn number(description: &str) -> serde_json::Value {
    serde_json::json!({"type": ["number", "null"], "description": description})
}

fn vec2(description: &str) -> serde_json::Value {
    serde_json::json!({
        "type": "array", "description": description, "minItems": 2, "maxItems": 2,
        "items": {"type": ["number", "null"]}
    })
}

/// JSON Schema of [`StateMessage`].
pub fn state_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerState",
        "description": "Centre-of-mass state of the swimmer; null stands for a non-finite number",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "x": number("centre of mass x (m)"),
            "y": number("centre of mass y (m)"),
            "vx": number("centre of mass velocity x (m/s)"),
            "vy": number("centre of mass velocity y (m/s)"),
            "heading": number("heading (rad)"),
            "heading_rate": number("heading rate (rad/s)"),
            "net_force": vec2("net hydrodynamic force [fx, fy] (N per unit depth)"),
            "torque": number("hydrodynamic torque about the centre of mass (N m per unit depth)"),
        },
        "required": ["time", "x", "y", "vx", "vy", "heading", "heading_rate", "net_force", "torque"],
    })
}

/// JSON Schema of [`JointsMessage`].
pub fn joints_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerJoints",
        "description": "Joint angles of the swimmer, head to tail",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "angles": {"type": "array", "items": {"type": ["number", "null"]}, "description": "joint angles (rad)"},
        },
        "required": ["time", "angles"],
    })
}

/// JSON Schema of [`SurfaceMessage`].
pub fn surface_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "wriggler.SwimmerSurface",
        "description": "Outline of the swimmer and the hydrodynamic force on each outline point",
        "type": "object",
        "properties": {
            "time": number("simulation time (s)"),
            "points": {"type": "array", "items": vec2("outline point [x, y], world frame (m)")},
            "forces": {"type": "array", "items": vec2("force [fx, fy] on the point, world frame (N per unit depth)")},
        },
        "required": ["time", "points", "forces"],
    })
}

/// Frame time (s) as MCAP nanoseconds; negative or non-finite times clamp to 0.
pub fn time_ns(time: f64) -> u64 {
    if time.is_finite() && time > 0.0 {
        (time * 1e9).round() as u64
    } else {
        0
    }
}

pub(crate) fn to_json<T: Serialize>(message: &T) -> Vec<u8> {
    // Plain structs of floats and float lists: serde_json cannot fail on them.
    serde_json::to_vec(message).expect("message structs always serialise")
}
