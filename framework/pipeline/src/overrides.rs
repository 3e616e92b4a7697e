//! Hydra-style command-line overrides (`-s steps.sim.config.cycles=4`) and sweep axes: a comma list
//! (`-s gait.omega=20,30`), a range (`range(1,4)` = 1, 2, 3) or the file's `sweep:` block. Each axis has
//! one or more values; the cartesian product of all axes is the set of runs. A path segment `*` matches every
//! key of a mapping (or item of a list) the pipeline writes there (`-s 'steps.*.config.*.config.grid.cells_per_length=96'`:
//! every nested solver's grid), [`expand_wildcards`].

use serde_json::Value;
use wriggler_plugin::{ConfigPath, PathSeg};

/// The top-level keys of a pipeline file; an override path starting with anything else is shorthand for
/// `steps.<step>.config.<rest>`.
const TOP_LEVEL: [&str; 5] = ["name", "description", "seed", "sweep", "steps"];

/// One parsed `-s path=value` override.
#[derive(Clone, Debug, PartialEq)]
pub struct Override {
    /// The text as typed.
    pub text: String,
    /// The target path (shorthand expanded).
    pub path: ConfigPath,
    /// One value, or several for a sweep axis.
    pub values: Vec<Value>,
}

/// Parses `path=value`; `value` is YAML (numbers, booleans, strings, `[flow, lists]`); top-level commas
/// or `range(start, stop[, step])` make a sweep axis.
pub fn parse_override(text: &str, tree: &Value) -> Result<Override, String> {
    let (path_text, value_text) = text
        .split_once('=')
        .ok_or_else(|| "expected PATH=VALUE, e.g. steps.sim.config.cycles=4".to_string())?;
    let path_text = path_text.trim();
    if path_text.is_empty() {
        return Err("empty path before `=`".into());
    }
    let path = expand_shorthand(ConfigPath::parse(path_text), tree);
    if let Some(PathSeg::Key(first)) = path.0.first()
        && !TOP_LEVEL.contains(&first.as_str())
    {
        return Err(unknown_head(first, tree));
    }
    let values = parse_values(value_text.trim())?;
    Ok(Override {
        text: text.to_string(),
        path,
        values,
    })
}

/// Why an override path cannot start with `first`: it is neither a top-level key nor a step, with the
/// closest step id when one is close.
fn unknown_head(first: &str, tree: &Value) -> String {
    let steps: Vec<&str> = tree
        .get("steps")
        .and_then(|s| s.as_object())
        .map(|m| m.keys().map(String::as_str).collect())
        .unwrap_or_default();
    let closest = steps
        .iter()
        .map(|s| (strsim::levenshtein(first, s), *s))
        .filter(|(d, s)| *d <= 2.max(s.len() / 3))
        .min();
    format!(
        "`{first}` is neither a step of this pipeline ({}){} nor a top-level key ({})",
        if steps.is_empty() {
            "it has none".to_string()
        } else {
            format!("steps: {}", steps.join(", "))
        },
        closest.map_or(String::new(), |(_, s)| format!("; did you mean `{s}`?")),
        TOP_LEVEL.join(", ")
    )
}

/// `gait.omega` → `steps.gait.config.omega` when `gait` is a step and not a top-level key (`*.cycles`: every
/// step's).
fn expand_shorthand(path: ConfigPath, tree: &Value) -> ConfigPath {
    if let Some(PathSeg::Key(first)) = path.0.first()
        && !TOP_LEVEL.contains(&first.as_str())
        && (first == WILDCARD || tree.get("steps").and_then(|s| s.get(first)).is_some())
    {
        let mut segs = vec![
            PathSeg::Key("steps".into()),
            PathSeg::Key(first.clone()),
            PathSeg::Key("config".into()),
        ];
        segs.extend(path.0[1..].iter().cloned());
        return ConfigPath(segs);
    }
    path
}

/// The values of one override or sweep entry written as text.
pub fn parse_values(text: &str) -> Result<Vec<Value>, String> {
    if let Some(args) = text
        .strip_prefix("range(")
        .and_then(|t| t.strip_suffix(')'))
    {
        return parse_range(args);
    }
    if text.trim_start().starts_with("range(") {
        return Err(format!(
            "`{text}`: a range is written range(start, stop) or range(start, stop, step), with its `)`"
        ));
    }
    let parts = split_top_level(text);
    parts.iter().map(|p| parse_scalar(p)).collect()
}

