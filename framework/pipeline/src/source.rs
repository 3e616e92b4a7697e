//! Reading a pipeline file: YAML parsing into a JSON tree, and an index of where every key and value sits in
//! the text, so that later checks can point at `file:line:column`.
//!
//! A file may compose others: `include: [base.yaml, ...]` (paths relative to the including file) merges each
//! included file in order, then the file itself on top. Mappings merge key by key (steps keep the included
//! files' order, new ones follow); any other value replaces the one below it. `name` and `description` are
//! the including file's own. Every value keeps the place of the file that wrote it, so errors point into the
//! included file where that is where the value came from; an include cycle is an error naming the chain.

use crate::{Diagnostic, Origin, PipelineError};
use saphyr_parser::{Event, Parser};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use wriggler_plugin::{ConfigPath, PathSeg};

/// A position in the text, 1-based.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Position {
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub column: usize,
}

/// Where one node sits: its key (for mapping entries) and its value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct NodePlace {
    key: Option<Position>,
    value: Position,
}

/// A parsed pipeline file.
#[derive(Clone, Debug)]
pub struct Source {
    /// The file.
    pub path: PathBuf,
    /// The document as a JSON tree (with its includes merged in).
    pub tree: Value,
    places: HashMap<ConfigPath, (PathBuf, NodePlace)>,
}

/// The top-level key that composes files.
const INCLUDE: &str = "include";

impl Source {
    /// Reads and parses a pipeline file and the files it includes.
    pub fn load(path: &Path) -> Result<Self, PipelineError> {
        Self::load_chain(path, &mut Vec::new())
    }

