//! The on-policy rollout buffer and generalised advantage estimation, laid out as stable-baselines3's
//! `RolloutBuffer`: step-major arrays `[n_steps][n_envs]`, with `episode_starts[t]` marking that the
//! observation at t began a new episode.

/// Transitions of one collection phase.
pub struct RolloutBuffer {
    /// Steps per environment.
    pub n_steps: usize,
    /// Environments.
    pub n_envs: usize,
    /// Observations, `[n_steps * n_envs][obs]` flattened.
    pub observations: Vec<f32>,
    /// Unclipped sampled actions, `[n_steps * n_envs][act]` flattened.
    pub actions: Vec<f32>,
    /// Rewards (with truncation bootstrap added).
    pub rewards: Vec<f64>,
    /// Whether the observation began an episode.
    pub episode_starts: Vec<bool>,
    /// Value estimates of the observations.
    pub values: Vec<f64>,
    /// Log-probabilities of the actions when sampled.
    pub log_probs: Vec<f64>,
}

impl RolloutBuffer {
    /// An empty buffer.
    pub fn new(n_steps: usize, n_envs: usize) -> Self {
        Self {
            n_steps,
            n_envs,
            observations: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            episode_starts: Vec::new(),
            values: Vec::new(),
            log_probs: Vec::new(),
        }
    }
}

/// GAE(lambda) advantages and returns (advantage + value), as `RolloutBuffer.compute_returns_and_advantage`:
/// `last_values` are the values of the observations after the last step and `last_dones` whether those
/// steps ended an episode. All slices are step-major `[n_steps][n_envs]`.
pub fn gae(
    rewards: &[f64],
    values: &[f64],
    episode_starts: &[bool],
    last_values: &[f64],
    last_dones: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n_envs = last_values.len();
    let n_steps = rewards.len() / n_envs;
    let mut advantages = vec![0.0; rewards.len()];
    for e in 0..n_envs {
        let mut last_gae = 0.0;
        for t in (0..n_steps).rev() {
            let i = t * n_envs + e;
            let (next_non_terminal, next_value) = if t == n_steps - 1 {
                (f64::from(u8::from(!last_dones[e])), last_values[e])
            } else {
                let j = (t + 1) * n_envs + e;
                (f64::from(u8::from(!episode_starts[j])), values[j])
            };
            let delta = rewards[i] + gamma * next_value * next_non_terminal - values[i];
            last_gae = delta + gamma * lambda * next_non_terminal * last_gae;
            advantages[i] = last_gae;
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_a_hand_computed_case() {
        // One environment, 3 steps, an episode boundary before step 2.
        let (gamma, lambda) = (0.9, 0.8);
        let rewards = [1.0, 2.0, 3.0];
        let values = [0.5, 1.0, 1.5];
        let starts = [true, false, true];
        let (adv, ret) = gae(&rewards, &values, &starts, &[2.0], &[false], gamma, lambda);
        // Step 2 bootstraps from the last value: delta = 3 + 0.9 * 2 - 1.5 = 3.3.
        let a2 = 3.3;
        // Step 1 ends an episode (step 2 starts one): delta = 2 - 1 = 1, no recursion.
        let a1 = 1.0;
        // Step 0: delta = 1 + 0.9 * 1.0 - 0.5 = 1.4, plus 0.9 * 0.8 * a1.
        let a0 = 1.4 + 0.72 * a1;
        for (got, want) in adv.iter().zip([a0, a1, a2]) {
            assert!((got - want).abs() < 1e-12, "{adv:?}");
        }
        for ((r, a), v) in ret.iter().zip(&adv).zip(values) {
            assert!((r - (a + v)).abs() < 1e-12);
        }
        // A done last step does not bootstrap.
        let (adv, _) = gae(&rewards, &values, &starts, &[2.0], &[true], gamma, lambda);
        assert!((adv[2] - 1.5).abs() < 1e-12);
    }

    #[test]
    fn environments_are_independent() {
        // Two environments interleaved step-major; each must equal its own single-env result.
        let r = [1.0, -1.0, 0.5, 2.0];
        let v = [0.1, 0.2, 0.3, 0.4];
        let s = [true, true, false, true];
        let (adv, _) = gae(&r, &v, &s, &[0.7, -0.3], &[false, false], 0.99, 0.95);
        let (a0, _) = gae(
            &[1.0, 0.5],
            &[0.1, 0.3],
            &[true, false],
            &[0.7],
            &[false],
            0.99,
            0.95,
        );
        let (a1, _) = gae(
            &[-1.0, 2.0],
            &[0.2, 0.4],
            &[true, true],
            &[-0.3],
            &[false],
            0.99,
            0.95,
        );
        assert_eq!([adv[0], adv[2]], [a0[0], a0[1]]);
        assert_eq!([adv[1], adv[3]], [a1[0], a1[1]]);
    }
}
