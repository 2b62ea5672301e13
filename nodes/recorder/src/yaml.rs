//! The two YAML texts rosbag2 keeps: a topic's `offered_qos_profiles` and the bag's `metadata.yaml`.
//!
//! Written by hand rather than through serde: the layout must match rosbag2's byte for byte where
//! its readers are picky (yaml-cpp `as<T>()` on each field), and it is a few lines.

use std::fmt::Write as _;

use furuta_runtime::{Durability, Qos, Reliability};

/// rosbag2's serialisation of a one-profile `offered_qos_profiles` list, in the integer enum form
/// (metadata version ≤ 8): Humble reads only this, Jazzy detects it (`qos.cpp` decode). Enum values
/// are rmw's: history KEEP_LAST 1, reliability RELIABLE 1 / BEST_EFFORT 2, durability
/// TRANSIENT_LOCAL 1 / VOLATILE 2, liveliness AUTOMATIC 1; durations are RMW_DURATION_INFINITE.
pub fn qos_to_yaml(qos: &Qos) -> String {
    let reliability = match qos.reliability {
        Reliability::Reliable => 1,
        Reliability::BestEffort => 2,
    };
    let durability = match qos.durability {
        Durability::TransientLocal => 1,
        Durability::Volatile => 2,
    };
    const INF: &str = "\n    sec: 9223372036\n    nsec: 854775807";
    format!(
        "- history: 1\n  depth: {}\n  reliability: {reliability}\n  durability: {durability}\n  \
         deadline:{INF}\n  lifespan:{INF}\n  liveliness: 1\n  liveliness_lease_duration:{INF}\n  \
         avoid_ros_namespace_conventions: false",
        qos.depth
    )
}

/// The first profile of an `offered_qos_profiles` text, integer form (ours, Humble) or string form
/// (Jazzy's `reliable`, `best_effort`, `transient_local`, `keep_all` …). KEEP_ALL becomes depth 1000.
/// None when the text names no reliability or durability.
pub fn qos_from_yaml(text: &str) -> Option<Qos> {
    let field = |key: &str| {
        text.lines().find_map(|l| {
            let l = l.trim_start_matches(['-', ' ']);
            l.strip_prefix(key).and_then(|r| r.strip_prefix(':')).map(|v| v.trim().trim_matches('"').to_ascii_lowercase())
        })
    };
    let reliability = match field("reliability")?.as_str() {
        "1" | "reliable" => Reliability::Reliable,
        "2" | "best_effort" => Reliability::BestEffort,
        _ => return None,
    };
    let durability = match field("durability")?.as_str() {
        "1" | "transient_local" => Durability::TransientLocal,
        "2" | "volatile" => Durability::Volatile,
        _ => return None,
    };
    let keep_all = matches!(field("history").as_deref(), Some("2" | "keep_all"));
    let depth = if keep_all { 1000 } else { field("depth").and_then(|d| d.parse().ok()).filter(|&d: &usize| d > 0).unwrap_or(10) };
    Some(Qos { reliability, durability, depth })
}

/// One file's line in metadata.yaml.
#[derive(Debug, Clone)]
pub(crate) struct FileEntry {
    pub name: String,
    pub starting_time_ns: u64,
    pub duration_ns: u64,
    pub message_count: u64,
}

/// One topic's line in metadata.yaml.
#[derive(Debug, Clone)]
pub(crate) struct TopicEntry<'a> {
    pub name: &'a str,
    pub type_name: &'a str,
    pub serialization_format: &'a str,
    pub offered_qos_profiles: &'a str,
    pub type_description_hash: &'a str,
    pub message_count: u64,
}

/// The whole of a bag's metadata, in rosbag2's `BagMetadata` fields.
#[derive(Debug, Clone)]
pub(crate) struct BagMetadata<'a> {
    pub files: &'a [FileEntry],
    pub starting_time_ns: u64,
    pub duration_ns: u64,
    pub message_count: u64,
    pub topics: Vec<TopicEntry<'a>>,
}

/// Version 8 (Jazzy's last before string QoS enums): Humble ignores the fields it does not know
/// (it never checks the version), Jazzy and rosbags read it, and the QoS stays a YAML string.
pub(crate) const METADATA_VERSION: u32 = 8;

