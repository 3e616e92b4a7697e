//! `solver/surrogate`: the CFD clone as a solver. Every frame the trained model predicts the force on each
//! outline point from the outline (relative to the centre of mass, in the body frame: the gait's shape) and
//! its own state (the history it has seen), and the body moves under the sum of those forces with the swimmer crate's
//! rigid-body equations ([`RigidState::advance`]), the same ones `solver/ib-lbm` uses. The step is the
//! training data's frame interval: the clone was trained on forces averaged over that interval.
//!
//! Per step, as in the CFD: the body deforms to the new joint angles; a prediction moves it with the
//! previous step's load, whose heading turns the model's body-frame forces into the world; the model's
//! forces give the load; the body moves from the old state under that load.

pub mod compare;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::Path;
use wriggler_clone::checkpoint::{self, Clone as ForceClone};
use wriggler_lake::{Frame, FrameSink};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, SlotSpec, Solver, SolverError, SolverPlugin,
    StartPose, StepError, body_frame, register_solver,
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
    const DESCRIPTION: &'static str = "CFD clone: surface forces from a trained model, body moved by the shared rigid-body equations";

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if !config.model.is_empty() && !checkpoint_path(&config.model).exists() {
            return Err(ConfigIssue::at(
                "model",
                format!(
                    "no checkpoint at {}",
                    checkpoint_path(&config.model).display()
                ),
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
    if p.is_dir() {
        p.join(checkpoint::CHECKPOINT)
    } else {
        p.to_path_buf()
    }
}

/// Where the surrogate's per-point forces come from: a trained clone, or (in tests) recorded forces.
pub trait ForceModel: Send {
    /// Back to the state before the first frame.
    fn reset(&mut self);
    /// Forces (N per unit depth, body frame) on each point of `outline` (m from the COM, body frame),
    /// `interval` seconds after the previous frame.
    fn forces(&mut self, outline: &[[f64; 2]], interval: f64) -> Vec<[f64; 2]>;
    /// What to record about the model with each rollout.
    fn describe(&self) -> serde_json::Value;
}

impl ForceModel for ForceClone {
    fn reset(&mut self) {
        ForceClone::reset(self);
    }

    fn forces(&mut self, outline: &[[f64; 2]], interval: f64) -> Vec<[f64; 2]> {
        self.step(outline, interval)
    }

    fn describe(&self) -> serde_json::Value {
        let meta = self.meta();
        serde_json::json!({
            "architecture": meta.architecture,
            "dataset": meta.dataset.content_hash,
            "trained_on": meta.dataset.solver.uses,
        })
    }
}

/// The surrogate solver.
pub struct SurrogateSolver {
    clone: Box<dyn ForceModel>,
    kinematics: Kinematics,
    frames_per_cycle: f64,
    dt: f64,
    time: f64,
    state: RigidState,
    shape: Shape,
    angles: Vec<f64>,
    rates: Vec<f64>,
    forces: Vec<[f64; 2]>,
    load: ([f64; 2], f64),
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
                SolverError::Invalid(format!(
                    "solver/surrogate: {}: dataset.solver.config.body: {e}",
                    model.path.display()
                ))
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
        Ok(Self::with_model(
            kinematics,
            frames_per_cycle,
            Box::new(ForceClone::new(model)),
        ))
    }

    /// A surrogate of `kinematics` stepping `frames_per_cycle` frames per gait cycle with forces from `model`.
    pub fn with_model(
        kinematics: Kinematics,
        frames_per_cycle: f64,
        model: Box<dyn ForceModel>,
    ) -> Self {
        let joints = kinematics.num_joints();
        Self {
            clone: model,
            shape: kinematics.straight_shape(),
            kinematics,
            frames_per_cycle,
            dt: 0.0,
            time: 0.0,
            state: RigidState::at_rest(Vector2::zeros(), 0.0),
            angles: vec![0.0; joints],
            rates: vec![0.0; joints],
            forces: Vec::new(),
            load: ([0.0; 2], 0.0),
            relative: Vec::new(),
        }
    }

    /// The outline the model sees: the shape relative to the COM in the body frame.
    fn model_input(&mut self) {
        self.relative.clear();
        self.relative
            .extend(self.shape.outline.iter().map(|p| [p.x, p.y]));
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
        gait.joint_angles(
            0.0,
            self.kinematics.joint_positions(),
            &mut self.angles,
            &mut self.rates,
        );
        self.kinematics
            .shape_into(&self.angles, &self.rates, &mut self.shape);
        self.state = RigidState::at_rest(Vector2::new(start.x, start.y), start.heading)
            .with_shape(&self.shape);
        self.clone.reset();
        // The training sequences start with the body at rest at t = 0, whose forces are zero.
        self.model_input();
        let _ = self.clone.forces(&self.relative, self.dt);
        self.forces = vec![[0.0; 2]; self.relative.len()];
        self.load = ([0.0; 2], 0.0);
        Ok(())
    }

    fn advance(
        &mut self,
        gait: &dyn Gait,
        duration: f64,
        sink: &mut dyn FrameSink,
    ) -> Result<(), SolverError> {
        if self.dt <= 0.0 {
            return Err(SolverError::Invalid("advance called before reset".into()));
        }
        let steps = (duration / self.dt).round().max(0.0) as u64;
        for _ in 0..steps {
            let t = self.time + self.dt;
            gait.joint_angles(
                t,
                self.kinematics.joint_positions(),
                &mut self.angles,
                &mut self.rates,
            );
            self.kinematics
                .shape_into(&self.angles, &self.rates, &mut self.shape);
            let old = self.state;
            let mut predicted = old;
            let (f, torque) = self.load;
            predicted.advance(Vector2::new(f[0], f[1]), torque, self.dt, &self.shape);
            self.model_input();
            let forces = self.clone.forces(&self.relative, self.dt);
            // Torque in the body frame (it does not change with the frame).
            let tz: f64 = self
                .relative
                .iter()
                .zip(&forces)
                .map(|(r, g)| r[0] * g[1] - r[1] * g[0])
                .sum();
            let body: [f64; 2] = forces
                .iter()
                .fold([0.0, 0.0], |s, g| [s[0] + g[0], s[1] + g[1]]);
            if !(body[0].is_finite() && body[1].is_finite() && tz.is_finite()) {
                return Err(SolverError::Invalid(format!(
                    "solver/surrogate: the model's force is not finite at t = {t} s"
                )));
            }
            // Into the world with the predicted heading. (Turning them once more with the corrected heading
            // was tried: fed the CFD's own forces, the path error grew from 1.8% to 2.8%.)
            let (sin, cos) = predicted.heading.sin_cos();
            self.forces.clear();
            self.forces.extend(
                forces
                    .iter()
                    .map(|g| [cos * g[0] - sin * g[1], sin * g[0] + cos * g[1]]),
            );
            let (fx, fy) = (cos * body[0] - sin * body[1], sin * body[0] + cos * body[1]);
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
        body_frame(
            self.time,
            &self.state,
            &self.shape,
            &self.angles,
            self.forces.clone(),
            self.load.0,
            self.load.1,
        )
    }

    fn setup(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({
            "model": self.clone.describe(),
            "dt": self.dt,
            "frames_per_cycle": self.frames_per_cycle,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wriggler_dataset::{Dataset, Split};
    use wriggler_lake::FrameSink;

    /// A perfect clone: the CFD's recorded forces frame by frame, completed (as the clone's net-load head
    /// does) so that on the outline it is given they add up to the recorded net force and torque. The torque
    /// of 400 large per-point forces is a small difference, so without the completion a heading error of
    /// 0.02 rad changes it by tens of percent.
    struct Replay {
        frames: Vec<Vec<[f64; 2]>>,
        loads: Vec<[f64; 3]>,
        next: usize,
    }

    impl ForceModel for Replay {
        fn reset(&mut self) {
            self.next = 0;
        }
        fn forces(&mut self, outline: &[[f64; 2]], _interval: f64) -> Vec<[f64; 2]> {
            let k = self.next.min(self.frames.len() - 1);
            self.next += 1;
            let l = self.loads[k];
            wriggler_dataset::store::target_forces(outline, &self.frames[k], [l[0], l[1]], l[2]).0
        }
        fn describe(&self) -> serde_json::Value {
            serde_json::json!("replay")
        }
    }

    #[derive(Default)]
    struct Path(Vec<[f64; 3]>);

    impl FrameSink for Path {
        fn record(&mut self, frame: &Frame) -> wriggler_lake::Result<()> {
            self.0.push([frame.x, frame.y, frame.heading]);
            Ok(())
        }
    }

    /// The surrogate's stepping (the shared rigid-body equations at the frame interval), fed the CFD's
    /// interval-mean forces, retraces the CFD's path: what remains (1.8% of the distance over 2 cycles, 0.03
    /// rad of heading) is the time discretisation at 40 frames per cycle, the floor under any clone's
    /// trajectory error.
    #[test]
    fn fed_the_cfd_forces_the_surrogate_retraces_the_cfd_path() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/larva-small");
        let data = Dataset::open(&dir).unwrap();
        let seq = data.split(Split::Test)[0];
        let entry = data
            .manifest
            .gaits
            .iter()
            .find(|g| g.index == seq.gait)
            .unwrap();
        let w = 2 * data.manifest.points as usize;
        let frames: Vec<Vec<[f64; 2]>> = (0..seq.len())
            .map(|k| {
                seq.forces[k * w..(k + 1) * w]
                    .chunks(2)
                    .map(|c| [c[0] as f64, c[1] as f64])
                    .collect()
            })
            .collect();
        let kinematics = Kinematics::new(&BodyConfig::default()).unwrap();
        let mut solver = SurrogateSolver::with_model(
            kinematics,
            data.manifest.frames_per_cycle,
            Box::new(Replay {
                frames,
                loads: seq.load.clone(),
                next: 0,
            }),
        );
        let gait = entry.params.clone();
        solver.reset(&gait, &StartPose::default()).unwrap();
        let mut path = Path::default();
        solver
            .advance(&gait, data.manifest.cycles * gait.period(), &mut path)
            .unwrap();
        assert_eq!(path.0.len(), seq.len() - 1);
        let travelled = {
            let (a, b) = (seq.state[0], seq.state[seq.len() - 1]);
            (b[0] - a[0]).hypot(b[1] - a[1])
        };
        let mut worst: f64 = 0.0;
        let mut heading: f64 = 0.0;
        for (k, p) in path.0.iter().enumerate() {
            let s = seq.state[k + 1];
            worst = worst.max((p[0] - s[0]).hypot(p[1] - s[1]));
            heading = heading.max((p[2] - s[4]).abs());
        }
        eprintln!(
            "perfect clone: path off by at most {worst:.3e} m of {travelled:.3e} m, heading by {heading:.4} rad"
        );
        assert!(
            worst < 0.025 * travelled,
            "path off by {worst} m of {travelled} m travelled"
        );
        assert!(heading < 0.05, "heading off by {heading} rad");
    }
}
