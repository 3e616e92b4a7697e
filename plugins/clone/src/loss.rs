//! The network's output and its loss.
//!
//! Thrust and drag nearly cancel on a swimmer: the net force that moves the body is about a hundredth of
//! the sum of the per-point force magnitudes, so a network that only predicts 400 per-point forces gets the
//! net force wrong by far more than its per-point error (a per-point MSE of 2e-4 of the force variance left
//! a 12% net-force error on a tiny dataset). The networks therefore also output the net force and torque
//! (the net-load head), and [`assemble`] makes the per-point forces add up to exactly those.
//!
//! Loss: mean squared error plus cosine-similarity loss on the per-point force vectors (the paper's), plus
//! the squared error of the net-load head, each component over its RMS (weight configurable; 0 leaves the
//! head untrained and is the paper's loss on the per-point forces), plus (optionally) the net-load drift:
//! the squared running mean of the head's error from the start of the window. A surrogate's path is the
//! double integral of its net load, and the cycle's mean force that sets the swimming speed is a few
//! percent of the force's RMS, so a small bias moves the path far while an equally large error that
//! alternates from frame to frame does not; the drift term weights the bias the way the path does.

use crate::norm::Normalisation;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// Weights of the loss terms (the MSE term has weight 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// Weight of the cosine-similarity loss, mean over points of 1 - cos(predicted, true). Default 1.
    pub cosine: f64,
    /// Weight of the net-load term (0 = the paper's loss). Default 1.
    pub net_load: f64,
    /// Weight of the net-load drift term, the squared running mean of the net-load error. Default 0.
    pub drift: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            cosine: 1.0,
            net_load: 1.0,
            drift: 0.0,
        }
    }
}

/// The loss and its parts (scalars), averaged over the unmasked frames.
pub struct LossParts {
    /// Weighted sum.
    pub total: Tensor,
    /// MSE of the normalised force components.
    pub mse: Tensor,
    /// Mean of 1 - cosine similarity over the points with a non-zero true force.
    pub cosine: Tensor,
    /// Mean squared error of the net force (x, y) and torque, each over its RMS.
    pub net_load: Tensor,
    /// Mean over frames of the squared running mean (from the window's first frame) of the net-load error.
    pub drift: Tensor,
}

/// Net force (x, y) and torque of normalised per-point forces `forces` (`[batch, time, 2 points]`) on the
/// outline `outline` (`[batch, time, 2 points]`, m from the COM), each over its RMS from `norm`:
/// `[batch, time, 3]`.
pub fn net_load(forces: &Tensor, outline: &Tensor, norm: &Normalisation) -> Tensor {
    let (fx, fy, rx, ry) = components(forces, outline);
    let scale = norm.force_scale as f64;
    let sum = |t: &Tensor| t.sum_dim_intlist(&[-1][..], false, Kind::Float);
    let nx = sum(&fx) * (scale / norm.net_force_scale as f64);
    let ny = sum(&fy) * (scale / norm.net_force_scale as f64);
    let torque = sum(&(&rx * &fy - &ry * &fx)) * (scale / norm.torque_scale as f64);
    Tensor::stack(&[nx, ny, torque], -1)
}

/// x and y components of per-point forces and outline, each `[batch, time, points]`.
fn components(forces: &Tensor, outline: &Tensor) -> (Tensor, Tensor, Tensor, Tensor) {
    let size = forces.size();
    let points = [size[0], size[1], size[2] / 2, 2];
    let f = forces.view(points);
    let r = outline.view(points);
    (
        f.select(3, 0),
        f.select(3, 1),
        r.select(3, 0),
        r.select(3, 1),
    )
}

