//! A scene on a refined patch against the same scene on one lattice: DFG 2D-1 (Schaefer & Turek 1996, a
//! cylinder in a channel at Re 20) with the cylinder and its near wake at 16 cells per diameter and the rest
//! of the channel at 8, against the whole channel at 16; and a settling particle inside a patch that follows
//! it, against one lattice.

use wriggler_solver_ib_lbm::scene::{SceneConfig, run_scene};

/// DFG 2D-1 at `cells` per diameter for 8 s from the inlet's profile everywhere, on a refined patch if given.
fn dfg_2d_1(cells: u32, refined_patch: Option<serde_json::Value>) -> SceneConfig {
    let mut domain = serde_json::json!({
        "size": [2.2, 0.41],
        "cells_per_length": cells,
        "edges": {
            "west": {"inlet": {"profile": {"parabolic": {"max_speed": 0.3}}}},
            "east": "outlet",
            "south": "wall",
            "north": "wall",
        },
    });
    if let Some(patch) = refined_patch {
        domain["refined_patch"] = patch;
    }
    serde_json::from_value(serde_json::json!({
        "reference": {"length": 0.1, "velocity": 0.2},
        "fluid": {"viscosity": 1.0e-3, "density": 1.0},
        "domain": domain,
        "time": {"duration": 8.0, "max_lattice_speed": 0.05},
        "initial": "inlet",
        "bodies": [{"cylinder": {"id": "cylinder", "centre": [0.2, 0.2], "diameter": 0.1}}],
    }))
    .unwrap()
}

/// The cylinder's mean force [drag, lift] over the last reference time (0.5 s) of a run.
fn late_mean_force(config: &SceneConfig) -> ([f64; 2], wriggler_solver_ib_lbm::scene::SceneSetup) {
    let record = run_scene(config, &|| false, &|_, _| {}).unwrap();
    assert_eq!(record.setup.failure, None);
    let late: Vec<_> = record.samples.iter().filter(|s| s.time > 7.5).collect();
    let n = late.len() as f64;
    let mean = [0, 1].map(|k| late.iter().map(|s| s.force[k]).sum::<f64>() / n);
    (mean, record.setup)
}

/// Measured, over the last 0.5 s of 8 s at 16 cells per diameter: the drag on the patch 0.64% above the
/// uniform lattice's (C_D 5.941 against 5.903; the reference 5.58 is below both by the kernel's thickening
/// of the body, see the DFG 2D-1 rung), the lift 4.3% below (C_L 0.0181 against 0.0189, both large against
/// the reference 0.0106 at this resolution). The patch, 0.08-0.5 x 0.07-0.34 m, holds the cylinder and its
/// recirculation zone (about 0.08 m long at Re 20).
#[test]
fn a_refined_patch_around_the_cylinder_gives_the_uniform_lattices_forces() {
    let (uniform, uniform_setup) = late_mean_force(&dfg_2d_1(16, None));
    let patch = serde_json::json!({"from": [0.08, 0.07], "to": [0.5, 0.34]});
    let (refined, setup) = late_mean_force(&dfg_2d_1(16, Some(patch)));
    assert_eq!(uniform_setup.nodes, [352, 66]);
    assert_eq!(uniform_setup.coarse_nodes, None);
    // Coarse node k at (k + 1/2) 0.0125 m: the corners move to nodes 6 and 40 along x, 5 and 27 along y.
    assert_eq!(setup.coarse_nodes, Some([176, 33]));
    assert_eq!(setup.nodes, [69, 45]);
    let drag = refined[0] / uniform[0] - 1.0;
    assert!(
        drag.abs() < 0.015,
        "drag {} against {}",
        refined[0],
        uniform[0]
    );
    let lift = refined[1] / uniform[1] - 1.0;
    assert!(
        lift.abs() < 0.06,
        "lift {} against {}",
        refined[1],
        uniform[1]
    );
}

/// The settling cylinder of `pipelines/validation/settling-cylinder.yaml` (D = 1 mm, density ratio 1.03,
/// between walls 4 mm apart, Re 0.1) released at 12 mm, at 16 cells per diameter, tau 0.8 (1, as the
/// pipeline holds it, is refused on a refined patch), for 1.5 s, on a refined patch if given.
fn settling(refined_patch: Option<serde_json::Value>) -> SceneConfig {
    let mut domain = serde_json::json!({
        "size": [0.004, 0.016],
        "cells_per_length": 16,
        "edges": {"west": "wall", "east": "wall", "south": "wall", "north": "wall"},
    });
    if let Some(patch) = refined_patch {
        domain["refined_patch"] = patch;
    }
    serde_json::from_value(serde_json::json!({
        "reference": {"length": 0.001, "velocity": 0.001},
        "fluid": {"viscosity": 1.0e-5, "density": 1000.0, "gravity": [0.0, -9.81]},
        "domain": domain,
        "time": {"duration": 1.5, "tau": 0.8},
        "sample": {"interval": 0.005},
        "bodies": [{"cylinder": {
            "id": "particle", "centre": [0.002, 0.012], "diameter": 0.001,
            "motion": {"free": {"density": 1030.0}},
        }}],
    }))
    .unwrap()
}

/// The particle's mean velocity over the last 0.5 s and where it ended (m), or why the run failed.
fn terminal(config: &SceneConfig) -> Result<(f64, [f64; 2]), String> {
    let record = run_scene(config, &|| false, &|_, _| {}).unwrap();
    if let Some(failure) = record.setup.failure {
        return Err(failure);
    }
    let late: Vec<_> = record.samples.iter().filter(|s| s.time > 1.0).collect();
    let mean = late.iter().map(|s| s.velocity[1]).sum::<f64>() / late.len() as f64;
    Ok((mean, record.samples.last().unwrap().position))
}

/// Measured: the patch that follows the particle gives a terminal velocity within 0.03% of the uniform
/// lattice's (-0.91400 against -0.91426 mm/s; both 13% below Faxen's -1.0523 mm/s at this tau, see the
/// settling rung). The patch starts 2 mm tall around the particle, which falls 1.36 mm, past where the
/// patch started: a patch that stays where it started loses the particle's kernel supports past its edge,
/// which ends the run as failed.
#[test]
fn a_patch_that_follows_a_settling_particle_gives_the_uniform_lattices_terminal_velocity() {
    let (uniform, _) = terminal(&settling(None)).unwrap();
    let patch = serde_json::json!({"from": [0.0004, 0.011], "to": [0.0036, 0.013]});
    let mut following = patch.clone();
    following["follow"] = "particle".into();
    let (refined, end) = terminal(&settling(Some(following))).unwrap();
    assert!(end[1] < 0.0107, "the particle fell to {end:?}");
    let error = refined / uniform - 1.0;
    assert!(
        error.abs() < 0.005,
        "terminal velocity {refined} against {uniform}"
    );
    let fixed = terminal(&settling(Some(patch))).unwrap_err();
    assert!(fixed.contains("refined_patch.follow"), "{fixed}");
}