/// The values of one entry of the file's `sweep:` block: a list, or a string as in [`parse_values`].
pub fn sweep_values(value: &Value) -> Result<Vec<Value>, String> {
    match value {
        Value::Array(items) if items.is_empty() => {
            Err("a sweep axis needs at least one value".into())
        }
        Value::Array(items) => Ok(items.clone()),
        Value::String(text) => parse_values(text),
        other => Ok(vec![other.clone()]),
    }
}

fn parse_scalar(text: &str) -> Result<Value, String> {
    let text = text.trim();
    if text.is_empty() {
        return Ok(Value::String(String::new()));
    }
    let yaml: serde_yaml::Value =
        serde_yaml::from_str(text).map_err(|e| format!("value `{text}`: {e}"))?;
    if yaml.as_f64().is_some_and(|x| !x.is_finite()) {
        return Err(format!(
            "value `{text}` is not a finite number (.nan and .inf are not allowed)"
        ));
    }
    serde_json::to_value(yaml).map_err(|e| format!("value `{text}`: {e}"))
}

/// The most values one sweep axis may have: a range is refused before its values are made.
pub const MAX_AXIS_VALUES: usize = 1_000_000;

fn too_many(args: &str, count: i128) -> String {
    format!(
        "range({args}) has {count} values, more than the {MAX_AXIS_VALUES} one sweep axis may have"
    )
}

