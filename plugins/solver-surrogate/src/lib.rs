//! `solver/surrogate`: the CFD clone as a solver. Every frame the trained model predicts the force on each
//! outline point from the outline (relative to the centre of mass, in the body frame: the gait's shape) and
//! its own state (the history it has seen), and the body moves under the sum of those forces with the swimmer crate's
//! rigid-body equations ([`RigidState::advance`]), the same ones `solver/ib-lbm` uses. The step is the
//! training data's frame interval: the clone was trained on forces averaged over that interval.
//!
//! Per step, as in the CFD: the body deforms to the new joint angles; the model's forces give the load; its
//! torque turns the body to the step's end heading, which turns the body-frame forces into the world (the
//! dataset turned the CFD's interval means into the body frame at each frame's end heading); the body moves
//! from the old state under that load.

pub mod compare;
pub mod speed;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::Path;
use wriggler_clone::checkpoint::{self, SteppedClone};
use wriggler_clone::norm::body_motion;
use wriggler_lake::{Frame, FrameSink};
use wriggler_plugin::{
    ArtifactType, ConfigIssue, Inputs, SlotSpec, Solver, SolverError, SolverPlugin, StartPose,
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
    /// Further trained models of the same body and frame interval (say, the same clone trained with other
    /// seeds): each frame's forces are then the mean of all the models' (a deep ensemble), which averages
    /// out what each one's training seed made of the gaits it never saw, at the cost of one network
    /// evaluation per model. Default none. In a pipeline step, the second and later references of the
    /// `model` input.
    pub ensemble: Vec<String>,
    /// CPU, CUDA, or CUDA when available. Default CPU: one frame at a time is faster there.
    pub device: wriggler_clone::train::DeviceChoice,
}

impl SolverPlugin for SurrogatePlugin {
    type Config = SurrogateConfig;
    const NAME: &'static str = "surrogate";
    const DESCRIPTION: &'static str = "CFD clone: surface forces from a trained model, body moved by the shared rigid-body equations";

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        let missing = |model: &str| {
            (!model.is_empty() && !checkpoint_path(model).exists())
                .then(|| format!("no checkpoint at {}", checkpoint_path(model).display()))
        };
        if let Some(message) = missing(&config.model) {
            return Err(ConfigIssue::at("model", message));
        }
        for (i, model) in config.ensemble.iter().enumerate() {
            if let Some(message) = missing(model) {
                return Err(ConfigIssue::at(&format!("ensemble[{i}]"), message));
            }
        }
        Ok(())
    }

    fn build(config: &Self::Config) -> Result<Box<dyn Solver>, SolverError> {
        Ok(Box::new(SurrogateSolver::new(config)?))
    }

    fn extra_inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::optional_many(
            "model",
            ArtifactType::Model,
            "the trained model (or `model:` in the solver settings); several make an ensemble",
        )]
    }

    fn bind(config: &mut Self::Config, inputs: &Inputs) -> Result<(), StepError> {
        let models = model_paths(inputs, "model")?;
        if let Some((first, rest)) = models.split_first() {
            config.model = first.clone();
            config.ensemble = rest.to_vec();
        }
        Ok(())
    }

    fn ensemble_size(
        config: &Self::Config,
        connected: &std::collections::BTreeMap<String, usize>,
    ) -> usize {
        // Connected models replace the settings' own (`bind`).
        match connected.get("model") {
            Some(&n) if n > 0 => n,
            _ => 1 + config.ensemble.len(),
        }
    }

    fn members(config: &Self::Config) -> Vec<Self::Config> {
        if config.ensemble.is_empty() {
            return Vec::new();
        }
        std::iter::once(&config.model)
            .chain(&config.ensemble)
            .map(|model| SurrogateConfig {
                model: model.clone(),
                ensemble: Vec::new(),
                ..config.clone()
            })
            .collect()
    }
}

register_solver!(SurrogatePlugin);

fn checkpoint_path(model: &str) -> std::path::PathBuf {
    checkpoint::checkpoint_file(Path::new(model))
}

/// The checkpoint paths of the models connected to the input `slot` (one, or a list in the pipeline's order).
pub fn model_paths(inputs: &Inputs, slot: &str) -> Result<Vec<String>, StepError> {
    wriggler_plugin::input_paths(inputs, slot, ArtifactType::Model)
}

