//! Runs the IB-LBM's validation cases (the "Validation ladder" of `shared/notes/physics.md`) and compares each
//! with its reference value: that is this module's one job.
//!
//! - [`taylor_green`], [`taylor_green_convergence`]: decaying Taylor-Green vortex in a periodic box, L2
//!   velocity error against the analytic decay under diffusive scaling, and the observed order.
//! - [`poiseuille`], [`poiseuille_suite`]: body-force-driven channel between halfway bounce-back walls,
//!   against the parabola (TRT with magic 3/16 is exact; BGK has a tau-dependent wall slip).
//! - [`dfg_2d1`]: Schaefer-Turek DFG 2D-1 (steady cylinder in a channel, Re = 20) with a fixed immersed-boundary
//!   cylinder: drag and lift coefficients and the pressure drop against the 1996 reference values.
//! - [`towed_cylinder`]: the Galilean check, a cylinder towed through fluid at rest against fluid streaming
//!   past a fixed cylinder in the same periodic box.
//!
//! Every result turns into [`ValidationRow`]s (measured value, reference, relative error, acceptance
//! interval). The `analysis/lbm-validation` plugin ([`LbmValidation`]) runs one case from a pipeline,
//! writes a Markdown report and appends the rows to the lake table `validation`.

use crate::flow::{Body, Flow, FlowError, Motion, cylinder};
use crate::ib::IbConfig;
use crate::lattice::{Edge, Edges, Lattice, LatticeError, Rates};
use crate::solver::{CollisionConfig, CollisionModel};
use crate::units::Units;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use wriggler_lake::arrow::array::{ArrayRef, BooleanArray, Float64Array, StringArray, UInt64Array};
use wriggler_lake::arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_lake::layout::META_CONFIG_HASH;
use wriggler_lake::{Lake, LakeError};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, register_plugin,
};

/// Why a validation case could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaseError {
    /// The lattice could not be built.
    #[error(transparent)]
    Lattice(#[from] LatticeError),
    /// The coupled step failed.
    #[error(transparent)]
    Flow(#[from] FlowError),
    /// The populations became NaN or infinite.
    #[error("{case}: the flow diverged after {steps} steps")]
    Diverged {
        /// Which case.
        case: &'static str,
        /// Steps taken.
        steps: u64,
    },
    /// Settings that cannot describe the case.
    #[error("{0}")]
    Invalid(String),
    /// Stopped by the caller (Ctrl-C in a pipeline).
    #[error("interrupted")]
    Interrupted,
}

/// One compared quantity: a row of the report and of the lake table `validation`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ValidationRow {
    /// `taylor-green`, `poiseuille`, `dfg-2d-1` or `towed-cylinder`.
    pub case: String,
    /// What was measured.
    pub quantity: String,
    /// Resolution: nodes per side (Taylor-Green), channel nodes (Poiseuille), cells per diameter (cylinders).
    pub resolution: u64,
    /// Measured value.
    pub value: f64,
    /// Reference value, where there is one.
    pub reference: Option<f64>,
    /// |value - reference| / |reference|, or the error norm itself for error quantities.
    pub relative_error: Option<f64>,
    /// Lower end of the acceptance interval.
    pub lower: Option<f64>,
    /// Upper end of the acceptance interval.
    pub upper: Option<f64>,
    /// Whether the value lies in [lower, upper] (None without an interval).
    pub within: Option<bool>,
}

impl ValidationRow {
    fn new(case: &str, quantity: impl Into<String>, resolution: u64, value: f64) -> Self {
        Self {
            case: case.to_string(),
            quantity: quantity.into(),
            resolution,
            value,
            reference: None,
            relative_error: None,
            lower: None,
            upper: None,
            within: None,
        }
    }

    fn against(mut self, reference: f64) -> Self {
        self.reference = Some(reference);
        self.relative_error = Some(relative(self.value, reference));
        self
    }

    fn error(mut self, relative_error: f64) -> Self {
        self.relative_error = Some(relative_error);
        self
    }

    fn interval(mut self, lower: f64, upper: f64) -> Self {
        self.lower = Some(lower);
        self.upper = Some(upper);
        self.within = Some(self.value >= lower && self.value <= upper);
        self
    }
}

fn relative(value: f64, reference: f64) -> f64 {
    (value - reference).abs() / reference.abs()
}

// ---------------------------------------------------------------------------------------------------------
// Taylor-Green vortex
// ---------------------------------------------------------------------------------------------------------

/// Settings of the Taylor-Green case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TaylorGreenSettings {
    /// Nodes per side of the periodic box, one run each. Default [16, 32, 64].
    pub resolutions: Vec<usize>,
    /// Relaxation time, the same at every resolution (diffusive scaling). Default 0.8.
    pub tau: f64,
    /// TRT magic parameter. Default 1/4.
    pub magic: f64,
    /// Reynolds number U n / nu, the same at every resolution, so the lattice velocity falls as 1/n. Default 10.
    pub reynolds: f64,
    /// Compare after this fraction of the decay time 1 / (2 nu k^2) (the amplitude has then fallen to
    /// exp(-fraction)). Default 0.5.
    pub decay_fraction: f64,
    /// Acceptance interval of the observed order. Default [1.8, 2.2].
    pub order_interval: [f64; 2],
}

impl Default for TaylorGreenSettings {
    fn default() -> Self {
        Self {
            resolutions: vec![16, 32, 64],
            tau: 0.8,
            magic: 0.25,
            reynolds: 10.0,
            decay_fraction: 0.5,
            order_interval: [1.8, 2.2],
        }
    }
}

/// One Taylor-Green run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaylorGreenResult {
    /// Nodes per side.
    pub n: usize,
    /// Relaxation time.
    pub tau: f64,
    /// Initial velocity amplitude (lattice units).
    pub velocity: f64,
    /// Time steps run.
    pub steps: u64,
    /// Relative L2 norm of the velocity error: sqrt(sum |u - u_exact|^2 / sum |u_exact|^2).
    pub l2_error: f64,
    /// Measured amplitude (projection of the velocity on the initial mode) over the initial amplitude.
    pub decay: f64,
    /// Analytic amplitude ratio exp(-2 nu k^2 t).
    pub decay_reference: f64,
    /// |decay - decay_reference| / decay_reference.
    pub decay_error: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// The Taylor-Green runs at several resolutions and the order of convergence they show.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaylorGreenConvergence {
    /// One run per resolution, coarsest first.
    pub runs: Vec<TaylorGreenResult>,
    /// Order between consecutive resolutions: log(e_i / e_{i+1}) / log(n_{i+1} / n_i).
    pub pairwise_orders: Vec<f64>,
    /// Least-squares slope of -log e against log n over all runs.
    pub order: f64,
    /// Acceptance interval of the order.
    pub order_interval: [f64; 2],
}

