//! The optimisers end to end through a pipeline: hill climbing, CMA-ES and BGPS-PPO on a small surrogate
//! record every evaluation in `optimiser`, every PPO episode in `episodes`, and never lose their history.

use std::path::Path;
use wriggler_lake::Lake;
use wriggler_lake::query::sql;
use wriggler_lake::{f64_column, str_column};
use wriggler_pipeline::{LoadOptions, RunOptions, load, run};
use wriggler_tests::{registry, repo};

#[test]
fn optimisers_improve_on_the_surrogate_and_record_their_progress() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let options = LoadOptions {
        overrides: vec![format!("lstm.dataset={}", repo("datasets/larva-small"))],
        multirun: false,
        ..LoadOptions::default()
    };
    let resolved = load(
        Path::new(&repo("pipelines/examples/optimise-quick.yaml")),
        registry(),
        &options,
    )
    .unwrap()
    .remove(0);
    let options = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    run(&resolved, &lake, registry(), &options).unwrap();

    // Every candidate is a row with the rollouts spent so far; the best never decreases and never exceeds
    // the best objective seen.
    let df = sql(
        &lake,
        "SELECT step, evaluation, role, objective, best, accepted FROM optimiser ORDER BY step, evaluation, role",
    )
    .unwrap();
    let steps = str_column(&df, "step").unwrap();
    let evaluation = f64_column(&df, "evaluation").unwrap();
    let objective = f64_column(&df, "objective").unwrap();
    let best = f64_column(&df, "best").unwrap();
    for name in ["hill-climb", "cmaes"] {
        let rows: Vec<usize> = (0..df.height())
            .filter(|&i| steps[i].as_deref() == Some(name))
            .collect();
        assert!(!rows.is_empty(), "{name} recorded nothing");
        let budget = if name == "cmaes" { 16.0 } else { 12.0 };
        // The last row is the closing record: the rollouts spent and the best.
        assert_eq!(
            str_column(&df, "role").unwrap()[*rows.last().unwrap()].as_deref(),
            Some("final")
        );
        let spent = evaluation[*rows.last().unwrap()].unwrap();
        assert!(spent <= budget, "{name} spent {spent} of {budget}");
        let mut last_best = f64::NEG_INFINITY;
        let mut max_seen = f64::NEG_INFINITY;
        for &i in &rows {
            if let Some(o) = objective[i] {
                max_seen = max_seen.max(o);
            }
            let b = best[i].unwrap();
            assert!(b >= last_best && b <= max_seen + 1e-15, "{name} row {i}");
            last_best = b;
        }
        // The start gait is the first row; the search must not end below it.
        let start = objective[rows[0]].unwrap();
        assert!(last_best >= start);
    }

    // BGPS: PPO episodes in `episodes`, the starting baseline accepted, rollouts counted with the episodes.
    let episodes = sql(
        &lake,
        "SELECT kind, count(*) AS n FROM episodes WHERE step = 'bgps' GROUP BY kind ORDER BY kind",
    )
    .unwrap();
    let kinds = str_column(&episodes, "kind").unwrap();
    let counts = f64_column(&episodes, "n").unwrap();
    assert_eq!(kinds[0].as_deref(), Some("deterministic"));
    assert!((1.0..=3.0).contains(&counts[0].unwrap()));
    assert_eq!(kinds[1].as_deref(), Some("training"));
    // 20 steps x 2 environments per update, 10 steps per episode: 4 episodes per update.
    let per_update = 4.0;
    assert_eq!(counts[1].unwrap(), per_update * counts[0].unwrap());
    let bgps = sql(
        &lake,
        "SELECT evaluation, accepted FROM optimiser WHERE step = 'bgps' ORDER BY evaluation",
    )
    .unwrap();
    // The baseline's return in the RL environment is the displacement of the baseline rollout, the same
    // objective every optimiser records.
    let base = sql(&lake, "SELECT max(baseline_return) AS b, min(baseline_return) AS a FROM episodes WHERE step = 'bgps' AND iteration = 1").unwrap();
    let start = sql(
        &lake,
        "SELECT objective FROM optimiser WHERE step = 'bgps' AND evaluation = 1",
    )
    .unwrap();
    let (b, a) = (
        f64_column(&base, "b").unwrap()[0].unwrap(),
        f64_column(&base, "a").unwrap()[0].unwrap(),
    );
    let start = f64_column(&start, "objective").unwrap()[0].unwrap();
    assert_eq!(a, b);
    assert!(
        (b - start).abs() < 1e-6 * start,
        "baseline return {b} vs rollout displacement {start}"
    );
    let accepted = bgps.column("accepted").unwrap().bool().unwrap();
    assert_eq!(accepted.get(0), Some(true), "the starting baseline");
    let bgps_spent = f64_column(&bgps, "evaluation").unwrap();
    // At least the baseline rollout, the baseline episode and one update's episodes.
    assert!(bgps_spent.last().unwrap().unwrap() >= 1.0);
    let policy = tmp
        .path()
        .join("lake/models")
        .read_dir()
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path()
        .join("bgps/policy.json");
    let report = std::fs::read_dir(tmp.path().join("lake/runs"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path()
        .join("reports/compare.md");
    let text = std::fs::read_to_string(&report).unwrap();
    for name in ["hill-climb", "cmaes", "bgps", "bgps-tangent"] {
        assert!(text.contains(&format!("| {name} |")), "{text}");
    }
    // The policy is checkpointed with its observation layout: time (6), joints (5), heading, velocity (2).
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&policy).unwrap()).unwrap();
    assert_eq!(meta["observation"].as_array().unwrap().len(), 6 + 5 + 3);

    // Every PPO update is in `ppo_updates`; every candidate in `bgps_candidates`, where the tangent agent's
    // fit back is exact and the joint agent's is not.
    let updates = sql(
        &lake,
        "SELECT step, count(*) AS n, min(action_std) AS s FROM ppo_updates GROUP BY step ORDER BY step",
    )
    .unwrap();
    assert_eq!(
        str_column(&updates, "step").unwrap(),
        vec![Some("bgps".to_string()), Some("bgps-tangent".to_string())]
    );
    let n = f64_column(&updates, "n").unwrap();
    assert_eq!(n[1], Some(6.0), "2 iterations of 3 updates");
    let candidates = sql(
        &lake,
        "SELECT step, iteration, tangent_fit_error, fit_rmse, residual_rmse, fitted_objective, opposite_objective          FROM bgps_candidates ORDER BY step, iteration",
    )
    .unwrap();
    let steps = str_column(&candidates, "step").unwrap();
    let exact = f64_column(&candidates, "tangent_fit_error").unwrap();
    let rmse = f64_column(&candidates, "fit_rmse").unwrap();
    let residual = f64_column(&candidates, "residual_rmse").unwrap();
    let fitted = f64_column(&candidates, "fitted_objective").unwrap();
    let opposite = f64_column(&candidates, "opposite_objective").unwrap();
    let tangent: Vec<usize> = (0..candidates.height())
        .filter(|&i| steps[i].as_deref() == Some("bgps-tangent"))
        .collect();
    assert_eq!(tangent.len(), 2);
    for i in tangent {
        assert!(exact[i].unwrap() < 1e-4, "tangent fit error {:?}", exact[i]);
        assert!(rmse[i].unwrap() < 1e-6, "tangent fit RMS {:?}", rmse[i]);
        assert!(residual[i].unwrap() > 0.0);
        assert!(fitted[i].is_some() && opposite[i].is_some());
    }

    // A second run that changes only the comparison serves every optimiser from the first run's cache;
    // its comparison still lists them all, from the rows the first run wrote.
    let again = load(
        Path::new(&repo("pipelines/examples/optimise-quick.yaml")),
        registry(),
        &LoadOptions {
            overrides: vec![
                format!("lstm.dataset={}", repo("datasets/larva-small")),
                "compare.milestones=[0.5]".into(),
            ],
            ..LoadOptions::default()
        },
    )
    .unwrap()
    .remove(0);
    assert_ne!(again.run_id, resolved.run_id);
    let outcome = run(&again, &lake, registry(), &options).unwrap();
    let Some(wriggler_plugin::Artifact::Report { path }) =
        outcome.outputs.get("compare").and_then(|o| o.get("report"))
    else {
        panic!("no comparison report: {:?}", outcome.outputs.get("compare"));
    };
    let report = std::fs::read_to_string(path).unwrap();
    for step in ["hill-climb", "cmaes", "bgps", "bgps-tangent"] {
        assert!(
            report.contains(&format!("| {step} | optimiser/")),
            "{step} missing from the comparison of a run that reused it:\n{report}"
        );
    }
}

