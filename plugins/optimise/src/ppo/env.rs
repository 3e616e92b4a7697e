//! The environment interface PPO trains on, and a set of environments stepped in parallel.

use rayon::prelude::*;

/// What one environment step returned.
#[derive(Clone, Debug)]
pub struct Transition {
    /// The observation after the step.
    pub observation: Vec<f32>,
    /// The reward of the step.
    pub reward: f64,
    /// The episode ended for a reason inside the task (a failure, a goal): no bootstrapping.
    pub terminated: bool,
    /// The episode hit its time limit: PPO bootstraps with the value of `observation`.
    pub truncated: bool,
    /// Why the episode failed (a diverged or self-intersecting rollout); implies `terminated`.
    pub failure: Option<String>,
}

/// A reinforcement-learning task with a continuous action box.
pub trait Env: Send {
    /// Length of an observation.
    fn observation_size(&self) -> usize;
    /// Number of action components.
    fn action_size(&self) -> usize;
    /// Per-component action bounds (low, high); actions are clipped to them when applied.
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// Starts an episode (the seed drives any randomness of the start) and returns the first observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, String>;
    /// Applies an action (already clipped to the bounds).
    fn step(&mut self, action: &[f64]) -> Result<Transition, String>;
}

/// A finished episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Which environment ran it.
    pub env: usize,
    /// Episode number over all environments, from 0.
    pub index: usize,
    /// Sum of rewards.
    pub episode_return: f64,
    /// Steps.
    pub length: usize,
    /// Why it failed, if it did.
    pub failure: Option<String>,
}

/// One step of all environments.
pub struct VecStep {
    /// Observations to act on next (the first of a new episode where one ended).
    pub observations: Vec<Vec<f32>>,
    /// Rewards.
    pub rewards: Vec<f64>,
    /// Whether each environment's episode ended with this step (terminated or truncated).
    pub dones: Vec<bool>,
    /// For truncated episodes, the final observation to bootstrap from.
    pub truncated_observations: Vec<Option<Vec<f32>>>,
    /// Episodes that ended with this step.
    pub finished: Vec<Episode>,
}

/// Several environments of one task, stepped in parallel (rayon) and reset automatically when an episode
/// ends, as stable-baselines3's vectorised environments do.
pub struct VecEnv<E: Env> {
    envs: Vec<E>,
    returns: Vec<f64>,
    lengths: Vec<usize>,
    episodes: usize,
    finished: usize,
    seed: u64,
}

impl<E: Env> VecEnv<E> {
    /// The environments (all of one task); episode k starts from seed `seed + k`.
    pub fn new(envs: Vec<E>, seed: u64) -> Result<Self, String> {
        let first = envs.first().ok_or("no environments")?;
        let (obs, act) = (first.observation_size(), first.action_size());
        if envs
            .iter()
            .any(|e| e.observation_size() != obs || e.action_size() != act)
        {
            return Err("environments differ in observation or action size".into());
        }
        let n = envs.len();
        Ok(Self {
            envs,
            returns: vec![0.0; n],
            lengths: vec![0; n],
            episodes: 0,
            finished: 0,
            seed,
        })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none (never: [`VecEnv::new`] refuses that).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments.
    pub fn envs_mut(&mut self) -> &mut [E] {
        &mut self.envs
    }

    /// Observation length.
    pub fn observation_size(&self) -> usize {
        self.envs[0].observation_size()
    }

    /// Action length.
    pub fn action_size(&self) -> usize {
        self.envs[0].action_size()
    }

    /// Action bounds.
    pub fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.envs[0].action_bounds()
    }

    fn next_seed(&mut self) -> u64 {
        let s = self.seed.wrapping_add(self.episodes as u64);
        self.episodes += 1;
        s
    }

    /// Resets every environment.
    pub fn reset(&mut self) -> Result<Vec<Vec<f32>>, String> {
        let seeds: Vec<u64> = (0..self.envs.len()).map(|_| self.next_seed()).collect();
        self.returns.iter_mut().for_each(|r| *r = 0.0);
        self.lengths.iter_mut().for_each(|l| *l = 0);
        self.envs
            .par_iter_mut()
            .zip(seeds)
            .map(|(env, seed)| env.reset(seed))
            .collect()
    }

    /// Steps every environment with its action (clipped to the bounds here), resetting those whose episode
    /// ended.
    pub fn step(&mut self, actions: &[Vec<f64>]) -> Result<VecStep, String> {
        let (low, high) = self.action_bounds();
        let results: Vec<Result<Transition, String>> = self
            .envs
            .par_iter_mut()
            .zip(actions)
            .map(|(env, a)| {
                let clipped: Vec<f64> = a
                    .iter()
                    .zip(low.iter().zip(&high))
                    .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
                    .collect();
                env.step(&clipped)
            })
            .collect();
        let n = self.envs.len();
        let mut out = VecStep {
            observations: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            dones: Vec::with_capacity(n),
            truncated_observations: Vec::with_capacity(n),
            finished: Vec::new(),
        };
        for (i, result) in results.into_iter().enumerate() {
            let t = result?;
            self.returns[i] += t.reward;
            self.lengths[i] += 1;
            let done = t.terminated || t.truncated || t.failure.is_some();
            out.rewards.push(t.reward);
            out.dones.push(done);
            if done {
                out.finished.push(Episode {
                    env: i,
                    index: self.finished,
                    episode_return: self.returns[i],
                    length: self.lengths[i],
                    failure: t.failure.clone(),
                });
                let bootstrap = t.truncated && !t.terminated && t.failure.is_none();
                out.truncated_observations
                    .push(bootstrap.then_some(t.observation));
                self.finished += 1;
                self.returns[i] = 0.0;
                self.lengths[i] = 0;
                let seed = self.next_seed();
                out.observations.push(self.envs[i].reset(seed)?);
            } else {
                out.truncated_observations.push(None);
                out.observations.push(t.observation);
            }
        }
        Ok(out)
    }
}
