//! Finite-difference hill climbing, the paper's baseline: a step `delta` along each coordinate (one-sided or
//! central), the neighbours of one update evaluated together, then either the best improving neighbour or a
//! step along the finite-difference gradient. Maximises; coordinates stay inside `[-bound, bound]`.
//!
//! One-sided neighbours lie on one side per coordinate, the side that last improved (initially +delta); a
//! coordinate whose neighbour did not improve looks at the other side next time, and `delta` shrinks only
//! after both sides of every coordinate have failed in consecutive updates.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::ConfigIssue;

/// Where the neighbours lie.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Differences {
    /// x + delta s_i e_i with a side s_i = +-1 per coordinate: one rollout per parameter and update.
    OneSided,
    /// x +- delta e_i: two rollouts per parameter and update.
    Central,
}

/// How an update moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Update {
    /// To the best neighbour if it improves on the current point.
    BestNeighbour,
    /// Along the finite-difference gradient by `step`, if that point improves (one more rollout).
    Gradient,
}

/// Settings of the hill climber (lengths as fractions of the search box half-width).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct HillClimbConfig {
    /// Neighbour offset along each coordinate. Default 0.25.
    pub delta: f64,
    /// `one-sided` (default) or `central` differences.
    pub differences: Differences,
    /// `best-neighbour` (default) or `gradient`.
    pub update: Update,
    /// Length of a gradient step. Default 0.25.
    pub step: f64,
    /// Factor applied to `delta` (and `step`) after an update that does not improve. Default 0.5.
    pub shrink: f64,
    /// Stop once `delta` falls below this. Default 0.025.
    pub min_delta: f64,
}

impl Default for HillClimbConfig {
    fn default() -> Self {
        Self {
            delta: 0.25,
            differences: Differences::OneSided,
            update: Update::BestNeighbour,
            step: 0.25,
            shrink: 0.5,
            min_delta: 0.025,
        }
    }
}

impl HillClimbConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        for (name, v) in [
            ("delta", self.delta),
            ("step", self.step),
            ("min_delta", self.min_delta),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigIssue::at(name, format!("must be > 0, got {v}")));
            }
        }
        if !(self.shrink > 0.0 && self.shrink < 1.0) {
            return Err(ConfigIssue::at(
                "shrink",
                format!("must be in (0, 1), got {}", self.shrink),
            ));
        }
        Ok(())
    }
}

/// The result of a search.
#[derive(Clone, Debug)]
pub struct SearchOutcome {
    /// The best point found.
    pub best: Vec<f64>,
    /// Its objective.
    pub best_value: f64,
    /// Objective evaluations spent (rollouts).
    pub evaluations: usize,
    /// Updates (hill climbing) or generations (CMA-ES).
    pub iterations: usize,
}

/// Maximises the objective from `start` with at most `budget` evaluations. `evaluate` gets a batch of points
/// (evaluated in parallel by the caller) and returns each one's objective, or None for a failed evaluation (a
/// rollout that failed: never accepted). Errors from `evaluate` end the search.
pub fn hill_climb<E>(
    config: &HillClimbConfig,
    start: &[f64],
    bound: f64,
    budget: usize,
    mut evaluate: impl FnMut(&[Vec<f64>]) -> Result<Vec<Option<f64>>, E>,
) -> Result<SearchOutcome, E> {
    let n = start.len();
    let clamp = |mut x: Vec<f64>| {
        for v in &mut x {
            *v = v.clamp(-bound, bound);
        }
        x
    };
    let mut x = clamp(start.to_vec());
    let mut evaluations = 1;
    let Some(mut fx) = evaluate(std::slice::from_ref(&x))?[0] else {
        // The start itself failed: there is nothing to climb from.
        return Ok(SearchOutcome {
            best: x,
            best_value: f64::NEG_INFINITY,
            evaluations,
            iterations: 0,
        });
    };
    let (mut delta, mut step) = (config.delta * bound, config.step * bound);
    let min_delta = config.min_delta * bound;
    let mut iterations = 0;
    let mut side = vec![1.0; n];
    let mut failed_before = false;
    let per_update = match config.differences {
        Differences::OneSided => n,
        Differences::Central => 2 * n,
    } + usize::from(config.update == Update::Gradient);
    while delta >= min_delta && evaluations + per_update <= budget {
        iterations += 1;
        let mut points = Vec::with_capacity(2 * n);
        for i in 0..n {
            let mut p = x.clone();
            p[i] += match config.differences {
                Differences::OneSided => side[i] * delta,
                Differences::Central => delta,
            };
            points.push(clamp(p));
            if config.differences == Differences::Central {
                let mut m = x.clone();
                m[i] -= delta;
                points.push(clamp(m));
            }
        }
        let scores = evaluate(&points)?;
        evaluations += points.len();
        let previous = fx;
        let improved = match config.update {
            Update::BestNeighbour => {
                let best = scores
                    .iter()
                    .enumerate()
                    .filter_map(|(k, s)| s.map(|v| (k, v)))
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                match best {
                    Some((k, v)) if v > fx => {
                        x = points[k].clone();
                        fx = v;
                        true
                    }
                    _ => false,
                }
            }
            Update::Gradient => {
                let gradient = finite_difference_gradient(config, &scores, fx, delta, &side);
                let norm = gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
                if norm > 0.0 {
                    let candidate = clamp(
                        x.iter()
                            .zip(&gradient)
                            .map(|(xi, gi)| xi + step * gi / norm)
                            .collect(),
                    );
                    evaluations += 1;
                    match evaluate(std::slice::from_ref(&candidate))?[0] {
                        Some(v) if v > fx => {
                            x = candidate;
                            fx = v;
                            true
                        }
                        _ => false,
                    }
                } else {
                    false
                }
            }
        };
        if config.differences == Differences::OneSided {
            for (s, score) in side.iter_mut().zip(&scores) {
                if !score.is_some_and(|v| v > previous) {
                    *s = -*s;
                }
            }
        }
        let both_sides_failed = config.differences == Differences::Central || failed_before;
        if !improved && both_sides_failed {
            delta *= config.shrink;
            step *= config.shrink;
        }
        failed_before = !improved && !both_sides_failed;
    }
    Ok(SearchOutcome {
        best: x,
        best_value: fx,
        evaluations,
        iterations,
    })
}

