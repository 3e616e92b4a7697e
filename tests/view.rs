//! `wriggler view`'s recordings read back with the Rerun SDK for Python of the same version (an independent
//! reader): entity paths, row counts per entity, instance counts, and failed or field-less rollouts.
//!
//! `cargo wriggler test` provides that Python as `WRIGGLER_RERUN_PYTHON`; without it (plain `cargo test`)
//! these tests say so and pass vacuously.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use wriggler_lake::Lake;
use wriggler_tests::run_pipeline;
use wriggler_view::{RERUN_SDK_VERSION, ViewError, select, write_recording};

/// The SDK's inventory of a recording, or `None` when no Rerun Python is configured.
fn inventory(rrd: &Path) -> Option<Value> {
    let Some(python) = std::env::var_os("WRIGGLER_RERUN_PYTHON").map(PathBuf::from) else {
        eprintln!(
            "WRIGGLER_RERUN_PYTHON is not set (run `cargo wriggler test`): recording not read back"
        );
        return None;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("rrd_inventory.py");
    let out = Command::new(&python).arg(script).arg(rrd).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn entity<'a>(inv: &'a Value, path: &str) -> &'a Value {
    let e = &inv["entities"][format!("/{path}")];
    assert!(
        !e.is_null(),
        "no entity /{path}; have {:?}",
        inv["entities"]
            .as_object()
            .unwrap()
            .keys()
            .collect::<Vec<_>>()
    );
    e
}

#[test]
fn a_cfd_rollout_is_recorded_with_outline_forces_scalars_and_vorticity() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    // A fifth of a cycle of the quickstart as written: eleven frames, two vorticity snapshots.
    let run_id = run_pipeline(&lake, "pipelines/quickstart.yaml", &["sim.cycles=0.2"]).unwrap();
    let sources = select(&lake, &run_id).unwrap();
    assert_eq!(sources.len(), 1);
    let id = sources[0].rollout_id.clone();
    // Selecting the rollout by its own id gives the same source.
    assert_eq!(select(&lake, &id).unwrap(), sources);
    let rrd = tmp.path().join("view.rrd");
    let views = write_recording(&sources, &rrd, &run_id).unwrap();
    assert_eq!(views[0].frames, 11);
    assert_eq!(views[0].field_snapshots, 2);
    assert!(views[0].force_scale.is_some_and(|s| s > 0.0));
    assert!(views[0].notes.is_empty(), "{:?}", views[0].notes);

    let Some(inv) = inventory(&rrd) else { return };
    assert_eq!(inv["version"], RERUN_SDK_VERSION);
    assert_eq!(inv["recordings"], 1);
    for path in [
        format!("world/{id}/outline"),
        format!("world/{id}/forces"),
        format!("world/{id}/com"),
        format!("world/{id}/heading"),
        format!("plots/displacement/{id}"),
        format!("plots/speed/{id}"),
        format!("plots/net_force/{id}"),
        format!("plots/heading/{id}"),
        format!("plots/joint_angles/{id}/j00"),
        format!("fields/{id}/outline"),
    ] {
        let e = entity(&inv, &path);
        assert_eq!(e["rows"], 11, "{path}: {e}");
        let timelines = e["timelines"].as_array().unwrap();
        assert!(
            timelines.contains(&Value::from("time")),
            "{path}: {timelines:?}"
        );
    }
    let vorticity = entity(&inv, &format!("fields/{id}/vorticity"));
    assert_eq!(vorticity["rows"], 2, "{vorticity}");
    // A closed 400-point outline is 401 points in one strip; 400 force arrows.
    let outline = entity(&inv, &format!("world/{id}/outline"));
    let strips = outline["components"]["LineStrips2D:strips"].as_u64();
    assert_eq!(strips, Some(1), "{outline}");
    assert_eq!(
        outline["first_element_points"]["LineStrips2D:strips"], 401,
        "{outline}"
    );
    let forces = entity(&inv, &format!("world/{id}/forces"));
    assert_eq!(forces["components"]["Arrows2D:vectors"], 400, "{forces}");
    assert_eq!(forces["components"]["Arrows2D:origins"], 400, "{forces}");
    for path in [
        format!("world/{id}"),
        format!("world/{id}/com_path"),
        format!("world/{id}/force_scale"),
        format!("info/{id}"),
    ] {
        let e = entity(&inv, &path);
        assert_eq!(e["rows"], 0, "{path}: {e}");
        assert!(e["static_rows"].as_u64().unwrap() >= 1, "{path}: {e}");
    }
}

#[test]
fn rollouts_of_several_runs_side_by_side_with_a_failed_one_and_no_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let good = run_pipeline(&lake, "pipelines/examples/vacuum.yaml", &["sim.cycles=1"]).unwrap();
    // Ten times the larva's amplitude curls the body through itself: a failed rollout.
    let failing = &["gait.amplitude=[0, 0, 22.5, -15, 0, 0]", "sim.cycles=1"];
    let (bad, _) = run_pipeline(&lake, "pipelines/examples/vacuum.yaml", failing).unwrap_err();
    let mut sources = select(&lake, &good).unwrap();
    sources.extend(select(&lake, &bad).unwrap());
    assert_eq!(sources.len(), 2);
    let rrd = tmp.path().join("views/both.rrd");
    let views = write_recording(&sources, &rrd, "both").unwrap();
    let failed = &views[1];
    assert!(
        failed
            .notes
            .iter()
            .any(|n| n.contains("failed") && n.contains("self-intersect")),
        "{:?}",
        failed.notes
    );
    for v in &views {
        assert!(
            v.notes.iter().any(|n| n.contains("no vorticity")),
            "{:?}",
            v.notes
        );
        assert_eq!(v.field_snapshots, 0);
    }
    // The vacuum solver computes no forces; the failed rollout stopped before its first frame.
    assert!(
        views[0]
            .notes
            .iter()
            .any(|n| n.contains("no surface forces")),
        "{:?}",
        views[0].notes
    );
    assert_eq!(views[0].frames, 51);
    assert_eq!(failed.frames, 0);
    assert!(
        failed.notes.iter().any(|n| n.contains("no frames")),
        "{:?}",
        failed.notes
    );

    let Some(inv) = inventory(&rrd) else { return };
    for v in &views {
        let id = &v.rollout_id;
        if v.frames > 0 {
            assert_eq!(
                entity(&inv, &format!("world/{id}/outline"))["rows"],
                v.frames
            );
        } else {
            assert!(inv["entities"][format!("/world/{id}/outline")].is_null());
        }
        assert!(inv["entities"][format!("/world/{id}/forces")].is_null());
        assert!(inv["entities"][format!("/fields/{id}/vorticity")].is_null());
        assert!(entity(&inv, &format!("info/{id}"))["static_rows"].as_u64() >= Some(1));
    }
}

#[test]
fn an_unknown_id_is_an_error_listing_the_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = Lake::open(tmp.path().join("lake")).unwrap();
    let good = run_pipeline(&lake, "pipelines/examples/vacuum.yaml", &["sim.cycles=0.5"]).unwrap();
    match select(&lake, "no-such-run") {
        Err(e @ ViewError::UnknownTarget { .. }) => {
            let message = e.to_string();
            assert!(
                message.contains("no-such-run") && message.contains(&good),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
}
