//! The rig watch: how the knowledge that a rig's process ended, or that a rig stalled, enters the
//! graph. A launcher that started the rig reports its end through a [`RigWatchHandle`] (from any
//! thread); a rig that has a candidate and has not requested or finished an episode (nor answered)
//! for the stall timeout is reported by the node itself, which looks about once a second. That
//! covers a rig whose process died where no launcher of ours sees it (another PC, a launch file):
//! its silence. The node puts a rig-lost record on `/diagnostics`, where the optimizer hears it
//! and hands the rig's candidate to another rig.

use std::sync::{Arc, Mutex};

use furuta_msgs::rig_time::RigLost;
use furuta_msgs::{DiagnosticArray, Header, Message, Time};
use furuta_runtime::topics::in_namespace;
use furuta_runtime::{Context, Interface, Node, NodeError, TickWaker, TopicSpec, topics};

#[derive(Default)]
struct Shared {
    lost: Vec<RigLost>,
    wake: Option<TickWaker>,
}

/// The launcher's side: report a rig lost.
#[derive(Clone, Default)]
pub struct RigWatchHandle(Arc<Mutex<Shared>>);

impl std::fmt::Debug for RigWatchHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigWatchHandle").finish()
    }
}

impl RigWatchHandle {
    pub fn report(&self, lost: RigLost) {
        let mut shared = self.0.lock().unwrap_or_else(|p| p.into_inner());
        shared.lost.push(lost);
        if let Some(wake) = &shared.wake {
            wake();
        }
    }

    /// Let the node look for stalled rigs now.
    fn poll(&self) {
        if let Some(wake) = &self.0.lock().unwrap_or_else(|p| p.into_inner()).wake {
            wake();
        }
    }
}

/// How often the node looks for stalled rigs.
const STALL_POLL: std::time::Duration = std::time::Duration::from_secs(1);

/// A rig's topics the watch hears it on: its candidate, episode request and result, evaluation.
const WATCHED: [&str; 4] = [topics::CANDIDATE, topics::EPISODE_REQUEST, topics::EPISODE_RESULT, topics::EVALUATION];

/// What the watch knows of one rig.
#[derive(Debug)]
struct Activity {
    namespace: String,
    /// Its candidate, episode request and result, and evaluation topics.
    topics: [String; 4],
    /// Sent a candidate it has not answered.
    busy: bool,
    /// When it was last heard (the graph's clock), ns.
    heard_ns: u64,
    lost: bool,
}

/// The node: publishes each reported rig once, as soon as the executor runs it, and reports a
/// busy rig that went silent for longer than the stall timeout.
#[derive(Debug)]
pub struct RigWatch {
    handle: RigWatchHandle,
    rigs: Vec<Activity>,
    stall_timeout_ns: u64,
}

impl RigWatch {
    pub fn new() -> (Self, RigWatchHandle) {
        let handle = RigWatchHandle::default();
        (Self { handle: handle.clone(), rigs: Vec::new(), stall_timeout_ns: u64::MAX }, handle)
    }

    /// Also report a rig of these that has a candidate and has been silent (no episode request or
    /// result, no evaluation) for `timeout`: it stalled.
    pub fn watching(mut self, namespaces: &[String], timeout: std::time::Duration) -> Self {
        self.rigs = namespaces
            .iter()
            .map(|ns| Activity {
                namespace: ns.clone(),
                topics: WATCHED.map(|t| in_namespace(ns, t)),
                busy: false,
                heard_ns: 0,
                lost: false,
            })
            .collect();
        self.stall_timeout_ns = timeout.as_nanos().min(u64::MAX as u128) as u64;
        self
    }

    fn report_stalled(&mut self, ctx: &mut dyn Context) {
        let now = ctx.now_ns();
        let timeout_s = self.stall_timeout_ns as f64 * 1e-9;
        for rig in self.rigs.iter_mut().filter(|r| r.busy && !r.lost) {
            if now.saturating_sub(rig.heard_ns) > self.stall_timeout_ns {
                rig.lost = true;
                let reason = format!("stalled: no episode request or result, and no evaluation, for {timeout_s:.0} s");
                self.handle.0.lock().unwrap_or_else(|p| p.into_inner()).lost.push(RigLost { rig: rig.namespace.clone(), reason });
            }
        }
    }

    fn publish_reported(&mut self, ctx: &mut dyn Context) {
        let lost = std::mem::take(&mut self.handle.0.lock().unwrap_or_else(|p| p.into_inner()).lost);
        if lost.is_empty() {
            return;
        }
        // A rig reported by the launcher is not reported stalled later.
        for rig in self.rigs.iter_mut().filter(|r| lost.iter().any(|l| l.rig == r.namespace)) {
            rig.lost = true;
        }
        let header = Header { stamp: Time::from_nanos(ctx.now_ns()), frame_id: String::new() };
        ctx.publish(topics::DIAGNOSTICS, DiagnosticArray { header, status: lost.iter().map(RigLost::status).collect() }.into());
    }
}

impl Node for RigWatch {
    fn name(&self) -> &str {
        "rig_watch"
    }