/// Decaying Taylor-Green vortex on a periodic `n` x `n` lattice:
/// u = -U cos(kx) sin(ky), v = U sin(kx) cos(ky), k = 2 pi / n, with the matching pressure
/// p = -U^2/4 (cos 2kx + cos 2ky) in the initial density, run for `decay_fraction` of the decay time and
/// compared with the analytic field times exp(-2 nu k^2 t).
pub fn taylor_green(
    n: usize,
    settings: &TaylorGreenSettings,
) -> Result<TaylorGreenResult, CaseError> {
    let start = Instant::now();
    if n < 4 {
        return Err(CaseError::Invalid(format!(
            "taylor-green: n must be at least 4, got {n}"
        )));
    }
    let rates = Rates::trt(settings.tau, settings.magic);
    let nu = rates.viscosity();
    let k = TAU / n as f64;
    let u0 = settings.reynolds * nu / n as f64;
    let mut lattice = Lattice::new(n, n, Edges::periodic(), rates)?;
    let shape = |x: usize, y: usize| {
        let (kx, ky) = (k * x as f64, k * y as f64);
        (-kx.cos() * ky.sin(), kx.sin() * ky.cos())
    };
    lattice.fill_equilibrium(|x, y| {
        let (ex, ey) = shape(x, y);
        let (kx, ky) = (k * x as f64, k * y as f64);
        let p = -0.25 * u0 * u0 * ((2.0 * kx).cos() + (2.0 * ky).cos());
        (1.0 + 3.0 * p, u0 * ex, u0 * ey)
    });
    let decay_time = 1.0 / (2.0 * nu * k * k);
    let steps = (settings.decay_fraction * decay_time).round().max(1.0) as u64;
    for _ in 0..steps {
        lattice.step();
    }
    if !lattice.all_finite() {
        return Err(CaseError::Diverged {
            case: "taylor-green",
            steps,
        });
    }
    let decay_reference = (-2.0 * nu * k * k * steps as f64).exp();
    let (mut err2, mut ref2, mut proj, mut norm2) = (0.0, 0.0, 0.0, 0.0);
    for y in 0..n {
        for x in 0..n {
            let (_, ux, uy) = lattice.moments(x, y);
            let (ex, ey) = shape(x, y);
            let (ax, ay) = (u0 * decay_reference * ex, u0 * decay_reference * ey);
            err2 += (ux - ax).powi(2) + (uy - ay).powi(2);
            ref2 += ax * ax + ay * ay;
            proj += ux * ex + uy * ey;
            norm2 += ex * ex + ey * ey;
        }
    }
    let decay = proj / norm2 / u0;
    Ok(TaylorGreenResult {
        n,
        tau: settings.tau,
        velocity: u0,
        steps,
        l2_error: (err2 / ref2).sqrt(),
        decay,
        decay_reference,
        decay_error: relative(decay, decay_reference),
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// [`taylor_green`] at every resolution of `settings` and the observed order of the L2 error.
pub fn taylor_green_convergence(
    settings: &TaylorGreenSettings,
) -> Result<TaylorGreenConvergence, CaseError> {
    let mut resolutions = settings.resolutions.clone();
    resolutions.sort_unstable();
    resolutions.dedup();
    if resolutions.len() < 2 {
        return Err(CaseError::Invalid(
            "taylor-green: the order needs at least two resolutions".into(),
        ));
    }
    let runs = resolutions
        .iter()
        .map(|&n| taylor_green(n, settings))
        .collect::<Result<Vec<_>, _>>()?;
    let pairwise_orders = runs
        .windows(2)
        .map(|w| (w[0].l2_error / w[1].l2_error).ln() / (w[1].n as f64 / w[0].n as f64).ln())
        .collect();
    let points: Vec<(f64, f64)> = runs
        .iter()
        .map(|r| ((r.n as f64).ln(), r.l2_error.ln()))
        .collect();
    Ok(TaylorGreenConvergence {
        runs,
        pairwise_orders,
        order: -slope(&points),
        order_interval: settings.order_interval,
    })
}

/// Least-squares slope of y over x.
fn slope(points: &[(f64, f64)]) -> f64 {
    let m = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (sx / m, sy / m);
    let (num, den) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    num / den
}

impl TaylorGreenConvergence {
    /// The rows of the report and table.
    pub fn rows(&self) -> Vec<ValidationRow> {
        const CASE: &str = "taylor-green";
        let mut rows = Vec::new();
        for r in &self.runs {
            rows.push(
                ValidationRow::new(CASE, "velocity_l2_error", r.n as u64, r.l2_error)
                    .error(r.l2_error),
            );
            rows.push(
                ValidationRow::new(CASE, "amplitude_decay", r.n as u64, r.decay)
                    .against(r.decay_reference),
            );
        }
        let finest = self.runs.last().map_or(0, |r| r.n as u64);
        rows.push(
            ValidationRow::new(CASE, "observed_order", finest, self.order)
                .against(2.0)
                .interval(self.order_interval[0], self.order_interval[1]),
        );
        rows
    }
}

// ---------------------------------------------------------------------------------------------------------
// Poiseuille channel
// ---------------------------------------------------------------------------------------------------------

/// Settings of the Poiseuille case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PoiseuilleSettings {
    /// Nodes across the channel (the halfway walls make the width H = ny). Default 16.
    pub ny: usize,
    /// Relaxation times, each run with TRT and with BGK. Default [0.6, 0.8, 1.0, 1.5].
    pub taus: Vec<f64>,
    /// TRT magic parameter. Default 3/16 (exact halfway walls).
    pub magic: f64,
    /// Centreline velocity of the analytic profile (lattice units); sets the body force. Default 0.05.
    pub max_velocity: f64,
    /// Largest TRT error accepted. Default 1e-10.
    pub trt_tolerance: f64,
}

impl Default for PoiseuilleSettings {
    fn default() -> Self {
        Self {
            ny: 16,
            taus: vec![0.6, 0.8, 1.0, 1.5],
            magic: 3.0 / 16.0,
            max_velocity: 0.05,
            trt_tolerance: 1e-10,
        }
    }
}

/// One Poiseuille run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoiseuilleResult {
    /// Nodes across the channel.
    pub ny: usize,
    /// Relaxation time.
    pub tau: f64,
    /// The collision.
    pub collision: CollisionConfig,
    /// Body force density (lattice units).
    pub gravity: f64,
    /// Steps to the steady state.
    pub steps: u64,
    /// Measured velocity at the node nearest the centreline.
    pub centre_velocity: f64,
    /// Analytic velocity there.
    pub centre_reference: f64,
    /// max_y |u(y) - u_exact(y)| / max_y u_exact(y).
    pub max_relative_error: f64,
    /// The error bounce-back theory predicts: the walls add a uniform slip (16 Lambda - 3) g / (24 nu), i.e.
    /// |16 Lambda - 3| / (3 H^2) of the peak, with Lambda the magic parameter ((tau - 1/2)^2 for BGK).
    pub predicted_error: f64,
}

/// The Poiseuille runs of one channel width.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoiseuilleSuite {
    /// TRT runs, one per tau.
    pub trt: Vec<PoiseuilleResult>,
    /// BGK runs, one per tau.
    pub bgk: Vec<PoiseuilleResult>,
    /// Largest TRT error accepted.
    pub trt_tolerance: f64,
}

/// Channel periodic in x (3 nodes), halfway bounce-back walls south and north, driven by the body force
/// g = 8 nu U / H^2, run from the analytic profile to the steady state (the largest velocity change over 100
/// steps below 1e-13 U, at most 100 H^2 / nu steps), and compared with u(y) = g/(2 nu) (y + 1/2)(H - y - 1/2),
/// H = ny. (A tighter criterion does not help: once converged, round-off makes the mass drift by about 1e-19
/// per node and step at some tau, so the state creeps instead of settling on a fixed point.)
pub fn poiseuille(
    ny: usize,
    tau: f64,
    collision: CollisionConfig,
    max_velocity: f64,
) -> Result<PoiseuilleResult, CaseError> {
    if ny < 3 {
        return Err(CaseError::Invalid(format!(
            "poiseuille: ny must be at least 3, got {ny}"
        )));
    }
    let rates = collision.rates(tau);
    let nu = rates.viscosity();
    let h = ny as f64;
    let g = 8.0 * nu * max_velocity / (h * h);
    let exact = |y: usize| {
        let s = y as f64 + 0.5;
        g / (2.0 * nu) * s * (h - s)
    };
    let wall = Edge::Wall {
        velocity: [0.0, 0.0],
    };
    let edges = Edges {
        west: Edge::Periodic,
        east: Edge::Periodic,
        south: wall.clone(),
        north: wall,
    };
    let nx = 3;
    let mut lattice = Lattice::new(nx, ny, edges, rates)?;
    lattice.body_force = [g, 0.0];
    lattice.fill_equilibrium(|_, y| (1.0, exact(y), 0.0));
    let profile = |lattice: &Lattice| (0..ny).map(|y| lattice.moments(1, y).1).collect::<Vec<_>>();
    let mut previous = profile(&lattice);
    let cap = (100.0 * h * h / nu).ceil() as u64;
    let mut steps = 0;
    loop {
        for _ in 0..100 {
            lattice.step();
        }
        steps += 100;
        let now = profile(&lattice);
        if !now.iter().all(|v| v.is_finite()) {
            return Err(CaseError::Diverged {
                case: "poiseuille",
                steps,
            });
        }
        let change = now
            .iter()
            .zip(&previous)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        previous = now;
        if change < 1e-13 * max_velocity || steps >= cap {
            break;
        }
    }
    let peak = exact((ny - 1) / 2).max(exact(ny / 2));
    let max_relative_error = previous
        .iter()
        .enumerate()
        .map(|(y, u)| (u - exact(y)).abs())
        .fold(0.0, f64::max)
        / peak;
    let centre = ny / 2;
    let lambda = (1.0 / rates.plus - 0.5) * (1.0 / rates.minus - 0.5);
    Ok(PoiseuilleResult {
        predicted_error: (16.0 * lambda - 3.0).abs() / (3.0 * h * h),
        ny,
        tau,
        collision,
        gravity: g,
        steps,
        centre_velocity: previous[centre],
        centre_reference: exact(centre),
        max_relative_error,
    })
}

