//! Typed DDS endpoints for the [`Message`] enum: one ros2-client `Publisher<T>` / `Subscription<T>`
//! per topic, chosen by the topic's ROS type name, so the wire form is exactly the serde/CDR form of
//! `furuta-msgs` (RustDDS encodes with the same `cdr-encoding` serde encoder, XCDR1 little endian).

use furuta_msgs::{
    Candidate, Clock, DiagnosticArray, EpisodeRequest, EpisodeResult, Evaluation, JointState, Log, Message, ParetoFront, QubeCommand,
    QubeState, RosMessage, StringMsg, TFMessage,
};
use ros2_client::{MessageInfo, MessageTypeName, Node as RosNode, Publisher, QosProfile, ReadError, Subscription, ros2::Name};

use crate::DdsError;

/// `pkg/msg/Type` → the ros2-client type name (whose `dds_msg_type()` is `pkg::msg::dds_::Type_`).
pub(crate) fn message_type_name(type_name: &str) -> Option<MessageTypeName> {
    let mut parts = type_name.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some("msg"), Some(ty), None) if !pkg.is_empty() && !ty.is_empty() => Some(MessageTypeName::new(pkg, ty)),
        _ => None,
    }
}

/// Create the DDS topic `rt/<name>` with the type of `type_name`.
fn topic(node: &RosNode, name: &str, type_name: &'static str, qos: &QosProfile) -> Result<rustdds::Topic, DdsError> {
    let ty = message_type_name(type_name).ok_or_else(|| DdsError::Setup(format!("{name}: type name {type_name} is not pkg/msg/Type")))?;
    let ros_name = Name::parse(name).map_err(|e| DdsError::Setup(format!("topic name {name}: {e:?}")))?;
    node.create_topic(&ros_name, ty, qos).map_err(|e| DdsError::Setup(format!("topic {name}: {e:?}")))
}

macro_rules! endpoints {
    ($($variant:ident),* $(,)?) => {
        /// A typed writer for one topic.
        pub(crate) enum Writer { $($variant(Publisher<$variant>)),* }

        /// A typed reader for one topic.
        pub(crate) enum Reader { $($variant(Subscription<$variant>)),* }

        impl Writer {
            pub(crate) fn create(node: &mut RosNode, name: &str, type_name: &'static str, qos: QosProfile) -> Result<Self, DdsError> {
                let t = topic(node, name, type_name, &qos)?;
                let err = |e: ros2_client::CreateError| DdsError::Setup(format!("publisher on {name}: {e:?}"));
                match type_name {
                    $(<$variant as RosMessage>::TYPE_NAME => Ok(Writer::$variant(node.create_publisher(&t, Some(qos)).map_err(err)?)),)*
                    other => Err(DdsError::Setup(format!("{name}: no DDS mapping for type {other}"))),
                }
            }

            /// Write one message; a message of another type than the writer's is refused.
            pub(crate) fn publish(&self, message: &Message) -> Result<(), String> {
                match (self, message) {
                    $((Writer::$variant(p), Message::$variant(m)) => p.publish(m.clone()).map_err(|e| e.to_string()),)*
                    (_, other) => Err(format!("cannot write a {} on this topic", other.type_name())),
                }
            }

            pub(crate) fn guid(&self) -> rustdds::GUID {
                match self { $(Writer::$variant(p) => p.guid()),* }
            }

            /// The ROS type name (`pkg/msg/Type`) of what this writer writes.
            pub(crate) fn type_name(&self) -> &'static str {
                match self { $(Writer::$variant(_) => <$variant as RosMessage>::TYPE_NAME),* }
            }

            /// Wait until every matched reliable reader has acknowledged all written (false: not
            /// within `max_wait`).
            pub(crate) fn wait_for_acknowledgments(&self, max_wait: std::time::Duration) -> bool {
                match self { $(Writer::$variant(p) => p.wait_for_acknowledgments(max_wait).unwrap_or(false)),* }
            }
        }

        impl Reader {
            pub(crate) fn create(node: &mut RosNode, name: &str, type_name: &'static str, qos: QosProfile) -> Result<Self, DdsError> {
                let t = topic(node, name, type_name, &qos)?;
                let err = |e: ros2_client::CreateError| DdsError::Setup(format!("subscription on {name}: {e:?}"));
                match type_name {
                    $(<$variant as RosMessage>::TYPE_NAME => Ok(Reader::$variant(node.create_subscription(&t, Some(qos)).map_err(err)?)),)*
                    other => Err(DdsError::Setup(format!("{name}: no DDS mapping for type {other}"))),
                }
            }

            /// Take one sample: `Ok(None)` when none is left; `Err` for a sample that did not decode
            /// (RustDDS has already moved past it).
            pub(crate) fn take(&self) -> Result<Option<(Message, MessageInfo)>, ReadError> {
                match self { $(Reader::$variant(s) => Ok(s.take()?.map(|(m, i)| (Message::$variant(m), i))),)* }
            }

            pub(crate) fn guid(&self) -> rustdds::GUID {
                match self { $(Reader::$variant(s) => s.guid()),* }
            }

            pub(crate) fn register(&mut self, registry: &mio::Registry, token: mio::Token) -> std::io::Result<()> {
                match self { $(Reader::$variant(s) => registry.register(s, token, mio::Interest::READABLE)),* }
            }
        }

        /// Every type name with a DDS mapping.
        pub(crate) const MAPPED_TYPES: &[&str] = &[$(<$variant as RosMessage>::TYPE_NAME),*];
    };
}

endpoints! {
    QubeState, QubeCommand, EpisodeRequest, EpisodeResult, Candidate, Evaluation, ParetoFront, Clock, JointState, DiagnosticArray,
    StringMsg, TFMessage, Log,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_routable_type_has_an_endpoint_and_the_same_dds_name() {
        for name in Message::TYPE_NAMES {
            assert!(MAPPED_TYPES.contains(name), "{name} has no DDS endpoint: add it to endpoints!{{}}");
        }
        assert_eq!(message_type_name(QubeState::TYPE_NAME).unwrap().dds_msg_type(), QubeState::dds_type_name());
        assert_eq!(message_type_name(Clock::TYPE_NAME).unwrap().dds_msg_type(), "rosgraph_msgs::msg::dds_::Clock_");
        assert!(message_type_name("furuta_msgs/QubeState").is_none());
    }
}