impl BagMetadata<'_> {
    /// `BagMetadata` as YAML, each line prefixed with `indent`.
    fn body(&self, indent: &str) -> String {
        let mut s = String::new();
        let i = indent;
        let _ = writeln!(s, "{i}version: {METADATA_VERSION}");
        let _ = writeln!(s, "{i}storage_identifier: mcap");
        let _ = writeln!(s, "{i}duration:\n{i}  nanoseconds: {}", self.duration_ns);
        let _ = writeln!(s, "{i}starting_time:\n{i}  nanoseconds_since_epoch: {}", self.starting_time_ns);
        let _ = writeln!(s, "{i}message_count: {}", self.message_count);
        if self.topics.is_empty() {
            let _ = writeln!(s, "{i}topics_with_message_count: []");
        } else {
            let _ = writeln!(s, "{i}topics_with_message_count:");
        }
        for t in &self.topics {
            let _ = writeln!(s, "{i}  - topic_metadata:");
            let _ = writeln!(s, "{i}      name: {}", quote(t.name));
            let _ = writeln!(s, "{i}      type: {}", quote(t.type_name));
            let _ = writeln!(s, "{i}      serialization_format: {}", quote(t.serialization_format));
            let _ = writeln!(s, "{i}      offered_qos_profiles: {}", quote(t.offered_qos_profiles));
            let _ = writeln!(s, "{i}      type_description_hash: {}", quote(t.type_description_hash));
            let _ = writeln!(s, "{i}    message_count: {}", t.message_count);
        }
        // rosbag2's own compression (whole files or messages) is not used: MCAP compresses chunks
        // inside the file, which every MCAP reader undoes itself.
        let _ = writeln!(s, "{i}compression_format: \"\"");
        let _ = writeln!(s, "{i}compression_mode: \"\"");
        let _ = writeln!(s, "{i}relative_file_paths:");
        for f in self.files {
            let _ = writeln!(s, "{i}  - {}", quote(&f.name));
        }
        let _ = writeln!(s, "{i}files:");
        for f in self.files {
            let _ = writeln!(s, "{i}  - path: {}", quote(&f.name));
            let _ = writeln!(s, "{i}    starting_time:\n{i}      nanoseconds_since_epoch: {}", f.starting_time_ns);
            let _ = writeln!(s, "{i}    duration:\n{i}      nanoseconds: {}", f.duration_ns);
            let _ = writeln!(s, "{i}    message_count: {}", f.message_count);
        }
        // An empty map, not `~`: yaml-cpp's map conversion rejects a null node.
        let _ = writeln!(s, "{i}custom_data: {{}}");
        let _ = writeln!(s, "{i}ros_distro: \"\"");
        s
    }

    /// The metadata.yaml file.
    pub fn to_file_yaml(&self) -> String {
        format!("rosbag2_bagfile_information:\n{}", self.body("  "))
    }

    /// What rosbag2 (Iron and later) stores in the MCAP Metadata record `rosbag2`, key
    /// `serialized_metadata`: the same fields without the top-level key.
    pub fn to_serialized(&self) -> String {
        self.body("")
    }
}

/// A YAML double-quoted scalar (always quoted: topic names start with `/`, QoS text has newlines).
fn quote(s: &str) -> String {
    let mut q = String::with_capacity(s.len() + 2);
    q.push('"');
    for ch in s.chars() {
        match ch {
            '"' => q.push_str("\\\""),
            '\\' => q.push_str("\\\\"),
            '\n' => q.push_str("\\n"),
            '\t' => q.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(q, "\\x{:02x}", c as u32);
            }
            c => q.push(c),
        }
    }
    q.push('"');
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_matches_rosbag2_integer_form_and_reads_back() {
        let best_effort = Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 10 };
        let y = qos_to_yaml(&best_effort);
        assert!(y.starts_with("- history: 1\n  depth: 10\n  reliability: 2\n  durability: 2\n  deadline:\n    sec: 9223372036\n"), "{y}");
        assert!(y.ends_with("avoid_ros_namespace_conventions: false"));
        assert_eq!(qos_from_yaml(&y), Some(best_effort));
        let latched = Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1 };
        assert!(qos_to_yaml(&latched).contains("durability: 1"));
        assert_eq!(qos_from_yaml(&qos_to_yaml(&latched)), Some(latched));
        // Jazzy's string form.
        let jazzy = "- history: keep_all\n  depth: 0\n  reliability: best_effort\n  durability: transient_local\n";
        assert_eq!(
            qos_from_yaml(jazzy),
            Some(Qos { reliability: Reliability::BestEffort, durability: Durability::TransientLocal, depth: 1000 })
        );
        assert_eq!(qos_from_yaml(""), None);
        assert_eq!(qos_from_yaml("- reliability: 7\n  durability: 1"), None);
    }

    #[test]
    fn quote_escapes() {
        assert_eq!(quote("a\"b\\c\nd"), r#""a\"b\\c\nd""#);
    }
}
