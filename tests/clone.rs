//! The CFD clone end to end through pipelines: a model trained on the committed dataset, its rows in the
//! `training` and `models` tables, and `solver/surrogate` driven by it writing a rollout like any solver.

use std::path::Path;
use wriggler_lake::Lake;
use wriggler_lake::query::sql;
use wriggler_pipeline::{LoadOptions, load, run};
use wriggler_tests::{quiet, registry, repo};

#[test]
fn a_clone_trained_in_a_pipeline_drives_the_surrogate_solver() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let options = LoadOptions {
        overrides: vec![format!("lstm.dataset={}", repo("datasets/larva-small"))],
        multirun: false,
        ..LoadOptions::default()
    };
    let resolved = load(
        Path::new(&repo("pipelines/examples/clone-quick.yaml")),
        registry(),
        &options,
    )
    .unwrap()
    .remove(0);
    run(&resolved, &lake, registry(), &quiet()).unwrap();

    let epochs = sql(
        &lake,
        "SELECT count(*) AS n, max(epoch) AS last FROM training",
    )
    .unwrap();
    assert_eq!(epochs.column("n").unwrap().u32().unwrap().get(0), Some(20));
    let models = sql(
        &lake,
        "SELECT kind, layers, width, epochs, test_loss, cosine_similarity FROM models",
    )
    .unwrap();
    assert_eq!(models.height(), 1);
    assert_eq!(
        models.column("kind").unwrap().str().unwrap().get(0),
        Some("lstm")
    );
    let loss = models
        .column("test_loss")
        .unwrap()
        .f64()
        .unwrap()
        .get(0)
        .unwrap();
    assert!(loss.is_finite() && loss > 0.0);

    let rollouts = sql(
        &lake,
        "SELECT solver, status, frames, displacement, solver_setup FROM rollouts WHERE solver = 'solver/surrogate'",
    )
    .unwrap();
    assert_eq!(rollouts.height(), 1);
    assert_eq!(
        rollouts.column("status").unwrap().str().unwrap().get(0),
        Some("complete")
    );
    // 2 cycles at the dataset's ~40 frames per cycle, plus the frame at t = 0.
    let frames = rollouts
        .column("frames")
        .unwrap()
        .u64()
        .unwrap()
        .get(0)
        .unwrap();
    assert!((80..=82).contains(&frames), "{frames} frames");
    let setup = rollouts
        .column("solver_setup")
        .unwrap()
        .str()
        .unwrap()
        .get(0)
        .unwrap()
        .to_string();
    assert!(setup.contains("\"kind\":\"lstm\""), "{setup}");

    // Every recorded frame carries 400 surface forces, which add up to the recorded net force.
    let read = first_recording(&tmp.path().join("lake"));
    assert!(read.iter().all(|f| f.forces.len() == 400));
    let last = read.last().unwrap();
    let sum = last
        .forces
        .iter()
        .fold([0.0, 0.0], |s, f| [s[0] + f[0], s[1] + f[1]]);
    let scale = last.forces.iter().map(|f| f[0].hypot(f[1])).sum::<f64>();
    assert!(
        (sum[0] - last.net_force[0]).abs() < 1e-9 * scale
            && (sum[1] - last.net_force[1]).abs() < 1e-9 * scale
    );
}

/// The sweep binds the surrogate's model from its `model` input, and the student's checkpoint names the
/// sweep's dataset as further training data beside its own dataset.
#[test]
fn a_surrogates_answers_to_new_gaits_train_a_second_clone() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let small = repo("datasets/larva-small");
    wriggler_tests::run_pipeline(
        &lake,
        "pipelines/examples/distil-quick.yaml",
        &[
            &format!("teacher.dataset={small}"),
            &format!("student.dataset={small}"),
        ],
    )
    .unwrap();

    let models = sql(&lake, "SELECT step, checkpoint FROM models ORDER BY step").unwrap();
    let checkpoint = |row: usize| {
        let text = std::fs::read_to_string(
            models
                .column("checkpoint")
                .unwrap()
                .str()
                .unwrap()
                .get(row)
                .unwrap(),
        )
        .unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()
    };
    let step = |row: usize| models.column("step").unwrap().str().unwrap().get(row);
    let steps = [step(0), step(1)];
    assert_eq!(steps, [Some("student"), Some("teacher")]);
    let (student, teacher) = (checkpoint(0), checkpoint(1));
    assert!(teacher.get("more_training").is_none(), "{teacher}");
    assert_eq!(student["dataset"]["path"], small);
    let more = student["more_training"].as_array().unwrap();
    assert_eq!(more.len(), 1);

    // The answers: three new gaits, all for training, from the teacher as a surrogate.
    let answers = Path::new(more[0]["path"].as_str().unwrap());
    let (manifest, hash) = wriggler_dataset::Manifest::read(answers).unwrap();
    assert_eq!(more[0]["content_hash"], hash);
    assert_eq!(manifest.solver.uses(), "solver/surrogate");
    let teacher_file = models.column("checkpoint").unwrap().str().unwrap().get(1);
    assert_eq!(manifest.solver.config()["model"].as_str(), teacher_file);
    assert_eq!(manifest.gaits.len(), 3);
    assert!(
        manifest
            .gaits
            .iter()
            .all(|g| g.status == "complete" && g.split == Some(wriggler_dataset::Split::Train))
    );
}

