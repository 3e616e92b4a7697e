//! The actor-critic of stable-baselines3's `MlpPolicy` for a continuous action box: separate policy and
//! value MLPs (tanh), orthogonal initialisation with gains sqrt(2) (hidden layers), 0.01 (action head) and 1
//! (value head), zero biases, and a state-independent log standard deviation.
//!
//! Every random number (the initial weights here, the action noise and minibatch order in PPO) comes from
//! the learner's own seeded generator, never from libtorch's process-wide one, so that learners running
//! concurrently in one process (two pipeline steps) do not change each other's results.

use nalgebra::DMatrix;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// A standard normal sample (Box-Muller).
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = 1.0 - rng.r#gen::<f64>();
    let v: f64 = rng.r#gen::<f64>();
    (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
}

/// Standard normal samples in a tensor of `shape` (f32).
pub fn normal_tensor(shape: &[i64], rng: &mut ChaCha8Rng) -> Tensor {
    let n: i64 = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| standard_normal(rng) as f32).collect();
    Tensor::from_slice(&values).view(shape)
}

/// A `rows x cols` matrix with orthonormal rows or columns (whichever are fewer), times `gain`, as
/// `torch.nn.init.orthogonal_` makes it: the Q of a Gaussian matrix's QR, signs fixed by R's diagonal.
fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Tensor {
    let (r, c) = if rows < cols {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let a = DMatrix::from_fn(r, c, |_, _| standard_normal(rng));
    let qr = a.qr();
    let (mut q, diag) = (qr.q(), qr.r().diagonal());
    for (k, d) in diag.iter().enumerate() {
        if *d < 0.0 {
            q.column_mut(k).neg_mut();
        }
    }
    let w = if rows < cols { q.transpose() } else { q };
    let values: Vec<f32> = (0..rows)
        .flat_map(|i| (0..cols).map(move |j| (i, j)))
        .map(|(i, j)| (gain * w[(i, j)]) as f32)
        .collect();
    Tensor::from_slice(&values).view([rows as i64, cols as i64])
}

/// A diagonal Gaussian policy with a value function.
pub struct ActorCritic {
    actor: nn::Sequential,
    critic: nn::Sequential,
    log_std: Tensor,
}

fn linear(path: nn::Path, input: i64, output: i64, gain: f64, rng: &mut ChaCha8Rng) -> nn::Linear {
    let layer = nn::linear(
        path,
        input,
        output,
        nn::LinearConfig {
            ws_init: nn::Init::Const(0.0),
            bs_init: Some(nn::Init::Const(0.0)),
            bias: true,
        },
    );
    let w = orthogonal(output as usize, input as usize, gain, rng);
    tch::no_grad(|| layer.ws.shallow_clone().copy_(&w));
    layer
}

fn mlp(
    path: &nn::Path,
    input: i64,
    hidden: &[i64],
    output: i64,
    head_gain: f64,
    rng: &mut ChaCha8Rng,
) -> nn::Sequential {
    let mut seq = nn::seq();
    let mut width = input;
    for (k, &h) in hidden.iter().enumerate() {
        seq = seq
            .add(linear(path / format!("l{k}"), width, h, 2f64.sqrt(), rng))
            .add_fn(|x| x.tanh());
        width = h;
    }
    seq.add(linear(path / "head", width, output, head_gain, rng))
}

impl ActorCritic {
    /// The networks under `path`, for observations of length `observations` and `actions` action components,
    /// initialised from `rng`.
    pub fn new(
        path: &nn::Path,
        observations: i64,
        actions: i64,
        hidden: &[i64],
        log_std_init: f64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        Self {
            actor: mlp(&(path / "pi"), observations, hidden, actions, 0.01, rng),
            critic: mlp(&(path / "vf"), observations, hidden, 1, 1.0, rng),
            log_std: path.var("log_std", &[actions], nn::Init::Const(log_std_init)),
        }
    }

    /// Mean action for a batch of observations.
    pub fn mean(&self, obs: &Tensor) -> Tensor {
        self.actor.forward(obs)
    }

    /// State values, shape [batch].
    pub fn value(&self, obs: &Tensor) -> Tensor {
        self.critic.forward(obs).squeeze_dim(-1)
    }

    /// The log standard deviation per action component.
    pub fn log_std(&self) -> &Tensor {
        &self.log_std
    }

    /// Samples actions (unbounded Gaussian, noise from `rng`) and returns them with their log-probabilities.
    pub fn sample(&self, obs: &Tensor, rng: &mut ChaCha8Rng) -> (Tensor, Tensor) {
        let mean = self.mean(obs);
        let noise = normal_tensor(&mean.size(), rng);
        let actions = &mean + noise * self.log_std.exp();
        let logp = gaussian_log_prob(&actions, &mean, &self.log_std);
        (actions, logp)
    }

    /// Log-probability and entropy of `actions` under the current policy, and the values, for a batch.
    pub fn evaluate(&self, obs: &Tensor, actions: &Tensor) -> (Tensor, Tensor, Tensor) {
        let mean = self.mean(obs);
        let logp = gaussian_log_prob(actions, &mean, &self.log_std);
        let entropy = gaussian_entropy(&self.log_std).expand([mean.size()[0]], false);
        (logp, entropy, self.value(obs))
    }
}

/// Log-density of a diagonal Gaussian, summed over the action components (last dimension).
pub fn gaussian_log_prob(actions: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let var = (log_std * 2.0).exp();
    let per_component = -(actions - mean).square() / (var * 2.0) - log_std - 0.5 * (2.0 * PI).ln();
    per_component.sum_dim_intlist(&[-1][..], false, Kind::Float)
}

/// Entropy of a diagonal Gaussian (a scalar: it does not depend on the mean).
pub fn gaussian_entropy(log_std: &Tensor) -> Tensor {
    (log_std + 0.5 + 0.5 * (2.0 * PI).ln()).sum(Kind::Float)
}
