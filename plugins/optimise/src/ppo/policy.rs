//! The actor-critic of stable-baselines3's `MlpPolicy` for a continuous action box: separate policy and
//! value MLPs (tanh), orthogonal initialisation with gains sqrt(2) (hidden layers), 0.01 (action head) and 1
//! (value head), zero biases, and a state-independent log standard deviation.

use std::f64::consts::PI;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// A diagonal Gaussian policy with a value function.
pub struct ActorCritic {
    actor: nn::Sequential,
    critic: nn::Sequential,
    log_std: Tensor,
}

fn linear(path: nn::Path, input: i64, output: i64, gain: f64) -> nn::Linear {
    nn::linear(
        path,
        input,
        output,
        nn::LinearConfig {
            ws_init: nn::Init::Orthogonal { gain },
            bs_init: Some(nn::Init::Const(0.0)),
            bias: true,
        },
    )
}

fn mlp(path: &nn::Path, input: i64, hidden: &[i64], output: i64, head_gain: f64) -> nn::Sequential {
    let mut seq = nn::seq();
    let mut width = input;
    for (k, &h) in hidden.iter().enumerate() {
        seq = seq
            .add(linear(path / format!("l{k}"), width, h, 2f64.sqrt()))
            .add_fn(|x| x.tanh());
        width = h;
    }
    seq.add(linear(path / "head", width, output, head_gain))
}

impl ActorCritic {
    /// The networks under `path`, for observations of length `observations` and `actions` action components.
    pub fn new(
        path: &nn::Path,
        observations: i64,
        actions: i64,
        hidden: &[i64],
        log_std_init: f64,
    ) -> Self {
        Self {
            actor: mlp(&(path / "pi"), observations, hidden, actions, 0.01),
            critic: mlp(&(path / "vf"), observations, hidden, 1, 1.0),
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

    /// Samples actions (unbounded Gaussian) and returns them with their log-probabilities.
    pub fn sample(&self, obs: &Tensor) -> (Tensor, Tensor) {
        let mean = self.mean(obs);
        let noise = Tensor::randn_like(&mean);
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