/// [`poiseuille`] with TRT (magic of `settings`) and BGK at every tau of `settings`.
pub fn poiseuille_suite(settings: &PoiseuilleSettings) -> Result<PoiseuilleSuite, CaseError> {
    let run = |collision: CollisionConfig| {
        settings
            .taus
            .iter()
            .map(|&tau| poiseuille(settings.ny, tau, collision, settings.max_velocity))
            .collect::<Result<Vec<_>, _>>()
    };
    Ok(PoiseuilleSuite {
        trt: run(CollisionConfig {
            model: CollisionModel::Trt,
            magic: settings.magic,
        })?,
        bgk: run(CollisionConfig {
            model: CollisionModel::Bgk,
            ..CollisionConfig::default()
        })?,
        trt_tolerance: settings.trt_tolerance,
    })
}

impl PoiseuilleSuite {
    /// The rows of the report and table: the centreline velocity against the parabola, with the largest
    /// relative error over the profile as the error; TRT rows carry the acceptance interval.
    pub fn rows(&self) -> Vec<ValidationRow> {
        const CASE: &str = "poiseuille";
        let mut rows = Vec::new();
        for r in self.trt.iter().chain(&self.bgk) {
            let mut row = ValidationRow::new(
                CASE,
                format!("centre_velocity[{},tau={}]", r.collision.label(), r.tau),
                r.ny as u64,
                r.centre_velocity,
            );
            row.reference = Some(r.centre_reference);
            row.relative_error = Some(r.max_relative_error);
            if r.collision.model == CollisionModel::Trt {
                let band = self.trt_tolerance * r.centre_reference;
                row.lower = Some(r.centre_reference - band);
                row.upper = Some(r.centre_reference + band);
                row.within = Some(r.max_relative_error <= self.trt_tolerance);
            }
            rows.push(row);
        }
        rows
    }
}

// ---------------------------------------------------------------------------------------------------------
// Schaefer-Turek DFG 2D-1
// ---------------------------------------------------------------------------------------------------------

/// DFG 2D-1 reference drag coefficient (Schaefer & Turek 1996, refined by later studies).
pub const DFG_DRAG: f64 = 5.5795;
/// DFG 2D-1 reference lift coefficient.
pub const DFG_LIFT: f64 = 0.010619;
/// DFG 2D-1 reference pressure difference between the front and back of the cylinder (Pa, rho = 1).
pub const DFG_PRESSURE_DROP: f64 = 0.11752;
/// The 1996 acceptance interval of the drag coefficient.
pub const DFG_DRAG_INTERVAL: [f64; 2] = [5.57, 5.59];
/// The 1996 acceptance interval of the lift coefficient.
pub const DFG_LIFT_INTERVAL: [f64; 2] = [0.0104, 0.0110];
/// The 1996 acceptance interval of the pressure difference.
pub const DFG_PRESSURE_INTERVAL: [f64; 2] = [0.1172, 0.1176];

/// Settings of the DFG 2D-1 case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DfgSettings {
    /// Lattice cells per cylinder diameter, one run each; the channel height 0.41 spans round(4.1 x this)
    /// cells. Default [10].
    pub cells_per_diameter: Vec<usize>,
    /// Peak inflow velocity U_max in lattice units; sets the time step and with it tau = 0.5 + 3 U_mean D_cells / 20
    /// (U_mean = 2/3 U_max, Re = 20), e.g. 0.575 at D = 10 and 0.8 at D = 40 with the default.
    /// Default 0.075.
    pub max_velocity: f64,
    /// TRT magic parameter. Default 3/16.
    pub magic: f64,
    /// Steady when the drag coefficient changes by less than this (relative) over one characteristic time
    /// D / U_mean. Default 1e-5.
    pub tolerance: f64,
    /// Stop after this many characteristic times D / U_mean even if not steady. Default 150.
    pub max_time: f64,
    /// Immersed-boundary forcing.
    pub ib: IbConfig,
}

impl Default for DfgSettings {
    fn default() -> Self {
        Self {
            cells_per_diameter: vec![10],
            max_velocity: 0.075,
            magic: 3.0 / 16.0,
            tolerance: 1e-5,
            max_time: 150.0,
            ib: IbConfig::default(),
        }
    }
}

/// One DFG 2D-1 run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DfgResult {
    /// Requested cells per diameter.
    pub cells_per_diameter: usize,
    /// Cylinder diameter in lattice spacings (0.1 / dx).
    pub diameter_cells: f64,
    /// Lattice nodes [x, y].
    pub nodes: [usize; 2],
    /// Lattice spacing (m) and time step (s).
    pub dx: f64,
    /// Time step (s).
    pub dt: f64,
    /// Relaxation time.
    pub tau: f64,
    /// Steps run.
    pub steps: u64,
    /// Whether the steadiness criterion was met before the step cap.
    pub converged: bool,
    /// Relative change of C_D over the last characteristic time.
    pub last_change: f64,
    /// Drag coefficient 2 F_x / (rho U_mean^2 D).
    pub drag: f64,
    /// Lift coefficient 2 F_y / (rho U_mean^2 D).
    pub lift: f64,
    /// p(0.15, 0.2) - p(0.25, 0.2) (Pa).
    pub pressure_drop: f64,
    /// The same with each surface pressure extrapolated linearly from 2 dx and 4 dx outside the cylinder
    /// along the axis (outside the delta kernel's reach), free of the smearing across the surface.
    pub pressure_drop_outside: f64,
    /// Drag coefficient from the surface (marker) force alone, without the enclosed-fluid term.
    pub surface_drag: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// Schaefer-Turek DFG 2D-1 at `cells_per_diameter`: channel 2.2 x 0.41 m with no-slip walls south and north,
/// cylinder D = 0.1 at (0.2, 0.2), nu = 1e-3, rho = 1, parabolic inflow with U_max = 0.3 m/s on the west
/// (velocity bounce-back, the profile taken at the node heights), pressure outlet east, fixed
/// immersed-boundary cylinder. The halfway walls lie at y = 0 and y = 0.41 (node j at (j + 1/2) dx), the
/// inlet at x = 0. Runs from the inflow profile everywhere to the steady state.
pub fn dfg_2d1(cells_per_diameter: usize, settings: &DfgSettings) -> Result<DfgResult, CaseError> {
    dfg_2d1_until(cells_per_diameter, settings, &|| false)
}

