//! The registry lists every plugin of every plugin crate (inventory drops unlinked crates silently).

use wriggler_tests::registry;

#[test]
fn every_plugin_crate_registers_its_plugins() {
    let registry = registry();
    let crates = registry.crates();
    for krate in wriggler::PLUGIN_CRATES {
        assert!(
            crates.contains(krate),
            "plugin crate {krate} registered nothing (not linked?)"
        );
    }
    assert_eq!(
        crates.len(),
        wriggler::PLUGIN_CRATES.len(),
        "unlisted plugin crates: {crates:?}"
    );
    let ids = registry.ids();
    for id in ["gait/parametric", "solver/kinematic", "analysis/summary"] {
        assert!(ids.iter().any(|i| i == id), "{id} missing from {ids:?}");
    }
}

#[test]
fn json_description_lists_config_fields_with_types_and_defaults() {
    let described = registry().describe();
    let kinematic = described
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["id"] == "solver/kinematic")
        .expect("solver/kinematic described");
    assert_eq!(kinematic["kind"], "solver");
    let fields = kinematic["config"].as_array().unwrap();
    let field = |name: &str| {
        fields
            .iter()
            .find(|f| f["name"] == name)
            .unwrap_or_else(|| panic!("no field {name}: {fields:#?}"))
    };
    assert_eq!(field("cycles")["default"], 2.0);
    assert_eq!(field("cycles")["type"], "number");
    assert_eq!(field("solver.steps_per_cycle")["default"], 200);
    assert_eq!(field("solver.body.segments")["default"], 12);
    assert!(
        field("solver.record_every")["description"]
            .as_str()
            .unwrap()
            .contains("frame")
    );
    assert_eq!(kinematic["inputs"][0]["name"], "gait");
    assert_eq!(kinematic["outputs"][0]["type"], "rollouts");
}

/// The workspace's crates under `folder` (`framework` or `plugins`): (manifest path, package name).
fn workspace_crates(folder: &str) -> Vec<(std::path::PathBuf, String)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut crates = Vec::new();
    for entry in std::fs::read_dir(root.join(folder)).unwrap() {
        let manifest = entry.unwrap().path().join("Cargo.toml");
        let Ok(text) = std::fs::read_to_string(&manifest) else {
            continue;
        };
        let name = text
            .lines()
            .find_map(|l| l.strip_prefix("name = \""))
            .and_then(|l| l.strip_suffix('"'))
            .unwrap_or_else(|| panic!("{}: no package name", manifest.display()))
            .to_string();
        crates.push((manifest, name));
    }
    assert!(!crates.is_empty(), "no crates under {folder}");
    crates
}

/// The crates a manifest depends on, in any dependency section (`name.workspace = true`, `name = ...`).
fn dependencies(manifest: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(manifest).unwrap();
    let mut section = String::new();
    let mut out = Vec::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with('[') {
            section = line.trim_matches(['[', ']']).to_string();
        } else if section.ends_with("dependencies")
            && let Some((key, _)) = line.split_once('=')
        {
            out.push(key.trim().trim_end_matches(".workspace").to_string());
        }
    }
    out
}

#[test]
fn no_framework_crate_depends_on_a_plugin_crate() {
    let plugins: Vec<String> = workspace_crates("plugins")
        .into_iter()
        .map(|(_, name)| name)
        .collect();
    assert!(
        plugins.iter().any(|p| p == "wriggler-optimise"),
        "{plugins:?}"
    );
    for (manifest, name) in workspace_crates("framework") {
        let deps = dependencies(&manifest);
        if name == "wriggler-cli" {
            // The reader sees the dependencies a framework crate has.
            assert!(deps.iter().any(|d| d == "wriggler-pipeline"), "{deps:?}");
        }
        for dep in deps {
            assert!(
                !plugins.contains(&dep),
                "framework crate {name} ({}) depends on the plugin crate {dep}",
                manifest.display()
            );
        }
    }
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn the_framework_names_no_table_a_plugin_registers() {
    wriggler::link_all();
    let framework: Vec<String> = workspace_crates("framework")
        .into_iter()
        .map(|(_, name)| name)
        .collect();
    let plugin_tables: Vec<&str> = wriggler_lake::tables()
        .into_iter()
        .filter(|t| !framework.iter().any(|f| f == t.crate_name))
        .map(|t| t.name)
        .collect();
    for table in ["training", "episodes", "validation", "surrogate_accuracy"] {
        assert!(
            plugin_tables.contains(&table),
            "{table} not registered: {plugin_tables:?}"
        );
    }
    let mut files = Vec::new();
    rust_files(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../framework"),
        &mut files,
    );
    // A plugin kind's name may equal a table's (`optimiser`): the kind is the framework's own word.
    let kinds: Vec<&str> = wriggler_plugin::PluginKind::ALL
        .iter()
        .map(|k| k.as_str())
        .collect();
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        for table in plugin_tables.iter().filter(|t| !kinds.contains(t)) {
            for quoted in [format!("\"{table}\""), format!("FROM {table}")] {
                assert!(
                    !text.contains(&quoted),
                    "{} names the plugin table {table} ({quoted})",
                    file.display()
                );
            }
        }
    }
}

#[test]
fn every_registered_table_and_view_answers_on_an_empty_lake_with_zero_rows() {
    wriggler::link_all();
    let dir = tempfile::tempdir().unwrap();
    let lake = wriggler_lake::Lake::open(dir.path()).unwrap();
    let tables = wriggler_lake::tables();
    assert!(tables.len() >= 14, "{} tables", tables.len());
    for doc in tables {
        let frame = wriggler_lake::sql(&lake, &format!("SELECT * FROM {}", doc.name))
            .unwrap_or_else(|e| panic!("{}: {e}", doc.name));
        assert_eq!(frame.height(), 0, "{}", doc.name);
        assert_eq!(
            frame.width(),
            (doc.schema)().fields().len() + 2,
            "{}: its columns and run, shard",
            doc.name
        );
    }
    for view in wriggler_lake::views() {
        let frame = wriggler_lake::sql(&lake, &format!("SELECT * FROM {}", view.name))
            .unwrap_or_else(|e| panic!("view {}: {e}", view.name));
        assert_eq!(frame.height(), 0, "view {}", view.name);
    }
}
