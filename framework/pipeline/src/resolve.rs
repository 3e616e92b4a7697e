//! Resolution: a pipeline file plus overrides becomes one or more fully checked runs. Every problem is
//! collected (unknown plugins with suggestions, config fields with file/line/column, dangling or cyclic
//! references, missing inputs) before anything runs.

use crate::overrides::{
    Override, expand_wildcards, has_wildcard, parse_override, set_path, sweep_values,
};
use crate::source::Source;
use crate::spec::{InputRefs, PipelineSpec, StepSpec};
use crate::{Diagnostic, Origin, PipelineError, Result};
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use wriggler_plugin::hash::content_hash;
use wriggler_plugin::{
    ConfigPath, DynPlugin, Inputs, Outputs, PluginKind, PreparedStep, Registry, many_key,
};

/// How to load a pipeline.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// `path=value` overrides, in order (later ones win).
    pub overrides: Vec<String>,
    /// Allow more than one run (sweeps).
    pub multirun: bool,
    /// The most runs a sweep may expand to (default [`DEFAULT_MAX_RUNS`]).
    pub max_runs: Option<usize>,
}

/// The most runs a sweep expands to unless `--max-runs` says otherwise.
pub const DEFAULT_MAX_RUNS: usize = 10_000;

/// One step, resolved: plugin found, config typed, checked and defaulted (once: the runner runs the prepared
/// step), inputs wired.
#[derive(Clone, Serialize)]
pub struct ResolvedStep {
    /// Step id.
    pub id: String,
    /// Plugin id `kind/name`.
    pub plugin: String,
    /// What the step is for.
    pub description: Option<String>,
    /// The config with every default filled in.
    pub config: Value,
    /// Input slot → (producing step, its output slot).
    pub inputs: BTreeMap<String, (String, String)>,
    /// The step's seed.
    pub seed: u64,
    /// The config in its plugin's type, checked: what the runner runs.
    #[serde(skip)]
    pub prepared: Arc<dyn PreparedStep>,
}

impl std::fmt::Debug for ResolvedStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResolvedStep")
            .field("id", &self.id)
            .field("plugin", &self.plugin)
            .field("description", &self.description)
            .field("config", &self.config)
            .field("inputs", &self.inputs)
            .field("seed", &self.seed)
            .finish()
    }
}

/// Steps are equal when their plugin, config, wiring and seed are: the prepared step is the config, typed.
impl PartialEq for ResolvedStep {
    fn eq(&self, other: &Self) -> bool {
        self.id == other.id
            && self.plugin == other.plugin
            && self.description == other.description
            && self.config == other.config
            && self.inputs == other.inputs
            && self.seed == other.seed
    }
}

/// One run of a pipeline: one combination of the sweep, fully checked.
#[derive(Clone, Debug, Serialize)]
pub struct ResolvedRun {
    /// Pipeline name.
    pub name: String,
    /// The pipeline file.
    pub file: PathBuf,
    /// Index of this combination among `total`.
    pub index: usize,
    /// Number of runs the sweep expands to.
    pub total: usize,
    /// The sweep values of this combination (path, value).
    pub assignments: Vec<(String, Value)>,
    /// The overrides as typed.
    pub overrides: Vec<String>,
    /// Pipeline description.
    pub description: Option<String>,
    /// Master seed.
    pub seed: u64,
    /// Steps in execution order (every step after the steps it consumes).
    pub steps: Vec<ResolvedStep>,
    /// Content hash of the resolved configuration (steps, configs, inputs, seeds).
    pub config_hash: String,
    /// Run id: `<name>-<hash prefix>`.
    pub run_id: String,
}

