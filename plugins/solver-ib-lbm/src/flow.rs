//! The coupled fluid-body simulation: a lattice, the immersed bodies in it (rigid cylinders, the swimmer),
//! and one time step of the two-way coupling.
//!
//! Per step: (1) each body deforms to the new joint angles and a prediction moves it with the previous
//! step's force; (2) multi-direct forcing at the predicted markers; (3) the rigid velocity of every free body
//! solved implicitly (see [`Flow::step`]); (4) the final forcing and the lattice's stream-collide; (5) the
//! surface forces for the lake. The fluid inside a body's outline is treated as moving with the body (its
//! inertia is the body's times the density ratio), so a neutrally buoyant body swims force-free: the net
//! force it puts on the fluid vanishes, and fluid plus body momentum is conserved to rounding in a periodic
//! domain.
//!
//! The rigid-body equations are the swimmer crate's [`RigidState`], shared with every other solver.

use crate::ib::{
    Forcing, IbConfig, ImmersedBoundary, InteriorMarker, Markers, OutsideDomain, arc_weights,
    interior_values, resample_closed, share_resampled_forces, support_rows,
};
use crate::lattice::{Edge, Edges, FluidView, Lattice, LatticeError, Rates, Refinement};
use crate::units::Units;
use std::time::Instant;
use wriggler_swimmer::{Gait, Kinematics, RigidState, Shape, Vector2, loads};

/// How a cylinder moves.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// Held in place.
    Fixed,
    /// Moved at a constant velocity (m/s), whatever the fluid does.
    Towed {
        /// Velocity (m/s).
        velocity: [f64; 2],
    },
    /// Free under the fluid force and its buoyancy-corrected weight.
    Free {
        /// Density of the solid (kg/m^3).
        density: f64,
    },
}

/// Why a step could not be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// A value became NaN or infinite.
    #[error("non-finite {what} at t = {time:.6} s (step {step})")]
    NonFinite {
        /// Simulated time (s).
        time: f64,
        /// Time step.
        step: u64,
        /// Which quantity.
        what: String,
    },
    /// The flow speed near a body left the low-Mach range.
    #[error(
        "runaway flow at t = {time:.6} s (step {step}): lattice speed {speed:.3} near body {body} (limit {limit})"
    )]
    Runaway {
        /// Simulated time (s).
        time: f64,
        /// Time step.
        step: u64,
        /// Body index.
        body: usize,
        /// Largest lattice speed found.
        speed: f64,
        /// The limit.
        limit: f64,
    },
    /// A body's markers left the domain.
    #[error("at t = {time:.6} s: {source}{}", if *.refined { REFINED_EDGE } else { "" })]
    Outside {
        /// Simulated time (s).
        time: f64,
        /// Which marker.
        source: OutsideDomain,
        /// Whether the lattice it left is a refined patch (whose nodes `source` counts).
        refined: bool,
    },
    /// A swimmer in the flow but no gait given for it.
    #[error("the flow holds more swimmers than gaits: each swimmer needs a gait to advance it")]
    NoGait,
}

/// Lattice speed above which a step is declared a runaway.
pub const RUNAWAY_SPEED: f64 = 0.35;

/// What moves a body: its rigid state, its shape in the body frame, and the forces of the last step.
#[derive(Clone, Debug)]
pub struct BodyState {
    /// Rigid-body state in the world (SI).
    pub state: RigidState,
    /// Shape in the body frame.
    pub shape: Shape,
    /// Force on the body at each outline point from the immersed boundary (N per unit depth, world frame).
    pub surface_force: Vec<[f64; 2]>,
    /// Total hydrodynamic force: surface force plus the inertia of the fluid inside the outline (N per unit
    /// depth).
    pub force: [f64; 2],
    /// Total hydrodynamic torque about the COM (N m per unit depth).
    pub torque: f64,
    /// Net surface force (x, y) and torque of the last step (SI).
    pub surface_total: [f64; 3],
    /// Fluid density over body density: the fluid inside the outline has this fraction of the body's mass
    /// and moment of inertia.
    pub fluid_per_body: f64,
    /// Momentum and angular momentum of the fluid inside the outline as the last update accounted for it
    /// (SI).
    interior_momentum: [f64; 3],
    /// Where the markers inside the outline sit (free bodies only), fixed when the body is added.
    pub interior: Vec<InteriorMarker>,
    /// Rigid-mode response of the forcing (lattice units) and the step it was computed at.
    jacobian: Option<([[f64; 3]; 3], u64)>,
    /// The marker forces of the last rigid-mode responses, one set per mode: the next refresh's starting
    /// guess.
    mode_forces: [Vec<Vec<[f64; 2]>>; 3],
    /// Buoyancy-corrected weight (N per unit depth).
    weight: Vector2<f64>,
    /// How many markers are resampled along the outline ([`IbConfig::swimmer_marker_spacing`]), fixed when
    /// the body is added; 0: one per outline point.
    pub marker_count: usize,
}

impl BodyState {
    fn new(state: RigidState, shape: Shape) -> Self {
        let n = shape.outline.len();
        Self {
            state,
            shape,
            surface_force: vec![[0.0, 0.0]; n],
            force: [0.0, 0.0],
            torque: 0.0,
            surface_total: [0.0; 3],
            fluid_per_body: 1.0,
            interior_momentum: [0.0; 3],
            jacobian: None,
            mode_forces: Default::default(),
            interior: Vec::new(),
            weight: Vector2::zeros(),
            marker_count: 0,
        }
    }

    /// World outline (m).
    pub fn world_outline(&self) -> Vec<Vector2<f64>> {
        let mut out = Vec::new();
        self.state.world_outline(&self.shape, &mut out);
        out
    }
}

/// Sums of a body's loads over the steps since they were last read: its outline points' forces, its net force
/// and torque, for their means over a recording interval.
#[derive(Clone, Debug, Default)]
pub struct LoadSums {
    steps: u64,
    surface: Vec<[f64; 2]>,
    force: [f64; 2],
    torque: f64,
}

impl LoadSums {
    /// Adds the loads of `body`'s last step.
    pub fn add(&mut self, body: &BodyState) {
        if self.surface.len() != body.surface_force.len() {
            self.surface = vec![[0.0; 2]; body.surface_force.len()];
        }
        for (sum, f) in self.surface.iter_mut().zip(&body.surface_force) {
            sum[0] += f[0];
            sum[1] += f[1];
        }
        self.force[0] += body.force[0];
        self.force[1] += body.force[1];
        self.torque += body.torque;
        self.steps += 1;
    }

