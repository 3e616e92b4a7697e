//! Running a scene: the time loop, the inlet ramp, the steadiness test and the bodies' samples.

use super::build::{SceneBodyInfo, build_scene, ramped};
use super::config::SceneConfig;
use crate::cases::CaseError;
use crate::flow::{Body, ForcingStats, LoadSums, StepTiming, on_pool};
use serde::Serialize;
use std::time::Instant;
use wriggler_lake::Frame;
use wriggler_plugin::body_frame;
use wriggler_swimmer::{Gait, GaitParams};

/// One body at one sample time; force and torque are the means over the steps since the previous sample
/// (a single step's force flickers as markers cross lattice cells), the motion is the state at the time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BodySample {
    /// Index of the body in the scene.
    pub body: usize,
    /// Sample number, from 1.
    pub sample: u64,
    /// Time (s).
    pub time: f64,
    /// Hydrodynamic force on the body (N per unit depth).
    pub force: [f64; 2],
    /// Hydrodynamic torque about its centre of mass (N m per unit depth).
    pub torque: f64,
    /// Centre of mass (m).
    pub position: [f64; 2],
    /// Heading (rad).
    pub heading: f64,
    /// Velocity of the centre of mass (m/s).
    pub velocity: [f64; 2],
    /// Angular velocity (rad/s).
    pub angular_velocity: f64,
}

/// The lattice a scene ran on and how the run went.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SceneSetup {
    /// Lattice nodes [x, y] (of the refined patch, if there is one).
    pub nodes: [usize; 2],
    /// The coarse lattice's nodes [x, y] around a refined patch, at twice the spacing.
    pub coarse_nodes: Option<[usize; 2]>,
    /// Lattice spacing (m).
    pub dx: f64,
    /// Time step (s).
    pub dt: f64,
    /// Relaxation time.
    pub tau: f64,
    /// Kinematic viscosity (m^2/s).
    pub viscosity: f64,
    /// Fluid density (kg/m^3).
    pub density: f64,
    /// Reference length (m).
    pub reference_length: f64,
    /// Reference velocity (m/s).
    pub reference_velocity: f64,
    /// Reynolds number of the reference scales.
    pub reynolds: f64,
    /// Steps run.
    pub steps: u64,
    /// Time simulated (s).
    pub time: f64,
    /// Whether the steadiness test was met (None when the scene has none).
    pub steady: Option<bool>,
    /// Why the run stopped before its end (the flow diverged, a body left the domain); None when it ran to
    /// the end. The samples up to then are kept.
    pub failure: Option<String>,
    /// How the forcing converged.
    pub forcing: ForcingStats,
    /// Where the time went.
    pub timing: StepTiming,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// What a scene run records: its set-up, its bodies, and their samples in time order.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SceneRecord {
    /// The lattice and the run.
    pub setup: SceneSetup,
    /// The bodies.
    pub bodies: Vec<SceneBodyInfo>,
    /// Every body's samples, sample by sample.
    pub samples: Vec<BodySample>,
    /// Each swimmer's frames, one per sample, as a `solver/ib-lbm` rollout records them.
    #[serde(skip)]
    pub swimmers: Vec<SwimmerRecord>,
}

/// A swimmer's recording in a scene: its lake frames (outline, joint angles, the force on every outline
/// point and the net load, each a mean over the steps since the previous sample) at t = 0 and every sample.
#[derive(Clone, Debug)]
pub struct SwimmerRecord {
    /// Index of the body in the scene.
    pub body: usize,
    /// Its gait.
    pub gait: GaitParams,
    /// Its frames in time order.
    pub frames: Vec<Frame>,
}

/// The frame of swimmer body `index` of `flow`, with the given mean loads.
fn swimmer_frame(
    flow: &crate::flow::Flow,
    index: usize,
    surface: Vec<[f64; 2]>,
    force: [f64; 2],
    torque: f64,
) -> Option<Frame> {
    match &flow.bodies[index] {
        Body::Swimmer(s) => Some(body_frame(
            flow.time,
            &s.body.state,
            &s.body.shape,
            &s.angles,
            surface,
            force,
            torque,
        )),
        Body::Cylinder(_) => None,
    }
}

