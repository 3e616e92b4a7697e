//! The scene's YAML and its checks.

use crate::ib::IbConfig;
use crate::solver::inside_polygon;
use crate::solver::{CollisionConfig, ObstacleMotion};
use crate::units::{MAX_LATTICE_SPEED, MIN_TAU, SOUND_SPEED};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::ConfigIssue;
use wriggler_swimmer::{BodyConfig, GaitParams, Vector2};

/// Units of a scene's lengths, times, velocities and accelerations (densities are always kg/m^3 and the
/// viscosity m^2/s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SceneUnits {
    /// Metres and seconds.
    #[default]
    Si,
    /// Multiples of the reference length, the reference time (length / velocity), the reference velocity
    /// and velocity^2 / length: a scene written once for every Reynolds number.
    Reference,
}

/// The scales coefficients and Reynolds numbers are made with, and the resolution is counted in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReferenceScales {
    /// Reference length (m): a cylinder's diameter, a swimmer's body length.
    pub length: f64,
    /// Reference velocity (m/s): the mean inflow, a towing speed, an expected settling speed.
    pub velocity: f64,
}

/// The fluid of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneFluid {
    /// Kinematic viscosity (m^2/s). Give this or `reynolds`.
    pub viscosity: Option<f64>,
    /// Reynolds number U L / nu of the reference scales: sets the viscosity.
    pub reynolds: Option<f64>,
    /// Density (kg/m^3). Default 1000.
    pub density: f64,
    /// Gravity, acting on each body's weight minus its buoyancy, in the scene's units. Default [0, 0].
    pub gravity: [f64; 2],
}

impl Default for SceneFluid {
    fn default() -> Self {
        Self {
            viscosity: None,
            reynolds: None,
            density: 1000.0,
            gravity: [0.0, 0.0],
        }
    }
}

/// The velocity profile of an inlet, normal to its edge and into the domain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum InletProfile {
    /// The same speed along the whole edge.
    Uniform {
        /// Speed into the domain.
        speed: f64,
    },
    /// Zero at both ends of the edge, `max_speed` in its middle (a channel's Poiseuille profile).
    Parabolic {
        /// Speed at the middle of the edge.
        max_speed: f64,
    },
    /// Linear between given points `[position along the edge, speed]`, positions increasing from the
    /// edge's south or west end; constant beyond the first and last.
    Given {
        /// At least two points.
        points: Vec<[f64; 2]>,
    },
}

/// An inlet: a profile, optionally ramped up from rest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InletConfig {
    /// The profile.
    pub profile: InletProfile,
    /// Ramp the profile up from zero over this long (smoothly, as sin^2), in the scene's time unit. Default
    /// 0: an impulsive start.
    #[serde(default)]
    pub ramp: f64,
}

/// What lies beyond one edge of the domain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum EdgeConfig {
    /// The opposite edge, which must be periodic too.
    Periodic,
    /// A no-slip wall at rest.
    Wall,
    /// A no-slip wall sliding along itself.
    MovingWall {
        /// Velocity [u, v] in the scene's units (the component through the wall is ignored).
        velocity: [f64; 2],
    },
    /// A free-slip (symmetry) wall: no flow through it, no shear on it.
    FreeSlip,
    /// An open edge at the reference pressure.
    Outlet,
    /// A prescribed inflow.
    Inlet(InletConfig),
}

/// The domain's four edges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneEdges {
    /// x = 0.
    pub west: EdgeConfig,
    /// x = width.
    pub east: EdgeConfig,
    /// y = 0.
    pub south: EdgeConfig,
    /// y = height.
    pub north: EdgeConfig,
}

impl SceneEdges {
    /// The edges with their names, west, east, south, north.
    pub fn named(&self) -> [(&'static str, &EdgeConfig); 4] {
        [
            ("west", &self.west),
            ("east", &self.east),
            ("south", &self.south),
            ("north", &self.north),
        ]
    }
}

/// The rectangle the flow fills, from (0, 0) to `size`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DomainConfig {
    /// [width, height] in the scene's units; each is rounded to whole lattice cells.
    pub size: [f64; 2],
    /// Lattice cells per reference length.
    pub cells_per_length: u32,
    /// The edges.
    pub edges: SceneEdges,
    /// A rectangle of the domain at `cells_per_length` around the bodies, the rest of the domain at half
    /// that (grid refinement by 2, [`crate::lattice::refinement`]). Default none: the whole domain at
    /// `cells_per_length`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refined_patch: Option<RefinedPatch>,
}

