//! The body-force-driven channel between halfway bounce-back walls, against the parabola (TRT with magic 3/16
//! is exact; BGK has a tau-dependent wall slip).

use super::*;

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
    /// Population storage, `f64` (default) or `f32` (see the solver's `collision.populations`).
    #[serde(skip_serializing_if = "Storage::is_f64")]
    pub populations: Storage,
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
            populations: Storage::F64,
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
    let mut lattice = collision.lattice(nx, ny, edges, tau)?;
    lattice.body_force = [g, 0.0];
    lattice.fill_equilibrium(|_, y| (1.0, exact(y), 0.0));
    let profile = |lattice: &Lattice| (0..ny).map(|y| lattice.moments(1, y).1).collect::<Vec<_>>();
    let mut previous = profile(&lattice);
    let cap = (100.0 * h * h / nu).ceil() as u64;
    let mut steps = 0;
    // Steady to the storage's rounding: with f32 populations the profile never settles to f64's 1e-13
    // (the case ran to its cap of 100 H^2 / nu steps).
    let steady = match collision.populations {
        Storage::F64 => 1e-13,
        Storage::F32 => 1e-9,
    };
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
        if change < steady * max_velocity || steps >= cap {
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
            populations: settings.populations,
        })?,
        bgk: run(CollisionConfig {
            model: CollisionModel::Bgk,
            populations: settings.populations,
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
