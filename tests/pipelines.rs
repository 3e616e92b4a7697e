//! Every pipeline under `pipelines/` is valid; every `tests/fixtures/invalid-*.yaml` is rejected with a
//! message naming the file, the line and column, and the problem.

use std::path::{Path, PathBuf};
use wriggler_pipeline::{LoadOptions, PipelineError, load};
use wriggler_tests::registry;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn yaml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            yaml_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "yaml" || e == "yml") {
            out.push(path);
        }
    }
}

#[test]
fn every_pipeline_in_the_repository_is_valid() {
    // Pipelines name the committed datasets and checkpoints relative to the repository, where the README
    // runs them; the other tests here use absolute paths.
    std::env::set_current_dir(root()).unwrap();
    let mut files = Vec::new();
    yaml_files(&root().join("pipelines"), &mut files);
    assert!(!files.is_empty());
    for file in files {
        let runs = load(
            &file,
            registry(),
            &LoadOptions {
                overrides: vec![],
                multirun: true,
                ..LoadOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert!(!runs.is_empty());
    }
}

fn invalid(name: &str, overrides: &[&str]) -> String {
    let file = root().join("tests/fixtures").join(name);
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        multirun: false,
        ..LoadOptions::default()
    };
    match load(&file, registry(), &options) {
        Err(err @ PipelineError::Invalid(_)) => err.to_string(),
        Err(other) => panic!("{name}: expected an invalid-pipeline error, got {other}"),
        Ok(_) => panic!("{name} was accepted"),
    }
}

#[test]
fn unknown_plugin_suggests_the_nearest_name() {
    let msg = invalid("invalid-unknown-plugin.yaml", &[]);
    assert!(msg.contains("invalid-unknown-plugin.yaml:3:11"), "{msg}");
    assert!(
        msg.contains("unknown plugin `solver/kinematc`; did you mean `solver/kinematic`?"),
        "{msg}"
    );
}

#[test]
fn unknown_field_points_at_its_key() {
    let msg = invalid("invalid-unknown-field.yaml", &[]);
    assert!(msg.contains("invalid-unknown-field.yaml:6:7"), "{msg}");
    assert!(msg.contains("unknown field `cyclez`"), "{msg}");
}

#[test]
fn wrong_type_points_at_the_value() {
    let msg = invalid("invalid-wrong-type.yaml", &[]);
    assert!(msg.contains("invalid-wrong-type.yaml:6:26"), "{msg}");
    assert!(
        msg.contains("steps.sim.config.solver.steps_per_cycle"),
        "{msg}"
    );
}

#[test]
fn dangling_reference_is_reported_with_a_suggestion() {
    let msg = invalid("invalid-dangling-reference.yaml", &[]);
    assert!(msg.contains(":7:13"), "{msg}");
    assert!(
        msg.contains("no step `gaitt`; did you mean `gait`?"),
        "{msg}"
    );
}

#[test]
fn cycles_are_reported() {
    let msg = invalid("invalid-cycle.yaml", &[]);
    assert!(msg.contains("cycle"), "{msg}");
    // c takes a gait from a's report: a type mismatch is reported as well, all at once.
    assert!(
        msg.contains("input `gait` takes a gait, but `a.report` is a report")
            || msg.contains("has no input"),
        "{msg}"
    );
}

#[test]
fn missing_required_input_is_reported() {
    let msg = invalid("invalid-missing-input.yaml", &[]);
    assert!(msg.contains("required input `rollouts`"), "{msg}");
    assert!(msg.contains("invalid-missing-input.yaml:2:3"), "{msg}");
}

#[test]
fn malformed_yaml_is_reported_with_its_place() {
    let msg = invalid("invalid-malformed.yaml", &[]);
    assert!(msg.contains("invalid-malformed.yaml:4:"), "{msg}");
    assert!(msg.contains("malformed YAML"), "{msg}");
}

#[test]
fn out_of_range_values_are_reported() {
    let msg = invalid("invalid-range.yaml", &[]);
    assert!(msg.contains("steps.sim.config.cycles"), "{msg}");
    assert!(msg.contains("must be in (0, 10000]"), "{msg}");
}

#[test]
fn unknown_top_level_key_is_reported() {
    let msg = invalid("invalid-top-level.yaml", &[]);
    assert!(msg.contains("unknown field `stepz`"), "{msg}");
    assert!(msg.contains(":1:1"), "{msg}");
}

#[test]
fn bad_override_names_the_override() {
    let vacuum = root().join("pipelines/examples/vacuum.yaml");
    let options = LoadOptions {
        overrides: vec!["sim.cyclez=3".into()],
        multirun: false,
        ..LoadOptions::default()
    };
    let msg = load(&vacuum, registry(), &options).unwrap_err().to_string();
    assert!(msg.contains("override `-s sim.cyclez=3`"), "{msg}");
    assert!(msg.contains("unknown field `cyclez`"), "{msg}");
}

#[test]
fn a_sweep_needs_multirun_and_expands_to_the_product() {
    let vacuum = root().join("pipelines/examples/vacuum.yaml");
    let sweep = vec![
        "sim.cycles=1,2,3".to_string(),
        "gait.omega=range(20,40,10)".to_string(),
    ];
    let err = load(
        &vacuum,
        registry(),
        &LoadOptions {
            overrides: sweep.clone(),
            multirun: false,
            ..LoadOptions::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("expands to 6 runs"), "{err}");
    let runs = load(
        &vacuum,
        registry(),
        &LoadOptions {
            overrides: sweep,
            multirun: true,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(runs.len(), 6);
    let ids: std::collections::BTreeSet<_> = runs.iter().map(|r| r.run_id.clone()).collect();
    assert_eq!(ids.len(), 6, "each combination is its own run");
    assert_eq!(runs[1].assignments[0].1, serde_json::json!(1));
    assert_eq!(runs[1].assignments[1].1, serde_json::json!(30));
}

#[test]
fn identical_configs_hash_identically_and_defaults_count() {
    let vacuum = root().join("pipelines/examples/vacuum.yaml");
    let a = load(&vacuum, registry(), &LoadOptions::default()).unwrap();
    // Setting a value to its default changes nothing: the hash is over the defaulted config.
    let b = load(
        &vacuum,
        registry(),
        &LoadOptions {
            overrides: vec!["sim.solver.body.segments=12".into()],
            multirun: false,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    let c = load(
        &vacuum,
        registry(),
        &LoadOptions {
            overrides: vec!["sim.solver.body.segments=10".into()],
            multirun: false,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(a[0].config_hash, b[0].config_hash);
    assert_ne!(a[0].config_hash, c[0].config_hash);
}

#[test]
fn an_override_pins_or_replaces_a_sweep_axis_of_the_file() {
    let study = root().join("pipelines/validation/swimmer-convergence.yaml");
    let pinned = load(
        &study,
        registry(),
        &LoadOptions {
            overrides: vec!["steps.sim.config.solver.grid.cells_per_length=128".into()],
            multirun: false,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(pinned.len(), 1);
    let resweep = load(
        &study,
        registry(),
        &LoadOptions {
            overrides: vec!["sim.solver.grid.cells_per_length=64,128".into()],
            multirun: true,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(resweep.len(), 2);
}

/// Run ids keep the pipeline's name in file-system form, but two names that differ only where that form
/// replaces characters by `-` (unicode, spaces) still make two runs; a name too long for a run folder is
/// refused by name before anything runs.
#[test]
fn names_are_never_mangled_into_one_run_and_overlong_names_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let run_of = |name: &str| {
        let file = tmp.path().join("p.yaml");
        std::fs::write(
            &file,
            format!("name: \"{name}\"\nsteps:\n  gait:\n    uses: gait/parametric\n"),
        )
        .unwrap();
        load(&file, registry(), &LoadOptions::default()).map(|mut runs| runs.remove(0))
    };
    let cafe = run_of("café").unwrap();
    let caf = run_of("caf!").unwrap();
    assert!(cafe.run_id.starts_with("caf--"), "{}", cafe.run_id);
    assert!(caf.run_id.starts_with("caf--"), "{}", caf.run_id);
    assert_ne!(cafe.run_id, caf.run_id);

    let long = "x".repeat(243);
    let e = run_of(&long).unwrap_err().to_string();
    assert!(
        e.contains("p.yaml:1:") && e.contains("243 bytes long") && e.contains("at most 200"),
        "{e}"
    );
}

/// A gait is checked once, by the swimmer's validation, and its issue points at the field in the file.
#[test]
fn a_bad_gait_parameter_is_reported_at_its_field() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("g.yaml");
    std::fs::write(
        &file,
        "steps:\n  gait:\n    uses: gait/parametric\n    config:\n      omega: 0\n",
    )
    .unwrap();
    let e = load(&file, registry(), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("g.yaml:5:14")
            && e.contains("steps.gait.config.omega")
            && e.contains("non-zero"),
        "{e}"
    );
}

/// The error `load` gives for the committed pipeline `file` with `overrides`.
fn refused(file: &str, overrides: &[&str]) -> String {
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        ..LoadOptions::default()
    };
    match load(&root().join(file), registry(), &options) {
        Err(err @ PipelineError::Invalid(_)) => err.to_string(),
        Err(other) => panic!("{file}: expected an invalid-pipeline error, got {other}"),
        Ok(_) => panic!("{file} with {overrides:?} was accepted"),
    }
}

#[test]
fn a_lattice_that_cannot_run_the_gait_is_refused_when_the_pipeline_is_read() {
    // A gait so fast that no time step keeps the lattice stable: the gait is valid on its own, the CFD step
    // that would run it is refused at its grid, before anything runs (it used to fail at t = 0).
    let err = refused("pipelines/quickstart.yaml", &["gait.omega=1e308"]);
    assert!(err.contains("steps.sim.config.solver.grid"), "{err}");
    assert!(err.contains("quickstart.yaml:"), "{err}");
    assert!(err.contains("omega 1.0000e308 rad/s"), "{err}");
    assert!(err.contains("tau = 0.50000 is below"), "{err}");
    // Too little viscosity for the grid: tau below its stable bound, with the settings to change.
    let err = refused("pipelines/quickstart.yaml", &["sim.solver.fluid.viscosity=1e-12"]);
    assert!(err.contains("steps.sim.config.solver.grid"), "{err}");
    assert!(err.contains("is below"), "{err}");
    assert!(err.contains("solver.grid.cells_per_length"), "{err}");
    // A solver inside an optimiser is checked against the optimiser's start gait.
    let err = refused(
        "pipelines/examples/trust-region-quick.yaml",
        &["gait.omega=1e308"],
    );
    assert!(err.contains("steps.search.config.truth.config.grid"), "{err}");
    // The gait known only once a step has run (an optimiser's result) is checked when it runs: the
    // resolution check after the loop is not refused here, only the loop's own CFD.
    assert!(!err.contains("steps.resolutions"), "{err}");
}