/// A refined patch: the rectangle from `from` to `to` (the scene's units), each corner moved to the nearest
/// node of the coarse lattice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RefinedPatch {
    /// Lower-left corner [x, y].
    pub from: [f64; 2],
    /// Upper-right corner [x, y].
    pub to: [f64; 2],
    /// The id of a body the patch travels with: it moves through the coarse lattice by whole coarse cells so
    /// that the body stays within one coarse cell of where it started in the patch, until the patch's edge
    /// is two coarse cells from the domain's. Default none: the patch stays where it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub follow: Option<String>,
}

/// Where a refined patch lies: the coarse lattice's nodes, the coarse node the patch's node (0, 0) lies on,
/// and the patch's nodes (2 m + 1 along each axis, its edges on coarse grid lines).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchLayout {
    /// Coarse lattice nodes along x and y (the whole domain at twice the spacing).
    pub coarse_nodes: [usize; 2],
    /// The coarse node under patch node (0, 0).
    pub origin: [usize; 2],
    /// Patch nodes along x and y.
    pub nodes: [usize; 2],
}

impl PatchLayout {
    /// The world position (m) of patch node (0, 0), for patch spacing `dx`: coarse node k lies at
    /// (k + 1/2) 2 dx.
    pub fn first_node(&self, dx: f64) -> [f64; 2] {
        self.origin.map(|o| (2 * o + 1) as f64 * dx)
    }
}

/// When to stop early: the flow has become steady.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SteadyStop {
    /// Steady when no body's force changes by more than this (relative) over one reference time.
    pub tolerance: f64,
}

/// The time step and the run's length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneTime {
    /// Simulated time, in the scene's time unit.
    pub duration: f64,
    /// The reference velocity in lattice units: sets the time step (Mach = value x sqrt 3). Default 0.05.
    #[serde(default = "default_lattice_speed")]
    pub max_lattice_speed: f64,
    /// Fix the relaxation time instead, dt = (tau - 1/2) dx^2 / (3 nu): diffusive scaling, for slow viscous
    /// flows and for convergence studies at a constant tau. The imposed speeds are still checked.
    #[serde(default)]
    pub tau: Option<f64>,
    /// Stop before `duration` once the flow is steady. A perturbation makes no sense with it.
    #[serde(default)]
    pub steady: Option<SteadyStop>,
}

fn default_lattice_speed() -> f64 {
    0.05
}

/// The fluid's velocity at t = 0.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitialFlow {
    /// At rest.
    #[default]
    Rest,
    /// Uniform.
    Uniform {
        /// Velocity [u, v] in the scene's units.
        velocity: [f64; 2],
    },
    /// The (one) inlet's full profile carried across the domain: a channel flow already established.
    Inlet,
}

/// A small, seeded, divergence-free disturbance of the initial velocity, to break a symmetric flow's
/// symmetry (a wake that would otherwise take long to start shedding).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Perturbation {
    /// Largest perturbation speed, as a fraction of the reference velocity.
    pub amplitude: f64,
    /// Seed of the random modes. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Fourier modes per direction. Default 4.
    #[serde(default = "default_modes")]
    pub modes: u32,
}

fn default_modes() -> u32 {
    4
}

/// A rigid cylinder of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CylinderBody {
    /// The body's id in the lake's tables. Default `cylinder-<index>`.
    #[serde(default)]
    pub id: Option<String>,
    /// Centre, in the scene's units.
    pub centre: [f64; 2],
    /// Diameter, in the scene's units.
    pub diameter: f64,
    /// `fixed` (default), `{towed: {velocity: [u, v]}}` in the scene's units, or `{free: {density: kg/m^3}}`.
    #[serde(default = "fixed")]
    pub motion: ObstacleMotion,
}

fn fixed() -> ObstacleMotion {
    ObstacleMotion::Fixed
}

/// A swimmer of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SwimmerBody {
    /// The body's id in the lake's tables. Default `swimmer-<index>`.
    #[serde(default)]
    pub id: Option<String>,
    /// Start position of the centre of mass, in the scene's units.
    pub position: [f64; 2],
    /// Start heading (rad).
    #[serde(default)]
    pub heading: f64,
    /// The body. Default the larva.
    #[serde(default)]
    pub body: BodyConfig,
    /// The gait. Default the larva gait.
    #[serde(default = "GaitParams::larva_default")]
    pub gait: GaitParams,
}

/// A body in a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum SceneBody {
    /// A rigid cylinder.
    Cylinder(CylinderBody),
    /// A swimmer.
    Swimmer(SwimmerBody),
}

