//! Normalisation of the clone's inputs and outputs, computed on the training split only and stored with
//! the model.
//!
//! - Outline: minus the per-coordinate mean over the training frames, divided by one scale (the RMS of the
//!   centred coordinates), so the outline's geometry is not distorted.
//! - Frame interval (s): relative to the training frames' mean interval, minus 1 (0 at the training rate);
//!   a gait with another omega is recorded, and stepped by the surrogate, at another physical interval.
//! - Forces: divided by one scale (the RMS force component), so force directions, which the cosine loss
//!   compares, are unchanged.
//! - Net force and torque: their RMS over the training frames, for the net-load term of the loss.

use serde::{Deserialize, Serialize};
use wriggler_dataset::Sequence;

/// Statistics for the model's inputs and outputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Outline points per frame.
    pub points: usize,
    /// Mean of each outline coordinate (2 x points) over the training frames (m).
    pub outline_mean: Vec<f32>,
    /// RMS of the centred outline coordinates (m).
    pub outline_scale: f32,
    /// The training frames' mean interval (s).
    pub frame_interval: f64,
    /// RMS of the force components (N per unit depth).
    pub force_scale: f32,
    /// RMS of the net force magnitude (N per unit depth).
    pub net_force_scale: f32,
    /// RMS of the torque (N m per unit depth).
    pub torque_scale: f32,
}

fn rms(sum_squares: f64, count: usize) -> f64 {
    (sum_squares / count.max(1) as f64).sqrt()
}

impl Normalisation {
    /// Statistics of `train` (the training sequences).
    pub fn fit(train: &[&Sequence]) -> Normalisation {
        let frames: usize = train.iter().map(|s| s.len()).sum();
        let width = train
            .first()
            .map(|s| s.outline.len() / s.len().max(1))
            .unwrap_or(0);
        let mut mean = vec![0.0f64; width];
        for s in train {
            for row in s.outline.chunks(width) {
                for (m, v) in mean.iter_mut().zip(row) {
                    *m += *v as f64;
                }
            }
        }
        mean.iter_mut().for_each(|m| *m /= frames.max(1) as f64);
        let (mut outline_sq, mut force_sq, mut net_sq, mut torque_sq) = (0.0, 0.0, 0.0, 0.0);
        let mut interval = 0.0;
        for s in train {
            for row in s.outline.chunks(width) {
                outline_sq += row
                    .iter()
                    .zip(&mean)
                    .map(|(v, m)| (*v as f64 - m).powi(2))
                    .sum::<f64>();
            }
            force_sq += s.forces.iter().map(|v| (*v as f64).powi(2)).sum::<f64>();
            net_sq += s
                .load
                .iter()
                .map(|l| l[0] * l[0] + l[1] * l[1])
                .sum::<f64>();
            torque_sq += s.load.iter().map(|l| l[2] * l[2]).sum::<f64>();
            interval += frame_interval(s);
        }
        let positive = |v: f64| if v > 0.0 && v.is_finite() { v } else { 1.0 };
        Normalisation {
            points: width / 2,
            outline_mean: mean.iter().map(|m| *m as f32).collect(),
            outline_scale: positive(rms(outline_sq, frames * width)) as f32,
            frame_interval: positive(interval / train.len().max(1) as f64),
            force_scale: positive(rms(force_sq, frames * width)) as f32,
            net_force_scale: positive(rms(net_sq, frames)) as f32,
            torque_scale: positive(rms(torque_sq, frames)) as f32,
        }
    }

    /// Features per frame: the normalised outline and the frame-interval feature.
    pub fn input_width(&self) -> usize {
        2 * self.points + 1
    }

    /// Per-point outputs per frame: the normalised force components.
    pub fn output_width(&self) -> usize {
        2 * self.points
    }

    /// Raw network outputs per frame: the per-point forces and the net-load head (see
    /// [`crate::loss::assemble`]).
    pub fn network_outputs(&self) -> usize {
        2 * self.points + 3
    }

    /// Appends the features of one frame (`outline`: 2 x points, COM-centred, m) `interval` seconds after
    /// the previous frame.
    pub fn push_features(&self, outline: &[f32], interval: f64, out: &mut Vec<f32>) {
        let inv = 1.0 / self.outline_scale;
        out.extend(
            outline
                .iter()
                .zip(&self.outline_mean)
                .map(|(v, m)| (v - m) * inv),
        );
        out.push((interval / self.frame_interval - 1.0) as f32);
    }
}

/// Mean frame interval of a sequence (s).
pub fn frame_interval(s: &Sequence) -> f64 {
    if s.len() < 2 {
        return 0.0;
    }
    (s.time[s.len() - 1] - s.time[0]) / (s.len() - 1) as f64
}
