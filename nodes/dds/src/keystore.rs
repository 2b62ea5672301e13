//! Keystores and enclaves laid out as `ros2 security create_keystore` and `create_enclave` (sros2)
//! write them, for `furuta security`, so that a keystore made by either works with both:
//!
//! ```text
//! public/ca.cert.pem            the CA (EC P-256, CN=sros2CA, 10 years), both identity and permissions CA
//! public/{identity,permissions}_ca.cert.pem -> ca.cert.pem
//! private/ca.key.pem            its key (PKCS#8, unencrypted: protect the directory)
//! private/{identity,permissions}_ca.key.pem -> ca.key.pem
//! enclaves/governance.xml, governance.p7s      the domain's rules, S/MIME-signed by the CA
//! enclaves/<name>/cert.pem, key.pem            the enclave's identity (CN=<name>)
//! enclaves/<name>/permissions.xml, .p7s        what it may publish and subscribe, signed
//! enclaves/<name>/{identity,permissions}_ca.cert.pem -> ../…/public/…, governance.p7s -> ../…/governance.p7s
//! ```
//!
//! The governance is sros2's: no unauthenticated participant, discovery and liveliness encrypted,
//! RTPS messages signed, every topic access-controlled with its data and metadata encrypted. The
//! permissions are the graph's ([`Grant::Nodes`]: each node kind's topics, in the enclave's
//! namespace) or, as sros2's default policy, every topic ([`Grant::AllowAll`]).

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use furuta_runtime::topics;
use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::BasicConstraints;
use openssl::x509::{X509, X509NameBuilder};

use crate::DdsError;
use crate::security::{check_enclave_name, enclave_path};

/// The certificates' validity, as sros2 gives them: from a day ago (clock skew) for ten years.
const VALID_DAYS: u32 = 3650;

/// What a node kind publishes and subscribes, by the graph's topic names. A name is put under the
/// enclave's namespace as a rig's topics are (`/diagnostics` and `/rosout` stay global); a name
/// that starts with `*` is the topic of every rig and of the root namespace (the optimizer's
/// `*/optimizer/candidate`); `*` alone is every topic (a recorder).
#[derive(Debug, Clone, Copy)]
pub struct Access {
    pub publishes: &'static [&'static str],
    pub subscribes: &'static [&'static str],
}

/// What an enclave is allowed.
#[derive(Debug, Clone)]
pub enum Grant {
    /// The union of these node kinds' [`Access`] (one process can run several), in the namespace
    /// the enclave's name gives (`/rig1/plant_evaluator`: `/rig1`), plus what every ROS 2 node uses.
    Nodes(Vec<(&'static str, Access)>),
    /// Every topic and service, as sros2's default policy (tools, benchmarks).
    AllowAll,
}

/// What every ROS 2 node of ros2-client uses: its logs and parameter events, the graph's status
/// topic, the clock, the participant's node list, and its parameter services (in its namespace).
fn every_node(namespace: &str) -> (Vec<String>, Vec<String>) {
    let common = ["rt/rosout", "rt/parameter_events", "rt/diagnostics", "ros_discovery_info"].map(String::from);
    let mut publishes = common.to_vec();
    publishes.push(format!("rr{namespace}/*Reply"));
    let mut subscribes = common.to_vec();
    subscribes.extend(["rt/clock".to_string(), format!("rq{namespace}/*Request")]);
    (publishes, subscribes)
}

/// The DDS topic names (patterns) of one access list entry.
fn dds_names(namespace: &str, name: &str) -> Vec<String> {
    match name.strip_prefix('*') {
        Some("") => vec!["rt/*".into()],
        Some(rest) => vec![format!("rt{rest}"), format!("rt/*{rest}")],
        None => vec![format!("rt{}", topics::in_namespace(namespace, name))],
    }
}

impl Grant {
    /// (publish, subscribe) topic patterns of an enclave in `namespace` ("" for the root).
    pub fn topics(&self, namespace: &str) -> (Vec<String>, Vec<String>) {
        let (mut publishes, mut subscribes) = match self {
            Grant::AllowAll => {
                let all: Vec<String> = ["rt/*", "rq/*Request", "rr/*Reply", "ros_discovery_info"].map(String::from).to_vec();
                (all.clone(), all)
            }
            Grant::Nodes(kinds) => {
                let (mut p, mut s) = every_node(namespace);
                for (_, access) in kinds {
                    p.extend(access.publishes.iter().flat_map(|n| dds_names(namespace, n)));
                    s.extend(access.subscribes.iter().flat_map(|n| dds_names(namespace, n)));
                }
                (p, s)
            }
        };
        for list in [&mut publishes, &mut subscribes] {
            list.sort();
            list.dedup();
        }
        (publishes, subscribes)
    }
}

fn failed(what: &str) -> impl Fn(openssl::error::ErrorStack) -> DdsError + '_ {
    move |e| DdsError::Setup(format!("{what}: {e}"))
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> DdsError + '_ {
    move |e| DdsError::Setup(format!("{}: {e}", path.display()))
}

fn new_key() -> Result<PKey<Private>, DdsError> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1).map_err(failed("EC group"))?;
    PKey::from_ec_key(EcKey::generate(&group).map_err(failed("EC key"))?).map_err(failed("EC key"))
}

