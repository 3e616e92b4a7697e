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
fn a_nested_solvers_defaults_are_in_the_resolved_config_and_the_hash() {
    let dataset = root().join("pipelines/paper/dataset.yaml");
    let with = |overrides: &[&str]| {
        let options = LoadOptions {
            overrides: overrides.iter().map(|o| o.to_string()).collect(),
            ..LoadOptions::default()
        };
        load(&dataset, registry(), &options).unwrap().remove(0)
    };
    let plain = with(&[]);
    let step = plain.steps.iter().find(|s| s.id == "dataset").unwrap();
    // The file names only the grid and the recording of the IB-LBM inside the dataset step; the resolved
    // config holds every setting the solver will run with.
    let solver = &step.config["solver"]["config"];
    assert_eq!(solver["fluid"]["density"], serde_json::json!(1000.0));
    assert_eq!(solver["grid"]["cells_per_length"], serde_json::json!(128));
    assert_eq!(
        solver["grid"]["refined_patch"],
        serde_json::json!([1.6, 1.4])
    );
    assert!(solver["ib"]["iterations"].is_u64(), "{solver}");
    // Writing a nested default out changes nothing; changing it changes the run.
    let explicit = with(&["dataset.solver.config.fluid.density=1000.0"]);
    let changed = with(&["dataset.solver.config.fluid.density=1001.0"]);
    assert_eq!(plain.config_hash, explicit.config_hash);
    assert_ne!(plain.config_hash, changed.config_hash);
}

/// One `*` override reaches every nested solver's grid of a pipeline (the dataset's and each optimiser's
/// CFD), in the resolved config; one that matches nothing, or sweeps, is refused naming the override.
#[test]
fn a_wildcard_override_sets_every_match_and_refuses_none_or_a_sweep() {
    let study = root().join("pipelines/paper/multi-fidelity.yaml");
    let load_with = |overrides: &[&str]| {
        let options = LoadOptions {
            overrides: overrides.iter().map(|o| o.to_string()).collect(),
            ..LoadOptions::default()
        };
        load(&study, registry(), &options)
    };
    let run = load_with(&["seed=0", "steps.*.config.*.config.grid.cells_per_length=96"])
        .unwrap()
        .remove(0);
    let mut grids = Vec::new();
    for step in &run.steps {
        for (key, nested) in step.config.as_object().into_iter().flatten() {
            if let Some(cells) = nested.pointer("/config/grid/cells_per_length") {
                grids.push(format!("{}.{key}", step.id));
                assert_eq!(cells, &serde_json::json!(96), "{}.{key}", step.id);
            }
        }
    }
    for expected in [
        "dataset.solver",
        "cmaes-clone.verify",
        "trust-region.truth",
        "cmaes-cfd.solver",
    ] {
        assert!(grids.contains(&expected.to_string()), "{grids:?}");
    }
    let none = load_with(&["seed=0", "steps.*.config.nothing.here=1"])
        .unwrap_err()
        .to_string();
    assert!(
        none.contains("steps.*.config.nothing.here") && none.contains("matches no value"),
        "{none}"
    );
    let sweep = load_with(&["seed=0", "steps.*.config.cycles=2,3"])
        .unwrap_err()
        .to_string();
    assert!(sweep.contains("takes one value"), "{sweep}");
}

#[test]
fn an_override_pins_or_replaces_a_sweep_axis_of_the_file() {
    let study = root().join("pipelines/paper/clone-depth.yaml");
    let pinned = load(
        &study,
        registry(),
        &LoadOptions {
            overrides: vec!["steps.lstm.config.layers=3".into()],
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
            overrides: vec!["lstm.layers=2,4".into()],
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
    let err = refused(
        "pipelines/quickstart.yaml",
        &["sim.solver.fluid.viscosity=1e-12"],
    );
    assert!(err.contains("steps.sim.config.solver.grid"), "{err}");
    assert!(err.contains("is below"), "{err}");
    assert!(err.contains("solver.grid.cells_per_length"), "{err}");
    // A solver inside an optimiser is checked against the optimiser's start gait.
    let err = refused(
        "pipelines/examples/trust-region-quick.yaml",
        &["gait.omega=1e308"],
    );
    assert!(
        err.contains("steps.search.config.truth.config.grid"),
        "{err}"
    );
    // The gait known only once a step has run (an optimiser's result) is checked when it runs: the
    // resolution check after the loop is not refused here, only the loop's own CFD.
    assert!(!err.contains("steps.resolutions"), "{err}");
}

/// A small seeded generator (splitmix64), so that a failing case is reproduced by its seed.
struct Cases(u64);

impl Cases {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn pick<'a>(&mut self, items: &[&'a str]) -> &'a str {
        items[self.below(items.len())]
    }
}

