//! The multi-fidelity loop end to end (`pipelines/examples/trust-region-quick.yaml`): a small clone, the
//! trust-region search confirmed in a coarse IB-LBM, the clone's dataset growing with the origin of every
//! gait, fine-tuned clones recorded with their parents, the accept rule and the radius update as recorded,
//! a run interrupted after its first iteration resuming there and ending where an uninterrupted run ends,
//! and the loop's bad inputs refused by name.

use std::path::Path;
use wriggler_lake::query::sql;
use wriggler_lake::{Lake, f64_column, str_column};
use wriggler_multi_fidelity::region::RadiusConfig;
use wriggler_pipeline::{LoadOptions, ResolvedRun, RunOptions, load};
use wriggler_plugin::{Artifact, Interrupt};
use wriggler_tests::{quiet, registry, repo};

const PIPELINE: &str = "pipelines/examples/trust-region-quick.yaml";

fn resolved(overrides: &[&str]) -> Result<ResolvedRun, String> {
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        multirun: false,
        ..LoadOptions::default()
    };
    load(Path::new(&repo(PIPELINE)), registry(), &options)
        .map(|mut runs| runs.remove(0))
        .map_err(|e| format!("{e:#}"))
}

fn column(lake: &Lake, query: &str, name: &str) -> Vec<Option<f64>> {
    f64_column(&sql(lake, query).unwrap(), name).unwrap()
}

fn final_gait(lake: &Lake, run: &ResolvedRun) -> wriggler_swimmer::GaitParams {
    let outcome = wriggler_pipeline::run(run, lake, registry(), &quiet()).unwrap();
    match &outcome.outputs["search"]["gait"] {
        Artifact::Gait { params, .. } => params.clone(),
        other => panic!("not a gait: {other:?}"),
    }
}

