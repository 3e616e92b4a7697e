//! Scenes run as pipelines: the unsteady vortex-shedding and the settling-cylinder rungs of the validation
//! ladder at coarse resolution, their coefficients read back from the lake, and the scene's bad inputs refused
//! with the field named before any time step.

use std::path::Path;
use wriggler_lake::Lake;
use wriggler_lake::query::{f64_column, sql};
use wriggler_pipeline::{LoadOptions, PipelineError, load};
use wriggler_tests::{registry, repo, run_pipeline};

fn coefficient(lake: &Lake, quantity: &str) -> f64 {
    let df = sql(
        lake,
        &format!("SELECT value FROM force_coefficients WHERE quantity = '{quantity}'"),
    )
    .unwrap();
    assert_eq!(df.height(), 1, "{quantity}: {df}");
    f64_column(&df, "value").unwrap()[0].unwrap()
}

/// DFG 2D-2 at D = 16 cells (352 x 66 nodes), 6 s from the impulsive start, coefficients over the last 2 s.
/// Measured: St 0.2984 (reference 0.3, -0.5%), C_L,max 0.753 (-25%: the coarse IB cylinder sheds weakly;
/// 0.974 at D = 36), C_D,max 3.35 (+3.7%: the kernel makes the body act larger, as in DFG 2D-1). The bands are
/// those values give or take what a change of rounding or forcing tolerance moves them, not the references.
#[test]
fn vortex_shedding_at_coarse_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let lake = Lake::open(dir.path()).unwrap();
    run_pipeline(
        &lake,
        "pipelines/validation/vortex-shedding.yaml",
        &[
            "steps.flow.config.domain.cells_per_length=16",
            "steps.flow.config.time.duration=6",
            "steps.coefficients.config.transient=40",
        ],
    )
    .unwrap();
    let st = coefficient(&lake, "strouhal");
    assert!((st / 0.3 - 1.0).abs() < 0.01, "St {st}");
    let lift = coefficient(&lake, "max_lift_coefficient");
    assert!((0.70..=0.82).contains(&lift), "C_L,max {lift}");
    let drag = coefficient(&lake, "max_drag_coefficient");
    assert!((3.28..=3.45).contains(&drag), "C_D,max {drag}");
    // The mean lift of a symmetric wake is small against its swing.
    assert!(coefficient(&lake, "mean_lift_coefficient").abs() < 0.05 * lift);
    let within = sql(
        &lake,
        "SELECT quantity FROM force_coefficients WHERE within",
    )
    .unwrap();
    assert_eq!(
        within.height(),
        1,
        "only St lies in its 1996 interval: {within}"
    );
    // Every sample of the one body is in the lake: the interval 0.02 D / U rounds to 6 steps of 3.125e-4 s.
    let samples = sql(&lake, "SELECT count(*) AS n FROM body_forces").unwrap();
    assert_eq!(f64_column(&samples, "n").unwrap()[0], Some(3200.0));
}

/// The free cylinder at 8 cells per diameter settles at -8.0e-4 m/s against Faxen's -1.0523e-3 (measured
/// -22%; -12.5% at 16 cells, as the kernel widens the body by about a lattice spacing); the band is that
/// value's, and the direction and the steadiness are checked exactly.
#[test]
fn settling_cylinder_reaches_a_terminal_velocity() {
    let dir = tempfile::tempdir().unwrap();
    let lake = Lake::open(dir.path()).unwrap();
    run_pipeline(
        &lake,
        "pipelines/validation/settling-cylinder.yaml",
        &["steps.fall.config.domain.cells_per_length=8"],
    )
    .unwrap();
    let v = coefficient(&lake, "mean_velocity_y");
    let error = v / -1.0523e-3 - 1.0;
    assert!((-0.30..=-0.15).contains(&error), "v {v} ({error:+.3})");
    assert!(coefficient(&lake, "mean_velocity_x").abs() < 1e-3 * v.abs());
    // Terminal: over the window the speed does not change by more than 1%.
    let re_max = coefficient(&lake, "max_reynolds");
    let re_mean = coefficient(&lake, "mean_reynolds");
    assert!(re_max / re_mean - 1.0 < 0.01, "{re_max} vs {re_mean}");
}