/// A certificate for `key` with the subject CN=`common_name`, signed by `issuer` (self-signed when
/// `None`, a CA).
fn certificate(common_name: &str, key: &PKey<Private>, issuer: Option<(&X509, &PKey<Private>)>, now: u64) -> Result<X509, DdsError> {
    let f = failed("certificate");
    let mut name = X509NameBuilder::new().map_err(&f)?;
    name.append_entry_by_nid(Nid::COMMONNAME, common_name).map_err(&f)?;
    let name = name.build();
    let mut b = X509::builder().map_err(&f)?;
    b.set_version(2).map_err(&f)?;
    let mut serial = BigNum::new().map_err(&f)?;
    serial.rand(159, MsbOption::MAYBE_ZERO, false).map_err(&f)?;
    let serial = serial.to_asn1_integer().map_err(&f)?;
    b.set_serial_number(&serial).map_err(&f)?;
    b.set_subject_name(&name).map_err(&f)?;
    b.set_issuer_name(issuer.map_or(&*name, |(cert, _)| cert.subject_name())).map_err(&f)?;
    b.set_pubkey(key).map_err(&f)?;
    let (from, until) = (Asn1Time::from_unix((now - 86_400) as i64).map_err(&f)?, Asn1Time::from_unix(not_after(now) as i64).map_err(&f)?);
    b.set_not_before(&from).map_err(&f)?;
    b.set_not_after(&until).map_err(&f)?;
    let constraints = match issuer {
        None => BasicConstraints::new().critical().ca().pathlen(1).build(),
        Some(_) => BasicConstraints::new().build(),
    };
    b.append_extension(constraints.map_err(&f)?).map_err(&f)?;
    b.sign(issuer.map_or(key, |(_, k)| k), MessageDigest::sha256()).map_err(&f)?;
    Ok(b.build())
}

fn not_after(now: u64) -> u64 {
    now + u64::from(VALID_DAYS) * 86_400
}

/// `document` signed by the CA as `openssl smime -sign -text` does (detached, cleartext S/MIME).
fn sign(document: &[u8], ca: &X509, ca_key: &PKey<Private>) -> Result<Vec<u8>, DdsError> {
    let f = failed("S/MIME signature");
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let no_extra_certs: Stack<X509> = Stack::new().map_err(&f)?;
    let signed = Pkcs7::sign(ca, ca_key, &no_extra_certs, document, flags).map_err(&f)?;
    signed.to_smime(document, flags).map_err(&f)
}

/// Seconds since the epoch as `YYYY-MM-DDTHH:MM:SS` (UTC), the permissions' validity format.
fn iso_utc(secs: u64) -> String {
    let (year, month, day, hour, minute, second) = furuta_msgs::Time::utc_civil(secs);
    format!("{year:04}-{month:02}-{day:02}T{hour:02}:{minute:02}:{second:02}")
}

fn now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), DdsError> {
    std::fs::write(path, bytes).map_err(io(path))
}

/// A private file: 0600 from its creation.
fn write_private(path: &Path, bytes: &[u8]) -> Result<(), DdsError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut file = std::fs::OpenOptions::new().write(true).create(true).truncate(true).mode(0o600).open(path).map_err(io(path))?;
    file.write_all(bytes).map_err(io(path))
}

/// A relative symlink `link` → `target` (replacing one that is there).
fn symlink(target: &str, link: &Path) -> Result<(), DdsError> {
    if link.symlink_metadata().is_ok() {
        std::fs::remove_file(link).map_err(io(link))?;
    }
    std::os::unix::fs::symlink(target, link).map_err(io(link))
}

/// The DDS domains a keystore's documents cover: one (sros2 writes `ROS_DOMAIN_ID`'s) or a range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Domains {
    pub first: u16,
    pub last: u16,
}

