//! `furuta bag play`: a bag's messages published onto the live DDS graph as `ros2 bag play` does —
//! at their recorded timing scaled by a rate, from an offset, looped, with `/clock`, paused and
//! stepped from the keyboard, each topic with its recorded QoS and under its remapped name.
//!
//! One tokio current-thread runtime paces the messages and listens to the keys; a reader thread
//! reads ahead through the bag's indexes (the bag reader is blocking file I/O) into a bounded queue.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use furuta_msgs::{Clock, Message, RosMessage, Time};
use furuta_recorder::{BagReader, ReadFilter, TopicFilter, qos_from_yaml};
use furuta_runtime::topics;
use ros2_client::{Context as RosContext, NodeName, NodeOptions};
use rustdds::RTPSEntity;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tracing::{info, warn};

use crate::transport::{MAPPED_TYPES, Writer};
use crate::{DdsError, DdsOptions, qos};

/// What to play and how.
#[derive(Debug, Clone)]
pub struct PlayOptions {
    /// Domain, loopback or subnet, and `--remap` (`dds.remap`).
    pub dds: DdsOptions,
    /// Bag time per wall time (2: twice as fast).
    pub rate: f64,
    /// Start again from the beginning when the bag ends.
    pub repeat: bool,
    pub filter: TopicFilter,
    /// Skip this much bag time from the first message.
    pub start_offset: Duration,
    /// Publish `/clock` with the bag's time at this rate (Hz).
    pub clock_hz: Option<f64>,
    pub start_paused: bool,
    /// Wait this long after creating the publishers (discovery) before the first message.
    pub delay: Duration,
    /// Then wait until every played topic has at least this many matched subscriptions (0: no
    /// wait), for up to `wait_timeout`.
    pub wait_for_subscribers: usize,
    pub wait_timeout: Duration,
    /// At the end, wait up to this long for every reliable subscriber to acknowledge every
    /// message (as `ros2 bag play --wait-for-all-acked`).
    pub wait_for_acked: Duration,
    /// Read keys from stdin: space pauses/resumes, `s` (or →) publishes the next message while paused.
    pub keys: bool,
}

/// What a playback published.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlayReport {
    /// Messages published, per recorded topic name.
    pub published: BTreeMap<String, u64>,
    /// Topics of the bag left out, with the reason (not selected, no DDS mapping for the type).
    pub skipped: BTreeMap<String, String>,
    /// `/clock` messages published.
    pub clock_messages: u64,
    /// Times the bag was played through.
    pub passes: u32,
}

impl PlayReport {
    pub fn total(&self) -> u64 {
        self.published.values().sum()
    }
}

/// One played topic.
struct Played {
    /// The recorded name (for the report) and the writer under the remapped one.
    topic: String,
    writer: Writer,
}

/// From the reader thread: a message, or the end of one pass through the bag.
enum Item {
    Message { topic: usize, log_time: u64, data: Vec<u8> },
    EndOfPass,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Key {
    TogglePause,
    Step,
}

/// Plays `bag` (a bag directory or one MCAP file) until its end (or forever with `repeat`).
pub fn play(bag: &Path, opts: &PlayOptions) -> Result<PlayReport, DdsError> {
    if !(opts.rate.is_finite() && opts.rate > 0.0) {
        return Err(DdsError::Usage(format!("--rate {}: must be a number > 0", opts.rate)));
    }
    if let Some(hz) = opts.clock_hz
        && !(hz.is_finite() && hz > 0.0)
    {
        return Err(DdsError::Usage(format!("--clock {hz}: must be a frequency > 0 Hz")));
    }
    let reader = BagReader::open(bag).map_err(|e| DdsError::Usage(e.to_string()))?;
    let info = furuta_recorder::info(bag).map_err(|e| DdsError::Usage(e.to_string()))?;

    // A secured player is the enclave /player unless told another (`furuta security create-enclave
    // KEYSTORE /player --allow-all`: it publishes whatever the bag holds).
    let mut dds = opts.dds.clone();
    dds.enclave.get_or_insert_with(|| "/player".into());
    let participant = dds.participant()?;
    let context = RosContext::from_domain_participant(participant).map_err(|e| DdsError::Setup(format!("ROS context: {e:?}")))?;
    let node_name = NodeName::new(&opts.dds.namespace, "furuta_player").map_err(|e| DdsError::Usage(format!("node name: {e:?}")))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(true).start_parameter_services(false))
        .map_err(|e| DdsError::Setup(format!("ROS node furuta_player: {e:?}")))?;

