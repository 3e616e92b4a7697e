//! The trust region itself, free of solvers and lakes: the radius and its update from how well the clone
//! predicted the CFD's gain, the rule that accepts a new centre, and the seeded gaits sampled around a
//! proposal. All lengths are in the search space's normalised coordinates (see
//! [`wriggler_optimise::space::GaitSpace`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::ConfigIssue;

/// How the trust radius starts and changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RadiusConfig {
    /// Half-width of the first trust region around the start gait, in units of each parameter's scale (the
    /// search box's units): where the clone's dataset lies. Default 0.05 (the paper dataset's +-5%).
    pub initial: f64,
    /// The radius never shrinks below this. Default 0.005.
    pub min: f64,
    /// The radius never grows above this; 0 (default) for the search box's half-width.
    pub max: f64,
    /// Factor applied when the CFD's gain agrees with the clone's prediction. Default 2.
    pub grow: f64,
    /// Factor applied when it does not. Default 0.5.
    pub shrink: f64,
    /// The CFD's gain over the clone's predicted gain at or above which they agree (the radius grows).
    /// Default 0.75.
    pub agree: f64,
    /// The ratio below which they disagree (the radius shrinks). Default 0.25.
    pub disagree: f64,
}

impl Default for RadiusConfig {
    fn default() -> Self {
        Self {
            initial: 0.05,
            min: 0.005,
            max: 0.0,
            grow: 2.0,
            shrink: 0.5,
            agree: 0.75,
            disagree: 0.25,
        }
    }
}

impl RadiusConfig {
    /// Range checks against the search box half-width `bound`; issues name the field.
    pub fn check(&self, bound: f64) -> Result<(), ConfigIssue> {
        let max = self.max_for(bound);
        if !(self.max.is_finite() && self.max >= 0.0 && self.max <= bound) {
            return Err(ConfigIssue::at(
                "max",
                format!(
                    "must be in (0, search.bound = {bound}] (or 0 for the bound), got {}",
                    self.max
                ),
            ));
        }
        if !(self.initial.is_finite() && self.initial > 0.0 && self.initial <= max) {
            return Err(ConfigIssue::at(
                "initial",
                format!(
                    "must be in (0, {max}] (the largest radius), got {}",
                    self.initial
                ),
            ));
        }
        if !(self.min.is_finite() && self.min > 0.0 && self.min <= self.initial) {
            return Err(ConfigIssue::at(
                "min",
                format!(
                    "must be in (0, initial = {}], got {}",
                    self.initial, self.min
                ),
            ));
        }
        if !(self.grow.is_finite() && self.grow >= 1.0) {
            return Err(ConfigIssue::at(
                "grow",
                format!("must be >= 1, got {}", self.grow),
            ));
        }
        if !(self.shrink > 0.0 && self.shrink < 1.0) {
            return Err(ConfigIssue::at(
                "shrink",
                format!("must be in (0, 1), got {}", self.shrink),
            ));
        }
        if !(self.disagree.is_finite() && self.agree.is_finite() && self.disagree < self.agree) {
            return Err(ConfigIssue::at(
                "agree",
                format!(
                    "must be finite and above disagree = {}, got {}",
                    self.disagree, self.agree
                ),
            ));
        }
        Ok(())
    }

    /// The largest radius in a search box of half-width `bound`.
    pub fn max_for(&self, bound: f64) -> f64 {
        if self.max == 0.0 { bound } else { self.max }
    }

    /// The radius after an iteration at radius `radius` whose CFD gain over the clone's predicted gain was
    /// `ratio` (NaN when there was nothing to compare: a failed rollout, or no predicted gain), in a box of
    /// half-width `bound`. Agreement grows it, disagreement (or no ratio) shrinks it, anything between
    /// keeps it; it stays in `[min, max]`.
    pub fn update(&self, radius: f64, ratio: f64, bound: f64) -> f64 {
        let next = if ratio >= self.agree {
            radius * self.grow
        } else if ratio >= self.disagree {
            radius
        } else {
            radius * self.shrink
        };
        next.clamp(self.min, self.max_for(bound))
    }
}

/// The ratio of the CFD's gain to the clone's predicted gain, from the centre's and the proposal's values on
/// each; NaN when the clone predicted no gain or a value is missing (a failed rollout).
pub fn agreement(
    cfd_centre: f64,
    cfd_proposal: Option<f64>,
    clone_centre: Option<f64>,
    clone_proposal: f64,
) -> f64 {
    match (cfd_proposal, clone_centre) {
        (Some(cfd), Some(centre)) if clone_proposal > centre => {
            (cfd - cfd_centre) / (clone_proposal - centre)
        }
        _ => f64::NAN,
    }
}

