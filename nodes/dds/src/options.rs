//! What a distributed run needs besides its nodes: domain, network range, names, readiness.

use std::collections::HashMap;
use std::time::Duration;

use furuta_runtime::topics;

use crate::DdsError;
use crate::security::SecurityEnv;

/// Which interfaces the participant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// 127.0.0.1 only: discovery and data stay on this machine (the default, and what tests use).
    Localhost,
    /// Every interface, as ROS 2's `SUBNET` (a lab network with the real Qube).
    Subnet,
}

/// One readiness condition: the run starts its nodes only once the graph has this many peers on a
/// topic (see the crate docs, "Readiness").
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ready {
    /// At least `count` subscriptions of `topic` matched with this process's writer (remote
    /// readers) or declared by a node of this process.
    Subscribers { topic: String, count: usize },
    /// At least `count` publications of `topic` matched with this process's reader (remote writers)
    /// or declared by a node of this process.
    Publishers { topic: String, count: usize },
}

impl Ready {
    pub fn topic(&self) -> &str {
        match self {
            Ready::Subscribers { topic, .. } | Ready::Publishers { topic, .. } => topic,
        }
    }

    /// What the evaluator needs before it requests its first episode: a plant and a controller
    /// that hear `/episode/request`, and the state and command streams it judges. Topic names are
    /// the evaluator's own (the executor applies the remapping).
    pub fn evaluator() -> Vec<Ready> {
        vec![
            Ready::Subscribers { topic: topics::EPISODE_REQUEST.into(), count: 2 },
            Ready::Publishers { topic: topics::STATE.into(), count: 1 },
            Ready::Publishers { topic: topics::COMMAND.into(), count: 1 },
        ]
    }

    /// The same where the plant runs the law in its own loop (`loop:=local`): the plant alone
    /// hears the request, and publishes both streams; and `remote` subscribers of both streams in
    /// other processes (a recorder) are matched first, since a volatile writer sends nothing to a
    /// reader it has not matched yet (a bag then missed the first seconds of one stream).
    pub fn evaluator_of_local_loop(remote: usize) -> Vec<Ready> {
        let mut rules = Self::evaluator();
        rules[0] = Ready::Subscribers { topic: topics::EPISODE_REQUEST.into(), count: 1 };
        if remote > 0 {
            // The evaluator here is one subscriber of each.
            rules.push(Ready::Subscribers { topic: topics::STATE.into(), count: 1 + remote });
            rules.push(Ready::Subscribers { topic: topics::COMMAND.into(), count: 1 + remote });
        }
        rules
    }
}

/// Options of a distributed run.
#[derive(Debug, Clone)]
pub struct DdsOptions {
    /// DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    pub discovery: DiscoveryRange,
    /// ROS namespace of every node (`__ns`), `/` for none. It names the nodes; a node process
    /// started in a namespace (`furuta node`) also gets `remap` entries that put the graph's topics
    /// under it, `/diagnostics` and `/rosout` excepted (a rig: `/rig2/qube/state`).
    pub namespace: String,
    /// Node name overrides (`__node`): the node's own name → the name it runs under.
    pub node_names: HashMap<String, String>,
    /// Topic remapping (`-r from:=to`), absolute names: the node's name for a topic → the graph's.
    pub remap: HashMap<String, String>,
    /// `Context::now_ns` is the newest `/clock` seen instead of the system clock.
    pub use_sim_time: bool,
    /// The topics a wildcard subscriber (a recorder, a viewer) reads, DDS having no wildcard
    /// subscription: the graph's ([`furuta_runtime::topics::graph`]) unless set (several rigs:
    /// [`furuta_runtime::topics::graph_of_rigs`]). Remapped like a node's.
    pub wildcard_topics: Option<Vec<furuta_runtime::TopicSpec>>,
    /// SIGINT/SIGTERM stop the run (then every node's `on_shutdown`). Off for in-process uses that
    /// handle signals themselves; the `furuta node` command turns it on.
    pub handle_signals: bool,
    /// Conditions to meet before any node starts; the run fails after `ready_timeout`.
    pub ready: Vec<Ready>,
    pub ready_timeout: Duration,
    /// Extra wait after the conditions hold: the peers' side of discovery (their writers learning
    /// about this process's readers), which this participant cannot observe.
    pub settle: Duration,
    /// After `on_shutdown`, how long to keep the participant so final messages (0 V) go out.
    pub linger: Duration,
    /// Stop the run after this long (benchmarks, tests); `None`: until a node or a signal stops it.
    pub max_duration: Option<Duration>,
    /// The request/reply mapping of the parameter services: what the ROS 2 installation that calls
    /// them speaks (`RMW_IMPLEMENTATION`, see [`Self::from_env`]).
    pub service_mapping: ros2_client::ServiceMapping,
    /// The `ROS_SECURITY_*` variables ([`crate::security`]).
    pub security: SecurityEnv,
    /// The process's enclave (`--ros-args --enclave`); `None`: the default of whoever creates the
    /// participant ([`crate::security::default_enclave`] for `furuta node`, `/` otherwise).
    pub enclave: Option<String>,
}