/// The model-exploitation guard: on an ensemble of two differently seeded clones, hill climbing's objective
/// is the ensemble's displacement minus the weight times the members' standard deviation, each member run
/// alone; on one clone the penalty is refused by name when the pipeline is read.
#[test]
fn a_disagreement_penalty_subtracts_the_members_spread_each_run_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let pipeline = tmp.path().join("penalty.yaml");
    let write = |models: &str| {
        std::fs::write(
            &pipeline,
            format!(
                "name: penalty\nsteps:\n  gait:\n    uses: gait/parametric\n  lstm-a:\n    uses: model/lstm\n    seed: 1\n    config: &lstm\n      dataset: {dataset}\n      layers: 1\n      hidden: 16\n      training:\n        epochs: 5\n        device: cpu\n  lstm-b:\n    uses: model/lstm\n    seed: 2\n    config: *lstm\n  search:\n    uses: optimiser/hill-climb\n    inputs:\n      gait: gait.gait\n      model: {models}\n    config:\n      solver:\n        uses: solver/surrogate\n      cycles: 1\n      budget: 4\n      disagreement_weight: 2.0\n      search:\n        vary: [p01, p02]\n        bound: 0.05\n",
                dataset = repo("datasets/larva-small"),
            ),
        )
        .unwrap();
        let resolved = load(&pipeline, registry(), &LoadOptions::default())
            .map_err(|e| e.to_string())?
            .remove(0);
        run(&resolved, &lake, registry(), &wriggler_tests::quiet()).map_err(|e| format!("{e:#}"))
    };
    write("[lstm-a.model, lstm-b.model]").unwrap();

    let df = sql(
        &lake,
        "SELECT iteration, role, evaluation, objective, members_spread, p01, p02 FROM optimiser ORDER BY evaluation",
    )
    .unwrap();
    let roles = str_column(&df, "role").unwrap();
    let spread = f64_column(&df, "members_spread").unwrap();
    let objective = f64_column(&df, "objective").unwrap();
    let evaluation = f64_column(&df, "evaluation").unwrap();
    let candidates: Vec<usize> = (0..df.height())
        .filter(|&i| roles[i].as_deref() == Some("candidate"))
        .collect();
    assert!(candidates.len() >= 2);
    for &i in &candidates {
        assert!(spread[i].unwrap() > 0.0, "two seeds disagree somewhere");
    }
    // Each candidate costs three rollouts: the ensemble and each member.
    let last = df.height() - 1;
    assert_eq!(roles[last].as_deref(), Some("final"));
    assert_eq!(evaluation[last], Some(3.0 * candidates.len() as f64));

    // The start's three rollouts, read back from the rollouts table.
    let first = candidates[0];
    let (p01, p02) = (
        f64_column(&df, "p01").unwrap()[first].unwrap(),
        f64_column(&df, "p02").unwrap()[first].unwrap(),
    );
    let rollouts = sql(
        &lake,
        "SELECT displacement, solver_setup, p01, p02 FROM rollouts WHERE solver = 'solver/surrogate'",
    )
    .unwrap();
    let (r01, r02) = (
        f64_column(&rollouts, "p01").unwrap(),
        f64_column(&rollouts, "p02").unwrap(),
    );
    let at_start: Vec<usize> = (0..rollouts.height())
        .filter(|&k| r01[k] == Some(p01) && r02[k] == Some(p02))
        .collect();
    let all_displacement = f64_column(&rollouts, "displacement").unwrap();
    let all_setups = str_column(&rollouts, "solver_setup").unwrap();
    let displacement: Vec<Option<f64>> = at_start.iter().map(|&k| all_displacement[k]).collect();
    let setups: Vec<Option<String>> = at_start.iter().map(|&k| all_setups[k].clone()).collect();
    assert_eq!(at_start.len(), 3, "the ensemble and its two members");
    // The ensemble's setup describes its members; a member's describes one model.
    let is_ensemble = |k: usize| setups[k].as_deref().unwrap().contains("\"ensemble\"");
    let ensemble: Vec<f64> = (0..3)
        .filter(|&k| is_ensemble(k))
        .map(|k| displacement[k].unwrap())
        .collect();
    let members: Vec<f64> = (0..3)
        .filter(|&k| !is_ensemble(k))
        .map(|k| displacement[k].unwrap())
        .collect();
    assert_eq!((ensemble.len(), members.len()), (1, 2), "{setups:?}");
    let expected_spread = (members[0] - members[1]).abs() / 2f64.sqrt();
    assert!((spread[first].unwrap() - expected_spread).abs() < 1e-12);
    assert!((objective[first].unwrap() - (ensemble[0] - 2.0 * expected_spread)).abs() < 1e-12);

    // One model: refused by name when the pipeline is read, nothing run.
    let before = sql(&lake, "SELECT count(*) AS n FROM rollouts").unwrap();
    let e = write("lstm-a.model").unwrap_err();
    assert!(
        e.contains("steps.search.config.disagreement_weight") && e.contains("not an ensemble"),
        "{e}"
    );
    let after = sql(&lake, "SELECT count(*) AS n FROM rollouts").unwrap();
    assert_eq!(before, after);
}