    /// The means (surface forces, net force, torque), or None before the first step.
    pub fn means(&self) -> Option<(Vec<[f64; 2]>, [f64; 2], f64)> {
        if self.steps == 0 {
            return None;
        }
        let n = self.steps as f64;
        Some((
            self.surface.iter().map(|f| [f[0] / n, f[1] / n]).collect(),
            [self.force[0] / n, self.force[1] / n],
            self.torque / n,
        ))
    }
}

/// A rigid cylinder.
#[derive(Clone, Debug)]
pub struct Cylinder {
    /// Radius (m).
    pub radius: f64,
    /// How it moves.
    pub motion: Motion,
    /// Its state and forces.
    pub body: BodyState,
}

/// The deforming swimmer.
#[derive(Clone, Debug)]
pub struct Swimmer {
    /// Its body.
    pub kinematics: Kinematics,
    /// Current joint angles (rad).
    pub angles: Vec<f64>,
    /// Current joint rates (rad/s).
    pub rates: Vec<f64>,
    /// Its state and forces.
    pub body: BodyState,
}

/// A body immersed in the flow.
#[derive(Clone, Debug)]
pub enum Body {
    /// A rigid cylinder.
    Cylinder(Cylinder),
    /// The larva.
    Swimmer(Swimmer),
}

impl Body {
    /// The body's state and forces.
    pub fn state(&self) -> &BodyState {
        match self {
            Body::Cylinder(c) => &c.body,
            Body::Swimmer(s) => &s.body,
        }
    }

    fn state_mut(&mut self) -> &mut BodyState {
        match self {
            Body::Cylinder(c) => &mut c.body,
            Body::Swimmer(s) => &mut s.body,
        }
    }
}

/// A cylinder of radius `radius` (m) at `centre` (m) with markers about one lattice spacing apart, placed
/// `retraction` lattice spacings inside the surface (see [`IbConfig::retraction`]).
pub fn cylinder(
    centre: [f64; 2],
    radius: f64,
    motion: Motion,
    dx: f64,
    fluid_density: f64,
    retraction: f64,
) -> Cylinder {
    let marker_radius = radius - retraction * dx;
    let markers = ((std::f64::consts::TAU * marker_radius / dx).ceil() as usize).max(8);
    let outline: Vec<Vector2<f64>> = (0..markers)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / markers as f64;
            Vector2::new(marker_radius * a.cos(), marker_radius * a.sin())
        })
        .collect();
    let density = match motion {
        Motion::Free { density } => density,
        _ => fluid_density,
    };
    let mass = density * std::f64::consts::PI * radius * radius;
    let shape = Shape {
        midline: vec![Vector2::zeros()],
        outline_velocity: vec![Vector2::zeros(); markers],
        outline,
        mass,
        inertia: 0.5 * mass * radius * radius,
        frame_spin: 0.0,
    };
    let mut state = RigidState::at_rest(Vector2::new(centre[0], centre[1]), 0.0);
    if let Motion::Towed { velocity } = motion {
        state.velocity = Vector2::new(velocity[0], velocity[1]);
    }
    Cylinder {
        radius,
        motion,
        body: BodyState::new(state, shape),
    }
}

impl Swimmer {
    /// The swimmer at rest at `position` (m) heading `heading` (rad) in the shape of `gait` at t = 0.
    pub fn new(kinematics: Kinematics, gait: &dyn Gait, position: [f64; 2], heading: f64) -> Self {
        let n = kinematics.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        gait.joint_angles(0.0, kinematics.joint_positions(), &mut angles, &mut rates);
        let shape = kinematics.shape(&angles, &rates);
        let state = RigidState::at_rest(Vector2::new(position[0], position[1]), heading);
        let state = state.with_shape(&shape);
        Self {
            kinematics,
            angles,
            rates,
            body: BodyState::new(state, shape),
        }
    }
}

/// Runs `work` on a thread of rayon's pool: at once when called on one, else handed over once while the
/// caller waits. A step's parallel stages called from outside the pool each hand their work over and wait
/// (the caller sleeps and is woken): a swimmer at 64 cells per body length stepped from outside the pool
/// made 2.4 context switches a step, 0.36 with its steps between two frames handed over together; that was
/// up to 1.8 times slower on a busy machine and as fast on an idle one (one thread, alternated runs).
/// Rollouts that a step runs in its own pool ([`wriggler_plugin::rollout_pool`]) are on a pool thread
/// already.
pub fn on_pool<R: Send>(work: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        work()
    } else {
        rayon::scope(|_| work())
    }
}

/// What [`FlowError::Outside`] adds when the lattice a body left is a refined patch.
const REFINED_EDGE: &str = " (the refined patch, where the bodies must stay; a scene's \
                            `domain.refined_patch.follow` moves the patch with a travelling body)";

/// How a [`Flow`] keeps up with a travelling body (stage 6 of its step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Follow {
    /// Shift the whole flow field, a window travelling with the body through unbounded fluid, so that the
    /// body stays within one cell of the domain's centre (two cells of `lattice`, one coarse cell, with a
    /// refined patch).
    Domain {
        /// Index of the body in [`Flow::bodies`].
        body: usize,
    },
    /// Move the refined patch through the coarse lattice, which stays where it is (walls, inlets), so that
    /// the body stays within one coarse cell of `anchor` (the patch's lattice coordinates), as far as the
    /// patch can go while two coarse nodes inside the coarse lattice ([`Refinement::move_patch`]).
    Patch {
        /// Index of the body in [`Flow::bodies`].
        body: usize,
        /// Where the body is kept in the patch (patch lattice coordinates).
        anchor: [f64; 2],
    },
}

/// The lattice, its bodies and the clock.
#[derive(Clone, Debug)]
pub struct Flow {
    /// The fluid.
    pub lattice: Lattice,
    /// Physical units of the lattice.
    pub units: Units,
    /// World position of lattice node (0, 0) (m); moves when the domain follows a body.
    pub origin: Vector2<f64>,
    /// The immersed bodies.
    pub bodies: Vec<Body>,
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// How the flow keeps up with a travelling body, if it does.
    pub follow: Option<Follow>,
    /// The coarser lattice over the whole domain when `lattice` is a refined patch of it around the bodies
    /// ([`Refinement`]): `units` are then the patch's, and each of its steps is half a coarse step.
    pub surroundings: Option<Refinement>,
    /// Gravity (m/s^2), acting on the bodies' excess weight ([`Flow::set_gravity`]).
    gravity: [f64; 2],
    /// Settings of the forcing.
    pub ib_config: IbConfig,
    /// Speed the forcing tolerance is relative to (lattice units).
    pub reference_speed: f64,
    /// Iterations and residual slip of the last forcing.
    pub last_forcing: (u32, f64),
    /// How the final forcing of every step so far converged.
    pub forcing_stats: ForcingStats,
    /// Wall time spent so far in the lattice update and in everything else of the step (s).
    pub timing: StepTiming,
    ib: ImmersedBoundary,
    /// The last step's final marker forces, the conjugate-gradient forcing's starting guess.
    last_marker_force: Vec<Vec<[f64; 2]>>,
}