/// [`dfg_2d1`], polling `stop` every characteristic time ([`CaseError::Interrupted`] when it says so).
pub fn dfg_2d1_until(
    cells_per_diameter: usize,
    settings: &DfgSettings,
    stop: &dyn Fn() -> bool,
) -> Result<DfgResult, CaseError> {
    let start = Instant::now();
    const HEIGHT: f64 = 0.41;
    const LENGTH: f64 = 2.2;
    const DIAMETER: f64 = 0.1;
    const CENTRE: [f64; 2] = [0.2, 0.2];
    const NU: f64 = 1e-3;
    const U_MAX: f64 = 0.3;
    const RHO: f64 = 1.0;
    if cells_per_diameter < 4 {
        return Err(CaseError::Invalid(format!(
            "dfg-2d-1: cells_per_diameter must be at least 4, got {cells_per_diameter}"
        )));
    }
    let ny = (HEIGHT / DIAMETER * cells_per_diameter as f64).round() as usize;
    let dx = HEIGHT / ny as f64;
    let nx = (LENGTH / dx).round() as usize;
    let dt = settings.max_velocity * dx / U_MAX;
    let units = Units {
        dx,
        dt,
        density: RHO,
    };
    let tau = units.tau(NU);
    let u_max = settings.max_velocity;
    let u_mean = 2.0 / 3.0 * U_MAX;
    let diameter_cells = DIAMETER / dx;
    let profile = |j: usize| {
        let y = (j as f64 + 0.5) * dx;
        4.0 * u_max * y * (HEIGHT - y) / (HEIGHT * HEIGHT)
    };
    let wall = Edge::Wall {
        velocity: [0.0, 0.0],
    };
    let edges = Edges {
        west: Edge::Inlet {
            velocity: (0..ny).map(|j| [profile(j), 0.0]).collect(),
        },
        east: Edge::Outflow,
        south: wall.clone(),
        north: wall,
    };
    let mut lattice = Lattice::new(nx, ny, edges, Rates::trt(tau, settings.magic))?;
    lattice.fill_equilibrium(|_, j| (1.0, profile(j), 0.0));
    let origin = [0.5 * dx, 0.5 * dx];
    let mut flow = Flow::new(lattice, units, origin, settings.ib.clone());
    flow.reference_speed = u_max;
    flow.add(Body::Cylinder(cylinder(
        CENTRE,
        0.5 * DIAMETER,
        Motion::Fixed,
        dx,
        RHO,
        settings.ib.retraction,
    )));
    let coefficient = 2.0 / (RHO * u_mean * u_mean * DIAMETER);
    let period = (DIAMETER / u_mean / dt).round().max(1.0) as u64;
    let cap = (settings.max_time * period as f64).ceil() as u64;
    let mut previous = f64::NAN;
    let mut last_change = f64::INFINITY;
    let mut converged = false;
    while flow.steps < cap {
        for _ in 0..period {
            flow.step(None)?;
        }
        let drag = coefficient * flow.bodies[0].state().force[0];
        last_change = relative(drag, previous);
        previous = drag;
        if !drag.is_finite() || !flow.lattice.all_finite() {
            return Err(CaseError::Diverged {
                case: "dfg-2d-1",
                steps: flow.steps,
            });
        }
        if last_change < settings.tolerance {
            converged = true;
            break;
        }
        if stop() {
            return Err(CaseError::Interrupted);
        }
    }
    let body = flow.bodies[0].state();
    let density_at = |p: [f64; 2]| {
        let q = flow.to_lattice(&wriggler_swimmer::Vector2::new(p[0], p[1]));
        bilinear_density(&flow.lattice, q)
    };
    let to_pressure = RHO * (dx / dt).powi(2) / 3.0;
    let pressure_drop = (density_at([0.15, 0.2]) - density_at([0.25, 0.2])) * to_pressure;
    // The delta kernel smears the pressure jump across the surface over +-2 dx, so the value at a surface
    // point mixes the inside and the outside; extrapolate linearly from 2 dx and 4 dx outside instead.
    let outside = |x: f64, direction: f64| {
        2.0 * density_at([x + direction * 2.0 * dx, 0.2])
            - density_at([x + direction * 4.0 * dx, 0.2])
    };
    let pressure_drop_outside = (outside(0.15, -1.0) - outside(0.25, 1.0)) * to_pressure;
    Ok(DfgResult {
        cells_per_diameter,
        diameter_cells,
        nodes: [nx, ny],
        dx,
        dt,
        tau,
        steps: flow.steps,
        converged,
        last_change,
        drag: coefficient * body.force[0],
        lift: coefficient * body.force[1],
        pressure_drop,
        pressure_drop_outside,
        surface_drag: coefficient * body.surface_total[0],
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Density at lattice coordinates `q` by bilinear interpolation of the four surrounding nodes.
pub fn bilinear_density(lattice: &Lattice, q: [f64; 2]) -> f64 {
    let (i0, j0) = (q[0].floor(), q[1].floor());
    let (fx, fy) = (q[0] - i0, q[1] - j0);
    let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
    let (nx, ny) = (lattice.nx(), lattice.ny());
    let (i0, j0) = (clamp(i0, nx), clamp(j0, ny));
    let (i1, j1) = ((i0 + 1).min(nx - 1), (j0 + 1).min(ny - 1));
    let rho = |i: usize, j: usize| lattice.moments(i, j).0;
    (1.0 - fx) * (1.0 - fy) * rho(i0, j0)
        + fx * (1.0 - fy) * rho(i1, j0)
        + (1.0 - fx) * fy * rho(i0, j1)
        + fx * fy * rho(i1, j1)
}

impl DfgResult {
    /// The rows of the report and table.
    pub fn rows(&self) -> Vec<ValidationRow> {
        const CASE: &str = "dfg-2d-1";
        let n = self.cells_per_diameter as u64;
        vec![
            ValidationRow::new(CASE, "drag_coefficient", n, self.drag)
                .against(DFG_DRAG)
                .interval(DFG_DRAG_INTERVAL[0], DFG_DRAG_INTERVAL[1]),
            ValidationRow::new(CASE, "lift_coefficient", n, self.lift)
                .against(DFG_LIFT)
                .interval(DFG_LIFT_INTERVAL[0], DFG_LIFT_INTERVAL[1]),
            ValidationRow::new(CASE, "pressure_drop", n, self.pressure_drop)
                .against(DFG_PRESSURE_DROP)
                .interval(DFG_PRESSURE_INTERVAL[0], DFG_PRESSURE_INTERVAL[1]),
            ValidationRow::new(
                CASE,
                "pressure_drop[outside]",
                n,
                self.pressure_drop_outside,
            )
            .against(DFG_PRESSURE_DROP)
            .interval(DFG_PRESSURE_INTERVAL[0], DFG_PRESSURE_INTERVAL[1]),
        ]
    }
}

/// The DFG runs at several resolutions, and the drag extrapolated from the three finest.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DfgSuite {
    /// One run per resolution, coarsest first.
    pub runs: Vec<DfgResult>,
    /// Observed order of the drag from the three finest runs, when their resolutions have a constant ratio
    /// and the differences keep their sign.
    pub drag_order: Option<f64>,
    /// Richardson extrapolation of the drag with that order.
    pub drag_extrapolated: Option<f64>,
}

/// [`dfg_2d1_until`] at every resolution of `settings`, coarsest first, with Richardson extrapolation of the
/// drag coefficient.
pub fn dfg_2d1_suite(
    settings: &DfgSettings,
    stop: &dyn Fn() -> bool,
) -> Result<DfgSuite, CaseError> {
    let mut resolutions = settings.cells_per_diameter.clone();
    resolutions.sort_unstable();
    resolutions.dedup();
    let runs = resolutions
        .iter()
        .map(|&n| dfg_2d1_until(n, settings, stop))
        .collect::<Result<Vec<_>, _>>()?;
    let (mut drag_order, mut drag_extrapolated) = (None, None);
    if let [.., a, b, c] = &runs[..] {
        let ratio = b.diameter_cells / a.diameter_cells;
        let (d1, d2) = (a.drag - b.drag, b.drag - c.drag);
        if (c.diameter_cells / b.diameter_cells - ratio).abs() < 1e-9 * ratio && d1 * d2 > 0.0 {
            let order = (d1 / d2).ln() / ratio.ln();
            drag_order = Some(order);
            drag_extrapolated = Some(c.drag - d2 / (ratio.powf(order) - 1.0));
        }
    }
    Ok(DfgSuite {
        runs,
        drag_order,
        drag_extrapolated,
    })
}

impl DfgSuite {
    /// The rows of every run, then the extrapolated drag and its order.
    pub fn rows(&self) -> Vec<ValidationRow> {
        let mut rows: Vec<ValidationRow> = self.runs.iter().flat_map(DfgResult::rows).collect();
        let finest = self.runs.last().map_or(0, |r| r.cells_per_diameter as u64);
        if let (Some(order), Some(drag)) = (self.drag_order, self.drag_extrapolated) {
            rows.push(ValidationRow::new(
                "dfg-2d-1",
                "drag_observed_order",
                finest,
                order,
            ));
            rows.push(
                ValidationRow::new("dfg-2d-1", "drag_coefficient[richardson]", finest, drag)
                    .against(DFG_DRAG)
                    .interval(DFG_DRAG_INTERVAL[0], DFG_DRAG_INTERVAL[1]),
            );
        }
        rows
    }
}

// ---------------------------------------------------------------------------------------------------------
// Towed cylinder (Galilean check)
// ---------------------------------------------------------------------------------------------------------

/// Settings of the towed-cylinder case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TowedSettings {
    /// Lattice cells per cylinder diameter. Default 10.
    pub cells_per_diameter: usize,
    /// Reynolds number U D / nu. Default 30.
    pub reynolds: f64,
    /// Towing (and stream) speed in lattice units. Default 0.04.
    pub velocity: f64,
    /// Periodic box [x, y] in diameters. Default [8, 4].
    pub domain: [f64; 2],
    /// Simulated time in D / U. Default 4.
    pub duration: f64,
    /// TRT magic parameter. Default 1/4.
    pub magic: f64,
    /// Largest relative difference of the mean drags accepted. Default 0.03.
    pub tolerance: f64,
    /// Immersed-boundary forcing.
    pub ib: IbConfig,
}

impl Default for TowedSettings {
    fn default() -> Self {
        Self {
            cells_per_diameter: 10,
            reynolds: 30.0,
            velocity: 0.04,
            domain: [8.0, 4.0],
            duration: 4.0,
            magic: 0.25,
            tolerance: 0.03,
            ib: IbConfig::default(),
        }
    }
}

/// The towed and the fixed cylinder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TowedResult {
    /// Cells per diameter.
    pub cells_per_diameter: usize,
    /// Lattice nodes [x, y].
    pub nodes: [usize; 2],
    /// Relaxation time.
    pub tau: f64,
    /// Steps of each run.
    pub steps: u64,
    /// Drag coefficient 2 F_x / (rho U^2 D) every step, cylinder towed at -U through fluid at rest (total
    /// hydrodynamic force: surface force plus the enclosed-fluid term).
    pub towed_drag: Vec<f64>,
    /// The same, fluid streaming at +U past the fixed cylinder.
    pub fixed_drag: Vec<f64>,
    /// Surface (marker) force only, towed.
    pub towed_surface_drag: Vec<f64>,
    /// Surface (marker) force only, fixed.
    pub fixed_surface_drag: Vec<f64>,
    /// Mean towed drag coefficient over the second half.
    pub towed_mean: f64,
    /// Mean fixed drag coefficient over the second half.
    pub fixed_mean: f64,
    /// |towed_mean - fixed_mean| / |fixed_mean|.
    pub relative_difference: f64,
    /// Mean surface-only drag coefficients [towed, fixed] over the second half.
    pub surface_means: [f64; 2],
    /// Their relative difference.
    pub surface_relative_difference: f64,
    /// RMS of the difference of the two total-drag histories over the second half, over the RMS of the fixed
    /// history.
    pub history_difference: f64,
    /// The same for the surface-only histories.
    pub surface_history_difference: f64,
    /// Acceptance tolerance of the relative difference.
    pub tolerance: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// The Galilean check: a fully periodic box of `domain` diameters with one cylinder; run (a) fluid at rest,
/// cylinder towed at -U; (b) fluid at +U, cylinder fixed; both for `duration` D / U from an impulsive start.
/// In the cylinder's frame the two are the same flow, so the drag histories must agree. Nondimensional units:
/// D = 1 m, U = 1 m/s, rho = 1, nu = 1 / Re.
pub fn towed_cylinder(settings: &TowedSettings) -> Result<TowedResult, CaseError> {
    let start = Instant::now();
    let n = settings.cells_per_diameter;
    if n < 4 {
        return Err(CaseError::Invalid(format!(
            "towed-cylinder: cells_per_diameter must be at least 4, got {n}"
        )));
    }
    let dx = 1.0 / n as f64;
    let dt = settings.velocity * dx;
    let units = Units {
        dx,
        dt,
        density: 1.0,
    };
    let nu = 1.0 / settings.reynolds;
    let tau = units.tau(nu);
    let (nx, ny) = (
        (settings.domain[0] * n as f64).round() as usize,
        (settings.domain[1] * n as f64).round() as usize,
    );
    let steps = (settings.duration / dt).round().max(2.0) as u64;
    let centre = [0.5 * nx as f64 * dx, 0.5 * ny as f64 * dx];
    let run = |towed: bool| -> Result<(Vec<f64>, Vec<f64>), CaseError> {
        let mut lattice = Lattice::new(nx, ny, Edges::periodic(), Rates::trt(tau, settings.magic))?;
        let stream = if towed { 0.0 } else { settings.velocity };
        lattice.fill_equilibrium(|_, _| (1.0, stream, 0.0));
        let mut flow = Flow::new(lattice, units, [0.0, 0.0], settings.ib.clone());
        flow.reference_speed = settings.velocity;
        let motion = if towed {
            Motion::Towed {
                velocity: [-1.0, 0.0],
            }
        } else {
            Motion::Fixed
        };
        flow.add(Body::Cylinder(cylinder(
            centre,
            0.5,
            motion,
            dx,
            1.0,
            settings.ib.retraction,
        )));
        let (mut total, mut surface) = (Vec::new(), Vec::new());
        for _ in 0..steps {
            flow.step(None)?;
            let b = flow.bodies[0].state();
            // C_D = 2 F / (rho U^2 D) = 2 F in these units.
            total.push(2.0 * b.force[0]);
            surface.push(2.0 * b.surface_total[0]);
        }
        Ok((total, surface))
    };
    let (towed_drag, towed_surface_drag) = run(true)?;
    let (fixed_drag, fixed_surface_drag) = run(false)?;
    let half = steps as usize / 2;
    let mean = |v: &[f64]| v[half..].iter().sum::<f64>() / (v.len() - half) as f64;
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (sum, count) = v.fold((0.0, 0usize), |(s, c), x| (s + x * x, c + 1));
        (sum / count as f64).sqrt()
    };
    let history = |a: &[f64], b: &[f64]| {
        rms(&mut a[half..].iter().zip(&b[half..]).map(|(x, y)| x - y))
            / rms(&mut b[half..].iter().copied())
    };
    let (towed_mean, fixed_mean) = (mean(&towed_drag), mean(&fixed_drag));
    let surface_means = [mean(&towed_surface_drag), mean(&fixed_surface_drag)];
    Ok(TowedResult {
        cells_per_diameter: n,
        nodes: [nx, ny],
        tau,
        steps,
        relative_difference: relative(towed_mean, fixed_mean),
        surface_relative_difference: relative(surface_means[0], surface_means[1]),
        history_difference: history(&towed_drag, &fixed_drag),
        surface_history_difference: history(&towed_surface_drag, &fixed_surface_drag),
        surface_means,
        towed_drag,
        fixed_drag,
        towed_surface_drag,
        fixed_surface_drag,
        towed_mean,
        fixed_mean,
        tolerance: settings.tolerance,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

impl TowedResult {
    /// The rows of the report and table: the fixed cylinder's mean drag, the towed one's against it with the
    /// band +- tolerance, and the RMS difference of the two histories.
    pub fn rows(&self) -> Vec<ValidationRow> {
        const CASE: &str = "towed-cylinder";
        let n = self.cells_per_diameter as u64;
        let band = self.tolerance * self.fixed_mean.abs();
        vec![
            ValidationRow::new(CASE, "mean_drag_coefficient[fixed]", n, self.fixed_mean),
            ValidationRow::new(CASE, "mean_drag_coefficient[towed]", n, self.towed_mean)
                .against(self.fixed_mean)
                .interval(self.fixed_mean - band, self.fixed_mean + band),
            ValidationRow::new(
                CASE,
                "drag_history_rms_difference",
                n,
                self.history_difference,
            )
            .error(self.history_difference),
        ]
    }
}

// ---------------------------------------------------------------------------------------------------------
// The analysis plugin
// ---------------------------------------------------------------------------------------------------------

/// `analysis/lbm-validation`: runs one validation case, reports it and appends it to the `validation` table.
pub struct LbmValidation;

/// Settings of `analysis/lbm-validation`: `case` selects the case, the other fields are that case's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "case", rename_all = "kebab-case")]
pub enum ValidationConfig {
    /// Decaying Taylor-Green vortex, order of convergence.
    TaylorGreen(TaylorGreenSettings),
    /// Body-force-driven channel, TRT and BGK.
    Poiseuille(PoiseuilleSettings),
    /// Schaefer-Turek DFG 2D-1 steady cylinder.
    #[serde(rename = "dfg-2d-1")]
    Dfg2d1(DfgSettings),
    /// Towed against fixed cylinder.
    TowedCylinder(TowedSettings),
}

impl ValidationConfig {
    /// The case's name.
    pub fn case(&self) -> &'static str {
        match self {
            ValidationConfig::TaylorGreen(_) => "taylor-green",
            ValidationConfig::Poiseuille(_) => "poiseuille",
            ValidationConfig::Dfg2d1(_) => "dfg-2d-1",
            ValidationConfig::TowedCylinder(_) => "towed-cylinder",
        }
    }

    /// Range checks.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        let positive = |path: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigIssue::at(path, format!("must be positive, got {v}")))
            }
        };
        let tau_ok = |path: &str, tau: f64| {
            if tau.is_finite() && tau > 0.5 {
                Ok(())
            } else {
                Err(ConfigIssue::at(path, format!("must exceed 0.5, got {tau}")))
            }
        };
        let speed = |path: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= 0.2 {
                Ok(())
            } else {
                Err(ConfigIssue::at(
                    path,
                    format!("must be in (0, 0.2] lattice units, got {v}"),
                ))
            }
        };
        let ib = |ib: &IbConfig| {
            if !(1..=100).contains(&ib.iterations) {
                return Err(ConfigIssue::at(
                    "ib.iterations",
                    format!("must be in 1..=100, got {}", ib.iterations),
                ));
            }
            positive("ib.tolerance", ib.tolerance)
        };
        match self {
            ValidationConfig::TaylorGreen(s) => {
                let mut r = s.resolutions.clone();
                r.sort_unstable();
                r.dedup();
                if r.len() < 2 || r[0] < 4 || *r.last().unwrap_or(&0) > 1024 {
                    return Err(ConfigIssue::at(
                        "resolutions",
                        "need at least two different resolutions in 4..=1024",
                    ));
                }
                tau_ok("tau", s.tau)?;
                positive("magic", s.magic)?;
                positive("reynolds", s.reynolds)?;
                speed(
                    "reynolds",
                    s.reynolds * Rates::bgk(s.tau).viscosity() / r[0] as f64,
                )
                .map_err(|e| {
                    ConfigIssue::at(
                        "reynolds",
                        format!("the coarsest lattice velocity {}", e.message),
                    )
                })?;
                if !(s.decay_fraction > 0.0 && s.decay_fraction <= 5.0) {
                    return Err(ConfigIssue::at(
                        "decay_fraction",
                        format!("must be in (0, 5], got {}", s.decay_fraction),
                    ));
                }
                Ok(())
            }
            ValidationConfig::Poiseuille(s) => {
                if !(3..=4096).contains(&s.ny) {
                    return Err(ConfigIssue::at(
                        "ny",
                        format!("must be in 3..=4096, got {}", s.ny),
                    ));
                }
                if s.taus.is_empty() {
                    return Err(ConfigIssue::at("taus", "give at least one tau"));
                }
                for (i, tau) in s.taus.iter().enumerate() {
                    tau_ok(&format!("taus[{i}]"), *tau)?;
                }
                positive("magic", s.magic)?;
                speed("max_velocity", s.max_velocity)?;
                positive("trt_tolerance", s.trt_tolerance)
            }
            ValidationConfig::Dfg2d1(s) => {
                if s.cells_per_diameter.is_empty()
                    || s.cells_per_diameter.iter().any(|n| !(4..=200).contains(n))
                {
                    return Err(ConfigIssue::at(
                        "cells_per_diameter",
                        "give one or more resolutions in 4..=200",
                    ));
                }
                speed("max_velocity", s.max_velocity)?;
                positive("magic", s.magic)?;
                positive("tolerance", s.tolerance)?;
                positive("max_time", s.max_time)?;
                ib(&s.ib)
            }
            ValidationConfig::TowedCylinder(s) => {
                if !(4..=200).contains(&s.cells_per_diameter) {
                    return Err(ConfigIssue::at(
                        "cells_per_diameter",
                        format!("must be in 4..=200, got {}", s.cells_per_diameter),
                    ));
                }
                positive("reynolds", s.reynolds)?;
                speed("velocity", s.velocity)?;
                for (i, d) in s.domain.iter().enumerate() {
                    if !(d.is_finite() && *d >= 2.0) {
                        return Err(ConfigIssue::at(
                            &format!("domain[{i}]"),
                            format!("must be at least 2 diameters, got {d}"),
                        ));
                    }
                }
                positive("duration", s.duration)?;
                positive("magic", s.magic)?;
                positive("tolerance", s.tolerance)?;
                ib(&s.ib)
            }
        }
    }
}