impl Domains {
    pub fn one(domain: u16) -> Self {
        Self { first: domain, last: domain }
    }

    /// `D` or `D1-D2` (within ROS 2's 0–232).
    pub fn parse(text: &str) -> Result<Self, DdsError> {
        let bad = || DdsError::Usage(format!("domain `{text}`: expected D or D1-D2, within 0-232"));
        let number = |t: &str| t.trim().parse::<u16>().ok().filter(|d| *d <= 232).ok_or_else(bad);
        let domains = match text.split_once('-') {
            None => Self::one(number(text)?),
            Some((a, b)) => Self { first: number(a)?, last: number(b)? },
        };
        if domains.first > domains.last {
            return Err(bad());
        }
        Ok(domains)
    }

    fn xml(&self, indent: &str) -> String {
        if self.first == self.last {
            format!("{indent}<id>{}</id>", self.first)
        } else {
            format!("{indent}<id_range>\n{indent}  <min>{}</min>\n{indent}  <max>{}</max>\n{indent}</id_range>", self.first, self.last)
        }
    }
}

impl std::fmt::Display for Domains {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.first == self.last { write!(f, "{}", self.first) } else { write!(f, "{}-{}", self.first, self.last) }
    }
}

fn governance(domains: Domains) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
{}
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"#,
        domains.xml("        ")
    )
}

fn permissions(enclave: &str, domains: Domains, publishes: &[String], subscribes: &[String], now: u64) -> String {
    let list = |topics: &[String]| topics.iter().map(|t| format!("            <topic>{t}</topic>\n")).collect::<String>();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{enclave}">
      <subject_name>CN={enclave}</subject_name>
      <validity>
        <not_before>{}</not_before>
        <not_after>{}</not_after>
      </validity>
      <allow_rule>
        <domains>
{}
        </domains>
        <publish>
          <topics>
{}          </topics>
        </publish>
        <subscribe>
          <topics>
{}          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"#,
        iso_utc(now - 86_400),
        iso_utc(not_after(now)),
        domains.xml("          "),
        list(publishes),
        list(subscribes),
    )
}

/// The CA of a keystore: (certificate, key), read from `public/` and `private/`.
fn read_ca(keystore: &Path, role: &str) -> Result<(X509, PKey<Private>), DdsError> {
    let cert_path = keystore.join(format!("public/{role}_ca.cert.pem"));
    let key_path = keystore.join(format!("private/{role}_ca.key.pem"));
    let not_a_keystore = |p: &Path, e: std::io::Error| {
        DdsError::Usage(format!(
            "{} is not a keystore ({}: {e}; `furuta security create-keystore {}` makes one)",
            keystore.display(),
            p.display(),
            keystore.display()
        ))
    };
    let cert = std::fs::read(&cert_path).map_err(|e| not_a_keystore(&cert_path, e))?;
    let key = std::fs::read(&key_path).map_err(|e| not_a_keystore(&key_path, e))?;
    let cert = X509::from_pem(&cert).map_err(failed("the CA certificate"))?;
    let key = PKey::private_key_from_pem(&key).map_err(failed("the CA key"))?;
    Ok((cert, key))
}

/// `ros2 security create_keystore DIR`: a new CA and the signed governance for `domains`. Refuses a
/// directory that is a keystore already (its enclaves would no longer verify).
pub fn create_keystore(dir: &Path, domains: Domains) -> Result<(), DdsError> {
    if dir.join("public/ca.cert.pem").exists() || dir.join("enclaves/governance.p7s").exists() {
        return Err(DdsError::Usage(format!("{} is a keystore already (a new CA would orphan its enclaves)", dir.display())));
    }
    for sub in ["public", "private", "enclaves"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(io(dir))?;
    }
    let private = dir.join("private");
    std::fs::set_permissions(&private, std::os::unix::fs::PermissionsExt::from_mode(0o700)).map_err(io(&private))?;
    let now = now();
    let key = new_key()?;
    let cert = certificate("sros2CA", &key, None, now)?;
    write(&dir.join("public/ca.cert.pem"), &cert.to_pem().map_err(failed("PEM"))?)?;
    write_private(&dir.join("private/ca.key.pem"), &key.private_key_to_pem_pkcs8().map_err(failed("PEM"))?)?;
    for role in ["identity", "permissions"] {
        symlink("ca.cert.pem", &dir.join(format!("public/{role}_ca.cert.pem")))?;
        symlink("ca.key.pem", &dir.join(format!("private/{role}_ca.key.pem")))?;
    }
    let document = governance(domains);
    write(&dir.join("enclaves/governance.xml"), document.as_bytes())?;
    write(&dir.join("enclaves/governance.p7s"), &sign(document.as_bytes(), &cert, &key)?)
}

