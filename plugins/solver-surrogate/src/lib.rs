//! `solver/surrogate`: the CFD clone as a solver. Every frame the trained model predicts the force on each
//! outline point from the outline (relative to the centre of mass, in the start frame) and its own state
//! (the history it has seen), and the body moves under the sum of those forces with the swimmer crate's
//! rigid-body equations ([`RigidState::advance`]), the same ones `solver/ib-lbm` uses. The step is the
//! training data's frame interval: the clone was trained on forces averaged over that interval.
//!
//! Per step, as in the CFD: the body deforms to the new joint angles; a prediction moves it with the
//! previous step's load, which places the outline the model sees; the model's forces give the load; the
//! body moves from the old state under that load.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::Path;
use wriggler_clone::checkpoint::{self, Clone as ForceClone};
use wriggler_lake::{Frame, FrameSink};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, SlotSpec, Solver, SolverError, SolverPlugin, StartPose,
    StepError, body_frame, register_solver,
};
use wriggler_swimmer::{BodyConfig, Gait, Kinematics, RigidState, Shape, Vector2};

/// `solver/surrogate`.
pub struct SurrogatePlugin;

/// Settings of `solver/surrogate`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SurrogateConfig {
    /// The trained model: a checkpoint folder or its `checkpoint.json`. In a pipeline step it can come
    /// from the `model` input instead.
    pub model: String,
    /// CPU, CUDA, or CUDA when available. Default CPU: one frame at a time is faster there.
    pub device: wriggler_clone::train::DeviceChoice,
}

impl SolverPlugin for SurrogatePlugin {
    type Config = SurrogateConfig;
    const NAME: &'static str = "surrogate";
    const DESCRIPTION: &'static str =
        "CFD clone: surface forces from a trained model, body moved by the shared rigid-body equations";

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if !config.model.is_empty() && !checkpoint_path(&config.model).exists() {
            return Err(ConfigIssue::at(
                "model",
                format!("no checkpoint at {}", checkpoint_path(&config.model).display()),
            ));
        }
        Ok(())
    }

    fn build(config: &Self::Config) -> Result<Box<dyn Solver>, SolverError> {
        Ok(Box::new(SurrogateSolver::new(config)?))
    }

    fn extra_inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::optional(
            "model",
            ArtifactType::Model,
            "the trained model (or `model:` in the solver settings)",
        )]
    }

    fn bind(config: &mut Self::Config, inputs: &Inputs) -> Result<(), StepError> {
        match inputs.get("model") {
            None => Ok(()),
            Some(Artifact::Model { path, .. }) => {
                config.model = path.clone();
                Ok(())
            }
            Some(other) => Err(StepError::Input {
                slot: "model".into(),
                message: format!("expected a model, got {}", other.ty()),
            }),
        }
    }
}

register_solver!(SurrogatePlugin);

fn checkpoint_path(model: &str) -> std::path::PathBuf {
    let p = Path::new(model);
    if p.is_dir() { p.join(checkpoint::CHECKPOINT) } else { p.to_path_buf() }
}

/// The surrogate solver.
pub struct SurrogateSolver {
    clone: ForceClone,
    kinematics: Kinematics,
    frames_per_cycle: f64,
    dt: f64,
    time: f64,
    start_heading: f64,
    state: RigidState,
    shape: Shape,
    angles: Vec<f64>,
    rates: Vec<f64>,
    forces: Vec<[f64; 2]>,
    load: ([f64; 2], f64),
    outline: Vec<Vector2<f64>>,
    relative: Vec<[f64; 2]>,
}

impl SurrogateSolver {
    /// Loads the model and the body it was trained on (the training solver's `body`, else the default
    /// larva).
    pub fn new(config: &SurrogateConfig) -> Result<Self, SolverError> {
        if config.model.is_empty() {
            return Err(SolverError::Invalid(
                "solver/surrogate: no model: set `model:` or connect the `model` input".into(),
            ));
        }
        let device = config.device.device().map_err(SolverError::Invalid)?;
        let model = checkpoint::load(&checkpoint_path(&config.model), device)
            .map_err(|e| SolverError::Invalid(format!("solver/surrogate: {e}")))?;
        let body: BodyConfig = match model.meta.dataset.solver.config.get("body") {
            Some(value) => serde_json::from_value(value.clone()).map_err(|e| {
                SolverError::Invalid(format!("solver/surrogate: {}: dataset.solver.config.body: {e}", model.path.display()))
            })?,
            None => BodyConfig::default(),
        };
        let kinematics = Kinematics::new(&body)?;
        let points = model.meta.normalisation.points;
        if kinematics.straight_shape().outline.len() != points {
            return Err(SolverError::Invalid(format!(
                "solver/surrogate: {}: the model was trained on {points} outline points, the body has {}",
                model.path.display(),
                kinematics.straight_shape().outline.len()
            )));
        }
        let frames_per_cycle = model.meta.dataset.frames_per_cycle;
        let joints = kinematics.num_joints();
        Ok(Self {
            clone: ForceClone::new(model),
            shape: kinematics.straight_shape(),
            kinematics,
            frames_per_cycle,
            dt: 0.0,
            time: 0.0,
            start_heading: 0.0,
            state: RigidState::at_rest(Vector2::zeros(), 0.0),
            angles: vec![0.0; joints],
            rates: vec![0.0; joints],
            forces: Vec::new(),
            load: ([0.0; 2], 0.0),
            outline: Vec::new(),
            relative: Vec::new(),
        })
    }

