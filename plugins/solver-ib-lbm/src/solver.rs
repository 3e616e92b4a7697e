//! `solver/ib-lbm`: the free-swimming larva in the IB-LBM, as a [`Solver`].
//!
//! Users give physical or nondimensional inputs (body, fluid viscosity or Reynolds number, cells per body
//! length, domain size in body lengths, the largest lattice speed); [`derive_lattice`] turns them into a
//! lattice, time step and relaxation time for the gait about to run, and refuses set-ups outside the stable
//! range before a time step runs.

use crate::flow::{Body, Flow, FlowError, Follow, Motion, Swimmer, cylinder, on_pool};
use crate::ib::IbConfig;
use crate::lattice::{Edge, Edges, Lattice, LatticeError, Rates, Storage};
use crate::units::{LatticeReport, SOUND_SPEED, Units};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_lake::{FieldSnapshot, Frame, FrameSink};
use wriggler_plugin::{
    ConfigIssue, Solver, SolverError, SolverPlugin, StartPose, body_frame, register_solver,
};
use wriggler_swimmer::{BodyConfig, Gait, GaitParams, Kinematics, RigidState, Vector2};

/// `solver/ib-lbm`.
pub struct IbLbmPlugin;

/// The fluid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FluidConfig {
    /// Kinematic viscosity (m^2/s). Default 1e-6 (water at 20 C). Leave unset when giving `reynolds`.
    pub viscosity: Option<f64>,
    /// Frequency Reynolds number Re_f = L^2 f / nu of the gait (L body length, f gait frequency): sets the
    /// viscosity from the body and gait instead of `viscosity`.
    pub reynolds: Option<f64>,
    /// Density (kg/m^3). Default 1000.
    pub density: f64,
    /// Gravity (m/s^2) acting on the body's weight minus buoyancy. Default [0, 0].
    pub gravity: [f64; 2],
}

impl Default for FluidConfig {
    fn default() -> Self {
        Self {
            viscosity: None,
            reynolds: None,
            density: 1000.0,
            gravity: [0.0, 0.0],
        }
    }
}

/// Water at 20 C (m^2/s).
pub const WATER_VISCOSITY: f64 = 1e-6;

/// What surrounds the swimmer's domain.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Boundary {
    /// Open water: pressure outlets on all four sides.
    #[default]
    Outflow,
    /// Periodic in both directions (conserves momentum exactly).
    Periodic,
    /// A closed box of no-slip walls.
    Wall,
    /// A closed box of free-slip (symmetry) walls: nothing flows through them and they exert no shear.
    FreeSlip,
}

/// The lattice around the swimmer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    /// Lattice cells per body length. Default 64.
    pub cells_per_length: u32,
    /// Domain size [along x, along y] in body lengths. Default [5, 4].
    pub domain: [f64; 2],
    /// Domain edges. Default `outflow`.
    pub boundary: Boundary,
    /// Shift the flow field by whole cells to keep the swimmer in the middle. Default true.
    pub follow: bool,
    /// A patch [along x, along y] of this many body lengths around the swimmer at `cells_per_length`, the
    /// rest of `domain` at half that (grid refinement by 2, [`crate::lattice::refinement`]). Default none:
    /// the whole domain at `cells_per_length`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined_patch: Option<[f64; 2]>,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            cells_per_length: 64,
            domain: [5.0, 4.0],
            boundary: Boundary::Outflow,
            follow: true,
            refined_patch: None,
        }
    }
}

/// The time step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TimeConfig {
    /// The time step makes the gait's peak surface speed (plus one body length per cycle of swimming) this
    /// many lattice units per step (Mach = value x sqrt 3). Default 0.05.
    pub max_lattice_speed: f64,
    /// Fix the time steps per cycle instead (the lattice speed then follows and is checked).
    pub steps_per_cycle: Option<u32>,
}

impl Default for TimeConfig {
    fn default() -> Self {
        Self {
            max_lattice_speed: 0.05,
            steps_per_cycle: None,
        }
    }
}

/// The collision operator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum CollisionModel {
    /// Two relaxation times.
    #[default]
    Trt,
    /// Single relaxation time.
    Bgk,
}