/// Where the surrogate's per-point forces come from: a trained clone, or the CFD's recorded forces
/// ([`RecordedForces`]: the floor under any clone's trajectory error).
pub trait ForceModel: Send {
    /// Back to the state before the first frame.
    fn reset(&mut self);
    /// Forces (N per unit depth, body frame) on each point of `outline` (m from the COM, body frame),
    /// `interval` seconds after the previous frame, the body moving as `motion` at the start of the interval
    /// (body-frame velocity, m/s, and heading rate, rad/s: [`wriggler_clone::norm::body_motion`]).
    fn forces(&mut self, outline: &[[f64; 2]], interval: f64, motion: [f64; 3]) -> Vec<[f64; 2]>;
    /// What to record about the model with each rollout.
    fn describe(&self) -> serde_json::Value;
    /// How many frames given to [`ForceModel::prepare`] wait to be used; None (the default) for a model
    /// that does not prepare frames.
    fn prepared(&self) -> Option<usize> {
        None
    }
    /// The body-frame outlines of the frames that follow the prepared ones, `interval` seconds apart (see
    /// [`SteppedClone::prepare`]). Default: ignored.
    fn prepare(&mut self, _outlines: &[Vec<[f64; 2]>], _interval: f64) {}
}

/// A perfect clone: a CFD rollout's recorded forces (a dataset sequence), frame by frame, completed (as
/// the clone's net-load head does) so that on the outline they are given they add up to the recorded net
/// force and torque. The torque of 400 large per-point forces is a small difference, so without the
/// completion a heading error of 0.02 rad changes it by tens of percent. Stepped by the surrogate it
/// retraces the CFD's path up to the time discretisation of the frame interval: what is left is the error
/// no clone can go below. After the last recorded frame it repeats that frame's forces.
pub struct RecordedForces {
    frames: Vec<Vec<[f64; 2]>>,
    loads: Vec<[f64; 3]>,
    next: usize,
}

impl RecordedForces {
    /// The forces of `sequence` (a dataset rollout of `points` outline points).
    pub fn of(sequence: &wriggler_dataset::Sequence, points: usize) -> Self {
        let w = 2 * points;
        let frames = (0..sequence.len())
            .map(|k| {
                sequence.forces[k * w..(k + 1) * w]
                    .chunks(2)
                    .map(|c| [c[0] as f64, c[1] as f64])
                    .collect()
            })
            .collect();
        Self {
            frames,
            loads: sequence.load.clone(),
            next: 0,
        }
    }
}

impl ForceModel for RecordedForces {
    fn reset(&mut self) {
        self.next = 0;
    }

    fn forces(&mut self, outline: &[[f64; 2]], _interval: f64, _motion: [f64; 3]) -> Vec<[f64; 2]> {
        let k = self.next.min(self.frames.len().saturating_sub(1));
        self.next += 1;
        let Some(frame) = self.frames.get(k) else {
            return vec![[0.0; 2]; outline.len()];
        };
        let l = self.loads[k];
        wriggler_swimmer::loads::rigid_mode_completion(outline, frame, [l[0], l[1]], l[2]).0
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!("recorded CFD forces")
    }
}

/// The body a dataset's solver simulated (its settings' `body`, else the default larva); errors name
/// `source` and the field.
pub fn dataset_body(
    solver_config: &serde_json::Value,
    source: &Path,
) -> Result<BodyConfig, SolverError> {
    match solver_config.get("body") {
        Some(value) => serde_json::from_value(value.clone()).map_err(|e| {
            SolverError::Invalid(format!(
                "solver/surrogate: {}: dataset.solver.config.body: {e}",
                source.display()
            ))
        }),
        None => Ok(BodyConfig::default()),
    }
}

/// Frames a surrogate prepares ahead at most at once: a few cycles, enough that the first layer's weights
/// are read once for many frames, few enough that a wrong guess (a gait changed by a controller) wastes
/// little.
const MAX_AHEAD: usize = 128;

impl ForceModel for SteppedClone {
    fn reset(&mut self) {
        SteppedClone::reset(self);
    }