impl SceneBody {
    /// The body's id: the one given or `<kind>-<index>`.
    pub fn id(&self, index: usize) -> String {
        match self {
            SceneBody::Cylinder(c) => c.id.clone().unwrap_or(format!("cylinder-{index}")),
            SceneBody::Swimmer(s) => s.id.clone().unwrap_or(format!("swimmer-{index}")),
        }
    }

    /// `cylinder` or `swimmer`.
    pub fn kind(&self) -> &'static str {
        match self {
            SceneBody::Cylinder(_) => "cylinder",
            SceneBody::Swimmer(_) => "swimmer",
        }
    }
}

/// How often the bodies are sampled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneSampling {
    /// Time between samples, in reference times (length / velocity). Each sample's force and torque are
    /// the means over the steps since the previous sample. Default 0.02.
    pub interval: f64,
}

impl Default for SceneSampling {
    fn default() -> Self {
        Self { interval: 0.02 }
    }
}

/// A scene: domain, fluid, bodies, time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Units of lengths, times, velocities and accelerations: `si` (default) or `reference`.
    #[serde(default)]
    pub units: SceneUnits,
    /// Reference length and velocity (SI).
    pub reference: ReferenceScales,
    /// The fluid.
    pub fluid: SceneFluid,
    /// The domain and its edges.
    pub domain: DomainConfig,
    /// Time step and duration.
    pub time: SceneTime,
    /// The fluid's velocity at t = 0. Default `rest`.
    #[serde(default)]
    pub initial: InitialFlow,
    /// A seeded disturbance of the initial velocity. Default none.
    #[serde(default)]
    pub perturbation: Option<Perturbation>,
    /// The bodies. Default none.
    #[serde(default)]
    pub bodies: Vec<SceneBody>,
    /// Collision operator. Default TRT, magic 3/16.
    #[serde(default)]
    pub collision: CollisionConfig,
    /// Immersed-boundary forcing.
    #[serde(default)]
    pub ib: IbConfig,
    /// Sampling of the bodies.
    #[serde(default)]
    pub sample: SceneSampling,
}

fn positive(path: &str, v: f64) -> Result<(), ConfigIssue> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigIssue::at(path, format!("must be positive, got {v}")))
    }
}

fn finite(path: &str, values: &[f64]) -> Result<(), ConfigIssue> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ConfigIssue::at(path, "must be finite"))
    }
}

impl SceneConfig {
    /// Metres per length unit of the scene.
    pub fn length_scale(&self) -> f64 {
        match self.units {
            SceneUnits::Si => 1.0,
            SceneUnits::Reference => self.reference.length,
        }
    }

    /// Seconds per time unit of the scene.
    pub fn time_scale(&self) -> f64 {
        match self.units {
            SceneUnits::Si => 1.0,
            SceneUnits::Reference => self.reference.length / self.reference.velocity,
        }
    }

    /// Metres per second per velocity unit of the scene.
    pub fn velocity_scale(&self) -> f64 {
        self.length_scale() / self.time_scale()
    }

    /// Kinematic viscosity (m^2/s), from `viscosity` or `reynolds`.
    pub fn viscosity(&self) -> f64 {
        match (self.fluid.viscosity, self.fluid.reynolds) {
            (Some(nu), _) => nu,
            (None, Some(re)) => self.reference.velocity * self.reference.length / re,
            (None, None) => f64::NAN,
        }
    }

    /// Lattice spacing (m).
    pub fn dx(&self) -> f64 {
        self.reference.length / f64::from(self.domain.cells_per_length)
    }

    /// Time step (s): the reference velocity moves `max_lattice_speed` cells per step, or the relaxation
    /// time is `time.tau`.
    pub fn dt(&self) -> f64 {
        match self.time.tau {
            Some(tau) => (tau - 0.5) * self.dx().powi(2) / (3.0 * self.viscosity()),
            None => self.time.max_lattice_speed * self.dx() / self.reference.velocity,
        }
    }

    /// The reference velocity in lattice units.
    pub fn reference_lattice_speed(&self) -> f64 {
        self.reference.velocity * self.dt() / self.dx()
    }

    /// Lattice nodes along x and y.
    pub fn nodes(&self) -> [usize; 2] {
        let cells = |size: f64| (size * self.length_scale() / self.dx()).round() as usize;
        [cells(self.domain.size[0]), cells(self.domain.size[1])]
    }

