//! The swimming task as an RL environment over any solver's step-wise interface, as in the paper: the agent
//! adds joint-angle residuals (bounded by `residual_scale`) to a baseline gait once per control interval, and
//! is rewarded with the displacement along the baseline's direction of travel, so that an episode's return
//! is the displacement in that direction.

use crate::fitter::AngleSamples;
use crate::ppo::env::{Env, Transition};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use wriggler_lake::DiscardFrames;
use wriggler_plugin::{ConfigIssue, Solver, StartPose};
use wriggler_swimmer::{ControlledGait, Gait, GaitParams, Shape, Vector2, self_intersection};

/// Settings of the swimming environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SwimEnvConfig {
    /// Episode length in gait periods, from rest. Default 2.
    pub cycles: f64,
    /// Control steps per gait period (the agent acts this often). Default 20.
    pub control_steps_per_cycle: usize,
    /// Largest residual per joint (rad): actions in [-1, 1] are scaled by it. Default 0.1.
    pub residual_scale: f64,
    /// How many joints, evenly spaced from head to tail, the agent observes. Default 5.
    pub observed_joints: usize,
    /// Multiples of the gait frequency at which time is encoded (sin and cos of each). Default [1, 2, 4].
    pub time_harmonics: Vec<u32>,
}

impl Default for SwimEnvConfig {
    fn default() -> Self {
        Self {
            cycles: 2.0,
            control_steps_per_cycle: 20,
            residual_scale: 0.1,
            observed_joints: 5,
            time_harmonics: vec![1, 2, 4],
        }
    }
}

/// Residuals beyond this (rad per joint) fold the body onto itself for any reasonable gait.
const MAX_RESIDUAL_SCALE: f64 = 0.5;

impl SwimEnvConfig {
    /// Range checks; issues name the field.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        if !(self.cycles.is_finite() && self.cycles > 0.0 && self.cycles <= 100.0) {
            return Err(ConfigIssue::at("cycles", "must be in (0, 100]"));
        }
        if !(1..=1000).contains(&self.control_steps_per_cycle) {
            return Err(ConfigIssue::at(
                "control_steps_per_cycle",
                "must be in 1..=1000",
            ));
        }
        if !(self.residual_scale.is_finite()
            && self.residual_scale >= 0.0
            && self.residual_scale <= MAX_RESIDUAL_SCALE)
        {
            return Err(ConfigIssue::at(
                "residual_scale",
                format!(
                    "must be in [0, {MAX_RESIDUAL_SCALE}] rad, got {} (larger residuals fold the body onto itself)",
                    self.residual_scale
                ),
            ));
        }
        if self.observed_joints == 0 {
            return Err(ConfigIssue::at("observed_joints", "must be at least 1"));
        }
        if self.time_harmonics.is_empty() || self.time_harmonics.contains(&0) {
            return Err(ConfigIssue::at(
                "time_harmonics",
                "one or more positive multiples of the gait frequency",
            ));
        }
        Ok(())
    }

    /// Control steps per episode.
    pub fn episode_steps(&self) -> usize {
        ((self.cycles * self.control_steps_per_cycle as f64).round() as usize).max(1)
    }
}

/// Angle samples per control interval recorded for the fitter.
const SAMPLES_PER_CONTROL_STEP: usize = 4;

/// One swimmer driven by residuals on a baseline gait.
pub struct SwimEnv {
    solver: Box<dyn Solver>,
    gait: ControlledGait,
    config: SwimEnvConfig,
    start: StartPose,
    direction: Vector2<f64>,
    observed: Vec<usize>,
    body_length: f64,
    steps: usize,
    last_position: Vector2<f64>,
    recording: Option<AngleSamples>,
    shape: Shape,
}

