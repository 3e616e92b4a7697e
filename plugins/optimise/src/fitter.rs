//! The gait fitter: the 12 parameters whose `theta_p(s,t)` best matches recorded joint angles `theta*(s,t)`
//! over one period, by Adam on the mean squared error with tch autograd, starting at the baseline.
//!
//! Conditioning: the monomial coefficients of a degree-5 polynomial sampled at 11 joints are badly
//! conditioned (a Vandermonde matrix), so the optimiser works on coordinates in which the amplitude is linear
//! and orthonormal over the joints: theta0(s_j) = (Q c)_j with V = Q R the QR factorisation of the
//! Vandermonde matrix of the fitted coefficients, and the same for the phase; omega moves in units of
//! omega / 2 pi (one radian of phase drift per period). The coefficients come back as a = R^-1 c.

use nalgebra::{DMatrix, DVector};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};
use wriggler_plugin::ConfigIssue;
use wriggler_swimmer::GaitParams;

/// Settings of the fitter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FitterConfig {
    /// The parameters fitted, by paper name; the others keep the baseline's values. Default all 12.
    pub fit: Vec<String>,
    /// Adam iterations. Default 3000.
    pub iterations: usize,
    /// Initial Adam learning rate in the normalised coordinates, decayed (cosine) to 1e-3 of itself.
    /// Default 0.02.
    pub learning_rate: f64,
}

impl Default for FitterConfig {
    fn default() -> Self {
        Self {
            fit: GaitParams::NAMES.iter().map(|s| s.to_string()).collect(),
            iterations: 3000,
            learning_rate: 0.02,
        }
    }
}

impl FitterConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if self.fit.is_empty() {
            return Err(ConfigIssue::at("fit", "name at least one parameter"));
        }
        for (k, name) in self.fit.iter().enumerate() {
            if !GaitParams::NAMES.contains(&name.as_str()) {
                return Err(ConfigIssue::at(
                    &format!("fit[{k}]"),
                    format!("unknown parameter `{name}` (p01..p12)"),
                ));
            }
        }
        if self.iterations == 0 || self.iterations > 1_000_000 {
            return Err(ConfigIssue::at("iterations", "must be in 1..=1000000"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(ConfigIssue::at("learning_rate", "must be > 0"));
        }
        Ok(())
    }
}

/// Recorded joint angles: `angles[k][j]` at time `times[k]` (s) and joint position `joints[j]` (normalised
/// arc length).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AngleSamples {
    /// Joint positions s_j in [0, 1].
    pub joints: Vec<f64>,
    /// Sample times (s).
    pub times: Vec<f64>,
    /// Angles (rad), one row per time.
    pub angles: Vec<Vec<f64>>,
}

impl AngleSamples {
    /// The angles of `gait` at `times` and `joints`.
    pub fn of_gait(gait: &GaitParams, joints: &[f64], times: &[f64]) -> Self {
        Self {
            joints: joints.to_vec(),
            times: times.to_vec(),
            angles: times
                .iter()
                .map(|&t| joints.iter().map(|&s| gait.theta(s, t)).collect())
                .collect(),
        }
    }
}

/// A fitted gait.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fit {
    /// The fitted parameters.
    pub params: GaitParams,
    /// RMS angle error (rad) of the baseline against the samples.
    pub initial_rmse: f64,
    /// RMS angle error (rad) of the fit.
    pub rmse: f64,
    /// Adam iterations run.
    pub iterations: usize,
}

/// One polynomial's fitted part: theta(s_j) = fixed_j + (Q c)_j, coefficients a_free = R^-1 c.
struct Basis {
    free: Vec<usize>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    fixed: DVector<f64>,
}

