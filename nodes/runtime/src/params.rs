//! ROS 2 parameter files: `node_name: {ros__parameters: {...}}` (also `/node_name` and `/**` for
//! every node), merged in order (later files and `-p name:=value` win, key by key), then turned
//! into a node's typed config that rejects unknown keys.

use serde::de::DeserializeOwned;
use serde_yaml_ng::{Mapping, Value};

#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{source_name}: not a valid YAML parameter file: {message}")]
    Syntax { source_name: String, message: String },
    #[error("{source_name}: {message}")]
    Layout { source_name: String, message: String },
    #[error("cannot read parameter file {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("parameters of node `{node}` (from {sources}): {message}")]
    Invalid { node: String, sources: String, message: String },
    #[error("bad parameter override `{text}`: {message}")]
    Override { text: String, message: String },
}

/// Parameters of every node, merged from files and overrides.
#[derive(Debug, Clone, Default)]
pub struct ParamSet {
    /// node name (`/**` for all) → its parameter mapping.
    nodes: Vec<(String, Mapping)>,
    sources: Vec<String>,
}

impl ParamSet {
    pub fn new() -> Self {
        Self::default()
    }

    /// Add one parameter file's text; `source_name` names it in errors.
    pub fn add_yaml(&mut self, text: &str, source_name: &str) -> Result<(), ParamError> {
        let root: Value = serde_yaml_ng::from_str(text)
            .map_err(|e| ParamError::Syntax { source_name: source_name.to_string(), message: e.to_string() })?;
        let layout = |message: String| ParamError::Layout { source_name: source_name.to_string(), message };
        let Value::Mapping(root) = root else {
            return Err(layout("expected a mapping of node names at the top level".into()));
        };
        for (key, value) in root {
            let Value::String(node) = key else {
                return Err(layout(format!("node name {key:?} is not a string")));
            };
            let Value::Mapping(mut section) = value else {
                return Err(layout(format!("`{node}` must map to {{ros__parameters: ...}}")));
            };
            let params = section.remove("ros__parameters").ok_or_else(|| layout(format!("`{node}` has no `ros__parameters` key")))?;
            if let Some((extra, _)) = section.into_iter().next() {
                return Err(layout(format!("`{node}` has the key {extra:?} beside `ros__parameters`")));
            }
            let Value::Mapping(params) = params else {
                return Err(layout(format!("`{node}.ros__parameters` must be a mapping")));
            };
            self.merge_node(normalise(&node), params);
        }
        self.sources.push(source_name.to_string());
        Ok(())
    }

    /// Add a parameter file from disk.
    pub fn add_file(&mut self, path: &std::path::Path) -> Result<(), ParamError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParamError::Io { path: path.display().to_string(), source })?;
        self.add_yaml(&text, &path.display().to_string())
    }

    /// A `-p name:=value` override for one node; `name` may be dotted (`model.rm`), the value is YAML.
    pub fn set(&mut self, node: &str, assignment: &str) -> Result<(), ParamError> {
        let bad = |message: &str| ParamError::Override { text: assignment.to_string(), message: message.to_string() };
        let (name, value) = assignment.split_once(":=").ok_or_else(|| bad("expected name:=value"))?;
        if name.is_empty() || name.split('.').any(str::is_empty) {
            return Err(bad("empty parameter name"));
        }
        let value: Value = serde_yaml_ng::from_str(value).map_err(|e| bad(&e.to_string()))?;
        self.set_value(node, name, value, &format!("-p {assignment}"));
        Ok(())
    }

    /// Set one dotted parameter of `node` to a YAML value (a ROS `set_parameters` request);
    /// `source` names where it came from in later errors.
    pub fn set_value(&mut self, node: &str, name: &str, value: Value, source: &str) {
        let mut nested = value;
        for part in name.rsplit('.') {
            let mut map = Mapping::new();
            map.insert(Value::String(part.to_string()), nested);
            nested = Value::Mapping(map);
        }
        let Value::Mapping(map) = nested else { unreachable!("built as a mapping") };
        self.merge_node(normalise(node), map);
        self.sources.push(source.to_string());
    }

    fn merge_node(&mut self, node: String, params: Mapping) {
        match self.nodes.iter_mut().find(|(n, _)| *n == node) {
            Some((_, existing)) => merge(existing, params),
            None => self.nodes.push((node, params)),
        }
    }

    /// Make the section of node `from` (if any) also apply to node `to`, on top of `to`'s own: a
    /// node running under another name (`__node:=`) reads the section of its new name.
    pub fn alias(&mut self, from: &str, to: &str) {
        let (from, to) = (normalise(from), normalise(to));
        if from == to {
            return;
        }
        if let Some((_, params)) = self.nodes.iter().find(|(n, _)| *n == from).cloned() {
            self.merge_node(to, params);
        }
    }

    /// The merged parameters of `node`: `/**` first, then its own section.
    pub fn section(&self, node: &str) -> Mapping {
        let node = normalise(node);
        let mut merged = Mapping::new();
        for (name, params) in &self.nodes {
            if name == "/**" {
                merge(&mut merged, params.clone());
            }
        }
        for (name, params) in &self.nodes {
            if *name == node {
                merge(&mut merged, params.clone());
            }
        }
        merged
    }

    /// The merged parameters of `node` (`/**` first, then its own) as its typed config.
    pub fn node<T: DeserializeOwned>(&self, node: &str) -> Result<T, ParamError> {
        let merged = self.section(node);
        serde_yaml_ng::from_value(Value::Mapping(merged)).map_err(|e| ParamError::Invalid {
            node: node.trim_start_matches('/').to_string(),
            sources: if self.sources.is_empty() { "no file".into() } else { self.sources.join(", ") },
            message: e.to_string(),
        })
    }

    /// Node names with a section of their own.
    pub fn node_names(&self) -> Vec<String> {
        self.nodes.iter().map(|(n, _)| n.trim_start_matches('/').to_string()).collect()
    }
}