/// Loads, expands and checks a pipeline. Returns one run, or one per sweep combination.
pub fn load(path: &Path, registry: &Registry, options: &LoadOptions) -> Result<Vec<ResolvedRun>> {
    let source = Source::load(path)?;
    let mut diagnostics = Vec::new();
    let mut base = source.tree.clone();
    let mut origins: Vec<(ConfigPath, String)> = Vec::new();
    let mut axes: Vec<(ConfigPath, Vec<Value>, String)> = Vec::new();

    let mut parsed: Vec<Override> = Vec::new();
    for text in &options.overrides {
        let refused = |message: String| Diagnostic {
            origin: Origin::Override(text.clone()),
            path: String::new(),
            message,
        };
        match parse_override(text, &base) {
            Ok(o) if has_wildcard(&o.path) => {
                let matches = expand_wildcards(&o.path, &base);
                if matches.is_empty() {
                    diagnostics.push(refused(format!(
                        "`{}` matches no value the pipeline writes (a `*` override changes values, it adds none)",
                        o.path
                    )));
                } else if o.values.len() > 1 {
                    diagnostics.push(refused(format!(
                        "`{}` has a `*`, so it takes one value, not a sweep of {}",
                        o.path,
                        o.values.len()
                    )));
                } else {
                    parsed.extend(
                        matches
                            .into_iter()
                            .map(|path| Override { path, ..o.clone() }),
                    );
                }
            }
            Ok(o) => parsed.push(o),
            Err(message) => diagnostics.push(refused(message)),
        }
    }
    for o in &parsed {
        origins.push((o.path.clone(), o.text.clone()));
        if o.values.len() == 1
            && let Err(message) = set_path(&mut base, &o.path, o.values[0].clone())
        {
            diagnostics.push(override_diag(o, message));
        }
    }
    // The sweep block is read after single-valued overrides, so that it can be overridden too.
    if let Some(Value::Object(sweep)) = base.as_object_mut().and_then(|m| m.remove("sweep")) {
        for (key, raw) in sweep {
            let axis_path = ConfigPath::parse(&key);
            let origin_path = ConfigPath::root().key("sweep").key(key.clone());
            match sweep_values(&raw) {
                Ok(values) => axes.push((axis_path, values, key.clone())),
                Err(message) => diagnostics.push(Diagnostic {
                    origin: source.origin_of(&origin_path, false),
                    path: origin_path.to_string(),
                    message,
                }),
            }
        }
    }
    // An override of a swept path replaces that axis: with one value it pins it, with several it re-sweeps it.
    for o in &parsed {
        axes.retain(|(p, _, _)| p != &o.path);
        if o.values.len() > 1 {
            axes.push((o.path.clone(), o.values.clone(), o.text.clone()));
        }
    }
    let total = axes
        .iter()
        .try_fold(1usize, |n, (_, v, _)| n.checked_mul(v.len()));
    let max_runs = options.max_runs.unwrap_or(DEFAULT_MAX_RUNS);
    let Some(total) = total.filter(|&n| n <= max_runs) else {
        let sizes: Vec<String> = axes
            .iter()
            .map(|(p, v, _)| format!("{p} ({} values)", v.len()))
            .collect();
        let count = total.map_or("more than 2^64".to_string(), |n| n.to_string());
        return Err(PipelineError::Invalid(vec![Diagnostic {
            origin: Origin::Whole(path.to_path_buf()),
            path: String::new(),
            message: format!(
                "the sweep would make {count} runs over {}, more than the {max_runs} allowed; \
                 narrow it or raise --max-runs",
                sizes.join(" x ")
            ),
        }]));
    };
    if total > 1 && !options.multirun {
        let names: Vec<String> = axes
            .iter()
            .map(|(p, v, _)| format!("{p} ({} values)", v.len()))
            .collect();
        diagnostics.push(Diagnostic {
            origin: Origin::Whole(path.to_path_buf()),
            path: String::new(),
            message: format!(
                "the sweep expands to {total} runs over {}; pass --multirun to run them all",
                names.join(" x ")
            ),
        });
    }
    if !diagnostics.is_empty() {
        return Err(PipelineError::Invalid(diagnostics));
    }

    let mut runs = Vec::new();
    for index in 0..total {
        let mut tree = base.clone();
        let mut assignments = Vec::new();
        let mut rest = index;
        // The last axis varies fastest, as in Hydra's multirun listing.
        let mut picks = vec![0; axes.len()];
        for (a, (_, values, _)) in axes.iter().enumerate().rev() {
            picks[a] = rest % values.len();
            rest /= values.len();
        }
        for (a, (axis_path, values, _)) in axes.iter().enumerate() {
            let value = values[picks[a]].clone();
            if let Err(message) = set_path(&mut tree, axis_path, value.clone()) {
                diagnostics.push(Diagnostic {
                    origin: Origin::Whole(path.to_path_buf()),
                    path: axis_path.to_string(),
                    message,
                });
            }
            assignments.push((axis_path.to_string(), value));
        }
        let context = Context {
            source: &source,
            origins: &origins,
            registry,
        };
        match context.resolve(&tree) {
            Ok(mut run) => {
                run.index = index;
                run.total = total;
                run.assignments = assignments;
                run.overrides = options.overrides.clone();
                runs.push(run);
            }
            Err(found) => {
                for d in found {
                    if !diagnostics.contains(&d) {
                        diagnostics.push(d);
                    }
                }
            }
        }
    }
    if diagnostics.is_empty() {
        Ok(runs)
    } else {
        Err(PipelineError::Invalid(diagnostics))
    }
}