impl SwimEnv {
    /// The task on `solver` with `baseline`, rewarding displacement along `direction` (normalised here).
    pub fn new(
        solver: Box<dyn Solver>,
        baseline: &GaitParams,
        config: &SwimEnvConfig,
        direction: [f64; 2],
    ) -> Result<Self, String> {
        config.check().map_err(|e| e.to_string())?;
        let kin = solver.kinematics();
        let joints = kin.num_joints();
        let body_length = kin.body().length;
        let period = baseline.period();
        let gait = ControlledGait::new(
            baseline.clone(),
            joints,
            period / config.control_steps_per_cycle as f64,
        )
        .map_err(|e| e.to_string())?;
        let n = config.observed_joints.min(joints);
        let observed = (0..n)
            .map(|k| {
                if n == 1 {
                    joints / 2
                } else {
                    (k * (joints - 1) + (n - 1) / 2) / (n - 1)
                }
            })
            .collect();
        let mut env = Self {
            solver,
            gait,
            config: config.clone(),
            start: StartPose::default(),
            direction: Vector2::new(1.0, 0.0),
            observed,
            body_length,
            steps: 0,
            last_position: Vector2::zeros(),
            recording: None,
            shape: Shape::default(),
        };
        env.set_direction(direction)?;
        Ok(env)
    }

    /// A new baseline gait (after BGPS accepted one) and its direction of travel.
    pub fn set_baseline(
        &mut self,
        baseline: &GaitParams,
        direction: [f64; 2],
    ) -> Result<(), String> {
        let joints = self.gait.num_joints();
        self.gait = ControlledGait::new(
            baseline.clone(),
            joints,
            baseline.period() / self.config.control_steps_per_cycle as f64,
        )
        .map_err(|e| e.to_string())?;
        self.set_direction(direction)
    }

    fn set_direction(&mut self, direction: [f64; 2]) -> Result<(), String> {
        let d = Vector2::new(direction[0], direction[1]);
        let norm = d.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(format!(
                "the baseline's direction of travel {direction:?} is not a direction (the baseline does not move)"
            ));
        }
        self.direction = d / norm;
        Ok(())
    }

    /// Names of the observation components, in order (the layout a saved policy is checked against).
    pub fn observation_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        for k in &self.config.time_harmonics {
            names.push(format!("sin({k} w t)"));
            names.push(format!("cos({k} w t)"));
        }
        for &j in &self.observed {
            names.push(format!("theta[{j}]"));
        }
        names.extend(
            ["heading", "x/L", "y/L", "vx/(L/T)", "vy/(L/T)"]
                .iter()
                .map(|s| s.to_string()),
        );
        names
    }

    /// Start or stop recording the applied joint angles (for the fitter); starting clears earlier samples.
    pub fn record_angles(&mut self, on: bool) {
        self.recording = on.then(|| AngleSamples {
            joints: self.solver.kinematics().joint_positions().to_vec(),
            ..AngleSamples::default()
        });
    }

    /// The recorded angles.
    pub fn recorded(&self) -> Option<&AngleSamples> {
        self.recording.as_ref()
    }

    /// Displacement of the centre of mass since the episode started (m).
    pub fn displacement(&self) -> [f64; 2] {
        let p = self.solver.state().position;
        [p.x - self.start.x, p.y - self.start.y]
    }

    fn observation(&self) -> Vec<f32> {
        let t = self.solver.time();
        let period = self.gait.baseline().period();
        let phase = 2.0 * PI * t / period;
        let mut obs = Vec::new();
        for &k in &self.config.time_harmonics {
            obs.push((k as f64 * phase).sin());
            obs.push((k as f64 * phase).cos());
        }
        let kin = self.solver.kinematics();
        let n = kin.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        self.gait
            .joint_angles(t, kin.joint_positions(), &mut angles, &mut rates);
        obs.extend(self.observed.iter().map(|&j| angles[j]));
        let s = self.solver.state();
        let speed_unit = self.body_length / period;
        obs.extend([
            s.heading - self.start.heading,
            (s.position.x - self.start.x) / self.body_length,
            (s.position.y - self.start.y) / self.body_length,
            s.velocity.x / speed_unit,
            s.velocity.y / speed_unit,
        ]);
        obs.into_iter().map(|v| v as f32).collect()
    }

    fn failure(&self, reason: String) -> Transition {
        Transition {
            observation: self.observation(),
            reward: 0.0,
            terminated: true,
            truncated: false,
            failure: Some(reason),
        }
    }
}

impl Env for SwimEnv {
    fn observation_size(&self) -> usize {
        2 * self.config.time_harmonics.len() + self.observed.len() + 5
    }