/// A model connected to a sweep whose solver runs none is an input error, not ignored.
#[test]
fn a_model_for_a_solver_that_takes_none_is_an_input_error() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let small = repo("datasets/larva-small");
    let (_, err) = wriggler_tests::run_pipeline(
        &lake,
        "pipelines/examples/distil-quick.yaml",
        &[
            &format!("teacher.dataset={small}"),
            &format!("student.dataset={small}"),
            "teacher.training.epochs=1",
            "answers.solver.uses=solver/kinematic",
        ],
    )
    .unwrap_err();
    assert!(
        err.contains("model")
            && err.contains("no solver of this step takes it")
            && err.contains("`solver` is solver/kinematic"),
        "{err}"
    );
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

fn clone_quick(overrides: &[&str]) -> wriggler_pipeline::ResolvedRun {
    let mut all = vec![format!("lstm.dataset={}", repo("datasets/larva-small"))];
    all.extend(overrides.iter().map(|o| o.to_string()));
    let options = LoadOptions {
        overrides: all,
        ..LoadOptions::default()
    };
    load(
        Path::new(&repo("pipelines/examples/clone-quick.yaml")),
        registry(),
        &options,
    )
    .unwrap()
    .remove(0)
}

fn surrogate_rollout(lake: &Lake) -> String {
    let df = sql(
        lake,
        "SELECT rollout_id FROM rollouts WHERE solver = 'solver/surrogate' ORDER BY rollout_id",
    )
    .unwrap();
    wriggler_lake::str_column(&df, "rollout_id").unwrap()[0]
        .clone()
        .unwrap()
}

#[test]
fn a_copied_lake_runs_with_the_original_gone_and_rollout_ids_do_not_depend_on_where_it_lies() {
    let tmp = tempfile::tempdir().unwrap();
    let original = tmp.path().join("a/lake");
    let lake = Lake::open(&original).unwrap();
    run(&clone_quick(&[]), &lake, registry(), &quiet()).unwrap();
    let first_rollout = surrogate_rollout(&lake);

    let copy = tmp.path().join("b/lake");
    copy_tree(&original, &copy);
    std::fs::remove_dir_all(&original).unwrap();
    let moved = Lake::open(&copy).unwrap();
    // A changed surrogate step on the cached clone: the clone's checkpoint must be found in the copy.
    let outcome = run(
        &clone_quick(&["swim.cycles=1"]),
        &moved,
        registry(),
        &quiet(),
    )
    .unwrap();
    let lstm = outcome.steps.iter().find(|(id, _)| id == "lstm").unwrap();
    assert!(
        matches!(lstm.1, wriggler_pipeline::StepOutcome::Cached { .. }),
        "{outcome:?}"
    );
    // A third lake elsewhere computes the same rollouts under the same ids.
    let other = Lake::open(tmp.path().join("c/deeper/lake")).unwrap();
    run(&clone_quick(&[]), &other, registry(), &quiet()).unwrap();
    assert_eq!(surrogate_rollout(&other), first_rollout);
}

/// The clones shipped in `datasets/paper-128/lstm-3x128` and `datasets/paper-48/lstm-3x128` load and drive the
/// surrogate: the larva gait's second-cycle displacement is the 4.8991 mm and 6.0638 mm that
/// `pipelines/paper/multi-fidelity.yaml`'s CMA-ES on the clone recorded for its start on the same checkpoints
/// in the lakes they were trained in.
#[test]
fn the_shipped_paper_clones_drive_the_surrogate_as_recorded() {
    for (clone, recorded) in [("paper-128", 4.8991e-3), ("paper-48", 6.0638e-3)] {
        let second_cycle = shipped_clone_second_cycle(&format!("datasets/{clone}/lstm-3x128"));
        assert!(
            (second_cycle / recorded - 1.0).abs() < 1e-4,
            "{clone}: {} mm",
            second_cycle * 1e3
        );
    }
}

