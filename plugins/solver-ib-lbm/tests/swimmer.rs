//! The free-swimming larva in the CFD at coarse resolution: conservation, symmetries and the guards.
//!
//! The coarse cases use a frequency Reynolds number of 50 (24 cells per body length), where the lattice is
//! comfortably stable; the resolution study at the larva's Re lives in `pipelines/validation/`.

use wriggler_lake::Frame;
use wriggler_plugin::{Solver, SolverError, StartPose};
use wriggler_solver_ib_lbm::ib::ForcingMethod;
use wriggler_solver_ib_lbm::solver::Boundary;
use wriggler_solver_ib_lbm::{IbLbmConfig, IbLbmSolver};
use wriggler_swimmer::GaitParams;

fn coarse(boundary: Boundary, domain: [f64; 2]) -> IbLbmConfig {
    let mut config = IbLbmConfig::default();
    config.grid.cells_per_length = 24;
    config.grid.domain = domain;
    config.grid.boundary = boundary;
    config.fluid.reynolds = Some(50.0);
    config.record.vorticity_per_cycle = 0;
    config.record.frames_per_cycle = 20;
    config
}

/// Runs `cycles` of `gait` and returns the frames and the solver.
fn swim(
    config: IbLbmConfig,
    gait: &GaitParams,
    start: StartPose,
    cycles: f64,
) -> (Vec<Frame>, IbLbmSolver) {
    let mut solver = IbLbmSolver::new(config).unwrap();
    solver.reset(gait, &start).unwrap();
    let mut frames = Vec::new();
    solver
        .advance(gait, cycles * gait.period(), &mut frames)
        .unwrap();
    (frames, solver)
}

#[test]
fn fluid_plus_body_momentum_is_conserved_in_a_periodic_domain() {
    let mut config = coarse(Boundary::Periodic, [4.0, 3.0]);
    config.grid.follow = false;
    let gait = GaitParams::larva_default();
    let mut solver = IbLbmSolver::new(config).unwrap();
    solver.reset(&gait, &StartPose::default()).unwrap();
    let mut frames = Vec::new();
    let mut scale: f64 = 0.0;
    for _ in 0..6 {
        solver
            .advance(&gait, 0.05 * gait.period(), &mut frames)
            .unwrap();
        let flow = solver.flow().unwrap();
        let body = flow.bodies[0].state();
        scale = scale.max(body.shape.mass * body.state.velocity.norm());
        let [px, py] = flow.total_momentum();
        assert!(
            px.hypot(py) < 1e-10 * scale,
            "total momentum ({px:e}, {py:e}) against body momentum {scale:e}"
        );
    }
    assert!(scale > 0.0, "the body moved");
}

#[test]
fn mirrored_gait_swims_the_mirrored_path() {
    let config = coarse(Boundary::Outflow, [3.0, 3.0]);
    let gait = GaitParams::larva_default();
    let mut mirrored = gait.clone();
    mirrored.amplitude.iter_mut().for_each(|a| *a = -*a);
    let (a, _) = swim(config.clone(), &gait, StartPose::default(), 0.5);
    let (b, _) = swim(config, &mirrored, StartPose::default(), 0.5);
    let length = 7e-3;
    let lateral = a.iter().map(|f| f.y.abs()).fold(0.0, f64::max);
    assert!(lateral > 1e-3 * length, "the gait moves the body sideways");
    for (fa, fb) in a.iter().zip(&b) {
        assert!((fa.x - fb.x).abs() < 1e-9 * length, "t = {}", fa.time);
        assert!((fa.y + fb.y).abs() < 1e-9 * length, "t = {}", fa.time);
        assert!((fa.heading + fb.heading).abs() < 1e-9, "t = {}", fa.time);
    }
}

