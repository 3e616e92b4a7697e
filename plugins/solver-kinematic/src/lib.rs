//! `solver/kinematic`: the prescribed deformation of the larva in vacuum.
//!
//! No fluid: the surface forces are zero, the COM stays where it starts (the deformation carries no linear
//! momentum) and the heading turns only as angular-momentum conservation demands (the "falling cat" effect of
//! a deforming body). It writes the full lake output, so it is the quickstart's solver and a cheap test double
//! for everything downstream of a solver; it is not a substitute for the CFD.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_lake::{Frame, FrameSink};
use wriggler_plugin::{
    ConfigIssue, Solver, SolverError, SolverPlugin, StartPose, body_frame, register_solver,
};
use wriggler_swimmer::{BodyConfig, Gait, Kinematics, RigidState, Shape, Vector2};

/// `solver/kinematic`.
pub struct KinematicPlugin;

/// Settings of `solver/kinematic`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicConfig {
    /// The swimmer's body.
    pub body: BodyConfig,
    /// Time steps per swimming cycle. Default 200.
    pub steps_per_cycle: u32,
    /// Record a frame every this many time steps. Default 4 (50 frames per cycle).
    pub record_every: u32,
}

impl Default for KinematicConfig {
    fn default() -> Self {
        Self {
            body: BodyConfig::default(),
            steps_per_cycle: 200,
            record_every: 4,
        }
    }
}

impl SolverPlugin for KinematicPlugin {
    type Config = KinematicConfig;
    const NAME: &'static str = "kinematic";
    const DESCRIPTION: &'static str =
        "prescribed zero-momentum deformation in vacuum (no fluid; quickstart and test double)";

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if config.steps_per_cycle < 8 {
            return Err(ConfigIssue::at(
                "steps_per_cycle",
                format!("must be at least 8, got {}", config.steps_per_cycle),
            ));
        }
        if config.record_every == 0 {
            return Err(ConfigIssue::at("record_every", "must be at least 1"));
        }
        config
            .body
            .validate()
            .map_err(|e| ConfigIssue::at("body", e.to_string()))
    }

    fn build(config: &Self::Config) -> Result<Box<dyn Solver>, SolverError> {
        let kinematics = Kinematics::new(&config.body)?;
        Ok(Box::new(KinematicSolver::new(
            kinematics,
            config.steps_per_cycle,
            config.record_every,
        )))
    }
}

register_solver!(KinematicPlugin);

/// The vacuum solver's state.
pub struct KinematicSolver {
    kinematics: Kinematics,
    steps_per_cycle: u32,
    record_every: u32,
    /// Time step (s); set by `reset` from the gait's period.
    dt: Option<f64>,
    time: f64,
    steps: u64,
    state: RigidState,
    shape: Shape,
    angles: Vec<f64>,
    rates: Vec<f64>,
}

impl KinematicSolver {
    /// A solver for `kinematics`, stepping `steps_per_cycle` times per gait period.
    pub fn new(kinematics: Kinematics, steps_per_cycle: u32, record_every: u32) -> Self {
        let joints = kinematics.num_joints();
        let shape = kinematics.straight_shape();
        Self {
            kinematics,
            steps_per_cycle,
            record_every,
            dt: None,
            time: 0.0,
            steps: 0,
            state: RigidState::at_rest(Vector2::zeros(), 0.0),
            shape,
            angles: vec![0.0; joints],
            rates: vec![0.0; joints],
        }
    }

    fn update_shape(&mut self, gait: &dyn Gait) {
        gait.joint_angles(
            self.time,
            self.kinematics.joint_positions(),
            &mut self.angles,
            &mut self.rates,
        );
        self.kinematics
            .shape_into(&self.angles, &self.rates, &mut self.shape);
    }
}

impl Solver for KinematicSolver {
    fn name(&self) -> &str {
        "solver/kinematic"
    }

    fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    fn reset(&mut self, gait: &dyn Gait, start: &StartPose) -> Result<(), SolverError> {
        let period = gait.period();
        if !(period.is_finite() && period > 0.0) {
            return Err(SolverError::Invalid(format!(
                "gait period must be positive, got {period}"
            )));
        }
        self.dt = Some(period / f64::from(self.steps_per_cycle));
        self.time = 0.0;
        self.steps = 0;
        self.update_shape(gait);
        self.state = RigidState::at_rest(Vector2::new(start.x, start.y), start.heading);
        // At rest the body does not rotate, so the shape frame counter-rotates against the deformation.
        self.state.heading_rate = -self.shape.frame_spin;
        Ok(())
    }

