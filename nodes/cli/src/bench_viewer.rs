//! `furuta bench viewer`: what the viewer node costs the graph, printed (no timed assertions
//! anywhere). One candidate evaluation over the composed graph (the 500 Hz loop simulated as fast
//! as the executor goes: every state, command and clock of every episode routed), best of several
//! repetitions, without the viewer, with the viewer and no client, and with a client that
//! subscribes to every topic and reads all it gets (loopback, any free port).

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use clap::Args;
use furuta_evaluator::RobustnessKind;
use furuta_graph::{Shared, evaluate_composed};
use furuta_runtime::topics;
use furuta_viewer::client::Client;
use furuta_viewer::{ViewerConfig, ViewerNode, ViewerStats};

use crate::common::{SimArgs, default_lqr};

#[derive(Debug, Args)]
pub struct BenchViewerArgs {
    #[command(flatten)]
    sim: SimArgs,
    /// Repetitions of each measurement (the best is reported).
    #[arg(long, default_value_t = 5)]
    reps: u32,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// A client on its own thread: subscribes to every graph topic, then counts frames until stopped.
struct Load {
    stop: Arc<AtomicBool>,
    frames: Arc<AtomicU64>,
    thread: std::thread::JoinHandle<anyhow::Result<()>>,
}

impl Load {
    fn start(addr: std::net::SocketAddr) -> anyhow::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let frames = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (stop, frames) = (stop.clone(), frames.clone());
            std::thread::spawn(move || -> anyhow::Result<()> {
                let mut client = Client::connect(addr, Duration::from_secs(5))?;
                let mut subs = Vec::new();
                for (i, spec) in topics::graph().iter().enumerate() {
                    let channel = client.wait_for_channel(&spec.name, Duration::from_secs(5))?;
                    subs.push((i as u32 + 1, channel.id));
                }
                client.subscribe(&subs)?;
                let _ = ready_tx.send(());
                while !stop.load(Ordering::Relaxed) {
                    if client.next_frame(Duration::from_millis(50))?.is_some() {
                        frames.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Ok(())
            })
        };
        ready_rx.recv_timeout(Duration::from_secs(10)).map_err(|_| anyhow::anyhow!("the bench client did not subscribe"))?;
        // Let the subscriptions reach the channels.
        std::thread::sleep(Duration::from_millis(200));
        Ok(Self { stop, frames, thread })
    }

    fn stop(self) -> anyhow::Result<u64> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().map_err(|_| anyhow::anyhow!("bench client panicked"))??;
        Ok(self.frames.load(Ordering::Relaxed))
    }
}

struct Case {
    name: &'static str,
    seconds: f64,
    messages: u64,
    viewer: Option<ViewerStats>,
    frames: Option<u64>,
}

pub fn run(args: &BenchViewerArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = default_lqr(&configs)?;
    let profile = args.sim.simulated()?;
    let config = ViewerConfig { port: 0, ..ViewerConfig::default() };
    let mut cases = Vec::new();
    for (name, viewer, client) in [("no viewer", false, false), ("viewer, no client", true, false), ("viewer + client on every topic", true, true)]
    {
        let mut best = Case { name, seconds: f64::INFINITY, messages: 0, viewer: None, frames: None };
        for _ in 0..args.reps.max(1) {
            let mut extra: Vec<Box<dyn furuta_runtime::Node>> = Vec::new();
            let mut node = None;
            let mut load = None;
            if viewer {
                let v = Rc::new(RefCell::new(ViewerNode::start("viewer", &config, &topics::graph())?));
                if client {
                    load = Some(Load::start(v.borrow().local_addr())?);
                }
                extra.push(Shared::boxed(&v));
                node = Some(v);
            }
            let start = Instant::now();
            let evaluation = evaluate_composed(&configs, profile, &[gains], RobustnessKind::Gain, "standard", extra)?;
            let seconds = start.elapsed().as_secs_f64();
            let stats = node.map(|v| v.borrow_mut().finish());
            let frames = load.map(Load::stop).transpose()?;
            if seconds < best.seconds {
                best = Case { name, seconds, messages: evaluation.stats.published, viewer: stats, frames };
            }
        }
        cases.push(best);
    }
    let base = cases[0].seconds;
    if args.json {
        let list: Vec<serde_json::Value> = cases
            .iter()
            .map(|c| {
                serde_json::json!({
                    "case": c.name, "seconds": c.seconds, "messages": c.messages,
                    "overhead_ns_per_message": (c.seconds - base) * 1e9 / c.messages as f64,
                    "viewer": c.viewer.map(|s| serde_json::json!({"skipped": s.skipped, "queued": s.queued, "dropped": s.dropped, "sent": s.sent})),
                    "client_frames": c.frames,
                })
            })
            .collect();
        println!("{}", serde_json::Value::Array(list));
        return Ok(());
    }
    println!("one candidate evaluation over the composed graph ({} messages routed), best of {}:", cases[0].messages, args.reps);
    for c in &cases {
        print!(
            "    {:<32} {:>8.1} ms  {:>+6.1} %  {:>+6.1} ns/message",
            c.name,
            c.seconds * 1e3,
            (c.seconds / base - 1.0) * 100.0,
            (c.seconds - base) * 1e9 / c.messages as f64
        );
        if let Some(s) = c.viewer {
            print!("  (skipped {}, queued {}, dropped {}, sent {}", s.skipped, s.queued, s.dropped, s.sent);
            if let Some(f) = c.frames {
                print!(", client read {f}");
            }
            print!(")");
        }
        println!();
    }
    println!(
        "the 500 Hz loop routes ~3 messages per 2 ms period; the per-message overhead above is what the viewer adds to each of them"
    );
    Ok(())
}