#[test]
fn rotated_start_gives_the_rotated_path() {
    let config = coarse(Boundary::Outflow, [3.0, 3.0]);
    let gait = GaitParams::larva_default();
    let length = 7e-3;
    let (reference, _) = swim(config.clone(), &gait, StartPose::default(), 0.5);
    let path_length: f64 = reference
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    // A quarter turn is a symmetry of the lattice: the paths agree to rounding.
    let quarter = StartPose {
        heading: std::f64::consts::FRAC_PI_2,
        ..StartPose::default()
    };
    let (turned, _) = swim(config.clone(), &gait, quarter, 0.5);
    for (r, t) in reference.iter().zip(&turned) {
        assert!(
            (t.x + r.y).abs() < 1e-9 * length && (t.y - r.x).abs() < 1e-9 * length,
            "t = {}: ({}, {}) vs rotated ({}, {})",
            r.time,
            t.x,
            t.y,
            -r.y,
            r.x
        );
    }
    // Any other angle: equal up to the lattice's anisotropy, measured against the distance travelled.
    let angle: f64 = 0.5;
    let (sin, cos) = angle.sin_cos();
    let oblique = StartPose {
        heading: angle,
        ..StartPose::default()
    };
    let (turned, _) = swim(config, &gait, oblique, 0.5);
    let worst = reference
        .iter()
        .zip(&turned)
        .map(|(r, t)| (t.x - (cos * r.x - sin * r.y)).hypot(t.y - (sin * r.x + cos * r.y)))
        .fold(0.0, f64::max);
    eprintln!("oblique start: worst deviation {worst:e} m over a path of {path_length:e} m");
    assert!(
        worst < 0.05 * path_length,
        "rotated path off by {worst:e} m over a path of {path_length:e} m"
    );
}

/// Asserts that `config` passes its own check but is refused when the solver resets to `gait`, with an error
/// that contains `expected`.
fn refused_at_reset(config: IbLbmConfig, gait: &GaitParams, expected: &str) {
    let mut solver = IbLbmSolver::new(config).unwrap();
    let err = solver.reset(gait, &StartPose::default()).unwrap_err();
    assert!(err.to_string().contains(expected), "{err}");
}

#[test]
fn unstable_set_ups_are_refused_before_a_step_runs() {
    let gait = GaitParams::larva_default();
    let mut config = coarse(Boundary::Outflow, [3.0, 3.0]);
    config.time.steps_per_cycle = Some(100);
    let mut solver = IbLbmSolver::new(config).unwrap();
    let err = solver.reset(&gait, &StartPose::default()).unwrap_err();
    assert!(err.to_string().contains("peak lattice speed"), "{err}");

    let mut config = coarse(Boundary::Outflow, [3.0, 3.0]);
    config.fluid.reynolds = Some(5000.0);
    let mut solver = IbLbmSolver::new(config).unwrap();
    let err = solver.reset(&gait, &StartPose::default()).unwrap_err();
    assert!(err.to_string().contains("tau"), "{err}");

    let mut config = coarse(Boundary::Outflow, [3.0, 3.0]);
    config.grid.domain[1] = 0.5;
    let issue = config.check().unwrap_err();
    assert_eq!(issue.path.to_string(), "grid.domain[1]");

    let mut config = IbLbmConfig::default();
    config.fluid.viscosity = Some(1e-6);
    config.fluid.reynolds = Some(100.0);
    let issue = config.check().unwrap_err();
    assert_eq!(issue.path.to_string(), "fluid");

    let mut config = IbLbmConfig::default();
    config.ib.swimmer_marker_spacing = -0.5;
    let issue = config.check().unwrap_err();
    assert_eq!(issue.path.to_string(), "ib.swimmer_marker_spacing");
    assert!(issue.message.contains("[0, 4]"), "{}", issue.message);

    // Refinement: an odd resolution has no coarse half, a patch must lie inside the domain, and the coarse
    // lattice (tau - 1/2 halved) must stay stable and the patch hold the swimmer.
    let mut config = coarse(Boundary::Outflow, [3.0, 3.0]);
    config.grid.refined_patch = Some([1.5, 1.5]);
    config.grid.cells_per_length = 25;
    let issue = config.check().unwrap_err();
    assert_eq!(issue.path.to_string(), "grid.cells_per_length");
    config.grid.cells_per_length = 24;
    config.grid.refined_patch = Some([1.5, 2.8]);
    let issue = config.check().unwrap_err();
    assert_eq!(issue.path.to_string(), "grid.refined_patch[1]");
    let mut larva = IbLbmConfig::default();
    larva.grid.cells_per_length = 40;
    larva.grid.refined_patch = Some([1.5, 1.2]);
    refused_at_reset(larva, &gait, "coarse lattice of grid.refined_patch");
    config.grid.refined_patch = Some([1.2, 1.2]);
    refused_at_reset(config, &gait, "refined patch (grid.refined_patch)");
    // An obstacle inside the domain but outside the patch, where no body can be.
    let mut far = coarse(Boundary::Outflow, [5.0, 4.0]);
    far.grid.refined_patch = Some([1.8, 1.4]);
    far.obstacles = vec![wriggler_solver_ib_lbm::solver::ObstacleConfig {
        centre: [1.5 * far.body.length, 0.0],
        diameter: 0.1 * far.body.length,
        motion: wriggler_solver_ib_lbm::solver::ObstacleMotion::Fixed,
    }];
    refused_at_reset(far, &gait, "obstacles[0] lies outside the refined patch");
}