    fn load_chain(path: &Path, chain: &mut Vec<PathBuf>) -> Result<Self, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut own = Self::parse(path, &text)?;
        let Some(include) = own.tree.as_object_mut().and_then(|m| m.remove(INCLUDE)) else {
            return Ok(own);
        };
        let include_path = ConfigPath::root().key(INCLUDE);
        let invalid = |at: &ConfigPath, message: String| {
            PipelineError::Invalid(vec![Diagnostic {
                origin: own.origin_of(at, false),
                path: at.to_string(),
                message,
            }])
        };
        let files: Vec<(ConfigPath, String)> = match include {
            Value::String(file) => vec![(include_path.clone(), file)],
            Value::Array(items) => items
                .into_iter()
                .enumerate()
                .map(|(i, item)| match item {
                    Value::String(file) => Ok((include_path.index(i), file)),
                    _ => Err(invalid(
                        &include_path.index(i),
                        "an include is a file path (a string)".into(),
                    )),
                })
                .collect::<Result<_, _>>()?,
            _ => {
                return Err(invalid(
                    &include_path,
                    "include takes a file path or a list of them".into(),
                ));
            }
        };
        let here = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        chain.push(here);
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut merged = Value::Object(serde_json::Map::new());
        let mut places = HashMap::new();
        for (at, file) in files {
            let included = dir.join(&file);
            let canonical = std::fs::canonicalize(&included)
                .map_err(|e| invalid(&at, format!("cannot include {}: {e}", included.display())))?;
            if !canonical.is_file() {
                return Err(invalid(
                    &at,
                    format!(
                        "cannot include {}: not a file (an include names a pipeline file)",
                        included.display()
                    ),
                ));
            }
            if chain.contains(&canonical) {
                let names: Vec<String> = chain
                    .iter()
                    .chain(std::iter::once(&canonical))
                    .map(|p| p.display().to_string())
                    .collect();
                return Err(invalid(
                    &at,
                    format!("include cycle: {}", names.join(" -> ")),
                ));
            }
            let mut base = Self::load_chain(&included, chain)?;
            if let Some(map) = base.tree.as_object_mut() {
                map.remove("name");
                map.remove("description");
            }
            base.places
                .retain(|p, _| !matches!(p.0.first(), Some(PathSeg::Key(k)) if k == "name" || k == "description"));
            merge(&mut merged, base.tree);
            places.extend(base.places);
        }
        chain.pop();
        merge(&mut merged, std::mem::take(&mut own.tree));
        own.places
            .retain(|p, _| p.0.first() != Some(&PathSeg::Key(INCLUDE.into())));
        places.extend(own.places);
        Ok(Self {
            path: own.path,
            tree: merged,
            places,
        })
    }

    /// Parses pipeline text; `path` is used in messages.
    pub fn parse(path: &Path, text: &str) -> Result<Self, PipelineError> {
        let syntax_error = |message: String, line: usize, column: usize| {
            PipelineError::Invalid(vec![Diagnostic {
                origin: Origin::File {
                    path: path.to_path_buf(),
                    line,
                    column,
                },
                path: String::new(),
                message,
            }])
        };
        let yaml: serde_yaml::Value = serde_yaml::from_str(text).map_err(|err| {
            let (line, column) = err
                .location()
                .map(|l| (l.line(), l.column()))
                .unwrap_or((1, 1));
            syntax_error(format!("malformed YAML: {err}"), line, column)
        })?;
        match &yaml {
            serde_yaml::Value::Mapping(_) => {}
            serde_yaml::Value::Null => {
                return Err(syntax_error(
                    "the file is empty: a pipeline is a mapping with `steps` (and optionally name, \
                     description, seed, sweep, include)"
                        .into(),
                    1,
                    1,
                ));
            }
            other => {
                let kind = match other {
                    serde_yaml::Value::Sequence(_) => "a list",
                    serde_yaml::Value::String(_) => "a string",
                    _ => "a single value",
                };
                return Err(syntax_error(
                    format!(
                        "the file holds {kind}: a pipeline is a mapping with `steps` (and optionally name, \
                         description, seed, sweep, include)"
                    ),
                    1,
                    1,
                ));
            }
        }
        let tree = serde_json::to_value(&yaml).map_err(|err| {
            syntax_error(
                format!("unsupported YAML (keys must be strings): {err}"),
                1,
                1,
            )
        })?;
        let places = index_places(text)
            .into_iter()
            .map(|(p, place)| (p, (path.to_path_buf(), place)))
            .collect();
        let source = Self {
            path: path.to_path_buf(),
            tree,
            places,
        };
        // JSON has no NaN or infinity: serde would turn `.nan` into null and report "invalid type: null".
        if let Some(at) = non_finite(&yaml, ConfigPath::root()) {
            return Err(PipelineError::Invalid(vec![Diagnostic {
                origin: source.origin_of(&at, false),
                path: at.to_string(),
                message: "not a finite number (.nan and .inf are not allowed)".into(),
            }]));
        }
        Ok(source)
    }

    /// Where the value at `path` is written; falls back to the closest enclosing value, then to the file.
    pub fn origin_of(&self, path: &ConfigPath, prefer_key: bool) -> Origin {
        let mut prefix = path.0.clone();
        loop {
            if let Some((file, place)) = self.places.get(&ConfigPath(prefix.clone())) {
                let pos = if prefer_key {
                    place.key.unwrap_or(place.value)
                } else {
                    place.value
                };
                return Origin::File {
                    path: file.clone(),
                    line: pos.line,
                    column: pos.column,
                };
            }
            if prefix.pop().is_none() {
                return Origin::Whole(self.path.clone());
            }
        }
    }

    /// Whether the file (or a file it includes) writes a value at exactly `path`.
    pub fn has(&self, path: &ConfigPath) -> bool {
        self.places.contains_key(path)
    }
}

/// The path of the first NaN or infinite number in `value`.
fn non_finite(value: &serde_yaml::Value, at: ConfigPath) -> Option<ConfigPath> {
    match value {
        serde_yaml::Value::Number(n) => n.as_f64().filter(|x| !x.is_finite()).map(|_| at),
        serde_yaml::Value::Sequence(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, v)| non_finite(v, at.index(i))),
        serde_yaml::Value::Mapping(map) => map.iter().find_map(|(k, v)| {
            let key = k.as_str().map(str::to_string).unwrap_or_default();
            non_finite(v, at.key(key))
        }),
        serde_yaml::Value::Tagged(tagged) => non_finite(&tagged.value, at),
        _ => None,
    }
}

