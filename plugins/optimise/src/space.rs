//! The search space of the gait optimisers: some of the 12 parameters, each moved in units of its natural
//! scale around the start gait and kept inside a box, so that every optimiser sees a well-scaled problem.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::ConfigIssue;
use wriggler_swimmer::GaitParams;

/// Which parameters an optimiser moves and how far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SearchConfig {
    /// The parameters that move, by paper name `p01`..`p12`. Default `p01`..`p11` (amplitude and phase):
    /// omega changes the time scale, which a surrogate trained at one frequency has not seen.
    pub vary: Vec<String>,
    /// Half-width of the search box around the start gait, in units of each parameter's scale (its magnitude,
    /// or for a zero coefficient the peak of its polynomial over the body). Default 0.2.
    pub bound: f64,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            vary: GaitParams::NAMES[..11]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            bound: 0.2,
        }
    }
}

impl SearchConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if self.vary.is_empty() {
            return Err(ConfigIssue::at("vary", "name at least one parameter"));
        }
        for (k, name) in self.vary.iter().enumerate() {
            if !GaitParams::NAMES.contains(&name.as_str()) {
                return Err(ConfigIssue::at(
                    &format!("vary[{k}]"),
                    format!("unknown parameter `{name}` (p01..p12)"),
                ));
            }
            if self.vary[..k].contains(name) {
                return Err(ConfigIssue::at(
                    &format!("vary[{k}]"),
                    format!("`{name}` is listed twice"),
                ));
            }
        }
        if !(self.bound.is_finite() && self.bound > 0.0 && self.bound < 1.0) {
            return Err(ConfigIssue::at(
                "bound",
                format!("must be in (0, 1), got {}", self.bound),
            ));
        }
        Ok(())
    }
}

/// Normalised coordinates x of the varied parameters: `p_i = start_i + x_k scale_i`, with every x_k in
/// `[-bound, bound]` (or, for a [`GaitSpace::region`] of a larger box, in the part of `[-bound, bound]`
/// that lies inside that box).
#[derive(Clone, Debug)]
pub struct GaitSpace {
    start: GaitParams,
    indices: Vec<usize>,
    scales: Vec<f64>,
    bound: f64,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl GaitSpace {
    /// The space of `config` around `start`. Parameters whose scale is zero (a polynomial that vanishes over
    /// the whole body) cannot be scaled and are an error naming them.
    pub fn new(start: &GaitParams, config: &SearchConfig) -> Result<Self, String> {
        let all = start.parameter_scales();
        let mut indices = Vec::new();
        let mut scales = Vec::new();
        for name in &config.vary {
            let i = GaitParams::NAMES
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| format!("unknown parameter `{name}`"))?;
            if all[i] <= 0.0 {
                return Err(format!(
                    "parameter {name} has no scale at the start gait (its polynomial is zero over the body)"
                ));
            }
            indices.push(i);
            scales.push(all[i]);
        }
        let n = indices.len();
        Ok(Self {
            start: start.clone(),
            indices,
            scales,
            bound: config.bound,
            lower: vec![-config.bound; n],
            upper: vec![config.bound; n],
        })
    }

    /// The box of half-width `radius` around the point `centre` of this space, cut to this space's box:
    /// coordinates are measured from the gait at `centre` in this space's scales (so a step means the same
    /// change of the parameters in both), and `bound()` is `radius`.
    pub fn region(&self, centre: &[f64], radius: f64) -> GaitSpace {
        let (lower, upper) = centre
            .iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(c, (lo, hi))| ((lo - c).max(-radius), (hi - c).min(radius)))
            .unzip();
        GaitSpace {
            start: self.gait(centre),
            indices: self.indices.clone(),
            scales: self.scales.clone(),
            bound: radius,
            lower,
            upper,
        }
    }

    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.indices.len()
    }

    /// Whether p12 (omega) is among the varied parameters.
    pub fn varies_omega(&self) -> bool {
        self.indices.contains(&11)
    }

    /// The varied parameters' indices into the 12 (paper order).
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// The box half-width (a region's radius), the unit of the optimisers' step sizes.
    pub fn bound(&self) -> f64 {
        self.bound
    }

    /// The gait at `x` (clamped into the box).
    pub fn gait(&self, x: &[f64]) -> GaitParams {
        let mut p = self.start.to_vector();
        for (k, (&i, &s)) in self.indices.iter().zip(&self.scales).enumerate() {
            p[i] += x[k].clamp(self.lower[k], self.upper[k]) * s;
        }
        GaitParams::from_vector(&p)
    }

    /// The coordinates of `gait` (other parameters ignored).
    pub fn coordinates(&self, gait: &GaitParams) -> Vec<f64> {
        let p = gait.to_vector();
        let p0 = self.start.to_vector();
        self.indices
            .iter()
            .zip(&self.scales)
            .map(|(&i, &s)| (p[i] - p0[i]) / s)
            .collect()
    }

    /// `x` clamped into the box.
    pub fn clamp(&self, x: &mut [f64]) {
        for (k, v) in x.iter_mut().enumerate() {
            *v = v.clamp(self.lower[k], self.upper[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_round_trip_and_scale_by_magnitude() {
        let start = GaitParams::larva_default();
        let space = GaitSpace::new(&start, &SearchConfig::default()).unwrap();
        assert_eq!(space.dim(), 11);
        assert_eq!(space.coordinates(&start), vec![0.0; 11]);
        let x: Vec<f64> = (0..11).map(|k| 0.01 * k as f64).collect();
        let back = space.coordinates(&space.gait(&x));
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12);
        }
        // Clamped to the box.
        let far = space.gait(&[5.0; 11]);
        for v in space.coordinates(&far) {
            assert!((v - 0.2).abs() < 1e-12);
        }
        let bad = SearchConfig {
            vary: vec!["p13".into()],
            ..SearchConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().path.to_string(), "vary[0]");
    }

    #[test]
    fn a_region_moves_the_parameters_as_the_space_does_and_stays_in_its_box() {
        let start = GaitParams::larva_default();
        let space = GaitSpace::new(&start, &SearchConfig::default()).unwrap();
        let centre: Vec<f64> = (0..11).map(|k| 0.19 - 0.03 * k as f64).collect();
        let region = space.region(&centre, 0.05);
        assert_eq!(region.bound(), 0.05);
        assert_eq!(region.coordinates(&space.gait(&centre)), vec![0.0; 11]);
        let step: Vec<f64> = (0..11).map(|k| 0.004 * k as f64 - 0.02).collect();
        let inside: Vec<f64> = centre.iter().zip(&step).map(|(c, s)| c + s).collect();
        for (a, b) in region
            .gait(&step)
            .to_vector()
            .iter()
            .zip(space.gait(&inside).to_vector())
        {
            assert!((a - b).abs() < 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
        // A long step stops at the radius, or at the outer box where that is nearer (coordinate 0 sits at
        // 0.19 of a 0.2 box).
        let far = region.coordinates(&region.gait(&[1.0; 11]));
        assert!((far[0] - 0.01).abs() < 1e-12);
        assert!((far[5] - 0.05).abs() < 1e-12);
        let mut x = vec![-1.0; 11];
        region.clamp(&mut x);
        assert!((x[0] + 0.05).abs() < 1e-12);
        let outer = space.coordinates(&region.gait(&x));
        assert!(outer.iter().all(|v| *v >= -0.2 - 1e-12));
    }
}