#[test]
fn a_diverging_rollout_stops_with_the_time_and_reason() {
    // 32 cells per body length at the larva's Re (tau = 0.5034) passes the checks but is under-resolved
    // (the tail is under two cells wide); with the tail-to-head wave of the first default estimate (k = +2)
    // the flow runs away within the first tenth of a cycle.
    let mut config = IbLbmConfig::default();
    config.grid.cells_per_length = 32;
    config.record.vorticity_per_cycle = 0;
    let gait = GaitParams {
        phase: [0.0, 2.0, 0.0, 0.0, 0.0],
        ..GaitParams::larva_default()
    };
    let mut solver = IbLbmSolver::new(config).unwrap();
    solver.reset(&gait, &StartPose::default()).unwrap();
    let mut frames = Vec::new();
    let err = solver
        .advance(&gait, gait.period(), &mut frames)
        .unwrap_err();
    assert!(matches!(
        err,
        SolverError::Invalid(_) | SolverError::NonFinite { .. }
    ));
    let text = err.to_string();
    assert!(text.contains("t = "), "{text}");
    assert!(!frames.is_empty(), "the frames before the failure are kept");
}

#[test]
fn obstacles_are_checked_and_feel_the_swimmer() {
    use wriggler_solver_ib_lbm::solver::{ObstacleConfig, ObstacleMotion};
    let gait = GaitParams::larva_default();
    let mut config = coarse(Boundary::Outflow, [4.0, 3.0]);
    config.grid.follow = false;
    // On top of the swimmer: refused at reset, naming the obstacle.
    config.obstacles = vec![ObstacleConfig {
        centre: [0.0, 0.0],
        diameter: 3e-3,
        motion: ObstacleMotion::Fixed,
    }];
    let mut solver = IbLbmSolver::new(config.clone()).unwrap();
    let err = solver.reset(&gait, &StartPose::default()).unwrap_err();
    assert!(
        err.to_string()
            .contains("obstacles[0] overlaps the swimmer"),
        "{err}"
    );
    // Two overlapping obstacles: refused by the config check.
    let mut twin = config.clone();
    twin.obstacles.push(twin.obstacles[0].clone());
    assert_eq!(
        twin.check().unwrap_err().path.to_string(),
        "obstacles[1].centre"
    );
    // A free neutrally buoyant cylinder beside the swimmer is pushed by its flow.
    config.obstacles = vec![ObstacleConfig {
        centre: [0.0, 7e-3],
        diameter: 2e-3,
        motion: ObstacleMotion::Free { density: 1000.0 },
    }];
    let (_, solver) = swim(config, &gait, StartPose::default(), 0.3);
    let flow = solver.flow().unwrap();
    assert_eq!(flow.bodies.len(), 2);
    let speed = flow.bodies[1].state().state.velocity.norm();
    assert!(speed > 0.0 && speed.is_finite(), "{speed}");
}

#[test]
fn the_rollout_records_how_its_forcing_converged_and_more_iterations_slip_less() {
    let gait = GaitParams::larva_default();
    let run = |iterations: u32| {
        let mut config = coarse(Boundary::Periodic, [3.0, 3.0]);
        config.ib.method = ForcingMethod::MultiDirect;
        config.ib.swimmer_marker_spacing = 0.0;
        config.ib.iterations = iterations;
        let (_, solver) = swim(config, &gait, StartPose::default(), 0.25);
        let setup = solver.setup().unwrap();
        let steps = setup["steps_per_cycle"].as_u64().unwrap();
        (setup["forcing"].clone(), steps)
    };
    let (capped, steps_per_cycle) = run(5);
    let steps = capped["steps"].as_u64().unwrap();
    // Every time step's final forcing is counted once: a quarter cycle, rounded to whole steps.
    assert!(
        steps.abs_diff(steps_per_cycle / 4) <= 1,
        "{steps} of {steps_per_cycle}"
    );
    let converged = capped["converged"].as_u64().unwrap();
    assert!(converged <= steps);
    let mean_iterations = capped["mean_iterations"].as_f64().unwrap();
    assert!((1.0..=5.0).contains(&mean_iterations), "{mean_iterations}");
    assert_eq!(capped["iteration_cap"].as_u64(), Some(5));
    let (relaxed, _) = run(40);
    // More sweeps leave less slip on the markers, on average over the steps.
    let slip = |r: &serde_json::Value| r["mean_relative_slip"].as_f64().unwrap();
    assert!(slip(&relaxed) < slip(&capped), "{relaxed} vs {capped}");
    assert!(
        relaxed["converged"].as_u64().unwrap() >= converged,
        "{relaxed} vs {capped}"
    );
    eprintln!("cap 5: {capped}\ncap 40: {relaxed}");
}

