//! The ROS 2 security environment (SROS2), as rcl reads it: security is asked for with
//! `ROS_SECURITY_ENABLE=true`, and `ROS_SECURITY_STRATEGY=Enforce` refuses to run without it.
//!
//! This build cannot secure its participants: RustDDS 0.15's DDS Security plugins do not carry the
//! graph's traffic yet (README, "Who can reach the graph"). So a process asked for security
//! refuses to start under `Enforce`, and under the permissive strategy (rcl's default, which runs
//! unsecured where it cannot secure) starts unsecured with a warning. It never runs unsecured
//! silently while the environment says the lab's ROS 2 graph is secured.

use crate::DdsError;

/// The security variables of the environment, as read at start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SecurityEnv {
    /// `ROS_SECURITY_ENABLE` is exactly `true` (rcl's test).
    pub enabled: bool,
    /// `ROS_SECURITY_STRATEGY` is exactly `Enforce`.
    pub enforce: bool,
}

impl SecurityEnv {
    pub fn from_env() -> Self {
        Self::from_vars(|name| std::env::var(name).ok())
    }

    pub fn from_vars(var: impl Fn(&str) -> Option<String>) -> Self {
        Self {
            enabled: var("ROS_SECURITY_ENABLE").as_deref() == Some("true"),
            enforce: var("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce"),
        }
    }

    /// The error of a process asked to enforce security (which this build cannot give), if it is.
    pub fn refusal(&self) -> Option<DdsError> {
        (self.enabled && self.enforce).then(|| {
            DdsError::Usage(
                "ROS_SECURITY_ENABLE=true with ROS_SECURITY_STRATEGY=Enforce: this build cannot secure its DDS participants \
                 (README, \"Who can reach the graph\"), so it does not start; unset ROS_SECURITY_ENABLE to run unsecured"
                    .into(),
            )
        })
    }

    /// Whether a participant may start (unsecured, the only kind this build makes): not under
    /// `Enforce`; with a warning where security was asked for.
    pub fn check(&self) -> Result<(), DdsError> {
        if let Some(refusal) = self.refusal() {
            return Err(refusal);
        }
        if self.enabled {
            tracing::warn!(
                "ROS_SECURITY_ENABLE=true, but this build cannot secure its DDS participants: running WITHOUT DDS security \
                 (ROS_SECURITY_STRATEGY=Enforce refuses to start instead)"
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> SecurityEnv {
        SecurityEnv::from_vars(|name| pairs.iter().find(|(k, _)| *k == name).map(|(_, v)| v.to_string()))
    }

    #[test]
    fn security_asked_for_is_refused_under_enforce_and_warned_of_otherwise() {
        env(&[]).check().unwrap();
        // rcl: only the exact values count.
        for value in ["", "1", "TRUE", "True", "yes"] {
            env(&[("ROS_SECURITY_ENABLE", value), ("ROS_SECURITY_STRATEGY", "Enforce")]).check().unwrap();
        }
        env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "enforce")]).check().unwrap();
        env(&[("ROS_SECURITY_ENABLE", "true")]).check().unwrap();
        let err = env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce")]).check().unwrap_err();
        assert!(matches!(err, DdsError::Usage(_)), "an input error (exit 2): {err:?}");
        let err = err.to_string();
        assert!(err.contains("ROS_SECURITY_STRATEGY=Enforce") && err.contains("does not start") && !err.contains('\n'), "{err}");
    }
}
