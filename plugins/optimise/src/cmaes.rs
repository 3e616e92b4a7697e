//! CMA-ES (Hansen's (mu/mu_w, lambda) evolution strategy with rank-one and rank-mu covariance updates and
//! cumulative step-size adaptation, default strategy parameters from Hansen's tutorial, arXiv:1604.00772),
//! maximising inside the box `[-bound, bound]^n`.
//!
//! Bounds: a sample outside the box is redrawn (up to 10 times) and otherwise projected onto it; the projected
//! point is what is evaluated and what enters the update. Failed evaluations rank below every success.

use crate::hill_climb::SearchOutcome;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::ConfigIssue;

/// Settings of CMA-ES (lengths in normalised coordinates).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CmaesConfig {
    /// Initial step size sigma as a fraction of the search box half-width. Default 0.3.
    pub sigma: f64,
    /// Population size lambda; 0 (default) for 4 + floor(3 ln n).
    pub population: usize,
    /// Stop once sigma times the largest axis of the distribution falls below this. Default 1e-4.
    pub tolerance: f64,
}

impl Default for CmaesConfig {
    fn default() -> Self {
        Self {
            sigma: 0.3,
            population: 0,
            tolerance: 1e-4,
        }
    }
}

impl CmaesConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return Err(ConfigIssue::at(
                "sigma",
                format!("must be > 0, got {}", self.sigma),
            ));
        }
        if self.population == 1 {
            return Err(ConfigIssue::at("population", "needs at least 2 (or 0)"));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(ConfigIssue::at("tolerance", "must be > 0"));
        }
        Ok(())
    }
}

/// A standard normal draw (Box-Muller), so that the sampler depends on nothing but the seeded stream.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.r#gen::<f64>();
    let u2: f64 = rng.r#gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Maximises the objective from `start` with at most `budget` evaluations (the start, then whole
