//! The messages of the furuta-mobo graph (DESIGN §2): serde mirrors of `msg/*.msg`, their CDR
//! encoding (XCDR1 little endian with the 4-byte encapsulation header, as ROS 2 sends and rosbag2
//! records), and their MCAP `ros2msg` schema texts.

pub mod definition;
pub mod rig_time;
mod types;

use byteorder::LittleEndian;
use serde::{Serialize, de::DeserializeOwned};

pub use types::*;

/// The encapsulation header of a little-endian plain-CDR payload.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

#[derive(Debug, thiserror::Error)]
pub enum MsgError {
    #[error("payload of {type_name} is {len} bytes, shorter than the 4-byte CDR header")]
    Truncated { type_name: &'static str, len: usize },
    #[error("payload of {type_name} has encapsulation {found:02x?}, expected little-endian CDR {CDR_LE_HEADER:02x?}")]
    Encapsulation { type_name: &'static str, found: [u8; 4] },
    #[error("cannot decode {type_name}: {source}")]
    Decode { type_name: &'static str, source: cdr_encoding::Error },
    #[error("cannot encode {type_name}: {source}")]
    Encode { type_name: &'static str, source: cdr_encoding::Error },
    #[error("unknown message type `{0}`")]
    UnknownType(String),
}

/// A ROS 2 message type: its name, its `.msg` text and its CDR form.
pub trait RosMessage: Serialize + DeserializeOwned + Clone + Send + 'static {
    /// Fully qualified ROS name, `pkg/msg/Type`.
    const TYPE_NAME: &'static str;

    /// The DDS type name, `pkg::msg::dds_::Type_`.
    fn dds_type_name() -> String {
        let mut parts = Self::TYPE_NAME.split('/');
        let (pkg, _, ty) = (parts.next().unwrap_or(""), parts.next(), parts.next().unwrap_or(""));
        format!("{pkg}::msg::dds_::{ty}_")
    }

    /// The MCAP `ros2msg` schema (own text plus nested definitions).
    fn schema_text() -> String {
        definition::schema_text(Self::TYPE_NAME).unwrap_or_else(|e| panic!("built-in definition broken: {e}"))
    }

    /// CDR payload with the encapsulation header.
    fn to_cdr(&self) -> Result<Vec<u8>, MsgError> {
        let mut bytes = Vec::with_capacity(64);
        self.append_cdr(&mut bytes)?;
        Ok(bytes)
    }

    /// The same payload appended to `out` (the encoder aligns from its own start, so the bytes are
    /// those of [`Self::to_cdr`] wherever they land).
    fn append_cdr(&self, out: &mut Vec<u8>) -> Result<(), MsgError> {
        out.extend_from_slice(&CDR_LE_HEADER);
        cdr_encoding::to_writer::<_, LittleEndian, _>(&mut *out, self)
            .map_err(|source| MsgError::Encode { type_name: Self::TYPE_NAME, source })
    }

    /// Decode a CDR payload with the encapsulation header.
    fn from_cdr(bytes: &[u8]) -> Result<Self, MsgError> {
        if bytes.len() < 4 {
            return Err(MsgError::Truncated { type_name: Self::TYPE_NAME, len: bytes.len() });
        }
        let found = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if found != CDR_LE_HEADER {
            return Err(MsgError::Encapsulation { type_name: Self::TYPE_NAME, found });
        }
        cdr_encoding::from_bytes::<Self, LittleEndian>(&bytes[4..])
            .map(|(value, _)| value)
            .map_err(|source| MsgError::Decode { type_name: Self::TYPE_NAME, source })
    }
}

macro_rules! messages {
    ($($variant:ident => $name:literal),* $(,)?) => {
        $(impl RosMessage for $variant { const TYPE_NAME: &'static str = $name; })*

        /// Any message of the graph, as routed by the executors.
        #[derive(Debug, Clone, PartialEq)]
        pub enum Message { $($variant($variant)),* }

        impl Message {
            pub fn type_name(&self) -> &'static str {
                match self { $(Message::$variant(_) => $name),* }
            }

            pub fn to_cdr(&self) -> Result<Vec<u8>, MsgError> {
                match self { $(Message::$variant(m) => m.to_cdr()),* }
            }

            /// The CDR payload appended to `out`.
            pub fn append_cdr(&self, out: &mut Vec<u8>) -> Result<(), MsgError> {
                match self { $(Message::$variant(m) => m.append_cdr(out)),* }
            }

            /// Decode a payload of the named type.
            pub fn from_cdr(type_name: &str, bytes: &[u8]) -> Result<Message, MsgError> {
                match type_name {
                    $($name => Ok(Message::$variant($variant::from_cdr(bytes)?)),)*
                    other => Err(MsgError::UnknownType(other.to_string())),
                }
            }

            /// The message as JSON (field names as in the `.msg` file).
            pub fn to_json(&self) -> serde_json::Value {
                match self { $(Message::$variant(m) => serde_json::to_value(m).unwrap_or(serde_json::Value::Null)),* }
            }

            #[cfg(test)]
            pub(crate) fn shape(&self) -> shape::Shape {
                match self { $(Message::$variant(m) => shape::shape_of(m)),* }
            }

            /// Every routable type name.
            pub const TYPE_NAMES: &'static [&'static str] = &[$($name),*];
        }

        $(impl From<$variant> for Message { fn from(m: $variant) -> Self { Message::$variant(m) } })*
    };
}

messages! {
    QubeState => "furuta_msgs/msg/QubeState",
    QubeCommand => "furuta_msgs/msg/QubeCommand",
    EpisodeRequest => "furuta_msgs/msg/EpisodeRequest",
    EpisodeResult => "furuta_msgs/msg/EpisodeResult",
    Candidate => "furuta_msgs/msg/Candidate",
    Evaluation => "furuta_msgs/msg/Evaluation",
    ParetoFront => "furuta_msgs/msg/ParetoFront",
    Clock => "rosgraph_msgs/msg/Clock",
    JointState => "sensor_msgs/msg/JointState",
    DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
    StringMsg => "std_msgs/msg/String",
    Log => "rcl_interfaces/msg/Log",
    TFMessage => "tf2_msgs/msg/TFMessage",
}

impl RosMessage for ParetoPoint {
    const TYPE_NAME: &'static str = "furuta_msgs/msg/ParetoPoint";
}
impl RosMessage for Time {
    const TYPE_NAME: &'static str = "builtin_interfaces/msg/Time";
}
impl RosMessage for Header {
    const TYPE_NAME: &'static str = "std_msgs/msg/Header";
}
impl RosMessage for DiagnosticStatus {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticStatus";
}
impl RosMessage for KeyValue {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/KeyValue";
}
impl RosMessage for Vector3 {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/Vector3";
}
impl RosMessage for Quaternion {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/Quaternion";
}
impl RosMessage for Transform {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/Transform";
}
impl RosMessage for TransformStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/TransformStamped";
}

/// One sample value of every routable type (non-empty sequences), for tests and cross-checks.
pub mod samples;
#[cfg(test)]
mod shape;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header() {
        for msg in samples::all() {
            let bytes = msg.to_cdr().unwrap();
            assert_eq!(bytes[..4], CDR_LE_HEADER);
            assert_eq!(Message::from_cdr(msg.type_name(), &bytes).unwrap(), msg);
        }
    }

    /// Appended after bytes of any length, a payload is the same bytes (alignment counts from the
    /// payload's start, not the buffer's); a batch of several payloads relies on it.
    #[test]
    fn appended_payloads_do_not_depend_on_what_is_before_them() {
        for msg in samples::all() {
            let alone = msg.to_cdr().unwrap();
            for prefix in 1..8 {
                let mut out = vec![0xAAu8; prefix];
                msg.append_cdr(&mut out).unwrap();
                assert_eq!(out[prefix..], alone[..], "{} after {prefix} bytes", msg.type_name());
            }
        }
    }

    #[test]
    fn known_layout_of_a_command() {
        // Hand-computed XCDR1: sec i32, nanosec u32, episode u32, step u32, then f64 at offset 16.
        let cmd = QubeCommand { stamp: Time { sec: 1, nanosec: 2 }, episode_id: 3, step: 4, voltage: 1.5 };
        let mut expected = CDR_LE_HEADER.to_vec();
        for word in [1u32, 2, 3, 4] {
            expected.extend_from_slice(&word.to_le_bytes());
        }
        expected.extend_from_slice(&1.5f64.to_le_bytes());
        assert_eq!(cmd.to_cdr().unwrap(), expected);
    }

    #[test]
    fn bad_payloads_are_named() {
        let err = QubeState::from_cdr(&[0, 1]).unwrap_err().to_string();
        assert!(err.contains("QubeState") && err.contains("shorter"), "{err}");
        let err = QubeState::from_cdr(&[0, 0, 0, 0, 1]).unwrap_err().to_string();
        assert!(err.contains("encapsulation"), "{err}");
        let err = QubeState::from_cdr(&[0, 1, 0, 0, 1, 2]).unwrap_err().to_string();
        assert!(err.contains("cannot decode furuta_msgs/msg/QubeState"), "{err}");
        assert!(Message::from_cdr("std_msgs/msg/Bool", &CDR_LE_HEADER).is_err());
    }

    #[test]
    fn dds_names() {
        assert_eq!(QubeState::dds_type_name(), "furuta_msgs::msg::dds_::QubeState_");
        assert_eq!(Clock::dds_type_name(), "rosgraph_msgs::msg::dds_::Clock_");
        assert_eq!(StringMsg::dds_type_name(), "std_msgs::msg::dds_::String_");
        assert_eq!(TFMessage::dds_type_name(), "tf2_msgs::msg::dds_::TFMessage_");
    }
}
