//! The `.msg` texts, a small parser for them, and rosbag2-style schema texts with nested definitions.

use std::collections::BTreeSet;

/// Our package's definitions, straight from `msg/*.msg` (the interface package colcon builds).
const FURUTA: &[(&str, &str)] = &[
    ("furuta_msgs/msg/QubeState", include_str!("../msg/QubeState.msg")),
    ("furuta_msgs/msg/QubeCommand", include_str!("../msg/QubeCommand.msg")),
    ("furuta_msgs/msg/EpisodeRequest", include_str!("../msg/EpisodeRequest.msg")),
    ("furuta_msgs/msg/EpisodeResult", include_str!("../msg/EpisodeResult.msg")),
    ("furuta_msgs/msg/Candidate", include_str!("../msg/Candidate.msg")),
    ("furuta_msgs/msg/Evaluation", include_str!("../msg/Evaluation.msg")),
    ("furuta_msgs/msg/ParetoPoint", include_str!("../msg/ParetoPoint.msg")),
    ("furuta_msgs/msg/ParetoFront", include_str!("../msg/ParetoFront.msg")),
];

/// Standard ROS 2 definitions, one file with `### pkg/msg/Type` separators.
const ROS2_STD: &str = include_str!("../ros2_std/defs.txt");

/// The `.msg` text of a fully qualified type (`pkg/msg/Type`).
pub fn definition(type_name: &str) -> Option<&'static str> {
    if let Some((_, text)) = FURUTA.iter().find(|(name, _)| *name == type_name) {
        return Some(text);
    }
    let mut sections = ROS2_STD.split("### ").skip(1);
    sections.find_map(|section| {
        let (name, text) = section.split_once('\n')?;
        (name.trim() == type_name).then_some(text)
    })
}

/// Every type name this crate knows a definition for.
pub fn known_types() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = FURUTA.iter().map(|(n, _)| *n).collect();
    for section in ROS2_STD.split("### ").skip(1) {
        if let Some((name, _)) = section.split_once('\n') {
            names.push(name.trim());
        }
    }
    names
}

/// One field of a `.msg` definition (constants are not fields).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Base type as written, e.g. `float64`, `string`, `builtin_interfaces/Time`, `ParetoPoint`.
    pub base_type: String,
    pub array: ArrayKind,
    pub name: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayKind {
    Scalar,
    Fixed(usize),
    Unbounded,
    Bounded(usize),
}

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "string",
    "wstring",
];

pub fn is_primitive(base_type: &str) -> bool {
    let base = base_type.split("<=").next().unwrap_or(base_type);
    PRIMITIVES.contains(&base)
}

/// Parse the fields of a `.msg` text; comments, blank lines and constants are skipped.
pub fn parse_fields(text: &str) -> Result<Vec<Field>, String> {
    let mut fields = Vec::new();
    for (number, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(type_word), Some(name_word)) = (words.next(), words.next()) else {
            return Err(format!("line {}: expected `type name`, got `{raw}`", number + 1));
        };
        if name_word.contains('=') || words.next() == Some("=") {
            continue; // a constant
        }
        let (base, array) = match type_word.split_once('[') {
            None => (type_word.to_string(), ArrayKind::Scalar),
            Some((base, rest)) => {
                let inner = rest.trim_end_matches(']');
                let array = if inner.is_empty() {
                    ArrayKind::Unbounded
                } else if let Some(bound) = inner.strip_prefix("<=") {
                    ArrayKind::Bounded(bound.parse().map_err(|_| format!("line {}: bad bound", number + 1))?)
                } else {
                    ArrayKind::Fixed(inner.parse().map_err(|_| format!("line {}: bad array size", number + 1))?)
                };
                (base.to_string(), array)
            }
        };
        fields.push(Field { base_type: base, array, name: name_word.to_string() });
    }
    Ok(fields)
}

/// The fully qualified name (`pkg/msg/Type`) of a field type used inside package `pkg`.
pub fn qualify(base_type: &str, pkg: &str) -> String {
    match base_type.split_once('/') {
        Some((p, t)) => format!("{p}/msg/{t}"),
        None => format!("{pkg}/msg/{base_type}"),
    }
}

/// The MCAP `ros2msg` schema text of a type, as rosbag2 writes it: the type's own text, then each
/// nested type once, each introduced by a line of 80 `=` and `MSG: pkg/Type`.
pub fn schema_text(type_name: &str) -> Result<String, String> {
    let root = definition(type_name).ok_or_else(|| format!("no definition for `{type_name}`"))?;
    let mut out = root.trim_end().to_string();
    out.push('\n');
    let mut seen = BTreeSet::new();
    let mut order = Vec::new();
    collect_dependencies(type_name, &mut seen, &mut order)?;
    for dep in order {
        let text = definition(&dep).ok_or_else(|| format!("no definition for `{dep}` (used by `{type_name}`)"))?;
        let short = dep.replacen("/msg/", "/", 1);
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(&short);
        out.push('\n');
        out.push_str(text.trim_end());
        out.push('\n');
    }
    Ok(out)
}

fn collect_dependencies(type_name: &str, seen: &mut BTreeSet<String>, order: &mut Vec<String>) -> Result<(), String> {
    let text = definition(type_name).ok_or_else(|| format!("no definition for `{type_name}`"))?;
    let pkg = type_name.split('/').next().unwrap_or_default();
    for field in parse_fields(text)? {
        if is_primitive(&field.base_type) {
            continue;
        }
        let dep = qualify(&field.base_type, pkg);
        if seen.insert(dep.clone()) {
            order.push(dep.clone());
            collect_dependencies(&dep, seen, order)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_known_type_has_a_schema_with_all_nested_types() {
        for name in known_types() {
            let schema = schema_text(name).unwrap();
            assert!(schema.starts_with(definition(name).unwrap().trim_end()));
        }
        let front = schema_text("furuta_msgs/msg/ParetoFront").unwrap();
        assert_eq!(front.matches("MSG: ").count(), 1);
        assert!(front.contains("\nMSG: furuta_msgs/ParetoPoint\n"));
        let joints = schema_text("sensor_msgs/msg/JointState").unwrap();
        let header_at = joints.find("MSG: std_msgs/Header").unwrap();
        let time_at = joints.find("MSG: builtin_interfaces/Time").unwrap();
        assert!(header_at < time_at, "depth-first order, as rosbag2");
        assert!(joints.contains(&format!("\n{}\nMSG: ", "=".repeat(80))));
    }

    #[test]
    fn parser_reads_arrays_and_skips_constants() {
        let fields = parse_fields("uint8 A=1\nfloat64[4] g # c\nstring[] s\nint32[<=3] b\nTime t\n").unwrap();
        let summary: Vec<_> = fields.iter().map(|f| (f.base_type.as_str(), f.array, f.name.as_str())).collect();
        assert_eq!(
            summary,
            vec![
                ("float64", ArrayKind::Fixed(4), "g"),
                ("string", ArrayKind::Unbounded, "s"),
                ("int32", ArrayKind::Bounded(3), "b"),
                ("Time", ArrayKind::Scalar, "t"),
            ]
        );
        assert!(parse_fields("justoneword\n").is_err());
    }
}