/// How the multi-direct forcing converged over the steps of a flow: each step's final forcing either
/// brought the largest marker slip below `tolerance x reference speed` or stopped at the iteration cap.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ForcingStats {
    /// Steps whose final forcing ran.
    pub steps: u64,
    /// Steps whose slip fell below the tolerance within the iteration cap.
    pub converged: u64,
    /// Forcing iterations over all those steps.
    pub iterations: u64,
    /// Iterations of the predicted forcing (at the predicted rigid velocities) over all those steps.
    pub predicted_iterations: u64,
    /// The largest final slip of any step, relative to the reference speed (the tolerance is on this).
    pub max_relative_slip: f64,
    /// The final slips relative to the reference speed, summed over the steps (for the mean).
    pub sum_relative_slip: f64,
    /// The tolerance the steps were held to (relative to the reference speed).
    pub tolerance: f64,
    /// The iteration cap.
    pub cap: u32,
}

impl ForcingStats {
    /// Counts one step's final forcing: `iterations` run, final slip `residual` (lattice units).
    fn record(&mut self, config: &IbConfig, reference_speed: f64, iterations: u32, residual: f64) {
        let relative = residual / reference_speed.max(1e-12);
        self.steps += 1;
        self.iterations += u64::from(iterations);
        if relative < config.tolerance {
            self.converged += 1;
        }
        self.max_relative_slip = self.max_relative_slip.max(relative);
        self.sum_relative_slip += relative;
        self.tolerance = config.tolerance;
        self.cap = config.iterations.max(1);
    }

    /// The mean final slip relative to the reference speed (0 before any step).
    pub fn mean_relative_slip(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.sum_relative_slip / self.steps as f64
        }
    }

    /// The fraction of steps that converged (1 before any step).
    pub fn converged_fraction(&self) -> f64 {
        if self.steps == 0 {
            1.0
        } else {
            self.converged as f64 / self.steps as f64
        }
    }
}

/// Where the wall time of the steps went.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StepTiming {
    /// Stage 1: the bodies' shapes and predicted states (s).
    pub predict: f64,
    /// Stage 2, first part: the predicted markers, their stencils and the fluid's velocity at the support
    /// nodes (s).
    pub stencils: f64,
    /// Stage 2, second part: the forcing of the predicted targets (s).
    pub predicted_forcing: f64,
    /// Stage 3: the implicit rigid velocities of the free bodies, with the refreshes of their rigid-mode
    /// response (s).
    pub rigid_coupling: f64,
    /// Stage 4: the final forcing and the free bodies' loads, and writing the forcing into the lattice (s).
    pub final_forcing: f64,
    /// Stream-collide of the lattice (s): of the rows near the bodies, and of the rest (with the coarse
    /// lattice's step around a refined patch) for as long as they outlasted stages 2-4, which they run
    /// alongside.
    pub lattice: f64,
    /// Stream-collide of the rows away from the bodies, on other threads while stages 2-4 run (s; wall
    /// time, overlapping theirs, not part of [`StepTiming::bodies`] or of the stages' sum).
    pub lattice_away: f64,
    /// Stage 5: surface forces and the guards (s).
    pub surface: f64,
    /// Stage 6: following the body (s).
    pub follow: f64,
    /// The coupling of a refined patch to the coarse lattice around it: its ring rebuilt, the coarse nodes
    /// inside it set, both shifted (s).
    pub coarse: f64,
    /// The coarse lattice's own steps, alongside the patch's forcing after the rows away from the bodies (s;
    /// wall time, overlapping the stages like [`StepTiming::lattice_away`]).
    pub coarse_alongside: f64,
}

impl StepTiming {
    /// Everything but the lattice update: the immersed boundary, the body coupling, guards and following (s).
    pub fn bodies(&self) -> f64 {
        self.predict
            + self.stencils
            + self.predicted_forcing
            + self.rigid_coupling
            + self.final_forcing
            + self.surface
            + self.follow
    }

    /// The whole step: the bodies, the lattice update and the coarse lattice (s).
    pub fn total(&self) -> f64 {
        self.bodies() + self.lattice + self.coarse
    }

    /// The stages by name, in the order a step runs them, with the lattice update among them.
    pub fn stages(&self) -> [(&'static str, f64); 9] {
        [
            ("refinement coupling", self.coarse),
            ("predict", self.predict),
            ("stencils", self.stencils),
            ("predicted forcing", self.predicted_forcing),
            ("rigid coupling", self.rigid_coupling),
            ("final forcing", self.final_forcing),
            ("lattice", self.lattice),
            ("surface", self.surface),
            ("follow", self.follow),
        ]
    }
}

impl Flow {
    /// A flow with no bodies yet.
    pub fn new(lattice: Lattice, units: Units, origin: [f64; 2], ib_config: IbConfig) -> Self {
        Self {
            lattice,
            units,
            origin: Vector2::new(origin[0], origin[1]),
            bodies: Vec::new(),
            time: 0.0,
            steps: 0,
            follow: None,
            surroundings: None,
            gravity: [0.0, 0.0],
            ib_config,
            reference_speed: 0.05,
            last_forcing: (0, 0.0),
            forcing_stats: ForcingStats::default(),
            timing: StepTiming::default(),
            ib: ImmersedBoundary::default(),
            last_marker_force: Vec::new(),
        }
    }

    /// A flow on a patch of `patch_nodes` relaxing at `patch_rates`, nested in `coarse` (twice its spacing,
    /// the whole domain) with patch node (0, 0) on coarse node `patch_origin`, and no bodies yet; `origin` is
    /// the world position of patch node (0, 0). The patch starts as the coarse state interpolated and stores
    /// its populations as the coarse lattice does. Its own edges are rebuilt from the coarse lattice before
    /// every step, so they are left open, which also keeps the forcing from wrapping a support around them.
    pub fn refined(
        coarse: Lattice,
        patch_origin: [usize; 2],
        patch_nodes: [usize; 2],
        patch_rates: Rates,
        units: Units,
        origin: [f64; 2],
        ib_config: IbConfig,
    ) -> Result<Self, LatticeError> {
        let [px, py] = patch_nodes;
        let open = Edges::all(Edge::Outflow);
        let mut patch = Lattice::with_storage(px, py, open, patch_rates, coarse.storage())?;
        let surroundings = Refinement::new(coarse, patch_origin, &mut patch)?;
        let mut flow = Self::new(patch, units, origin, ib_config);
        flow.surroundings = Some(surroundings);
        Ok(flow)
    }