/// A mapping's leaves as dotted names (`model.rm`), in file order; ROS 2 parameters are flat.
/// Empty mappings and nulls have no leaf.
pub fn flatten(mapping: &Mapping) -> Vec<(String, Value)> {
    fn walk(prefix: &str, mapping: &Mapping, out: &mut Vec<(String, Value)>) {
        for (key, value) in mapping {
            let key = match key {
                Value::String(s) => s.clone(),
                other => serde_yaml_ng::to_string(other).unwrap_or_default().trim().to_string(),
            };
            let name = if prefix.is_empty() { key } else { format!("{prefix}.{key}") };
            match value {
                Value::Mapping(inner) => walk(&name, inner, out),
                Value::Null => {}
                leaf => out.push((name, leaf.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", mapping, &mut out);
    out
}

/// What a parameter file's comments say about a key.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyDoc {
    /// The section (node name, without `/`).
    pub node: String,
    /// Dotted name within `ros__parameters`.
    pub name: String,
    /// The key's own comment: the trailing `# …` of its line, else the comment lines right above
    /// it; empty when it has neither (never a parent's or a section's comment).
    pub description: String,
    /// A closed range written in the comment as `range [lo, hi]`.
    pub range: Option<(f64, f64)>,
}

/// The documentation of every key of a parameter file, from its comments: the trailing `# …` of a
/// key's line, else the comment lines right above it. The shipped defaults are written this way,
/// so `ros2 param describe` says what the files say. Comment lines above a key whose line has its
/// own comment head a group of keys (`# Divergence: …`), and a commented-out key (`# jr: 5.72e-5`)
/// documents nothing: neither is taken as a key's description. A key without a comment of its own
/// gets none, not its parent's (a section's header says what the section is, not the key).
pub fn key_docs(text: &str) -> Vec<KeyDoc> {
    let mut docs = Vec::new();
    // (indent, key) of the keys enclosing the current line.
    let mut stack: Vec<(usize, String)> = Vec::new();
    let mut above: Vec<String> = Vec::new();
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        let body = line.trim();
        if body.is_empty() {
            above.clear();
            continue;
        }
        if let Some(comment) = body.strip_prefix('#') {
            let comment = comment.trim();
            if is_commented_out_key(comment) {
                // Lines above it were about it, not about the next key.
                above.clear();
            } else {
                above.push(comment.to_string());
            }
            continue;
        }
        let (code, trailing) = match body.find(" #") {
            Some(i) => (body[..i].trim_end(), body[i + 2..].trim()),
            None => (body, ""),
        };
        let Some((key, rest)) = code.split_once(':') else {
            above.clear();
            continue;
        };
        let key = key.trim().trim_matches(|c| c == '"' || c == '\'').to_string();
        while stack.last().is_some_and(|(i, _)| *i >= indent) {
            stack.pop();
        }
        let description = if trailing.is_empty() { above.join(" ") } else { trailing.to_string() };
        above.clear();
        let rest = rest.trim();
        // A leaf: a value on the line (an inline `{…}` mapping counts as one, then split below).
        if !rest.is_empty() && stack.len() >= 2 && stack[1].1 == "ros__parameters" {
            let node = stack[0].1.trim_start_matches('/').to_string();
            let path: Vec<&str> = stack[2..].iter().map(|(_, k)| k.as_str()).chain([key.as_str()]).collect();
            let name = path.join(".");
            let range = parse_range(&description);
            match serde_yaml_ng::from_str::<Value>(rest) {
                Ok(Value::Mapping(inline)) => {
                    for (leaf, _) in flatten(&inline) {
                        docs.push(KeyDoc {
                            node: node.clone(),
                            name: format!("{name}.{leaf}"),
                            description: description.clone(),
                            range: None,
                        });
                    }
                }
                _ => docs.push(KeyDoc { node, name, description, range }),
            }
        }
        stack.push((indent, key));
    }
    docs
}

/// `jr: 5.72e-5 …`: a key written out and commented (keys are snake_case; a sentence such as
/// `Divergence: beyond …` is not).
fn is_commented_out_key(comment: &str) -> bool {
    let Some((key, _)) = comment.split_once(':') else { return false };
    !key.is_empty() && key.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '.')
}

/// `range [lo, hi]` in a comment.
fn parse_range(comment: &str) -> Option<(f64, f64)> {
    let rest = &comment[comment.find("range [")? + "range [".len()..];
    let (lo, rest) = rest.split_once(',')?;
    let (hi, _) = rest.split_once(']')?;
    Some((lo.trim().parse().ok()?, hi.trim().parse().ok()?))
}

/// `plant` and `/plant` name the same node; `/**` stays.
fn normalise(node: &str) -> String {
    if node == "/**" { node.to_string() } else { format!("/{}", node.trim_start_matches('/')) }
}

/// Deep merge: mappings merge key by key, anything else is replaced.
fn merge(into: &mut Mapping, from: Mapping) {
    for (key, value) in from {
        match (into.get_mut(&key), value) {
            (Some(Value::Mapping(existing)), Value::Mapping(new)) => merge(existing, new),
            (_, value) => {
                into.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        rm: f64,
        kt: f64,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Config {
        rate: f64,
        model: Inner,
    }

    const DEFAULTS: &str = "/**:\n  ros__parameters:\n    rate: 500.0\nplant:\n  ros__parameters:\n    model: {rm: 8.4, kt: 0.042}\n";

    #[test]
    fn merges_globals_files_and_overrides() {
        let mut set = ParamSet::new();
        set.add_yaml(DEFAULTS, "defaults").unwrap();
        let cfg: Config = set.node("plant").unwrap();
        assert_eq!(cfg, Config { rate: 500.0, model: Inner { rm: 8.4, kt: 0.042 } });
        set.add_yaml("/plant:\n  ros__parameters:\n    model: {rm: 9.0}\n", "user.yaml").unwrap();
        set.set("plant", "model.kt:=0.05").unwrap();
        let cfg: Config = set.node("/plant").unwrap();
        assert_eq!(cfg, Config { rate: 500.0, model: Inner { rm: 9.0, kt: 0.05 } });
    }

    #[test]
    fn comments_document_the_keys_they_sit_beside_or_above() {
        let text = concat!(
            "# file header\nplant:\n  ros__parameters:\n    rate: 500.0   # control rate (Hz)\n",
            "    # Divergence limit.\n    # Second line.\n    max: 60.0\n",
            "    # Nominal model, workbook.\n    model:       # nominal model\n      rm: 8.4  # resistance; range [1, 20]\n",
            "      # jr: 5.7e-5  # arm inertia\n      # jp: 3.3e-5  # pendulum inertia\n      dr: 0.0015\n      g: 9.81\n",
            "    # Limits: beyond these it faults.\n    angle: 60.0  # rad\n    speed: 200.0  # rad/s\n",
            "    grid: {start: 0.0, stop: 1.0}   # levels\n",
        );
        let docs = key_docs(text);
        let find = |name: &str| docs.iter().find(|d| d.name == name).unwrap_or_else(|| panic!("{name} in {docs:?}"));
        assert_eq!(docs.len(), 9, "{docs:?}");
        assert!(docs.iter().all(|d| d.node == "plant"));
        assert_eq!(find("rate").description, "control rate (Hz)");
        assert_eq!(find("max").description, "Divergence limit. Second line.");
        assert_eq!((find("model.rm").description.as_str(), find("model.rm").range), ("resistance; range [1, 20]", Some((1.0, 20.0))));
        assert_eq!(find("model.dr").description, "", "commented-out keys above it are not its comment");
        assert_eq!(find("model.g").description, "", "a key without a comment gets none, not its section's");
        assert_eq!(find("angle").description, "rad", "the group's header is not the first key's comment");
        assert_eq!(find("speed").description, "rad/s");
        assert_eq!(find("grid.stop").description, "levels");
        let mut set = ParamSet::new();
        set.add_yaml(text, "t").unwrap();
        let names: Vec<String> = flatten(&set.section("plant")).into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["rate", "max", "model.rm", "model.dr", "model.g", "angle", "speed", "grid.start", "grid.stop"]);
    }

    #[test]
    fn errors_name_the_problem_and_the_source() {
        let mut set = ParamSet::new();
        set.add_yaml(DEFAULTS, "defaults").unwrap();
        set.add_yaml("plant:\n  ros__parameters:\n    model: {rn: 1.0}\n", "typo.yaml").unwrap();
        let err = set.node::<Config>("plant").unwrap_err().to_string();
        assert!(err.contains("unknown field `rn`") && err.contains("typo.yaml") && err.contains("`plant`"), "{err}");

        let err = ParamSet::new().add_yaml("plant:\n  rate: 1\n", "flat.yaml").unwrap_err().to_string();
        assert!(err.contains("flat.yaml") && err.contains("ros__parameters"), "{err}");
        let err = ParamSet::new().add_yaml("plant: [1, 2", "broken.yaml").unwrap_err().to_string();
        assert!(err.starts_with("broken.yaml: not a valid YAML"), "{err}");
        let err = ParamSet::new().set("plant", "rate=3").unwrap_err().to_string();
        assert!(err.contains("name:=value"), "{err}");
    }
}
