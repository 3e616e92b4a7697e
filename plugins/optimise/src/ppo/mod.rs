//! Proximal policy optimisation as stable-baselines3 implements it (`stable_baselines3/ppo/ppo.py`): its
//! defaults, its `MlpPolicy`, GAE, the clipped surrogate objective without value clipping, advantages
//! normalised per minibatch, a global gradient-norm clip, truncated episodes bootstrapped with the value of
//! their final observation, and Adam with eps 1e-5. Optionally rewards are scaled by the running standard
//! deviation of the discounted return, as stable-baselines3's `VecNormalize(norm_reward=True)` does.
//! Seeded by the learner's own generator (see [`policy`]): concurrent learners do not interact.

pub mod buffer;
pub mod env;
pub mod pendulum;
pub mod policy;

use buffer::{RolloutBuffer, gae};
use env::{Env, Episode, VecEnv};
use policy::ActorCritic;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor, nn, nn::OptimizerConfig};
use wriggler_plugin::ConfigIssue;

/// PPO hyperparameters; the defaults are stable-baselines3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam learning rate (constant). Default 3e-4.
    pub learning_rate: f64,
    /// Steps per environment per update. Default 2048.
    pub n_steps: usize,
    /// Minibatch size. Default 64.
    pub batch_size: usize,
    /// Passes over the collected steps per update. Default 10.
    pub n_epochs: usize,
    /// Discount. Default 0.99.
    pub gamma: f64,
    /// GAE lambda. Default 0.95.
    pub gae_lambda: f64,
    /// Clip range of the probability ratio. Default 0.2.
    pub clip_range: f64,
    /// Normalise advantages per minibatch. Default true.
    pub normalize_advantage: bool,
    /// Entropy bonus coefficient. Default 0.
    pub ent_coef: f64,
    /// Value loss coefficient. Default 0.5.
    pub vf_coef: f64,
    /// Global gradient-norm clip. Default 0.5.
    pub max_grad_norm: f64,
    /// Hidden layer widths of the policy and of the value network. Default [64, 64].
    pub hidden: Vec<i64>,
    /// Initial log standard deviation of the actions. Default 0.
    pub log_std_init: f64,
    /// Environments stepped in parallel. Default 1.
    pub n_envs: usize,
    /// Divide rewards by the running standard deviation of the discounted return (clipped to +-10), as
    /// stable-baselines3's `VecNormalize` does with `norm_reward`. Default false.
    pub normalize_reward: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            learning_rate: 3e-4,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            normalize_advantage: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            hidden: vec![64, 64],
            log_std_init: 0.0,
            n_envs: 1,
            normalize_reward: false,
        }
    }
}

impl PpoConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        let positive = [
            ("learning_rate", self.learning_rate),
            ("clip_range", self.clip_range),
            ("max_grad_norm", self.max_grad_norm),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigIssue::at(name, format!("must be > 0, got {v}")));
            }
        }
        for (name, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ConfigIssue::at(name, format!("must be in [0, 1], got {v}")));
            }
        }
        for (name, v) in [("ent_coef", self.ent_coef), ("vf_coef", self.vf_coef)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigIssue::at(name, format!("must be >= 0, got {v}")));
            }
        }
        for (name, v) in [
            ("n_steps", self.n_steps),
            ("batch_size", self.batch_size),
            ("n_epochs", self.n_epochs),
            ("n_envs", self.n_envs),
        ] {
            if v == 0 {
                return Err(ConfigIssue::at(name, "must be at least 1"));
            }
        }
        if self.n_steps * self.n_envs < 2 {
            return Err(ConfigIssue::at(
                "n_steps",
                "n_steps x n_envs must be at least 2",
            ));
        }
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| !(1..=4096).contains(&h)) {
            return Err(ConfigIssue::at("hidden", "one or more widths in 1..=4096"));
        }
        if !self.log_std_init.is_finite() {
            return Err(ConfigIssue::at("log_std_init", "must be finite"));
        }
        Ok(())
    }
}