/// A case's result, its rows and the lines of its report.
#[derive(Clone, Debug)]
pub struct CaseReport {
    /// The case's name.
    pub case: &'static str,
    /// What was compared.
    pub rows: Vec<ValidationRow>,
    /// Markdown lines after the table: set-up, run lengths, wall times.
    pub notes: Vec<String>,
}

/// Runs the case `config` selects; `stop` is polled by the long cases.
pub fn run_case(
    config: &ValidationConfig,
    stop: &dyn Fn() -> bool,
) -> Result<CaseReport, CaseError> {
    let case = config.case();
    let mut notes = Vec::new();
    let rows = match config {
        ValidationConfig::TaylorGreen(s) => {
            let c = taylor_green_convergence(s)?;
            notes.push(format!(
                "Periodic n x n box, TRT tau = {} (magic {}), Re = U n / nu = {}, compared after {} of the decay time \
                 1/(2 nu k^2). Observed order (least squares) {:.3}; pairwise {:?}.",
                s.tau,
                s.magic,
                s.reynolds,
                s.decay_fraction,
                c.order,
                c.pairwise_orders.iter().map(|o| format!("{o:.3}")).collect::<Vec<_>>()
            ));
            for r in &c.runs {
                notes.push(format!(
                    "n = {}: U = {:.5}, {} steps, L2 error {:.3e}, {:.2} s",
                    r.n, r.velocity, r.steps, r.l2_error, r.wall_seconds
                ));
            }
            c.rows()
        }
        ValidationConfig::Poiseuille(s) => {
            let p = poiseuille_suite(s)?;
            notes.push(format!(
                "Channel of ny = {} nodes, halfway bounce-back walls (H = ny), body force for a centreline speed of {} \
                 lattice units. The error column is the largest relative error over the profile (relative to the \
                 peak). TRT with magic {} must be exact to {:e}; BGK has a tau-dependent wall slip.",
                s.ny, s.max_velocity, s.magic, s.trt_tolerance
            ));
            for r in p.trt.iter().chain(&p.bgk) {
                notes.push(format!(
                    "{} tau = {}: {} steps, max relative error {:.3e}",
                    r.collision.label(),
                    r.tau,
                    r.steps,
                    r.max_relative_error
                ));
            }
            p.rows()
        }
        ValidationConfig::Dfg2d1(s) => {
            notes.push(format!(
                "Schaefer-Turek 2D-1, fixed IB cylinder ({:?} kernel, {} forcing iterations), TRT magic {}, U_max = {} \
                 lattice units. Steady when C_D changes by less than {:e} over D/U_mean; at most {} D/U_mean. \
                 Intervals are the 1996 ones. `pressure_drop` samples the surface points themselves, where the \
                 kernel mixes the inside and the outside pressure; `pressure_drop[outside]` extrapolates from 2 and \
                 4 dx outside.",
                s.ib.kernel, s.ib.iterations, s.magic, s.max_velocity, s.tolerance, s.max_time
            ));
            let suite = dfg_2d1_suite(s, stop)?;
            for r in &suite.runs {
                notes.push(format!(
                    "D = {} cells ({} x {} nodes, D = {:.3} dx, tau = {:.4}): {} steps, {}, C_D {:.4} (surface part \
                     {:.4}), C_L {:.5}, dp {:.5} (outside {:.5}), {:.1} s",
                    r.cells_per_diameter,
                    r.nodes[0],
                    r.nodes[1],
                    r.diameter_cells,
                    r.tau,
                    r.steps,
                    if r.converged {
                        "steady".to_string()
                    } else {
                        format!("NOT steady (last change {:.1e})", r.last_change)
                    },
                    r.drag,
                    r.surface_drag,
                    r.lift,
                    r.pressure_drop,
                    r.pressure_drop_outside,
                    r.wall_seconds
                ));
            }
            if let (Some(order), Some(drag)) = (suite.drag_order, suite.drag_extrapolated) {
                notes.push(format!(
                    "Drag converges at order {order:.2} over the three finest resolutions; Richardson extrapolation \
                     gives C_D = {drag:.4}."
                ));
            }
            suite.rows()
        }
        ValidationConfig::TowedCylinder(s) => {
            let r = towed_cylinder(s)?;
            notes.push(format!(
                "Periodic box of {} x {} nodes (D = {} cells), Re = {}, U = {} lattice units, tau = {:.4}, {} steps \
                 ({} D/U) per run from an impulsive start; means over the second half. RMS difference of the \
                 histories over the second half, relative to the RMS of the fixed one: total force {:.2}%, surface \
                 force alone {:.2}% (mean surface drag towed {:.4}, fixed {:.4}). {:.1} s.",
                r.nodes[0],
                r.nodes[1],
                r.cells_per_diameter,
                s.reynolds,
                s.velocity,
                r.tau,
                r.steps,
                s.duration,
                100.0 * r.history_difference,
                100.0 * r.surface_history_difference,
                r.surface_means[0],
                r.surface_means[1],
                r.wall_seconds
            ));
            r.rows()
        }
    };
    Ok(CaseReport { case, rows, notes })
}

