//! Gaits sampled around a centre gait: a Latin hypercube or a grid over a box of relative half-widths.

use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use wriggler_plugin::ConfigIssue;
use wriggler_swimmer::GaitParams;

/// How the parameter box is filled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// `samples` points, one in each of `samples` equal slices of every varied parameter (seeded).
    LatinHypercube,
    /// Every combination of `grid_points` evenly spaced values of each varied parameter (box corners
    /// included); the centre is in the grid when `grid_points` is odd.
    Grid,
}

/// Where the sampled gaits lie.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingConfig {
    /// Latin hypercube or grid.
    pub method: Method,
    /// Number of gaits (Latin hypercube), per batch.
    pub samples: usize,
    /// Latin hypercubes of `samples` gaits drawn one after another (Latin hypercube only). Batch 0 is the
    /// design one batch would give, and batch b does not depend on how many follow, so raising `batches`
    /// grows a dataset: the rollouts of the earlier batches are identical and come from the lake.
    #[serde(skip_serializing_if = "is_one")]
    pub batches: usize,
    /// Values per varied parameter (grid).
    pub grid_points: usize,
    /// The parameters that vary, by paper name `p01`..`p12` (amplitude a0..a5, phase b0..b4, omega).
    /// Default: the amplitude and phase coefficients (`p01`..`p11`); omega changes the time scale, which the
    /// clone sees only through the frame interval.
    pub vary: Vec<String>,
    /// Relative half-width of every varied parameter: it ranges over centre +- range x scale, where the
    /// scale is the parameter's own magnitude, or for a coefficient that is zero at the centre the peak of
    /// its polynomial over the body (max |theta0(s)| or max |phi(s)|, s in [0, 1]): the largest change such a
    /// term can make (at s = 1), so zero coefficients vary too, by a fraction of the envelope.
    pub relative_range: f64,
    /// Per-parameter relative half-widths that replace `relative_range`, e.g. `{p03: 0.2}`.
    pub ranges: BTreeMap<String, f64>,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        Self {
            method: Method::LatinHypercube,
            samples: 12,
            batches: 1,
            grid_points: 3,
            vary: GaitParams::NAMES[..11]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            relative_range: 0.1,
            ranges: BTreeMap::new(),
        }
    }
}

// A default of 1 is left out of the settings' JSON, so that configurations written before `batches` keep
// their content hash (and their cached steps).
fn is_one(n: &usize) -> bool {
    *n == 1
}

/// Added (times the batch number) to the step seed for each batch after the first.
const BATCH_SEED_STRIDE: u64 = 0x2545_f491_4f6c_dd1d;

fn parameter_index(name: &str) -> Option<usize> {
    GaitParams::NAMES.iter().position(|n| *n == name)
}

