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

use crate::common::{MeasureArgs, SimArgs, default_lqr};

#[derive(Debug, Args)]
pub struct BenchViewerArgs {
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    measure: MeasureArgs,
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
                // Until stopped, or the viewer stops its server at the end of the run.
                while !stop.load(Ordering::Relaxed) {
                    match client.next_frame(Duration::from_millis(50)) {
                        Ok(Some(_)) => {
                            frames.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(None) => {}
                        Err(furuta_viewer::client::ClientError::Closed) => break,
                        Err(e) => return Err(e.into()),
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Extra {
    None,
    Null,
    Viewer,
}

/// Subscribes to every topic and does nothing: the executor's own cost of one more wildcard node.
struct NullNode;

impl furuta_runtime::Node for NullNode {
    fn name(&self) -> &str {
        "null"
    }
    fn interface(&self) -> furuta_runtime::Interface {
        furuta_runtime::Interface {
            publishes: vec![],
            subscribes: vec![furuta_runtime::TopicSpec::new(furuta_runtime::ALL_TOPICS, "*", topics::DEFAULT)],
        }
    }
    fn on_message(
        &mut self,
        topic: &str,
        message: &furuta_msgs::Message,
        _: &mut dyn furuta_runtime::Context,
    ) -> Result<(), furuta_runtime::NodeError> {
        std::hint::black_box((topic, message));
        Ok(())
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
    let kinds = [
        ("no viewer", Extra::None, false),
        ("a do-nothing node on every topic", Extra::Null, false),
        ("viewer, no client", Extra::Viewer, false),
        ("viewer + client on every topic", Extra::Viewer, true),
    ];
    let mut cases: Vec<Case> =
        kinds.iter().map(|(name, ..)| Case { name, seconds: f64::INFINITY, messages: 0, viewer: None, frames: None }).collect();
    // Round-robin over the cases, so a busy machine slows them alike; the best of each is kept.
    for _ in 0..args.measure.reps.max(1) {
        for (best, &(name, what, client)) in cases.iter_mut().zip(&kinds) {
            let viewer = what == Extra::Viewer;
            let mut extra: Vec<Box<dyn furuta_runtime::Node>> = Vec::new();
            if what == Extra::Null {
                extra.push(Box::new(NullNode));
            }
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
                *best = Case { name, seconds, messages: evaluation.stats.published, viewer: stats, frames };
            }
        }
    }
    // The server's start and stop (thread, runtime, bind, shutdown), included in the viewer cases.
    let lifetime_s = (0..args.measure.reps.max(1))
        .map(|_| -> anyhow::Result<f64> {
            let t0 = Instant::now();
            let mut v = ViewerNode::start("viewer", &config, &topics::graph())?;
            v.finish();
            Ok(t0.elapsed().as_secs_f64())
        })
        .collect::<anyhow::Result<Vec<f64>>>()?
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    let base = cases[0].seconds;
    if args.measure.json {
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
        println!("{}", serde_json::json!({"cases": list, "viewer_start_stop_s": lifetime_s}));
        return Ok(());
    }
    println!("one candidate evaluation over the composed graph ({} messages routed), best of {}:", cases[0].messages, args.measure.reps);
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
    println!("viewer server start + stop (included above): {:.1} ms", lifetime_s * 1e3);
    println!("the 500 Hz loop routes ~3 messages per 2 ms period; the per-message overhead above is what the viewer adds to each of them");
    Ok(())
}