/// Runs `config` for its duration (or until steady), calling `progress(steps done, steps in all)` every
/// reference time and stopping with [`CaseError::Interrupted`] when `stop` says so. A run that fails part
/// way (the flow diverges, a body leaves the domain) returns what it recorded with the reason in
/// [`SceneSetup::failure`].
pub fn run_scene(
    config: &SceneConfig,
    stop: &dyn Fn() -> bool,
    progress: &dyn Fn(u64, u64),
) -> Result<SceneRecord, CaseError> {
    let start = Instant::now();
    let mut scene = build_scene(config)?;
    let flow = &mut scene.flow;
    let dt = flow.units.dt;
    let steps = (config.time.duration * config.time_scale() / dt)
        .round()
        .max(1.0) as u64;
    let reference_time = config.reference.length / config.reference.velocity;
    let every = (config.sample.interval * reference_time / dt)
        .round()
        .max(1.0) as u64;
    let per_reference_time = (reference_time / dt).round().max(1.0) as u64;
    let gaits: Vec<&dyn Gait> = scene.gaits.iter().map(|g| g as &dyn Gait).collect();
    let n = flow.bodies.len();
    let mut loads = vec![LoadSums::default(); n];
    let mut swimmers: Vec<SwimmerRecord> = flow
        .bodies
        .iter()
        .enumerate()
        .filter(|(_, b)| matches!(b, Body::Swimmer(_)))
        .zip(&scene.gaits)
        .map(|((index, body), gait)| {
            let points = body.state().surface_force.len();
            let first = swimmer_frame(flow, index, vec![[0.0; 2]; points], [0.0; 2], 0.0);
            SwimmerRecord {
                body: index,
                gait: gait.clone(),
                frames: first.into_iter().collect(),
            }
        })
        .collect();
    let mut samples = Vec::new();
    let mut last_forces: Option<Vec<[f64; 2]>> = None;
    let mut steady = config.time.steady.as_ref().map(|_| false);
    let mut failure = None;
    let (edges, ramps, ramp) = (&scene.edges, &scene.ramps, scene.ramp);
    while flow.steps < steps {
        // The steps up to the next sample or check, together on a thread of the pool (see `on_pool`).
        let next = |period: u64| (flow.steps / period + 1) * period;
        let last = next(every).min(next(per_reference_time)).min(steps);
        let stepped = on_pool(|| -> Result<Option<String>, CaseError> {
            while flow.steps < last {
                if ramp > 0.0 && flow.time < ramp + dt {
                    let edges = ramped(edges, ramps, flow.time + dt);
                    match flow.surroundings.as_mut() {
                        Some(surroundings) => surroundings.set_coarse_edges(edges)?,
                        None => flow.lattice.set_edges(edges)?,
                    }
                }
                if let Err(e) = flow.step(&gaits) {
                    return Ok(Some(e.to_string()));
                }
                for (sum, body) in loads.iter_mut().zip(&flow.bodies) {
                    sum.add(body.state());
                }
            }
            Ok(None)
        })?;
        if let Some(reason) = stepped {
            failure = Some(reason);
            break;
        }
        if flow.steps.is_multiple_of(every) {
            let sample = flow.steps / every;
            let means: Vec<_> = loads.iter().map(LoadSums::means).collect();
            for (index, (mean, body)) in means.iter().zip(&flow.bodies).enumerate() {
                let s = &body.state().state;
                let (_, force, torque) = mean.as_ref().expect("a step was summed");
                samples.push(BodySample {
                    body: index,
                    sample,
                    time: flow.time,
                    force: *force,
                    torque: *torque,
                    position: [s.position.x, s.position.y],
                    heading: s.heading,
                    velocity: [s.velocity.x, s.velocity.y],
                    angular_velocity: s.angular_velocity,
                });
            }
            for record in &mut swimmers {
                let (surface, force, torque) =
                    means[record.body].clone().expect("a step was summed");
                record
                    .frames
                    .extend(swimmer_frame(flow, record.body, surface, force, torque));
            }
            loads.iter_mut().for_each(|sum| *sum = LoadSums::default());
        }
        if flow.steps.is_multiple_of(per_reference_time) {
            if !flow.lattice.all_finite() {
                failure = Some(
                    CaseError::Diverged {
                        case: "scene",
                        steps: flow.steps,
                    }
                    .to_string(),
                );
                break;
            }
            if let Some(tolerance) = config.time.steady.as_ref().map(|s| s.tolerance) {
                let forces: Vec<[f64; 2]> = flow.bodies.iter().map(|b| b.state().force).collect();
                if let Some(last) = &last_forces {
                    let change = forces
                        .iter()
                        .zip(last)
                        .map(|(f, l)| {
                            (f[0] - l[0]).hypot(f[1] - l[1]) / f[0].hypot(f[1]).max(1e-300)
                        })
                        .fold(0.0, f64::max);
                    if change < tolerance {
                        steady = Some(true);
                        break;
                    }
                }
                last_forces = Some(forces);
            }
            if stop() {
                return Err(CaseError::Interrupted);
            }
            progress(flow.steps, steps);
        }
    }
    progress(flow.steps, steps);
    let viscosity = config.viscosity();
    Ok(SceneRecord {
        setup: SceneSetup {
            nodes: [flow.lattice.nx(), flow.lattice.ny()],
            coarse_nodes: (flow.surroundings.as_ref()).map(|s| [s.coarse().nx(), s.coarse().ny()]),
            dx: flow.units.dx,
            dt,
            tau: flow.units.tau(viscosity),
            viscosity,
            density: config.fluid.density,
            reference_length: config.reference.length,
            reference_velocity: config.reference.velocity,
            reynolds: config.reference.velocity * config.reference.length / viscosity,
            steps: flow.steps,
            time: flow.time,
            steady,
            failure,
            forcing: flow.forcing_stats,
            timing: flow.timing,
            wall_seconds: start.elapsed().as_secs_f64(),
        },
        bodies: scene.bodies,
        samples,
        swimmers,
    })
}