fn format_value(v: Option<f64>) -> String {
    let Some(v) = v else {
        return String::new();
    };
    if v == 0.0 {
        "0".to_string()
    } else if v.abs() >= 1e-3 && v.abs() < 1e5 {
        format!("{v:.6}")
    } else {
        format!("{v:.3e}")
    }
}

impl CaseReport {
    /// The Markdown report.
    pub fn markdown(&self, run_id: &str) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "# LBM validation: {} ({run_id})\n", self.case);
        let _ = writeln!(
            md,
            "| quantity | value | reference | error | interval | within | resolution |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        for r in &self.rows {
            let interval = match (r.lower, r.upper) {
                (Some(a), Some(b)) => {
                    format!("{} - {}", format_value(Some(a)), format_value(Some(b)))
                }
                _ => String::new(),
            };
            let within = match r.within {
                Some(true) => "yes",
                Some(false) => "no",
                None => "",
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.quantity,
                format_value(Some(r.value)),
                format_value(r.reference),
                format_value(r.relative_error),
                interval,
                within,
                r.resolution
            );
        }
        md.push('\n');
        for note in &self.notes {
            let _ = writeln!(md, "- {note}");
        }
        md
    }

    /// The rows as a record batch of the `validation` table.
    pub fn batch(&self, step_id: &str) -> RecordBatch {
        let rows = &self.rows;
        let strings = |f: &dyn Fn(&ValidationRow) -> String| {
            Arc::new(StringArray::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef
        };
        let floats = |f: &dyn Fn(&ValidationRow) -> Option<f64>| {
            Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef
        };
        let columns = vec![
            strings(&|_| step_id.to_string()),
            strings(&|r| r.case.clone()),
            strings(&|r| r.quantity.clone()),
            Arc::new(UInt64Array::from(
                rows.iter().map(|r| r.resolution).collect::<Vec<_>>(),
            )) as ArrayRef,
            Arc::new(Float64Array::from(
                rows.iter().map(|r| r.value).collect::<Vec<_>>(),
            )) as ArrayRef,
            floats(&|r| r.reference),
            floats(&|r| r.relative_error),
            floats(&|r| r.lower),
            floats(&|r| r.upper),
            Arc::new(BooleanArray::from(
                rows.iter().map(|r| r.within).collect::<Vec<_>>(),
            )) as ArrayRef,
        ];
        RecordBatch::try_new(validation_schema(), columns).expect("columns match the schema")
    }
}