fn override_diag(o: &Override, message: String) -> Diagnostic {
    Diagnostic {
        origin: Origin::Override(o.text.clone()),
        path: o.path.to_string(),
        message,
    }
}

struct Context<'a> {
    source: &'a Source,
    origins: &'a [(ConfigPath, String)],
    registry: &'a Registry,
}

impl Context<'_> {
    /// Where a value at `path` came from: an override that set it (or a parent of it), else the file.
    fn origin(&self, path: &ConfigPath, prefer_key: bool) -> Origin {
        let starts_with = |long: &ConfigPath, short: &ConfigPath| long.0.starts_with(&short.0);
        if let Some((_, text)) = self
            .origins
            .iter()
            .rev()
            .find(|(p, _)| starts_with(path, p))
        {
            return Origin::Override(text.clone());
        }
        if !self.source.has(path)
            && let Some((_, text)) = self
                .origins
                .iter()
                .rev()
                .find(|(p, _)| starts_with(p, path))
        {
            return Origin::Override(text.clone());
        }
        self.source.origin_of(path, prefer_key)
    }

    fn diag(&self, path: &ConfigPath, message: impl Into<String>, prefer_key: bool) -> Diagnostic {
        Diagnostic {
            origin: self.origin(path, prefer_key),
            path: path.to_string(),
            message: message.into(),
        }
    }

    fn resolve(&self, tree: &Value) -> std::result::Result<ResolvedRun, Vec<Diagnostic>> {
        let spec: PipelineSpec = serde_path_to_error::deserialize(tree).map_err(|err| {
            let path = ConfigPath::from_serde(err.path());
            let message = err.into_inner().to_string();
            vec![self.diag(&path, message, true)]
        })?;
        let mut diagnostics = Vec::new();
        let name = spec.name.clone().unwrap_or_else(|| {
            self.source
                .path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
        // Run folders are named after the pipeline; a name the file system cannot hold fails only when the
        // run is written, so it is refused here.
        if name.len() > MAX_NAME_BYTES {
            return Err(vec![self.diag(
                &ConfigPath::parse("name"),
                format!(
                    "the pipeline's name is {} bytes long; run folders are named after it, so at most {MAX_NAME_BYTES}",
                    name.len()
                ),
                true,
            )]);
        }
        let written_name = name.clone();
        let name: String = name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        if spec.steps.is_empty() {
            diagnostics.push(self.diag(
                &ConfigPath::parse("steps"),
                "a pipeline needs at least one step",
                true,
            ));
        }

        let steps_path = ConfigPath::root().key("steps");
        let mut plugins: HashMap<&str, &'static dyn DynPlugin> = HashMap::new();
        let mut prepared: HashMap<&str, Arc<dyn PreparedStep>> = HashMap::new();
        for (id, step) in &spec.steps {
            let step_path = steps_path.key(id.clone());
            if id.is_empty()
                || !id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                diagnostics.push(self.diag(
                    &step_path,
                    "step ids may use letters, digits, `-` and `_` only",
                    true,
                ));
            }
            let Some(plugin) = self.lookup(&step.uses, &step_path.key("uses"), &mut diagnostics)
            else {
                continue;
            };
            plugins.insert(id, plugin);
            match plugin.prepare(&step.config) {
                Ok(step) => {
                    prepared.insert(id, step);
                }
                Err(issue) => {
                    let path = step_path.key("config").join(&issue.path);
                    let unknown_field = issue.message.starts_with("unknown field");
                    let mut d = self.diag(&path, issue.message.clone(), unknown_field);
                    if unknown_field && let Some(field) = unknown_field_name(&issue.message) {
                        // serde reports unknown fields at the enclosing map; point at the key itself.
                        let key_path = path.key(field.to_string());
                        if self.source.has(&key_path)
                            || self.origins.iter().any(|(p, _)| p == &key_path)
                        {
                            d.origin = self.origin(&key_path, true);
                        }
                    }
                    diagnostics.push(d);
                }
            }
        }

        // Inputs: declared slots, existing steps and outputs, matching types, required ones connected.
        let mut wiring: HashMap<&str, BTreeMap<String, (String, String)>> = HashMap::new();
        for (id, step) in &spec.steps {
            let Some(plugin) = plugins.get(id.as_str()) else {
                continue;
            };
            let inputs_path = steps_path.key(id.clone()).key("inputs");
            let declared = plugin.inputs();
            let mut wired = BTreeMap::new();
            for (slot, refs) in &step.inputs {
                let slot_path = inputs_path.key(slot.clone());
                let Some(slot_spec) = declared.iter().find(|s| s.name == slot) else {
                    let names: Vec<&str> = declared.iter().map(|s| s.name).collect();
                    diagnostics.push(self.diag(
                        &slot_path,
                        format!(
                            "{} has no input `{slot}` (inputs: {})",
                            plugin.id(),
                            list_or_none(&names)
                        ),
                        true,
                    ));
                    continue;
                };
                let references: Vec<(String, ConfigPath, &String)> = match refs {
                    InputRefs::One(r) => vec![(slot.clone(), slot_path.clone(), r)],
                    InputRefs::Many(_) if !slot_spec.many => {
                        diagnostics.push(self.diag(
                            &slot_path,
                            format!(
                                "input `{slot}` takes one reference, `{slot}: <step>.<output>`"
                            ),
                            false,
                        ));
                        continue;
                    }
                    InputRefs::Many(list) if list.is_empty() => {
                        diagnostics.push(self.diag(
                            &slot_path,
                            format!("input `{slot}`: the list is empty"),
                            false,
                        ));
                        continue;
                    }
                    InputRefs::Many(list) => list
                        .iter()
                        .enumerate()
                        .map(|(i, r)| (many_key(slot, i), slot_path.index(i), r))
                        .collect(),
                };
                for (key, here, reference) in references {
                    let key = if slot_spec.many && matches!(refs, InputRefs::One(_)) {
                        many_key(slot, 0)
                    } else {
                        key
                    };
                    let (target, output) = match reference.split_once('.') {
                        Some((t, o)) => (t.to_string(), Some(o.to_string())),
                        None => (reference.clone(), None),
                    };
                    if target == *id {
                        diagnostics.push(self.diag(
                            &here,
                            format!("step `{id}` cannot consume its own output"),
                            false,
                        ));
                        continue;
                    }
                    let Some(producer) = plugins.get(target.as_str()) else {
                        if !spec.steps.contains_key(&target) {
                            let ids: Vec<&str> = spec.steps.keys().map(String::as_str).collect();
                            diagnostics.push(self.diag(
                                &here,
                                format!(
                                    "reference `{reference}`: no step `{target}`{}",
                                    suggest(&target, &ids)
                                ),
                                false,
                            ));
                        }
                        continue;
                    };
                    let outputs = producer.outputs();
                    let output = match output {
                        Some(o) => o,
                        None => {
                            let matching: Vec<_> =
                                outputs.iter().filter(|s| s.ty == slot_spec.ty).collect();
                            if matching.len() == 1 {
                                matching[0].name.to_string()
                            } else {
                                diagnostics.push(self.diag(
                                &here,
                                format!(
                                    "reference `{reference}`: say which output, `{target}.<output>`"
                                ),
                                false,
                            ));
                                continue;
                            }
                        }
                    };
                    let Some(out_spec) = outputs.iter().find(|s| s.name == output) else {
                        let names: Vec<&str> = outputs.iter().map(|s| s.name).collect();
                        diagnostics.push(self.diag(
                            &here,
                            format!(
                                "step `{target}` ({}) has no output `{output}` (outputs: {})",
                                producer.id(),
                                list_or_none(&names)
                            ),
                            false,
                        ));
                        continue;
                    };
                    if out_spec.ty != slot_spec.ty {
                        diagnostics.push(self.diag(
                            &here,
                            format!(
                                "input `{slot}` takes a {}, but `{target}.{output}` is a {}",
                                slot_spec.ty, out_spec.ty
                            ),
                            false,
                        ));
                        continue;
                    }
                    wired.insert(key, (target, output));
                }
            }
            for slot in declared.iter().filter(|s| s.required) {
                if !step.inputs.contains_key(slot.name) {
                    diagnostics.push(self.diag(
                        &steps_path.key(id.clone()),
                        format!("required input `{}` ({}) is not connected: add `inputs: {{{}: <step>.<output>}}`", slot.name, slot.ty, slot.name),
                        true,
                    ));
                }
            }
            if let Some(prepared) = prepared.get(id.as_str())
                && let Err(issue) = prepared.check_wiring(&connected(step))
            {
                let path = steps_path.key(id.clone()).key("config").join(&issue.path);
                diagnostics.push(self.diag(&path, issue.message, true));
            }
            wiring.insert(id, wired);
        }

        let order = match topological_order(&spec, &wiring) {
            Ok(order) => order,
            Err(cycle) => {
                diagnostics.push(self.diag(
                    &steps_path,
                    format!(
                        "steps form a cycle through their inputs: {}",
                        cycle.join(" -> ")
                    ),
                    true,
                ));
                Vec::new()
            }
        };
        if !diagnostics.is_empty() {
            return Err(diagnostics);
        }
        // What can be checked only against another step's output, when the producer's configuration alone
        // determines it (a gait written in the file): the checks `run` would otherwise meet at the first step.
        let mut known: BTreeMap<&str, Outputs> = BTreeMap::new();
        for id in &order {
            let step = &prepared[*id];
            let mut inputs = Inputs::new();
            for (slot, (producer, output)) in wiring.get(*id).into_iter().flatten() {
                if let Some(artifact) = known.get(producer.as_str()).and_then(|o| o.get(output)) {
                    inputs.insert(slot.clone(), artifact.clone());
                }
            }
            if let Err(issue) = step.check_inputs(&inputs, &connected(&spec.steps[*id])) {
                let path = steps_path
                    .key(id.to_string())
                    .key("config")
                    .join(&issue.path);
                diagnostics.push(self.diag(&path, issue.message, true));
            }
            if let Some(outputs) = step.known_outputs() {
                known.insert(id, outputs);
            }
        }
        if !diagnostics.is_empty() {
            return Err(diagnostics);
        }

        let steps: Vec<ResolvedStep> = order
            .iter()
            .map(|id| {
                let step = &spec.steps[*id];
                ResolvedStep {
                    id: id.to_string(),
                    plugin: plugins[*id].id(),
                    description: step.description.clone(),
                    config: prepared[*id].config().clone(),
                    inputs: wiring.remove(*id).unwrap_or_default(),
                    seed: step.seed.unwrap_or_else(|| derive_seed(spec.seed, id)),
                    prepared: prepared[*id].clone(),
                }
            })
            .collect();
        // The name as written, not its file-system form: two names that differ only in characters the run
        // id replaces by `-` (unicode, spaces) make different runs.
        let config_hash =
            content_hash(&json!({"name": written_name, "seed": spec.seed, "steps": steps}));
        let run_id = format!("{name}-{}", &config_hash[..10]);
        Ok(ResolvedRun {
            name,
            file: self.source.path.clone(),
            index: 0,
            total: 1,
            assignments: Vec::new(),
            overrides: Vec::new(),
            description: spec.description.clone(),
            seed: spec.seed,
            steps,
            config_hash,
            run_id,
        })
    }

    fn lookup(
        &self,
        uses: &str,
        path: &ConfigPath,
        diagnostics: &mut Vec<Diagnostic>,
    ) -> Option<&'static dyn DynPlugin> {
        if let Some(plugin) = self.registry.get(uses) {
            return Some(plugin);
        }
        let ids = self.registry.ids();
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        let message = match uses.split_once('/') {
            None => format!("`{uses}` is not `kind/name`{}", suggest(uses, &ids)),
            Some((kind, _)) if PluginKind::parse(kind).is_none() => {
                let kinds: Vec<&str> = PluginKind::ALL.iter().map(|k| k.as_str()).collect();
                format!(
                    "unknown plugin kind `{kind}` (kinds: {}){}",
                    kinds.join(", "),
                    suggest(uses, &ids)
                )
            }
            Some(_) => format!("unknown plugin `{uses}`{}", suggest(uses, &ids)),
        };
        diagnostics.push(self.diag(path, message, false));
        None
    }
}

