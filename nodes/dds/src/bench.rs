//! DDS benchmarks (figures only, no timed assertions), for `furuta bench dds`:
//! - **raw**: a ros2-client ping-pong between two processes, no executor: process A writes a
//!   `QubeState` on `/bench/ping`, process B answers each with a `QubeCommand` on `/bench/pong`
//!   (the loop topics' types and QoS), A waits for the answer before the next ping;
//! - **lockstep**: the real plant (here) and controller (a child process) nodes under the DDS
//!   executor; a driver node next to the plant requests episodes of the LQR controller and counts
//!   the steps until each episode's final state. A step is one state/command round trip between
//!   the two processes (the driver hears the states in-process), so the two figures are
//!   comparable: lockstep / raw is the executor's (and the simulation's) overhead.
//!
//! Both spawn peers with the program given (the `furuta` binary with `node`, or this crate's
//! `furuta-dds-node`), on their own domain, loopback only.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use furuta_msgs::{EpisodeRequest, Message, QubeCommand, QubeState, RosMessage};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use mio::{Events, Interest, Poll, Token};
use ros2_client::{Context as RosContext, NodeName, NodeOptions};
use rustdds::{DomainParticipantStatusEvent, StatusEvented};

use crate::transport::{Reader, Writer};
use crate::{DdsError, DdsOptions, Ready, qos, run_nodes};

/// The node kind `furuta node` runs as the raw pong peer.
pub const RAW_PONG: &str = "__raw_pong";
const PING: &str = "/bench/ping";
const PONG: &str = "/bench/pong";

/// The LQR gains of the nominal model (Q = diag(1, 10, 0, 0), R = 8, discrete), u = θ·x.
pub const LQR_GAINS: [f64; 4] = [0.3458, -19.6811, 0.7866, -1.2414];

/// What to run.
#[derive(Debug, Clone)]
pub struct DdsBenchOptions {
    /// The program that starts nodes, and the arguments before the node name (`["node"]` for `furuta`).
    pub program: PathBuf,
    pub program_args: Vec<String>,
    /// Two consecutive domains are used (raw, lockstep).
    pub domain_id: u16,
    pub round_trips: u32,
    pub episodes: u32,
    /// Seconds of simulated time per episode (500 steps per second).
    pub episode_duration: f64,
}

impl DdsBenchOptions {
    pub fn new(program: PathBuf, program_args: Vec<String>) -> Self {
        Self { program, program_args, domain_id: 150, round_trips: 10_000, episodes: 4, episode_duration: 5.0 }
    }
}

/// The figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdsBenchReport {
    pub raw_round_trips_per_s: f64,
    pub raw_median_us: f64,
    pub raw_p99_us: f64,
    pub raw_max_us: f64,
    pub lockstep_steps: u64,
    pub lockstep_steps_per_s: f64,
}

impl std::fmt::Display for DdsBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "raw ros2-client ping-pong, 2 processes: {:.0} round trips/s (median {:.0} µs, p99 {:.0} µs, max {:.0} µs)",
            self.raw_round_trips_per_s, self.raw_median_us, self.raw_p99_us, self.raw_max_us
        )?;
        write!(
            f,
            "lockstep over DDS, plant and controller in 2 processes: {:.0} steps/s ({} steps), {:.0} % of raw",
            self.lockstep_steps_per_s,
            self.lockstep_steps,
            100.0 * self.lockstep_steps_per_s / self.raw_round_trips_per_s
        )
    }
}

/// Spawned peers, stopped with SIGTERM (then killed) when dropped.
pub(crate) struct Peers(pub(crate) Vec<Child>);

impl Peers {
    pub(crate) fn spawn(program: &PathBuf, args: &[String], kind: &str, extra: &[&str], domain: u16) -> Result<Child, DdsError> {
        Command::new(program)
            .args(args)
            .arg(kind)
            .args(extra)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| DdsError::Setup(format!("cannot start {} {kind}: {e}", program.display())))
    }

    /// SIGTERM every peer, wait up to `grace`, kill what is left; the exit statuses.
    pub(crate) fn stop(&mut self, grace: Duration) -> Vec<Option<std::process::ExitStatus>> {
        for child in &self.0 {
            let _ = Command::new("kill").arg("-TERM").arg(child.id().to_string()).status();
        }
        let deadline = Instant::now() + grace;
        let mut out = Vec::new();
        for child in &mut self.0 {
            let status = loop {
                match child.try_wait() {
                    Ok(Some(s)) => break Some(s),
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                    _ => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break None;
                    }
                }
            };
            out.push(status);
        }
        self.0.clear();
        out
    }
}

impl Drop for Peers {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(2));
    }
}

fn participant(opts: &DdsOptions) -> Result<rustdds::DomainParticipant, DdsError> {
    opts.participant()
}