impl Basis {
    fn new(coefficients: &[f64], free: Vec<usize>, joints: &[f64]) -> Result<Self, String> {
        let vander = |cols: &[usize]| {
            DMatrix::from_fn(joints.len(), cols.len(), |j, c| {
                joints[j].powi(cols[c] as i32)
            })
        };
        if free.len() > joints.len() {
            return Err(format!(
                "{} coefficients cannot be fitted from {} joints",
                free.len(),
                joints.len()
            ));
        }
        let fixed_cols: Vec<usize> = (0..coefficients.len())
            .filter(|i| !free.contains(i))
            .collect();
        let fixed = vander(&fixed_cols)
            * DVector::from_iterator(
                fixed_cols.len(),
                fixed_cols.iter().map(|&i| coefficients[i]),
            );
        if free.is_empty() {
            return Ok(Self {
                free,
                q: DMatrix::zeros(joints.len(), 0),
                r: DMatrix::zeros(0, 0),
                fixed,
            });
        }
        let qr = vander(&free).qr();
        let (q, r) = (qr.q(), qr.r());
        if r.diagonal().iter().any(|d| d.abs() < 1e-12) {
            return Err("the joint positions do not determine the fitted coefficients".into());
        }
        Ok(Self { free, q, r, fixed })
    }

    /// c for the given coefficients.
    fn coordinates(&self, coefficients: &[f64]) -> Vec<f64> {
        let a = DVector::from_iterator(self.free.len(), self.free.iter().map(|&i| coefficients[i]));
        (&self.r * a).iter().copied().collect()
    }

    /// Writes R^-1 c into the free coefficients.
    fn write(&self, c: &[f64], coefficients: &mut [f64]) {
        let a = self
            .r
            .solve_upper_triangular(&DVector::from_column_slice(c))
            .expect("R has a non-zero diagonal (checked)");
        for (&i, v) in self.free.iter().zip(a.iter()) {
            coefficients[i] = *v;
        }
    }
}

fn tensor(m: &DMatrix<f64>) -> Tensor {
    // nalgebra is column-major; a row-major copy for libtorch.
    let rows: Vec<f64> = (0..m.nrows())
        .flat_map(|r| (0..m.ncols()).map(move |c| m[(r, c)]))
        .collect();
    Tensor::from_slice(&rows).view([m.nrows() as i64, m.ncols() as i64])
}