    /// The refined patch's layout, if the scene has one (unchecked: see [`SceneConfig::check`]).
    pub fn patch_layout(&self) -> Option<PatchLayout> {
        let patch = self.domain.refined_patch.as_ref()?;
        let (scale, coarse_dx) = (self.length_scale(), 2.0 * self.dx());
        let coarse_nodes = self
            .domain
            .size
            .map(|size| (size * scale / coarse_dx).round().max(0.0) as usize);
        // The coarse node nearest to a position: node k lies at (k + 1/2) coarse_dx.
        let node = |v: f64| (v * scale / coarse_dx - 0.5).round().max(0.0) as usize;
        let origin = patch.from.map(node);
        let end = patch.to.map(node);
        let nodes = [0, 1].map(|a| 2 * end[a].saturating_sub(origin[a]) + 1);
        Some(PatchLayout {
            coarse_nodes,
            origin,
            nodes,
        })
    }

    /// Every speed the scene sets (the reference velocity, inlets, moving walls, towed bodies, the initial flow,
    /// the swimmers' surfaces), SI.
    fn imposed_speeds(&self) -> Vec<f64> {
        let v = self.velocity_scale();
        let mut speeds = vec![self.reference.velocity];
        for (_, edge) in self.domain.edges.named() {
            match edge {
                EdgeConfig::MovingWall { velocity } => {
                    speeds.push(velocity[0].hypot(velocity[1]) * v)
                }
                EdgeConfig::Inlet(inlet) => speeds.push(inlet.profile.peak() * v),
                _ => {}
            }
        }
        for body in &self.bodies {
            if let SceneBody::Cylinder(CylinderBody {
                motion: ObstacleMotion::Towed { velocity },
                ..
            }) = body
            {
                speeds.push(velocity[0].hypot(velocity[1]) * v);
            }
        }
        if let InitialFlow::Uniform { velocity } = self.initial {
            speeds.push(velocity[0].hypot(velocity[1]) * v);
        }
        for body in &self.bodies {
            if let SceneBody::Swimmer(s) = body
                && let Ok(kinematics) = wriggler_swimmer::Kinematics::new(&s.body)
            {
                // As the swimmer solver reckons it: the deformation's peak plus a body length per cycle.
                speeds.push(
                    crate::solver::peak_surface_speed(&kinematics, &s.gait, 64)
                        + s.body.length / wriggler_swimmer::Gait::period(&s.gait),
                );
            }
        }
        speeds
    }