    /// Gravity (m/s^2).
    pub fn gravity(&self) -> [f64; 2] {
        self.gravity
    }

    /// Sets gravity (m/s^2) and every body's weight minus buoyancy with it, bodies added before included.
    pub fn set_gravity(&mut self, gravity: [f64; 2]) {
        self.gravity = gravity;
        for body in &mut self.bodies {
            Self::update_weight(body.state_mut(), gravity);
        }
    }

    /// A body's weight minus buoyancy under `gravity`, from its density ratio and mass.
    fn update_weight(b: &mut BodyState, gravity: [f64; 2]) {
        let g = Vector2::new(gravity[0], gravity[1]);
        b.weight = (1.0 - b.fluid_per_body) * b.shape.mass * g;
    }

    /// Adds a body; its weight minus buoyancy follows from its density (a free cylinder's, the swimmer's body
    /// density; held and towed cylinders count as neutrally buoyant) and gravity, now and whenever
    /// [`Flow::set_gravity`] changes it.
    pub fn add(&mut self, mut body: Body) -> usize {
        let density = match &body {
            Body::Cylinder(c) => match c.motion {
                Motion::Free { density } => density,
                _ => self.units.density,
            },
            Body::Swimmer(s) => s.kinematics.body().density,
        };
        let b = body.state_mut();
        b.fluid_per_body = self.units.density / density;
        Self::update_weight(b, self.gravity);
        let spacing = self.ib_config.swimmer_marker_spacing;
        if matches!(body, Body::Swimmer(_)) && spacing > 0.0 {
            let b = body.state_mut();
            let perimeter: f64 = arc_weights(&outline_points(&b.shape)).iter().sum();
            // Even, so that the resampled outline keeps its chords m <-> count - m.
            let count = 2 * ((perimeter / self.units.dx / spacing / 2.0).round() as usize).max(4);
            b.marker_count = count;
        }
        self.bodies.push(body);
        let index = self.bodies.len() - 1;
        if self.is_free(index) {
            let layout = self
                .markers(index)
                .interior_layout(self.ib_config.interior_spacing);
            self.bodies[index].state_mut().interior = layout;
        }
        index
    }

    /// Lattice coordinates of a world point.
    pub fn to_lattice(&self, p: &Vector2<f64>) -> [f64; 2] {
        let q = (p - self.origin) / self.units.dx;
        [q.x, q.y]
    }

    /// World position of lattice coordinates.
    pub fn to_world(&self, q: [f64; 2]) -> Vector2<f64> {
        self.origin + Vector2::new(q[0], q[1]) * self.units.dx
    }

    /// The velocity (lattice units) of the outline markers of body `index` in its current state.
    fn outline_marker_velocity(&self, index: usize) -> Vec<[f64; 2]> {
        let body = self.bodies[index].state();
        let mut velocity = Vec::new();
        body.state.surface_velocity(&body.shape, &mut velocity);
        let to_lu = self.units.dt / self.units.dx;
        let velocity: Vec<[f64; 2]> = velocity
            .iter()
            .map(|v| [v.x * to_lu, v.y * to_lu])
            .collect();
        if body.marker_count > 0 {
            resample_closed(&velocity, body.marker_count)
        } else {
            velocity
        }
    }

    /// The markers of body `index`: its outline, and for a free body the inside too.
    fn markers(&self, index: usize) -> Markers {
        let body = self.bodies[index].state();
        let mut world = Vec::new();
        body.state.world_outline(&body.shape, &mut world);
        let mut position: Vec<[f64; 2]> = world.iter().map(|p| self.to_lattice(p)).collect();
        if body.marker_count > 0 {
            position = resample_closed(&position, body.marker_count);
        }
        let mut markers = Markers::closed_polygon(position, self.outline_marker_velocity(index));
        if matches!(self.bodies[index], Body::Swimmer(_)) && self.ib_config.swimmer_retraction > 0.0
        {
            markers.retract_along_chords(self.ib_config.swimmer_retraction);
        }
        markers.add_interior(&body.interior);
        markers
    }

    /// The net force and torque (lattice units) the forcing puts on the fluid at body `index` per unit rigid
    /// velocity (U_x, U_y, Omega) of that body: three forcing solves from rest, one per rigid mode.
    #[allow(clippy::needless_range_loop)] // the mode index is both the column of J and the rigid mode
    fn rigid_response(
        &mut self,
        markers: &[Markers],
        index: usize,
        com: [f64; 2],
    ) -> [[f64; 3]; 3] {
        let mut probe: Vec<Markers> = markers
            .iter()
            .map(|m| Markers {
                position: m.position.clone(),
                velocity: vec![[0.0, 0.0]; m.position.len()],
                weight: m.weight.clone(),
                surface: m.surface,
            })
            .collect();
        let mut jacobian = [[0.0; 3]; 3];
        for mode in 0..3 {
            for (v, p) in probe[index]
                .velocity
                .iter_mut()
                .zip(&markers[index].position)
            {
                *v = match mode {
                    0 => [1.0, 0.0],
                    1 => [0.0, 1.0],
                    _ => [-(p[1] - com[1]), p[0] - com[0]],
                };
            }
            let guess = std::mem::take(&mut self.bodies[index].state_mut().mode_forces[mode]);
            let response = self.ib.solve(
                &probe,
                &self.ib_config,
                self.reference_speed,
                false,
                Some(&guess),
            );
            let column =
                loads::net_load(&markers[index].position, &response.marker_force[index], com);
            for (row, value) in column.iter().enumerate() {
                jacobian[row][mode] = *value;
            }
            self.bodies[index].state_mut().mode_forces[mode] = response.marker_force;
        }
        jacobian
    }

    /// Whether body `index` moves under the fluid force (the swimmer, free cylinders).
    fn is_free(&self, index: usize) -> bool {
        match &self.bodies[index] {
            Body::Cylinder(c) => matches!(c.motion, Motion::Free { .. }),
            Body::Swimmer(_) => true,
        }
    }