impl SamplingConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if self.vary.is_empty() {
            return Err(ConfigIssue::at("vary", "vary at least one parameter"));
        }
        for (i, name) in self.vary.iter().enumerate() {
            if parameter_index(name).is_none() {
                return Err(ConfigIssue::at(
                    &format!("vary[{i}]"),
                    format!("unknown parameter `{name}` (p01..p12)"),
                ));
            }
        }
        for (name, r) in &self.ranges {
            if parameter_index(name).is_none() {
                return Err(ConfigIssue::at(
                    &format!("ranges.{name}"),
                    format!("unknown parameter `{name}` (p01..p12)"),
                ));
            }
            if !(r.is_finite() && *r >= 0.0 && *r < 1.0) {
                return Err(ConfigIssue::at(
                    &format!("ranges.{name}"),
                    format!("must be in [0, 1), got {r}"),
                ));
            }
        }
        if !(self.relative_range.is_finite() && (0.0..1.0).contains(&self.relative_range)) {
            return Err(ConfigIssue::at(
                "relative_range",
                format!("must be in [0, 1), got {}", self.relative_range),
            ));
        }
        match self.method {
            Method::LatinHypercube if self.samples < 1 || self.samples > 100_000 => {
                Err(ConfigIssue::at(
                    "samples",
                    format!("must be in [1, 100000], got {}", self.samples),
                ))
            }
            Method::LatinHypercube if self.batches < 1 || self.samples * self.batches > 100_000 => {
                Err(ConfigIssue::at(
                    "batches",
                    format!(
                        "{} batches of {} gaits: need 1 to 100000 gaits in all",
                        self.batches, self.samples
                    ),
                ))
            }
            Method::Grid if self.batches != 1 => Err(ConfigIssue::at(
                "batches",
                format!(
                    "batches are Latin hypercubes; a grid has one (got {})",
                    self.batches
                ),
            )),
            Method::Grid if self.grid_points < 2 => Err(ConfigIssue::at(
                "grid_points",
                format!("must be at least 2, got {}", self.grid_points),
            )),
            Method::Grid if (self.grid_points as f64).powi(self.vary.len() as i32) > 100_000.0 => {
                Err(ConfigIssue::at(
                    "grid_points",
                    format!(
                        "{}^{} gaits is more than 100000: vary fewer parameters",
                        self.grid_points,
                        self.vary.len()
                    ),
                ))
            }
            _ => Ok(()),
        }
    }

    /// The half-width of each of the 12 parameters around `centre` (zero for those that do not vary).
    pub fn half_widths(&self, centre: &GaitParams) -> [f64; 12] {
        let scales = centre.parameter_scales();
        let mut out = [0.0; 12];
        for name in &self.vary {
            let i = parameter_index(name).expect("checked");
            let scale = scales[i];
            let r = self
                .ranges
                .get(name)
                .copied()
                .unwrap_or(self.relative_range);
            out[i] = r * scale;
        }
        out
    }

    /// The sampled gaits, in a reproducible order for `seed` (the grid ignores the seed).
    pub fn sample(&self, centre: &GaitParams, seed: u64) -> Vec<GaitParams> {
        let p = centre.to_vector();
        let half = self.half_widths(centre);
        let varied: Vec<usize> = (0..12).filter(|i| half[*i] > 0.0).collect();
        // Unit-cube coordinates in [-1, 1] per varied parameter.
        let unit: Vec<Vec<f64>> = match self.method {
            Method::LatinHypercube => (0..self.batches as u64)
                .flat_map(|b| {
                    latin_hypercube(
                        self.samples,
                        varied.len(),
                        seed.wrapping_add(b.wrapping_mul(BATCH_SEED_STRIDE)),
                    )
                })
                .collect(),
            Method::Grid => {
                let g = self.grid_points;
                let total = g.pow(varied.len() as u32);
                (0..total)
                    .map(|mut k| {
                        (0..varied.len())
                            .map(|_| {
                                let digit = k % g;
                                k /= g;
                                2.0 * digit as f64 / (g - 1) as f64 - 1.0
                            })
                            .collect()
                    })
                    .collect()
            }
        };
        unit.into_iter()
            .map(|u| {
                let mut v = p;
                for (coord, &i) in u.iter().zip(&varied) {
                    v[i] += coord * half[i];
                }
                GaitParams::from_vector(&v)
            })
            .collect()
    }
}

