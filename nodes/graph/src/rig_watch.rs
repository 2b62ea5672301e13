//! The rig watch: how a launcher's knowledge that a rig's process ended enters the graph. The
//! launcher reports the rig through a [`RigWatchHandle`] (from any thread); the node puts a
//! rig-lost record on `/diagnostics`, where the optimizer hears it and hands the rig's candidate to
//! another rig.

use std::sync::{Arc, Mutex};

use furuta_msgs::rig_time::RigLost;
use furuta_msgs::{DiagnosticArray, Header, Message, Time};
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
}

/// The node: publishes each reported rig once, as soon as the executor runs it.
#[derive(Debug)]
pub struct RigWatch {
    handle: RigWatchHandle,
}

impl RigWatch {
    pub fn new() -> (Self, RigWatchHandle) {
        let handle = RigWatchHandle::default();
        (Self { handle: handle.clone() }, handle)
    }

    fn publish_reported(&mut self, ctx: &mut dyn Context) {
        let lost = std::mem::take(&mut self.handle.0.lock().unwrap_or_else(|p| p.into_inner()).lost);
        if lost.is_empty() {
            return;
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
        Interface {
            publishes: vec![TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT)],
            subscribes: Vec::new(),
        }
    }

    fn on_message(&mut self, _topic: &str, _message: &Message, _ctx: &mut dyn Context) -> Result<(), NodeError> {
        Ok(())
    }

    /// Woken by the launcher's report rather than by a period: nothing to do until a rig is lost.
    fn start_own_clock(&mut self, wake: TickWaker) -> bool {
        let mut shared = self.handle.0.lock().unwrap_or_else(|p| p.into_inner());
        let reported = !shared.lost.is_empty();
        shared.wake = Some(wake);
        if reported && let Some(wake) = &shared.wake {
            wake();
        }
        true
    }

    fn on_tick(&mut self, _tick: furuta_runtime::Tick, ctx: &mut dyn Context) {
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
}