    /// One time step of the coupled system.
    ///
    /// The rigid velocity of every free body is implicit: the forcing is linear in the marker targets, so
    /// its net force and torque on a body are S(X) = S(X*) + J (X - X*) for the rigid velocity X = (U, Omega)
    /// around a prediction X*; J comes from three extra forcing solves with unit rigid modes (refreshed every
    /// [`JACOBIAN_REFRESH`] steps), and (M_own + J) X = M_own X_old - S(X*) + J X* + W is solved for X, with
    /// M_own = (1 - rho_f / rho_b) M the inertia in excess of the fluid inside the outline (zero for a
    /// neutrally buoyant body, which then swims force-free) and W its weight minus buoyancy. An explicit update
    /// is unstable for a slender body whose added mass exceeds its own.
    ///
    /// `gaits` drive the swimmers, the first gait the first swimmer among the bodies and so on. Called from
    /// outside rayon's pool, the step runs on one of its threads ([`on_pool`]); a caller that takes many
    /// steps in a row does better to run them all there.
    pub fn step(&mut self, gaits: &[&dyn Gait]) -> Result<(), FlowError> {
        on_pool(|| self.step_in_pool(gaits))
    }

    /// [`Flow::step`] on a thread of rayon's pool.
    fn step_in_pool(&mut self, gaits: &[&dyn Gait]) -> Result<(), FlowError> {
        self.time += self.units.dt;
        self.steps += 1;
        let mut clock = Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = Instant::now();
            *slot += (now - clock).as_secs_f64();
            clock = now;
        };
        let mut timing = self.timing;
        // The coarse lattice around a refined patch steps after the patch's rows away from the bodies, on
        // their thread, while the forcing is computed.
        let mut surroundings = self.surroundings.take();
        let coarse_due = (surroundings.as_mut()).is_some_and(|s| s.set_ring(&mut self.lattice));
        if surroundings.is_some() {
            lap(&mut timing.coarse);
        }
        let coarse = surroundings.as_mut().filter(|_| coarse_due);
        let stepped = self.step_patch(gaits, &mut timing, &mut lap, coarse);
        let refined = surroundings.is_some();
        self.surroundings = surroundings;
        stepped.map_err(|e| match e {
            FlowError::Outside { time, source, .. } => FlowError::Outside {
                time,
                source,
                refined,
            },
            other => other,
        })?;
        if let Some(surroundings) = self.surroundings.as_mut() {
            surroundings.after_patch_step(&self.lattice);
            lap(&mut timing.coarse);
        }
        self.follow_body();
        lap(&mut timing.follow);
        self.timing = timing;
        Ok(())
    }

    /// The step of `lattice` and its bodies, with the coarse lattice's step (`coarse`, around a refined patch,
    /// when due) alongside.
    fn step_patch(
        &mut self,
        gaits: &[&dyn Gait],
        timing: &mut StepTiming,
        lap: &mut impl FnMut(&mut f64),
        coarse: Option<&mut Refinement>,
    ) -> Result<(), FlowError> {
        let old_states = self.predict_bodies(gaits)?;
        lap(&mut timing.predict);
        let mut markers: Vec<Markers> = (0..self.bodies.len()).map(|i| self.markers(i)).collect();
        let positions: Vec<&[[f64; 2]]> = markers.iter().map(|m| &m.position[..]).collect();
        let band = support_rows(
            &positions,
            self.ib_config.kernel,
            self.lattice.edges(),
            self.lattice.ny(),
        );
        lap(&mut timing.stencils);
        // The force goes only into the rows of the supports, so the rest of the lattice streams and
        // collides on the other threads while stages 2-4 build the stencils and compute the force.
        let joined = Instant::now();
        let mut away = self.lattice.begin_step(band);
        // With the force committed, the forcing's thread streams the band's rows too.
        let mut coarse_seconds = 0.0;
        let forcing = away.run_alongside_then(
            |fluid| {
                let outcome = self.forcing_stages(fluid, &mut markers, &old_states);
                let force = outcome.is_ok().then_some(&self.lattice.force);
                (outcome, force)
            },
            || {
                if let Some(coarse) = coarse {
                    let start = Instant::now();
                    coarse.step_coarse();
                    coarse_seconds = start.elapsed().as_secs_f64();
                }
            },
        );
        timing.coarse_alongside += coarse_seconds;
        let joined = joined.elapsed().as_secs_f64();
        let (forcing, stages) = match forcing {
            Ok(done) => done,
            Err(error) => {
                self.lattice.abandon_step(away);
                return Err(error);
            }
        };
        timing.lattice_away += away.seconds();
        self.lattice.finish_step(away);
        timing.stencils += stages[0];
        timing.predicted_forcing += stages[1];
        timing.rigid_coupling += stages[2];
        timing.final_forcing += stages[3];
        lap(&mut timing.lattice);
        timing.lattice -= stages.iter().sum::<f64>().min(joined);
        self.surface_forces(&markers, &forcing)?;
        if self.steps.is_multiple_of(200) && !self.lattice.all_finite() {
            return Err(self.non_finite("lattice populations"));
        }
        lap(&mut timing.surface);
        Ok(())
    }

    /// Stages 2 (the stencils and the fluid's velocity at their nodes, from `fluid`, and the predicted
    /// solve), 3 and 4 and the force written into the lattice, with the wall time of each; [`Flow::step`]
    /// streams the rows away from the bodies meanwhile.
    fn forcing_stages(
        &mut self,
        fluid: FluidView<'_>,
        markers: &mut [Markers],
        old_states: &[RigidState],
    ) -> Result<(Forcing, [f64; 4]), FlowError> {
        let mut clock = std::time::Instant::now();
        let mut lap = || {
            let now = std::time::Instant::now();
            let seconds = (now - clock).as_secs_f64();
            clock = now;
            seconds
        };
        let time = self.time;
        let positions: Vec<&[[f64; 2]]> = markers.iter().map(|m| &m.position[..]).collect();
        self.ib
            .prepare(fluid, &positions, self.ib_config.kernel)
            // Whether the lattice is a refined patch is added by `step`, which holds the coarse lattice
            // while the patch steps.
            .map_err(|source| FlowError::Outside {
                time,
                source,
                refined: false,
            })?;
        let stencil_seconds = lap();
        let predicted = self.predicted_forcing(markers);
        let predicted_seconds = lap();
        let implicit = self.implicit_rigid_velocities(markers, &predicted, old_states)?;
        let rigid_seconds = lap();
        let forcing = self.final_forcing(markers, &predicted, &implicit)?;
        self.ib.commit(&mut self.lattice, &forcing);
        Ok((
            forcing,
            [stencil_seconds, predicted_seconds, rigid_seconds, lap()],
        ))
    }

    /// The error for a quantity that turned non-finite in the current step.
    fn non_finite(&self, what: impl Into<String>) -> FlowError {
        FlowError::NonFinite {
            time: self.time,
            step: self.steps,
            what: what.into(),
        }
    }