#[test]
fn the_loop_confirms_in_the_cfd_grows_the_dataset_and_resumes_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let run = resolved(&[&format!("lstm.dataset={}", repo("datasets/larva-small"))]).unwrap();
    let gait = final_gait(&lake, &run);

    let q = "SELECT * FROM trust_region ORDER BY iteration";
    let df = sql(&lake, q).unwrap();
    assert_eq!(df.height(), 2, "two iterations fit the budget of 13");
    let get = |name: &str| f64_column(&df, name).unwrap();
    let (radius, next) = (get("radius"), get("next_radius"));
    let (centre_cfd, best_cfd) = (get("centre_cfd"), get("best_cfd"));
    let (proposal_cfd, sample_cfd) = (get("proposal_cfd"), get("best_sample_cfd"));
    let (ratio, spent) = (get("ratio"), get("cfd_spent"));
    let accepted = str_column(&df, "accepted").unwrap();
    let rule = RadiusConfig {
        initial: 0.1,
        ..RadiusConfig::default()
    };
    for i in 0..df.height() {
        // The radius follows the recorded gain ratio (no ratio: shrink).
        let expected = rule.update(radius[i].unwrap(), ratio[i].unwrap_or(f64::NAN), 0.2);
        assert_eq!(next[i], Some(expected), "iteration {}", i + 1);
        // A new centre only where the CFD beat the old one, and then the best of the CFD's answers.
        let best_new = [proposal_cfd[i], sample_cfd[i]]
            .into_iter()
            .flatten()
            .fold(f64::NEG_INFINITY, f64::max);
        let before = centre_cfd[i].unwrap();
        if accepted[i].is_some() {
            assert!(best_new > before && best_cfd[i] == Some(best_new));
        } else {
            assert!(best_new <= before && best_cfd[i] == Some(before));
        }
        if i > 0 {
            assert_eq!(centre_cfd[i], best_cfd[i - 1]);
            assert_eq!(radius[i], next[i - 1]);
        }
    }
    // The budget counts the dataset's 8 CFD rollouts and the start's check.
    assert_eq!(spent.last().unwrap(), &Some(13.0));
    let cfd_rollouts = column(
        &lake,
        "SELECT count(*) AS n FROM optimiser WHERE role = 'verify'",
        "n",
    );
    assert_eq!(
        cfd_rollouts[0],
        Some(5.0),
        "start + 2 x (proposal + sample)"
    );

    // Fine-tuning after the first iteration: its new gaits' loss dropped, the model row names its parent,
    // and the grown dataset lists where each added gait came from.
    let before = get("new_gaits_loss_before")[0];
    let after = get("new_gaits_loss_after")[0];
    assert!(
        after.unwrap() < before.unwrap(),
        "fine-tuning on the new gaits must lower their loss: {before:?} -> {after:?}"
    );
    let models = sql(
        &lake,
        "SELECT step, parent, checkpoint FROM models ORDER BY step",
    )
    .unwrap();
    let parents = str_column(&models, "parent").unwrap();
    let checkpoints = str_column(&models, "checkpoint").unwrap();
    let steps = str_column(&models, "step").unwrap();
    assert_eq!(steps, vec![Some("lstm".into()), Some("search".into())]);
    assert_eq!(
        parents[1], checkpoints[0],
        "fine-tuned from the trained clone"
    );
    let dataset = str_column(&df, "dataset").unwrap()[0].clone().unwrap();
    let dir = wriggler_plugin::from_lake_path(&dataset, lake.root());
    let grown = wriggler_dataset::Dataset::open(Path::new(&dir)).unwrap();
    assert_eq!(grown.manifest.gaits.len(), 8 + 2);
    let sources: Vec<Option<String>> = grown
        .manifest
        .gaits
        .iter()
        .map(|g| g.source.clone())
        .collect();
    assert!(sources[..8].iter().all(Option::is_none));
    assert_eq!(
        sources[8].as_deref(),
        Some("optimiser/trust-region search iteration 1, proposal")
    );
    assert_eq!(
        sources[9].as_deref(),
        Some("optimiser/trust-region search iteration 1, sample 1")
    );

    // The resolution check ran the start and the result at both resolutions.
    let gains = sql(
        &lake,
        "SELECT gait, cells_per_length, objective FROM resolution_gain ORDER BY gait, cells_per_length",
    )
    .unwrap();
    assert_eq!(gains.height(), 4);
    let at_24 = f64_column(&gains, "objective").unwrap();
    // The result's objective at the loop's own resolution is the best the loop confirmed.
    let names = str_column(&gains, "gait").unwrap();
    let result_24 = (0..4)
        .find(|&i| names[i].as_deref() == Some("trust-region"))
        .unwrap();
    assert_eq!(at_24[result_24], *best_cfd.last().unwrap());

    // Interrupted once the first iteration is on record, the run resumes there and ends as the
    // uninterrupted one did.
    let other = Lake::open(tmp.path().join("other")).unwrap();
    let interrupt = Interrupt::new();
    let state = other
        .root()
        .join("runs")
        .join(&run.run_id)
        .join("trust-region")
        .join("search.json");
    let raiser = {
        let interrupt = interrupt.clone();
        let state = state.clone();
        std::thread::spawn(move || {
            for _ in 0..6000 {
                if std::fs::read_to_string(&state).is_ok_and(|s| s.contains("\"iteration\": 1")) {
                    interrupt.raise();
                    return true;
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            false
        })
    };
    let options = RunOptions {
        interrupt,
        ..quiet()
    };
    let first = wriggler_pipeline::run(&run, &other, registry(), &options);
    assert!(
        raiser.join().unwrap(),
        "the first iteration was never recorded"
    );
    assert!(first.is_err(), "the interrupted run must not complete");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert_eq!(saved["iterations"].as_array().unwrap().len(), 1);
    let resumed = final_gait(&other, &run);
    assert_eq!(
        resumed, gait,
        "the resumed run ends at the uninterrupted run's gait"
    );
    let attempts = sql(
        &other,
        "SELECT iteration, count(DISTINCT attempt) AS attempts FROM trust_region GROUP BY iteration ORDER BY iteration",
    )
    .unwrap();
    // Each iteration ran once: the first in the interrupted attempt, the second after the resume.
    assert_eq!(
        f64_column(&attempts, "attempts").unwrap(),
        vec![Some(1.0), Some(1.0)]
    );
    let distinct = column(
        &other,
        "SELECT count(DISTINCT rollout_id) AS n FROM rollouts WHERE solver = 'solver/ib-lbm'",
        "n",
    );
    let all = column(
        &other,
        "SELECT count(*) AS n FROM rollouts WHERE solver = 'solver/ib-lbm'",
        "n",
    );
    assert_eq!(distinct, all, "no CFD rollout ran twice");
}

/// BGPS as the inner optimiser: PPO in gait coordinates on the clone, inside the trust region.
#[test]
fn bgps_runs_inside_the_trust_region_on_the_clone_with_exact_fits_and_steps_inside_the_region() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let run = resolved(&[
        &format!("lstm.dataset={}", repo("datasets/larva-small")),
        "search.inner.uses=optimiser/bgps-ppo",
        "search.inner.budget=60",
        "search.inner.algorithm={env: {decisions_per_cycle: 1}, ppo: {n_steps: 4, n_envs: 2, \
         batch_size: 8, n_epochs: 5, gamma: 1.0, gae_lambda: 1.0, log_std_init: -0.5}, iterations: 2, \
         updates_per_iteration: 3, min_updates: 3}",
    ])
    .unwrap();
    let gait = final_gait(&lake, &run);

    // BGPS's rounds are numbered through the loop: 2 loop iterations x 2 BGPS iterations; a tangent agent's
    // gait is fitted back exactly.
    let candidates = sql(
        &lake,
        "SELECT iteration, tangent_fit_error FROM bgps_candidates ORDER BY iteration",
    )
    .unwrap();
    let numbers = f64_column(&candidates, "iteration").unwrap();
    assert_eq!(numbers, [1.0, 2.0, 3.0, 4.0].map(Some).to_vec());
    for e in f64_column(&candidates, "tangent_fit_error").unwrap() {
        assert!(e.unwrap() < 1e-9, "tangent fit error {e:?}");
    }

    // Each proposal is BGPS's best gait on the clone, inside the trust region around the centre and
    // inside the search box, and a clone rollout of the loop's iteration gave its value.
    let state: serde_json::Value = Lake::read_json(
        &lake
            .root()
            .join("runs")
            .join(&run.run_id)
            .join("trust-region")
            .join("search.json"),
    )
    .unwrap()
    .unwrap();
    let iterations = state["iterations"].as_array().unwrap();
    assert_eq!(iterations.len(), 2);
    let mut centre = vec![0.0; 4];
    for (i, it) in iterations.iter().enumerate() {
        let radius = it["radius"].as_f64().unwrap();
        let proposal: Vec<f64> = serde_json::from_value(it["proposal"].clone()).unwrap();
        for (p, c) in proposal.iter().zip(&centre) {
            assert!((p - c).abs() <= radius + 1e-12 && p.abs() <= 0.2 + 1e-12);
        }
        let proposal_clone = it["proposal_clone"].as_f64().unwrap();
        assert!(proposal_clone >= it["centre_clone"].as_f64().unwrap());
        let on_clone = column(
            &lake,
            &format!(
                "SELECT objective FROM optimiser WHERE role = 'candidate' AND iteration = {}",
                i + 1
            ),
            "objective",
        );
        assert!(
            on_clone.contains(&Some(proposal_clone)),
            "iteration {}",
            i + 1
        );
        centre = serde_json::from_value(it["centre"].clone()).unwrap();
    }
    // The output is the CFD-confirmed centre, no worse than the start in the CFD.
    let last = iterations.last().unwrap();
    assert!(last["best_cfd"].as_f64().unwrap() >= state["start_cfd"].as_f64().unwrap());
    let space = wriggler_optimise::space::GaitSpace::new(
        &wriggler_swimmer::GaitParams::larva_default(),
        &wriggler_optimise::space::SearchConfig {
            vary: ["p01", "p02", "p07", "p08"].map(String::from).to_vec(),
            bound: 0.2,
        },
    )
    .unwrap();
    assert_eq!(gait, space.gait(&centre));
}