    // One writer per selected topic, with the QoS it was recorded with.
    let mut report = PlayReport::default();
    let mut played = Vec::new();
    let mut index = BTreeMap::new();
    for channel in reader.channels() {
        let topic = &channel.topic;
        if !opts.filter.accepts(topic) {
            report.skipped.insert(topic.clone(), "not selected".into());
            continue;
        }
        let Some(&type_name) = MAPPED_TYPES.iter().find(|t| **t == channel.type_name) else {
            report.skipped.insert(topic.clone(), format!("type {} has no DDS mapping here", channel.type_name));
            continue;
        };
        let recorded_qos = qos_from_yaml(&channel.offered_qos_profiles).unwrap_or(topics::DEFAULT);
        let name = opts.dds.resolve(topic);
        let writer = Writer::create(&mut node, &name, type_name, qos::writer_qos(&recorded_qos))?;
        index.insert(topic.clone(), played.len());
        played.push(Played { topic: topic.clone(), writer });
        report.published.insert(topic.clone(), 0);
    }
    for (topic, why) in &report.skipped {
        info!(topic, "not played: {why}");
    }
    let clock = match opts.clock_hz {
        Some(_) => {
            Some(Writer::create(&mut node, &opts.dds.resolve(topics::CLOCK), Clock::TYPE_NAME, qos::writer_qos(&topics::CLOCK_QOS))?)
        }
        None => None,
    };
    let start_ns = info.start_ns + opts.start_offset.as_nanos() as u64;
    let filter = ReadFilter { topics: Some(index.keys().cloned().collect()), start_ns: Some(start_ns), end_ns: None };

    // The reader thread: every pass through the bag into a bounded queue (read-ahead).
    let (items, mut queue) = mpsc::channel::<Result<Item, String>>(4096);
    let repeat = opts.repeat;
    let index_for_reader = index.clone();
    let bag_path: PathBuf = bag.to_path_buf();
    let reading = std::thread::Builder::new()
        .name("bag-reader".into())
        .spawn(move || read_ahead(reader, &filter, &index_for_reader, repeat, &items, &bag_path))
        .map_err(|e| DdsError::Setup(format!("bag reader thread: {e}")))?;

    let (key_tx, keys) = mpsc::unbounded_channel();
    let terminal = if opts.keys { spawn_key_reader(key_tx) } else { None };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).map_err(|e| DdsError::Setup(format!("signal handler: {e}")))?;
    }

    std::thread::sleep(opts.delay);
    let mut names: Vec<String> = played.iter().map(|p| opts.dds.resolve(&p.topic)).collect();
    if clock.is_some() {
        names.push(opts.dds.resolve(topics::CLOCK));
    }
    wait_for_subscribers(&names, &context.domain_participant(), opts)?;
    let runtime =
        tokio::runtime::Builder::new_current_thread().enable_time().build().map_err(|e| DdsError::Setup(format!("tokio runtime: {e}")))?;
    let mut sink = DdsSink { played: &played, clock: clock.as_ref(), report: &mut report };
    let result = runtime.block_on(pace(&mut sink, opts, start_ns, &mut queue, Controls { keys, stop: &stop }));
    if let Some(saved) = terminal {
        stty(&[&saved]);
    }
    drop(queue); // the reader thread ends at its next send
    let _ = reading.join();
    result?;
    // Reliable samples still being sent when the writers drop would be lost: let them go out and
    // be acknowledged (best-effort ones get the linger).
    let deadline = std::time::Instant::now() + opts.wait_for_acked;
    for p in &played {
        if !p.writer.wait_for_acknowledgments(deadline.saturating_duration_since(std::time::Instant::now())) {
            warn!(topic = %p.topic, "not every subscriber acknowledged every message within {:?}", opts.wait_for_acked);
        }
    }
    std::thread::sleep(opts.dds.linger);
    Ok(report)
}