/// How many references each connected input slot of `step` has.
fn connected(step: &StepSpec) -> BTreeMap<String, usize> {
    step.inputs
        .iter()
        .map(|(slot, refs)| (slot.clone(), refs.len()))
        .collect()
}

/// Steps ordered so that each comes after the steps it consumes; file order breaks ties. On a cycle, returns
/// the steps on it.
fn topological_order<'a>(
    spec: &'a PipelineSpec,
    wiring: &HashMap<&str, BTreeMap<String, (String, String)>>,
) -> std::result::Result<Vec<&'a str>, Vec<String>> {
    let ids: Vec<&str> = spec.steps.keys().map(String::as_str).collect();
    let deps = |id: &str| -> Vec<String> {
        wiring
            .get(id)
            .map(|w| w.values().map(|(t, _)| t.clone()).collect())
            .unwrap_or_default()
    };
    let mut done: Vec<&str> = Vec::new();
    while done.len() < ids.len() {
        let next = ids
            .iter()
            .find(|id| !done.contains(id) && deps(id).iter().all(|d| done.contains(&d.as_str())));
        match next {
            Some(id) => done.push(id),
            None => {
                let stuck: Vec<String> = ids
                    .iter()
                    .filter(|id| !done.contains(id))
                    .map(|s| s.to_string())
                    .collect();
                let mut cycle = vec![stuck[0].clone()];
                // Walk dependencies among the stuck steps until one repeats.
                loop {
                    let last = cycle.last().unwrap().clone();
                    let Some(next) = deps(&last).into_iter().find(|d| stuck.contains(d)) else {
                        break;
                    };
                    let seen = cycle.contains(&next);
                    cycle.push(next);
                    if seen {
                        break;
                    }
                }
                return Err(cycle);
            }
        }
    }
    Ok(done)
}