/// Values that have broken YAML loaders, typed-config decoders or override parsers somewhere.
const TOKENS: &[&str] = &[
    "-1",
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    ".nan",
    ".inf",
    "-.inf",
    "~",
    "null",
    "[]",
    "{}",
    "[1, 2",
    "{a: 1",
    "\"x\"",
    "'",
    "\"",
    "yes",
    "1_000",
    "0x10",
    "18446744073709551616",
    "ü名",
    "\t",
    ":",
    "- a",
    "&a",
    "*a",
    "*undefined",
    "!!binary aGk=",
    "? x",
    "range(1,3",
    "range(0, 3)",
    "range(0, 100000000000)",
    "gait.gait",
    "solver/ib-lbm",
    "optimiser/nope",
    "a,b,c",
    "[[[]]]",
    "<<: *a",
    "include: nope.yaml",
    "''",
    "--- x",
    "...",
    "%YAML 1.2",
    "@",
    "`",
    "|",
    ">",
];

/// Override texts: real paths, misspelt paths, indices, sweeps, and broken syntax.
const OVERRIDE_PATHS: &[&str] = &[
    "seed",
    "name",
    "gait.omega",
    "gait.amplitude[2]",
    "gait.amplitude[99]",
    "sim.cycles",
    "steps.sim.config.cycles",
    "simm.x",
    "sim.solver.grid.cells_per_length",
    "sweep.seed",
    "a[",
    "a]",
    "[0]",
    "..",
    "",
    "steps",
    "steps.gait.uses",
    "sim.nope.deeper",
];

/// `text` with one random change: a value replaced, a line deleted, doubled, swapped or re-indented, a token
/// inserted, or the file cut short. Returns the text and, for a value replaced by `.nan`, its 1-based line.
fn mutate(text: &str, cases: &mut Cases) -> (String, Option<usize>) {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        lines.push(String::new());
    }
    let at = cases.below(lines.len());
    let mut nan_line = None;
    match cases.below(7) {
        0 => {
            let token = cases.pick(TOKENS);
            let line = &lines[at];
            if let Some(colon) = line.find(": ") {
                let value = line[colon + 2..].trim_start();
                let key = line[..colon].trim_start();
                let plain_key = !key.is_empty()
                    && !key.starts_with('#')
                    && !key.starts_with("- ")
                    && key
                        .chars()
                        .all(|c| c.is_alphanumeric() || c == '_' || c == '-');
                if token == ".nan"
                    && plain_key
                    && !value.starts_with('#')
                    && !value.starts_with('|')
                    && !value.starts_with('>')
                    && !value.starts_with('&')
                    && !value.starts_with('*')
                    && !value.is_empty()
                {
                    nan_line = Some(at + 1);
                }
                lines[at] = format!("{}: {token}", &line[..colon]);
            }
        }
        1 => {
            lines.remove(at);
        }
        2 => {
            let copy = lines[at].clone();
            lines.insert(at, copy);
        }
        3 => {
            let other = cases.below(lines.len());
            lines.swap(at, other);
        }
        4 => {
            let line = &lines[at];
            lines[at] = if cases.below(2) == 0 {
                format!("  {line}")
            } else {
                line.strip_prefix("  ").unwrap_or(line).to_string()
            };
        }
        5 => {
            let line = &lines[at];
            let cut = line
                .char_indices()
                .map(|(i, _)| i)
                .nth(cases.below(line.chars().count() + 1))
                .unwrap_or(line.len());
            lines[at] = format!("{}{}{}", &line[..cut], cases.pick(TOKENS), &line[cut..]);
        }
        _ => lines.truncate(at),
    }
    (lines.join("\n") + "\n", nan_line)
}

