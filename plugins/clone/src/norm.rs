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
//! - Body motion (optional, [`Normalisation::motion_scale`]): the velocity in the body frame (forward,
//!   lateral) and the heading rate at the start of the frame's interval, each over its RMS. With it the
//!   clone sees how fast the body already moves, so its drag answers the surrogate's own velocity, as the
//!   fluid's does, instead of following the training gaits' velocity history blindly.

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
    /// RMS of the body-frame velocity components (forward, lateral; m/s) and of the heading rate (rad/s),
    /// when the model sees the body's motion; `None` for a model that sees only the outline.
    #[serde(default)]
    pub motion_scale: Option<[f32; 3]>,
}

/// The body's motion as the clone sees it: the COM velocity (m/s, world) turned into the body frame of
/// `heading` (rad), and the heading rate (rad/s).
pub fn body_motion(velocity: [f64; 2], heading: f64, heading_rate: f64) -> [f64; 3] {
    let (sin, cos) = heading.sin_cos();
    let [u, v] = wriggler_swimmer::loads::unrotate(velocity, cos, sin);
    [u, v, heading_rate]
}

/// The body's motion at the start of frame `k`'s interval (the state of frame `k - 1`; at rest before the
/// first frame).
pub fn motion_before(s: &Sequence, k: usize) -> [f64; 3] {
    match k.checked_sub(1).map(|j| s.state[j]) {
        Some(st) => body_motion([st[2], st[3]], st[4], st[5]),
        None => [0.0; 3],
    }
}

fn rms(sum_squares: f64, count: usize) -> f64 {
    (sum_squares / count.max(1) as f64).sqrt()
}

impl Normalisation {
    /// Statistics of `train` (the training sequences); with `motion`, the model also sees the body's motion.
    pub fn fit(train: &[&Sequence], motion: bool) -> Normalisation {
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
        let motion_scale = motion.then(|| {
            let mut sq = [0.0f64; 3];
            for s in train {
                for k in 0..s.len() {
                    for (acc, v) in sq.iter_mut().zip(motion_before(s, k)) {
                        *acc += v * v;
                    }
                }
            }
            sq.map(|v| positive(rms(v, frames)) as f32)
        });
        Normalisation {
            points: width / 2,
            outline_mean: mean.iter().map(|m| *m as f32).collect(),
            outline_scale: positive(rms(outline_sq, frames * width)) as f32,
            frame_interval: positive(interval / train.len().max(1) as f64),
            force_scale: positive(rms(force_sq, frames * width)) as f32,
            net_force_scale: positive(rms(net_sq, frames)) as f32,
            torque_scale: positive(rms(torque_sq, frames)) as f32,
            motion_scale,
        }
    }

    /// The features known before a step, which lead the feature vector: the normalised outline and the
    /// frame-interval feature (for a surrogate, both follow from the gait alone).
    pub fn push_known_features(&self, outline: &[f32], interval: f64, out: &mut Vec<f32>) {
        let inv = 1.0 / self.outline_scale;
        out.extend(
            outline
                .iter()
                .zip(&self.outline_mean)
                .map(|(v, m)| (v - m) * inv),
        );
        out.push((interval / self.frame_interval - 1.0) as f32);
    }

    /// Features known only at the step, which end the feature vector: the body's motion, when the model
    /// sees it.
    pub fn live_inputs(&self) -> usize {
        if self.motion_scale.is_some() { 3 } else { 0 }
    }

    /// Features per frame: the normalised outline, the frame-interval feature and, when the model sees it,
    /// the body's motion.
    pub fn input_width(&self) -> usize {
        2 * self.points + 1 + self.live_inputs()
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
    /// the previous frame, with the body moving as `motion` ([`body_motion`]) at the start of the interval
    /// (ignored by a model that does not see the motion).
    pub fn push_features(
        &self,
        outline: &[f32],
        interval: f64,
        motion: [f64; 3],
        out: &mut Vec<f32>,
    ) {
        self.push_known_features(outline, interval, out);
        if let Some(scale) = self.motion_scale {
            out.extend(motion.iter().zip(scale).map(|(v, s)| (v / s as f64) as f32));
        }
    }
}

/// Mean frame interval of a sequence (s).
pub fn frame_interval(s: &Sequence) -> f64 {
    if s.len() < 2 {
        return 0.0;
    }
    (s.time[s.len() - 1] - s.time[0]) / (s.len() - 1) as f64
}
