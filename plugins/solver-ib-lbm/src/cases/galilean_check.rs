//! The Galilean check: a cylinder towed through fluid at rest against fluid streaming past a fixed cylinder
//! in the same periodic box.

use super::*;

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
    /// Population storage, `f64` (default) or `f32` (see the solver's `collision.populations`).
    #[serde(skip_serializing_if = "Storage::is_f64")]
    pub populations: Storage,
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
            populations: Storage::F64,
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
    let periodic = || EdgeConfig::Periodic;
    let scene = |towed: bool| SceneConfig {
        units: SceneUnits::Reference,
        reference: ReferenceScales {
            length: 1.0,
            velocity: 1.0,
        },
        fluid: SceneFluid {
            viscosity: None,
            reynolds: Some(settings.reynolds),
            density: 1.0,
            gravity: [0.0, 0.0],
        },
        domain: DomainConfig {
            size: settings.domain,
            cells_per_length: n as u32,
            edges: SceneEdges {
                west: periodic(),
                east: periodic(),
                south: periodic(),
                north: periodic(),
            },
            refined_patch: None,
        },
        time: SceneTime {
            duration: settings.duration,
            max_lattice_speed: settings.velocity,
            tau: None,
            steady: None,
        },
        initial: if towed {
            InitialFlow::Rest
        } else {
            InitialFlow::Uniform {
                velocity: [1.0, 0.0],
            }
        },
        perturbation: None,
        bodies: vec![SceneBody::Cylinder(CylinderBody {
            id: None,
            // Node i sits at (i + 1/2) dx: the cylinder at the middle node of the box.
            centre: [
                0.5 * (settings.domain[0] * n as f64).round() / n as f64 + 0.5 / n as f64,
                0.5 * (settings.domain[1] * n as f64).round() / n as f64 + 0.5 / n as f64,
            ],
            diameter: 1.0,
            motion: if towed {
                ObstacleMotion::Towed {
                    velocity: [-1.0, 0.0],
                }
            } else {
                ObstacleMotion::Fixed
            },
        })],
        collision: CollisionConfig {
            model: CollisionModel::Trt,
            magic: settings.magic,
            populations: settings.populations,
        },
        ib: settings.ib.clone(),
        sample: SceneSampling::default(),
    };
    let reference = scene(false);
    let (dt, [nx, ny]) = (reference.dt(), reference.nodes());
    let tau = 0.5 + 3.0 * reference.viscosity() * dt / reference.dx().powi(2);
    let steps = (settings.duration / dt).round().max(2.0) as u64;
    let run = |towed: bool| -> Result<(Vec<f64>, Vec<f64>), CaseError> {
        let mut flow = build_scene(&scene(towed))?.flow;
        let (mut total, mut surface) = (Vec::new(), Vec::new());
        for _ in 0..steps {
            flow.step(&[])?;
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