    /// Stage 1: the bodies' new shapes and their states predicted with the last step's forces; returns the
    /// states before the step.
    fn predict_bodies(&mut self, gaits: &[&dyn Gait]) -> Result<Vec<RigidState>, FlowError> {
        let (dt, time) = (self.units.dt, self.time);
        let old_states: Vec<RigidState> = self.bodies.iter().map(|b| b.state().state).collect();
        let mut swimmers = 0;
        for body in &mut self.bodies {
            match body {
                Body::Cylinder(c) => match c.motion {
                    Motion::Fixed => {}
                    Motion::Towed { .. } => {
                        let b = &mut c.body;
                        b.state.position += b.state.velocity * dt;
                    }
                    Motion::Free { .. } => {
                        let b = &mut c.body;
                        let f = Vector2::new(b.force[0], b.force[1]) + b.weight;
                        b.state.advance(f, b.torque, dt, &b.shape);
                    }
                },
                Body::Swimmer(s) => {
                    let gait = *gaits.get(swimmers).ok_or(FlowError::NoGait)?;
                    swimmers += 1;
                    gait.joint_angles(
                        time,
                        s.kinematics.joint_positions(),
                        &mut s.angles,
                        &mut s.rates,
                    );
                    if let Some(bad) = s.angles.iter().position(|a| !a.is_finite()) {
                        return Err(self.non_finite(format!("joint angle {bad}")));
                    }
                    let b = &mut s.body;
                    s.kinematics.shape_into(&s.angles, &s.rates, &mut b.shape);
                    let f = Vector2::new(b.force[0], b.force[1]) + b.weight;
                    b.state.advance(f, b.torque, dt, &b.shape);
                }
            }
        }

        Ok(old_states)
    }

    /// Stage 2, second part: the forcing of the predicted targets.
    fn predicted_forcing(&mut self, markers: &[Markers]) -> Forcing {
        let predicted = self.ib.solve(
            markers,
            &self.ib_config,
            self.reference_speed,
            true,
            Some(&self.last_marker_force),
        );
        self.forcing_stats.predicted_iterations += u64::from(predicted.iterations);
        predicted
    }

    /// Stage 3: the implicit rigid velocities of the free bodies (see [`Flow::step`]); moves each free
    /// body to its corrected state and its markers' targets with it.
    fn implicit_rigid_velocities(
        &mut self,
        markers: &mut [Markers],
        predicted: &Forcing,
        old_states: &[RigidState],
    ) -> Result<Vec<Option<Implicit>>, FlowError> {
        let (dt, step) = (self.units.dt, self.steps);
        let (dx, rho) = (self.units.dx, self.units.density);
        let (force_unit, torque_unit) = (
            self.units.force_to_physical(),
            self.units.torque_to_physical(),
        );
        let mut implicit: Vec<Option<Implicit>> = vec![None; self.bodies.len()];
        for index in 0..self.bodies.len() {
            if !self.is_free(index) {
                continue;
            }
            let com = self.to_lattice(&self.bodies[index].state().state.position);
            let s_pred = loads::net_load(
                &markers[index].position,
                &predicted.marker_force[index],
                com,
            );
            let cached = self.bodies[index].state().jacobian;
            let jacobian = match cached {
                Some((j, at)) if step - at < JACOBIAN_REFRESH => j,
                _ => {
                    let j = self.rigid_response(markers, index, com);
                    self.bodies[index].state_mut().jacobian = Some((j, step));
                    j
                }
            };
            let b = self.bodies[index].state();
            let old = old_states[index];
            // Lattice units: mass rho dx^2, inertia rho dx^4, velocity dx/dt, angular velocity 1/dt.
            let mass = b.shape.mass / (rho * dx * dx);
            let inertia = b.shape.inertia / (rho * dx.powi(4));
            let to_lu = dt / dx;
            let momentum_unit = self.units.momentum_to_physical();
            let angular_unit = self.units.angular_momentum_to_physical();
            // Body momentum before the step and that of the fluid inside it as the last step left it.
            let before = [
                mass * old.velocity.x * to_lu,
                mass * old.velocity.y * to_lu,
                old.angular_momentum / angular_unit,
            ];
            let interior_before = [
                b.interior_momentum[0] / momentum_unit,
                b.interior_momentum[1] / momentum_unit,
                b.interior_momentum[2] / angular_unit,
            ];
            let x_pred = [
                b.state.velocity.x * to_lu,
                b.state.velocity.y * to_lu,
                b.state.angular_velocity * dt,
            ];
            // The fluid inside the outline moves with the body: its inertia is the body's scaled by the
            // density ratio, and only the excess (zero when neutrally buoyant) is the body's own.
            let r = b.fluid_per_body;
            let interior = [r * mass, r * mass, r * inertia];
            let own = [(1.0 - r) * mass, (1.0 - r) * mass, (1.0 - r) * inertia];
            let weight = [b.weight.x / force_unit, b.weight.y / force_unit, 0.0];
            let mut a = jacobian;
            let mut rhs = [0.0; 3];
            for row in 0..3 {
                a[row][row] += own[row];
                rhs[row] = before[row] - interior_before[row] - s_pred[row] + weight[row];
                for col in 0..3 {
                    rhs[row] += jacobian[row][col] * x_pred[col];
                }
            }
            let x = loads::solve3(a, rhs)
                .ok_or_else(|| self.non_finite("rigid-body coupling matrix"))?;
            let interior_after: [f64; 3] = std::array::from_fn(|k| interior[k] * x[k]);
            let full = [mass, mass, inertia];
            let force =
                Vector2::new(full[0] * x[0] - before[0], full[1] * x[1] - before[1]) * force_unit;
            let torque = (full[2] * x[2] - before[2]) * torque_unit;
            let body = self.bodies[index].state_mut();
            let mut state = old;
            state.advance(force, torque, dt, &body.shape);
            body.state = state;
            // The markers stay where the stencils were built; only their targets follow the correction.
            let mut velocity = self.outline_marker_velocity(index);
            let interior: Vec<[f64; 2]> =
                interior_values(&self.bodies[index].state().interior, &velocity).collect();
            velocity.extend(interior);
            markers[index].velocity = velocity;
            implicit[index] = Some(Implicit {
                old,
                com,
                interior_before,
                interior_after,
                weight,
            });
        }

        Ok(implicit)
    }