#[test]
fn the_loops_bad_inputs_are_refused_by_name_before_anything_runs() {
    let dataset = format!("lstm.dataset={}", repo("datasets/larva-small"));
    let refused = |set: &str| resolved(&[&dataset, set]).unwrap_err();
    let e = refused("search.radius.initial=0.3");
    assert!(
        e.contains("search.radius.initial") && e.contains("(0, 0.2]"),
        "{e}"
    );
    let e = refused("search.inner.uses=analysis/resolution-gain");
    assert!(
        e.contains("search.inner.uses") && e.contains("cannot run inside the trust region"),
        "{e}"
    );
    let bgps = "search.inner.uses=optimiser/bgps-ppo";
    let e = resolved(&[
        &dataset,
        bgps,
        "search.inner.algorithm={verify: {uses: solver/ib-lbm}}",
    ])
    .unwrap_err();
    assert!(
        e.contains("config.inner.algorithm.verify") && e.contains("set by the trust region"),
        "{e}"
    );
    let e = resolved(&[&dataset, bgps, "search.inner.algorithm={env: {cycles: 2}}"]).unwrap_err();
    assert!(
        e.contains("config.inner.algorithm.env.cycles") && e.contains("trust region's `cycles`"),
        "{e}"
    );
    let e = resolved(&[&dataset, bgps, "search.inner.algorithm={line_search: []}"]).unwrap_err();
    assert!(e.contains("config.inner.algorithm.line_search"), "{e}");
    let e = refused("search.inner.uses=optimiser/nope");
    assert!(
        e.contains("no optimiser `optimiser/nope` is registered"),
        "{e}"
    );
    let e = refused("search.clone.uses=solver/ib-lbm");
    assert!(e.contains("search.clone.uses"), "{e}");

    // What needs the inputs is refused when the step starts, before its first rollout.
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let failing = |set: &str| {
        let run = resolved(&[&dataset, set]).unwrap();
        let e = run_err(&lake, &run);
        let rollouts = sql(
            &lake,
            "SELECT count(*) AS n FROM rollouts WHERE solver = 'solver/ib-lbm'",
        )
        .map(|df| f64_column(&df, "n").unwrap()[0])
        .unwrap_or(Some(0.0));
        assert_eq!(rollouts, Some(0.0), "{set}: a CFD rollout ran");
        e
    };
    let e = failing("search.budget=9");
    assert!(e.contains("budget") && e.contains("at least 10"), "{e}");
    let e = failing("search.truth.config.record.frames_per_cycle=20");
    assert!(
        e.contains("truth.config.record.frames_per_cycle") && e.contains("frames per cycle"),
        "{e}"
    );
}

fn run_err(lake: &Lake, run: &ResolvedRun) -> String {
    match wriggler_pipeline::run(run, lake, registry(), &quiet()) {
        Ok(_) => panic!("{} ran", run.run_id),
        Err(e) => format!("{e:#}"),
    }
}
