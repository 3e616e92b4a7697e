//! Pendulum-v1 from gymnasium (`classic_control/pendulum.py`), the standard task PPO is checked on: swing a
//! pendulum up from a random start and balance it, torque limited to +-2, 200 steps per episode.

use super::env::{Env, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const MASS: f64 = 1.0;
const LENGTH: f64 = 1.0;
/// Steps per episode (gymnasium's TimeLimit).
pub const EPISODE_STEPS: usize = 200;

/// The pendulum: angle (0 = upright) and angular velocity.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: usize,
}

fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    fn observation(&self) -> Vec<f32> {
        vec![
            self.theta.cos() as f32,
            self.theta.sin() as f32,
            self.theta_dot as f32,
        ]
    }
}

impl Env for Pendulum {
    fn observation_size(&self) -> usize {
        3
    }

    fn action_size(&self) -> usize {
        1
    }

    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-MAX_TORQUE], vec![MAX_TORQUE])
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, String> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.theta = rng.gen_range(-PI..PI);
        self.theta_dot = rng.gen_range(-1.0..1.0);
        self.steps = 0;
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Transition, String> {
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = (thdot
            + (3.0 * G / (2.0 * LENGTH) * th.sin() + 3.0 / (MASS * LENGTH * LENGTH) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.steps += 1;
        Ok(Transition {
            observation: self.observation(),
            reward: -cost,
            terminated: false,
            truncated: self.steps >= EPISODE_STEPS,
            failure: None,
        })
    }
}

/// The rl-baselines3-zoo PPO hyperparameters for Pendulum-v1 (`hyperparams/ppo.yml`) without gSDE: 4
/// environments, 1024 steps each, gamma 0.9, GAE 0.95, 10 epochs, learning rate 1e-3, clip 0.2.
pub fn zoo_config() -> super::PpoConfig {
    super::PpoConfig {
        n_envs: 4,
        n_steps: 1024,
        gae_lambda: 0.95,
        gamma: 0.9,
        n_epochs: 10,
        ent_coef: 0.0,
        learning_rate: 1e-3,
        clip_range: 0.2,
        ..super::PpoConfig::default()
    }
}

/// Mean return of `episodes` deterministic episodes (mean actions) of a policy, from seeds `seed..`.
pub fn evaluate(policy: &super::Ppo<Pendulum>, episodes: usize, seed: u64) -> f64 {
    let mut total = 0.0;
    for k in 0..episodes {
        let mut env = Pendulum::default();
        let mut obs = env.reset(seed + k as u64).expect("pendulum resets");
        loop {
            let t = env.step(&policy.act(&obs)).expect("pendulum steps");
            total += t.reward;
            obs = t.observation;
            if t.truncated {
                break;
            }
        }
    }
    total / episodes as f64
}

/// Trains PPO with `config` on Pendulum-v1 for at least `steps` environment steps; returns the learner and the
/// training episodes' returns in the order they finished.
pub fn train(
    config: &super::PpoConfig,
    steps: usize,
    seed: u64,
) -> Result<(super::Ppo<Pendulum>, Vec<f64>), String> {
    let envs: Vec<Pendulum> = (0..config.n_envs).map(|_| Pendulum::default()).collect();
    let mut ppo = super::Ppo::new(config, super::env::VecEnv::new(envs, seed)?, seed)?;
    let mut returns = Vec::new();
    while ppo.total_steps() < steps {
        ppo.iterate(&mut |e| returns.push(e.episode_return))?;
    }
    Ok((ppo, returns))
}

/// The published rl-baselines3-zoo result for PPO on Pendulum-v1 (with gSDE, 100k steps): mean and standard
/// deviation of the evaluation return.
pub const ZOO_REFERENCE: (f64, f64) = (-172.0, 104.0);

/// One seed of the parity benchmark.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ParityRow {
    /// Seed.
    pub seed: u64,
    /// Environment steps trained.
    pub steps: usize,
    /// Mean return of 20 deterministic evaluation episodes.
    pub evaluation_return: f64,
    /// Mean return of the last 10 training episodes (stochastic actions).
    pub last_training_return: f64,
    /// Environment steps per second of wall time, training included.
    pub steps_per_second: f64,
}

/// Trains one policy per seed with [`zoo_config`] and evaluates it.
pub fn parity(seeds: &[u64], steps: usize) -> Result<Vec<ParityRow>, String> {
    seeds
        .iter()
        .map(|&seed| {
            let started = std::time::Instant::now();
            let (policy, returns) = train(&zoo_config(), steps, seed)?;
            let wall = started.elapsed().as_secs_f64();
            let tail = &returns[returns.len().saturating_sub(10)..];
            Ok(ParityRow {
                seed,
                steps: policy.total_steps(),
                evaluation_return: evaluate(&policy, 20, 1_000_000 + seed * 1000),
                last_training_return: tail.iter().sum::<f64>() / tail.len().max(1) as f64,
                steps_per_second: policy.total_steps() as f64 / wall,
            })
        })
        .collect()
}

/// The parity rows as a table with their mean and the published reference.
pub fn format_parity(rows: &[ParityRow]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("seed  steps   eval return  last-10 train return  steps/s\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{:<5} {:<7} {:>11.1}  {:>20.1}  {:>7.0}",
            r.seed, r.steps, r.evaluation_return, r.last_training_return, r.steps_per_second
        );
    }
    let n = rows.len().max(1) as f64;
    let mean = rows.iter().map(|r| r.evaluation_return).sum::<f64>() / n;
    let std = (rows
        .iter()
        .map(|r| (r.evaluation_return - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let _ = writeln!(
        out,
        "mean evaluation return {mean:.1} +- {std:.1} over {} seeds; rl-baselines3-zoo PPO (with gSDE): {} +- {}",
        rows.len(),
        ZOO_REFERENCE.0,
        ZOO_REFERENCE.1
    );
    out
}

/// The arguments of `wriggler bench ppo`.
#[derive(clap::Args)]
struct ParityArgs {
    /// Seeds to train, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    seeds: Vec<u64>,
    /// Environment steps per seed.
    #[arg(long, default_value_t = 100_000)]
    steps: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn parity_command() -> clap::Command {
    use clap::Args;
    ParityArgs::augment_args(clap::Command::new("ppo")).about(
        "PPO parity on Pendulum-v1 with the rl-baselines3-zoo hyperparameters (without gSDE): mean return per \
         seed against the published stable-baselines3 result, and environment steps per second",
    )
}

fn run_parity(
    matches: &clap::ArgMatches,
    _: wriggler_plugin::ToolContext<'_>,
) -> Result<(), wriggler_plugin::ToolError> {
    let args: ParityArgs = wriggler_plugin::parse_args(matches)?;
    let rows = parity(&args.seeds, args.steps).map_err(wriggler_plugin::ToolError::Failed)?;
    wriggler_plugin::print_report(args.json, &rows, || format_parity(&rows))
}

wriggler_plugin::register_tool!(Some("bench"), parity_command, run_parity);