    /// Every check that a scene can make before building its lattice: ranges, edges that pair, bodies that
    /// neither overlap nor leave the domain, settings that contradict each other. Each error names its
    /// field (`domain.edges.east`, `bodies[1].cylinder.centre`, ...).
    pub fn check(&self) -> Result<(), ConfigIssue> {
        positive("reference.length", self.reference.length)?;
        positive("reference.velocity", self.reference.velocity)?;
        match (self.fluid.viscosity, self.fluid.reynolds) {
            (Some(_), Some(_)) => {
                return Err(ConfigIssue::at(
                    "fluid",
                    "give either `viscosity` or `reynolds`, not both",
                ));
            }
            (None, None) => {
                return Err(ConfigIssue::at(
                    "fluid",
                    "give the fluid's `viscosity` (m^2/s) or the `reynolds` number of the reference scales",
                ));
            }
            (Some(nu), None) => positive("fluid.viscosity", nu)?,
            (None, Some(re)) => positive("fluid.reynolds", re)?,
        }
        positive("fluid.density", self.fluid.density)?;
        finite("fluid.gravity", &self.fluid.gravity)?;
        positive("domain.size[0]", self.domain.size[0])?;
        positive("domain.size[1]", self.domain.size[1])?;
        if !(4..=4096).contains(&self.domain.cells_per_length) {
            return Err(ConfigIssue::at(
                "domain.cells_per_length",
                format!("must be in 4..=4096, got {}", self.domain.cells_per_length),
            ));
        }
        let [nx, ny] = self.nodes();
        if nx < 3 || ny < 3 || nx * ny > 200_000_000 {
            return Err(ConfigIssue::at(
                "domain.size",
                format!(
                    "gives {nx} x {ny} lattice nodes: need at least 3 x 3 and at most 2e8 in all"
                ),
            ));
        }
        self.check_edges()?;
        self.check_patch()?;
        positive("time.duration", self.time.duration)?;
        let speed = self.time.max_lattice_speed;
        if !(speed.is_finite() && speed > 0.0 && speed <= MAX_LATTICE_SPEED) {
            return Err(ConfigIssue::at(
                "time.max_lattice_speed",
                format!("must be in (0, {MAX_LATTICE_SPEED}], got {speed}"),
            ));
        }
        if let Some(tau) = self.time.tau
            && !(MIN_TAU..=5.0).contains(&tau)
        {
            return Err(ConfigIssue::at(
                "time.tau",
                format!("must be in [{MIN_TAU}, 5], got {tau}"),
            ));
        }
        if let Some(steady) = &self.time.steady {
            positive("time.steady.tolerance", steady.tolerance)?;
            if self.bodies.is_empty() {
                return Err(ConfigIssue::at(
                    "time.steady",
                    "steadiness is judged by the bodies' forces: the scene has no body",
                ));
            }
        }
        self.check_lattice()?;
        if let InitialFlow::Uniform { velocity } = &self.initial {
            finite("initial.uniform.velocity", velocity)?;
        }
        if matches!(self.initial, InitialFlow::Inlet) {
            let inlets = self
                .domain
                .edges
                .named()
                .iter()
                .filter(|(_, e)| matches!(e, EdgeConfig::Inlet(_)))
                .count();
            let ramped = self
                .domain
                .edges
                .named()
                .iter()
                .any(|(_, e)| matches!(e, EdgeConfig::Inlet(inlet) if inlet.ramp > 0.0));
            if ramped {
                return Err(ConfigIssue::at(
                    "initial",
                    "`inlet` starts the flow at the inlet's full profile, but the inlet ramps up from rest:                      start at `rest` or drop the ramp",
                ));
            }
            if inlets != 1 {
                return Err(ConfigIssue::at(
                    "initial",
                    format!(
                        "`inlet` carries one inlet's profile across the domain; the scene has {inlets}"
                    ),
                ));
            }
        }
        if let Some(p) = &self.perturbation {
            if self.time.steady.is_some() {
                return Err(ConfigIssue::at(
                    "perturbation",
                    "a perturbation triggers unsteadiness; this scene runs to a steady state (time.steady)",
                ));
            }
            if !(p.amplitude.is_finite() && p.amplitude > 0.0 && p.amplitude <= 0.5) {
                return Err(ConfigIssue::at(
                    "perturbation.amplitude",
                    format!(
                        "must be in (0, 0.5] of the reference velocity, got {}",
                        p.amplitude
                    ),
                ));
            }
            if !(1..=64).contains(&p.modes) {
                return Err(ConfigIssue::at(
                    "perturbation.modes",
                    format!("must be in 1..=64, got {}", p.modes),
                ));
            }
        }
        self.collision
            .check()
            .map_err(|e| ConfigIssue::at(&format!("collision.{}", e.path), e.message))?;
        self.ib
            .check()
            .map_err(|e| ConfigIssue::at(&format!("ib.{}", e.path), e.message))?;
        let interval = self.sample.interval;
        let reference_time = self.reference.length / self.reference.velocity;
        let duration = self.time.duration * self.time_scale() / reference_time;
        if !(interval.is_finite() && interval > 0.0 && interval <= duration) {
            return Err(ConfigIssue::at(
                "sample.interval",
                format!(
                    "must be positive and at most the duration (in reference times), got {interval}"
                ),
            ));
        }
        self.check_bodies()
    }

    /// The index of the body `domain.refined_patch.follow` names, if it names one.
    pub fn followed_body(&self) -> Option<usize> {
        let id = self.domain.refined_patch.as_ref()?.follow.as_ref()?;
        (self.bodies.iter().enumerate()).position(|(i, body)| body.id(i) == *id)
    }