/// A scene that fails part way (Re 100 at D = 10 cells: tau 0.515, the flow runs away after 0.34 s) keeps
/// what it recorded up to then, marked failed with the reason.
#[test]
fn a_failing_scene_keeps_its_samples_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let lake = Lake::open(dir.path()).unwrap();
    let (_, error) = run_pipeline(
        &lake,
        "pipelines/validation/vortex-shedding.yaml",
        &["steps.flow.config.domain.cells_per_length=10"],
    )
    .unwrap_err();
    assert!(
        error.contains("scene failed: ") && error.contains("runaway flow"),
        "{error}"
    );
    let bodies = sql(&lake, "SELECT status, error FROM scene_bodies").unwrap();
    assert_eq!(
        wriggler_lake::query::str_column(&bodies, "status").unwrap(),
        vec![Some("failed".to_string())]
    );
    let last = sql(
        &lake,
        "SELECT count(*) AS n, max(time) AS t FROM body_forces",
    )
    .unwrap();
    let n = f64_column(&last, "n").unwrap()[0].unwrap();
    let t = f64_column(&last, "t").unwrap()[0].unwrap();
    assert!(n > 100.0 && t > 0.3 && t < 0.4, "{n} samples up to {t} s");
}

fn refused(file: &str, overrides: &[&str]) -> String {
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        multirun: false,
        ..LoadOptions::default()
    };
    match load(Path::new(&repo(file)), registry(), &options) {
        Err(err @ PipelineError::Invalid(_)) => err.to_string(),
        Err(other) => panic!("expected an invalid pipeline, got {other}"),
        Ok(_) => panic!("{overrides:?} was accepted"),
    }
}

#[test]
fn bad_scenes_are_refused_naming_the_field() {
    const SHEDDING: &str = "pipelines/validation/vortex-shedding.yaml";
    const SETTLING: &str = "pipelines/validation/settling-cylinder.yaml";
    let cases: [(&str, &[&str], &[&str]); 14] = [
        (
            SHEDDING,
            &["steps.flow.config.domain.edges.east=periodic"],
            &[
                "domain.edges.west",
                "the east edge is periodic",
                "not an inlet",
            ],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.bodies=[{cylinder: {centre: [0.2, 0.2], diameter: 0.1}}, {cylinder: {centre: [0.25, 0.2], diameter: 0.1}}]",
            ],
            &["bodies[1].cylinder.centre", "overlaps bodies[0]"],
        ),
        (
            SHEDDING,
            &["steps.flow.config.bodies=[{cylinder: {centre: [0.2, 0.38], diameter: 0.1}}]"],
            &["bodies[0].cylinder.centre", "outside the domain"],
        ),
        (
            SETTLING,
            &[
                "steps.fall.config.bodies=[{cylinder: {centre: [0.002, 0.008], diameter: 0.001, motion: {free: {}}}}]",
            ],
            &["density"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.perturbation={amplitude: 0.01}",
                "steps.flow.config.time.steady={tolerance: 1.0e-5}",
            ],
            &["perturbation", "steady"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.bodies=[]",
                "steps.flow.config.time.steady={tolerance: 1.0e-5}",
            ],
            &["time.steady", "no body"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.domain.edges.west={inlet: {profile: {parabolic: {max_speed: 1.5}}, ramp: 1.0}}",
            ],
            &["initial", "ramps up"],
        ),
        (
            SHEDDING,
            &["steps.flow.config.time.max_lattice_speed=0.004"],
            &["domain.cells_per_length", "tau = 0.50240", "below 0.503"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.bodies=[{cylinder: {id: a, centre: [0.2, 0.2], diameter: 0.1}}, {cylinder: {id: a, centre: [0.6, 0.2], diameter: 0.1}}]",
            ],
            &["bodies[1].cylinder.id", "`a` is the id of bodies[0] too"],
        ),
        (
            SHEDDING,
            &["steps.flow.config.domain.refined_patch={from: [0.01, 0.07], to: [0.6, 0.34]}"],
            &[
                "domain.refined_patch",
                "along x",
                "two coarse cells",
                "inside the domain",
            ],
        ),
        (
            SHEDDING,
            &["steps.flow.config.domain.refined_patch={from: [0.1, 0.1], to: [0.11, 0.3]}"],
            &[
                "domain.refined_patch",
                "at least two coarse cells",
                "along x",
            ],
        ),
        (
            SHEDDING,
            &["steps.flow.config.domain.refined_patch={from: [0.3, 0.07], to: [0.6, 0.34]}"],
            &["bodies[0].cylinder.centre", "outside the refined patch"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.domain.refined_patch={from: [0.08, 0.07], to: [0.6, 0.34]}",
                "steps.flow.config.time.max_lattice_speed=0.008",
            ],
            &["domain.refined_patch", "coarse lattice", "below 0.503"],
        ),
        (
            SHEDDING,
            &[
                "steps.flow.config.domain.refined_patch={from: [0.08, 0.07], to: [0.6, 0.34], follow: particle}",
            ],
            &[
                "domain.refined_patch.follow",
                "`particle` is not the id of a body",
                "(the bodies: `cylinder`)",
            ],
        ),
    ];
    for (file, overrides, needles) in cases {
        let msg = refused(file, overrides);
        for needle in needles {
            assert!(
                msg.contains(needle),
                "{overrides:?}: `{needle}` not in: {msg}"
            );
        }
    }
}