/// The per-point forces of a network's raw output (`[batch, time, 2 points + 3]`: per-point forces, then a
/// net-load head, the net force and torque over their RMS): the per-point part with its rigid-mode
/// component (a + w x r) replaced so that the forces add up to exactly the head's net force and torque.
/// The net load that moves the body is then learnt as three well-scaled numbers instead of as a small
/// difference of 400 large ones. Returns the normalised per-point forces and the head.
pub fn assemble(raw: &Tensor, outline: &Tensor, norm: &Normalisation) -> (Tensor, Tensor) {
    let width = 2 * norm.points as i64;
    let y = raw.narrow(-1, 0, width);
    let head = raw.narrow(-1, width, 3);
    let scale = norm.force_scale as f64;
    // Lengths in units of the outline scale keep the 3 x 3 systems well conditioned in f32.
    let length = norm.outline_scale as f64;
    let rho = outline / length;
    let (fx, fy, rx, ry) = components(&y, &rho);
    let sum = |t: &Tensor| t.sum_dim_intlist(&[-1][..], false, Kind::Float);
    let want_x = head.select(-1, 0) * (norm.net_force_scale as f64 / scale);
    let want_y = head.select(-1, 1) * (norm.net_force_scale as f64 / scale);
    let want_t = head.select(-1, 2) * (norm.torque_scale as f64 / scale / length);
    let rhs = Tensor::stack(
        &[
            want_x - sum(&fx),
            want_y - sum(&fy),
            want_t - sum(&(&rx * &fy - &ry * &fx)),
        ],
        -1,
    );
    let n = Tensor::full_like(&sum(&rx), rx.size()[2] as f64);
    let (sx, sy) = (sum(&rx), sum(&ry));
    // The tiny ridge keeps padding frames (no outline) solvable; on a real outline s2 ~ points.
    let s2 = sum(&(&rx * &rx + &ry * &ry)) + 1e-6;
    let zero = n.zeros_like();
    let m = Tensor::stack(
        &[
            Tensor::stack(&[&n, &zero, &(-&sy)], -1),
            Tensor::stack(&[&zero, &n, &sx], -1),
            Tensor::stack(&[&(-&sy), &sx, &s2], -1),
        ],
        -2,
    );
    let solution = Tensor::linalg_solve(&m, &rhs.unsqueeze(-1), true).squeeze_dim(-1);
    let (ax, ay, w) = (
        solution.select(-1, 0),
        solution.select(-1, 1),
        solution.select(-1, 2),
    );
    let cx = ax.unsqueeze(-1) - w.unsqueeze(-1) * &ry;
    let cy = ay.unsqueeze(-1) + w.unsqueeze(-1) * &rx;
    let forces = Tensor::stack(&[fx + cx, fy + cy], -1).view(y.size().as_slice());
    (forces, head)
}

/// The loss of predicted normalised forces `pred` against `target` (both `[batch, time, 2 points]`) and of
/// the predicted net load `net` against the true one `load` (`[batch, time, 3]`, over their RMS), with a
/// frame mask (`[batch, time]`, 1 where a frame exists).
pub fn force_loss(
    pred: &Tensor,
    net: &Tensor,
    target: &Tensor,
    load: &Tensor,
    mask: &Tensor,
    weights: &LossWeights,
) -> LossParts {
    let frames = mask.sum(Kind::Float).clamp_min(1.0);
    let mse = ((pred - target)
        .square()
        .mean_dim(&[-1][..], false, Kind::Float)
        * mask)
        .sum(Kind::Float)
        / &frames;
    let size = pred.size();
    let points = [size[0], size[1], size[2] / 2, 2];
    let a = pred.view(points);
    let b = target.view(points);
    let dot = (&a * &b).sum_dim_intlist(&[-1][..], false, Kind::Float);
    let norms = a
        .square()
        .sum_dim_intlist(&[-1][..], false, Kind::Float)
        .sqrt()
        * b.square()
            .sum_dim_intlist(&[-1][..], false, Kind::Float)
            .sqrt();
    let cos = dot / norms.clamp_min(1e-30);
    // Points with no force (the body at rest at t = 0) have no direction to match.
    let directed = b
        .square()
        .sum_dim_intlist(&[-1][..], false, Kind::Float)
        .gt(0.0)
        .to_kind(Kind::Float)
        * mask.unsqueeze(-1);
    let cosine =
        ((-cos + 1.0) * &directed).sum(Kind::Float) / directed.sum(Kind::Float).clamp_min(1.0);
    let net_load = ((net - load)
        .square()
        .mean_dim(&[-1][..], false, Kind::Float)
        * mask)
        .sum(Kind::Float)
        / &frames;
    let error = (net - load) * mask.unsqueeze(-1);
    let seen = mask.cumsum(1, Kind::Float).clamp_min(1.0).unsqueeze(-1);
    let drift =
        ((error.cumsum(1, Kind::Float) / seen)
            .square()
            .mean_dim(&[-1][..], false, Kind::Float)
            * mask)
            .sum(Kind::Float)
            / &frames;
    let total =
        &mse + &cosine * weights.cosine + &net_load * weights.net_load + &drift * weights.drift;
    LossParts {
        total,
        mse,
        cosine,
        net_load,
        drift,
    }
}