/// Collision and population-storage settings (of the solver, the scenes and the validation cases).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CollisionConfig {
    /// `trt` (default) or `bgk`.
    pub model: CollisionModel,
    /// TRT magic parameter Lambda. Default 3/16 (exact halfway walls for Poiseuille flow; 1/4 is the most
    /// stable).
    pub magic: f64,
    /// How the populations are kept between steps: `f64` (default) or `f32` (shifted by the lattice
    /// weights, half the memory traffic; the collision computes in f64 either way; errors against f64 in the
    /// README).
    #[serde(skip_serializing_if = "Storage::is_f64")]
    pub populations: Storage,
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self {
            model: CollisionModel::Trt,
            magic: 3.0 / 16.0,
            populations: Storage::F64,
        }
    }
}

impl CollisionConfig {
    /// The relaxation rates for relaxation time `tau`.
    pub fn rates(&self, tau: f64) -> Rates {
        match self.model {
            CollisionModel::Trt => Rates::trt(tau, self.magic),
            CollisionModel::Bgk => Rates::bgk(tau),
        }
    }

    /// A lattice of `nx` x `ny` nodes at rest with these rates at relaxation time `tau` and this storage.
    pub fn lattice(
        &self,
        nx: usize,
        ny: usize,
        edges: Edges,
        tau: f64,
    ) -> Result<Lattice, LatticeError> {
        Lattice::with_storage(nx, ny, edges, self.rates(tau), self.populations)
    }

    /// A short name for reports: `trt(magic=0.1875)` or `bgk`, with `+f32` for f32 populations.
    pub fn label(&self) -> String {
        let storage = match self.populations {
            Storage::F64 => "",
            Storage::F32 => "+f32",
        };
        match self.model {
            CollisionModel::Trt => format!("trt(magic={}){storage}", self.magic),
            CollisionModel::Bgk => format!("bgk{storage}"),
        }
    }

    /// Range check.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if !(self.magic.is_finite() && self.magic > 0.0 && self.magic <= 1.0) {
            return Err(ConfigIssue::at(
                "magic",
                format!("must be in (0, 1], got {}", self.magic),
            ));
        }
        Ok(())
    }
}

/// What goes to the lake.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Frames (outline, forces, state) per gait cycle, the k-th at the time step nearest to k / n cycles (so
    /// every whole cycle ends on a frame). Default 50.
    pub frames_per_cycle: u32,
    /// Vorticity snapshots per gait cycle, 0 for none, placed the same way. Default 10.
    pub vorticity_per_cycle: u32,
    /// Keep every n-th lattice node of the vorticity field in x and y. Default 2.
    pub vorticity_stride: u32,
    /// What a frame's forces are: `interval-mean` (default), the mean over the time steps since the previous
    /// frame, so that the recorded loads integrate to the body's momentum at the frame rate (the force of
    /// single steps fluctuates step to step as markers cross lattice cells, and sampling it every few hundred
    /// steps aliases); or `instant`, the last step's.
    pub forces: ForceRecording,
}

/// What a frame's forces are (see [`RecordConfig::forces`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ForceRecording {
    /// Mean over the steps since the previous frame.
    IntervalMean,
    /// The last step's.
    Instant,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            frames_per_cycle: 50,
            vorticity_per_cycle: 10,
            vorticity_stride: 2,
            forces: ForceRecording::IntervalMean,
        }
    }
}

/// How an obstacle moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum ObstacleMotion {
    /// Held in place.
    Fixed,
    /// Moved at a constant velocity (m/s).
    Towed {
        /// Velocity (m/s).
        velocity: [f64; 2],
    },
    /// Free under the fluid force and gravity.
    Free {
        /// Density of the solid (kg/m^3).
        density: f64,
    },
}

/// A rigid cylinder in the swimmer's flow.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Centre, relative to the swimmer's start position (m).
    pub centre: [f64; 2],
    /// Diameter (m).
    pub diameter: f64,
    /// `fixed`, `{towed: {velocity: [u, v]}}` or `{free: {density: rho}}`.
    pub motion: ObstacleMotion,
}

/// Settings of `solver/ib-lbm`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IbLbmConfig {
    /// The swimmer's body.
    pub body: BodyConfig,
    /// The fluid.
    pub fluid: FluidConfig,
    /// The lattice.
    pub grid: GridConfig,
    /// The time step.
    pub time: TimeConfig,
    /// The collision operator.
    pub collision: CollisionConfig,
    /// The immersed-boundary forcing.
    pub ib: IbConfig,
    /// Output.
    pub record: RecordConfig,
    /// Rigid cylinders in the flow besides the swimmer. Default none.
    pub obstacles: Vec<ObstacleConfig>,
}