    /// The outline the model sees for `state`: relative to the COM, turned into the start frame.
    fn model_input(&mut self, state: &RigidState) {
        state.world_outline(&self.shape, &mut self.outline);
        let (sin, cos) = self.start_heading.sin_cos();
        self.relative.clear();
        for p in &self.outline {
            let (x, y) = (p.x - state.position.x, p.y - state.position.y);
            self.relative.push([cos * x + sin * y, -sin * x + cos * y]);
        }
    }
}

impl Solver for SurrogateSolver {
    fn name(&self) -> &str {
        "solver/surrogate"
    }

    fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    fn reset(&mut self, gait: &dyn Gait, start: &StartPose) -> Result<(), SolverError> {
        self.dt = gait.period() / self.frames_per_cycle;
        self.time = 0.0;
        self.start_heading = start.heading;
        gait.joint_angles(0.0, self.kinematics.joint_positions(), &mut self.angles, &mut self.rates);
        self.kinematics.shape_into(&self.angles, &self.rates, &mut self.shape);
        self.state = RigidState::at_rest(Vector2::new(start.x, start.y), start.heading).with_shape(&self.shape);
        self.clone.reset();
        // The training sequences start with the body at rest at t = 0, whose forces are zero.
        let state = self.state;
        self.model_input(&state);
        let _ = self.clone.step(&self.relative, self.dt);
        self.forces = vec![[0.0; 2]; self.relative.len()];
        self.load = ([0.0; 2], 0.0);
        Ok(())
    }

    fn advance(&mut self, gait: &dyn Gait, duration: f64, sink: &mut dyn FrameSink) -> Result<(), SolverError> {
        if self.dt <= 0.0 {
            return Err(SolverError::Invalid("advance called before reset".into()));
        }
        let steps = (duration / self.dt).round().max(0.0) as u64;
        let (sin, cos) = self.start_heading.sin_cos();
        for _ in 0..steps {
            let t = self.time + self.dt;
            gait.joint_angles(t, self.kinematics.joint_positions(), &mut self.angles, &mut self.rates);
            self.kinematics.shape_into(&self.angles, &self.rates, &mut self.shape);
            let old = self.state;
            let mut predicted = old;
            let (f, torque) = self.load;
            predicted.advance(Vector2::new(f[0], f[1]), torque, self.dt, &self.shape);
            self.model_input(&predicted);
            let forces = self.clone.step(&self.relative, self.dt);
            let (mut fx, mut fy, mut tz) = (0.0, 0.0, 0.0);
            self.forces.clear();
            for (r, g) in self.relative.iter().zip(&forces) {
                // Back from the start frame to the world.
                let world = [cos * g[0] - sin * g[1], sin * g[0] + cos * g[1]];
                let arm = [cos * r[0] - sin * r[1], sin * r[0] + cos * r[1]];
                fx += world[0];
                fy += world[1];
                tz += arm[0] * world[1] - arm[1] * world[0];
                self.forces.push(world);
            }
            if !(fx.is_finite() && fy.is_finite() && tz.is_finite()) {
                return Err(SolverError::Invalid(format!("solver/surrogate: the model's force is not finite at t = {t} s")));
            }
            let mut state = old;
            state.advance(Vector2::new(fx, fy), tz, self.dt, &self.shape);
            self.state = state;
            self.load = ([fx, fy], tz);
            self.time = t;
            sink.record(&self.frame())?;
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn state(&self) -> &RigidState {
        &self.state
    }

    fn frame(&self) -> Frame {
        body_frame(self.time, &self.state, &self.shape, &self.angles, self.forces.clone(), self.load.0, self.load.1)
    }

    fn setup(&self) -> Option<serde_json::Value> {
        let meta = self.clone.meta();
        Some(serde_json::json!({
            "architecture": meta.architecture,
            "dt": self.dt,
            "frames_per_cycle": self.frames_per_cycle,
            "dataset": meta.dataset.content_hash,
            "trained_on": meta.dataset.solver.uses,
        }))
    }
}