/// The `validation` table's columns.
fn validation_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("step", DataType::Utf8, false),
        Field::new("case", DataType::Utf8, false),
        Field::new("quantity", DataType::Utf8, false),
        Field::new("resolution", DataType::UInt64, false),
        Field::new("value", DataType::Float64, false),
        Field::new("reference", DataType::Float64, true),
        Field::new("relative_error", DataType::Float64, true),
        Field::new("lower", DataType::Float64, true),
        Field::new("upper", DataType::Float64, true),
        Field::new("within", DataType::Boolean, true),
    ]))
}

/// The lake table the plugin appends to.
pub const VALIDATION_TABLE: &str = "validation";

wriggler_lake::register_table!(
    VALIDATION_TABLE,
    "one row per quantity of a CFD validation case (analysis/lbm-validation): step, case, quantity, resolution, value, reference, relative error, acceptance interval lower/upper, within (quote \"case\" in SQL)",
    schema = validation_schema
);

impl CaseReport {
    /// Writes the Markdown report to `runs/<run>/reports/<step>.md` and the rows to
    /// `tables/validation/run=<run>/shard=<shard>/<step>.parquet`; returns the report's path. A table file
    /// that already exists (a resumed run repeating a step that had written it) is kept: the cases are
    /// deterministic, so it holds the same rows.
    pub fn write(
        &self,
        lake: &Lake,
        run_id: &str,
        shard: u32,
        step_id: &str,
        config_hash: &str,
    ) -> Result<PathBuf, StepError> {
        let path = lake.write_report(run_id, step_id, &self.markdown(run_id))?;
        let meta = vec![
            (META_CONFIG_HASH.to_string(), config_hash.to_string()),
            ("wriggler.step".to_string(), step_id.to_string()),
        ];
        match lake.write_table(
            VALIDATION_TABLE,
            run_id,
            shard,
            step_id,
            &self.batch(step_id),
            &meta,
        ) {
            Ok(_) | Err(LakeError::AlreadyExists { .. }) => Ok(path),
            Err(e) => Err(e.into()),
        }
    }
}

impl Plugin for LbmValidation {
    type Config = ValidationConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "lbm-validation";
    const DESCRIPTION: &'static str = "runs one IB-LBM validation case (taylor-green, poiseuille, dfg-2d-1, towed-cylinder) \
         against its reference; report and `validation` table rows";

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown report of the case",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.check()
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let interrupt = ctx.interrupt;
        let report = run_case(config, &|| interrupt.is_raised()).map_err(|e| match e {
            CaseError::Interrupted => StepError::Interrupted,
            other => StepError::Other(format!("{}: {other}", config.case())),
        })?;
        let path = report.write(
            ctx.lake,
            ctx.run_id,
            ctx.shard.index,
            ctx.step_id,
            &wriggler_plugin::hash::content_hash(config),
        )?;
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(LbmValidation);

#[cfg(test)]
mod tests {
    use super::*;