/// Fits the parameters named in `config.fit` to `samples`, starting at `baseline`.
pub fn fit_gait(
    baseline: &GaitParams,
    samples: &AngleSamples,
    config: &FitterConfig,
) -> Result<Fit, String> {
    let (nj, nt) = (samples.joints.len(), samples.times.len());
    if nj == 0 || nt == 0 {
        return Err("no samples to fit".into());
    }
    if let Some(k) = samples.angles.iter().position(|row| row.len() != nj) {
        return Err(format!(
            "sample {k} has {} angles for {nj} joints",
            samples.angles[k].len()
        ));
    }
    if samples.angles.len() != nt {
        return Err(format!(
            "{} rows of angles for {nt} times",
            samples.angles.len()
        ));
    }
    if let Some((k, j)) = (0..nt)
        .flat_map(|k| (0..nj).map(move |j| (k, j)))
        .find(|&(k, j)| !samples.angles[k][j].is_finite())
    {
        return Err(format!(
            "angle at time {} (sample {k}), joint {j} is not finite",
            samples.times[k]
        ));
    }
    let index = |name: &String| GaitParams::NAMES.iter().position(|n| n == name);
    let fitted: Vec<usize> = config.fit.iter().filter_map(index).collect();
    let amplitude = Basis::new(
        &baseline.amplitude,
        fitted.iter().copied().filter(|&i| i < 6).collect(),
        &samples.joints,
    )?;
    let phase = Basis::new(
        &baseline.phase,
        fitted
            .iter()
            .filter(|&&i| (6..11).contains(&i))
            .map(|i| i - 6)
            .collect(),
        &samples.joints,
    )?;
    let fit_omega = fitted.contains(&11);
    let omega_unit = baseline.omega / (2.0 * std::f64::consts::PI);

    let f64s = |v: &[f64]| Tensor::from_slice(v).to_kind(Kind::Double);
    let target = f64s(&samples.angles.concat()).view([nt as i64, nj as i64]);
    let times = f64s(&samples.times).view([nt as i64, 1]);
    let (qa, qb) = (tensor(&amplitude.q), tensor(&phase.q));
    let (fa, fb) = (
        f64s(amplitude.fixed.as_slice()),
        f64s(phase.fixed.as_slice()),
    );
    let ca = f64s(&amplitude.coordinates(&baseline.amplitude)).set_requires_grad(true);
    let cb = f64s(&phase.coordinates(&baseline.phase)).set_requires_grad(true);
    let w = f64s(&[0.0]).set_requires_grad(fit_omega);
    let loss_of = |ca: &Tensor, cb: &Tensor, w: &Tensor| {
        let amp = &fa + qa.matmul(ca);
        let ph = &fb + qb.matmul(cb);
        let omega = baseline.omega + w * omega_unit;
        let theta = amp.unsqueeze(0) * (times.matmul(&omega.view([1, 1])) + ph.unsqueeze(0)).sin();
        (theta - &target).square().mean(Kind::Double)
    };
    let initial = tch::no_grad(|| loss_of(&ca, &cb, &w)).double_value(&[]);

    // Adam (beta 0.9 / 0.999, eps 1e-12 since the loss can go to rounding level), by hand on three tensors.
    let params = [ca, cb, w];
    let mut m: Vec<Tensor> = params.iter().map(Tensor::zeros_like).collect();
    let mut v: Vec<Tensor> = params.iter().map(Tensor::zeros_like).collect();
    let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-12);
    for step in 1..=config.iterations {
        for p in &params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
        let loss = loss_of(&params[0], &params[1], &params[2]);
        loss.backward();
        let progress = (step - 1) as f64 / config.iterations as f64;
        let lr = config.learning_rate
            * (1e-3 + (1.0 - 1e-3) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()));
        tch::no_grad(|| {
            for (k, p) in params.iter().enumerate() {
                if !p.requires_grad() {
                    continue;
                }
                let g = p.grad();
                m[k] = &m[k] * b1 + &g * (1.0 - b1);
                v[k] = &v[k] * b2 + g.square() * (1.0 - b2);
                let m_hat = &m[k] / (1.0 - b1.powi(step as i32));
                let v_hat = &v[k] / (1.0 - b2.powi(step as i32));
                let update = m_hat / (v_hat.sqrt() + eps) * lr;
                let mut p = p.shallow_clone();
                p -= &update;
            }
        });
    }
    let final_loss = tch::no_grad(|| loss_of(&params[0], &params[1], &params[2])).double_value(&[]);
    let values = |t: &Tensor| -> Vec<f64> {
        Vec::<f64>::try_from(t.detach().to_kind(Kind::Double)).expect("a 1-d double tensor")
    };
    let mut fitted_params = baseline.clone();
    amplitude.write(&values(&params[0]), &mut fitted_params.amplitude);
    phase.write(&values(&params[1]), &mut fitted_params.phase);
    if fit_omega {
        fitted_params.omega = baseline.omega + values(&params[2])[0] * omega_unit;
    }
    if !final_loss.is_finite() {
        return Err("the fit diverged (the loss is not finite)".into());
    }
    Ok(Fit {
        params: fitted_params,
        initial_rmse: initial.sqrt(),
        rmse: final_loss.sqrt(),
        iterations: config.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn joints() -> Vec<f64> {
        (1..=11).map(|j| j as f64 / 12.0).collect()
    }

    fn truth() -> GaitParams {
        let mut p = GaitParams::larva_default().to_vector();
        let scales = GaitParams::larva_default().parameter_scales();
        // A known gait a few percent of each parameter's scale away from the larva's.
        for (i, v) in p.iter_mut().enumerate() {
            *v += 0.04 * scales[i] * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        GaitParams::from_vector(&p)
    }

    fn one_period(gait: &GaitParams, n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| gait.period() * k as f64 / n as f64)
            .collect()
    }

    fn relative_errors(fit: &GaitParams, truth: &GaitParams) -> Vec<f64> {
        let scales = truth.parameter_scales();
        fit.to_vector()
            .iter()
            .zip(truth.to_vector())
            .zip(scales)
            .map(|((a, b), s)| (a - b).abs() / s)
            .collect()
    }

    #[test]
    fn recovers_known_parameters_from_noise_free_angles() {
        let truth = truth();
        let samples = AngleSamples::of_gait(&truth, &joints(), &one_period(&truth, 40));
        let fit = fit_gait(
            &GaitParams::larva_default(),
            &samples,
            &FitterConfig::default(),
        )
        .unwrap();
        assert!(fit.initial_rmse > 0.01, "{}", fit.initial_rmse);
        assert!(fit.rmse < 1e-6, "rmse {}", fit.rmse);
        let worst = relative_errors(&fit.params, &truth)
            .into_iter()
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "worst parameter error {worst} of its scale");
    }

    #[test]
    fn noisy_angles_fit_to_the_noise_level() {
        let truth = truth();
        let mut samples = AngleSamples::of_gait(&truth, &joints(), &one_period(&truth, 40));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        // Uniform noise of standard deviation 0.01 rad (about 2% of the peak angle).
        let sigma = 0.01;
        for row in &mut samples.angles {
            for a in row {
                *a += sigma * 3f64.sqrt() * (2.0 * rng.r#gen::<f64>() - 1.0);
            }
        }
        let fit = fit_gait(
            &GaitParams::larva_default(),
            &samples,
            &FitterConfig::default(),
        )
        .unwrap();
        // The residual is the part of the noise the 12 parameters cannot absorb: close to sigma.
        assert!(
            (fit.rmse / sigma - 1.0).abs() < 0.1,
            "rmse {} vs noise {sigma}",
            fit.rmse
        );
        // The fitted motion is as close to the truth as a least-squares projection of the noise onto 12
        // parameters allows, sigma sqrt(12 / 440) = 0.0017 rad RMS, at the joints over a denser set of times.
        // (Between the end joints and the body's tips the degree-5 polynomial extrapolates the noise.)
        let times = one_period(&truth, 97);
        let a = AngleSamples::of_gait(&truth, &joints(), &times);
        let b = AngleSamples::of_gait(&fit.params, &joints(), &times);
        let squares: Vec<f64> = a
            .angles
            .iter()
            .flatten()
            .zip(b.angles.iter().flatten())
            .map(|(x, y)| (x - y).powi(2))
            .collect();
        let motion_error = (squares.iter().sum::<f64>() / squares.len() as f64).sqrt();
        assert!(motion_error < 0.003, "RMS motion error {motion_error} rad");
        // Omega and the lowest coefficients are well determined; the high-order monomial coefficients are
        // not (a Vandermonde system over 11 joints): noise moves them by many times their scale while the
        // motion stays within the noise. The README states the measured numbers.
        let errors = relative_errors(&fit.params, &truth);
        assert!(
            errors[11] < 0.01,
            "omega off by {} of its scale",
            errors[11]
        );
    }

    #[test]
    fn fixed_parameters_stay_and_bad_samples_are_refused() {
        let truth = truth();
        let samples = AngleSamples::of_gait(&truth, &joints(), &one_period(&truth, 20));
        let config = FitterConfig {
            fit: vec!["p01".into(), "p07".into()],
            iterations: 200,
            ..FitterConfig::default()
        };
        let base = GaitParams::larva_default();
        let fit = fit_gait(&base, &samples, &config).unwrap();
        let (a, b) = (fit.params.to_vector(), base.to_vector());
        for i in (0..12).filter(|i| ![0, 6].contains(i)) {
            assert_eq!(a[i], b[i]);
        }
        assert!(fit.rmse < fit.initial_rmse);
        let mut bad = samples.clone();
        bad.angles[3][2] = f64::NAN;
        let err = fit_gait(&base, &bad, &config).unwrap_err();
        assert!(err.contains("(sample 3), joint 2"), "{err}");
    }
}
