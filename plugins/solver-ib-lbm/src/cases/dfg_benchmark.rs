//! Schaefer-Turek DFG 2D-1: the steady flow past a fixed immersed-boundary cylinder in a channel at Re = 20,
//! drag and lift coefficients and the pressure drop against the 1996 reference values.

use super::*;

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
    /// cells. Default `[10]`.
    pub cells_per_diameter: Vec<usize>,
    /// Peak inflow velocity U_max in lattice units; sets the time step and with it tau = 0.5 + 3 U_mean D_cells / 20
    /// (U_mean = 2/3 U_max, Re = 20), e.g. 0.575 at D = 10 and 0.8 at D = 40 with the default.
    /// Default 0.075.
    pub max_velocity: f64,
    /// TRT magic parameter. Default 3/16.
    pub magic: f64,
    /// Population storage, `f64` (default) or `f32` (see the solver's `collision.populations`).
    #[serde(skip_serializing_if = "Storage::is_f64")]
    pub populations: Storage,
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
            populations: Storage::F64,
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
    let u_mean = 2.0 / 3.0 * U_MAX;
    let wall = || EdgeConfig::Wall;
    let scene = SceneConfig {
        units: SceneUnits::Si,
        reference: ReferenceScales {
            length: DIAMETER,
            velocity: u_mean,
        },
        fluid: SceneFluid {
            viscosity: Some(NU),
            reynolds: None,
            density: RHO,
            gravity: [0.0, 0.0],
        },
        domain: DomainConfig {
            size: [LENGTH, HEIGHT],
            cells_per_length: cells_per_diameter as u32,
            edges: SceneEdges {
                west: EdgeConfig::Inlet(InletConfig {
                    profile: InletProfile::Parabolic { max_speed: U_MAX },
                    ramp: 0.0,
                }),
                east: EdgeConfig::Outlet,
                south: wall(),
                north: wall(),
            },
            refined_patch: None,
        },
        time: SceneTime {
            duration: settings.max_time * DIAMETER / u_mean,
            max_lattice_speed: settings.max_velocity * u_mean / U_MAX,
            tau: None,
            steady: None,
        },
        initial: InitialFlow::Inlet,
        perturbation: None,
        bodies: vec![SceneBody::Cylinder(CylinderBody {
            id: None,
            centre: CENTRE,
            diameter: DIAMETER,
            motion: ObstacleMotion::Fixed,
        })],
        collision: CollisionConfig {
            model: CollisionModel::Trt,
            magic: settings.magic,
            populations: settings.populations,
        },
        ib: settings.ib.clone(),
        sample: SceneSampling::default(),
    };
    let mut flow = build_scene(&scene)?.flow;
    // The case's forcing tolerance is relative to the peak inflow, as its recorded results were.
    flow.reference_speed = settings.max_velocity;
    let (dx, dt) = (flow.units.dx, flow.units.dt);
    let (nx, ny) = (flow.lattice.nx(), flow.lattice.ny());
    let tau = flow.units.tau(NU);
    let diameter_cells = DIAMETER / dx;
    let coefficient = 2.0 / (RHO * u_mean * u_mean * DIAMETER);
    let period = (DIAMETER / u_mean / dt).round().max(1.0) as u64;
    let cap = (settings.max_time * period as f64).ceil() as u64;
    let mut previous = f64::NAN;
    let mut last_change = f64::INFINITY;
    let mut converged = false;
    while flow.steps < cap {
        for _ in 0..period {
            flow.step(&[])?;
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