    /// Stage 4: the final forcing with the corrected targets, and each free body's momentum-exact load.
    fn final_forcing(
        &mut self,
        markers: &[Markers],
        predicted: &Forcing,
        implicit: &[Option<Implicit>],
    ) -> Result<Forcing, FlowError> {
        let dt = self.units.dt;
        let (force_unit, torque_unit) = (
            self.units.force_to_physical(),
            self.units.torque_to_physical(),
        );
        let forcing = self.ib.solve(
            markers,
            &self.ib_config,
            self.reference_speed,
            true,
            Some(&predicted.marker_force),
        );
        self.last_marker_force.clone_from(&forcing.marker_force);
        self.last_forcing = (forcing.iterations, forcing.residual);
        self.forcing_stats.record(
            &self.ib_config,
            self.reference_speed,
            forcing.iterations,
            forcing.residual,
        );
        if !forcing.residual.is_finite() {
            return Err(self.non_finite("immersed-boundary forcing"));
        }
        // The body takes exactly minus the force the fluid receives, plus the interior's inertia and the
        // weight, so that fluid and body momentum balance to rounding although J is refreshed only every few
        // steps.
        for (index, entry) in implicit.iter().enumerate() {
            let Some(im) = entry else { continue };
            let load = loads::net_load(
                &markers[index].position,
                &forcing.marker_force[index],
                im.com,
            );
            let total: [f64; 3] = std::array::from_fn(|k| {
                im.interior_after[k] - im.interior_before[k] - load[k] + im.weight[k]
            });
            let (momentum_unit, angular_unit) = (
                self.units.momentum_to_physical(),
                self.units.angular_momentum_to_physical(),
            );
            let body = self.bodies[index].state_mut();
            let force = Vector2::new(total[0] * force_unit, total[1] * force_unit);
            let torque = total[2] * torque_unit;
            let mut state = im.old;
            state.advance(force, torque, dt, &body.shape);
            body.state = state;
            body.force = [force.x - body.weight.x, force.y - body.weight.y];
            body.torque = torque;
            body.interior_momentum = [
                im.interior_after[0] * momentum_unit,
                im.interior_after[1] * momentum_unit,
                im.interior_after[2] * angular_unit,
            ];
        }

        Ok(forcing)
    }

    /// Stage 5: the surface forces on every body from the final forcing, and the checks that the flow has
    /// not run away.
    fn surface_forces(&mut self, markers: &[Markers], forcing: &Forcing) -> Result<(), FlowError> {
        let (time, step, dx) = (self.time, self.steps, self.units.dx);
        let force_unit = self.units.force_to_physical();
        let free: Vec<bool> = (0..self.bodies.len()).map(|i| self.is_free(i)).collect();
        for (index, (body, marks)) in self.bodies.iter_mut().zip(markers).enumerate() {
            let com = (body.state().state.position - self.origin) / dx;
            let com = [com.x, com.y];
            let b = body.state_mut();
            let (mut fx, mut fy, mut torque) = (0.0, 0.0, 0.0);
            let mut on_body = Vec::with_capacity(marks.surface);
            for (p, f) in marks
                .position
                .iter()
                .zip(&forcing.marker_force[index])
                .take(marks.surface)
            {
                // The body feels minus the force the markers put on the fluid.
                let (gx, gy) = (-f[0] * force_unit, -f[1] * force_unit);
                on_body.push([gx, gy]);
                fx += gx;
                fy += gy;
                torque += ((p[0] - com[0]) * gy - (p[1] - com[1]) * gx) * dx;
            }
            if b.marker_count > 0 {
                let arc = arc_weights(&outline_points(&b.shape));
                share_resampled_forces(&on_body, &arc, &mut b.surface_force);
            } else {
                b.surface_force.copy_from_slice(&on_body);
            }
            b.surface_total = [fx, fy, torque];
            if !free[index] {
                // Prescribed motion at constant velocity: the interior fluid does not accelerate, so the load
                // is the surface force.
                b.force = [fx, fy];
                b.torque = torque;
            }
            if !(b.force.iter().all(|v| v.is_finite()) && b.torque.is_finite() && fx.is_finite()) {
                return Err(self.non_finite(format!("hydrodynamic force on body {index}")));
            }
            let speed = marks
                .position
                .iter()
                .step_by(8)
                .map(|p| {
                    let (x, y) = (
                        p[0].round().rem_euclid(self.lattice.nx() as f64) as usize,
                        p[1].round().rem_euclid(self.lattice.ny() as f64) as usize,
                    );
                    let (_, ux, uy) = self.lattice.moments(x, y);
                    ux.hypot(uy)
                })
                .fold(0.0, f64::max);
            if speed.is_nan() || speed > RUNAWAY_SPEED {
                return Err(FlowError::Runaway {
                    time,
                    step,
                    body: index,
                    speed,
                    limit: RUNAWAY_SPEED,
                });
            }
        }

        Ok(())
    }

    /// Stage 6: shifts the flow, or moves the refined patch, by whole cells to keep up with the followed body
    /// ([`Follow`]). A refined flow moves by whole coarse cells, between coarse steps.
    fn follow_body(&mut self) {
        let Some(follow) = self.follow else {
            return;
        };
        let (body, anchor) = match follow {
            Follow::Domain { body } => {
                let (nx, ny) = (self.lattice.nx(), self.lattice.ny());
                (body, [0.5 * (nx - 1) as f64, 0.5 * (ny - 1) as f64])
            }
            Follow::Patch { body, anchor } => (body, anchor),
        };
        let com = self.to_lattice(&self.bodies[body].state().state.position);
        let offset = [com[0] - anchor[0], com[1] - anchor[1]];
        let dx = self.units.dx;
        match (follow, self.surroundings.as_mut()) {
            (Follow::Domain { .. }, None) => {
                let (sx, sy) = (offset[0].round(), offset[1].round());
                if sx != 0.0 || sy != 0.0 {
                    self.lattice.shift(sx as i64, sy as i64);
                    self.origin += Vector2::new(sx, sy) * dx;
                }
            }
            (_, Some(surroundings)) if !surroundings.halfway() => {
                let (sx, sy) = ((0.5 * offset[0]).round(), (0.5 * offset[1]).round());
                if sx == 0.0 && sy == 0.0 {
                    return;
                }
                let (sx, sy) = (sx as i64, sy as i64);
                let [mx, my] = match follow {
                    Follow::Domain { .. } => {
                        surroundings.shift(&mut self.lattice, sx, sy);
                        [sx, sy]
                    }
                    Follow::Patch { .. } => surroundings.move_patch(&mut self.lattice, sx, sy),
                };
                self.origin += Vector2::new(mx as f64, my as f64) * (2.0 * dx);
            }
            // A patch with no coarse lattice around it has nowhere to move; halfway through a coarse step
            // the two lattices are not at one time level.
            _ => {}
        }
    }

    /// Total momentum of fluid and bodies (SI, per unit depth): the lattice momentum (sum of f c, which every
    /// step changes by exactly the force it applied, interior fluid included) plus each free body's momentum
    /// minus that of the fluid inside it, which the lattice already counts. Conserved to rounding in a
    /// periodic domain without external force.
    pub fn total_momentum(&self) -> [f64; 2] {
        let [px, py] = self.lattice.raw_momentum();
        let unit = self.units.momentum_to_physical();
        let mut total = [px * unit, py * unit];
        for body in &self.bodies {
            let b = body.state();
            for (axis, value) in total.iter_mut().enumerate() {
                *value += b.shape.mass * b.state.velocity[axis] - b.interior_momentum[axis];
            }
        }
        total
    }