/// Wait until each of the topics `names` has `opts.wait_for_subscribers` subscriptions of other
/// participants, as discovery knows them; past `opts.wait_timeout`, an error naming the topics
/// short of them.
fn wait_for_subscribers(names: &[String], participant: &rustdds::DomainParticipant, opts: &PlayOptions) -> Result<(), DdsError> {
    let want = opts.wait_for_subscribers;
    let deadline = std::time::Instant::now() + opts.wait_timeout;
    loop {
        let readers = participant.discovered_readers();
        let short: Vec<String> = names
            .iter()
            .map(|name| (name, crate::executor::remote_readers(&readers, name, participant.guid()).count()))
            .filter(|(_, n)| *n < want)
            .map(|(name, n)| format!("{name} ({n} of {want})"))
            .collect();
        if short.is_empty() {
            return Ok(());
        }
        if std::time::Instant::now() >= deadline {
            return Err(DdsError::Usage(format!(
                "--wait-for-subscribers {want}: after {:?}, too few subscriptions on {}",
                opts.wait_timeout,
                short.join(", ")
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn read_ahead(
    reader: BagReader,
    filter: &ReadFilter,
    index: &BTreeMap<String, usize>,
    repeat: bool,
    items: &mpsc::Sender<Result<Item, String>>,
    bag: &Path,
) {
    loop {
        let messages = match reader.read(filter) {
            Ok(m) => m,
            Err(e) => {
                let _ = items.blocking_send(Err(e.to_string()));
                return;
            }
        };
        for m in messages {
            let item = match m {
                Ok(m) => match index.get(&m.channel.topic) {
                    Some(&topic) => Ok(Item::Message { topic, log_time: m.log_time, data: m.data }),
                    None => continue,
                },
                Err(e) => Err(format!("{}: {e}", bag.display())),
            };
            let failed = item.is_err();
            if items.blocking_send(item).is_err() || failed {
                return;
            }
        }
        if items.blocking_send(Ok(Item::EndOfPass)).is_err() || !repeat {
            return;
        }
    }
}

/// Keys from stdin, one byte at a time (a terminal is put in non-canonical mode with `stty`);
/// returns the terminal's settings to restore, if stdin is one.
fn spawn_key_reader(keys: mpsc::UnboundedSender<Key>) -> Option<String> {
    use std::io::{IsTerminal, Read};
    let terminal = std::io::stdin().is_terminal();
    let saved = if terminal { stty(&["-g"]) } else { None };
    if terminal {
        stty(&["-icanon", "-echo", "min", "1"]);
        eprintln!("furuta bag play: space pauses/resumes, s (or →) steps while paused, Ctrl-C stops");
    }
    let _ = std::thread::Builder::new().name("keys".into()).spawn(move || {
        let mut stdin = std::io::stdin().lock();
        let mut byte = [0u8; 1];
        let mut escape = 0; // progress through ESC [ C (the right arrow)
        while let Ok(1) = stdin.read(&mut byte) {
            let key = match (escape, byte[0]) {
                (_, 0x1b) => {
                    escape = 1;
                    None
                }
                (1, b'[') => {
                    escape = 2;
                    None
                }
                (2, b'C') => Some(Key::Step),
                (_, b' ') => Some(Key::TogglePause),
                (_, b's') => Some(Key::Step),
                _ => None,
            };
            if byte[0] != 0x1b && byte[0] != b'[' {
                escape = 0;
            }
            if let Some(key) = key
                && keys.send(key).is_err()
            {
                break;
            }
        }
    });
    saved
}

/// Runs `stty` on the terminal of stdin; its output (for `-g`), if it ran.
fn stty(args: &[&str]) -> Option<String> {
    let out = std::process::Command::new("stty").args(args).stdin(std::process::Stdio::inherit()).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// The bag's clock during playback: bag time = `anchor_bag + (now − anchor_wall) · rate` while
/// playing, frozen while paused.
struct BagClock {
    rate: f64,
    anchor_wall: Instant,
    anchor_bag: u64,
    paused: bool,
}

impl BagClock {
    fn now(&self) -> u64 {
        if self.paused {
            return self.anchor_bag;
        }
        self.anchor_bag + (self.anchor_wall.elapsed().as_secs_f64() * self.rate * 1e9) as u64
    }

    /// The wall time at which bag time `t` comes (while playing).
    fn wall_at(&self, t: u64) -> Instant {
        let ahead = t.saturating_sub(self.anchor_bag) as f64 / self.rate / 1e9;
        self.anchor_wall + Duration::from_secs_f64(ahead)
    }

    fn pause(&mut self) {
        self.anchor_bag = self.now();
        self.paused = true;
    }

    fn resume(&mut self) {
        self.anchor_wall = Instant::now();
        self.paused = false;
    }

    /// Jump to bag time `t` (a step, a new pass).
    fn set(&mut self, t: u64) {
        self.anchor_bag = t;
        self.anchor_wall = Instant::now();
    }
}

/// Where the pacing puts what is due: the DDS writers in a playback, a log in the tests (which run
/// the pacing on tokio's paused clock, so they say exactly when each message goes out).
trait Sink {
    /// Publish the message of played topic `topic`, recorded at `log_time`, now.
    fn message(&mut self, topic: usize, log_time: u64, data: &[u8]) -> Result<(), DdsError>;
    /// Publish `/clock` at bag time `t` now (asked only when playing with a clock); whether it
    /// has a `/clock` writer.
    fn clock(&mut self, t: u64) -> Result<bool, DdsError>;
    fn end_of_pass(&mut self);
}

/// The playback's sink: the played topics' writers, `/clock`'s, and the report.
struct DdsSink<'a> {
    played: &'a [Played],
    clock: Option<&'a Writer>,
    report: &'a mut PlayReport,
}

impl Sink for DdsSink<'_> {
    fn message(&mut self, topic: usize, log_time: u64, data: &[u8]) -> Result<(), DdsError> {
        let p = &self.played[topic];
        let message = match Message::from_cdr(p.writer.type_name(), data) {
            Ok(m) => m,
            Err(e) => {
                warn!(topic = %p.topic, log_time, "not published: {e}");
                return Ok(());
            }
        };
        p.writer.publish(&message).map_err(|e| DdsError::Setup(format!("publish on {}: {e}", p.topic)))?;
        if let Some(n) = self.report.published.get_mut(&p.topic) {
            *n += 1; // every played topic is in the report from the start
        }
        Ok(())
    }

    fn clock(&mut self, t: u64) -> Result<bool, DdsError> {
        let Some(writer) = self.clock else { return Ok(false) };
        let message = Message::Clock(Clock { clock: Time { sec: (t / 1_000_000_000) as i32, nanosec: (t % 1_000_000_000) as u32 } });
        writer.publish(&message).map_err(|e| DdsError::Setup(format!("publish /clock: {e}")))?;
        self.report.clock_messages += 1;
        Ok(true)
    }

    fn end_of_pass(&mut self) {
        self.report.passes += 1;
    }
}

/// What can interrupt the pacing: keys and signals.
struct Controls<'a> {
    keys: mpsc::UnboundedReceiver<Key>,
    stop: &'a AtomicBool,
}

async fn pace(
    sink: &mut impl Sink,
    opts: &PlayOptions,
    start_ns: u64,
    queue: &mut mpsc::Receiver<Result<Item, String>>,
    controls: Controls<'_>,
) -> Result<(), DdsError> {
    let Controls { mut keys, stop } = controls;
    let mut bag = BagClock { rate: opts.rate, anchor_wall: Instant::now(), anchor_bag: start_ns, paused: opts.start_paused };
    if opts.start_paused {
        info!("paused: space resumes, s steps");
    }
    // The start time first, so use_sim_time nodes have a clock before the first message; the
    // sink says whether it plays one, and only then does the clock tick.
    let clock_period = match opts.clock_hz {
        Some(hz) if sink.clock(start_ns)? => {
            tokio::time::sleep(Duration::from_millis(100)).await;
            if !bag.paused {
                bag.set(start_ns);
            }
            Some(Duration::from_secs_f64(1.0 / hz))
        }
        _ => None,
    };
    let mut next_clock = Instant::now();
    let mut keys_open = opts.keys;
    'items: while let Some(item) = queue.recv().await {
        let (topic, log_time, data) = match item.map_err(DdsError::Usage)? {
            Item::Message { topic, log_time, data } => (topic, log_time, data),
            Item::EndOfPass => {
                sink.end_of_pass();
                bag.set(start_ns);
                continue;
            }
        };
        // Wait for the message's time, publishing /clock and answering keys meanwhile.
        loop {
            if stop.load(Ordering::Relaxed) {
                info!("stopped by a signal");
                break 'items;
            }
            let due = if bag.paused { None } else { Some(bag.wall_at(log_time)) };
            if due.is_some_and(|d| d <= Instant::now()) {
                break;
            }
            if bag.paused && !keys_open {
                warn!("paused with no keyboard (stdin closed): stopping");
                break 'items;
            }
            let clock_due = clock_period.map(|_| next_clock);
            tokio::select! {
                _ = sleep_until(due), if due.is_some() => break,
                _ = sleep_until(clock_due), if clock_due.is_some() => {
                    sink.clock(bag.now())?;
                    next_clock += clock_period.unwrap_or_default();
                }
                key = keys.recv(), if keys_open => match key {
                    Some(Key::TogglePause) if bag.paused => { bag.resume(); info!("playing"); }
                    Some(Key::TogglePause) => { bag.pause(); info!("paused at {:.3} s", (bag.now() - start_ns) as f64 / 1e9); }
                    Some(Key::Step) if bag.paused => { bag.set(log_time.max(bag.now())); bag.paused = true; break; }
                    Some(Key::Step) => {}
                    None => keys_open = false,
                },
                // Signals are seen within this.
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            }
        }
        sink.message(topic, log_time, &data)?;
    }
    Ok(())
}

async fn sleep_until(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the pacing put out, each with the (paused, virtual) time since it started, in ms.
    #[derive(Default)]
    struct Log {
        t0: Option<Instant>,
        messages: Vec<(f64, usize, u64)>,
        clocks: Vec<(f64, u64)>,
        passes: u32,
    }

    impl Log {
        fn ms(&self) -> f64 {
            self.t0.expect("started").elapsed().as_secs_f64() * 1e3
        }
    }

    impl Sink for Log {
        fn message(&mut self, topic: usize, log_time: u64, _: &[u8]) -> Result<(), DdsError> {
            let at = self.ms();
            self.messages.push((at, topic, log_time));
            Ok(())
        }
        fn clock(&mut self, t: u64) -> Result<bool, DdsError> {
            let at = self.ms();
            self.clocks.push((at, t));
            Ok(true)
        }
        fn end_of_pass(&mut self) {
            self.passes += 1;
        }
    }

    const START: u64 = 1_000_000_000_000;
    const PERIOD: u64 = 2_000_000; // 500 Hz, 2 ms

    fn options(rate: f64, clock_hz: Option<f64>, start_paused: bool) -> PlayOptions {
        PlayOptions {
            dds: DdsOptions::localhost(0),
            rate,
            repeat: false,
            filter: TopicFilter::default(),
            start_offset: Duration::ZERO,
            clock_hz,
            start_paused,
            delay: Duration::ZERO,
            wait_for_subscribers: 0,
            wait_timeout: Duration::ZERO,
            wait_for_acked: Duration::ZERO,
            keys: true,
        }
    }

    /// With nobody subscribed, `--wait-for-subscribers` ends in an error naming each topic and
    /// how many subscriptions it had (a participant alone on a domain of its own, loopback).
    #[test]
    fn waiting_for_subscribers_that_never_come_names_the_topics() {
        let participant = rustdds::DomainParticipantBuilder::new(207).with_only_networks([std::net::Ipv4Addr::LOCALHOST]).build().unwrap();
        let mut opts = options(1.0, None, false);
        opts.wait_for_subscribers = 1;
        opts.wait_timeout = Duration::from_millis(200);
        let names = ["/qube/state".to_string(), "/clock".to_string()];
        let e = wait_for_subscribers(&names, &participant, &opts).unwrap_err().to_string();
        assert!(e.contains("--wait-for-subscribers 1") && e.contains("/qube/state (0 of 1), /clock (0 of 1)"), "{e}");
        opts.wait_for_subscribers = 0;
        assert!(wait_for_subscribers(&names, &participant, &opts).is_ok(), "0: no wait");
    }

    /// Runs the pacing over `n` messages 2 ms apart (two topics, alternating) on tokio's paused
    /// clock, with `keys` sent at their virtual times (ms after the start).
    fn run(opts: &PlayOptions, n: u64, keys: Vec<(u64, Key)>) -> Log {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_time().start_paused(true).build().unwrap();
        runtime.block_on(async {
            let (items, mut queue) = mpsc::channel(4096);
            for k in 0..n {
                items.send(Ok(Item::Message { topic: (k % 2) as usize, log_time: START + k * PERIOD, data: vec![] })).await.unwrap();
            }
            items.send(Ok(Item::EndOfPass)).await.unwrap();
            drop(items);
            let (key_tx, key_rx) = mpsc::unbounded_channel();
            tokio::spawn(async move {
                let t0 = Instant::now();
                for (at, key) in keys {
                    tokio::time::sleep_until(t0 + Duration::from_millis(at)).await;
                    key_tx.send(key).unwrap();
                }
                // The sender stays open until the end: a closed keyboard stops a paused playback.
                std::future::pending::<()>().await;
            });
            let stop = AtomicBool::new(false);
            let mut log = Log { t0: Some(Instant::now()), ..Log::default() };
            pace(&mut log, opts, START, &mut queue, Controls { keys: key_rx, stop: &stop }).await.unwrap();
            log
        })
    }

    /// At rate 0.5 the 2 ms between recorded messages become 4 ms: message k goes out at 4k ms,
    /// every message once, in order (what a loaded machine cannot show end to end).
    #[test]
    fn messages_go_out_at_their_recorded_times_scaled_by_the_rate() {
        for rate in [0.5, 1.0, 4.0] {
            let log = run(&options(rate, None, false), 300, vec![]);
            assert_eq!(log.messages.len(), 300);
            for (k, &(at, topic, log_time)) in log.messages.iter().enumerate() {
                assert_eq!((topic, log_time), (k % 2, START + k as u64 * PERIOD), "in order");
                let due = k as f64 * 2.0 / rate;
                assert!((at - due).abs() <= 1.0, "rate {rate}: message {k} at {at} ms, due at {due} ms");
            }
            assert_eq!(log.passes, 1);
            assert!(log.clocks.is_empty());
        }
    }

    /// Started paused: nothing until a step, which publishes the next message at once and stays
    /// paused; space resumes from there at the recorded spacing.
    #[test]
    fn a_paused_playback_waits_steps_one_message_and_resumes() {
        let keys = vec![(3_000, Key::Step), (4_500, Key::TogglePause), (4_520, Key::TogglePause), (5_000, Key::TogglePause)];
        let log = run(&options(1.0, None, true), 20, keys);
        let at: Vec<f64> = log.messages.iter().map(|m| m.0).collect();
        assert_eq!(at.len(), 20);
        assert!((at[0] - 3_000.0).abs() <= 1.0, "the step's message at once: {at:?}");
        // Resumed at 4.5 s: messages 1…10 at 4502…4520 ms (2 ms apart); paused at 4.52 s, so the
        // rest wait for the resume at 5 s.
        for k in 1..=10 {
            assert!((at[k] - (4_500.0 + 2.0 * k as f64)).abs() <= 1.0, "message {k}: {at:?}");
        }
        assert!(at[11] >= 5_000.0 && (at[11] - 5_002.0).abs() <= 1.0, "paused until 5 s: {at:?}");
    }

    /// `/clock` with the start time first, then at its rate with the bag's time (which stands 100 ms
    /// at the start, for use_sim_time nodes to hear it), scaled by the rate.
    #[test]
    fn the_clock_publishes_the_bags_time_at_its_rate() {
        let log = run(&options(0.5, Some(200.0), false), 100, vec![]);
        assert_eq!(log.clocks.first(), Some(&(0.0, START)), "the start time first");
        let ticks = &log.clocks[1..];
        // 100 messages 2 ms apart at rate 0.5: 396 ms after the 100 ms wait, a tick every 5 ms.
        assert!((75..=82).contains(&ticks.len()), "{} ticks", ticks.len());
        for &(at, t) in ticks {
            let bag_ms = (t - START) as f64 / 1e6;
            assert!((bag_ms - (at - 100.0) * 0.5).abs() <= 0.5, "at {at} ms the clock said {bag_ms} ms of bag time");
        }
        assert!(log.clocks.windows(2).all(|w| w[0].1 <= w[1].1 && w[1].0 - w[0].0 <= 5.0 + 1e-6 || w[0].0 == 0.0));
        assert!((log.messages[0].0 - 100.0).abs() <= 1.0, "the first message after the start time's 100 ms");
    }
}