/// Diagnostics of one update, as stable-baselines3 logs them.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Environment steps collected so far (all environments).
    pub total_steps: usize,
    /// Mean clipped surrogate loss of the last epoch.
    pub policy_loss: f64,
    /// Mean value loss of the last epoch.
    pub value_loss: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean approximate KL divergence of the last epoch.
    pub approx_kl: f64,
    /// Fraction of ratios outside the clip range in the last epoch.
    pub clip_fraction: f64,
    /// Explained variance of the value function on the collected returns.
    pub explained_variance: f64,
    /// Current standard deviation of the actions (mean over components).
    pub action_std: f64,
}

/// The clipped surrogate loss `-mean(min(A r, A clip(r, 1 - c, 1 + c)))` of ratios `r`.
pub fn clipped_surrogate(advantages: &Tensor, ratio: &Tensor, clip: f64) -> Tensor {
    let unclipped = advantages * ratio;
    let clipped = advantages * ratio.clamp(1.0 - clip, 1.0 + clip);
    -unclipped.min_other(&clipped).mean(Kind::Float)
}

/// What a saved policy was trained on; loading checks it against the environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyMeta {
    /// Format tag.
    pub format: String,
    /// Names of the observation components, in order (the observation layout).
    pub observation: Vec<String>,
    /// Action components.
    pub actions: usize,
    /// The PPO settings (network widths among them).
    pub ppo: PpoConfig,
    /// What trained it (free-form: the optimiser's config, the baseline gait).
    pub context: serde_json::Value,
}

const POLICY_FORMAT: &str = "wriggler-ppo-policy-1";

/// A PPO learner over a set of environments.
pub struct Ppo<E: Env> {
    config: PpoConfig,
    vs: nn::VarStore,
    policy: ActorCritic,
    optimiser: nn::Optimizer,
    envs: VecEnv<E>,
    observations: Vec<Vec<f32>>,
    episode_starts: Vec<bool>,
    rng: ChaCha8Rng,
    total_steps: usize,
    reward_scale: Option<RewardNormaliser>,
}

/// Running mean and variance of a stream of numbers (Chan et al.'s parallel update), as stable-baselines3's
/// `RunningMeanStd`: it starts at mean 0, variance 1 with a count of 1e-4.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    /// Mean so far.
    pub mean: f64,
    /// Variance so far.
    pub var: f64,
    count: f64,
}

impl Default for RunningMeanStd {
    fn default() -> Self {
        Self {
            mean: 0.0,
            var: 1.0,
            count: 1e-4,
        }
    }
}

impl RunningMeanStd {
    /// Adds a batch of values.
    pub fn update(&mut self, batch: &[f64]) {
        if batch.is_empty() {
            return;
        }
        let n = batch.len() as f64;
        let mean = batch.iter().sum::<f64>() / n;
        let var = batch.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let delta = mean - self.mean;
        let total = self.count + n;
        let m2 = self.var * self.count + var * n + delta * delta * self.count * n / total;
        self.mean += delta * n / total;
        self.var = m2 / total;
        self.count = total;
    }
}

/// Rewards divided by the running standard deviation of the discounted return of each environment.
#[derive(Clone, Debug, PartialEq)]
pub struct RewardNormaliser {
    returns: Vec<f64>,
    stats: RunningMeanStd,
    gamma: f64,
}

impl RewardNormaliser {
    /// Clip of the scaled rewards (stable-baselines3's `clip_reward`).
    pub const CLIP: f64 = 10.0;

    /// For `envs` environments discounting by `gamma`.
    pub fn new(envs: usize, gamma: f64) -> Self {
        Self {
            returns: vec![0.0; envs],
            stats: RunningMeanStd::default(),
            gamma,
        }
    }