    fn action_size(&self) -> usize {
        self.gait.num_joints()
    }

    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.action_size();
        (vec![-1.0; n], vec![1.0; n])
    }

    fn reset(&mut self, _seed: u64) -> Result<Vec<f32>, String> {
        self.gait.clear_residuals();
        self.solver
            .reset(&self.gait, &self.start)
            .map_err(|e| format!("reset: {e}"))?;
        self.steps = 0;
        self.last_position = self.solver.state().position;
        if self.recording.is_some() {
            self.record_angles(true);
        }
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Transition, String> {
        let t = self.solver.time();
        let residual: Vec<f64> = action
            .iter()
            .map(|a| a * self.config.residual_scale)
            .collect();
        self.gait
            .push_residual(t, &residual)
            .map_err(|e| e.to_string())?;
        let interval = self.gait.control_interval();
        let kin = self.solver.kinematics();
        let n = kin.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        if let Some(rec) = &mut self.recording {
            for k in 0..SAMPLES_PER_CONTROL_STEP {
                let tk = t + interval * k as f64 / SAMPLES_PER_CONTROL_STEP as f64;
                self.gait
                    .joint_angles(tk, kin.joint_positions(), &mut angles, &mut rates);
                rec.times.push(tk);
                rec.angles.push(angles.clone());
            }
        }
        // The shape the step ends in must be a body a solver can simulate.
        self.gait
            .joint_angles(t + interval, kin.joint_positions(), &mut angles, &mut rates);
        kin.shape_into(&angles, &rates, &mut self.shape);
        if let Some((i, j)) = self_intersection(&self.shape.outline) {
            return Ok(self.failure(format!(
                "the outline intersects itself (edges {i} and {j}) at t = {:.4} s",
                t + interval
            )));
        }
        // Advance to the control step's absolute end time, so that the solver's rounding to whole time steps
        // does not accumulate over an episode (the same clock as a plain rollout's).
        let end = (self.steps + 1) as f64 * interval;
        if let Err(e) = self.solver.advance(&self.gait, end - t, &mut DiscardFrames) {
            return Ok(self.failure(e.to_string()));
        }
        let position = self.solver.state().position;
        if !(position.x.is_finite() && position.y.is_finite()) {
            return Ok(self.failure(format!(
                "the body's position is not finite at t = {:.4} s",
                self.solver.time()
            )));
        }
        let reward = (position - self.last_position).dot(&self.direction);
        self.last_position = position;
        self.steps += 1;
        Ok(Transition {
            observation: self.observation(),
            reward,
            terminated: false,
            truncated: self.steps >= self.config.episode_steps(),
            failure: None,
        })
    }
}

/// The result of one whole episode.
#[derive(Clone, Debug)]
pub struct EpisodeResult {
    /// Sum of rewards: displacement along the direction (m).
    pub episode_return: f64,
    /// Displacement of the centre of mass (m).
    pub displacement: [f64; 2],
    /// Why it failed, if it did.
    pub failure: Option<String>,
}

