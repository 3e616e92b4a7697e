//! The train / validation / test split, by whole gaits (never by time step, or the test loss would measure
//! interpolation between neighbouring frames of one rollout).

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use wriggler_plugin::ConfigIssue;

/// Which part of a dataset a gait belongs to.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Fitted.
    Train,
    /// Early stopping.
    Validation,
    /// Reported only.
    Test,
}

impl Split {
    /// The three splits.
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Fractions of the gaits held out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SplitConfig {
    /// Fraction of the gaits for validation (at least one gait when positive).
    pub validation: f64,
    /// Fraction of the gaits for testing (at least one gait when positive).
    pub test: f64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            validation: 0.2,
            test: 0.2,
        }
    }
}

impl SplitConfig {
    /// Range checks.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        for (name, v) in [("validation", self.validation), ("test", self.test)] {
            if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                return Err(ConfigIssue::at(name, format!("must be in [0, 1), got {v}")));
            }
        }
        if self.validation + self.test >= 1.0 {
            return Err(ConfigIssue::at(
                "test",
                "validation + test must leave gaits for training",
            ));
        }
        Ok(())
    }

    /// Deals `n` gaits to the splits, reproducibly for `seed`: a seeded shuffle, then the test gaits, the
    /// validation gaits and the rest for training. Every split with a positive fraction gets at least one
    /// gait; an error says which split would be empty.
    pub fn assign(&self, n: usize, seed: u64) -> Result<Vec<Split>, String> {
        let count = |fraction: f64| {
            if fraction > 0.0 {
                ((fraction * n as f64).round() as usize).max(1)
            } else {
                0
            }
        };
        let (test, validation) = (count(self.test), count(self.validation));
        if test + validation >= n {
            return Err(format!(
                "{n} usable gaits cannot fill {test} test + {validation} validation gaits and leave any for training"
            ));
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let mut out = vec![Split::Train; n];
        for (rank, &i) in order.iter().enumerate() {
            if rank < test {
                out[i] = Split::Test;
            } else if rank < test + validation {
                out[i] = Split::Validation;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_by_gait_reproducible_and_never_empty() {
        let config = SplitConfig::default();
        let a = config.assign(10, 3).unwrap();
        assert_eq!(a, config.assign(10, 3).unwrap());
        assert_ne!(a, config.assign(10, 4).unwrap());
        let count = |s: Split| a.iter().filter(|x| **x == s).count();
        assert_eq!(
            (
                count(Split::Train),
                count(Split::Validation),
                count(Split::Test)
            ),
            (6, 2, 2)
        );
        // Small sweeps still hold out one gait each.
        let small = config.assign(3, 0).unwrap();
        assert_eq!(small.iter().filter(|x| **x == Split::Train).count(), 1);
        assert!(config.assign(2, 0).unwrap_err().contains("training"));
        assert!(
            SplitConfig {
                validation: 0.5,
                test: 0.5
            }
            .check()
            .is_err()
        );
    }
}