/// The raw pong peer: answer every ping until SIGINT/SIGTERM (or 120 s).
pub fn raw_pong(opts: &DdsOptions) -> Result<(), DdsError> {
    let dp = participant(opts)?;
    let ctx = RosContext::from_domain_participant(dp).map_err(|e| DdsError::Setup(format!("{e:?}")))?;
    let mut node = ctx
        .new_node(NodeName::new("/", "raw_pong").expect("valid"), NodeOptions::new().start_parameter_services(false))
        .map_err(|e| DdsError::Setup(format!("{e:?}")))?;
    let mut reader = Reader::create(&mut node, PING, QubeState::TYPE_NAME, qos::reader_qos(&topics::LOOP))?;
    let writer = Writer::create(&mut node, PONG, QubeCommand::TYPE_NAME, qos::writer_qos(&topics::LOOP))?;
    let mut poll = Poll::new().map_err(|e| DdsError::Setup(e.to_string()))?;
    reader.register(poll.registry(), Token(1)).map_err(|e| DdsError::Setup(e.to_string()))?;
    let mut signals = signal_hook_mio::v1_0::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
        .map_err(|e| DdsError::Setup(e.to_string()))?;
    poll.registry().register(&mut signals, Token(2), Interest::READABLE).map_err(|e| DdsError::Setup(e.to_string()))?;
    let mut events = Events::with_capacity(8);
    let end = Instant::now() + Duration::from_secs(120);
    while Instant::now() < end {
        poll.poll(&mut events, Some(Duration::from_millis(500))).ok();
        if events.iter().any(|e| e.token() == Token(2)) {
            break;
        }
        while let Ok(Some((Message::QubeState(s), _))) = reader.take() {
            let answer = QubeCommand { stamp: s.stamp, episode_id: s.episode_id, step: s.step, voltage: s.alpha };
            let _ = writer.publish(&Message::QubeCommand(answer));
        }
    }
    Ok(())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// The ping side of the raw benchmark; (round trips/s, sorted latencies in µs).
fn raw_ping(opts: &DdsOptions, round_trips: u32) -> Result<(f64, Vec<f64>), DdsError> {
    let dp = participant(opts)?;
    let status = dp.status_listener();
    let ctx = RosContext::from_domain_participant(dp).map_err(|e| DdsError::Setup(format!("{e:?}")))?;
    let mut node = ctx
        .new_node(NodeName::new("/", "raw_ping").expect("valid"), NodeOptions::new().start_parameter_services(false))
        .map_err(|e| DdsError::Setup(format!("{e:?}")))?;
    let writer = Writer::create(&mut node, PING, QubeState::TYPE_NAME, qos::writer_qos(&topics::LOOP))?;
    let mut reader = Reader::create(&mut node, PONG, QubeCommand::TYPE_NAME, qos::reader_qos(&topics::LOOP))?;
    let mut poll = Poll::new().map_err(|e| DdsError::Setup(e.to_string()))?;
    reader.register(poll.registry(), Token(1)).map_err(|e| DdsError::Setup(e.to_string()))?;
    let mut events = Events::with_capacity(8);

    // Matched both ways (as far as this side sees), then answered once: the peer is ready.
    let (wguid, rguid) = (writer.guid(), reader.guid());
    let (mut w_ok, mut r_ok) = (false, false);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut seq = 0u32;
    let mut answered = false;
    while !answered {
        if Instant::now() > deadline {
            return Err(DdsError::NotReady { waited: Duration::from_secs(20), missing: "raw pong peer".into() });
        }
        while let Some(ev) = status.try_recv_status() {
            match ev {
                DomainParticipantStatusEvent::RemoteReaderMatched { local_writer, .. } if local_writer == wguid => w_ok = true,
                DomainParticipantStatusEvent::RemoteWriterMatched { local_reader, .. } if local_reader == rguid => r_ok = true,
                _ => {}
            }
        }
        if w_ok && r_ok {
            seq += 1;
            let _ = writer.publish(&Message::QubeState(QubeState { step: seq, ..Default::default() }));
        }
        poll.poll(&mut events, Some(Duration::from_millis(50))).ok();
        while let Ok(Some(_)) = reader.take() {
            answered = true;
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    while let Ok(Some(_)) = reader.take() {}

    let mut latencies = Vec::with_capacity(round_trips as usize);
    let start = Instant::now();
    for i in 0..round_trips {
        let step = 1_000_000 + i;
        let t0 = Instant::now();
        writer.publish(&Message::QubeState(QubeState { step, alpha: i as f64, ..Default::default() })).map_err(DdsError::Setup)?;
        'wait: loop {
            poll.poll(&mut events, Some(Duration::from_secs(2))).map_err(|e| DdsError::Setup(e.to_string()))?;
            while let Ok(Some((m, _))) = reader.take() {
                if let Message::QubeCommand(c) = m
                    && c.step == step
                {
                    break 'wait;
                }
            }
            if t0.elapsed() > Duration::from_secs(5) {
                return Err(DdsError::Setup(format!("raw ping: no answer to round trip {i}")));
            }
        }
        latencies.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let rate = round_trips as f64 / start.elapsed().as_secs_f64();
    latencies.sort_by(f64::total_cmp);
    Ok((rate, latencies))
}

/// Requests episodes one after the other and counts the steps.
struct Driver {
    episodes: u32,
    duration: f64,
    next: u32,
    steps: u64,
    started: Option<Instant>,
    finished: Option<Instant>,
    report: std::rc::Rc<std::cell::Cell<(u64, f64)>>,
}

impl Driver {
    fn request(&mut self, ctx: &mut dyn Context) {
        let id = self.next;
        self.next += 1;
        let request = EpisodeRequest {
            episode_id: id,
            candidate_id: 0,
            gains: LQR_GAINS,
            kappa: 1.0,
            delay_steps: 0,
            duration: self.duration,
            failure_angle: 20f64.to_radians(),
            seed: id as u64,
            scenario: "standard".into(),
            initial_state: [0.01, 0.01, 0.0, 0.0],
        };
        ctx.publish(topics::EPISODE_REQUEST, request.into());
    }
}

impl Node for Driver {
    fn name(&self) -> &str {
        "bench_driver"
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![TopicSpec::new(topics::EPISODE_REQUEST, EpisodeRequest::TYPE_NAME, topics::EPISODE)],
            subscribes: vec![TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP)],
        }
    }
    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.started = Some(Instant::now());
        self.request(ctx);
        Ok(())
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Message::QubeState(s) = message
            && s.is_final()
            && s.episode_id + 1 == self.next
        {
            self.steps += s.step as u64;
            if self.next < self.episodes {
                self.request(ctx);
            } else {
                self.finished = Some(Instant::now());
                let secs = self.finished.zip(self.started).map_or(f64::NAN, |(f, s)| (f - s).as_secs_f64());
                self.report.set((self.steps, secs));
                ctx.request_shutdown();
            }
        }
        Ok(())
    }
}