    fn advance(
        &mut self,
        gait: &dyn Gait,
        duration: f64,
        sink: &mut dyn FrameSink,
    ) -> Result<(), SolverError> {
        let dt = self
            .dt
            .ok_or_else(|| SolverError::Invalid("advance called before reset".into()))?;
        let steps = (duration / dt).round().max(0.0) as u64;
        for _ in 0..steps {
            self.time += dt;
            self.steps += 1;
            self.update_shape(gait);
            if let Some(bad) = self.angles.iter().position(|a| !a.is_finite()) {
                return Err(SolverError::NonFinite {
                    time: self.time,
                    what: format!("joint angle {bad}"),
                });
            }
            self.state.advance(Vector2::zeros(), 0.0, dt, &self.shape);
            if !(self.state.heading.is_finite()
                && self.state.position.iter().all(|x| x.is_finite()))
            {
                return Err(SolverError::NonFinite {
                    time: self.time,
                    what: "body state".into(),
                });
            }
            if self.steps.is_multiple_of(u64::from(self.record_every)) {
                sink.record(&self.frame())?;
            }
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
            vec![[0.0, 0.0]; self.shape.outline.len()],
            [0.0, 0.0],
            0.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wriggler_swimmer::GaitParams;

    struct Collect(Vec<Frame>);
    impl FrameSink for Collect {
        fn record(&mut self, frame: &Frame) -> wriggler_lake::Result<()> {
            self.0.push(frame.clone());
            Ok(())
        }
    }

    #[test]
    fn vacuum_rollout_keeps_the_com_fixed_and_records_50_frames_per_cycle() {
        let config = KinematicConfig::default();
        let mut solver = KinematicPlugin::build(&config).unwrap();
        let gait = GaitParams::larva_default();
        let start = StartPose {
            x: 0.01,
            y: -0.02,
            heading: 0.3,
        };
        solver.reset(&gait, &start).unwrap();
        let mut sink = Collect(Vec::new());
        solver
            .advance(&gait, 2.0 * gait.period(), &mut sink)
            .unwrap();
        assert_eq!(sink.0.len(), 100);
        let last = sink.0.last().unwrap();
        assert!((last.time - 2.0 * gait.period()).abs() < 1e-12);
        // No external force: the COM never moves.
        for f in &sink.0 {
            assert!(
                (f.x - 0.01).abs() < 1e-15 && (f.y + 0.02).abs() < 1e-15,
                "COM moved to {} {}",
                f.x,
                f.y
            );
            assert_eq!(f.outline.len(), wriggler_swimmer::OUTLINE_POINTS);
        }
        // No external torque: the body's angular momentum stays exactly zero.
        assert_eq!(solver.state().angular_momentum, 0.0);
    }

    #[test]
    fn mirrored_gait_turns_the_heading_the_other_way() {
        let config = KinematicConfig::default();
        let gait = GaitParams::larva_default();
        let mut mirrored = gait.clone();
        mirrored.amplitude.iter_mut().for_each(|a| *a = -*a);
        let turn = |g: &GaitParams| {
            let mut solver = KinematicPlugin::build(&config).unwrap();
            solver.reset(g, &StartPose::default()).unwrap();
            let mut sink = Collect(Vec::new());
            solver.advance(g, 1.3 * g.period(), &mut sink).unwrap();
            solver.state().heading
        };
        let (a, b) = (turn(&gait), turn(&mirrored));
        assert!(
            a.abs() > 1e-6,
            "the larva gait reorients the body in vacuum"
        );
        assert!(
            (a + b).abs() < 1e-9 * a.abs().max(1.0),
            "heading {a} vs mirrored {b}"
        );
    }

    #[test]
    fn advance_before_reset_is_an_error() {
        let mut solver = KinematicPlugin::build(&KinematicConfig::default()).unwrap();
        let gait = GaitParams::larva_default();
        let mut sink = Collect(Vec::new());
        assert!(solver.advance(&gait, 0.1, &mut sink).is_err());
    }
}