#[test]
fn conjugate_gradients_from_the_last_step_bring_the_swimmer_to_its_slip_tolerance() {
    let gait = GaitParams::larva_default();
    let run = |method: ForcingMethod, marker_spacing: f64| {
        let mut config = coarse(Boundary::Periodic, [3.0, 3.0]);
        config.ib.method = method;
        config.ib.swimmer_marker_spacing = marker_spacing;
        config.ib.iterations = 30;
        let (_, solver) = swim(config, &gait, StartPose::default(), 0.25);
        solver.setup().unwrap()["forcing"].clone()
    };
    let solved = run(ForcingMethod::ConjugateGradient, 1.0);
    let fraction = solved["converged_fraction"].as_f64().unwrap();
    let mean = solved["mean_iterations"].as_f64().unwrap();
    let predicted = solved["mean_predicted_iterations"].as_f64().unwrap();
    eprintln!("conjugate gradients, markers one spacing apart: {solved}");
    assert!(fraction > 0.9, "{solved}");
    assert!(mean < 5.0 && predicted < 30.0, "{solved}");
    // The sweeps with the same markers and cap stop short of the tolerance in most steps.
    let swept = run(ForcingMethod::MultiDirect, 1.0);
    eprintln!("sweeps, same markers: {swept}");
    let slip = |r: &serde_json::Value| r["mean_relative_slip"].as_f64().unwrap();
    assert!(slip(&solved) < slip(&swept), "{solved} vs {swept}");
}