    /// A refined patch spans at least two coarse cells each way and lies two coarse nodes clear of each edge
    /// of the domain (its ring is rebuilt from the coarse nodes around it); `follow` names a body.
    fn check_patch(&self) -> Result<(), ConfigIssue> {
        let (Some(patch), Some(layout)) = (&self.domain.refined_patch, self.patch_layout()) else {
            return Ok(());
        };
        finite("domain.refined_patch.from", &patch.from)?;
        finite("domain.refined_patch.to", &patch.to)?;
        if let Some(id) = &patch.follow
            && self.followed_body().is_none()
        {
            let ids: Vec<String> = (self.bodies.iter().enumerate())
                .map(|(i, b)| format!("`{}`", b.id(i)))
                .collect();
            return Err(ConfigIssue::at(
                "domain.refined_patch.follow",
                format!(
                    "`{id}` is not the id of a body (the bodies: {})",
                    if ids.is_empty() {
                        "none".to_string()
                    } else {
                        ids.join(", ")
                    }
                ),
            ));
        }
        for axis in 0..2 {
            let name = ["x", "y"][axis];
            let (first, last) = (
                layout.origin[axis],
                layout.origin[axis] + layout.nodes[axis] / 2,
            );
            if patch.to[axis] <= patch.from[axis] || last < first + 2 {
                return Err(ConfigIssue::at(
                    "domain.refined_patch",
                    format!(
                        "must span at least two coarse cells ({} in the scene's units) along {name}, from `from` \
                         to `to`",
                        significant(4.0 * self.dx() / self.length_scale())
                    ),
                ));
            }
            if first < 2 || last + 2 >= layout.coarse_nodes[axis] {
                return Err(ConfigIssue::at(
                    "domain.refined_patch",
                    format!(
                        "along {name} it covers coarse nodes {first}..={last} of the domain's {}: keep it two \
                         coarse cells ({} in the scene's units) inside the domain",
                        layout.coarse_nodes[axis],
                        significant(4.0 * self.dx() / self.length_scale())
                    ),
                ));
            }
        }
        Ok(())
    }