fn parse_range(args: &str) -> Result<Vec<Value>, String> {
    let nums: Vec<&str> = args.split(',').map(str::trim).collect();
    if !(2..=3).contains(&nums.len()) {
        return Err(format!(
            "range({args}): expected range(start, stop) or range(start, stop, step)"
        ));
    }
    let all_int = nums.iter().all(|n| n.parse::<i64>().is_ok());
    if all_int {
        let v: Vec<i64> = nums.iter().map(|n| n.parse().unwrap()).collect();
        let step = v.get(2).copied().unwrap_or(1);
        if step == 0 {
            return Err(format!("range({args}): step must not be 0"));
        }
        let span = (i128::from(v[1]) - i128::from(v[0])) / i128::from(step);
        if span > MAX_AXIS_VALUES as i128 {
            return Err(too_many(args, span));
        }
        let mut out = Vec::new();
        let mut x = v[0];
        while (step > 0 && x < v[1]) || (step < 0 && x > v[1]) {
            out.push(Value::from(x));
            x += step;
        }
        return nonempty(out, args);
    }
    let v: Vec<f64> = nums
        .iter()
        .map(|n| {
            n.parse::<f64>()
                .map_err(|_| format!("range({args}): `{n}` is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let step = v.get(2).copied().unwrap_or(1.0);
    if step == 0.0 || !step.is_finite() {
        return Err(format!("range({args}): step must be a non-zero number"));
    }
    // Count by index so that floating-point steps do not drift past the stop value.
    let span = ((v[1] - v[0]) / step - 1e-9).ceil().max(0.0);
    if span.is_nan() || span > MAX_AXIS_VALUES as f64 {
        return Err(too_many(args, span as i128));
    }
    let count = span as usize;
    nonempty(
        (0..count)
            .map(|i| Value::from(v[0] + i as f64 * step))
            .collect(),
        args,
    )
}

fn nonempty(values: Vec<Value>, args: &str) -> Result<Vec<Value>, String> {
    if values.is_empty() {
        Err(format!("range({args}) is empty"))
    } else {
        Ok(values)
    }
}

/// Splits at commas that are not inside brackets, braces or quotes.
fn split_top_level(text: &str) -> Vec<String> {
    let mut parts = Vec::new();
    let mut depth = 0i32;
    let mut quote: Option<char> = None;
    let mut current = String::new();
    for c in text.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => depth += 1,
            (None, ']' | '}') => depth -= 1,
            (None, ',') if depth == 0 => {
                parts.push(std::mem::take(&mut current));
                continue;
            }
            _ => {}
        }
        current.push(c);
    }
    parts.push(current);
    parts
}

/// The path segment that matches any key of a mapping or item of a list.
pub const WILDCARD: &str = "*";

/// Whether `path` has a [`WILDCARD`] segment.
pub fn has_wildcard(path: &ConfigPath) -> bool {
    path.0
        .iter()
        .any(|s| matches!(s, PathSeg::Key(k) if k == WILDCARD))
}

/// The paths of `tree` that `pattern` matches, in the tree's order: each [`WILDCARD`] segment stands for every
/// key (or index) present at that place, and every other segment must be present too, so that a wildcard
/// override changes values the pipeline writes and creates none. A pattern without wildcards is returned as
/// it is.
pub fn expand_wildcards(pattern: &ConfigPath, tree: &Value) -> Vec<ConfigPath> {
    fn walk(rest: &[PathSeg], node: &Value, at: ConfigPath, out: &mut Vec<ConfigPath>) {
        let Some((seg, tail)) = rest.split_first() else {
            out.push(at);
            return;
        };
        let wild = matches!(seg, PathSeg::Key(k) if k == WILDCARD);
        match (seg, node) {
            (_, Value::Object(map)) if wild => {
                for (key, child) in map {
                    walk(tail, child, at.key(key.clone()), out);
                }
            }
            (_, Value::Array(items)) if wild => {
                for (index, child) in items.iter().enumerate() {
                    walk(tail, child, at.index(index), out);
                }
            }
            (PathSeg::Key(key), Value::Object(map)) if !wild => {
                if let Some(child) = map.get(key) {
                    walk(tail, child, at.key(key.clone()), out);
                }
            }
            (PathSeg::Index(index), Value::Array(items)) => {
                if let Some(child) = items.get(*index) {
                    walk(tail, child, at.index(*index), out);
                }
            }
            _ => {}
        }
    }
    if !has_wildcard(pattern) {
        return vec![pattern.clone()];
    }
    let mut out = Vec::new();
    walk(&pattern.0, tree, ConfigPath::root(), &mut out);
    out
}

/// Sets the value at `path`, creating missing mappings on the way; indices must address existing items (or
/// the next one, which appends).
pub fn set_path(tree: &mut Value, path: &ConfigPath, value: Value) -> Result<(), String> {
    let mut node = tree;
    for (i, seg) in path.0.iter().enumerate() {
        let last = i + 1 == path.0.len();
        let here = ConfigPath(path.0[..i].to_vec());
        match seg {
            PathSeg::Key(key) => {
                if node.is_null() {
                    *node = Value::Object(serde_json::Map::new());
                }
                let Value::Object(map) = node else {
                    return Err(format!(
                        "`{here}` is not a mapping, cannot set `{key}` in it"
                    ));
                };
                if last {
                    map.insert(key.clone(), value);
                    return Ok(());
                }
                node = map.entry(key.clone()).or_insert(Value::Null);
            }
            PathSeg::Index(index) => {
                if node.is_null() {
                    return Err(format!(
                        "`{here}` is not in the file (it keeps its default), so there is no item {index} to set: \
                         give the whole list, e.g. `{here}=[...]`"
                    ));
                }
                let Value::Array(items) = node else {
                    return Err(format!(
                        "`{here}` is not a list, cannot index it with {index}"
                    ));
                };
                if *index > items.len() {
                    return Err(format!(
                        "`{here}` has {} items, cannot set item {index}",
                        items.len()
                    ));
                }
                if *index == items.len() {
                    items.push(Value::Null);
                }
                if last {
                    items[*index] = value;
                    return Ok(());
                }
                node = &mut items[*index];
            }
        }
    }
    *node = value;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn comma_lists_and_ranges_become_axes() {
        let tree = json!({"steps": {"model": {"uses": "model/lstm"}}});
        let o = parse_override("model.depth=1,2,3", &tree).unwrap();
        assert_eq!(o.path.to_string(), "steps.model.config.depth");
        assert_eq!(o.values, vec![json!(1), json!(2), json!(3)]);
        let r = parse_override("steps.model.config.depth=range(1,4)", &tree).unwrap();
        assert_eq!(r.values, vec![json!(1), json!(2), json!(3)]);
        let f = parse_values("range(0.1, 0.4, 0.1)").unwrap();
        assert_eq!(f.len(), 3);
        let list = parse_override("steps.x.config.knots=[1, 2]", &tree).unwrap();
        assert_eq!(list.values, vec![json!([1, 2])]);
        assert!(parse_override("no-equals", &tree).is_err());
        assert!(parse_values("range(3,1)").is_err());
        assert!(
            parse_values(".nan")
                .unwrap_err()
                .contains("not a finite number")
        );
        assert!(
            parse_values("range(1,3")
                .unwrap_err()
                .contains("with its `)`")
        );
        // Refused by count, before a value is made (this one would take gigabytes).
        let huge = parse_values("range(1,100000000)").unwrap_err();
        assert!(huge.contains("99999999 values"), "{huge}");
        assert!(parse_values("range(0, 1e12, 0.5)").is_err());
        assert_eq!(parse_values("range(0,1000000)").unwrap().len(), 1_000_000);
    }

    #[test]
    fn set_path_creates_mappings_and_indexes_lists() {
        let mut tree = json!({"steps": {"g": {"config": {"amplitude": [0, 0, 1]}}}});
        set_path(
            &mut tree,
            &ConfigPath::parse("steps.g.config.amplitude.2"),
            json!(5),
        )
        .unwrap();
        set_path(
            &mut tree,
            &ConfigPath::parse("steps.g.config.new.deep"),
            json!(true),
        )
        .unwrap();
        assert_eq!(tree["steps"]["g"]["config"]["amplitude"][2], json!(5));
        assert_eq!(tree["steps"]["g"]["config"]["new"]["deep"], json!(true));
        assert!(
            set_path(
                &mut tree,
                &ConfigPath::parse("steps.g.config.amplitude.9"),
                json!(1)
            )
            .is_err()
        );
        // A list the file does not set keeps its default: no item of it can be set alone.
        let err = set_path(
            &mut tree,
            &ConfigPath::parse("steps.g.config.phase.1"),
            json!(1),
        )
        .unwrap_err();
        assert!(
            err.contains("is not in the file") && err.contains("steps.g.config.phase=[...]"),
            "{err}"
        );
    }

    #[test]
    fn a_wildcard_matches_every_value_the_file_writes_there_and_creates_none() {
        let tree = json!({"steps": {
            "dataset": {"config": {"solver": {"config": {"grid": {"cells_per_length": 48}}}}},
            "check": {"config": {"truth": {"config": {"grid": {"cells_per_length": 64}}}, "cycles": 2}},
            "train": {"config": {"epochs": 3}},
        }});
        let paths = |text: &str| -> Vec<String> {
            expand_wildcards(&ConfigPath::parse(text), &tree)
                .iter()
                .map(|p| p.to_string())
                .collect()
        };
        let grids = paths("steps.*.config.*.config.grid.cells_per_length");
        assert_eq!(
            grids,
            [
                "steps.dataset.config.solver.config.grid.cells_per_length",
                "steps.check.config.truth.config.grid.cells_per_length",
            ]
        );
        // Every segment must be in the file: a wildcard creates nothing.
        assert!(paths("steps.*.config.*.config.grid.refined_patch").is_empty());
        assert_eq!(
            paths("steps.*.config.cycles"),
            ["steps.check.config.cycles"]
        );
        // Without a wildcard, the path as it is.
        assert_eq!(paths("steps.x.config.y"), ["steps.x.config.y"]);
        let list = json!({"a": [{"b": 1}, {"c": 2}]});
        let items = expand_wildcards(&ConfigPath::parse("a.*.b"), &list);
        assert_eq!(items, [ConfigPath::parse("a.0.b")]);
    }

    #[test]
    fn an_override_of_no_step_names_the_steps_and_the_closest() {
        let tree = json!({"steps": {"sim": {}, "gait": {}}});
        let err = parse_override("simm.x=1", &tree).unwrap_err();
        assert!(
            err.contains("steps: sim, gait") && err.contains("did you mean `sim`?"),
            "{err}"
        );
        let err = parse_override("zzzzzz.x=1", &tree).unwrap_err();
        assert!(!err.contains("did you mean"), "{err}");
        assert!(parse_override("seed=3", &tree).is_ok());
    }
}