/// `n` points of a Latin hypercube in `[-1, 1]^dims`: in every dimension, one point in each of `n` equal
/// slices.
fn latin_hypercube(n: usize, dims: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut columns: Vec<Vec<f64>> = Vec::new();
    for _ in 0..dims {
        let mut slots: Vec<usize> = (0..n).collect();
        slots.shuffle(&mut rng);
        columns.push(
            slots
                .iter()
                .map(|&k| 2.0 * (k as f64 + rng.r#gen::<f64>()) / n as f64 - 1.0)
                .collect(),
        );
    }
    (0..n)
        .map(|row| columns.iter().map(|c| c[row]).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Which of `n` equal slices of parameter `i`'s range each gait falls in, sorted: `0..n` for a Latin
    /// hypercube of `n` gaits.
    fn sorted_slices(
        gaits: &[GaitParams],
        config: &SamplingConfig,
        i: usize,
        n: usize,
    ) -> Vec<usize> {
        let centre = GaitParams::larva_default();
        let (c, half) = (centre.to_vector(), config.half_widths(&centre));
        let mut slices: Vec<usize> = gaits
            .iter()
            .map(|g| {
                let u = (g.to_vector()[i] - c[i]) / half[i];
                assert!((-1.0..=1.0).contains(&u));
                (((u + 1.0) / 2.0) * n as f64).floor() as usize
            })
            .collect();
        slices.sort();
        slices
    }

    #[test]
    fn latin_hypercube_puts_one_sample_in_every_slice_and_is_seeded() {
        let centre = GaitParams::larva_default();
        let config = SamplingConfig {
            samples: 10,
            ..SamplingConfig::default()
        };
        let a = config.sample(&centre, 7);
        assert_eq!(a, config.sample(&centre, 7));
        assert_ne!(a, config.sample(&centre, 8));
        let half = config.half_widths(&centre);
        for (i, h) in half.iter().enumerate().take(11) {
            assert!(*h > 0.0, "p{:02} varies", i + 1);
            assert_eq!(
                sorted_slices(&a, &config, i, 10),
                (0..10).collect::<Vec<_>>()
            );
        }
        // Omega is not varied by default.
        assert!(a.iter().all(|g| g.omega == centre.omega));
    }

    #[test]
    fn batches_grow_a_design_without_changing_its_first_batch() {
        let centre = GaitParams::larva_default();
        let one = SamplingConfig {
            samples: 10,
            ..SamplingConfig::default()
        };
        let three = SamplingConfig {
            batches: 3,
            ..one.clone()
        };
        let a = one.sample(&centre, 7);
        let b = three.sample(&centre, 7);
        assert_eq!(b.len(), 30);
        assert_eq!(&b[..10], &a[..], "batch 0 is the one-batch design");
        assert_eq!(
            &three.sample(&centre, 7)[..20],
            &SamplingConfig {
                batches: 2,
                ..one.clone()
            }
            .sample(&centre, 7)[..]
        );
        // Each batch is a Latin hypercube of its own, and not a copy of another.
        for batch in b.chunks(10) {
            assert_eq!(
                sorted_slices(batch, &three, 0, 10),
                (0..10).collect::<Vec<_>>()
            );
        }
        assert_ne!(&b[10..20], &b[..10]);
        // One batch leaves the settings' JSON as before `batches` existed.
        assert!(serde_json::to_value(&one).unwrap().get("batches").is_none());
        assert_eq!(serde_json::to_value(&three).unwrap()["batches"], 3);
        let zero = SamplingConfig {
            batches: 0,
            ..one.clone()
        };
        assert_eq!(zero.check().unwrap_err().path.to_string(), "batches");
        let grid = SamplingConfig {
            method: Method::Grid,
            batches: 2,
            ..one
        };
        assert_eq!(grid.check().unwrap_err().path.to_string(), "batches");
    }

    #[test]
    fn grid_spans_the_box_corners_and_centre() {
        let centre = GaitParams::larva_default();
        let config = SamplingConfig {
            method: Method::Grid,
            grid_points: 3,
            vary: vec!["p03".into(), "p12".into()],
            relative_range: 0.2,
            ..SamplingConfig::default()
        };
        let gaits = config.sample(&centre, 0);
        assert_eq!(gaits.len(), 9);
        assert!(gaits.contains(&centre));
        let omegas: Vec<f64> = gaits.iter().map(|g| g.omega).collect();
        let max = omegas.iter().cloned().fold(f64::MIN, f64::max);
        assert!((max - 1.2 * centre.omega).abs() < 1e-12);
        assert!(config.check().is_ok());
        let bad = SamplingConfig {
            vary: vec!["p13".into()],
            ..config
        };
        assert_eq!(bad.check().unwrap_err().path.to_string(), "vary[0]");
    }
}
