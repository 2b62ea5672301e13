//! Hand-written schemas and CDR payloads (independent of furuta-msgs) and the expected-values
//! file the Python validator compares against.
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::Path;

use furuta_recorder::{BagWriter, ChannelId, WriterOptions};
use furuta_runtime::{Durability, Qos, Reliability};

pub fn reliable(depth: usize) -> Qos {
    Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth }
}

pub fn best_effort(depth: usize) -> Qos {
    Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth }
}

pub const SEP: &str = "================================================================================";

pub const STRING_TYPE: &str = "std_msgs/msg/String";
pub const STRING_SCHEMA: &str = "# This was originally provided as an example message.\nstring data\n";

pub const SAMPLE_TYPE: &str = "furuta_test/msg/Sample";
pub fn sample_schema() -> String {
    format!(
        "# One sample; constants and comments as in furuta_msgs.\nuint8 STATUS_RUNNING=0\nuint8 STATUS_DONE=1\n\n\
         builtin_interfaces/Time stamp\nuint32 step   # index in the episode\nfloat64 alpha\nuint8 status\n\
         \n{SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

pub const CLOCK_TYPE: &str = "rosgraph_msgs/msg/Clock";
pub fn clock_schema() -> String {
    format!("builtin_interfaces/Time clock\n\n{SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
}

const CDR_LE: [u8; 4] = [0, 1, 0, 0];

pub fn string_cdr(s: &str) -> Vec<u8> {
    let mut b = CDR_LE.to_vec();
    b.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
    b.push(0);
    b
}

/// Sample: sec@0 nanosec@4 step@8 pad alpha@16 status@24 (offsets after the 4-byte header).
pub fn sample_cdr(sec: i32, nanosec: u32, step: u32, alpha: f64, status: u8) -> Vec<u8> {
    let mut b = CDR_LE.to_vec();
    b.extend_from_slice(&sec.to_le_bytes());
    b.extend_from_slice(&nanosec.to_le_bytes());
    b.extend_from_slice(&step.to_le_bytes());
    b.extend_from_slice(&[0; 4]);
    b.extend_from_slice(&alpha.to_le_bytes());
    b.push(status);
    b
}

pub fn clock_cdr(ns: u64) -> Vec<u8> {
    let mut b = CDR_LE.to_vec();
    b.extend_from_slice(&((ns / 1_000_000_000) as i32).to_le_bytes());
    b.extend_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    b
}

/// What a test sent, for comparison with any reader.
#[derive(Debug, Clone, PartialEq)]
pub struct Sent {
    pub topic: &'static str,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
    /// (dotted field path, JSON value) as the Python readers must decode it.
    pub fields: Vec<(&'static str, String)>,
}

pub struct Channels {
    pub chatter: ChannelId,
    pub sample: ChannelId,
    pub clock: ChannelId,
}

pub fn add_channels(w: &mut BagWriter) -> Channels {
    Channels {
        chatter: w.add_channel("/chatter", STRING_TYPE, STRING_SCHEMA, &reliable(10)).unwrap(),
        sample: w.add_channel("/qube/sample", SAMPLE_TYPE, &sample_schema(), &best_effort(10)).unwrap(),
        clock: w.add_channel("/clock", CLOCK_TYPE, &clock_schema(), &best_effort(1)).unwrap(),
    }
}

/// Writes `n` rounds of (clock, sample, every 10th a chatter) 2 ms apart, all log times distinct.
pub fn write_run(w: &mut BagWriter, ch: &Channels, n: u32, t0: u64) -> Vec<Sent> {
    let mut sent = Vec::new();
    for k in 0..n {
        let t = t0 + u64::from(k) * 2_000_000;
        let alpha = (f64::from(k) * 0.01).sin();
        let clock = clock_cdr(t);
        w.write(ch.clock, t, t, &clock).unwrap();
        sent.push(Sent {
            topic: "/clock",
            log_time: t,
            publish_time: t,
            data: clock,
            fields: vec![("clock.sec", (t / 1_000_000_000).to_string()), ("clock.nanosec", (t % 1_000_000_000).to_string())],
        });
        let s = sample_cdr((t / 1_000_000_000) as i32, (t % 1_000_000_000) as u32, k, alpha, (k % 2) as u8);
        w.write(ch.sample, t + 1, t, &s).unwrap();
        sent.push(Sent {
            topic: "/qube/sample",
            log_time: t + 1,
            publish_time: t,
            data: s,
            fields: vec![
                ("stamp.sec", (t / 1_000_000_000).to_string()),
                ("stamp.nanosec", (t % 1_000_000_000).to_string()),
                ("step", k.to_string()),
                ("alpha", format!("{alpha:?}")),
                ("status", (k % 2).to_string()),
            ],
        });
        if k % 10 == 0 {
            let text = format!("hello \"world\" {k} ü");
            let d = string_cdr(&text);
            w.write(ch.chatter, t + 2, t + 1, &d).unwrap();
            sent.push(Sent {
                topic: "/chatter",
                log_time: t + 2,
                publish_time: t + 1,
                data: d,
                fields: vec![("data", json_string(&text))],
            });
        }
    }
    sent
}

pub fn json_string(s: &str) -> String {
    let mut q = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => q.push_str("\\\""),
            '\\' => q.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(q, "\\u{:04x}", c as u32);
            }
            c => q.push(c),
        }
    }
    q.push('"');
    q
}

/// The --expect file of tests/python/validate_bag.py.
pub fn expect_json(sent: &[Sent]) -> String {
    let mut s = String::from("{\"messages\": [\n");
    for (i, m) in sent.iter().enumerate() {
        let fields: Vec<String> = m.fields.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
        let _ = writeln!(
            s,
            "{{\"topic\": \"{}\", \"log_time\": {}, \"publish_time\": {}, \"fields\": {{{}}}}}{}",
            m.topic,
            m.log_time,
            m.publish_time,
            fields.join(", "),
            if i + 1 < sent.len() { "," } else { "" }
        );
    }
    s.push_str("]}\n");
    s
}

/// A fresh temporary directory, removed when the guard drops (also when the test fails).
pub fn test_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("furuta-recorder-{name}-")).tempdir().unwrap()
}

/// Small chunks (with message indexes, as by default: the truncation tests count each chunk's
/// messages by them).
pub fn small_chunks(compression: furuta_recorder::Compression) -> WriterOptions {
    WriterOptions { compression, chunk_size: 8 << 10, ..Default::default() }
}

/// Messages read back with our reader, as (topic, log_time, publish_time, data).
pub fn read_all(path: &Path) -> Vec<(String, u64, u64, Vec<u8>)> {
    let r = furuta_recorder::BagReader::open(path).unwrap();
    r.messages().unwrap().map(|m| m.unwrap()).map(|m| (m.channel.topic.clone(), m.log_time, m.publish_time, m.data)).collect()
}

pub fn as_tuples(sent: &[Sent]) -> Vec<(String, u64, u64, Vec<u8>)> {
    sent.iter().map(|s| (s.topic.to_string(), s.log_time, s.publish_time, s.data.clone())).collect()
}