    fn forces(&mut self, outline: &[[f64; 2]], interval: f64, motion: [f64; 3]) -> Vec<[f64; 2]> {
        self.step(outline, interval, motion)
    }

    fn prepared(&self) -> Option<usize> {
        SteppedClone::prepared(self)
    }

    fn prepare(&mut self, outlines: &[Vec<[f64; 2]>], interval: f64) {
        SteppedClone::prepare(self, outlines, interval);
    }

    fn describe(&self) -> serde_json::Value {
        let meta = self.meta();
        serde_json::json!({
            "architecture": meta.architecture,
            "sees_motion": meta.normalisation.motion_scale.is_some(),
            "dataset": meta.dataset.content_hash,
            "trained_on": meta.dataset.solver.uses(),
        })
    }
}

/// Several clones of one body stepped together: each frame's force on a point is the mean of theirs (so
/// are the net force and torque, since each clone's forces add up to its own net-load head).
pub struct Ensemble {
    members: Vec<SteppedClone>,
}

impl ForceModel for Ensemble {
    fn reset(&mut self) {
        self.members.iter_mut().for_each(SteppedClone::reset);
    }

    fn forces(&mut self, outline: &[[f64; 2]], interval: f64, motion: [f64; 3]) -> Vec<[f64; 2]> {
        let mut sum = vec![[0.0; 2]; outline.len()];
        for member in &mut self.members {
            for (s, f) in sum.iter_mut().zip(member.step(outline, interval, motion)) {
                s[0] += f[0];
                s[1] += f[1];
            }
        }
        let n = self.members.len() as f64;
        sum.iter_mut().for_each(|s| *s = [s[0] / n, s[1] / n]);
        sum
    }

    fn prepared(&self) -> Option<usize> {
        // All members are handed the same frames, so they have as many waiting.
        self.members.first().and_then(SteppedClone::prepared)
    }

