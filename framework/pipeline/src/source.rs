//! Reading a pipeline file: YAML parsing into a JSON tree, and an index of where every key and value sits in
//! the text, so that later checks can point at `file:line:column`.

use crate::{Diagnostic, Origin, PipelineError};
use saphyr_parser::{Event, Parser};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use wriggler_plugin::ConfigPath;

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
    /// The document as a JSON tree.
    pub tree: Value,
    places: HashMap<ConfigPath, NodePlace>,
}

impl Source {
    /// Reads and parses a pipeline file.
    pub fn load(path: &Path) -> Result<Self, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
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
        let tree = serde_json::to_value(&yaml).map_err(|err| {
            syntax_error(
                format!("unsupported YAML (keys must be strings): {err}"),
                1,
                1,
            )
        })?;
        let places = index_places(text);
        Ok(Self {
            path: path.to_path_buf(),
            tree,
            places,
        })
    }

    /// Where the value at `path` is written; falls back to the closest enclosing value, then to the file.
    pub fn origin_of(&self, path: &ConfigPath, prefer_key: bool) -> Origin {
        let mut prefix = path.0.clone();
        loop {
            if let Some(place) = self.places.get(&ConfigPath(prefix.clone())) {
                let pos = if prefer_key {
                    place.key.unwrap_or(place.value)
                } else {
                    place.value
                };
                return Origin::File {
                    path: self.path.clone(),
                    line: pos.line,
                    column: pos.column,
                };
            }
            if prefix.pop().is_none() {
                return Origin::Whole(self.path.clone());
            }
        }
    }

    /// Whether the file itself writes a value at exactly `path`.
    pub fn has(&self, path: &ConfigPath) -> bool {
        self.places.contains_key(path)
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

    #[test]
    fn malformed_yaml_names_file_line_and_column() {
        let err = Source::parse(Path::new("bad.yaml"), "steps:\n  a: [1, 2\n").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("bad.yaml:"), "{text}");
        assert!(text.contains("malformed YAML"), "{text}");
    }
}
