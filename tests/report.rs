//! `wriggler report` over a lake holding every kind of run (clones of two depths, optimisers with BGPS, a CFD
//! rollout with forces, a validation case, a failed rollout): each figure is written as PNG and SVG, the
//! Markdown holds the tables, and missing or unknown runs are notes, not failures.

use std::path::Path;
use wriggler_lake::{Lake, f64_column, sql};
use wriggler_report::{ReportError, build_report};
use wriggler_tests::{repo, run_pipeline};

/// PNG width and height from the IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let be =
        |at: usize| u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    (be(16), be(20))
}

#[test]
fn the_report_draws_every_figure_and_notes_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    // The committed dataset by absolute path: tests run in the `tests` folder.
    let dataset = format!("lstm.dataset={}", repo("datasets/larva-small"));
    run_pipeline(&lake, "pipelines/examples/optimise-quick.yaml", &[&dataset]).unwrap();
    // A second seed of the optimisers on the same clone (the seed run 0 derives for `lstm`): a seed sweep.
    run_pipeline(
        &lake,
        "pipelines/examples/optimise-quick.yaml",
        &[&dataset, "seed=1", "steps.lstm.seed=8636995840535830271"],
    )
    .unwrap();
    run_pipeline(
        &lake,
        "pipelines/examples/clone-quick.yaml",
        &[&dataset, "lstm.layers=2"],
    )
    .unwrap();
    run_pipeline(&lake, "pipelines/quickstart.yaml", &["sim.cycles=0.5"]).unwrap();
    run_pipeline(&lake, "pipelines/validation/towed-cylinder.yaml", &[]).unwrap();
    run_pipeline(
        &lake,
        "pipelines/examples/vacuum.yaml",
        &["gait.amplitude=[0, 0, 22.5, -15, 0, 0]", "sim.cycles=1"],
    )
    .unwrap_err();

    // Every table these runs wrote has exactly the columns its writer registered (what an empty lake shows).
    let mut written = 0;
    for doc in wriggler_lake::tables() {
        if wriggler_lake::query::table_files(&lake, doc.name)
            .unwrap()
            .is_empty()
        {
            continue;
        }
        written += 1;
        let frame =
            wriggler_lake::sql(&lake, &format!("SELECT * FROM {} LIMIT 0", doc.name)).unwrap();
        let mut found: Vec<String> = frame
            .get_column_names()
            .iter()
            .map(|n| n.to_string())
            .collect();
        let mut registered: Vec<String> = (doc.schema)()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .chain(["run".to_string(), "shard".to_string()])
            .collect();
        found.sort();
        registered.sort();
        assert_eq!(found, registered, "table {}", doc.name);
    }
    assert!(written >= 8, "only {written} tables written");

    let out = tmp.path().join("report");
    let patterns: Vec<String> = [
        "optimise-quick-*",
        "clone-quick-*",
        "quickstart-*",
        "validation-*",
        "vacuum-*",
        "no-such-run",
    ]
    .map(String::from)
    .to_vec();
    let report = build_report(&lake, &patterns, &out).unwrap();
    assert_eq!(report.runs.len(), 6, "{:?}", report.runs);
    let names: Vec<&str> = report.figures.iter().map(|f| f.name.as_str()).collect();
    for expected in [
        "clone-loss-by-model",
        "clone-loss-by-depth",
        "clone-depth",
        "bgps-episodes-bgps",
        "optimiser-progress",
        "optimiser-seeds-clone",
        "trajectories",
        "outline-strip",
    ] {
        assert!(
            names.contains(&expected),
            "{expected} missing from {names:?}; notes {:?}",
            report.notes
        );
    }
    for figure in &report.figures {
        let (w, h) = png_size(&figure.png);
        assert!(w == 960 && h >= 200, "{}: {w}x{h}", figure.png.display());
        let svg = std::fs::read_to_string(&figure.svg).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.len() > 2000,
            "{}",
            figure.svg.display()
        );
    }
    let md = std::fs::read_to_string(&report.markdown).unwrap();
    for name in &names {
        assert!(
            md.contains(&format!("]({name}.png)")),
            "{name} not embedded"
        );
    }
    assert!(md.contains("## CFD validation against references"));
    assert!(md.contains("| towed-cylinder |"), "{md}");
    assert!(md.contains("## Optimisers"));
    assert!(md.contains("| hill-climb | optimiser/hill-climb |"), "{md}");
    // The seed sweep: every optimiser over both runs, and BGPS's candidates with the exact tangent fit.
    let seeds = &md[md.find("## Optimisers over seeds").expect("seeds section")..];
    assert!(
        seeds.contains("| hill-climb | optimiser/hill-climb | 2 |"),
        "{seeds}"
    );
    let diagnostics = &md[md.find("## BGPS diagnostics").expect("BGPS diagnostics")..];
    assert!(
        diagnostics.contains("| bgps-tangent | 4 |"),
        "{diagnostics}"
    );
    // Two LSTM depths (1 and 2): the depth table has both, and says the paper's comparison needs 3+.
    let depth = &md[md.find("## Clone: LSTM depth").expect("depth section")..];
    assert!(
        depth.contains("| lstm | 1 | 32 |") && depth.contains("| lstm | 2 | 32 |"),
        "{depth}"
    );
    let notes = report.notes.join("\n");
    assert!(notes.contains("no run \"no-such-run\""), "{notes}");

    // The ready-made views agree with the tables they summarise.
    let summary = sql(
        &lake,
        "SELECT run, rollouts, failed FROM run_summary WHERE run LIKE 'vacuum-%'",
    )
    .unwrap();
    assert_eq!(summary.height(), 1);
    assert_eq!(f64_column(&summary, "failed").unwrap(), vec![Some(1.0)]);
    let progress = sql(&lake, "SELECT count(*) AS n FROM optimiser_progress").unwrap();
    let candidates = sql(
        &lake,
        "SELECT count(*) AS n FROM optimiser WHERE role = 'candidate'",
    )
    .unwrap();
    assert_eq!(
        f64_column(&progress, "n").unwrap(),
        f64_column(&candidates, "n").unwrap()
    );
    let depths = sql(
        &lake,
        "SELECT layers, min(final_test_loss) AS loss FROM learning_curves WHERE kind = 'lstm' GROUP BY layers ORDER BY layers",
    )
    .unwrap();
    assert_eq!(
        f64_column(&depths, "layers").unwrap(),
        vec![Some(1.0), Some(2.0)]
    );
    assert!(notes.contains("is not tested"), "{notes}");
    assert!(
        notes.contains("did not complete") && notes.contains("self-intersect"),
        "{notes}"
    );
}

#[test]
fn a_report_of_runs_the_lake_does_not_have_lists_the_runs_it_has() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    run_pipeline(&lake, "pipelines/examples/vacuum.yaml", &["sim.cycles=0.5"]).unwrap();
    let err = build_report(&lake, &["nothing-*".to_string()], &tmp.path().join("r")).unwrap_err();
    assert!(matches!(err, ReportError::NoRuns { .. }));
    assert!(err.to_string().contains("vacuum-"), "{err}");
    // A report of a run without clones, optimisers or validation still has its trajectory and notes.
    let report = build_report(&lake, &["vacuum-*".to_string()], &tmp.path().join("r")).unwrap();
    let names: Vec<&str> = report.figures.iter().map(|f| f.name.as_str()).collect();
    assert!(
        names.contains(&"trajectories") && names.contains(&"outline-strip"),
        "{names:?}"
    );
    assert!(
        report.notes.iter().any(|n| n.contains("no surface forces")),
        "{:?}",
        report.notes
    );
    assert!(
        report.notes.iter().any(|n| n.contains("no model/* steps")),
        "{:?}",
        report.notes
    );
}