/// Both benchmarks.
pub fn run(opts: &DdsBenchOptions) -> Result<DdsBenchReport, DdsError> {
    // Raw ping-pong.
    let raw_domain = opts.domain_id;
    let mut peers = Peers(vec![Peers::spawn(&opts.program, &opts.program_args, RAW_PONG, &[], raw_domain)?]);
    let (raw_rate, lat) = raw_ping(
        &DdsOptions { security: crate::security::SecurityEnv::from_env(), ..DdsOptions::localhost(raw_domain) },
        opts.round_trips,
    )?;
    peers.stop(Duration::from_secs(3));

    // Lockstep: the controller in a child process; the plant here, with the driver that requests
    // the episodes and hears the states in-process, so the only DDS traffic per step is one state
    // and one command, as in the raw ping-pong.
    let domain = opts.domain_id + 1;
    let configs = furuta_graph::Configs::load(&[]).map_err(|e| DdsError::Setup(e.to_string()))?;
    let plant =
        furuta_plant::node::PlantNode::new("plant", configs.plant.clone(), "nominal", 0).map_err(|e| DdsError::Setup(e.to_string()))?;
    let mut peers = Peers(vec![Peers::spawn(&opts.program, &opts.program_args, "controller", &[], domain)?]);
    let report = std::rc::Rc::new(std::cell::Cell::new((0u64, f64::NAN)));
    let driver = Driver {
        episodes: opts.episodes.max(1),
        duration: opts.episode_duration,
        next: 0,
        steps: 0,
        started: None,
        finished: None,
        report: report.clone(),
    };
    let mut dds = DdsOptions { security: crate::security::SecurityEnv::from_env(), ..DdsOptions::localhost(domain) };
    dds.ready = vec![
        Ready::Subscribers { topic: topics::EPISODE_REQUEST.into(), count: 2 },
        Ready::Subscribers { topic: topics::STATE.into(), count: 2 },
        Ready::Publishers { topic: topics::COMMAND.into(), count: 1 },
    ];
    dds.ready_timeout = Duration::from_secs(20);
    dds.max_duration = Some(Duration::from_secs(600));
    run_nodes(vec![Box::new(plant), Box::new(driver)], &dds)?;
    peers.stop(Duration::from_secs(3));
    let (steps, secs) = report.get();
    if steps == 0 {
        return Err(DdsError::Setup("lockstep benchmark: no episode finished".into()));
    }
    Ok(DdsBenchReport {
        raw_round_trips_per_s: raw_rate,
        raw_median_us: percentile(&lat, 0.5),
        raw_p99_us: percentile(&lat, 0.99),
        raw_max_us: lat.last().copied().unwrap_or(f64::NAN),
        lockstep_steps: steps,
        lockstep_steps_per_s: steps as f64 / secs,
    })
}