fn positive(path: &str, v: f64) -> Result<(), ConfigIssue> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigIssue::at(path, format!("must be positive, got {v}")))
    }
}

impl IbLbmConfig {
    /// Every check that needs no gait.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        self.body
            .validate()
            .map_err(|e| ConfigIssue::at("body", e.to_string()))?;
        match (self.fluid.viscosity, self.fluid.reynolds) {
            (Some(_), Some(_)) => {
                return Err(ConfigIssue::at(
                    "fluid",
                    "give either `viscosity` or `reynolds`, not both",
                ));
            }
            (Some(nu), None) => positive("fluid.viscosity", nu)?,
            (None, Some(re)) => positive("fluid.reynolds", re)?,
            (None, None) => {}
        }
        positive("fluid.density", self.fluid.density)?;
        if !self.fluid.gravity.iter().all(|g| g.is_finite()) {
            return Err(ConfigIssue::at("fluid.gravity", "must be finite"));
        }
        if !(8..=1024).contains(&self.grid.cells_per_length) {
            return Err(ConfigIssue::at(
                "grid.cells_per_length",
                format!("must be in 8..=1024, got {}", self.grid.cells_per_length),
            ));
        }
        for (i, d) in self.grid.domain.iter().enumerate() {
            if !(d.is_finite() && *d >= 1.5 && *d <= 100.0) {
                return Err(ConfigIssue::at(
                    &format!("grid.domain[{i}]"),
                    format!(
                        "must be between 1.5 and 100 body lengths (the swimmer must fit with room around it), got {d}"
                    ),
                ));
            }
        }
        if let Some(patch) = self.grid.refined_patch {
            if !self.grid.cells_per_length.is_multiple_of(2) {
                return Err(ConfigIssue::at(
                    "grid.cells_per_length",
                    format!(
                        "must be even with grid.refined_patch (the coarse lattice has half as many), got {}",
                        self.grid.cells_per_length
                    ),
                ));
            }
            for (i, (p, d)) in patch.iter().zip(self.grid.domain).enumerate() {
                if !(p.is_finite() && *p >= 1.2 && *p <= d - 0.5) {
                    return Err(ConfigIssue::at(
                        &format!("grid.refined_patch[{i}]"),
                        format!(
                            "must be between 1.2 body lengths and the domain's {d} less 0.5 (the patch holds \
                             the swimmer and lies inside the domain), got {p}"
                        ),
                    ));
                }
            }
        }
        let speed = self.time.max_lattice_speed;
        if !(speed.is_finite() && speed > 0.0 && speed <= crate::units::MAX_LATTICE_SPEED) {
            return Err(ConfigIssue::at(
                "time.max_lattice_speed",
                format!(
                    "must be in (0, {}], got {speed}",
                    crate::units::MAX_LATTICE_SPEED
                ),
            ));
        }
        if let Some(n) = self.time.steps_per_cycle
            && n < 16
        {
            return Err(ConfigIssue::at(
                "time.steps_per_cycle",
                format!("must be at least 16, got {n}"),
            ));
        }
        self.collision
            .check()
            .map_err(|e| prefixed("collision", e))?;
        self.ib.check().map_err(|e| prefixed("ib", e))?;
        if self.record.frames_per_cycle == 0 {
            return Err(ConfigIssue::at(
                "record.frames_per_cycle",
                "must be at least 1",
            ));
        }
        if self.record.vorticity_stride == 0 {
            return Err(ConfigIssue::at(
                "record.vorticity_stride",
                "must be at least 1",
            ));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let at = |field: &str| format!("obstacles[{i}].{field}");
            positive(&at("diameter"), o.diameter)?;
            if !o.centre.iter().all(|c| c.is_finite()) {
                return Err(ConfigIssue::at(&at("centre"), "must be finite"));
            }
            match &o.motion {
                ObstacleMotion::Fixed => {}
                ObstacleMotion::Towed { velocity } => {
                    if !velocity.iter().all(|v| v.is_finite()) {
                        return Err(ConfigIssue::at(
                            &at("motion.towed.velocity"),
                            "must be finite",
                        ));
                    }
                }
                ObstacleMotion::Free { density } => {
                    positive(&at("motion.free.density"), *density)?;
                }
            }
            for (j, other) in self.obstacles.iter().enumerate().take(i) {
                let gap = (o.centre[0] - other.centre[0]).hypot(o.centre[1] - other.centre[1]);
                if gap < 0.5 * (o.diameter + other.diameter) {
                    return Err(ConfigIssue::at(
                        &at("centre"),
                        format!("obstacle {i} overlaps obstacle {j}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

fn prefixed(prefix: &str, issue: ConfigIssue) -> ConfigIssue {
    ConfigIssue {
        path: wriggler_plugin::ConfigPath::parse(prefix).join(&issue.path),
        message: issue.message,
    }
}

/// Peak speed of any outline point over one period (m/s) in a non-rotating frame moving with the COM, for a
/// body deforming with zero net momentum: max |R u_def + heading_rate z x r| with heading_rate = -frame_spin.
pub fn peak_surface_speed(kinematics: &Kinematics, gait: &dyn Gait, samples: usize) -> f64 {
    let n = kinematics.num_joints();
    let (mut a, mut r) = (vec![0.0; n], vec![0.0; n]);
    let period = gait.period();
    let mut peak: f64 = 0.0;
    for k in 0..samples {
        gait.joint_angles(
            period * k as f64 / samples as f64,
            kinematics.joint_positions(),
            &mut a,
            &mut r,
        );
        let shape = kinematics.shape(&a, &r);
        for (p, u) in shape.outline.iter().zip(&shape.outline_velocity) {
            let v = u - shape.frame_spin * Vector2::new(-p.y, p.x);
            peak = peak.max(v.norm());
        }
    }
    peak
}

/// The forcing's convergence as a rollout's solver setup records it.
fn forcing_record(stats: &crate::flow::ForcingStats) -> serde_json::Value {
    serde_json::json!({
        "steps": stats.steps,
        "converged": stats.converged,
        "converged_fraction": stats.converged_fraction(),
        "mean_iterations": if stats.steps == 0 { 0.0 } else { stats.iterations as f64 / stats.steps as f64 },
        "mean_predicted_iterations": if stats.steps == 0 { 0.0 } else { stats.predicted_iterations as f64 / stats.steps as f64 },
        "iteration_cap": stats.cap,
        "tolerance": stats.tolerance,
        "max_relative_slip": stats.max_relative_slip,
        "mean_relative_slip": stats.mean_relative_slip(),
    })
}

/// The lattice of a swimmer set-up for one gait.
#[derive(Clone, Debug)]
pub struct Derived {
    /// The numbers, for the record.
    pub report: LatticeReport,
    /// Kinematic viscosity used (m^2/s).
    pub viscosity: f64,
    /// Steps per gait cycle.
    pub steps_per_cycle: u64,
    /// The coarse lattice around a refined patch (`report` is then the patch's).
    pub coarse: Option<CoarseLattice>,
}

/// The coarse lattice of a refined set-up.
#[derive(Clone, Debug, Serialize)]
pub struct CoarseLattice {
    /// Nodes along x and y.
    pub nodes: [usize; 2],
    /// Relaxation time.
    pub tau: f64,
    /// The coarse node the patch's node (0, 0) lies on.
    pub patch_origin: [usize; 2],
}

/// Derives dx, dt, tau for `config` and `gait` and checks them against the stable range.
pub fn derive_lattice(
    config: &IbLbmConfig,
    kinematics: &Kinematics,
    gait: &dyn Gait,
) -> Result<Derived, SolverError> {
    let length = config.body.length;
    let period = gait.period();
    if !(period.is_finite() && period > 0.0) {
        return Err(SolverError::Invalid(format!(
            "gait period must be positive, got {period}"
        )));
    }
    let viscosity = match (config.fluid.viscosity, config.fluid.reynolds) {
        (_, Some(re)) => length * length / period / re,
        (Some(nu), None) => nu,
        (None, None) => WATER_VISCOSITY,
    };
    let dx = length / f64::from(config.grid.cells_per_length);
    // Swimming adds to the deformation speed: allow one body length per cycle.
    let peak = peak_surface_speed(kinematics, gait, 64) + length / period;
    let (dt, steps_per_cycle) = match config.time.steps_per_cycle {
        Some(n) => (period / f64::from(n), u64::from(n)),
        None => {
            let dt = config.time.max_lattice_speed * dx / peak;
            let steps = (period / dt).ceil() as u64;
            (period / steps as f64, steps)
        }
    };
    let units = Units {
        dx,
        dt,
        density: config.fluid.density,
    };
    let cells = f64::from(config.grid.cells_per_length);
    let domain_nodes = config.grid.domain.map(|d| (d * cells).round() as usize);
    let (nodes, coarse) = match config.grid.refined_patch {
        None => (domain_nodes, None),
        Some(patch) => {
            // Odd patch sizes put its edges on coarse grid lines; centred in the coarse lattice.
            let spans = patch.map(|p| (0.5 * p * cells).round() as usize);
            let coarse_nodes = config
                .grid
                .domain
                .map(|d| (0.5 * d * cells).round() as usize);
            let origin = [0, 1].map(|a| (coarse_nodes[a] - 1 - spans[a]) / 2);
            let tau = crate::lattice::refinement::coarse_tau(units.tau(viscosity));
            (
                spans.map(|s| 2 * s + 1),
                Some(CoarseLattice {
                    nodes: coarse_nodes,
                    tau,
                    patch_origin: origin,
                }),
            )
        }
    };
    let peak_speed = units.speed_to_lattice(peak);
    let report = LatticeReport {
        nodes,
        units,
        tau: units.tau(viscosity),
        viscosity: units.viscosity_to_lattice(viscosity),
        peak_speed,
        mach: peak_speed / SOUND_SPEED,
        steps_per_unit_time: steps_per_cycle as f64,
    };
    report
        .check(
            "raise solver.grid.cells_per_length or solver.time.max_lattice_speed (tau), lower them or set \
             solver.time.steps_per_cycle higher (Mach), or change the fluid viscosity",
        )
        .map_err(|e| SolverError::Invalid(format!("solver/ib-lbm: {e}")))?;
    if let Some(c) = &coarse {
        let coarse_report = LatticeReport {
            nodes: c.nodes,
            tau: c.tau,
            ..report.clone()
        };
        coarse_report
            .check(
                "the coarse lattice of grid.refined_patch relaxes closer to 1/2 than the patch: raise \
                 solver.grid.cells_per_length or solver.time.max_lattice_speed, or drop the refinement",
            )
            .map_err(|e| SolverError::Invalid(format!("solver/ib-lbm: {e}")))?;
    }
    Ok(Derived {
        report,
        viscosity,
        steps_per_cycle,
        coarse,
    })
}

impl SolverPlugin for IbLbmPlugin {
    type Config = IbLbmConfig;
    const NAME: &'static str = "ib-lbm";
    const DESCRIPTION: &'static str = "immersed-boundary lattice Boltzmann CFD (D2Q9 TRT, multi-direct forcing) of the free-swimming larva";

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.check()
    }

    fn check_gait(config: &Self::Config, gait: &GaitParams) -> Result<(), ConfigIssue> {
        let kinematics =
            Kinematics::new(&config.body).map_err(|e| ConfigIssue::at("body", e.to_string()))?;
        derive_lattice(config, &kinematics, gait)
            .map(|_| ())
            .map_err(|e| {
                ConfigIssue::at(
                    "grid",
                    format!(
                        "for the gait it will run (omega {:.4e} rad/s, period {:.4e} s): {e}",
                        gait.omega,
                        gait.period()
                    ),
                )
            })
    }

    fn build(config: &Self::Config) -> Result<Box<dyn Solver>, SolverError> {
        Ok(Box::new(IbLbmSolver::new(config.clone())?))
    }
}

register_solver!(IbLbmPlugin);

/// The steps at which something recorded `per_cycle` times per gait cycle of `steps_per_cycle` steps falls
/// due: the k-th at the step nearest to k / `per_cycle` cycles, so that every whole cycle (and a rollout of
/// whole cycles) ends on one even when the cycle's steps do not divide evenly; the intervals then differ by a
/// step. (A fixed stride of floor(steps / per_cycle) steps drifted: at 64 cells per body length, 6075 steps
/// per cycle, the 150th of 50 frames per cycle fell 0.4% of a cycle short of the third cycle's end.)
#[derive(Clone, Copy, Debug, PartialEq)]
struct CycleSchedule {
    per_cycle: u64,
    steps_per_cycle: u64,
    /// The next occurrence's index (the 0th is the state at t = 0).
    next: u64,
}

impl CycleSchedule {
    /// `per_cycle` = 0: never due.
    fn new(per_cycle: u32, steps_per_cycle: u64) -> Self {
        Self {
            per_cycle: u64::from(per_cycle),
            steps_per_cycle: steps_per_cycle.max(1),
            next: 1,
        }
    }

    /// The step of occurrence k: round(k steps_per_cycle / per_cycle).
    fn step_of(&self, k: u64) -> u64 {
        (2 * k * self.steps_per_cycle + self.per_cycle) / (2 * self.per_cycle)
    }

    /// The step the next occurrence falls due at (never, `u64::MAX`, for `per_cycle` = 0).
    fn next_step(&self) -> u64 {
        if self.per_cycle == 0 {
            u64::MAX
        } else {
            self.step_of(self.next)
        }
    }

    /// Whether step `n` (the steps since t = 0, counted from 1) is due; moves past it.
    fn due(&mut self, n: u64) -> bool {
        if self.per_cycle == 0 || self.step_of(self.next) > n {
            return false;
        }
        while self.step_of(self.next) <= n {
            self.next += 1;
        }
        true
    }
}

/// The CFD solver's state.
pub struct IbLbmSolver {
    config: IbLbmConfig,
    kinematics: Kinematics,
    flow: Option<Flow>,
    derived: Option<Derived>,
    frames: CycleSchedule,
    vorticity: CycleSchedule,
    fallback_state: RigidState,
    loads: crate::flow::LoadSums,
}

impl IbLbmSolver {
    /// A solver for `config` (checked again here).
    pub fn new(config: IbLbmConfig) -> Result<Self, SolverError> {
        config
            .check()
            .map_err(|e| SolverError::Invalid(format!("solver/ib-lbm: {e}")))?;
        let kinematics = Kinematics::new(&config.body)?;
        Ok(Self {
            config,
            kinematics,
            flow: None,
            derived: None,
            frames: CycleSchedule::new(0, 1),
            vorticity: CycleSchedule::new(0, 1),
            fallback_state: RigidState::at_rest(Vector2::zeros(), 0.0),
            loads: crate::flow::LoadSums::default(),
        })
    }

    /// The lattice derived at the last reset.
    pub fn derived(&self) -> Option<&Derived> {
        self.derived.as_ref()
    }

    /// The coupled flow, after a reset.
    pub fn flow(&self) -> Option<&Flow> {
        self.flow.as_ref()
    }

    fn swimmer(&self) -> Option<&Swimmer> {
        match self.flow.as_ref()?.bodies.first()? {
            Body::Swimmer(s) => Some(s),
            Body::Cylinder(_) => None,
        }
    }
}

/// Whether `point` lies inside the closed polygon (even-odd rule).
pub(crate) fn inside_polygon(polygon: &[Vector2<f64>], point: [f64; 2]) -> bool {
    let n = polygon.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if (a.y > point[1]) != (b.y > point[1]) {
            let x = a.x + (point[1] - a.y) / (b.y - a.y) * (b.x - a.x);
            if point[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn flow_error(err: FlowError) -> SolverError {
    match err {
        FlowError::NonFinite { time, step, what } => SolverError::NonFinite {
            time,
            what: format!("{what} (step {step})"),
        },
        other => SolverError::Invalid(format!("diverged: {other}")),
    }
}

impl Solver for IbLbmSolver {
    fn name(&self) -> &str {
        "solver/ib-lbm"
    }

    fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    fn reset(&mut self, gait: &dyn Gait, start: &StartPose) -> Result<(), SolverError> {
        self.loads = crate::flow::LoadSums::default();
        let derived = derive_lattice(&self.config, &self.kinematics, gait)?;
        let [nx, ny] = derived.report.nodes;
        let edge = match self.config.grid.boundary {
            Boundary::Outflow => Edge::Outflow,
            Boundary::Periodic => Edge::Periodic,
            Boundary::Wall => Edge::Wall {
                velocity: [0.0, 0.0],
            },
            Boundary::FreeSlip => Edge::FreeSlip,
        };
        let edges = Edges::all(edge);
        let invalid =
            |e: crate::lattice::LatticeError| SolverError::Invalid(format!("solver/ib-lbm: {e}"));
        let collision = self.config.collision;
        let units = derived.report.units;
        // The swimmer's COM sits at the middle of the domain.
        let centre = [0.5 * (nx - 1) as f64, 0.5 * (ny - 1) as f64];
        let origin = [
            start.x - centre[0] * units.dx,
            start.y - centre[1] * units.dx,
        ];
        let ib = self.config.ib.clone();
        let tau = derived.report.tau;
        let mut flow = match &derived.coarse {
            None => Flow::new(
                collision.lattice(nx, ny, edges, tau).map_err(invalid)?,
                units,
                origin,
                ib,
            ),
            Some(c) => {
                let coarse = collision
                    .lattice(c.nodes[0], c.nodes[1], edges, c.tau)
                    .map_err(invalid)?;
                let rates = collision.rates(tau);
                Flow::refined(coarse, c.patch_origin, [nx, ny], rates, units, origin, ib)
                    .map_err(invalid)?
            }
        };
        flow.set_gravity(self.config.fluid.gravity);
        flow.reference_speed = derived.report.peak_speed;
        flow.follow = (self.config.grid.follow).then_some(Follow::Domain { body: 0 });
        let swimmer = Swimmer::new(
            self.kinematics.clone(),
            gait,
            [start.x, start.y],
            start.heading,
        );
        // The body must fit inside the domain with the kernel's reach to spare.
        let reach = self.config.ib.kernel.radius() + 1.0;
        for p in swimmer.body.world_outline() {
            let q = flow.to_lattice(&p);
            if q[0] < reach
                || q[1] < reach
                || q[0] > nx as f64 - 1.0 - reach
                || q[1] > ny as f64 - 1.0 - reach
            {
                let (what, size) = match self.config.grid.refined_patch {
                    Some(patch) => ("refined patch (grid.refined_patch)", patch),
                    None => ("domain (grid.domain)", self.config.grid.domain),
                };
                return Err(SolverError::Invalid(format!(
                    "solver/ib-lbm: the swimmer does not fit in the {} x {} body-length {what}",
                    size[0], size[1]
                )));
            }
        }
        let outline = swimmer.body.world_outline();
        flow.add(Body::Swimmer(swimmer));
        for (i, o) in self.config.obstacles.iter().enumerate() {
            let centre = [start.x + o.centre[0], start.y + o.centre[1]];
            let radius = 0.5 * o.diameter;
            let clearance = 2.0 * units.dx;
            if inside_polygon(&outline, centre)
                || outline
                    .iter()
                    .any(|p| (p.x - centre[0]).hypot(p.y - centre[1]) < radius + clearance)
            {
                return Err(SolverError::Invalid(format!(
                    "solver/ib-lbm: obstacles[{i}] overlaps the swimmer (or comes within two lattice spacings of it)"
                )));
            }
            let q = flow.to_lattice(&Vector2::new(centre[0], centre[1]));
            let r = radius / units.dx + reach;
            if q[0] < r || q[1] < r || q[0] > nx as f64 - 1.0 - r || q[1] > ny as f64 - 1.0 - r {
                let region = match self.config.grid.refined_patch {
                    Some(_) => "refined patch (grid.refined_patch), where the bodies live",
                    None => "domain (grid.domain)",
                };
                return Err(SolverError::Invalid(format!(
                    "solver/ib-lbm: obstacles[{i}] lies outside the {region}"
                )));
            }
            let motion = match o.motion {
                ObstacleMotion::Fixed => Motion::Fixed,
                ObstacleMotion::Towed { velocity } => Motion::Towed { velocity },
                ObstacleMotion::Free { density } => Motion::Free { density },
            };
            flow.add(Body::Cylinder(cylinder(
                centre,
                radius,
                motion,
                units.dx,
                self.config.fluid.density,
                self.config.ib.retraction,
            )));
        }
        let cycle = derived.steps_per_cycle;
        self.frames = CycleSchedule::new(self.config.record.frames_per_cycle, cycle);
        self.vorticity = CycleSchedule::new(self.config.record.vorticity_per_cycle, cycle);
        self.derived = Some(derived);
        self.flow = Some(flow);
        Ok(())
    }

    fn advance(
        &mut self,
        gait: &dyn Gait,
        duration: f64,
        sink: &mut dyn FrameSink,
    ) -> Result<(), SolverError> {
        let dt = self
            .flow
            .as_ref()
            .map(|f| f.units.dt)
            .ok_or_else(|| SolverError::Invalid("advance called before reset".into()))?;
        let steps = (duration / dt).round().max(0.0) as u64;
        let stride = self.config.record.vorticity_stride as usize;
        let mut left = steps;
        while left > 0 {
            let flow = self.flow.as_mut().expect("reset checked above");
            let first = flow.steps + 1;
            // The steps up to the next recording, together on a thread of the pool.
            let next = self.vorticity.next_step().min(self.frames.next_step());
            let last = next.clamp(first, first + left - 1);
            let loads = &mut self.loads;
            on_pool(|| {
                for _ in first..=last {
                    flow.step(&[gait])?;
                    if let Some(Body::Swimmer(s)) = flow.bodies.first() {
                        loads.add(&s.body);
                    }
                }
                Ok(())
            })
            .map_err(flow_error)?;
            left -= last + 1 - first;
            let n = flow.steps;
            if self.vorticity.due(n) {
                let field = flow.vorticity(stride);
                sink.record_field(&FieldSnapshot {
                    time: flow.time,
                    name: "vorticity".into(),
                    unit: "1/s".into(),
                    origin: field.origin,
                    spacing: field.spacing,
                    width: field.width,
                    height: field.height,
                    data: field.data,
                })?;
            }
            if self.frames.due(n) {
                sink.record(&self.frame())?;
                self.loads = crate::flow::LoadSums::default();
            }
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        self.flow.as_ref().map_or(0.0, |f| f.time)
    }

    fn setup(&self) -> Option<serde_json::Value> {
        let derived = self.derived.as_ref()?;
        let flow = self.flow.as_ref()?;
        let markers = flow.bodies.first().map(|b| {
            let s = b.state();
            let outline = s.shape.outline.len();
            let on_outline = if s.marker_count > 0 {
                s.marker_count
            } else {
                outline
            };
            (outline, on_outline, s.interior.len())
        });
        Some(serde_json::json!({
            "lattice": derived.report,
            "viscosity": derived.viscosity,
            "steps_per_cycle": derived.steps_per_cycle,
            "coarse_lattice": derived.coarse,
            "markers": markers.map(|(points, outline, interior)| serde_json::json!({
                "surface": points,
                "outline": outline,
                "interior": interior,
            })),
            "timing": flow.timing,
            "forcing": forcing_record(&flow.forcing_stats),
        }))
    }

    fn state(&self) -> &RigidState {
        self.swimmer()
            .map_or(&self.fallback_state, |s| &s.body.state)
    }

    fn frame(&self) -> Frame {
        let Some(s) = self.swimmer() else {
            return Frame::default();
        };
        let b = &s.body;
        let (surface, force, torque) = match (self.config.record.forces, self.loads.means()) {
            (ForceRecording::IntervalMean, Some(means)) => means,
            _ => (b.surface_force.clone(), b.force, b.torque),
        };
        body_frame(
            self.time(),
            &b.state,
            &b.shape,
            &s.angles,
            surface,
            force,
            torque,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::CycleSchedule;

    #[test]
    fn a_cycle_schedule_ends_every_cycle_on_a_record_however_the_steps_divide() {
        let (per_cycle, steps) = (50, 6075);
        let mut schedule = CycleSchedule::new(per_cycle, steps);
        let due: Vec<u64> = (1..=3 * steps).filter(|&n| schedule.due(n)).collect();
        assert_eq!(due.len(), 150);
        for cycle in 1..=3 {
            assert_eq!(due[50 * cycle - 1], cycle as u64 * steps);
        }
        let mut previous = 0;
        for &n in &due {
            assert!((121..=122).contains(&(n - previous)), "{previous} -> {n}");
            previous = n;
        }
        // Never when not asked for; every step when asked for more than a cycle has.
        let mut never = CycleSchedule::new(0, steps);
        assert!((1..=steps).all(|n| !never.due(n)));
        let mut dense = CycleSchedule::new(10, 4);
        assert!((1..=8).all(|n| dense.due(n)));
    }
}