/// Two swimmers in one scene, each with its own gait: the larva gait and its mirror image, placed mirror
/// images of each other about the box's middle line, swim mirrored paths (to 1e-9 body lengths over a
/// quarter cycle at 24 cells per body length).
#[test]
fn two_swimmers_with_mirrored_gaits_swim_mirrored_paths() {
    let dir = tempfile::tempdir().unwrap();
    let lake = Lake::open(dir.path()).unwrap();
    run_pipeline(
        &lake,
        "pipelines/examples/two-swimmers.yaml",
        &[
            "steps.pair.config.domain.cells_per_length=24",
            "steps.pair.config.time.duration=0.05",
            "steps.pair.config.sample.interval=0.01",
        ],
    )
    .unwrap();
    let path = |body: &str| {
        let df = sql(
            &lake,
            &format!("SELECT x, y, heading FROM body_forces WHERE body = '{body}' ORDER BY sample"),
        )
        .unwrap();
        let column = |name: &str| -> Vec<f64> {
            f64_column(&df, name)
                .unwrap()
                .into_iter()
                .map(Option::unwrap)
                .collect()
        };
        (column("x"), column("y"), column("heading"))
    };
    let (upper, lower) = (path("upper"), path("lower"));
    let (length, middle) = (0.007, 0.028);
    assert!(upper.0.len() > 10, "{} samples", upper.0.len());
    let moved =
        (upper.0[upper.0.len() - 1] - 0.028).abs() + (upper.1[upper.1.len() - 1] - 0.0322).abs();
    assert!(moved > 1e-4 * length, "the swimmers move");
    for k in 0..upper.0.len() {
        assert!(
            (upper.0[k] - lower.0[k]).abs() < 1e-9 * length,
            "x at sample {k}"
        );
        assert!(
            ((upper.1[k] - middle) + (lower.1[k] - middle)).abs() < 1e-9 * length,
            "y at sample {k}"
        );
        assert!(
            (upper.2[k] + lower.2[k]).abs() < 1e-9,
            "heading at sample {k}"
        );
    }
    // Each swimmer is also a rollout, as a `solver/ib-lbm` one: t = 0 and every sample as a frame with its
    // outline and the force on each of its 400 points, the net force the sample's mean in `body_forces`.
    let rollouts = sql(
        &lake,
        "SELECT rollout_id, status, frames, mcap, solver_setup FROM rollouts WHERE solver = 'solver/ib-lbm-scene'",
    )
    .unwrap();
    assert_eq!(rollouts.height(), 2, "{rollouts}");
    let texts = |name: &str| wriggler_lake::query::str_column(&rollouts, name).unwrap();
    let (status, mcap, setup) = (texts("status"), texts("mcap"), texts("solver_setup"));
    assert!(
        status.iter().all(|s| s.as_deref() == Some("complete")),
        "{status:?}"
    );
    let upper_row = setup
        .iter()
        .position(|s| s.as_deref().unwrap().contains(r#""body":"upper""#))
        .expect("the upper swimmer's rollout names its body");
    let mcap_path = lake.root().join(mcap[upper_row].as_deref().unwrap());
    let (frames, _) = wriggler_lake::mcap_rec::reader::read_frames(&mcap_path).unwrap();
    assert_eq!(frames.len(), upper.0.len() + 1);
    let forces = sql(
        &lake,
        "SELECT fx, fy FROM body_forces WHERE body = 'upper' ORDER BY sample",
    )
    .unwrap();
    let fx = f64_column(&forces, "fx").unwrap();
    for (k, frame) in frames.iter().enumerate().skip(1) {
        assert_eq!(frame.outline.len(), 400);
        assert_eq!(frame.forces.len(), 400);
        assert!(frame.forces.iter().flatten().all(|f| f.is_finite()));
        assert!((frame.x - upper.0[k - 1]).abs() < 1e-15, "frame {k}");
        assert_eq!(frame.net_force[0], fx[k - 1].unwrap(), "frame {k}");
    }
    assert!(
        frames[1..]
            .iter()
            .any(|f| f.forces.iter().any(|p| p[0] != 0.0)),
        "the outline points carry force"
    );
}