#[test]
fn random_changes_to_every_pipeline_and_random_overrides_never_panic_and_every_error_names_its_place()
 {
    // WRIGGLER_FUZZ_CASES raises the count for a longer campaign; WRIGGLER_FUZZ_SEED replays one.
    let count: usize = std::env::var("WRIGGLER_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    let seed: u64 = std::env::var("WRIGGLER_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20261218);
    // The pipelines are changed in a copy of their folders, so that includes resolve as in the repository;
    // committed datasets are named relative to the repository root, where the README runs pipelines.
    std::env::set_current_dir(root()).unwrap();
    let copy = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for folder in ["pipelines", "tests/fixtures"] {
        yaml_files(&root().join(folder), &mut files);
    }
    let sources: Vec<(PathBuf, String)> = files
        .iter()
        .map(|f| {
            let rel = f.strip_prefix(root()).unwrap().to_path_buf();
            let to = copy.path().join(&rel);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            let text = std::fs::read_to_string(f).unwrap();
            std::fs::write(&to, &text).unwrap();
            (to, text)
        })
        .collect();
    // Where the file was valid before the change, a `.nan` put in must be the error, at its line.
    let valid: Vec<bool> = sources
        .iter()
        .map(|(f, _)| {
            let options = LoadOptions {
                multirun: true,
                ..LoadOptions::default()
            };
            load(f, registry(), &options).is_ok()
        })
        .collect();
    let mut cases = Cases(seed);
    let (mut refused, mut accepted) = (0usize, 0usize);
    for case in 0..count {
        let pick = cases.below(sources.len());
        let (file, original) = &sources[pick];
        let (text, nan_line) = mutate(original, &mut cases);
        let nan_line = nan_line.filter(|_| valid[pick]);
        let mutated = file.with_file_name(format!(
            ".fuzz-{}",
            file.file_name().unwrap().to_string_lossy()
        ));
        std::fs::write(&mutated, &text).unwrap();
        let overrides: Vec<String> = (0..cases.below(3))
            .map(|_| {
                if cases.below(4) == 0 {
                    // Raw characters of the override syntax in any order.
                    let n = cases.below(14);
                    (0..n)
                        .map(|_| {
                            cases.pick(&[
                                "=", ",", "(", ")", "[", "]", "{", "}", ".", ":", "'", "\"", " ",
                                "a", "1", "-", "é",
                            ])
                        })
                        .collect()
                } else {
                    format!("{}={}", cases.pick(OVERRIDE_PATHS), cases.pick(TOKENS))
                }
            })
            .collect();
        let options = LoadOptions {
            overrides: overrides.clone(),
            multirun: cases.below(2) == 0,
            ..LoadOptions::default()
        };
        let what = || {
            format!(
                "case {case} (seed {seed}): {} with {overrides:?}:\n{text}",
                file.display()
            )
        };
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            load(&mutated, registry(), &options)
        }))
        .unwrap_or_else(|_| panic!("load panicked on {}", what()));
        match outcome {
            Ok(_) => {
                accepted += 1;
                assert!(
                    nan_line.is_none(),
                    "a .nan value was accepted in {}",
                    what()
                );
            }
            Err(PipelineError::Invalid(diagnostics)) => {
                refused += 1;
                assert!(!diagnostics.is_empty(), "no diagnostics for {}", what());
                for d in &diagnostics {
                    assert!(
                        !d.message.trim().is_empty(),
                        "an empty message for {}",
                        what()
                    );
                    match &d.origin {
                        wriggler_pipeline::Origin::File { line, column, .. } => {
                            assert!(*line >= 1 && *column >= 1, "{d} for {}", what());
                        }
                        wriggler_pipeline::Origin::Override(o) => {
                            assert!(
                                overrides.contains(o),
                                "{d} names no override given, for {}",
                                what()
                            );
                        }
                        wriggler_pipeline::Origin::Whole(_) => {}
                    }
                }
                if let Some(line) = nan_line {
                    assert!(
                        diagnostics.iter().any(|d| matches!(&d.origin,
                            wriggler_pipeline::Origin::File { path, line: l, .. }
                                if path == &mutated && *l == line)),
                        "the .nan at line {line} is not named: {diagnostics:?} for {}",
                        what()
                    );
                }
            }
            Err(other) => panic!("{other} (not a diagnostic) for {}", what()),
        }
    }
    eprintln!("{count} cases from seed {seed}: {refused} refused, {accepted} accepted");
    // Most random changes break a pipeline; some (a doubled comment line) do not: both kinds were tried.
    assert!(
        refused > count / 4 && accepted > 0,
        "{refused} refused, {accepted} accepted"
    );
}