    fn interface(&self) -> Interface {
        // Each watched topic with the type and QoS the graph gives it, under each rig's namespace.
        let watched: Vec<TopicSpec> = topics::graph().into_iter().filter(|t| WATCHED.contains(&t.name.as_str())).collect();
        Interface {
            publishes: vec![TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT)],
            subscribes: self
                .rigs
                .iter()
                .flat_map(|r| watched.iter().map(|t| TopicSpec::new(&in_namespace(&r.namespace, &t.name), t.type_name, t.qos)))
                .collect(),
        }
    }

    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Some(rig) = self.rigs.iter_mut().find(|r| r.topics.iter().any(|t| t == topic)) {
            rig.heard_ns = ctx.now_ns();
            match message {
                Message::Candidate(_) => rig.busy = true,
                Message::Evaluation(_) => rig.busy = false,
                _ => {}
            }
        }
        Ok(())
    }

    /// Woken by a launcher's report, and about once a second while it watches rigs for stalls
    /// (by a thread that ends with the node and its handles).
    fn start_own_clock(&mut self, wake: TickWaker) -> bool {
        let mut shared = self.handle.0.lock().unwrap_or_else(|p| p.into_inner());
        let reported = !shared.lost.is_empty();
        shared.wake = Some(wake);
        if reported && let Some(wake) = &shared.wake {
            wake();
        }
        drop(shared);
        if !self.rigs.is_empty() && self.stall_timeout_ns < u64::MAX {
            let shared = Arc::downgrade(&self.handle.0);
            std::thread::spawn(move || {
                loop {
                    std::thread::sleep(STALL_POLL);
                    let Some(shared) = shared.upgrade() else { break };
                    RigWatchHandle(shared).poll();
                }
            });
        }
        true
    }

    fn on_tick(&mut self, _tick: furuta_runtime::Tick, ctx: &mut dyn Context) {
        self.report_stalled(ctx);
        self.publish_reported(ctx);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_runtime::Probe;

    #[test]
    fn a_reported_rig_wakes_the_node_and_goes_on_diagnostics_once() {
        let (mut node, handle) = RigWatch::new();
        let woken = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let counter = woken.clone();
        assert!(node.start_own_clock(Box::new(move || {
            counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        })));
        handle.report(RigLost { rig: "/rig2".into(), reason: "/rig2/plant+evaluator exited (signal: 9)".into() });
        assert_eq!(woken.load(std::sync::atomic::Ordering::SeqCst), 1);
        let mut probe = Probe::default();
        node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        let statuses: Vec<RigLost> = probe
            .messages()
            .flat_map(|m| match m {
                Message::DiagnosticArray(d) => d.status.iter().filter_map(RigLost::parse).collect(),
                _ => Vec::new(),
            })
            .collect();
        assert_eq!(statuses, vec![RigLost { rig: "/rig2".into(), reason: "/rig2/plant+evaluator exited (signal: 9)".into() }]);
    }

    fn lost(probe: &Probe) -> Vec<RigLost> {
        probe
            .messages()
            .flat_map(|m| match m {
                Message::DiagnosticArray(d) => d.status.iter().filter_map(RigLost::parse).collect(),
                _ => Vec::new(),
            })
            .collect()
    }

    /// A rig with a candidate that goes silent past the timeout is reported stalled, once; a rig
    /// that is heard, or has no candidate, is not.
    #[test]
    fn a_busy_rig_silent_past_the_timeout_is_reported_stalled_once() {
        let rigs = ["/rig1".to_string(), "/rig2".to_string(), "/rig3".to_string()];
        let (node, _handle) = RigWatch::new();
        let mut node = node.watching(&rigs, std::time::Duration::from_secs(10));
        let s = 1_000_000_000u64;
        let mut p = Probe::default();
        let candidate: Message = furuta_msgs::Candidate::default().into();
        let request: Message = furuta_msgs::EpisodeRequest::default().into();
        node.on_message("/rig1/optimizer/candidate", &candidate, &mut p).unwrap();
        node.on_message("/rig2/optimizer/candidate", &candidate, &mut p).unwrap();
        p.now = 8 * s;
        node.on_message("/rig2/episode/request", &request, &mut p).unwrap();
        p.now = 10 * s;
        node.on_tick(furuta_runtime::Tick::default(), &mut p);
        assert!(lost(&p).is_empty(), "10 s is not past the timeout");
        p.now = 10 * s + 1;
        node.on_tick(furuta_runtime::Tick::default(), &mut p);
        p.now = 30 * s;
        node.on_tick(furuta_runtime::Tick::default(), &mut p);
        let reported = lost(&p);
        assert_eq!(reported.iter().map(|l| l.rig.as_str()).collect::<Vec<_>>(), ["/rig1", "/rig2"], "rig 3 has no candidate");
        assert!(reported[0].reason.starts_with("stalled") && reported[0].reason.contains("10 s"), "{:?}", reported[0]);
        // Heard at 8 s, rig 2 stalled only past 18 s: it is in the second report.
        assert_eq!(p.messages().filter(|m| matches!(m, Message::DiagnosticArray(_))).count(), 2);
    }
}
