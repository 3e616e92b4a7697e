//! The swimming task as an RL environment over any solver's step-wise interface. The agent acts on a
//! baseline gait in one of two ways (`action`):
//!
//! - `joints`, the paper's: joint-angle residuals (bounded by `residual_scale`) added to the baseline once per
//!   control interval and blended in over it;
//! - `tangent`: a change of the gait parameters themselves, in the optimisers' normalised coordinates
//!   ([`GaitSpace`]: `|a_i| = 1` is one hill-climbing step of `tangent_step` box half-widths, clamped to the
//!   search box), once per decision interval (a cycle or half a cycle), blended in over `blend` of a period
//!   ([`ScheduledGait`]). After the blend the motion is exactly a member of the gait family, so fitting it back
//!   loses nothing.
//!
//! Rewards (`reward`): `displacement`, the displacement along the baseline's direction of travel per step
//! (metres: an episode's return is the displacement); or `relative`, the step's displacement minus the
//! baseline's in the same step, in percent of the baseline's displacement over the episode (the return is the
//! episode's gain over the baseline in percent, a scale the value function starts near). Steps inside the
//! first `transient_cycles` cycles earn nothing, so that the objective can be the steady state.

use crate::fitter::AngleSamples;
use crate::ppo::env::{Env, Transition};
use crate::space::GaitSpace;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use wriggler_lake::DiscardFrames;
use wriggler_plugin::{ConfigIssue, Solver, StartPose};
use wriggler_swimmer::{
    ControlledGait, Gait, GaitParams, ScheduledGait, Shape, Vector2, self_intersection,
};

/// What the agent's action changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ActionMode {
    /// Joint-angle residuals on the baseline, once per control step (the paper's BGPS).
    Joints,
    /// A step of the gait parameters in the normalised search coordinates, once per decision interval.
    Tangent,
}

/// What a step earns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RewardMode {
    /// Displacement along the baseline's direction (m).
    Displacement,
    /// The step's displacement minus the baseline's in that step, in percent of the baseline's episode.
    Relative,
}

/// How an episode ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeEnd {
    /// The episode is the whole task (its return is the objective): no bootstrapping.
    Terminated,
    /// A time limit: PPO bootstraps with the value of the last observation (the paper's setting).
    Truncated,
}

/// What the agent observes besides time, joint angles, heading and velocity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationMode {
    /// Nothing else: every observation is periodic in the gait's period once the start-up has passed.
    Periodic,
    /// Also the position x/L, y/L from the start (the paper's observation; not periodic).
    Absolute,
}

/// Settings of the swimming environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SwimEnvConfig {
    /// `tangent` (default) or `joints`.
    pub action: ActionMode,
    /// Episode length in gait periods, from rest. Default 2.
    pub cycles: f64,
    /// Cycles at the start whose steps earn no reward (the start-up from rest); the objective is then the
    /// displacement over the cycles after them. Default 0.
    pub transient_cycles: f64,
    /// `joints`: control steps per gait period (the agent acts this often). Default 20.
    pub control_steps_per_cycle: usize,
    /// `joints`: largest residual per joint (rad): actions in [-1, 1] are scaled by it. Default 0.1.
    pub residual_scale: f64,
    /// `tangent`: decisions per gait period, 1 or 2. Default 1.
    pub decisions_per_cycle: usize,
    /// `tangent`: the step of a unit action, in box half-widths of the search (`search.bound`), as
    /// hill climbing's `delta`. Default 0.25.
    pub tangent_step: f64,
    /// `tangent`: the time over which a decision's new parameters are blended in, as a fraction of the
    /// period (less than one decision interval). Default 0.1.
    pub blend: f64,
    /// `relative` (default) or `displacement`.
    pub reward: RewardMode,
    /// `terminated` (default) or `truncated`.
    pub episode_end: EpisodeEnd,
    /// `periodic` (default) or `absolute`.
    pub observation: ObservationMode,
    /// How many joints, evenly spaced from head to tail, the agent observes. Default 5.
    pub observed_joints: usize,
    /// Multiples of the gait frequency at which time is encoded (sin and cos of each). Default [1, 2, 4].
    pub time_harmonics: Vec<u32>,
}