    /// Scales one step's rewards of all environments; `dones` ends their discounted returns.
    pub fn scale(&mut self, rewards: &[f64], dones: &[bool]) -> Vec<f64> {
        for (r, x) in self.returns.iter_mut().zip(rewards) {
            *r = *r * self.gamma + x;
        }
        self.stats.update(&self.returns);
        let std = (self.stats.var + 1e-8).sqrt();
        for (r, &d) in self.returns.iter_mut().zip(dones) {
            if d {
                *r = 0.0;
            }
        }
        rewards
            .iter()
            .map(|x| (x / std).clamp(-Self::CLIP, Self::CLIP))
            .collect()
    }

    /// The running statistics of the discounted return.
    pub fn stats(&self) -> &RunningMeanStd {
        &self.stats
    }
}

fn batch(rows: &[Vec<f32>]) -> Tensor {
    let width = rows[0].len() as i64;
    Tensor::from_slice(&rows.concat()).view([rows.len() as i64, width])
}

fn to_f64(t: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(t.to_kind(Kind::Double).flatten(0, -1)).expect("a numeric tensor")
}

impl<E: Env> Ppo<E> {
    /// A fresh policy (seeded) on `envs`, which are reset.
    pub fn new(config: &PpoConfig, envs: VecEnv<E>, seed: u64) -> Result<Self, String> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let vs = nn::VarStore::new(Device::Cpu);
        let policy = ActorCritic::new(
            &vs.root(),
            envs.observation_size() as i64,
            envs.action_size() as i64,
            &config.hidden,
            config.log_std_init,
            &mut rng,
        );
        let reward_scale = config
            .normalize_reward
            .then(|| RewardNormaliser::new(envs.len(), config.gamma));
        let optimiser = nn::Adam {
            eps: 1e-5,
            ..nn::Adam::default()
        }
        .build(&vs, config.learning_rate)
        .map_err(|e| format!("optimiser: {e}"))?;
        let mut ppo = Self {
            config: config.clone(),
            vs,
            policy,
            optimiser,
            envs,
            observations: Vec::new(),
            episode_starts: Vec::new(),
            rng,
            total_steps: 0,
            reward_scale,
        };
        ppo.reset_envs()?;
        Ok(ppo)
    }

    /// Restarts every environment's episode (after the task changed, e.g. a new baseline gait).
    pub fn reset_envs(&mut self) -> Result<(), String> {
        self.observations = self.envs.reset()?;
        self.episode_starts = vec![true; self.envs.len()];
        Ok(())
    }

    /// The environments.
    pub fn envs_mut(&mut self) -> &mut VecEnv<E> {
        &mut self.envs
    }

    /// Environment steps collected so far.
    pub fn total_steps(&self) -> usize {
        self.total_steps
    }

    /// The mean (deterministic) action for one observation.
    pub fn act(&self, observation: &[f32]) -> Vec<f64> {
        tch::no_grad(|| to_f64(&self.policy.mean(&batch(&[observation.to_vec()]))))
    }

    /// Moves the mean action by `-shift` for every observation (the action head's bias): after the task
    /// moved by what the agent did (a new baseline that contains its step), the agent is re-centred on it.
    pub fn shift_action_mean(&mut self, shift: &[f64]) -> Result<(), String> {
        if shift.len() != self.envs.action_size() {
            return Err(format!(
                "a shift of {} components for {} actions",
                shift.len(),
                self.envs.action_size()
            ));
        }
        let vars = self.vs.variables();
        let bias = vars
            .get("pi.head.bias")
            .ok_or("the policy has no action head bias")?;
        let delta = Tensor::from_slice(&shift.iter().map(|&v| v as f32).collect::<Vec<_>>());
        tch::no_grad(|| {
            let _ = bias.shallow_clone().g_sub_(&delta);
        });
        Ok(())
    }

    /// The reward normaliser, when `normalize_reward` is on.
    pub fn reward_normaliser(&self) -> Option<&RewardNormaliser> {
        self.reward_scale.as_ref()
    }

    /// One PPO iteration: `n_steps` per environment collected with the current policy (finished episodes
    /// reported to `on_episode`), then `n_epochs` of minibatch updates.
    pub fn iterate(&mut self, on_episode: &mut dyn FnMut(&Episode)) -> Result<UpdateStats, String> {
        let (n_steps, n_envs) = (self.config.n_steps, self.envs.len());
        let mut buf = RolloutBuffer::new(n_steps, n_envs);
        for _ in 0..n_steps {
            let obs = batch(&self.observations);
            let (actions, logp, values) = tch::no_grad(|| {
                let (a, lp) = self.policy.sample(&obs, &mut self.rng);
                (a, lp, self.policy.value(&obs))
            });
            let act_rows: Vec<Vec<f64>> = (0..n_envs as i64)
                .map(|i| to_f64(&actions.get(i)))
                .collect();
            let step = self.envs.step(&act_rows)?;
            let mut rewards = match &mut self.reward_scale {
                Some(n) => n.scale(&step.rewards, &step.dones),
                None => step.rewards.clone(),
            };
            for (i, terminal) in step.truncated_observations.iter().enumerate() {
                if let Some(o) = terminal {
                    let v = tch::no_grad(|| self.policy.value(&batch(std::slice::from_ref(o))));
                    rewards[i] += self.config.gamma * v.double_value(&[0]);
                }
            }
            for e in &step.finished {
                on_episode(e);
            }
            buf.observations.extend(self.observations.concat());
            buf.actions
                .extend(act_rows.iter().flatten().map(|&v| v as f32));
            buf.rewards.extend(rewards);
            buf.episode_starts.extend(&self.episode_starts);
            buf.values.extend(to_f64(&values));
            buf.log_probs.extend(to_f64(&logp));
            self.observations = step.observations;
            self.episode_starts = step.dones;
            self.total_steps += n_envs;
        }
        let last_values = tch::no_grad(|| to_f64(&self.policy.value(&batch(&self.observations))));
        let (advantages, returns) = gae(
            &buf.rewards,
            &buf.values,
            &buf.episode_starts,
            &last_values,
            &self.episode_starts,
            self.config.gamma,
            self.config.gae_lambda,
        );
        let mut stats = self.train(&buf, &advantages, &returns);
        stats.explained_variance = explained_variance(&buf.values, &returns);
        stats.total_steps = self.total_steps;
        Ok(stats)
    }

    fn train(&mut self, buf: &RolloutBuffer, advantages: &[f64], returns: &[f64]) -> UpdateStats {
        let n = buf.rewards.len();
        let (obs_dim, act_dim) = (self.envs.observation_size(), self.envs.action_size());
        let obs = Tensor::from_slice(&buf.observations).view([n as i64, obs_dim as i64]);
        let actions = Tensor::from_slice(&buf.actions).view([n as i64, act_dim as i64]);
        let f32s = |v: &[f64]| Tensor::from_slice(&v.iter().map(|&x| x as f32).collect::<Vec<_>>());
        let (old_logp, adv_all, ret_all) = (f32s(&buf.log_probs), f32s(advantages), f32s(returns));
        let clip = self.config.clip_range;
        let mut stats = UpdateStats::default();
        let mut order: Vec<i64> = (0..n as i64).collect();
        for _epoch in 0..self.config.n_epochs {
            order.shuffle(&mut self.rng);
            let mut sums = [0.0f64; 5];
            let mut batches = 0.0;
            for chunk in order.chunks(self.config.batch_size) {
                let idx = Tensor::from_slice(chunk);
                let (logp, entropy, values) = self
                    .policy
                    .evaluate(&obs.index_select(0, &idx), &actions.index_select(0, &idx));
                let mut adv = adv_all.index_select(0, &idx);
                if self.config.normalize_advantage && chunk.len() > 1 {
                    adv = (&adv - adv.mean(Kind::Float)) / (adv.std(true) + 1e-8);
                }
                let log_ratio = &logp - old_logp.index_select(0, &idx);
                let ratio = log_ratio.exp();
                let policy_loss = clipped_surrogate(&adv, &ratio, clip);
                let value_loss = (ret_all.index_select(0, &idx) - &values)
                    .square()
                    .mean(Kind::Float);
                let entropy_loss = -entropy.mean(Kind::Float);
                let loss = &policy_loss
                    + &entropy_loss * self.config.ent_coef
                    + &value_loss * self.config.vf_coef;
                self.optimiser
                    .backward_step_clip_norm(&loss, self.config.max_grad_norm);
                let (kl, clipped) = tch::no_grad(|| {
                    (
                        ((&ratio - 1.0) - &log_ratio).mean(Kind::Float),
                        (&ratio - 1.0)
                            .abs()
                            .gt(clip)
                            .to_kind(Kind::Float)
                            .mean(Kind::Float),
                    )
                });
                for (s, t) in sums.iter_mut().zip([
                    &policy_loss,
                    &value_loss,
                    &(-&entropy_loss),
                    &kl,
                    &clipped,
                ]) {
                    *s += t.double_value(&[]);
                }
                batches += 1.0;
            }
            stats.policy_loss = sums[0] / batches;
            stats.value_loss = sums[1] / batches;
            stats.entropy = sums[2] / batches;
            stats.approx_kl = sums[3] / batches;
            stats.clip_fraction = sums[4] / batches;
        }
        stats.action_std = self
            .policy
            .log_std()
            .exp()
            .mean(Kind::Float)
            .double_value(&[]);
        stats
    }

    /// Saves the policy to `dir` (`policy.json` with `meta`, `policy.safetensors`); returns the JSON path.
    pub fn save(&self, dir: &Path, meta: &PolicyMeta) -> Result<PathBuf, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let weights = dir.join("policy.safetensors");
        self.vs
            .save(&weights)
            .map_err(|e| format!("{}: {e}", weights.display()))?;
        let json = dir.join("policy.json");
        let text = serde_json::to_string_pretty(meta).expect("policy meta serialises");
        std::fs::write(&json, text).map_err(|e| format!("{}: {e}", json.display()))?;
        Ok(json)
    }

    /// Loads the weights of a saved policy into this learner, after checking that it was trained on the same
    /// observation layout, action size and network widths; errors name the file.
    pub fn load(&mut self, json: &Path, observation: &[String]) -> Result<PolicyMeta, String> {
        let text = std::fs::read_to_string(json).map_err(|e| format!("{}: {e}", json.display()))?;
        let meta: PolicyMeta =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json.display()))?;
        if meta.format != POLICY_FORMAT {
            return Err(format!(
                "{}: format `{}`, expected `{POLICY_FORMAT}`",
                json.display(),
                meta.format
            ));
        }
        if meta.observation != observation {
            return Err(format!(
                "{}: the policy observes [{}], this environment [{}]",
                json.display(),
                meta.observation.join(", "),
                observation.join(", ")
            ));
        }
        if meta.actions != self.envs.action_size() || meta.ppo.hidden != self.config.hidden {
            return Err(format!(
                "{}: the policy has {} actions and hidden widths {:?}, this learner {} and {:?}",
                json.display(),
                meta.actions,
                meta.ppo.hidden,
                self.envs.action_size(),
                self.config.hidden
            ));
        }
        let weights = json.with_file_name("policy.safetensors");
        self.vs
            .load(&weights)
            .map_err(|e| format!("{}: {e}", weights.display()))?;
        Ok(meta)
    }

    /// The meta record for a policy trained here.
    pub fn meta(&self, observation: Vec<String>, context: serde_json::Value) -> PolicyMeta {
        PolicyMeta {
            format: POLICY_FORMAT.into(),
            observation,
            actions: self.envs.action_size(),
            ppo: self.config.clone(),
            context,
        }
    }
}

/// 1 - Var(returns - values) / Var(returns).
fn explained_variance(values: &[f64], returns: &[f64]) -> f64 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let vr = var(&mut returns.iter().copied());
    if vr == 0.0 {
        return f64::NAN;
    }
    1.0 - var(&mut returns.iter().zip(values).map(|(r, v)| r - v)) / vr
}

#[cfg(test)]
mod tests;