impl Default for DdsOptions {
    fn default() -> Self {
        Self::localhost(0)
    }
}

impl DdsOptions {
    /// Loopback-only options on `domain_id`, nothing to wait for.
    pub fn localhost(domain_id: u16) -> Self {
        Self {
            domain_id,
            discovery: DiscoveryRange::Localhost,
            namespace: "/".into(),
            node_names: HashMap::new(),
            remap: HashMap::new(),
            use_sim_time: false,
            wildcard_topics: None,
            handle_signals: false,
            ready: Vec::new(),
            ready_timeout: Duration::from_secs(10),
            settle: Duration::from_millis(100),
            linger: Duration::from_millis(100),
            max_duration: None,
            service_mapping: ros2_client::ServiceMapping::Enhanced,
            security: SecurityEnv::default(),
            enclave: None,
        }
    }

    /// Options from the ROS 2 environment: `ROS_DOMAIN_ID` (default 0),
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE` (`LOCALHOST`, `SUBNET`, `SYSTEM_DEFAULT`) and the older
    /// `ROS_LOCALHOST_ONLY=1`. Without either variable the range is **localhost** (ROS 2 defaults
    /// to the subnet; we default to the safe side: set `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET` for a
    /// lab network). `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` serves the parameter services with
    /// rmw_cyclonedds' request/reply mapping; anything else with the RPC-over-DDS "enhanced" one
    /// that rmw_fastrtps (the default) and rmw_connextdds use.
    pub fn from_env() -> Result<Self, DdsError> {
        Self::from_vars(|name| std::env::var(name).ok())
    }

    /// [`Self::from_env`] over any variable source (for tests).
    pub fn from_vars(var: impl Fn(&str) -> Option<String>) -> Result<Self, DdsError> {
        let domain_id = match var("ROS_DOMAIN_ID").filter(|v| !v.trim().is_empty()) {
            None => 0,
            Some(v) => v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= 232)
                .ok_or_else(|| DdsError::Usage(format!("ROS_DOMAIN_ID={v}: expected an integer 0..=232")))?,
        };
        let discovery = match var("ROS_AUTOMATIC_DISCOVERY_RANGE").map(|v| v.trim().to_ascii_uppercase()).filter(|v| !v.is_empty()) {
            Some(v) if v == "LOCALHOST" => DiscoveryRange::Localhost,
            Some(v) if v == "SUBNET" || v == "SYSTEM_DEFAULT" => DiscoveryRange::Subnet,
            Some(v) => {
                return Err(DdsError::Usage(format!(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE={v} is not supported (LOCALHOST, SUBNET or SYSTEM_DEFAULT)"
                )));
            }
            None => DiscoveryRange::Localhost, // also when ROS_LOCALHOST_ONLY=1
        };
        let service_mapping = match var("RMW_IMPLEMENTATION").as_deref().map(str::trim) {
            Some("rmw_cyclonedds_cpp") => ros2_client::ServiceMapping::Cyclone,
            _ => ros2_client::ServiceMapping::Enhanced,
        };
        let security = SecurityEnv::from_vars(&var);
        if let Some(refusal) = security.refusal() {
            return Err(refusal);
        }
        Ok(Self { domain_id, discovery, service_mapping, security, ..Self::localhost(domain_id) })
    }

    /// This process's participant: on the domain, in the discovery range, secured with its
    /// enclave's files when `ROS_SECURITY_ENABLE=true` ([`crate::security`]).
    pub fn participant(&self) -> Result<rustdds::DomainParticipant, DdsError> {
        let enclave = self.enclave.as_deref().unwrap_or("/");
        let dir = self.security.enclave_dir(enclave)?;
        if let Some(dir) = &dir {
            tracing::info!(enclave = %dir.display(), "DDS security on");
        }
        crate::security::participant(self.domain_id, self.discovery, dir.as_deref())
    }

    /// The graph's name for a node's topic.
    pub fn resolve(&self, topic: &str) -> String {
        self.remap.get(topic).cloned().unwrap_or_else(|| topic.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| pairs.iter().find(|(k, _)| *k == name).map(|(_, v)| v.to_string())
    }

    #[test]
    fn environment_is_read_and_localhost_is_the_default() {
        let o = DdsOptions::from_vars(vars(&[])).unwrap();
        assert_eq!((o.domain_id, o.discovery), (0, DiscoveryRange::Localhost));
        let o = DdsOptions::from_vars(vars(&[("ROS_DOMAIN_ID", "42"), ("ROS_AUTOMATIC_DISCOVERY_RANGE", "subnet")])).unwrap();
        assert_eq!((o.domain_id, o.discovery), (42, DiscoveryRange::Subnet));
        let o = DdsOptions::from_vars(vars(&[("ROS_LOCALHOST_ONLY", "1"), ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")])).unwrap();
        assert_eq!(o.discovery, DiscoveryRange::Localhost);
        assert!(DdsOptions::from_vars(vars(&[("ROS_DOMAIN_ID", "300")])).unwrap_err().to_string().contains("ROS_DOMAIN_ID=300"));
        assert!(DdsOptions::from_vars(vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")])).is_err());
        assert_eq!(o.service_mapping, ros2_client::ServiceMapping::Enhanced);
        let o = DdsOptions::from_vars(vars(&[("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")])).unwrap();
        assert_eq!(o.service_mapping, ros2_client::ServiceMapping::Cyclone);
    }
}

/// RustDDS picks its interfaces (and the loopback-only range) from `netdev::get_interfaces()`, which
/// this workspace builds on getifaddrs(3) (`third_party/netdev`). These tests hold it against
/// iproute2's netlink answer, an independent reading of the kernel's tables.
#[cfg(test)]
mod interface_table {
    use std::collections::BTreeSet;
    use std::net::IpAddr;
    use std::process::Command;

    /// (index, name, mtu, loopback, multicast, {address/prefix}) per interface.
    type Row = (u32, String, Option<u32>, bool, bool, BTreeSet<(IpAddr, u8)>);

    fn ours() -> Vec<Row> {
        netdev::get_interfaces()
            .into_iter()
            .map(|i| {
                let nets = i.ipv4.iter().map(|n| (IpAddr::V4(n.addr()), n.prefix_len()));
                let nets = nets.chain(i.ipv6.iter().map(|n| (IpAddr::V6(n.addr()), n.prefix_len()))).collect();
                (i.index, i.name.clone(), i.mtu, i.is_loopback(), i.is_multicast(), nets)
            })
            .collect()
    }

    /// `ip -j addr show`, or `None` where iproute2 is not installed.
    fn iproute2() -> Option<Vec<Row>> {
        let out = ["ip", "/usr/sbin/ip", "/sbin/ip"].iter().find_map(|ip| Command::new(ip).args(["-j", "addr", "show"]).output().ok())?;
        assert!(out.status.success(), "ip -j addr show: {}", String::from_utf8_lossy(&out.stderr));
        let links: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).expect("ip's JSON");
        let rows = links
            .iter()
            .map(|l| {
                let flags: Vec<&str> = l["flags"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
                let nets = l["addr_info"]
                    .as_array()
                    .map(|a| {
                        a.iter().map(|n| (n["local"].as_str().unwrap().parse().unwrap(), n["prefixlen"].as_u64().unwrap() as u8)).collect()
                    })
                    .unwrap_or_default();
                let mtu = l["mtu"].as_u64().map(|m| m as u32);
                (
                    l["ifindex"].as_u64().unwrap() as u32,
                    l["ifname"].as_str().unwrap().to_string(),
                    mtu,
                    flags.contains(&"LOOPBACK"),
                    flags.contains(&"MULTICAST"),
                    nets,
                )
            })
            .collect();
        Some(rows)
    }

    #[test]
    fn every_interface_and_address_is_the_one_iproute2_reads_over_netlink() {
        let ours = ours();
        // Every machine has the loopback interface with 127.0.0.1/8: the only one tests use.
        let lo = ours.iter().find(|r| r.5.contains(&(IpAddr::from([127, 0, 0, 1]), 8))).expect("an interface holding 127.0.0.1/8");
        assert!(lo.3, "the interface with 127.0.0.1 is flagged loopback: {lo:?}");
        let sysfs_index = std::fs::read_to_string(format!("/sys/class/net/{}/ifindex", lo.1)).expect("sysfs ifindex");
        assert_eq!(lo.0, sysfs_index.trim().parse::<u32>().unwrap(), "loopback's index");
        match iproute2() {
            // Interfaces without an address do not reach RustDDS, but they must agree too.
            Some(theirs) => assert_eq!(ours, theirs),
            None => eprintln!("iproute2 not installed: the table checked for the loopback interface only"),
        }
    }
}
