//! DDS Security as ROS 2 sets it up (SROS2): which participant runs secured, and with which files.
//!
//! The environment is rcl's: security is on only with `ROS_SECURITY_ENABLE=true`; the files of a
//! process are those of its **enclave** in the keystore `ROS_SECURITY_KEYSTORE`, the directory
//! `enclaves/<enclave>` (`enclaves/` itself for the enclave `/`), holding `identity_ca.cert.pem`,
//! `cert.pem`, `key.pem`, `permissions_ca.cert.pem`, `governance.p7s` and `permissions.p7s`, as
//! `ros2 security create_enclave` (or `furuta security create-enclave`) writes them. The enclave
//! is `ROS_SECURITY_ENCLAVE_OVERRIDE` if set, else `--ros-args --enclave NAME`, else the process's
//! own: ROS 2 defaults to `/`; a furuta process to its namespace and the kinds of the nodes it runs
//! ([`default_enclave`]), so that each process gets the permissions of what it runs.
//! `ROS_SECURITY_STRATEGY=Enforce` refuses to start without the keystore, the enclave or one of its
//! files; any other value (permissive, rcl's default) runs unsecured with a warning, as rcl does.
//! RustDDS's built-in plugins then authenticate every peer against the identity CA, check its
//! signed permissions against the permissions CA, and encrypt and sign as the governance says.

use std::path::{Path, PathBuf};

use crate::{DdsError, DiscoveryRange};

/// The files a secured participant needs in its enclave directory (rmw_dds_common's names).
pub const ENCLAVE_FILES: [&str; 6] =
    ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"];