    /// Vorticity (1/s) on every `stride`-th node in x and y, row-major from node (0, 0), with the world
    /// position of the first sample and the sample spacing (m). With a refined patch, of the whole domain on
    /// the coarse lattice's nodes (the patch's state at those inside it).
    pub fn vorticity(&self, stride: usize) -> VorticityField {
        let patch = &self.lattice;
        match &self.surroundings {
            None => vorticity_of(
                |x, y| patch.moments(x, y),
                [patch.nx(), patch.ny()],
                stride,
                [self.origin.x, self.origin.y],
                self.units.dx,
                self.units.dt,
            ),
            // The whole domain on the coarse lattice, with the patch's state at the coarse nodes inside it.
            Some(refinement) => {
                let coarse = refinement.coarse();
                let [ox, oy] = refinement.origin();
                let [px, py] = refinement.span();
                let inside = |x: usize, y: usize| x > ox && x < ox + px && y > oy && y < oy + py;
                let (dx, dt) = (2.0 * self.units.dx, 2.0 * self.units.dt);
                vorticity_of(
                    |x, y| match inside(x, y) {
                        true => patch.moments(2 * (x - ox), 2 * (y - oy)),
                        false => coarse.moments(x, y),
                    },
                    [coarse.nx(), coarse.ny()],
                    stride,
                    [
                        self.origin.x - ox as f64 * dx,
                        self.origin.y - oy as f64 * dx,
                    ],
                    dx,
                    dt,
                )
            }
        }
    }
}

/// Vorticity (1/s) of the lattice velocities `moments(x, y) = (rho, u, v)` on a `nodes` lattice of spacing
/// `dx` and time step `dt`, on every `stride`-th node from node (0, 0) at world position `origin`, by central
/// differences (one-sided at the edges).
fn vorticity_of(
    moments: impl Fn(usize, usize) -> (f64, f64, f64),
    [nx, ny]: [usize; 2],
    stride: usize,
    origin: [f64; 2],
    dx: f64,
    dt: f64,
) -> VorticityField {
    let stride = stride.max(1);
    let velocity = |x: usize, y: usize| {
        let (_, u, v) = moments(x, y);
        (u, v)
    };
    let (width, height) = (nx.div_ceil(stride), ny.div_ceil(stride));
    let mut data = Vec::with_capacity(width * height);
    for j in 0..height {
        let y = j * stride;
        let (ym, yp) = (y.saturating_sub(1), (y + 1).min(ny - 1));
        for i in 0..width {
            let x = i * stride;
            let (xm, xp) = (x.saturating_sub(1), (x + 1).min(nx - 1));
            let dv_dx = (velocity(xp, y).1 - velocity(xm, y).1) / (xp - xm) as f64;
            let du_dy = (velocity(x, yp).0 - velocity(x, ym).0) / (yp - ym) as f64;
            data.push(((dv_dx - du_dy) / dt) as f32);
        }
    }
    VorticityField {
        origin,
        spacing: dx * stride as f64,
        width,
        height,
        data,
    }
}

/// A sampled vorticity field.
#[derive(Clone, Debug)]
pub struct VorticityField {
    /// World position of sample (0, 0) (m).
    pub origin: [f64; 2],
    /// Distance between samples (m).
    pub spacing: f64,
    /// Samples along x.
    pub width: usize,
    /// Samples along y.
    pub height: usize,
    /// Row-major samples (1/s).
    pub data: Vec<f32>,
}

/// A shape's outline points (body frame).
fn outline_points(shape: &Shape) -> Vec<[f64; 2]> {
    shape.outline.iter().map(|p| [p.x, p.y]).collect()
}

/// The implicit solve of one free body, kept for its momentum-exact update after the final forcing.
#[derive(Clone, Copy, Debug)]
struct Implicit {
    old: RigidState,
    com: [f64; 2],
    /// Momentum and angular momentum of the fluid inside the outline before and after the step (lattice
    /// units).
    interior_before: [f64; 3],
    interior_after: [f64; 3],
    /// Weight minus buoyancy (lattice units).
    weight: [f64; 3],
}

/// Steps between recomputations of a free body's rigid-mode response: it changes with the body's shape and
/// orientation only, which move little over a few steps, and it only needs to be close for stability.
pub const JACOBIAN_REFRESH: u64 = 16;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{Edges, Rates};

    #[test]
    fn a_heavy_free_cylinder_sinks_and_gains_exactly_its_weight_in_momentum() {
        let lattice = Lattice::new(48, 64, Edges::periodic(), Rates::trt(0.8, 3.0 / 16.0)).unwrap();
        let units = Units {
            dx: 1.0,
            dt: 1.0,
            density: 1.0,
        };
        let mut flow = Flow::new(lattice, units, [0.0, 0.0], IbConfig::default());
        flow.reference_speed = 0.01;
        let index = flow.add(Body::Cylinder(cylinder(
            [23.5, 31.5],
            5.0,
            Motion::Free { density: 1.5 },
            1.0,
            1.0,
            0.0,
        )));
        // Gravity set after the body was added still weighs it: (1 - 1/1.5) of its mass 1.5 pi 5^2.
        assert_eq!(flow.bodies[index].state().weight.y, 0.0);
        flow.set_gravity([0.0, -1e-5]);
        let expected_weight = -(1.0 - 1.0 / 1.5) * 1.5 * std::f64::consts::PI * 25.0 * 1e-5;
        let weight = flow.bodies[index].state().weight.y;
        assert!(
            (weight - expected_weight).abs() < 1e-3 * expected_weight.abs(),
            "{weight} vs {expected_weight}"
        );
        let steps = 400;
        for _ in 0..steps {
            flow.step(&[]).unwrap();
        }
        let body = flow.bodies[index].state();
        let weight = body.weight.y;
        assert!(weight < 0.0);
        // The weight is the only external force: total momentum = W t.
        let [px, py] = flow.total_momentum();
        let expected = weight * steps as f64;
        assert!(px.abs() < 1e-9 * expected.abs(), "{px}");
        assert!(
            (py - expected).abs() < 1e-9 * expected.abs(),
            "{py} vs {expected}"
        );
        // It sinks, slower than in vacuum (added mass and drag).
        let v = body.state.velocity.y;
        let vacuum = weight * steps as f64 / body.shape.mass;
        assert!(v < 0.0 && v > vacuum, "{v} vs vacuum {vacuum}");
    }
}
