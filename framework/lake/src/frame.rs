//! The unit of recording: one instant of a rollout, periodic snapshots of 2D fields, and
//! the trait solvers hand both to.

use crate::error::Result;

/// One recorded instant of a rollout.
#[derive(Clone, Debug, Default)]
pub struct Frame {
    /// Simulation time (s).
    pub time: f64,
    /// Centre of mass, x (m).
    pub x: f64,
    /// Centre of mass, y (m).
    pub y: f64,
    /// Centre-of-mass velocity, x (m/s).
    pub vx: f64,
    /// Centre-of-mass velocity, y (m/s).
    pub vy: f64,
    /// Body heading (rad).
    pub heading: f64,
    /// Rate of change of the heading (rad/s).
    pub heading_rate: f64,
    /// Joint angles (rad), head to tail.
    pub joint_angles: Vec<f64>,
    /// Body outline in world coordinates (m), normally 400 points, as a closed loop.
    pub outline: Vec<[f64; 2]>,
    /// Hydrodynamic force on each outline point, world frame (N per unit depth).
    /// Either empty (the solver computes none) or as long as `outline`.
    pub forces: Vec<[f64; 2]>,
    /// Net hydrodynamic force on the body (N per unit depth).
    pub net_force: [f64; 2],
    /// Hydrodynamic torque about the centre of mass (N m per unit depth).
    pub torque: f64,
}

impl Frame {
    /// Magnitude of the centre-of-mass velocity (m/s).
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }
}

/// A snapshot of a 2D scalar field on a uniform grid, e.g. the fluid's vorticity.
#[derive(Clone, Debug, Default)]
pub struct FieldSnapshot {
    /// Simulation time (s).
    pub time: f64,
    /// What the field is, e.g. `"vorticity"`.
    pub name: String,
    /// Unit of the values, e.g. `"1/s"`.
    pub unit: String,
    /// World position (m) of sample (0, 0).
    pub origin: [f64; 2],
    /// Distance between neighbouring samples (m), the same in x and y.
    pub spacing: f64,
    /// Samples per row (along x).
    pub width: usize,
    /// Number of rows (along y).
    pub height: usize,
    /// Values, row-major with row 0 at the lowest y: sample (i, j) at world position
    /// `origin + spacing * (i, j)` is `data[j * width + i]`. Length `width * height`.
    pub data: Vec<f32>,
}

/// Receives the frames of a rollout as the solver produces them.
pub trait FrameSink {
    /// Records one frame; frames arrive in time order.
    fn record(&mut self, frame: &Frame) -> Result<()>;

    /// Records a field snapshot; sinks that keep no fields ignore it.
    fn record_field(&mut self, field: &FieldSnapshot) -> Result<()> {
        let _ = field;
        Ok(())
    }
}

/// Drops every frame: for running a solver without the lake (timings, RL episodes).
pub struct DiscardFrames;

impl FrameSink for DiscardFrames {
    fn record(&mut self, _frame: &Frame) -> Result<()> {
        Ok(())
    }
}

/// Collects frames in memory; for tests and for callers that post-process a rollout.
impl FrameSink for Vec<Frame> {
    fn record(&mut self, frame: &Frame) -> Result<()> {
        self.push(frame.clone());
        Ok(())
    }
}
