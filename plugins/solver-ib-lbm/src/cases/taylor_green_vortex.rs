//! The decaying Taylor-Green vortex in a periodic box: the L2 velocity error against the analytic decay
//! under diffusive scaling, and the observed order over resolutions.

use super::*;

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
    /// Population storage, `f64` (default) or `f32` (see the solver's `collision.populations`).
    #[serde(skip_serializing_if = "Storage::is_f64")]
    pub populations: Storage,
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
            populations: Storage::F64,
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
    let collision = CollisionConfig {
        model: CollisionModel::Trt,
        magic: settings.magic,
        populations: settings.populations,
    };
    let mut lattice = collision.lattice(n, n, Edges::periodic(), settings.tau)?;
    let nu = lattice.rates().viscosity();
    let k = TAU / n as f64;
    let u0 = settings.reynolds * nu / n as f64;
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