/// The new centre among the CFD's answers `values` (in order; None for a failed rollout): the index of the
/// best one if it beats the current centre's `centre`, else None (no improvement: the centre stays).
pub fn accept(centre: f64, values: &[Option<f64>]) -> Option<usize> {
    values
        .iter()
        .enumerate()
        .filter_map(|(i, v)| v.map(|v| (i, v)))
        .filter(|&(_, v)| v > centre)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// `count` points drawn uniformly in the box of half-width `spread` around `around`, each clamped to the
/// search box `[-bound, bound]`; seeded, so that a re-run draws the same gaits.
pub fn samples_around(
    around: &[f64],
    spread: f64,
    count: usize,
    bound: f64,
    seed: u64,
) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            around
                .iter()
                .map(|&c| (c + spread * (2.0 * rng.r#gen::<f64>() - 1.0)).clamp(-bound, bound))
                .collect()
        })
        .collect()
}

/// The point `centre + step`, clamped to the search box `[-bound, bound]`: an inner optimiser's coordinates
/// (a box of half-width the radius, centred at zero) in the search space.
pub fn shifted(centre: &[f64], step: &[f64], bound: f64) -> Vec<f64> {
    centre
        .iter()
        .zip(step)
        .map(|(c, s)| (c + s).clamp(-bound, bound))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_radius_grows_on_agreement_shrinks_on_disagreement_and_stays_in_bounds() {
        let r = RadiusConfig::default();
        let bound = 0.2;
        assert_eq!(r.update(0.05, 1.0, bound), 0.1);
        assert_eq!(r.update(0.05, 0.75, bound), 0.1);
        assert_eq!(r.update(0.05, 0.5, bound), 0.05);
        assert_eq!(r.update(0.05, 0.25, bound), 0.05);
        assert_eq!(r.update(0.05, 0.1, bound), 0.025);
        // The CFD went the other way, or nothing to compare: shrink.
        assert_eq!(r.update(0.05, -2.0, bound), 0.025);
        assert_eq!(r.update(0.05, f64::NAN, bound), 0.025);
        // Bounded by the box and by `min`.
        assert_eq!(r.update(0.15, 1.0, bound), 0.2);
        assert_eq!(r.update(0.006, -1.0, bound), 0.005);
        let capped = RadiusConfig {
            max: 0.08,
            ..RadiusConfig::default()
        };
        assert_eq!(capped.update(0.05, 3.0, bound), 0.08);
    }

    #[test]
    fn agreement_is_the_ratio_of_gains_or_nan() {
        assert!((agreement(1.0, Some(1.5), Some(2.0), 3.0) - 0.5).abs() < 1e-15);
        assert!((agreement(1.0, Some(0.5), Some(2.0), 3.0) + 0.5).abs() < 1e-15);
        // No predicted gain, a failed rollout, a failed clone rollout.
        assert!(agreement(1.0, Some(1.5), Some(3.0), 3.0).is_nan());
        assert!(agreement(1.0, None, Some(2.0), 3.0).is_nan());
        assert!(agreement(1.0, Some(1.5), None, 3.0).is_nan());
    }

    #[test]
    fn only_a_confirmed_improvement_moves_the_centre() {
        assert_eq!(
            accept(1.0, &[Some(1.2), Some(1.5), None, Some(1.1)]),
            Some(1)
        );
        assert_eq!(accept(1.0, &[Some(0.9), None]), None);
        // Equal is no improvement; failures never win.
        assert_eq!(accept(1.0, &[Some(1.0)]), None);
        assert_eq!(accept(1.0, &[None, None]), None);
    }

    #[test]
    fn samples_are_seeded_within_the_spread_and_the_box() {
        let around = [0.0, 0.19, -0.1];
        let a = samples_around(&around, 0.05, 20, 0.2, 7);
        assert_eq!(a, samples_around(&around, 0.05, 20, 0.2, 7));
        assert_ne!(a, samples_around(&around, 0.05, 20, 0.2, 8));
        for p in &a {
            for (v, c) in p.iter().zip(&around) {
                assert!((v - c).abs() <= 0.05 + 1e-15 && v.abs() <= 0.2);
            }
        }
        assert_eq!(shifted(&[0.15, 0.0], &[0.1, -0.05], 0.2), vec![0.2, -0.05]);
    }

    #[test]
    fn radius_settings_outside_the_box_are_refused_by_name() {
        let bad = |r: RadiusConfig| r.check(0.2).unwrap_err().path.to_string();
        assert_eq!(
            bad(RadiusConfig {
                initial: 0.3,
                ..RadiusConfig::default()
            }),
            "initial"
        );
        assert_eq!(
            bad(RadiusConfig {
                initial: 0.0,
                ..RadiusConfig::default()
            }),
            "initial"
        );
        assert_eq!(
            bad(RadiusConfig {
                max: 0.5,
                ..RadiusConfig::default()
            }),
            "max"
        );
        assert_eq!(
            bad(RadiusConfig {
                shrink: 1.0,
                ..RadiusConfig::default()
            }),
            "shrink"
        );
        assert!(RadiusConfig::default().check(0.2).is_ok());
    }
}