/// The larva gait's displacement over the second of 2 cycles on the surrogate with the checkpoint `model`.
fn shipped_clone_second_cycle(model: &str) -> f64 {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let pipeline = tmp.path().join("shipped.yaml");
    std::fs::write(
        &pipeline,
        format!(
            "name: shipped-clone\nsteps:\n  gait:\n    uses: gait/parametric\n  swim:\n    uses: solver/surrogate\n    \
             inputs:\n      gait: gait.gait\n    config:\n      cycles: 2\n      solver:\n        model: {}\n",
            repo(model)
        ),
    )
    .unwrap();
    let resolved = load(&pipeline, registry(), &LoadOptions::default())
        .unwrap()
        .remove(0);
    run(&resolved, &lake, registry(), &quiet()).unwrap();
    let frames = first_recording(&tmp.path().join("lake"));
    let period = wriggler_swimmer::GaitParams::larva_default().period();
    let first = frames
        .iter()
        .min_by(|a, b| (a.time - period).abs().total_cmp(&(b.time - period).abs()))
        .unwrap();
    let last = frames.last().unwrap();
    (last.x - first.x).hypot(last.y - first.y)
}

/// `analysis/clone-vs-cfd` compares on another dataset of the model's body and frame interval (here a sweep
/// of new gaits), every usable gait of it; one at another frame interval is an input error naming both.
#[test]
fn the_clone_is_compared_on_a_dataset_it_never_saw() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let pipeline = tmp.path().join("fresh.yaml");
    let yaml = |frames: u32| {
        format!(
            "name: fresh-gaits
steps:
  gait:
    uses: gait/parametric
  clone:
    uses: model/lstm
    config:
      dataset: {}
      layers: 1
      hidden: 16
      training: {{epochs: 3, device: cpu}}
  fresh:
    uses: dataset/cfd-sweep
    inputs: {{gait: gait.gait}}
    config:
      sampling: {{method: latin_hypercube, samples: 2, relative_range: 0.05}}
      split: {{validation: 0, test: 0}}
      cycles: 1
      solver:
        uses: solver/ib-lbm
        config: &coarse
          grid: {{cells_per_length: 24}}
          time: {{steps_per_cycle: 1440}}
          record: {{frames_per_cycle: {frames}, vorticity_per_cycle: 0}}
  check:
    uses: analysis/clone-vs-cfd
    inputs: {{model: [clone.model], dataset: fresh.dataset}}
    config:
      cycles: 1
      timing_repeats: 1
      cfd: {{uses: solver/ib-lbm, config: *coarse}}
",
            repo("datasets/larva-small")
        )
    };
    std::fs::write(&pipeline, yaml(40)).unwrap();
    let resolved = load(&pipeline, registry(), &LoadOptions::default())
        .unwrap()
        .remove(0);
    run(&resolved, &lake, registry(), &quiet()).unwrap();
    let rows = sql(
        &lake,
        "SELECT DISTINCT gait FROM surrogate_accuracy ORDER BY gait",
    )
    .unwrap();
    let usable = sql(
        &lake,
        "SELECT count(*) AS n FROM rollouts WHERE step_id = 'fresh' AND status = 'complete'",
    )
    .unwrap();
    let usable = wriggler_lake::f64_column(&usable, "n").unwrap()[0].unwrap();
    assert!(usable >= 1.0);
    assert_eq!(
        rows.height() as f64,
        usable,
        "every usable fresh gait is compared"
    );

    std::fs::write(&pipeline, yaml(20)).unwrap();
    let resolved = load(&pipeline, registry(), &LoadOptions::default())
        .unwrap()
        .remove(0);
    let err = run(&resolved, &lake, registry(), &quiet())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frames per cycle") && err.contains("dataset"),
        "{err}"
    );
}

/// The frames of the first MCAP recording of the lake at `root` (a lake holding one rollout).
fn first_recording(root: &Path) -> Vec<wriggler_lake::Frame> {
    let first = |dir: &Path| {
        std::fs::read_dir(dir)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path()
    };
    let file = first(&first(&root.join("mcap")));
    wriggler_lake::mcap_rec::read_frames(&file).unwrap().0
}