/// The security variables of the environment, as read at start.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SecurityEnv {
    /// `ROS_SECURITY_ENABLE` is exactly `true`.
    pub enabled: bool,
    /// `ROS_SECURITY_STRATEGY` is exactly `Enforce`.
    pub enforce: bool,
    /// `ROS_SECURITY_KEYSTORE`, if set and not empty.
    pub keystore: Option<PathBuf>,
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE`, if set and not empty.
    pub enclave_override: Option<String>,
}

impl SecurityEnv {
    pub fn from_env() -> Self {
        Self::from_vars(|name| std::env::var(name).ok())
    }

    pub fn from_vars(var: impl Fn(&str) -> Option<String>) -> Self {
        let set = |name: &str| var(name).filter(|v| !v.is_empty());
        Self {
            enabled: set("ROS_SECURITY_ENABLE").as_deref() == Some("true"),
            enforce: set("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce"),
            keystore: set("ROS_SECURITY_KEYSTORE").map(PathBuf::from),
            enclave_override: set("ROS_SECURITY_ENCLAVE_OVERRIDE"),
        }
    }

    /// The error of a process that must run secured and has no keystore to do it with, if it is
    /// one: read with the environment, so that nothing starts.
    pub fn refusal(&self) -> Option<DdsError> {
        (self.enabled && self.enforce && self.keystore.is_none()).then(|| {
            DdsError::Usage(
                "DDS security (ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce): ROS_SECURITY_KEYSTORE is not set".into(),
            )
        })
    }

    /// Refuses, when secured, a process with two subscribers of the 500 Hz loop (`what` names
    /// them): RustDDS's security plugins stall such a stream once its writer's reliable window
    /// fills (third_party/rustdds/PATCHED.md, "Still open").
    pub fn refuse_two_loop_readers(&self, what: &str) -> Result<(), DdsError> {
        if self.enabled {
            return Err(DdsError::Usage(format!(
                "{what} with DDS security (ROS_SECURITY_ENABLE=true): two subscribers of the 500 Hz loop in one process stall \
                 a secured stream; run them in two processes"
            )));
        }
        Ok(())
    }

    /// The enclave directory of a participant whose enclave is `enclave` (unless overridden), or
    /// `None` for an unsecured one: security off, or permissive with something missing (logged).
    pub fn enclave_dir(&self, enclave: &str) -> Result<Option<PathBuf>, DdsError> {
        if !self.enabled {
            return Ok(None);
        }
        let enclave = self.enclave_override.as_deref().unwrap_or(enclave);
        let problem = match (&self.keystore, check_enclave_name(enclave)) {
            (_, Err(e)) => return Err(e), // a malformed name is refused whatever the strategy
            (None, _) => "ROS_SECURITY_KEYSTORE is not set".to_string(),
            (Some(keystore), Ok(())) => {
                let dir = enclave_path(keystore, enclave);
                let missing: Vec<&str> = ENCLAVE_FILES.iter().copied().filter(|f| !dir.join(f).is_file()).collect();
                if missing.is_empty() {
                    return Ok(Some(dir));
                }
                if dir.is_dir() {
                    format!("the enclave {enclave} ({}) lacks {}", dir.display(), missing.join(", "))
                } else {
                    format!(
                        "the keystore {} has no enclave {enclave} ({} does not exist; `furuta security create-enclave {} {enclave}` makes it)",
                        keystore.display(),
                        dir.display(),
                        keystore.display()
                    )
                }
            }
        };
        if self.enforce {
            Err(DdsError::Usage(format!("DDS security (ROS_SECURITY_STRATEGY=Enforce): {problem}")))
        } else {
            tracing::warn!("DDS security is enabled but {problem}: running WITHOUT security (ROS_SECURITY_STRATEGY=Enforce refuses to)");
            Ok(None)
        }
    }
}

/// `keystore/enclaves/<enclave>`; `keystore/enclaves` for `/`.
pub fn enclave_path(keystore: &Path, enclave: &str) -> PathBuf {
    let mut dir = keystore.join("enclaves");
    for part in enclave.split('/').filter(|p| !p.is_empty()) {
        dir.push(part);
    }
    dir
}

/// An enclave name as rcl validates it: absolute, `/`-separated names of letters, digits and `_`,
/// not starting with a digit.
pub fn check_enclave_name(enclave: &str) -> Result<(), DdsError> {
    let valid_part =
        |p: &str| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') && !p.starts_with(|c: char| c.is_ascii_digit());
    let ok = enclave == "/" || (enclave.starts_with('/') && enclave[1..].split('/').all(valid_part));
    if ok {
        Ok(())
    } else {
        Err(DdsError::Usage(format!(
            "enclave `{enclave}`: expected an absolute name of letters, digits and _ parts (e.g. /rig1/plant_evaluator)"
        )))
    }
}

/// The enclave a furuta process uses unless told another: its namespace and the kinds of the nodes
/// it runs, joined by `_` (`/rig1/plant_evaluator`, `/optimizer_recorder`).
pub fn default_enclave(namespace: &str, kinds: &[&str]) -> String {
    let ns = namespace.trim_end_matches('/');
    format!("{ns}/{}", kinds.join("_"))
}

/// The participant of a process: on `domain`, loopback only or not, secured with the files of
/// `enclave_dir` when given.
pub fn participant(domain: u16, discovery: DiscoveryRange, enclave_dir: Option<&Path>) -> Result<rustdds::DomainParticipant, DdsError> {
    let mut builder = rustdds::DomainParticipantBuilder::new(domain);
    if discovery == DiscoveryRange::Localhost {
        builder = builder.with_only_networks([std::net::Ipv4Addr::LOCALHOST]);
    }
    if let Some(dir) = enclave_dir {
        // key.pem is unencrypted, as sros2 writes it (the directory's permissions protect it).
        builder = builder.builtin_security(rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(dir, String::new()));
    }
    builder.build().map_err(|e| match enclave_dir {
        Some(dir) => DdsError::Setup(format!("secured DDS participant on domain {domain} with the enclave {}: {e:?}", dir.display())),
        None => DdsError::Setup(format!("DDS participant on domain {domain}: {e:?}")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> SecurityEnv {
        SecurityEnv::from_vars(|name| pairs.iter().find(|(k, _)| *k == name).map(|(_, v)| v.to_string()))
    }

    fn full_enclave(keystore: &Path, enclave: &str) -> PathBuf {
        let dir = enclave_path(keystore, enclave);
        std::fs::create_dir_all(&dir).unwrap();
        for f in ENCLAVE_FILES {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        dir
    }

    #[test]
    fn security_is_on_only_with_enable_exactly_true_as_in_rcl() {
        for value in ["", "1", "TRUE", "True", "yes"] {
            let e = env(&[("ROS_SECURITY_ENABLE", value), ("ROS_SECURITY_STRATEGY", "Enforce")]);
            assert_eq!(e.enclave_dir("/plant").unwrap(), None, "ROS_SECURITY_ENABLE={value}");
        }
        assert!(env(&[("ROS_SECURITY_ENABLE", "true")]).enabled);
        assert!(!env(&[("ROS_SECURITY_STRATEGY", "enforce")]).enforce, "only `Enforce` enforces");
    }

    #[test]
    fn enforce_refuses_a_missing_keystore_enclave_or_file_with_one_error_naming_it() {
        let ks = tempfile::tempdir().unwrap();
        let ks_s = ks.path().display().to_string();
        let e = env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce")]);
        let err = e.enclave_dir("/plant").unwrap_err().to_string();
        assert!(err.contains("Enforce") && err.contains("ROS_SECURITY_KEYSTORE is not set"), "{err}");

        let e = env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_STRATEGY", "Enforce"), ("ROS_SECURITY_KEYSTORE", &ks_s)]);
        let err = e.enclave_dir("/rig1/plant").unwrap_err().to_string();
        assert!(err.contains("no enclave /rig1/plant") && err.contains("create-enclave"), "{err}");

        let dir = full_enclave(ks.path(), "/rig1/plant");
        assert_eq!(e.enclave_dir("/rig1/plant").unwrap(), Some(dir.clone()));
        assert_eq!(dir, ks.path().join("enclaves/rig1/plant"));
        std::fs::remove_file(dir.join("permissions.p7s")).unwrap();
        let err = e.enclave_dir("/rig1/plant").unwrap_err().to_string();
        assert!(err.contains("lacks permissions.p7s"), "{err}");
    }

    #[test]
    fn permissive_runs_unsecured_where_enforce_would_refuse_and_the_override_wins() {
        let ks = tempfile::tempdir().unwrap();
        let ks_s = ks.path().display().to_string();
        let e = env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_KEYSTORE", &ks_s)]);
        assert_eq!(e.enclave_dir("/plant").unwrap(), None);
        let dir = full_enclave(ks.path(), "/bench");
        let e = env(&[("ROS_SECURITY_ENABLE", "true"), ("ROS_SECURITY_KEYSTORE", &ks_s), ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/bench")]);
        assert_eq!(e.enclave_dir("/plant").unwrap(), Some(dir));
        // The root enclave is the enclaves directory itself.
        assert_eq!(enclave_path(ks.path(), "/"), ks.path().join("enclaves"));
    }

    #[test]
    fn enclave_names_are_checked_and_a_process_defaults_to_its_namespace_and_kinds() {
        for good in ["/", "/plant", "/rig1/plant_evaluator", "/a/_b/C9"] {
            check_enclave_name(good).unwrap();
        }
        for bad in ["", "plant", "/rig1/", "//x", "/1rig", "/a-b", "/a/../b"] {
            assert!(check_enclave_name(bad).is_err(), "{bad}");
        }
        assert_eq!(default_enclave("/", &["optimizer", "recorder"]), "/optimizer_recorder");
        assert_eq!(default_enclave("/rig2", &["plant", "evaluator"]), "/rig2/plant_evaluator");
        assert_eq!(default_enclave("/rig2/", &["plant"]), "/rig2/plant");
    }
}
