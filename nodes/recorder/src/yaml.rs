//! The two YAML texts rosbag2 keeps: a topic's `offered_qos_profiles` and the bag's `metadata.yaml`.
//!
//! Written by hand rather than through serde: the layout must match rosbag2's byte for byte where
//! its readers are picky (yaml-cpp `as<T>()` on each field), and it is a few lines.

use std::fmt::Write as _;

/// How a topic is offered; becomes `offered_qos_profiles` in the channel metadata and metadata.yaml.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub history: History,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    KeepLast(u32),
    KeepAll,
}

impl Qos {
    pub fn reliable(depth: u32) -> Self {
        Self { reliability: Reliability::Reliable, durability: Durability::Volatile, history: History::KeepLast(depth) }
    }

    pub fn best_effort(depth: u32) -> Self {
        Self { reliability: Reliability::BestEffort, ..Self::reliable(depth) }
    }

    pub fn transient_local(self) -> Self {
        Self { durability: Durability::TransientLocal, ..self }
    }

    /// rosbag2's serialisation of a one-profile list, in the integer enum form (metadata version
    /// ≤ 8): Humble reads only this, Jazzy detects it (`qos.cpp` decode). Enum values are rmw's:
    /// history KEEP_LAST 1 / KEEP_ALL 2, reliability RELIABLE 1 / BEST_EFFORT 2, durability
    /// TRANSIENT_LOCAL 1 / VOLATILE 2, liveliness AUTOMATIC 1; durations are RMW_DURATION_INFINITE.
    pub fn to_rosbag2_yaml(&self) -> String {
        let (history, depth) = match self.history {
            History::KeepLast(d) => (1, d),
            History::KeepAll => (2, 0),
        };
        let reliability = match self.reliability {
            Reliability::Reliable => 1,
            Reliability::BestEffort => 2,
        };
        let durability = match self.durability {
            Durability::TransientLocal => 1,
            Durability::Volatile => 2,
        };
        const INF: &str = "\n    sec: 9223372036\n    nsec: 854775807";
        format!(
            "- history: {history}\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n  \
             deadline:{INF}\n  lifespan:{INF}\n  liveliness: 1\n  liveliness_lease_duration:{INF}\n  \
             avoid_ros_namespace_conventions: false"
        )
    }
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
    pub file_name: &'a str,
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
        let _ = writeln!(s, "{i}compression_format: \"\"");
        let _ = writeln!(s, "{i}compression_mode: \"\"");
        let _ = writeln!(s, "{i}relative_file_paths:\n{i}  - {}", quote(self.file_name));
        let _ = writeln!(s, "{i}files:");
        let _ = writeln!(s, "{i}  - path: {}", quote(self.file_name));
        let _ = writeln!(s, "{i}    starting_time:\n{i}      nanoseconds_since_epoch: {}", self.starting_time_ns);
        let _ = writeln!(s, "{i}    duration:\n{i}      nanoseconds: {}", self.duration_ns);
        let _ = writeln!(s, "{i}    message_count: {}", self.message_count);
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
    fn qos_matches_rosbag2_integer_form() {
        let y = Qos::best_effort(10).to_rosbag2_yaml();
        assert!(y.starts_with("- history: 1\n  depth: 10\n  reliability: 2\n  durability: 2\n  deadline:\n    sec: 9223372036\n"), "{y}");
        assert!(y.ends_with("avoid_ros_namespace_conventions: false"));
        assert!(Qos::reliable(1).transient_local().to_rosbag2_yaml().contains("durability: 1"));
    }

    #[test]
    fn quote_escapes() {
        assert_eq!(quote("a\"b\\c\nd"), r#""a\"b\\c\nd""#);
    }
}