    /// Diffusive scaling (tau fixed, U proportional to 1/n, equilibrium start with the exact pressure): the L2
    /// error falls at second order. Measured: 1.42e-2, 3.69e-3, 9.09e-4 at n = 16, 32, 64 (order 1.98,
    /// pairwise 1.95 and 2.02); the finest bound 1.5e-3 leaves room for round-off and platform differences only.
    #[test]
    fn taylor_green_converges_at_second_order() {
        let c = taylor_green_convergence(&TaylorGreenSettings::default()).unwrap();
        assert!((1.8..=2.2).contains(&c.order), "order {}", c.order);
        for order in &c.pairwise_orders {
            assert!((1.8..=2.2).contains(order), "pairwise {order}");
        }
        let finest = c.runs.last().unwrap();
        assert_eq!(finest.n, 64);
        assert!(finest.l2_error < 1.5e-3, "L2 error {}", finest.l2_error);
        assert!(
            finest.decay_error < 1.5e-3,
            "decay error {}",
            finest.decay_error
        );
        let rows = c.rows();
        assert_eq!(rows.last().unwrap().within, Some(true));
    }

    /// TRT with magic 3/16 puts the bounce-back walls exactly halfway: the parabola is reproduced to round-off
    /// (measured 1e-13 to 1e-12) at every tau. BGK (Lambda = (tau - 1/2)^2) adds the uniform wall slip
    /// (16 Lambda - 3) g / (24 nu): relative errors 3.7e-3, 2.0e-3, 1.3e-3, 1.7e-2 at tau 0.6, 0.8, 1.0, 1.5 for
    /// H = 16, each within 0.5% of that prediction.
    #[test]
    fn poiseuille_trt_is_exact_and_bgk_slips_as_predicted() {
        let suite = poiseuille_suite(&PoiseuilleSettings::default()).unwrap();
        for r in &suite.trt {
            assert!(
                r.max_relative_error < 1e-10,
                "TRT tau {}: {}",
                r.tau,
                r.max_relative_error
            );
        }
        for r in &suite.bgk {
            assert!(
                r.max_relative_error > 1e-4 && r.max_relative_error < 0.05,
                "BGK tau {}: {}",
                r.tau,
                r.max_relative_error
            );
            assert!(
                relative(r.max_relative_error, r.predicted_error) < 0.02,
                "BGK tau {}: {} against the predicted slip {}",
                r.tau,
                r.max_relative_error,
                r.predicted_error
            );
        }
        assert!(suite.rows().iter().all(|row| row.within != Some(false)));
    }

    /// DFG 2D-1 at D = 10 cells (220 x 41 nodes, 11600 steps to steady, 2-4 s). The IB cylinder acts slightly
    /// larger than D, so the drag is too high and converges at about first order: measured C_D 6.304, 5.903,
    /// 5.733 at D = 10, 20, 40 (+13.0%, +5.8%, +2.8%; order 1.24 from the differences, Richardson 5.608).
    /// The 1996 interval 5.57-5.59 is NOT met at any resolution run (D <= 40), nor by the extrapolation; at
    /// the observed order it would take D of a few hundred cells. The band asserted is the D = 10 excess of 13%
    /// give or take 5 points, wide enough for rounding and forcing-tolerance changes, narrow enough to catch a
    /// change of the effective diameter by a tenth of a cell. C_L (0.024 at D = 10, 0.0126 at D = 40) is only
    /// checked for sign and size. The pressure drop extrapolated from outside the kernel is 4% high (0.1224);
    /// sampled on the surface itself it mixes in the inside pressure and comes out at 0.074.
    #[test]
    fn dfg_2d1_coarse_drag_is_within_the_band_of_its_resolution() {
        let settings = DfgSettings {
            max_time: 80.0,
            ..DfgSettings::default()
        };
        let r = dfg_2d1(10, &settings).unwrap();
        assert_eq!(r.nodes, [220, 41]);
        assert!(r.converged, "not steady after {} steps", r.steps);
        let excess = r.drag / DFG_DRAG - 1.0;
        assert!(
            (0.08..=0.18).contains(&excess),
            "C_D {} ({excess:+.3})",
            r.drag
        );
        assert!(r.lift > 0.0 && r.lift < 0.05, "C_L {}", r.lift);
        assert!(
            relative(r.pressure_drop_outside, DFG_PRESSURE_DROP) < 0.08,
            "dp {}",
            r.pressure_drop_outside
        );
        let rows = r.rows();
        assert_eq!(
            rows[0].within,
            Some(false),
            "the 1996 drag interval is not met at D = 10"
        );
    }

    /// Towed at -U through fluid at rest against fluid at +U past the fixed cylinder, 80 x 40 periodic box,
    /// D = 10, Re = 30, 4 D/U from an impulsive start (0.4 s). Measured mean C_D over the second half: 2.1055
    /// towed, 2.1083 fixed (0.13% apart); the histories differ by 3.0% RMS of the fixed one (0.9% at D = 20,
    /// 0.33% at D = 40). Acoustic waves of the impulsive start dominate both histories, so only the means and
    /// the history difference are compared, not a steady drag.
    #[test]
    fn towed_and_fixed_cylinder_feel_the_same_drag() {
        let r = towed_cylinder(&TowedSettings::default()).unwrap();
        assert!(
            r.fixed_mean > 1.0 && r.fixed_mean < 4.0,
            "C_D {}",
            r.fixed_mean
        );
        assert!(r.relative_difference < 0.02, "{}", r.relative_difference);
        assert!(r.history_difference < 0.1, "{}", r.history_difference);
        assert!(
            r.surface_relative_difference < 0.02,
            "{}",
            r.surface_relative_difference
        );
        assert!(
            r.surface_history_difference < 0.1,
            "{}",
            r.surface_history_difference
        );
        assert!(r.rows().iter().all(|row| row.within != Some(false)));
    }

    #[test]
    fn config_selects_a_case_and_rejects_unknown_fields() {
        let registry = wriggler_plugin::Registry::global().unwrap();
        let plugin = registry.get("analysis/lbm-validation").expect("registered");
        let normalised = plugin
            .check_config(&serde_json::json!({ "case": "dfg-2d-1" }))
            .unwrap();
        assert_eq!(normalised["cells_per_diameter"], serde_json::json!([10]));
        let err = plugin
            .check_config(&serde_json::json!({ "case": "poiseuille", "nx": 3 }))
            .unwrap_err();
        assert!(err.message.contains("nx"), "{err}");
        assert!(
            plugin
                .check_config(&serde_json::json!({ "case": "lid-driven" }))
                .is_err()
        );
        let err = plugin
            .check_config(&serde_json::json!({ "case": "taylor-green", "resolutions": [16] }))
            .unwrap_err();
        assert_eq!(err.path.to_string(), "resolutions");
        for case in ["taylor-green", "poiseuille", "dfg-2d-1", "towed-cylinder"] {
            plugin
                .check_config(&serde_json::json!({ "case": case }))
                .unwrap_or_else(|e| panic!("{case}: {e}"));
        }
    }

    #[test]
    fn report_and_rows_land_in_the_lake() {
        let dir = std::env::temp_dir().join(format!(
            "wriggler-cases-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos()
        ));
        let config = ValidationConfig::Poiseuille(PoiseuilleSettings {
            taus: vec![0.8],
            ..PoiseuilleSettings::default()
        });
        let report = run_case(&config, &|| false).unwrap();
        let lake = Lake::open(&dir).unwrap();
        let path = report.write(&lake, "run-1", 0, "channel", "abc").unwrap();
        let md = std::fs::read_to_string(&path).unwrap();
        assert!(
            md.contains("| quantity | value | reference | error |"),
            "{md}"
        );
        assert!(md.contains("centre_velocity[bgk,tau=0.8]"), "{md}");
        // A repeated step keeps the file it wrote.
        report.write(&lake, "run-1", 0, "channel", "abc").unwrap();
        let frame = wriggler_lake::sql(
            &lake,
            "SELECT quantity, resolution, within FROM validation WHERE \"case\" = 'poiseuille' ORDER BY quantity",
        )
        .unwrap();
        assert_eq!(frame.height(), 2);
        assert_eq!(frame.width(), 3);
        assert!(
            wriggler_lake::tables()
                .iter()
                .any(|t| t.name == VALIDATION_TABLE)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