/// Half a cycle at 24 cells per L with f32 populations (shifted by the weights) stays on the f64 path to
/// rounding.
#[test]
fn f32_populations_swim_the_f64_path_to_their_rounding() {
    use wriggler_solver_ib_lbm::lattice::Storage;
    let wide = coarse(Boundary::Outflow, [3.0, 3.0]);
    let mut narrow = wide.clone();
    narrow.collision.populations = Storage::F32;
    // The default leaves its storage out of the configuration's serialised form (and so out of the hash
    // that keys the lake's cache); f32 is written.
    let text = |c: &IbLbmConfig| serde_json::to_string(c).unwrap();
    assert!(!text(&wide).contains("populations"));
    assert!(text(&narrow).contains(r#""populations":"f32""#));
    let gait = GaitParams::larva_default();
    let (a, _) = swim(wide, &gait, StartPose::default(), 0.5);
    let (b, solver) = swim(narrow, &gait, StartPose::default(), 0.5);
    let flow = solver.flow().unwrap();
    assert_eq!(flow.lattice.storage(), Storage::F32);
    let travel = (a.last().unwrap().x - a[0].x).hypot(a.last().unwrap().y - a[0].y);
    assert!(travel > 1e-5, "the body moved: {travel:e} m");
    let worst = (a.iter().zip(&b))
        .map(|(fa, fb)| (fa.x - fb.x).hypot(fa.y - fb.y))
        .fold(0.0, f64::max);
    // 3e-8 of the travel measured.
    assert!(worst < 1e-6 * travel, "paths apart by {worst:e} m");
}

#[test]
fn a_refined_patch_around_the_swimmer_swims_the_uniform_lattice_path() {
    let gait = GaitParams::larva_default();
    let cycles = 0.5;
    let uniform = coarse(Boundary::Outflow, [5.0, 4.0]);
    let mut refined = uniform.clone();
    refined.grid.refined_patch = Some([1.8, 1.4]);
    let (_, a) = swim(uniform, &gait, StartPose::default(), cycles);
    let (frames, b) = swim(refined, &gait, StartPose::default(), cycles);
    let (pa, pb) = (a.state().position, b.state().position);
    // Measured: 7.3536e-4 m uniform, 7.3666e-4 m refined (+0.18%), the end points 0.7% of the path apart.
    assert!(
        (pb.norm() / pa.norm() - 1.0).abs() < 0.01,
        "{pa} against {pb}"
    );
    assert!((pa - pb).norm() < 0.02 * pa.norm(), "{pa} against {pb}");
    let setup = b.setup().unwrap();
    assert_eq!(
        setup["coarse_lattice"]["nodes"],
        serde_json::json!([60, 48])
    );
    assert_eq!(setup["lattice"]["nodes"], serde_json::json!([45, 35]));
    // The patch followed the swimmer by whole coarse cells.
    let flow = b.flow().unwrap();
    let dx = flow.units.dx;
    let start = -0.5 * (flow.lattice.nx() - 1) as f64 * dx;
    let moved = (flow.origin.x - start) / (2.0 * dx);
    assert!(
        moved.abs() > 0.5 && (moved - moved.round()).abs() < 1e-9,
        "{moved}"
    );
    assert_eq!(frames.len(), 10);
    // The vorticity covers the whole domain at the coarse spacing and matches the uniform lattice's,
    // interpolated to the same points (the lattices' nodes are half a patch spacing apart).
    let (wa, wb) = (a.flow().unwrap().vorticity(1), flow.vorticity(1));
    assert_eq!((wb.width, wb.height), (60, 48));
    assert!((2.0 * wa.spacing - wb.spacing).abs() < 1e-12 * wb.spacing);
    let (mut difference, mut norm) = (0.0, 0.0);
    for j in 0..wb.height {
        for i in 0..wb.width {
            let at = |k: usize, axis: usize| {
                (wb.origin[axis] + k as f64 * wb.spacing - wa.origin[axis]) / wa.spacing
            };
            let (x, y) = (at(i, 0), at(j, 1));
            if x < 0.0 || y < 0.0 || x >= (wa.width - 1) as f64 || y >= (wa.height - 1) as f64 {
                continue;
            }
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let value = |x: usize, y: usize| f64::from(wa.data[y * wa.width + x]);
            let u = (1.0 - fy) * ((1.0 - fx) * value(x0, y0) + fx * value(x0 + 1, y0))
                + fy * ((1.0 - fx) * value(x0, y0 + 1) + fx * value(x0 + 1, y0 + 1));
            let v = f64::from(wb.data[j * wb.width + i]);
            difference += (u - v).powi(2);
            norm += u * u;
        }
    }
    // Measured 0.28: the coarse spacing's central differences flatten the peaks at the body (179 against
    // 231 1/s); the nearest samples, a quarter of a coarse spacing off, differ by 0.49.
    let relative = (difference / norm).sqrt();
    assert!(relative < 0.4, "{relative}");
}

/// `ib.interior_spacing` fills the body at that spacing: half the spacing, more than three times the interior
/// markers (the outline's stay); outside [0.5, 2] it is refused naming the field.
#[test]
fn the_interior_spacing_sets_how_densely_the_body_is_filled() {
    let gait = GaitParams::larva_default();
    let interior = |spacing: f64| {
        let mut config = coarse(Boundary::Outflow, [5.0, 4.0]);
        config.ib.interior_spacing = spacing;
        let mut solver = IbLbmSolver::new(config).unwrap();
        solver.reset(&gait, &StartPose::default()).unwrap();
        let setup = solver.setup().unwrap();
        let markers = &setup["markers"];
        (
            markers["interior"].as_u64().unwrap(),
            markers["outline"].as_u64().unwrap(),
        )
    };
    let (sparse, outline) = interior(2.0);
    let (dense, outline_dense) = interior(1.0);
    assert_eq!(outline, outline_dense);
    // Measured: 68 against 13 at 24 cells per body length (the thin tail rounds to whole markers).
    assert!(
        dense > 3 * sparse,
        "{dense} against {sparse} interior markers"
    );
    let mut config = coarse(Boundary::Outflow, [5.0, 4.0]);
    config.ib.interior_spacing = 0.3;
    let Err(err) = IbLbmSolver::new(config) else {
        panic!("an interior spacing of 0.3 was accepted");
    };
    assert!(err.to_string().contains("interior_spacing"), "{err}");
}