impl Default for SwimEnvConfig {
    fn default() -> Self {
        Self {
            action: ActionMode::Tangent,
            cycles: 2.0,
            transient_cycles: 0.0,
            control_steps_per_cycle: 20,
            residual_scale: 0.1,
            decisions_per_cycle: 1,
            tangent_step: 0.25,
            blend: 0.1,
            reward: RewardMode::Relative,
            episode_end: EpisodeEnd::Terminated,
            observation: ObservationMode::Periodic,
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
        if !(self.transient_cycles.is_finite()
            && self.transient_cycles >= 0.0
            && self.transient_cycles < self.cycles)
        {
            return Err(ConfigIssue::at(
                "transient_cycles",
                format!(
                    "must be in [0, cycles = {}), got {}",
                    self.cycles, self.transient_cycles
                ),
            ));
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
        if !(1..=2).contains(&self.decisions_per_cycle) {
            return Err(ConfigIssue::at(
                "decisions_per_cycle",
                format!("must be 1 or 2, got {}", self.decisions_per_cycle),
            ));
        }
        if !(self.tangent_step.is_finite() && self.tangent_step > 0.0 && self.tangent_step <= 2.0) {
            return Err(ConfigIssue::at(
                "tangent_step",
                format!(
                    "must be in (0, 2] box half-widths, got {}",
                    self.tangent_step
                ),
            ));
        }
        let interval = 1.0 / self.decisions_per_cycle as f64;
        if !(self.blend.is_finite() && self.blend > 0.0 && self.blend < interval) {
            return Err(ConfigIssue::at(
                "blend",
                format!(
                    "must be in (0, {interval}) periods (shorter than a decision interval), got {}",
                    self.blend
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

    /// Agent steps per gait period.
    pub fn steps_per_cycle(&self) -> usize {
        match self.action {
            ActionMode::Joints => self.control_steps_per_cycle,
            ActionMode::Tangent => self.decisions_per_cycle,
        }
    }

    /// Agent steps per episode.
    pub fn episode_steps(&self) -> usize {
        ((self.cycles * self.steps_per_cycle() as f64).round() as usize).max(1)
    }

    /// Steps at the start that earn nothing (inside `transient_cycles`).
    pub fn transient_steps(&self) -> usize {
        ((self.transient_cycles * self.steps_per_cycle() as f64).round() as usize)
            .min(self.episode_steps() - 1)
    }
}

/// Angle samples recorded per agent step for the fitter: at least this many, and at least 80 per period.
const SAMPLES_PER_CONTROL_STEP: usize = 4;
const SAMPLES_PER_CYCLE: usize = 80;

/// The baseline gait's own episode, against which `relative` rewards are measured.
#[derive(Clone, Debug, PartialEq)]
pub struct BaselineProfile {
    /// Unit vector of the baseline's displacement over the episode.
    pub direction: [f64; 2],
    /// The baseline's displacement along `direction` in each agent step (m).
    pub per_step: Vec<f64>,
    /// The baseline's displacement along `direction` over the rewarded (non-transient) steps (m).
    pub rewarded: f64,
}

impl BaselineProfile {
    /// A profile for environments that have not measured their baseline yet: direction +x, no steps
    /// (relative rewards then measure against a zero displacement per step of unit total).
    pub fn unmeasured() -> Self {
        Self {
            direction: [1.0, 0.0],
            per_step: Vec::new(),
            rewarded: 1.0,
        }
    }
}

/// How the agent's actions become joint angles.
enum Control {
    Joints(ControlledGait),
    Tangent {
        gait: ScheduledGait,
        centre: Vec<f64>,
        unit: f64,
    },
}

fn gait_of(control: &Control) -> &dyn Gait {
    match control {
        Control::Joints(g) => g,
        Control::Tangent { gait, .. } => gait,
    }
}

/// One swimmer driven by an agent on a baseline gait.
pub struct SwimEnv {
    solver: Box<dyn Solver>,
    control: Control,
    space: GaitSpace,
    baseline: GaitParams,
    config: SwimEnvConfig,
    start: StartPose,
    profile: BaselineProfile,
    direction: Vector2<f64>,
    observed: Vec<usize>,
    body_length: f64,
    steps: usize,
    last_position: Vector2<f64>,
    recording: Option<AngleSamples>,
    actions: Vec<Vec<f64>>,
    shape: Shape,
}

impl SwimEnv {
    /// The task on `solver` with `baseline` inside the search box `space` (the box of the whole search; the
    /// `tangent` actions move in it), rewarded against `profile` (see [`SwimEnv::measure_baseline`]).
    pub fn new(
        solver: Box<dyn Solver>,
        baseline: &GaitParams,
        config: &SwimEnvConfig,
        space: &GaitSpace,
        profile: BaselineProfile,
    ) -> Result<Self, String> {
        config.check().map_err(|e| e.to_string())?;
        let kin = solver.kinematics();
        let joints = kin.num_joints();
        let body_length = kin.body().length;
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
        let control = Self::control(baseline, joints, config, space)?;
        let mut env = Self {
            solver,
            control,
            space: space.clone(),
            baseline: baseline.clone(),
            config: config.clone(),
            start: StartPose::default(),
            profile: BaselineProfile::unmeasured(),
            direction: Vector2::new(1.0, 0.0),
            observed,
            body_length,
            steps: 0,
            last_position: Vector2::zeros(),
            recording: None,
            actions: Vec::new(),
            shape: Shape::default(),
        };
        env.set_profile(profile)?;
        Ok(env)
    }

    fn control(
        baseline: &GaitParams,
        joints: usize,
        config: &SwimEnvConfig,
        space: &GaitSpace,
    ) -> Result<Control, String> {
        let period = baseline.period();
        Ok(match config.action {
            ActionMode::Joints => Control::Joints(
                ControlledGait::new(
                    baseline.clone(),
                    joints,
                    period / config.control_steps_per_cycle as f64,
                )
                .map_err(|e| e.to_string())?,
            ),
            ActionMode::Tangent => {
                if space.varies_omega() {
                    return Err(
                        "the tangent action cannot move p12 (omega): a new omega mid-episode would jump the phase"
                            .into(),
                    );
                }
                Control::Tangent {
                    gait: ScheduledGait::new(baseline.clone(), config.blend * period)
                        .map_err(|e| e.to_string())?,
                    centre: space.coordinates(baseline),
                    unit: config.tangent_step * space.bound(),
                }
            }
        })
    }

    /// A new baseline gait (after BGPS accepted one) and its profile.
    pub fn set_baseline(
        &mut self,
        baseline: &GaitParams,
        profile: BaselineProfile,
    ) -> Result<(), String> {
        let joints = self.solver.kinematics().num_joints();
        self.control = Self::control(baseline, joints, &self.config, &self.space)?;
        self.baseline = baseline.clone();
        self.set_profile(profile)
    }

    /// Sets what rewards are measured against.
    pub fn set_profile(&mut self, profile: BaselineProfile) -> Result<(), String> {
        let d = Vector2::new(profile.direction[0], profile.direction[1]);
        let norm = d.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(format!(
                "the baseline's direction of travel {:?} is not a direction (the baseline does not move)",
                profile.direction
            ));
        }
        self.direction = d / norm;
        self.profile = profile;
        Ok(())
    }

    /// Runs the baseline (the zero action) for one episode and returns its profile: direction of travel,
    /// displacement per step and over the rewarded steps. Errors if the baseline fails or does not move.
    pub fn measure_baseline(&mut self) -> Result<BaselineProfile, String> {
        let n = self.action_size();
        self.reset(0)?;
        let mut positions = vec![self.solver.state().position];
        loop {
            let t = self.step(&vec![0.0; n])?;
            if let Some(reason) = t.failure {
                return Err(format!(
                    "the baseline gait fails in the RL environment: {reason}"
                ));
            }
            positions.push(self.solver.state().position);
            if t.terminated || t.truncated {
                break;
            }
        }
        let total = positions[positions.len() - 1] - positions[0];
        let norm = total.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(format!(
                "the baseline's direction of travel [{}, {}] is not a direction (the baseline does not move)",
                total.x, total.y
            ));
        }
        let dir = total / norm;
        let per_step: Vec<f64> = positions
            .windows(2)
            .map(|w| (w[1] - w[0]).dot(&dir))
            .collect();
        let rewarded = per_step[self.config.transient_steps()..].iter().sum();
        Ok(BaselineProfile {
            direction: [dir.x, dir.y],
            per_step,
            rewarded,
        })
    }

    /// The profile rewards are measured against.
    pub fn profile(&self) -> &BaselineProfile {
        &self.profile
    }

    /// The baseline gait.
    pub fn baseline(&self) -> &GaitParams {
        &self.baseline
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
        names.push("heading".into());
        if self.config.observation == ObservationMode::Absolute {
            names.extend(["x/L".to_string(), "y/L".to_string()]);
        }
        names.extend(["vx/(L/T)".to_string(), "vy/(L/T)".to_string()]);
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

    /// The recorded angles the fitter should see: the last period (`joints`), or the last decision interval
    /// after its blend (`tangent`), where the motion is exactly one gait of the family.
    pub fn fitted_samples(&self) -> Option<AngleSamples> {
        let samples = self.recording.as_ref()?;
        let end = self.steps as f64 * self.interval();
        let from = match &self.control {
            Control::Joints(_) => end - self.baseline.period(),
            Control::Tangent { gait, .. } => end - self.interval() + gait.blend(),
        };
        let keep: Vec<usize> = (0..samples.times.len())
            .filter(|&k| samples.times[k] >= from - 1e-12)
            .collect();
        Some(AngleSamples {
            joints: samples.joints.clone(),
            times: keep.iter().map(|&k| samples.times[k]).collect(),
            angles: keep.iter().map(|&k| samples.angles[k].clone()).collect(),
        })
    }

    /// `tangent`: the gait of the last decision (what the episode ended swimming).
    pub fn last_gait(&self) -> Option<&GaitParams> {
        match &self.control {
            Control::Tangent { gait, .. } => Some(gait.current()),
            Control::Joints(_) => None,
        }
    }

    /// The actions applied in the current (or last) episode, clipped, one per step.
    pub fn applied_actions(&self) -> &[Vec<f64>] {
        &self.actions
    }

    /// Displacement of the centre of mass since the episode started (m).
    pub fn displacement(&self) -> [f64; 2] {
        let p = self.solver.state().position;
        [p.x - self.start.x, p.y - self.start.y]
    }

    /// Length of one agent step (s).
    pub fn interval(&self) -> f64 {
        self.baseline.period() / self.config.steps_per_cycle() as f64
    }

    fn gait(&self) -> &dyn Gait {
        gait_of(&self.control)
    }

    fn observation(&self) -> Vec<f32> {
        let t = self.solver.time();
        let period = self.baseline.period();
        let phase = 2.0 * PI * t / period;
        let mut obs = Vec::new();
        for &k in &self.config.time_harmonics {
            obs.push((k as f64 * phase).sin());
            obs.push((k as f64 * phase).cos());
        }
        let kin = self.solver.kinematics();
        let n = kin.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        self.gait()
            .joint_angles(t, kin.joint_positions(), &mut angles, &mut rates);
        obs.extend(self.observed.iter().map(|&j| angles[j]));
        let s = self.solver.state();
        let speed_unit = self.body_length / period;
        obs.push(s.heading - self.start.heading);
        if self.config.observation == ObservationMode::Absolute {
            obs.push((s.position.x - self.start.x) / self.body_length);
            obs.push((s.position.y - self.start.y) / self.body_length);
        }
        obs.extend([s.velocity.x / speed_unit, s.velocity.y / speed_unit]);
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

    /// The reward of step `k` that moved `moved` metres along the direction.
    fn reward(&self, k: usize, moved: f64) -> f64 {
        if k < self.config.transient_steps() {
            return 0.0;
        }
        match self.config.reward {
            RewardMode::Displacement => moved,
            RewardMode::Relative => {
                let base = self.profile.per_step.get(k).copied().unwrap_or(0.0);
                100.0 * (moved - base) / self.profile.rewarded.abs().max(f64::MIN_POSITIVE)
            }
        }
    }
}

impl Env for SwimEnv {
    fn observation_size(&self) -> usize {
        let position = match self.config.observation {
            ObservationMode::Absolute => 2,
            ObservationMode::Periodic => 0,
        };
        2 * self.config.time_harmonics.len() + self.observed.len() + 3 + position
    }

    fn action_size(&self) -> usize {
        match &self.control {
            Control::Joints(g) => g.num_joints(),
            Control::Tangent { .. } => self.space.dim(),
        }
    }

    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.action_size();
        (vec![-1.0; n], vec![1.0; n])
    }

    fn reset(&mut self, _seed: u64) -> Result<Vec<f32>, String> {
        match &mut self.control {
            Control::Joints(g) => g.clear_residuals(),
            Control::Tangent { gait, .. } => gait
                .restart(self.baseline.clone())
                .map_err(|e| e.to_string())?,
        }
        self.solver
            .reset(gait_of(&self.control), &self.start)
            .map_err(|e| format!("reset: {e}"))?;
        self.steps = 0;
        self.actions.clear();
        self.last_position = self.solver.state().position;
        if self.recording.is_some() {
            self.record_angles(true);
        }
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Transition, String> {
        let t = self.solver.time();
        match &mut self.control {
            Control::Joints(g) => {
                let residual: Vec<f64> = action
                    .iter()
                    .map(|a| a * self.config.residual_scale)
                    .collect();
                g.push_residual(t, &residual).map_err(|e| e.to_string())?;
            }
            Control::Tangent { gait, centre, unit } => {
                let x: Vec<f64> = centre
                    .iter()
                    .zip(action)
                    .map(|(c, a)| c + *unit * a)
                    .collect();
                gait.switch(t, self.space.gait(&x))
                    .map_err(|e| e.to_string())?;
            }
        }
        self.actions.push(action.to_vec());
        let interval = self.interval();
        let samples =
            SAMPLES_PER_CONTROL_STEP.max(SAMPLES_PER_CYCLE.div_ceil(self.config.steps_per_cycle()));
        let kin = self.solver.kinematics();
        let n = kin.num_joints();
        let (mut angles, mut rates) = (vec![0.0; n], vec![0.0; n]);
        // The shapes the step passes through must be bodies a solver can simulate: checked at eight instants
        // of the step (the last its end), recorded for the fitter at `samples`.
        for k in 1..=8 {
            let tk = t + interval * k as f64 / 8.0;
            self.gait()
                .joint_angles(tk, kin.joint_positions(), &mut angles, &mut rates);
            kin.shape_into(&angles, &rates, &mut self.shape);
            if let Some((i, j)) = self_intersection(&self.shape.outline) {
                return Ok(self.failure(format!(
                    "the outline intersects itself (edges {i} and {j}) at t = {tk:.4} s"
                )));
            }
        }
        if self.recording.is_some() {
            let mut times = Vec::with_capacity(samples);
            let mut rows = Vec::with_capacity(samples);
            for k in 0..samples {
                let tk = t + interval * k as f64 / samples as f64;
                self.gait()
                    .joint_angles(tk, kin.joint_positions(), &mut angles, &mut rates);
                times.push(tk);
                rows.push(angles.clone());
            }
            if let Some(rec) = &mut self.recording {
                rec.times.extend(times);
                rec.angles.extend(rows);
            }
        }
        // Advance to the step's absolute end time, so that the solver's rounding to whole time steps does not
        // accumulate over an episode (the same clock as a plain rollout's).
        let end = (self.steps + 1) as f64 * interval;
        if let Err(e) = self
            .solver
            .advance(gait_of(&self.control), end - t, &mut DiscardFrames)
        {
            return Ok(self.failure(e.to_string()));
        }
        let position = self.solver.state().position;
        if !(position.x.is_finite() && position.y.is_finite()) {
            return Ok(self.failure(format!(
                "the body's position is not finite at t = {:.4} s",
                self.solver.time()
            )));
        }
        let moved = (position - self.last_position).dot(&self.direction);
        let reward = self.reward(self.steps, moved);
        self.last_position = position;
        self.steps += 1;
        let last = self.steps >= self.config.episode_steps();
        Ok(Transition {
            observation: self.observation(),
            reward,
            terminated: last && self.config.episode_end == EpisodeEnd::Terminated,
            truncated: last && self.config.episode_end == EpisodeEnd::Truncated,
            failure: None,
        })
    }
}

/// The result of one whole episode.
#[derive(Clone, Debug)]
pub struct EpisodeResult {
    /// Sum of rewards.
    pub episode_return: f64,
    /// Displacement of the centre of mass (m).
    pub displacement: [f64; 2],
    /// Displacement along the baseline's direction over the rewarded (non-transient) steps (m): the
    /// objective, comparable between reward modes.
    pub objective: f64,
    /// Why it failed, if it did.
    pub failure: Option<String>,
}

/// Runs one episode of `env` with actions from `act` (the zero action is the baseline gait itself); `act`
/// gets the observation and the step index.
pub fn run_episode(
    env: &mut SwimEnv,
    act: &mut dyn FnMut(&[f32], usize) -> Vec<f64>,
) -> Result<EpisodeResult, String> {
    let mut obs = env.reset(0)?;
    let mut total = 0.0;
    let transient = env.config.transient_steps();
    let mut objective = 0.0;
    let mut step = 0;
    loop {
        let (low, high) = env.action_bounds();
        let action: Vec<f64> = act(&obs, step)
            .iter()
            .zip(low.iter().zip(&high))
            .map(|(a, (lo, hi))| a.clamp(*lo, *hi))
            .collect();
        let before = env.solver.state().position;
        let t = env.step(&action)?;
        if step >= transient {
            objective += (env.solver.state().position - before).dot(&env.direction);
        }
        step += 1;
        total += t.reward;
        if let Some(reason) = t.failure {
            return Ok(EpisodeResult {
                episode_return: total,
                displacement: env.displacement(),
                objective,
                failure: Some(reason),
            });
        }
        obs = t.observation;
        if t.truncated || t.terminated {
            return Ok(EpisodeResult {
                episode_return: total,
                displacement: env.displacement(),
                objective,
                failure: None,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fitter::{FitterConfig, fit_gait};
    use crate::space::SearchConfig;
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

    fn vacuum() -> Box<dyn Solver> {
        KinematicPlugin::build(&KinematicConfig::default()).unwrap()
    }

    fn space(gait: &GaitParams) -> GaitSpace {
        GaitSpace::new(gait, &SearchConfig::default()).unwrap()
    }

    fn env(solver: Box<dyn Solver>, config: &SwimEnvConfig) -> SwimEnv {
        let gait = GaitParams::larva_default();
        SwimEnv::new(
            solver,
            &gait,
            config,
            &space(&gait),
            BaselineProfile::unmeasured(),
        )
        .unwrap()
    }

    #[test]
    fn the_zero_action_episode_is_the_baseline_rollout_in_both_action_modes() {
        // With no residual and no parameter step the environment must swim exactly as a plain rollout of the
        // baseline gait does, and its objective is the displacement along the measured direction.
        let gait = GaitParams::larva_default();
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
        let p = solver.state().position;
        let moved = p.norm();
        assert!(moved > 1e-5, "the larva must swim: {moved} m");
        for action in [ActionMode::Joints, ActionMode::Tangent] {
            let config = SwimEnvConfig {
                action,
                cycles: 1.0,
                ..SwimEnvConfig::default()
            };
            let mut env = env(coarse_cfd(), &config);
            let profile = env.measure_baseline().unwrap();
            env.set_profile(profile.clone()).unwrap();
            let n = env.action_size();
            let episode = run_episode(&mut env, &mut |_, _| vec![0.0; n]).unwrap();
            assert!(episode.failure.is_none());
            // Same clock, same state, to rounding.
            assert!((solver.time() - env.solver.time()).abs() < 1e-12);
            let gap = (p.x - episode.displacement[0]).hypot(p.y - episode.displacement[1]);
            assert!(
                gap < 1e-9 * moved,
                "{action:?}: env {:?} vs rollout {p:?}",
                episode.displacement
            );
            assert!((episode.objective - moved).abs() < 1e-9 * moved);
            assert!((profile.rewarded - moved).abs() < 1e-9 * moved);
            // Relative rewards of the baseline itself are zero.
            assert!(
                episode.episode_return.abs() < 1e-6,
                "{}",
                episode.episode_return
            );
        }
    }

    #[test]
    fn residuals_are_added_to_the_baseline_and_recorded() {
        let gait = GaitParams::larva_default();
        let config = SwimEnvConfig {
            action: ActionMode::Joints,
            ..SwimEnvConfig::default()
        };
        let mut env = env(vacuum(), &config);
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
    fn a_tangent_episode_fits_back_exactly_to_its_last_gait() {
        // The motion after the last decision's blend is one gait of the family, so the fitter recovers that
        // gait to rounding: nothing the agent did there is lost in the fit.
        let gait = GaitParams::larva_default();
        let config = SwimEnvConfig {
            cycles: 3.0,
            decisions_per_cycle: 2,
            ..SwimEnvConfig::default()
        };
        let mut env = env(vacuum(), &config);
        let n = env.action_size();
        assert_eq!(n, 11);
        assert_eq!(env.observation_names().len(), env.observation_size());
        assert!(!env.observation_names().contains(&"x/L".to_string()));
        env.record_angles(true);
        let actions = |_: &[f32], k: usize| -> Vec<f64> {
            (0..11).map(|i| ((i + 3 * k) as f64 * 0.7).sin()).collect()
        };
        let mut act = actions;
        let result = run_episode(&mut env, &mut act).unwrap();
        assert!(result.failure.is_none());
        let last = env.last_gait().unwrap().clone();
        // The last gait is the baseline moved by one step per unit action in the normalised coordinates.
        let space = space(&gait);
        let x = space.coordinates(&last);
        for (i, xi) in x.iter().enumerate() {
            let want = (0.25 * 0.2 * ((i + 15) as f64 * 0.7).sin()).clamp(-0.2, 0.2);
            assert!((xi - want).abs() < 1e-12, "x[{i}] = {xi}, want {want}");
        }
        let samples = env.fitted_samples().unwrap();
        assert!(samples.times.len() >= 30, "{} samples", samples.times.len());
        let fit = fit_gait(
            &gait,
            &samples,
            &FitterConfig {
                fit: GaitParams::NAMES[..11]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                ..FitterConfig::default()
            },
        )
        .unwrap();
        assert!(fit.initial_rmse > 1e-3, "{}", fit.initial_rmse);
        assert!(
            fit.rmse < 1e-7 * fit.initial_rmse.max(1.0),
            "fit RMS {}",
            fit.rmse
        );
        let back = space.coordinates(&fit.params);
        let worst = back
            .iter()
            .zip(&x)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The motion matches to rounding; the coefficients to 1e-4 of their scales (3000 Adam steps leave the
        // high-order monomials, which barely move the motion, about 1e-5 off).
        assert!(
            worst < 1e-4,
            "fitted gait {worst} parameter scales from the last gait"
        );
    }

    #[test]
    fn relative_rewards_sum_to_the_percent_gain_and_episodes_terminate() {
        let gait = GaitParams::larva_default();
        for end in [EpisodeEnd::Terminated, EpisodeEnd::Truncated] {
            let config = SwimEnvConfig {
                action: ActionMode::Joints,
                cycles: 1.0,
                transient_cycles: 0.5,
                episode_end: end,
                ..SwimEnvConfig::default()
            };
            // The vacuum solver does not swim; a made-up profile (+x, 1 mm per step) stands in for the
            // baseline's, so rewards are -100 * 1 mm / 10 mm per rewarded step for a body that stays.
            let profile = BaselineProfile {
                direction: [1.0, 0.0],
                per_step: vec![1e-3; 20],
                rewarded: 10e-3,
            };
            let mut env = SwimEnv::new(vacuum(), &gait, &config, &space(&gait), profile).unwrap();
            env.reset(0).unwrap();
            let mut rewards = Vec::new();
            loop {
                let t = env.step(&[0.0; 11]).unwrap();
                rewards.push(t.reward);
                if t.terminated || t.truncated {
                    assert_eq!(t.terminated, end == EpisodeEnd::Terminated);
                    assert_eq!(t.truncated, end == EpisodeEnd::Truncated);
                    break;
                }
            }
            assert_eq!(rewards.len(), 20);
            assert!(
                rewards[..10].iter().all(|&r| r == 0.0),
                "transient steps earn nothing"
            );
            for r in &rewards[10..] {
                // The vacuum body's COM stays put (to rounding): -10% per step.
                assert!((r + 10.0).abs() < 1e-6, "{r}");
            }
        }
    }

    #[test]
    fn a_residual_that_folds_the_body_ends_the_episode_with_the_reason() {
        let gait = GaitParams::larva_default();
        let config = SwimEnvConfig {
            action: ActionMode::Joints,
            residual_scale: 0.5,
            ..SwimEnvConfig::default()
        };
        let mut env = env(vacuum(), &config);
        let n = env.action_size();
        let result = run_episode(&mut env, &mut |_, _| vec![1.0; n]).unwrap();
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
        let no_move = BaselineProfile {
            direction: [0.0, 0.0],
            ..BaselineProfile::unmeasured()
        };
        let err = SwimEnv::new(vacuum(), &gait, &config, &space(&gait), no_move)
            .err()
            .unwrap();
        assert!(err.contains("does not move"), "{err}");
        let omega = SearchConfig {
            vary: vec!["p01".into(), "p12".into()],
            ..SearchConfig::default()
        };
        let tangent = SwimEnvConfig::default();
        let err = SwimEnv::new(
            vacuum(),
            &gait,
            &tangent,
            &GaitSpace::new(&gait, &omega).unwrap(),
            BaselineProfile::unmeasured(),
        )
        .err()
        .unwrap();
        assert!(err.contains("p12"), "{err}");
    }
}
