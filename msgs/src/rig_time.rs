//! The rig-time record a plant with an automatic reset puts on `/diagnostics` as each episode
//! starts: which episode, the rig-seconds its reset took (every attempt), and the rig's running
//! totals. The evaluator adds the resets to its evaluation's rig time; a viewer sees the totals.
//! And the rig-lost record: whoever sees a rig die (the launcher of its process) says so, and the
//! optimizer hands that rig's candidate to another. One place builds and reads each, so the two
//! ends cannot drift apart.

use crate::{DiagnosticStatus, KeyValue};

/// The status name is `"<plant node>: rig time"`.
pub const STATUS_SUFFIX: &str = ": rig time";

/// One rig-time record (seconds on the rig's clock: simulated seconds on a simulated rig).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigTime {
    pub candidate_id: u32,
    pub episode_id: u32,
    /// The reset before this episode: from the end of the previous episode (or the first request)
    /// to this episode's step 0, failed attempts included.
    pub reset_s: f64,
    /// Totals since the plant started.
    pub episode_s_total: f64,
    pub reset_s_total: f64,
    /// Motor off with no episode asked for.
    pub idle_s_total: f64,
}

impl RigTime {
    pub fn status(&self, node: &str, hardware_id: &str) -> DiagnosticStatus {
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        DiagnosticStatus {
            level: DiagnosticStatus::OK,
            name: format!("{node}{STATUS_SUFFIX}"),
            message: format!("episode {} starts after a reset of {:.2} s", self.episode_id, self.reset_s),
            hardware_id: hardware_id.into(),
            values: vec![
                kv("candidate_id", self.candidate_id.to_string()),
                kv("episode_id", self.episode_id.to_string()),
                // Exact (shortest round-trip) so the evaluator's sums are the plant's.
                kv("reset_s", self.reset_s.to_string()),
                kv("episode_s_total", self.episode_s_total.to_string()),
                kv("reset_s_total", self.reset_s_total.to_string()),
                kv("idle_s_total", self.idle_s_total.to_string()),
            ],
        }
    }

    /// The record of a status, if it is one (any other status: None).
    pub fn parse(status: &DiagnosticStatus) -> Option<Self> {
        if !status.name.ends_with(STATUS_SUFFIX) {
            return None;
        }
        let get = |key: &str| status.values.iter().find(|kv| kv.key == key).map(|kv| kv.value.as_str());
        let float = |key: &str| get(key)?.parse::<f64>().ok().filter(|v| v.is_finite() && *v >= 0.0);
        Some(Self {
            candidate_id: get("candidate_id")?.parse().ok()?,
            episode_id: get("episode_id")?.parse().ok()?,
            reset_s: float("reset_s")?,
            episode_s_total: float("episode_s_total")?,
            reset_s_total: float("reset_s_total")?,
            idle_s_total: float("idle_s_total")?,
        })
    }
}

/// The status name of a rig-lost record is `"<rig namespace>: rig lost"`.
pub const LOST_SUFFIX: &str = ": rig lost";

/// A rig that can no longer evaluate (its process ended, or it stalled): level STALE.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigLost {
    /// The rig's namespace (`/rig2`).
    pub rig: String,
    pub reason: String,
}

impl RigLost {
    pub fn status(&self) -> DiagnosticStatus {
        DiagnosticStatus {
            level: DiagnosticStatus::STALE,
            name: format!("{}{LOST_SUFFIX}", self.rig),
            message: self.reason.clone(),
            hardware_id: String::new(),
            values: Vec::new(),
        }
    }

    /// The record of a status, if it is one.
    pub fn parse(status: &DiagnosticStatus) -> Option<Self> {
        let rig = status.name.strip_suffix(LOST_SUFFIX)?;
        (status.level == DiagnosticStatus::STALE).then(|| Self { rig: rig.to_string(), reason: status.message.clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rig_lost_record_reads_back_and_needs_its_level() {
        let lost = RigLost { rig: "/rig2".into(), reason: "its process was killed by signal 9".into() };
        let status = lost.status();
        assert_eq!(status.name, "/rig2: rig lost");
        assert_eq!(RigLost::parse(&status), Some(lost));
        assert_eq!(RigLost::parse(&DiagnosticStatus { level: DiagnosticStatus::OK, ..status }), None);
    }

    #[test]
    fn a_record_reads_back_exactly_and_other_statuses_are_not_records() {
        let r = RigTime {
            candidate_id: 7,
            episode_id: 301,
            reset_s: 0.1 + 0.2,
            episode_s_total: 1e5 / 3.0,
            reset_s_total: 2.5,
            idle_s_total: 0.0,
        };
        let status = r.status("/rig1/plant", "simulated twin");
        assert_eq!(status.name, "/rig1/plant: rig time");
        assert_eq!(RigTime::parse(&status), Some(r));
        let other = DiagnosticStatus { name: "/rig1/plant: reset".into(), ..status.clone() };
        assert_eq!(RigTime::parse(&other), None);
        let mut broken = status;
        broken.values[2].value = "NaN".into();
        assert_eq!(RigTime::parse(&broken), None, "a non-finite time is no record");
    }
}
