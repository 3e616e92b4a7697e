//! Integration tests of wriggler: the registry, every pipeline file, invalid-pipeline fixtures, and runs
//! through the lake read back by independent readers (the `mcap` crate, polars, the `parquet` crate, the
//! Python Rerun SDK).
//!
//! This library holds the helpers every test file shares.

use std::path::Path;
use wriggler_lake::Lake;
use wriggler_pipeline::{LoadOptions, RunOptions, load, run};
use wriggler_plugin::Registry;

/// The registry, with every plugin crate linked (panics on duplicate plugins).
pub fn registry() -> &'static Registry {
    wriggler::link_all();
    Registry::global().expect("no duplicate plugins")
}

/// `path` (relative to the repository root) as an absolute path.
pub fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path)
        .display()
        .to_string()
}

/// Run options without progress output.
pub fn quiet() -> RunOptions {
    RunOptions {
        quiet: true,
        ..RunOptions::default()
    }
}

/// Runs the first run of the pipeline `file` (relative to the repository root) with `overrides` into
/// `lake`: its run id, or the run id and the error.
pub fn run_pipeline(
    lake: &Lake,
    file: &str,
    overrides: &[&str],
) -> Result<String, (String, String)> {
    let options = LoadOptions {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        multirun: false,
        ..LoadOptions::default()
    };
    let resolved = load(Path::new(&repo(file)), registry(), &options)
        .expect("the pipeline loads")
        .remove(0);
    run(&resolved, lake, registry(), &quiet())
        .map(|o| o.run_id)
        .map_err(|e| (resolved.run_id.clone(), e.to_string()))
}