    fn check_edges(&self) -> Result<(), ConfigIssue> {
        let edges = &self.domain.edges;
        for (a, b) in [("west", "east"), ("south", "north")] {
            let side = |name: &str| {
                edges
                    .named()
                    .into_iter()
                    .find(|(n, _)| *n == name)
                    .map(|(_, e)| e)
                    .expect("four named edges")
            };
            let (ea, eb) = (side(a), side(b));
            let periodic = |e: &EdgeConfig| matches!(e, EdgeConfig::Periodic);
            if periodic(ea) != periodic(eb) {
                let (lone, other, what) = if periodic(ea) { (a, b, eb) } else { (b, a, ea) };
                return Err(ConfigIssue::at(
                    &format!("domain.edges.{other}"),
                    format!(
                        "the {lone} edge is periodic, so the {other} edge must be periodic too, not {}",
                        edge_name(what)
                    ),
                ));
            }
        }
        for (name, edge) in edges.named() {
            let at = |field: &str| format!("domain.edges.{name}.{field}");
            match edge {
                EdgeConfig::MovingWall { velocity } => {
                    finite(&at("moving-wall.velocity"), velocity)?
                }
                EdgeConfig::Inlet(inlet) => {
                    if !(inlet.ramp.is_finite() && inlet.ramp >= 0.0) {
                        return Err(ConfigIssue::at(
                            &at("inlet.ramp"),
                            format!("must be zero or positive, got {}", inlet.ramp),
                        ));
                    }
                    match &inlet.profile {
                        InletProfile::Uniform { speed } => {
                            finite(&at("inlet.profile.uniform.speed"), &[*speed])?
                        }
                        InletProfile::Parabolic { max_speed } => {
                            finite(&at("inlet.profile.parabolic.max_speed"), &[*max_speed])?
                        }
                        InletProfile::Given { points } => {
                            let path = at("inlet.profile.given.points");
                            if points.len() < 2 {
                                return Err(ConfigIssue::at(&path, "give at least two points"));
                            }
                            finite(&path, &points.iter().flatten().copied().collect::<Vec<_>>())?;
                            if points.windows(2).any(|w| w[1][0] <= w[0][0]) {
                                return Err(ConfigIssue::at(
                                    &path,
                                    "positions along the edge must increase",
                                ));
                            }
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The lattice the scene derives must be stable: tau above the limit, every imposed speed below the
    /// low-Mach limit.
    fn check_lattice(&self) -> Result<(), ConfigIssue> {
        let (dx, dt) = (self.dx(), self.dt());
        let tau = 0.5 + 3.0 * self.viscosity() * dt / (dx * dx);
        if tau.is_nan() || tau < MIN_TAU {
            return Err(ConfigIssue::at(
                "domain.cells_per_length",
                format!(
                    "the relaxation time tau = {tau:.5} is below {MIN_TAU} (unstable): raise time.max_lattice_speed, \
                     lower domain.cells_per_length, or raise the viscosity"
                ),
            ));
        }
        if self.domain.refined_patch.is_some() {
            use crate::lattice::refinement::{TAU_ONE_MARGIN, coarse_tau};
            let coarse = coarse_tau(tau);
            if coarse < MIN_TAU {
                return Err(ConfigIssue::at(
                    "domain.refined_patch",
                    format!(
                        "the coarse lattice around the patch relaxes at tau = {coarse:.5}, below {MIN_TAU} (the \
                         patch's tau = {tau:.5}): raise domain.cells_per_length or time.max_lattice_speed, or drop \
                         the refinement"
                    ),
                ));
            }
            if (tau - 1.0).abs() < TAU_ONE_MARGIN || (coarse - 1.0).abs() < TAU_ONE_MARGIN {
                return Err(ConfigIssue::at(
                    "domain.refined_patch",
                    format!(
                        "the patch's tau = {tau:.4} and the coarse tau = {coarse:.4} must both stay \
                         {TAU_ONE_MARGIN} or more away from 1 (the stored populations carry no strain rate there): \
                         change time.max_lattice_speed"
                    ),
                ));
            }
        }
        let peak = self.imposed_speeds().into_iter().fold(0.0, f64::max) * dt / dx;
        if peak > MAX_LATTICE_SPEED {
            return Err(ConfigIssue::at(
                "time.max_lattice_speed",
                format!(
                    "the fastest speed the scene imposes is {peak:.4} lattice units (Mach {:.3}), above \
                     {MAX_LATTICE_SPEED}: lower time.max_lattice_speed (or time.tau)",
                    peak / SOUND_SPEED
                ),
            ));
        }
        Ok(())
    }

    /// Bodies: sizes, densities, unique ids, inside the domain (with the kernel's reach to spare from every
    /// edge that is not periodic), apart from each other by two lattice spacings.
    fn check_bodies(&self) -> Result<(), ConfigIssue> {
        let scale = self.length_scale();
        let dx = self.dx();
        let size = [self.domain.size[0] * scale, self.domain.size[1] * scale];
        let periodic = [
            matches!(self.domain.edges.west, EdgeConfig::Periodic),
            matches!(self.domain.edges.south, EdgeConfig::Periodic),
        ];
        let reach = (self.ib.kernel.radius() + 1.0) * dx;
        let mut ids: Vec<String> = Vec::new();
        let mut outlines: Vec<Vec<Vector2<f64>>> = Vec::new();
        for (i, body) in self.bodies.iter().enumerate() {
            let kind = body.kind();
            let at = |field: &str| format!("bodies[{i}].{kind}.{field}");
            let id = body.id(i);
            if id.is_empty() || id.contains(['\'', '"', '/']) {
                return Err(ConfigIssue::at(
                    &at("id"),
                    format!("`{id}` is not a usable id"),
                ));
            }
            if let Some(j) = ids.iter().position(|other| *other == id) {
                return Err(ConfigIssue::at(
                    &at("id"),
                    format!("`{id}` is the id of bodies[{j}] too"),
                ));
            }
            ids.push(id);
            let (outline, field) = match body {
                SceneBody::Cylinder(c) => {
                    finite(&at("centre"), &c.centre)?;
                    positive(&at("diameter"), c.diameter)?;
                    if c.diameter * scale < 3.0 * dx {
                        return Err(ConfigIssue::at(
                            &at("diameter"),
                            format!(
                                "spans {:.2} lattice spacings; at least 3 are needed (raise domain.cells_per_length)",
                                c.diameter * scale / dx
                            ),
                        ));
                    }
                    match &c.motion {
                        ObstacleMotion::Fixed => {}
                        ObstacleMotion::Towed { velocity } => {
                            finite(&at("motion.towed.velocity"), velocity)?
                        }
                        ObstacleMotion::Free { density } => {
                            positive(&at("motion.free.density"), *density)?
                        }
                    }
                    let r = 0.5 * c.diameter * scale;
                    let centre = [c.centre[0] * scale, c.centre[1] * scale];
                    let outline = (0..64)
                        .map(|k| {
                            let a = std::f64::consts::TAU * f64::from(k) / 64.0;
                            Vector2::new(centre[0] + r * a.cos(), centre[1] + r * a.sin())
                        })
                        .collect();
                    (outline, "centre")
                }
                SceneBody::Swimmer(s) => {
                    finite(&at("position"), &s.position)?;
                    finite(&at("heading"), &[s.heading])?;
                    s.body
                        .validate()
                        .map_err(|e| ConfigIssue::at(&at("body"), e.to_string()))?;
                    s.gait
                        .validate()
                        .map_err(|e| ConfigIssue::at(&at("gait"), e.to_string()))?;
                    let kinematics = wriggler_swimmer::Kinematics::new(&s.body)
                        .map_err(|e| ConfigIssue::at(&at("body"), e.to_string()))?;
                    let swimmer = crate::flow::Swimmer::new(
                        kinematics,
                        &s.gait,
                        [s.position[0] * scale, s.position[1] * scale],
                        s.heading,
                    );
                    (swimmer.body.world_outline(), "position")
                }
            };
            for p in &outline {
                for axis in 0..2 {
                    if !periodic[axis] && (p[axis] < reach || p[axis] > size[axis] - reach) {
                        return Err(ConfigIssue::at(
                            &at(field),
                            format!(
                                "the body reaches {} m in {}, outside the domain (0 to {} m, with the kernel's \
                                 reach of {:.2e} m kept clear of each non-periodic edge)",
                                significant(p[axis]),
                                ["x", "y"][axis],
                                significant(size[axis]),
                                reach
                            ),
                        ));
                    }
                }
            }
            if let Some(layout) = self.patch_layout() {
                // The supports stay off the patch's ring, which is rebuilt from the coarse lattice each step.
                let first = layout.first_node(dx);
                let clear = reach + dx;
                for p in &outline {
                    for axis in 0..2 {
                        let last = first[axis] + (layout.nodes[axis] - 1) as f64 * dx;
                        if p[axis] < first[axis] + clear || p[axis] > last - clear {
                            return Err(ConfigIssue::at(
                                &at(field),
                                format!(
                                    "the body reaches {} m in {}, outside the refined patch \
                                     (domain.refined_patch: {} to {} m after rounding to coarse nodes, with \
                                     {:.2e} m kept clear of its edge), where the bodies live",
                                    significant(p[axis]),
                                    ["x", "y"][axis],
                                    significant(first[axis]),
                                    significant(last),
                                    clear
                                ),
                            ));
                        }
                    }
                }
            }
            for (j, other) in outlines.iter().enumerate() {
                if outlines_overlap(&outline, other, 2.0 * dx) {
                    return Err(ConfigIssue::at(
                        &at(field),
                        format!(
                            "bodies[{i}] overlaps bodies[{j}] (or comes within two lattice spacings of it)"
                        ),
                    ));
                }
            }
            outlines.push(outline);
        }
        Ok(())
    }
}

impl InletProfile {
    /// The profile's largest speed.
    pub fn peak(&self) -> f64 {
        match self {
            InletProfile::Uniform { speed } => speed.abs(),
            InletProfile::Parabolic { max_speed } => max_speed.abs(),
            InletProfile::Given { points } => points.iter().map(|p| p[1].abs()).fold(0.0, f64::max),
        }
    }

    /// The speed at `s` along an edge of length `length` (both in the scene's units).
    pub fn speed_at(&self, s: f64, length: f64) -> f64 {
        match self {
            InletProfile::Uniform { speed } => *speed,
            InletProfile::Parabolic { max_speed } => {
                4.0 * max_speed * s * (length - s) / (length * length)
            }
            InletProfile::Given { points } => {
                let first = points[0];
                let last = points[points.len() - 1];
                if s <= first[0] {
                    return first[1];
                }
                if s >= last[0] {
                    return last[1];
                }
                let k = points.windows(2).position(|w| s <= w[1][0]).unwrap_or(0);
                let (a, b) = (points[k], points[k + 1]);
                a[1] + (b[1] - a[1]) * (s - a[0]) / (b[0] - a[0])
            }
        }
    }
}

/// A short name of an edge kind for messages.
fn edge_name(edge: &EdgeConfig) -> &'static str {
    match edge {
        EdgeConfig::Periodic => "periodic",
        EdgeConfig::Wall => "a wall",
        EdgeConfig::MovingWall { .. } => "a moving wall",
        EdgeConfig::FreeSlip => "free-slip",
        EdgeConfig::Outlet => "an outlet",
        EdgeConfig::Inlet(_) => "an inlet",
    }
}

/// Whether two closed outlines (polygons, m) overlap or come within `clearance` of each other.
fn outlines_overlap(a: &[Vector2<f64>], b: &[Vector2<f64>], clearance: f64) -> bool {
    a.iter().any(|p| inside_polygon(b, [p.x, p.y]))
        || b.iter().any(|p| inside_polygon(a, [p.x, p.y]))
        || a.iter()
            .any(|p| b.iter().any(|q| (p - q).norm() < clearance))
}

/// `value` to four significant digits, for messages about lengths that may be metres or millimetres.
fn significant(value: f64) -> String {
    if value == 0.0 || !value.is_finite() {
        return format!("{value}");
    }
    let decimals = (3 - value.abs().log10().floor() as i32).max(0) as usize;
    format!("{value:.decimals$}")
}