    fn prepare(&mut self, outlines: &[Vec<[f64; 2]>], interval: f64) {
        for member in &mut self.members {
            member.prepare(outlines, interval);
        }
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "ensemble": self.members.iter().map(ForceModel::describe).collect::<Vec<_>>(),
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
    /// The caller advances with the same gait up to this time ([`Solver::lookahead`]); 0 when unknown.
    ahead_until: f64,
    /// The shapes of the frames prepared ahead, oldest first, with the joint angles and rates they are of.
    shapes_ahead: std::collections::VecDeque<(Vec<f64>, Vec<f64>, Shape)>,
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
        let load = |model: &str| {
            checkpoint::load(&checkpoint_path(model), device)
                .map_err(|e| SolverError::Invalid(format!("solver/surrogate: {e}")))
        };
        let model = load(&config.model)?;
        let body = dataset_body(model.meta.dataset.solver.config(), &model.path)?;
        let kinematics = Kinematics::new(&body)?;
        let outline_points = kinematics.straight_shape().outline.len();
        // Every model, the first and the ensemble's, must see the body's outline.
        let fits_the_outline = |model: &checkpoint::LoadedModel| {
            let points = model.meta.normalisation.points;
            if points == outline_points {
                return Ok(());
            }
            Err(SolverError::Invalid(format!(
                "solver/surrogate: {}: the model was trained on {points} outline points, the body has \
                 {outline_points}",
                model.path.display(),
            )))
        };
        fits_the_outline(&model)?;
        let frames_per_cycle = model.meta.dataset.frames_per_cycle;
        let mut members = vec![SteppedClone::new(model)];
        for other in &config.ensemble {
            let other = load(other)?;
            let other_body = dataset_body(other.meta.dataset.solver.config(), &other.path)?;
            let mismatch = if other_body != body {
                Some("another body".to_string())
            } else if other.meta.dataset.frames_per_cycle != frames_per_cycle {
                Some(format!(
                    "{} frames per cycle, not {frames_per_cycle}",
                    other.meta.dataset.frames_per_cycle
                ))
            } else {
                None
            };
            if let Some(mismatch) = mismatch {
                return Err(SolverError::Invalid(format!(
                    "solver/surrogate: ensemble: {} was trained on {mismatch} (the first model: {})",
                    other.path.display(),
                    members[0].meta().dataset.path
                )));
            }
            fits_the_outline(&other)?;
            members.push(SteppedClone::new(other));
        }
        let model: Box<dyn ForceModel> = if members.len() == 1 {
            Box::new(members.remove(0))
        } else {
            Box::new(Ensemble { members })
        };
        Ok(Self::with_model(kinematics, frames_per_cycle, model))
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
            ahead_until: 0.0,
            shapes_ahead: std::collections::VecDeque::new(),
        }
    }

    /// Hands the model the outlines of the frames after `self.time` up to `horizon` (at most [`MAX_AHEAD`]),
    /// at the times the stepping loop will reach them (the same sums of `dt`, so the shapes are the same to
    /// the bit).
    fn prepare_frames(&mut self, gait: &dyn Gait, horizon: f64) {
        let mut outlines = Vec::new();
        self.shapes_ahead.clear();
        let mut t = self.time;
        while outlines.len() < MAX_AHEAD && t + 0.5 * self.dt < horizon {
            t += self.dt;
            let (mut angles, mut rates) = (self.angles.clone(), self.rates.clone());
            let mut shape = self.shape.clone();
            gait.joint_angles(
                t,
                self.kinematics.joint_positions(),
                &mut angles,
                &mut rates,
            );
            self.kinematics.shape_into(&angles, &rates, &mut shape);
            outlines.push(shape.outline.iter().map(|p| [p.x, p.y]).collect());
            self.shapes_ahead.push_back((angles, rates, shape));
        }
        self.clone.prepare(&outlines, self.dt);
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
        let _ = self.clone.forces(&self.relative, self.dt, [0.0; 3]);
        self.forces = vec![[0.0; 2]; self.relative.len()];
        self.load = ([0.0; 2], 0.0);
        self.ahead_until = 0.0;
        self.shapes_ahead.clear();
        Ok(())
    }

    fn lookahead(&mut self, _gait: &dyn Gait, until: f64) {
        self.ahead_until = until;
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
        let horizon = (self.time + steps as f64 * self.dt).max(self.ahead_until);
        for _ in 0..steps {
            if self.clone.prepared() == Some(0) {
                self.prepare_frames(gait, horizon);
            }
            let t = self.time + self.dt;
            gait.joint_angles(
                t,
                self.kinematics.joint_positions(),
                &mut self.angles,
                &mut self.rates,
            );
            match self.shapes_ahead.pop_front() {
                Some((angles, rates, shape)) if angles == self.angles && rates == self.rates => {
                    self.shape = shape;
                }
                _ => {
                    self.shapes_ahead.clear();
                    self.kinematics
                        .shape_into(&self.angles, &self.rates, &mut self.shape);
                }
            }
            let old = self.state;
            self.model_input();
            let motion = body_motion(
                [old.velocity.x, old.velocity.y],
                old.heading,
                old.heading_rate,
            );
            let forces = self.clone.forces(&self.relative, self.dt, motion);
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
            // Into the world with the heading at the end of the step, as the dataset turned the CFD's
            // interval means into the body frame. The torque alone sets it (the rotation does not depend on
            // the force). Fed the CFD's own forces, this takes the displacement error per cycle from 1.9% to
            // 1.1% (cycle 1) against the heading predicted with the previous step's load.
            let mut turned = old;
            turned.advance(Vector2::zeros(), tz, self.dt, &self.shape);
            let (sin, cos) = turned.heading.sin_cos();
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
    use wriggler_plugin::Artifact;

    /// Recorded forces that also log the motion the surrogate reported with each call.
    struct Replay {
        forces: RecordedForces,
        motions: std::sync::Arc<std::sync::Mutex<Vec<[f64; 3]>>>,
    }

    impl ForceModel for Replay {
        fn reset(&mut self) {
            self.forces.reset();
        }
        fn forces(
            &mut self,
            outline: &[[f64; 2]],
            interval: f64,
            motion: [f64; 3],
        ) -> Vec<[f64; 2]> {
            self.motions.lock().unwrap().push(motion);
            self.forces.forces(outline, interval, motion)
        }
        fn describe(&self) -> serde_json::Value {
            self.forces.describe()
        }
    }

    /// A trained clone that never prepares frames ahead: every frame through [`SteppedClone::step`] whole.
    struct Unprepared(SteppedClone);

    impl ForceModel for Unprepared {
        fn reset(&mut self) {
            self.0.reset();
        }
        fn forces(
            &mut self,
            outline: &[[f64; 2]],
            interval: f64,
            motion: [f64; 3],
        ) -> Vec<[f64; 2]> {
            self.0.step(outline, interval, motion)
        }
        fn describe(&self) -> serde_json::Value {
            serde_json::json!("unprepared")
        }
    }

    /// The frames prepared ahead (whole frames for a clone of the outline alone, the first layer's
    /// projection for one that also sees the body's motion) change no frame, whether the whole rollout is
    /// announced ([`run_rollout`], which calls [`Solver::lookahead`]) or the solver is advanced piece by
    /// piece as a controller does, with the gait changing between pieces against what was announced.
    #[test]
    fn frames_prepared_ahead_change_no_frame() {
        prepared_frames_change_no_frame(false);
        prepared_frames_change_no_frame(true);
    }

    /// A 2x16 LSTM trained for 2 epochs on the committed `datasets/larva-small` (seed 4), with or without
    /// the body's motion as input, saved in a temporary folder; and the dataset.
    pub(crate) fn tiny_clone(motion: bool) -> (tempfile::TempDir, Dataset) {
        use wriggler_clone::checkpoint::CheckpointMeta;
        use wriggler_clone::model::Architecture;
        use wriggler_clone::train::{DeviceChoice, TrainConfig, train};
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/larva-small");
        let data = Dataset::open(&dir).unwrap();
        let architecture = Architecture::Lstm {
            layers: 2,
            hidden: 16,
        };
        let training = TrainConfig {
            epochs: 2,
            motion,
            device: DeviceChoice::Cpu,
            ..TrainConfig::default()
        };
        let trained = train(&data, &[], &architecture, &training, 4, |_| {}, || false).unwrap();
        let saved = tempfile::tempdir().unwrap();
        let path = dir.display().to_string();
        let meta = CheckpointMeta::of(&trained, &architecture, &data, &path, &training, 4);
        checkpoint::save(saved.path(), &meta, &trained.vs).unwrap();
        (saved, data)
    }

    fn prepared_frames_change_no_frame(motion: bool) {
        let (saved, data) = tiny_clone(motion);
        let clone = || SteppedClone::new(checkpoint::load(saved.path(), tch::Device::Cpu).unwrap());
        assert_eq!(
            clone().prepared(),
            Some(0),
            "an LSTM on the CPU prepares frames"
        );
        let fpc = data.manifest.frames_per_cycle;
        let solver = |model: Box<dyn ForceModel>| {
            SurrogateSolver::with_model(
                Kinematics::new(&BodyConfig::default()).unwrap(),
                fpc,
                model,
            )
        };
        let gait = data.manifest.centre.clone();
        let mut other = gait.clone();
        other.amplitude[0] *= 1.1;
        let plan = wriggler_plugin::RolloutPlan {
            cycles: 2.0,
            start: StartPose::default(),
        };
        let rollout = |model: Box<dyn ForceModel>| {
            let mut s = solver(model);
            let mut frames: Vec<Frame> = Vec::new();
            let end = wriggler_plugin::solver::run_rollout(
                &mut s,
                &gait,
                &plan,
                &mut frames,
                &wriggler_plugin::Interrupt::new(),
                &indicatif::ProgressBar::hidden(),
            );
            assert!(matches!(end, wriggler_plugin::solver::RolloutEnd::Complete));
            frames
        };
        // A controller: pieces of 7 frames, every other one with another gait than the one announced, so
        // that prepared frames are also dropped.
        let controlled = |model: Box<dyn ForceModel>| {
            let mut s = solver(model);
            s.reset(&gait, &StartPose::default()).unwrap();
            s.lookahead(&gait, 84.0 * s.dt);
            let mut frames: Vec<Frame> = Vec::new();
            for piece in 0..12 {
                let g = if piece % 2 == 0 { &gait } else { &other };
                s.advance(g, 7.0 * s.dt, &mut frames).unwrap();
            }
            frames
        };
        let same = |a: &[Frame], b: &[Frame]| {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert_eq!((x.time, x.x, x.y, x.heading), (y.time, y.x, y.y, y.heading));
                assert_eq!(
                    (&x.forces, x.net_force, x.torque),
                    (&y.forces, y.net_force, y.torque)
                );
            }
        };
        same(
            &rollout(Box::new(clone())),
            &rollout(Box::new(Unprepared(clone()))),
        );
        same(
            &controlled(Box::new(clone())),
            &controlled(Box::new(Unprepared(clone()))),
        );
    }

    /// An ensemble's force on each point is the mean of its members' on the same outline and motion, frame
    /// by frame, with frames prepared ahead or not; as a solver, an ensemble of one clone twice retraces that
    /// clone exactly; and a missing member is a configuration error at its place in `ensemble`.
    #[test]
    fn an_ensemble_steps_with_the_mean_of_its_members_forces() {
        let (a, data) = tiny_clone(false);
        let (b, _) = tiny_clone(true);
        let load = |dir: &tempfile::TempDir| {
            SteppedClone::new(checkpoint::load(dir.path(), tch::Device::Cpu).unwrap())
        };
        let seq = data.split(Split::Test)[0];
        let points = data.manifest.points as usize;
        let interval = wriggler_clone::norm::frame_interval(seq);
        let outlines: Vec<Vec<[f64; 2]>> = seq
            .outline
            .chunks(2 * points)
            .map(|row| row.chunks(2).map(|p| [p[0] as f64, p[1] as f64]).collect())
            .collect();
        let (mut first, mut second) = (load(&a), load(&b));
        let mut ensemble = Ensemble {
            members: vec![load(&a), load(&b)],
        };
        ensemble.prepare(&outlines[..outlines.len() / 2], interval);
        for (k, outline) in outlines.iter().enumerate() {
            let motion = wriggler_clone::norm::motion_before(seq, k);
            let (fa, fb) = (
                first.step(outline, interval, motion),
                second.step(outline, interval, motion),
            );
            let mean = ensemble.forces(outline, interval, motion);
            assert_ne!(fa, fb, "the members differ");
            for ((m, x), y) in mean.iter().zip(&fa).zip(&fb) {
                for i in 0..2 {
                    let expected = 0.5 * (x[i] + y[i]);
                    assert!(
                        (m[i] - expected).abs() <= 1e-12 * expected.abs().max(1e-9),
                        "frame {k}: {} against the members' mean {expected}",
                        m[i]
                    );
                }
            }
        }

        let config = |ensemble: Vec<String>| SurrogateConfig {
            model: a.path().display().to_string(),
            ensemble,
            ..SurrogateConfig::default()
        };
        let plan = wriggler_plugin::RolloutPlan {
            cycles: 1.0,
            start: StartPose::default(),
        };
        let rollout = |config: &SurrogateConfig| {
            let mut solver = SurrogateSolver::new(config).unwrap();
            let mut frames: Vec<Frame> = Vec::new();
            crate::speed::rollout_into(
                &mut solver,
                &data.manifest.centre,
                &plan,
                &mut frames,
                &wriggler_plugin::Interrupt::new(),
            )
            .unwrap();
            frames
        };
        let single = rollout(&config(Vec::new()));
        let twice = rollout(&config(vec![a.path().display().to_string()]));
        assert_eq!(single.len(), twice.len());
        for (x, y) in single.iter().zip(&twice) {
            assert_eq!(
                (x.x, x.y, x.heading, &x.forces),
                (y.x, y.y, y.heading, &y.forces)
            );
        }

        let missing = config(vec![
            a.path().display().to_string(),
            "no/such/model".to_string(),
        ]);
        let issue = SurrogatePlugin::check(&missing).unwrap_err().to_string();
        assert!(
            issue.contains("ensemble[1]") && issue.contains("no/such/model"),
            "{issue}"
        );
    }

    /// A list on the `model` input binds its first model as `model` and the rest as the `ensemble`; a
    /// single reference (an optimiser's input, which passes it on as `model`) binds `model` alone.
    #[test]
    fn the_model_input_binds_one_model_or_an_ensemble() {
        let model = |path: &str| Artifact::Model {
            path: path.into(),
            content_hash: String::new(),
        };
        let mut listed = Inputs::new();
        for (i, path) in ["a", "b", "c"].iter().enumerate() {
            listed.insert(wriggler_plugin::many_key("model", i), model(path));
        }
        let mut config = SurrogateConfig::default();
        SurrogatePlugin::bind(&mut config, &listed).unwrap();
        assert_eq!(
            (config.model.as_str(), &config.ensemble[..]),
            ("a", &["b".to_string(), "c".to_string()][..])
        );

        let single = Inputs::from([("model".to_string(), model("d"))]);
        let mut config = SurrogateConfig::default();
        SurrogatePlugin::bind(&mut config, &single).unwrap();
        assert_eq!((config.model.as_str(), config.ensemble.len()), ("d", 0));

        let wrong = Inputs::from([(
            "model".to_string(),
            Artifact::Report {
                path: "r.md".into(),
            },
        )]);
        let error = SurrogatePlugin::bind(&mut config, &wrong)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("model") && error.contains("expected a model"),
            "{error}"
        );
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
    /// interval-mean forces at the rollout's own frame interval, retraces the CFD's path: the heading rate
    /// to round-off (the torque's means integrate to the angular momentum exactly), and what remains (1.5%
    /// of the distance over 2 cycles, 0.02 rad of heading, 0.8% of the speed) is the time discretisation at
    /// 40 frames per cycle, the floor under any clone's trajectory error. (Stepped at the dataset's mean
    /// frame interval, 0.03% off this rollout's, with the heading predicted from the previous step's load, it
    /// was 1.8%, 0.03 rad and 6%: the recorded frames are tied to the gait's phase.)
    #[test]
    fn fed_the_cfd_forces_the_surrogate_retraces_the_cfd_path() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/larva-small");
        let data = Dataset::open(&dir).unwrap();
        let seq = data.split(Split::Test)[0];
        let entry = data.gait(seq.gait).unwrap();
        let kinematics = Kinematics::new(&BodyConfig::default()).unwrap();
        let motions = std::sync::Arc::default();
        let mut solver = SurrogateSolver::with_model(
            kinematics,
            seq.frames_per_cycle(),
            Box::new(Replay {
                forces: RecordedForces::of(seq, data.manifest.points as usize),
                motions: std::sync::Arc::clone(&motions),
            }),
        );
        let gait = entry.params.clone();
        solver.reset(&gait, &StartPose::default()).unwrap();
        let mut path = Path::default();
        // The recorded frames span a whole number of lattice steps each, a little short of the cycles.
        solver
            .advance(
                &gait,
                (seq.len() - 1) as f64 * gait.period() / seq.frames_per_cycle(),
                &mut path,
            )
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
            worst < 0.02 * travelled,
            "path off by {worst} m of {travelled} m travelled"
        );
        assert!(heading < 0.025, "heading off by {heading} rad");

        // The motion a clone is told at each frame is the one training fed it for that frame (the state at
        // the start of the interval, in the body frame), up to the path error above (the heading error turns
        // some forward velocity into lateral).
        let motions = motions.lock().unwrap();
        assert_eq!(motions.len(), seq.len());
        let want: Vec<[f64; 3]> = (0..seq.len())
            .map(|k| wriggler_clone::norm::motion_before(seq, k))
            .collect();
        let rms = |f: &dyn Fn(&[f64; 3]) -> f64| {
            (want.iter().map(|m| f(m).powi(2)).sum::<f64>() / want.len() as f64).sqrt()
        };
        let worst = |f: &dyn Fn(&[f64; 3], &[f64; 3]) -> f64| {
            motions
                .iter()
                .zip(&want)
                .map(|(a, b)| f(a, b))
                .fold(0.0, f64::max)
        };
        let speed = rms(&|m| m[0].hypot(m[1]));
        let velocity_off = worst(&|a, b| (a[0] - b[0]).hypot(a[1] - b[1]));
        let rate = rms(&|m| m[2]);
        let rate_off = worst(&|a, b| (a[2] - b[2]).abs());
        eprintln!(
            "motion: velocity off by at most {velocity_off:.3e} of RMS speed {speed:.3e} m/s, heading rate by \
             {rate_off:.3e} of RMS {rate:.3e} rad/s"
        );
        assert!(
            velocity_off < 0.02 * speed,
            "velocity off by {velocity_off} m/s"
        );
        assert!(
            rate_off < 1e-6 * rate,
            "heading rate off by {rate_off} rad/s"
        );
    }
}