/// generations), seeded.
/// `evaluate` gets one generation at a time and returns each point's objective, or None for a failure.
pub fn cmaes<E>(
    config: &CmaesConfig,
    start: &[f64],
    bound: f64,
    budget: usize,
    seed: u64,
    mut evaluate: impl FnMut(&[Vec<f64>]) -> Result<Vec<Option<f64>>, E>,
) -> Result<SearchOutcome, E> {
    let n = start.len();
    let nf = n as f64;
    let lambda = if config.population == 0 {
        4 + (3.0 * nf.ln()).floor() as usize
    } else {
        config.population
    };
    let mu = lambda / 2;
    let raw: Vec<f64> = (1..=mu)
        .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
        .collect();
    let total: f64 = raw.iter().sum();
    let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
    let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
    let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
    let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
    let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
    let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
    let c_mu = (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
    let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut mean = DVector::from_iterator(n, start.iter().map(|x| x.clamp(-bound, bound)));
    let mut sigma = config.sigma * bound;
    let mut cov = DMatrix::<f64>::identity(n, n);
    let mut p_sigma = DVector::<f64>::zeros(n);
    let mut p_c = DVector::<f64>::zeros(n);
    // The start is evaluated first, as every search here does, so that its objective is on record.
    let start_point: Vec<f64> = mean.iter().copied().collect();
    let mut evaluations = 1;
    let mut best: Option<(Vec<f64>, f64)> =
        evaluate(std::slice::from_ref(&start_point))?[0].map(|v| (start_point.clone(), v));
    let mut generation = 0;
    while evaluations + lambda <= budget {
        let eigen = SymmetricEigen::new(cov.clone());
        let axes = eigen.eigenvalues.map(|v| v.max(1e-300).sqrt());
        let basis = eigen.eigenvectors;
        if sigma * axes.max() < config.tolerance {
            break;
        }
        let transform = &basis * DMatrix::from_diagonal(&axes);
        let mut points = Vec::with_capacity(lambda);
        for _ in 0..lambda {
            let mut x = DVector::zeros(n);
            for _attempt in 0..10 {
                let z = DVector::from_iterator(n, (0..n).map(|_| normal(&mut rng)));
                x = &mean + sigma * (&transform * z);
                if x.iter().all(|v| v.abs() <= bound) {
                    break;
                }
            }
            points.push(x.map(|v| v.clamp(-bound, bound)));
        }
        let as_vecs: Vec<Vec<f64>> = points.iter().map(|p| p.iter().copied().collect()).collect();
        let scores = evaluate(&as_vecs)?;
        evaluations += lambda;
        generation += 1;
        let mut order: Vec<usize> = (0..lambda).collect();
        order.sort_by(|&a, &b| match (scores[a], scores[b]) {
            (Some(x), Some(y)) => y.total_cmp(&x),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        });
        if let Some(v) = scores[order[0]]
            && best.as_ref().is_none_or(|(_, b)| v > *b)
        {
            best = Some((as_vecs[order[0]].clone(), v));
        }
        let steps: Vec<DVector<f64>> = order[..mu]
            .iter()
            .map(|&k| (&points[k] - &mean) / sigma)
            .collect();
        let y_w = steps
            .iter()
            .zip(&weights)
            .fold(DVector::zeros(n), |acc, (y, w)| acc + y * *w);
        mean += sigma * &y_w;
        // C^-1/2 y_w through the eigenbasis.
        let inv_sqrt = &basis * DMatrix::from_diagonal(&axes.map(|a| 1.0 / a)) * basis.transpose();
        p_sigma = (1.0 - c_sigma) * &p_sigma
            + (c_sigma * (2.0 - c_sigma) * mu_eff).sqrt() * (&inv_sqrt * &y_w);
        let norm_ps = p_sigma.norm();
        let h_sigma = norm_ps / (1.0 - (1.0 - c_sigma).powi(2 * generation as i32)).sqrt()
            < (1.4 + 2.0 / (nf + 1.0)) * chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        p_c = (1.0 - c_c) * &p_c + h * (c_c * (2.0 - c_c) * mu_eff).sqrt() * &y_w;
        let rank_mu = steps
            .iter()
            .zip(&weights)
            .fold(DMatrix::zeros(n, n), |acc, (y, w)| {
                acc + *w * y * y.transpose()
            });
        cov = (1.0 - c_1 - c_mu) * &cov
            + c_1 * (&p_c * p_c.transpose() + (1.0 - h) * c_c * (2.0 - c_c) * &cov)
            + c_mu * rank_mu;
        // Keep C symmetric against rounding.
        cov = (&cov + cov.transpose()) * 0.5;
        sigma *= ((c_sigma / d_sigma) * (norm_ps / chi_n - 1.0)).exp();
    }
    let (best, best_value) =
        best.unwrap_or_else(|| (mean.iter().copied().collect(), f64::NEG_INFINITY));
    Ok(SearchOutcome {
        best,
        best_value,
        evaluations,
        iterations: generation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::convert::Infallible;

    fn rosenbrock(x: &[f64]) -> f64 {
        x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }

    #[test]
    fn finds_the_rosenbrock_minimum_inside_the_box() {
        let config = CmaesConfig {
            sigma: 0.25,
            tolerance: 1e-10,
            ..CmaesConfig::default()
        };
        let out = cmaes(&config, &[-1.0; 4], 2.0, 20_000, 7, |pts: &[Vec<f64>]| {
            Ok::<_, Infallible>(pts.iter().map(|p| Some(-rosenbrock(p))).collect())
        })
        .unwrap();
        assert!(-out.best_value < 1e-10, "f = {}", -out.best_value);
        for x in &out.best {
            assert!((x - 1.0).abs() < 1e-4, "{:?}", out.best);
        }
        assert!(out.evaluations <= 20_000);
    }

    #[test]
    fn seeded_and_bounded_with_failures_ranked_last() {
        // The optimum of the sphere lies at 0.3 per coordinate, outside the box [-0.2, 0.2]; the region
        // x0 < -0.1 fails. The search must end on the box corner and never evaluate outside it.
        let run = |seed| {
            let mut outside = false;
            let out = cmaes(
                &CmaesConfig::default(),
                &[0.0; 3],
                0.2,
                3000,
                seed,
                |pts: &[Vec<f64>]| {
                    outside |= pts.iter().flatten().any(|v| v.abs() > 0.2);
                    Ok::<_, Infallible>(
                        pts.iter()
                            .map(|p| {
                                (p[0] >= -0.1)
                                    .then(|| -p.iter().map(|v| (v - 0.3).powi(2)).sum::<f64>())
                            })
                            .collect(),
                    )
                },
            )
            .unwrap();
            assert!(!outside);
            out
        };
        let a = run(3);
        let b = run(3);
        assert_eq!(a.best, b.best);
        for x in &a.best {
            assert!((x - 0.2).abs() < 1e-3, "{:?}", a.best);
        }
    }
}
