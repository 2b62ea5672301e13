//! How a node's declared [`Qos`] becomes the ros2-client / DDS QoS of its writer and reader.
//!
//! | declared | writer | reader |
//! |---|---|---|
//! | reliable | reliable, blocks up to [`WRITE_BLOCK`] when RustDDS's send window (8192 unacknowledged samples) is full | reliable |
//! | best effort | best effort | best effort |
//! | volatile / transient local | the same | the same |
//! | depth d | keep last d | keep last d; **reliable: keep last max(d, [`RELIABLE_READER_DEPTH`])** |
//!
//! The one deviation, the deeper reliable reader history, is what makes lockstep over DDS lossless:
//! RustDDS acknowledges a sample when it reaches the participant's cache and then trims that cache
//! to the readers' history depth whether or not the application has taken the sample, so a
//! subscriber that is descheduled for more than `depth` samples (20 ms at 500 Hz, 2 ms at lockstep
//! speed) would silently lose states. History is not part of DDS QoS matching, so peers see no
//! difference. Liveliness, deadline and lifespan stay at the ROS 2 defaults.

use std::time::Duration;

use furuta_runtime::{Durability, Qos, Reliability};
use ros2_client::QosProfile;
use ros2_client::qos::{self, History, WhenFull};

/// The least history of a reliable reader (samples).
pub const RELIABLE_READER_DEPTH: usize = 8192;
/// How long a reliable write waits for room before the sample is dropped (with a warning).
pub const WRITE_BLOCK: Duration = Duration::from_secs(2);

fn base(q: &Qos, depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(match q.reliability {
            Reliability::Reliable => qos::Reliability::Reliable { when_full: WhenFull::Wait(WRITE_BLOCK) },
            Reliability::BestEffort => qos::Reliability::BestEffort,
        })
        .durability(match q.durability {
            Durability::Volatile => qos::Durability::Volatile,
            Durability::TransientLocal => qos::Durability::TransientLocal,
        })
        .history(History::KeepLast { depth: depth.max(1) })
}

/// The QoS of the writer of a topic declared with `q`.
pub fn writer_qos(q: &Qos) -> QosProfile {
    base(q, q.depth)
}

/// The QoS of the reader of a topic declared with `q`.
pub fn reader_qos(q: &Qos) -> QosProfile {
    match q.reliability {
        Reliability::Reliable => base(q, q.depth.max(RELIABLE_READER_DEPTH)),
        Reliability::BestEffort => base(q, q.depth),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_runtime::topics;

    #[test]
    fn loop_topics_are_reliable_with_a_deep_reader() {
        let w = writer_qos(&topics::LOOP);
        let r = reader_qos(&topics::LOOP);
        assert!(matches!(w.reliability, qos::Reliability::Reliable { .. }));
        assert_eq!(w.history, History::KeepLast { depth: topics::LOOP.depth });
        assert_eq!(r.history, History::KeepLast { depth: RELIABLE_READER_DEPTH });
        let c = reader_qos(&topics::CLOCK_QOS);
        assert_eq!((c.reliability, c.history), (qos::Reliability::BestEffort, History::KeepLast { depth: 1 }));
        assert_eq!(writer_qos(&topics::LATCHED).durability, qos::Durability::TransientLocal);
    }
}
