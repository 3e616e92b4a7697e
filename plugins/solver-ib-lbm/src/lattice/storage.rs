//! How the populations are kept between steps: as f64, or as f32 shifted by their lattice weight.
//!
//! A population is its weight times density times a correction of the order of the velocity:
//! f_q = w_q (1 + O(u)). Stored as f32 directly, its 24-bit mantissa would spend most of its precision on
//! the constant w_q; stored as f_q - w_q, it spends it on the part that carries the flow, so the rounding is
//! about 6e-8 of the deviation from rest (Lehmann, Krause, Amati, Sega, Harting and Gekle, Phys. Rev. E
//! 106, 015308, 2022). Every collision still computes in f64: a kernel loads f64 from either format and
//! stores to it.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The number format the populations are kept in between steps (the collision computes in f64 either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Storage {
    /// f64, 8 bytes a population (the default; every result in the README uses it).
    #[default]
    F64,
    /// f32 holding f_q - w_q, 4 bytes a population: half the memory and half the lattice update's traffic.
    F32,
}

impl Storage {
    /// Both formats.
    pub const ALL: [Storage; 2] = [Storage::F64, Storage::F32];

    /// Bytes per stored population.
    pub fn bytes(self) -> usize {
        match self {
            Storage::F64 => 8,
            Storage::F32 => 4,
        }
    }

    /// Its name in configurations and reports: `f64` or `f32`.
    pub fn name(self) -> &'static str {
        match self {
            Storage::F64 => "f64",
            Storage::F32 => "f32",
        }
    }

    /// Whether this is the default (f64), for leaving it out of serialised configurations so that their
    /// hashes, and the cached results keyed by them, do not change.
    pub fn is_f64(&self) -> bool {
        *self == Storage::F64
    }
}

/// A stored population: what a kernel loads into f64 and stores back.
pub(crate) trait Stored: Copy + Default + Send + Sync + std::fmt::Debug + 'static {
    /// The population of a direction whose weight is `w`.
    fn load(self, w: f64) -> f64;
    /// The stored form of population `f` of a direction whose weight is `w`.
    fn keep(f: f64, w: f64) -> Self;
    /// Whether it is finite.
    fn finite(self) -> bool;
}

impl Stored for f64 {
    #[inline(always)]
    fn load(self, _: f64) -> f64 {
        self
    }
    #[inline(always)]
    fn keep(f: f64, _: f64) -> Self {
        f
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
}

impl Stored for f32 {
    #[inline(always)]
    fn load(self, w: f64) -> f64 {
        f64::from(self) + w
    }
    #[inline(always)]
    fn keep(f: f64, w: f64) -> Self {
        (f - w) as f32
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{W, equilibrium};

    #[test]
    fn shifted_f32_keeps_a_population_to_a_part_in_ten_million_of_its_deviation() {
        // The equilibrium at Mach 0.1: deviations from the weights of the order of 0.1 w.
        for (ux, uy) in [(0.05, 0.0), (0.03, -0.04), (0.0, 0.0), (1e-4, 2e-5)] {
            let feq = equilibrium(1.002, ux, uy);
            for (q, f) in feq.into_iter().enumerate() {
                let back = f32::keep(f, W[q]).load(W[q]);
                let deviation = (f - W[q]).abs();
                assert!(
                    (back - f).abs() <= 6e-8 * deviation + 1e-300,
                    "q {q}: {f} came back as {back} (deviation {deviation:e})"
                );
                // Unshifted f32 would round at 6e-8 of the population itself.
                assert_eq!(f64::keep(f, W[q]).load(W[q]), f);
            }
        }
        assert_eq!(Storage::F32.bytes() * 2, Storage::F64.bytes());
    }
}
