//! Gait optimisation: take a gait (the larva's) and improve it for the simulated swimmer.
//!
//! - [`ppo`]: PPO as stable-baselines3 implements it, on any [`ppo::env::Env`] (Pendulum-v1 included for the
//!   parity check).
//! - [`swim`]: the swimming task as an RL environment over any solver's step-wise interface (joint-angle
//!   residuals on a baseline gait, reward = displacement along the baseline's direction).
//! - [`fitter`]: the 12 gait parameters fitted to recorded joint angles (Adam, tch autograd).
//! - [`hill_climb`], [`cmaes`]: the black-box baselines over the normalised [`space`].
//! - [`evaluate`]: gaits evaluated as lake rollouts in parallel, with the `optimiser` table of progress.
//! - [`bgps`]: Baseline Guided Policy Search, the paper's outer loop (PPO, record, fit, verify, accept).
//! - [`plugins`]: `optimiser/hill-climb`, `optimiser/cmaes`, `optimiser/bgps-ppo`, `fitter/gait`,
//!   `analysis/optimiser-comparison`.

pub mod bgps;
pub mod cmaes;
pub mod evaluate;
pub mod fitter;
pub mod hill_climb;
pub mod plugins;
pub mod ppo;
pub mod space;
pub mod swim;

mod tables;

pub use bgps::BgpsPlugin;
pub use plugins::{CmaesPlugin, GaitFitterPlugin, HillClimbPlugin, OptimiserComparison};