/// Runs one episode of `env` with actions from `act` (the zero action is the baseline gait itself).
pub fn run_episode(
    env: &mut SwimEnv,
    act: &mut dyn FnMut(&[f32]) -> Vec<f64>,
) -> Result<EpisodeResult, String> {
    let mut obs = env.reset(0)?;
    let mut total = 0.0;
    loop {
        let (low, high) = env.action_bounds();
        let action: Vec<f64> = act(&obs)
            .iter()
            .zip(low.iter().zip(&high))
            .map(|(a, (lo, hi))| a.clamp(*lo, *hi))
            .collect();
        let t = env.step(&action)?;
        total += t.reward;
        if let Some(reason) = t.failure {
            return Ok(EpisodeResult {
                episode_return: total,
                displacement: env.displacement(),
                failure: Some(reason),
            });
        }
        obs = t.observation;
        if t.truncated || t.terminated {
            return Ok(EpisodeResult {
                episode_return: total,
                displacement: env.displacement(),
                failure: None,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wriggler_plugin::solver::{RolloutEnd, run_rollout};
    use wriggler_plugin::{Interrupt, RolloutPlan, SolverPlugin};
    use wriggler_solver_ib_lbm::{IbLbmConfig, IbLbmPlugin};
    use wriggler_solver_kinematic::{KinematicConfig, KinematicPlugin};

    fn coarse_cfd() -> Box<dyn Solver> {
        let mut config = IbLbmConfig::default();
        config.grid.cells_per_length = 24;
        config.record.vorticity_per_cycle = 0;
        IbLbmPlugin::build(&config).unwrap()
    }

    #[test]
    fn the_zero_action_episode_is_the_baseline_rollout() {
        // The environment with no residual must swim exactly as a plain rollout of the baseline gait does,
        // and its return is the displacement along the chosen direction.
        let gait = GaitParams::larva_default();
        let config = SwimEnvConfig {
            cycles: 1.0,
            ..SwimEnvConfig::default()
        };
        let mut env = SwimEnv::new(coarse_cfd(), &gait, &config, [1.0, 0.0]).unwrap();
        let n = env.action_size();
        let episode = run_episode(&mut env, &mut |_| vec![0.0; n]).unwrap();
        assert!(episode.failure.is_none());
        assert!((episode.episode_return - episode.displacement[0]).abs() < 1e-12);

        let mut solver = coarse_cfd();
        let mut frames: Vec<wriggler_lake::Frame> = Vec::new();
        let plan = RolloutPlan {
            cycles: 1.0,
            start: StartPose::default(),
        };
        let end = run_rollout(
            solver.as_mut(),
            &gait,
            &plan,
            &mut frames,
            &Interrupt::new(),
            &indicatif::ProgressBar::hidden(),
        );
        assert!(matches!(end, RolloutEnd::Complete));
        // Same clock, same state, to rounding.
        assert!((solver.time() - env.solver.time()).abs() < 1e-12);
        let p = solver.state().position;
        let moved = p.norm();
        assert!(moved > 1e-5, "the larva must swim: {moved} m");
        let gap = (p.x - episode.displacement[0]).hypot(p.y - episode.displacement[1]);
        assert!(
            gap < 1e-9 * moved,
            "env {:?} vs rollout {p:?}",
            episode.displacement
        );
    }

    #[test]
    fn residuals_are_added_to_the_baseline_and_recorded() {
        let gait = GaitParams::larva_default();
        let solver = KinematicPlugin::build(&KinematicConfig::default()).unwrap();
        let config = SwimEnvConfig::default();
        let mut env = SwimEnv::new(solver, &gait, &config, [1.0, 0.0]).unwrap();
        assert_eq!(env.observation_names().len(), env.observation_size());
        env.record_angles(true);
        env.reset(0).unwrap();
        let n = env.action_size();
        for _ in 0..3 {
            let t = env.step(&vec![0.5; n]).unwrap();
            assert!(t.failure.is_none());
            assert_eq!(t.observation.len(), env.observation_size());
        }
        let rec = env.recorded().unwrap();
        assert_eq!(rec.times.len(), 3 * SAMPLES_PER_CONTROL_STEP);
        // After the first ramp has completed, every joint carries the full residual 0.05 rad on top of the
        // baseline.
        let k = 2 * SAMPLES_PER_CONTROL_STEP;
        for (j, &s) in rec.joints.iter().enumerate() {
            let want = gait.theta(s, rec.times[k]) + 0.5 * config.residual_scale;
            assert!((rec.angles[k][j] - want).abs() < 1e-12);
        }
    }

    #[test]
    fn a_residual_that_folds_the_body_ends_the_episode_with_the_reason() {
        let gait = GaitParams::larva_default();
        let solver = KinematicPlugin::build(&KinematicConfig::default()).unwrap();
        let config = SwimEnvConfig {
            residual_scale: 0.5,
            ..SwimEnvConfig::default()
        };
        let mut env = SwimEnv::new(solver, &gait, &config, [1.0, 0.0]).unwrap();
        let n = env.action_size();
        let result = run_episode(&mut env, &mut |_| vec![1.0; n]).unwrap();
        let reason = result
            .failure
            .expect("0.5 rad more at every joint curls the larva onto itself");
        assert!(reason.contains("intersects itself"), "{reason}");

        let too_big = SwimEnvConfig {
            residual_scale: 0.8,
            ..SwimEnvConfig::default()
        };
        assert_eq!(
            too_big.check().unwrap_err().path.to_string(),
            "residual_scale"
        );
        let solver = KinematicPlugin::build(&KinematicConfig::default()).unwrap();
        let err = SwimEnv::new(solver, &gait, &config, [0.0, 0.0])
            .err()
            .unwrap();
        assert!(err.contains("does not move"), "{err}");
    }
}
