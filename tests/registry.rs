//! The registry lists every plugin of every plugin crate (inventory drops unlinked crates silently).

use wriggler_tests::registry;

#[test]
fn every_plugin_crate_registers_its_plugins() {
    let registry = registry();
    let crates = registry.crates();
    for krate in wriggler_plugins::PLUGIN_CRATES {
        assert!(
            crates.contains(krate),
            "plugin crate {krate} registered nothing (not linked?)"
        );
    }
    assert_eq!(
        crates.len(),
        wriggler_plugins::PLUGIN_CRATES.len(),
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