/// The gradient from the neighbours' scores (laid out as [`hill_climb`] builds them). A failed neighbour
/// contributes nothing along its coordinate, or the one-sided difference of the other side when central.
fn finite_difference_gradient(
    config: &HillClimbConfig,
    scores: &[Option<f64>],
    fx: f64,
    delta: f64,
    side: &[f64],
) -> Vec<f64> {
    (0..side.len())
        .map(|i| match config.differences {
            Differences::OneSided => scores[i].map_or(0.0, |f| (f - fx) / (side[i] * delta)),
            Differences::Central => match (scores[2 * i], scores[2 * i + 1]) {
                (Some(p), Some(m)) => (p - m) / (2.0 * delta),
                (Some(p), None) => (p - fx) / delta,
                (None, Some(m)) => (fx - m) / delta,
                (None, None) => 0.0,
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::convert::Infallible;

    /// A concave quadratic with its maximum 1.0 at c, anisotropic so that the gradient step matters.
    fn bowl(x: &[f64]) -> f64 {
        let c = [0.1, -0.05, 0.07];
        1.0 - x
            .iter()
            .zip(c)
            .enumerate()
            .map(|(i, (xi, ci))| (i as f64 + 1.0) * (xi - ci).powi(2))
            .sum::<f64>()
    }

    fn batch(points: &[Vec<f64>]) -> Result<Vec<Option<f64>>, Infallible> {
        Ok(points.iter().map(|p| Some(bowl(p))).collect())
    }

    #[test]
    fn best_neighbour_climbs_to_the_maximum() {
        let config = HillClimbConfig::default();
        let out = hill_climb(&config, &[0.0; 3], 0.2, 10_000, batch).unwrap();
        // The lattice walk ends within the final step size of the optimum.
        for (x, c) in out.best.iter().zip([0.1, -0.05, 0.07]) {
            assert!((x - c).abs() <= 0.01, "{:?}", out.best);
        }
        assert!(out.best_value > 1.0 - 1e-3);
        // One-sided: 3 rollouts per update plus the start.
        assert_eq!(out.evaluations, 1 + 3 * out.iterations);
    }

    #[test]
    fn central_gradient_steps_climb_and_respect_the_budget() {
        let config = HillClimbConfig {
            differences: Differences::Central,
            update: Update::Gradient,
            min_delta: 5e-4,
            ..HillClimbConfig::default()
        };
        let out = hill_climb(&config, &[0.0; 3], 0.2, 200, batch).unwrap();
        assert!(out.evaluations <= 200);
        assert!(out.best_value > 1.0 - 1e-4, "{}", out.best_value);
    }

    #[test]
    fn failed_neighbours_are_never_accepted_and_the_box_holds() {
        // Everything beyond x0 > 0.05 fails; the maximum of the rest is on that edge.
        let out = hill_climb(
            &HillClimbConfig::default(),
            &[0.0; 3],
            0.08,
            10_000,
            |pts: &[Vec<f64>]| -> Result<_, Infallible> {
                Ok(pts
                    .iter()
                    .map(|p| (p[0] <= 0.05).then(|| bowl(p)))
                    .collect())
            },
        )
        .unwrap();
        assert!(out.best[0] <= 0.05 && out.best[0] > 0.04, "{:?}", out.best);
        assert!(out.best.iter().all(|x| x.abs() <= 0.08));
    }
}