/// Merges `top` over `base`: mappings key by key, anything else replaced.
fn merge(base: &mut Value, top: Value) {
    match (base, top) {
        (Value::Object(below), Value::Object(above)) => {
            for (key, value) in above {
                match below.get_mut(&key) {
                    Some(existing) => merge(existing, value),
                    None => {
                        below.insert(key, value);
                    }
                }
            }
        }
        (base, top) => *base = top,
    }
}

enum Container {
    Map {
        path: ConfigPath,
        key: Option<String>,
    },
    Seq {
        path: ConfigPath,
        next: usize,
    },
}

/// Walks the YAML events and records the position of every key and value by its path. Parse errors are left
/// to the full parser, which has already reported them.
fn index_places(text: &str) -> HashMap<ConfigPath, NodePlace> {
    let mut places = HashMap::new();
    let mut stack: Vec<Container> = Vec::new();
    let mut parser = Parser::new_from_str(text);
    while let Some(Ok((event, span))) = parser.next_event() {
        let pos = Position {
            line: span.start.line(),
            column: span.start.col() + 1,
        };
        let is_node = matches!(
            event,
            Event::Scalar(..)
                | Event::SequenceStart(..)
                | Event::MappingStart(..)
                | Event::Alias(..)
        );
        if is_node {
            // A scalar in key position of a mapping is a key, not a value.
            if let Some(Container::Map { path, key }) = stack.last_mut()
                && key.is_none()
            {
                if let Event::Scalar(text, ..) = &event {
                    let k = text.to_string();
                    let child = path.key(k.clone());
                    places.insert(
                        child,
                        NodePlace {
                            key: Some(pos),
                            value: pos,
                        },
                    );
                    *key = Some(k);
                }
                continue;
            }
            let node_path = match stack.last_mut() {
                None => ConfigPath::root(),
                Some(Container::Map { path, key }) => path.key(key.take().unwrap_or_default()),
                Some(Container::Seq { path, next }) => {
                    let child = path.index(*next);
                    *next += 1;
                    child
                }
            };
            let entry = places.entry(node_path.clone()).or_insert(NodePlace {
                key: None,
                value: pos,
            });
            entry.value = pos;
            match event {
                Event::MappingStart(..) => stack.push(Container::Map {
                    path: node_path,
                    key: None,
                }),
                Event::SequenceStart(..) => stack.push(Container::Seq {
                    path: node_path,
                    next: 0,
                }),
                _ => {}
            }
        } else if matches!(event, Event::MappingEnd | Event::SequenceEnd) {
            stack.pop();
        }
    }
    places
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indexes_keys_values_and_sequence_items() {
        let text = "name: demo\nsteps:\n  sim:\n    uses: solver/kinematic\n    config:\n      cycles: 3\n      list: [1, 2]\n";
        let src = Source::parse(Path::new("p.yaml"), text).unwrap();
        let at = |p: &str| match src.origin_of(&ConfigPath::parse(p), false) {
            Origin::File { line, column, .. } => (line, column),
            other => panic!("{other:?}"),
        };
        assert_eq!(at("steps.sim.uses"), (4, 11));
        assert_eq!(at("steps.sim.config.cycles"), (6, 15));
        assert_eq!(at("steps.sim.config.list[1]"), (7, 17));
        // A missing value points at the closest parent.
        assert_eq!(at("steps.sim.config.nope"), at("steps.sim.config"));
        match src.origin_of(&ConfigPath::parse("steps.sim.config.cycles"), true) {
            Origin::File { line, column, .. } => assert_eq!((line, column), (6, 7)),
            other => panic!("{other:?}"),
        }
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn includes_merge_in_order_and_keep_each_values_place() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "base.yaml",
            "name: base\nseed: 3\nsteps:\n  gait:\n    uses: gait/parametric\n  sim:\n    uses: solver/kinematic\n    config:\n      cycles: 2\n      keep: 1\n",
        );
        let top = write(
            dir.path(),
            "top.yaml",
            "include: base.yaml\nname: top\nsteps:\n  sim:\n    config:\n      cycles: 4\n  summary:\n    uses: analysis/summary\n",
        );
        let src = Source::load(&top).unwrap();
        assert_eq!(src.tree["name"], "top");
        assert_eq!(src.tree["seed"], 3);
        assert!(src.tree.get("include").is_none());
        let steps: Vec<&String> = src.tree["steps"].as_object().unwrap().keys().collect();
        assert_eq!(steps, ["gait", "sim", "summary"]);
        assert_eq!(src.tree["steps"]["sim"]["config"]["cycles"], 4);
        assert_eq!(src.tree["steps"]["sim"]["config"]["keep"], 1);
        let at = |p: &str| match src.origin_of(&ConfigPath::parse(p), false) {
            Origin::File { path, line, .. } => (path.file_name().unwrap().to_owned(), line),
            other => panic!("{other:?}"),
        };
        assert_eq!(at("steps.sim.config.cycles"), ("top.yaml".into(), 6));
        assert_eq!(at("steps.sim.config.keep"), ("base.yaml".into(), 10));
        assert_eq!(at("steps.gait.uses"), ("base.yaml".into(), 5));
    }

    #[test]
    fn an_include_cycle_or_a_missing_include_names_the_include() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "a.yaml", "include: [b.yaml]\nsteps: {}\n");
        write(dir.path(), "b.yaml", "steps: {}\ninclude: a.yaml\n");
        let err = Source::load(&dir.path().join("a.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("include cycle") && err.contains("b.yaml:2:"),
            "{err}"
        );
        let missing = write(dir.path(), "m.yaml", "include:\n  - nope.yaml\nsteps: {}\n");
        let err = Source::load(&missing).unwrap_err().to_string();
        assert!(
            err.contains("m.yaml:2:5") && err.contains("nope.yaml"),
            "{err}"
        );
        // An include that names a folder (an empty path) is refused at the entry, not read as a pipeline.
        let folder = write(dir.path(), "f.yaml", "include: ''\nsteps: {}\n");
        let err = Source::load(&folder).unwrap_err().to_string();
        assert!(
            err.contains("f.yaml:1:") && err.contains("not a file"),
            "{err}"
        );
    }

    #[test]
    fn empty_files_lists_and_non_finite_numbers_get_exact_messages() {
        let err = |text: &str| {
            Source::parse(Path::new("p.yaml"), text)
                .unwrap_err()
                .to_string()
        };
        assert!(err("").contains("the file is empty"), "{}", err(""));
        assert!(err("# only a comment\n").contains("the file is empty"));
        let list = err("- a\n- b\n- c\n- d\n");
        assert!(
            list.contains("holds a list") && !list.contains("invalid length"),
            "{list}"
        );
        let nan = err("steps:\n  g:\n    uses: gait/parametric\n    config:\n      omega: .nan\n");
        assert!(
            nan.contains("p.yaml:5:14")
                && nan.contains("steps.g.config.omega")
                && nan.contains("finite"),
            "{nan}"
        );
        let inf = err("seed: 1\nsteps:\n  g:\n    config: {list: [1, -.inf]}\n");
        assert!(inf.contains("steps.g.config.list[1]"), "{inf}");
    }

    #[test]
    fn malformed_yaml_names_file_line_and_column() {
        let err = Source::parse(Path::new("bad.yaml"), "steps:\n  a: [1, 2\n").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("bad.yaml:"), "{text}");
        assert!(text.contains("malformed YAML"), "{text}");
    }
}