/// `ros2 security create_enclave KEYSTORE NAME`: an identity for `enclave` signed by the keystore's
/// identity CA, and its permissions on `domains` signed by the permissions CA. As sros2, an existing
/// identity is kept and the permissions are rewritten. Returns the enclave's directory.
pub fn create_enclave(keystore: &Path, enclave: &str, grant: &Grant, domains: Domains) -> Result<PathBuf, DdsError> {
    check_enclave_name(enclave)?;
    let (identity_ca, identity_key) = read_ca(keystore, "identity")?;
    let (permissions_ca, permissions_key) = read_ca(keystore, "permissions")?;
    let dir = enclave_path(keystore, enclave);
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let now = now();
    let (cert_path, key_path) = (dir.join("cert.pem"), dir.join("key.pem"));
    if !(cert_path.is_file() && key_path.is_file()) {
        let key = new_key()?;
        let cert = certificate(enclave, &key, Some((&identity_ca, &identity_key)), now)?;
        write_private(&key_path, &key.private_key_to_pem_pkcs8().map_err(failed("PEM"))?)?;
        write(&cert_path, &cert.to_pem().map_err(failed("PEM"))?)?;
    }
    // Links relative to the enclave directory, as sros2 makes them.
    let depth = enclave.split('/').filter(|p| !p.is_empty()).count();
    let up = "../".repeat(depth);
    symlink(&format!("{up}../public/identity_ca.cert.pem"), &dir.join("identity_ca.cert.pem"))?;
    symlink(&format!("{up}../public/permissions_ca.cert.pem"), &dir.join("permissions_ca.cert.pem"))?;
    if depth > 0 {
        symlink(&format!("{up}governance.p7s"), &dir.join("governance.p7s"))?;
    }
    let namespace = enclave.rsplit_once('/').map_or("", |(ns, _)| ns);
    let (publishes, subscribes) = grant.topics(namespace);
    let document = permissions(enclave, domains, &publishes, &subscribes, now);
    write(&dir.join("permissions.xml"), document.as_bytes())?;
    write(&dir.join("permissions.p7s"), &sign(document.as_bytes(), &permissions_ca, &permissions_key)?)?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    const CONTROLLER: Access = Access { publishes: &[topics::COMMAND], subscribes: &[topics::EPISODE_REQUEST, topics::STATE] };
    const OPTIMIZER: Access = Access { publishes: &["*/optimizer/candidate"], subscribes: &["*"] };

    /// `openssl ARGS…` in `dir`: (success, stdout + stderr).
    fn openssl(dir: &Path, args: &[&str]) -> (bool, String) {
        let out = Command::new("openssl").args(args).current_dir(dir).output().expect("the openssl command (Debian's openssl package)");
        (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
    }

    #[test]
    fn dates_are_the_civil_calendar_as_date_prints_them() {
        for secs in [0u64, 951_782_400, 1_709_164_799, 1_798_070_400, 4_102_444_800, 253_402_300_799] {
            let out = Command::new("date").args(["-u", "-d", &format!("@{secs}"), "+%Y-%m-%dT%H:%M:%S"]).output().unwrap();
            assert_eq!(iso_utc(secs), String::from_utf8_lossy(&out.stdout).trim(), "{secs}");
        }
    }

    #[test]
    fn an_enclave_verifies_with_the_openssl_command_as_sros2_lays_it_out() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = tmp.path().join("ks");
        create_keystore(&ks, Domains::one(42)).unwrap();
        assert!(create_keystore(&ks, Domains::one(42)).unwrap_err().to_string().contains("a keystore already"));
        let dir = create_enclave(&ks, "/rig1/controller", &Grant::Nodes(vec![("controller", CONTROLLER)]), Domains::one(42)).unwrap();
        assert_eq!(dir, ks.join("enclaves/rig1/controller"));
        for f in crate::security::ENCLAVE_FILES {
            assert!(dir.join(f).is_file(), "{f}");
        }
        assert_eq!(std::fs::read_link(dir.join("identity_ca.cert.pem")).unwrap(), Path::new("../../../public/identity_ca.cert.pem"));
        assert_eq!(std::fs::read_link(dir.join("governance.p7s")).unwrap(), Path::new("../../governance.p7s"));
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(std::fs::metadata(dir.join("key.pem")).unwrap().permissions().mode() & 0o777, 0o600);

        // The identity chains to the CA, with the enclave as its subject.
        let (ok, out) = openssl(&dir, &["verify", "-CAfile", "identity_ca.cert.pem", "cert.pem"]);
        assert!(ok, "{out}");
        let (_, subject) = openssl(&dir, &["x509", "-in", "cert.pem", "-noout", "-subject", "-issuer"]);
        assert!(subject.contains("CN = /rig1/controller") && subject.contains("issuer=CN = sros2CA"), "{subject}");
        // Both documents carry the CA's valid signature over exactly the XML beside them.
        for (signed, xml) in [("governance.p7s", "../../governance.xml"), ("permissions.p7s", "permissions.xml")] {
            let (ok, out) =
                openssl(&dir, &["smime", "-verify", "-in", signed, "-CAfile", "permissions_ca.cert.pem", "-text", "-out", "/dev/stdout"]);
            assert!(ok, "{signed}: {out}");
            let original = std::fs::read_to_string(dir.join(xml)).unwrap();
            assert_eq!(out.replace("\r\n", "\n").trim_end_matches("Verification successful\n").trim(), original.trim(), "{signed}");
        }
        let xml = std::fs::read_to_string(dir.join("permissions.xml")).unwrap();
        assert!(xml.contains("<subject_name>CN=/rig1/controller</subject_name>") && xml.contains("<id>42</id>"), "{xml}");
        let (publishes, subscribes) = xml.split_once("<subscribe>").unwrap();
        for t in ["rt/rig1/qube/command", "rt/rosout", "rt/diagnostics", "rr/rig1/*Reply", "ros_discovery_info"] {
            assert!(publishes.contains(&format!("<topic>{t}</topic>")), "publishes {t}: {xml}");
        }
        for t in ["rt/rig1/qube/state", "rt/rig1/episode/request", "rq/rig1/*Request"] {
            assert!(subscribes.contains(&format!("<topic>{t}</topic>")), "subscribes {t}: {xml}");
        }
        assert!(!publishes.contains("qube/state") && !publishes.contains("rt/*<"), "{xml}");

        // A second call keeps the identity and rewrites the permissions.
        let cert = std::fs::read(dir.join("cert.pem")).unwrap();
        create_enclave(&ks, "/rig1/controller", &Grant::AllowAll, Domains::parse("40-42").unwrap()).unwrap();
        assert_eq!(std::fs::read(dir.join("cert.pem")).unwrap(), cert);
        let xml = std::fs::read_to_string(dir.join("permissions.xml")).unwrap();
        assert!(xml.contains("<topic>rt/*</topic>") && xml.contains("<min>40</min>") && xml.contains("<max>42</max>"), "{xml}");
        let (ok, out) = openssl(
            &dir,
            &["smime", "-verify", "-in", "permissions.p7s", "-CAfile", "permissions_ca.cert.pem", "-text", "-out", "/dev/null"],
        );
        assert!(ok, "{out}");
        for bad in ["233", "5-3", "a", "1-"] {
            assert!(Domains::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn any_rig_names_cover_the_root_and_every_namespace_and_globals_stay_global() {
        let (p, s) = Grant::Nodes(vec![("optimizer", OPTIMIZER)]).topics("");
        assert!(p.contains(&"rt/optimizer/candidate".into()) && p.contains(&"rt/*/optimizer/candidate".into()), "{p:?}");
        assert!(s.contains(&"rt/*".into()));
        let (p, _) =
            Grant::Nodes(vec![("plant", Access { publishes: &[topics::DIAGNOSTICS, topics::STATE], subscribes: &[] })]).topics("/rig3");
        assert!(p.contains(&"rt/diagnostics".into()) && p.contains(&"rt/rig3/qube/state".into()), "{p:?}");
        assert!(!p.iter().any(|t| t == "rt/rig3/diagnostics"), "{p:?}");
    }

    #[test]
    fn an_enclave_outside_a_keystore_or_with_a_bad_name_is_refused_by_name() {
        let tmp = tempfile::tempdir().unwrap();
        let err = create_enclave(tmp.path(), "/plant", &Grant::AllowAll, Domains::one(0)).unwrap_err().to_string();
        assert!(err.contains("is not a keystore") && err.contains("create-keystore"), "{err}");
        create_keystore(tmp.path(), Domains::one(0)).unwrap();
        let err = create_enclave(tmp.path(), "plant", &Grant::AllowAll, Domains::one(0)).unwrap_err().to_string();
        assert!(err.contains("enclave `plant`"), "{err}");
    }
}