/// The step seed: the first 8 bytes of SHA-256 of `"<seed>/<step id>"`.
pub fn derive_seed(seed: u64, step_id: &str) -> u64 {
    let hash = content_hash(&format!("{seed}/{step_id}"));
    u64::from_str_radix(&hash[..16], 16).expect("hex digits")
}

fn unknown_field_name(message: &str) -> Option<&str> {
    let rest = message.strip_prefix("unknown field `")?;
    rest.split('`').next()
}

/// The longest pipeline name, in bytes (run folders are `<name>-<hash>`, and file names stop at 255).
const MAX_NAME_BYTES: usize = 200;

fn list_or_none(names: &[&str]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// ", did you mean `x`?" for the nearest candidates, or nothing.
fn suggest(wrong: &str, candidates: &[&str]) -> String {
    let mut scored: Vec<(usize, &str)> = candidates
        .iter()
        .map(|c| (strsim::levenshtein(wrong, c), *c))
        .filter(|(d, c)| *d <= (c.len().max(wrong.len()) / 3).max(2))
        .collect();
    scored.sort();
    let best: Vec<String> = scored
        .iter()
        .take(3)
        .map(|(_, c)| format!("`{c}`"))
        .collect();
    if best.is_empty() {
        String::new()
    } else {
        format!("; did you mean {}?", best.join(" or "))
    }
}
