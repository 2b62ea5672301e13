//! End-to-end tests of the recorder library: our reader, a raw record walk, truncation and
//! SIGKILL recovery. The Python readers' verdicts are in tests/python_readers.rs.

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use furuta_recorder::{BagError, BagReader, BagWriter, Compression, ReadFilter, TopicFilter, WriterOptions, info, qos_to_yaml, recover};

#[test]
fn round_trip_through_our_reader_and_info() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let tmp = test_dir(&format!("round_trip_{compression:?}"));
        let dir = tmp.path().to_path_buf();
        let mut w = BagWriter::create(&dir, "run", small_chunks(compression)).unwrap();
        let ch = add_channels(&mut w);
        w.write_metadata("config", &BTreeMap::from([("seed".into(), "42".into())])).unwrap();
        let sent = write_run(&mut w, &ch, 2000, 1_700_000_000_000_000_000);
        let finished = w.finish().unwrap();

        assert_eq!(read_all(&dir), as_tuples(&sent));
        let i = info(&dir).unwrap();
        assert_eq!(i, finished, "info() from the file agrees with what finish() reported");
        assert_eq!(i.files, vec![dir.join("run_0.mcap")]);
        assert_eq!(i.message_count, sent.len() as u64);
        assert_eq!(i.start_ns, sent[0].log_time);
        assert_eq!(i.end_ns, sent.last().unwrap().log_time);
        assert!(i.chunk_count > 10, "small chunks: {}", i.chunk_count);
        assert_eq!(i.compression, compression.name());
        let counts: BTreeMap<_, _> = i.topics.iter().map(|t| (t.name.as_str(), t.message_count)).collect();
        assert_eq!(counts, BTreeMap::from([("/chatter", 200), ("/clock", 2000), ("/qube/sample", 2000)]));
        let text = i.to_string();
        assert!(text.contains("Storage id:        mcap"), "{text}");
        assert!(text.contains("Topic: /qube/sample | Type: furuta_test/msg/Sample | Count: 2000 | Serialization Format: cdr"), "{text}");
        assert!(text.contains("Start:             Nov 14 2023 22:13:20.000000000 (1700000000.000000000)"), "{text}");

        let r = BagReader::open(dir.join("run_0.mcap")).unwrap();
        let md = r.metadata().unwrap();
        assert_eq!(md[0], ("config".into(), BTreeMap::from([("seed".into(), "42".into())])));
        assert_eq!(md[1].0, "rosbag2", "rosbag2's serialized_metadata record comes last");
        assert!(md[1].1["serialized_metadata"].contains("message_count: 4200"));
        let sample = r.channels().find(|c| c.topic == "/qube/sample").unwrap();
        assert_eq!(sample.type_name, SAMPLE_TYPE);
        assert_eq!(sample.schema_text, sample_schema());
        assert_eq!(sample.offered_qos_profiles, qos_to_yaml(&best_effort(10)));

        let yaml = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
        assert!(yaml.starts_with("rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"), "{yaml}");
        assert!(yaml.contains("  relative_file_paths:\n    - \"run_0.mcap\"\n"), "{yaml}");
    }
}

#[test]
fn out_of_order_log_times_come_back_sorted() {
    let tmp = test_dir("out_of_order");
    let dir = tmp.path();
    let mut w = BagWriter::create(dir, "run", small_chunks(Compression::Zstd)).unwrap();
    let ch = w.add_channel("/chatter", STRING_TYPE, STRING_SCHEMA, &reliable(10)).unwrap();
    // Times jump back and forth across chunk boundaries.
    let times: Vec<u64> = (0..3000u64).map(|i| (i * 7919) % 3001 * 1000).collect();
    for &t in &times {
        w.write(ch, t, t, &string_cdr(&t.to_string())).unwrap();
    }
    w.finish().unwrap();
    let got: Vec<u64> = read_all(dir).into_iter().map(|m| m.1).collect();
    let mut want = times.clone();
    want.sort();
    assert_eq!(got, want);
}

#[test]
fn misuse_is_named() {
    let tmp = test_dir("misuse");
    let dir = tmp.path();
    let mut w = BagWriter::create(dir, "run", WriterOptions::default()).unwrap();
    w.add_channel("/a", STRING_TYPE, STRING_SCHEMA, &reliable(1)).unwrap();
    let e = w.add_channel("/a", STRING_TYPE, STRING_SCHEMA, &reliable(1)).unwrap_err();
    assert!(matches!(e, BagError::DuplicateTopic { .. }), "{e}");
    let e = w.add_channel("/b", STRING_TYPE, "int32 other\n", &reliable(1)).unwrap_err();
    assert!(e.to_string().contains("std_msgs/msg/String"), "{e}");
    let e = w.write(furuta_recorder::ChannelId(9), 0, 0, &[0, 1, 0, 0]).unwrap_err();
    assert!(e.to_string().contains("no channel 9"), "{e}");
    drop(w); // finishes on drop
    assert!(info(dir).is_ok());
    let e = BagWriter::create(dir, "run", WriterOptions::default()).unwrap_err();
    assert!(matches!(e, BagError::AlreadyExists { .. }), "{e}");
}

#[test]
fn drop_without_finish_still_finishes() {
    let tmp = test_dir("drop");
    let dir = tmp.path();
    let mut w = BagWriter::create(dir, "run", WriterOptions::default()).unwrap();
    let ch = add_channels(&mut w);
    let sent = write_run(&mut w, &ch, 100, 0);
    drop(w);
    assert_eq!(read_all(dir), as_tuples(&sent));
    assert!(dir.join("metadata.yaml").exists());
}

/// Independent of the library: walks top-level records and returns, per chunk, the end offset of
/// the chunk record and its message count (from the message index records that follow it).
fn chunk_ends(file: &[u8]) -> Vec<(u64, u64)> {
    let mut out: Vec<(u64, u64)> = Vec::new();
    let mut pos = 8usize;
    loop {
        let opcode = file[pos];
        let len = u64::from_le_bytes(file[pos + 1..pos + 9].try_into().unwrap()) as usize;
        let end = pos + 9 + len;
        match opcode {
            0x06 => out.push((end as u64, 0)),
            0x07 => out.last_mut().unwrap().1 += ((len - 6) / 16) as u64,
            0x0F => return out, // data end
            _ => {}
        }
        pos = end;
    }
}

/// The messages of `dir`'s single bag file, recovered from its first `cut` bytes into a new bag.
type Read = Vec<(String, u64, u64, Vec<u8>)>;

fn recover_cut(full: &[u8], cut: usize, work: &std::path::Path) -> (furuta_recorder::RecoverReport, Read) {
    let input = work.join("in");
    let output = work.join("out");
    let _ = std::fs::remove_dir_all(&input);
    let _ = std::fs::remove_dir_all(&output);
    std::fs::create_dir_all(&input).unwrap();
    std::fs::write(input.join("run_0.mcap"), &full[..cut]).unwrap();
    let rep = recover(&input, &output).unwrap_or_else(|e| panic!("cut {cut}: {e}"));
    assert_eq!(std::fs::read(input.join("run_0.mcap")).unwrap(), &full[..cut], "cut {cut}: the damaged file is left as it was");
    let got = read_all(&output);
    (rep, got)
}

#[test]
fn truncation_at_many_offsets_keeps_every_complete_chunk_and_the_front_of_a_cut_one() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let tmp = test_dir(&format!("truncate_{compression:?}"));
        let dir = tmp.path().join("src");
        let mut w = BagWriter::create(&dir, "run", small_chunks(compression)).unwrap();
        let ch = add_channels(&mut w);
        w.write_metadata("config", &BTreeMap::from([("k".into(), "v".into())])).unwrap();
        let sent = as_tuples(&write_run(&mut w, &ch, 1500, 5_000_000_000));
        w.finish().unwrap();
        let full = std::fs::read(dir.join("run_0.mcap")).unwrap();
        let ends = chunk_ends(&full);
        assert!(ends.len() > 10);

        let mut offsets: Vec<u64> = (0..60).map(|i| 8 + i * (full.len() as u64 - 8) / 60).collect();
        for &(e, _) in ends.iter().step_by(3) {
            offsets.extend([e - 1, e, e + 1]);
        }
        offsets.push(full.len() as u64);
        offsets.sort();
        offsets.dedup();
        let mut last_kept = 0;
        for &cut in &offsets {
            let cut = cut.min(full.len() as u64);
            if cut < full.len() as u64 {
                let f = tmp.path().join("cut.mcap");
                std::fs::write(&f, &full[..cut as usize]).unwrap();
                let e = BagReader::open(&f).unwrap_err();
                assert!(matches!(e, BagError::Truncated { .. } | BagError::NotMcap { .. }), "cut {cut}: {e}");
            }
            if cut < 8 + 9 {
                continue; // not even a whole header
            }
            let (rep, got) = recover_cut(&full, cut as usize, tmp.path());
            let whole: u64 = ends.iter().filter(|&&(e, _)| e <= cut).map(|&(_, n)| n).sum();
            let with_cut_chunk = ends.iter().filter(|&&(e, _)| e <= cut).count();
            let upper: u64 = whole + ends.get(with_cut_chunk).map_or(0, |&(_, n)| n);
            assert_eq!(rep.messages_kept, got.len() as u64, "cut {cut}: {rep:?}");
            if compression == Compression::Lz4 {
                assert_eq!(rep.messages_kept, whole, "cut {cut}: lz4 keeps whole chunks: {rep:?}");
            } else {
                assert!(rep.messages_kept >= whole && rep.messages_kept <= upper, "cut {cut}: {whole} ≤ {} ≤ {upper}", rep.messages_kept);
            }
            assert_eq!(got[..], sent[..got.len()], "cut {cut}: recovered messages are a prefix of the sent ones");
            assert!(got.len() >= last_kept, "cut {cut}: a longer file never gives fewer messages");
            last_kept = got.len();
            let out = tmp.path().join("out");
            assert_eq!(info(&out).unwrap().message_count, got.len() as u64);
            // Recovery of a recovered bag changes nothing.
            let again = recover(&out, tmp.path().join("again")).unwrap();
            assert!(again.files[0].was_complete && again.messages_kept == got.len() as u64 && again.files[0].bytes_dropped == 0);
            assert_eq!(read_all(&tmp.path().join("again")), got);
            std::fs::remove_dir_all(tmp.path().join("again")).unwrap();
            if cut >= ends[0].0 {
                let md = BagReader::open(&out).unwrap().metadata().unwrap();
                assert_eq!(md[0].0, "config", "metadata written before the chunks survives");
            }
        }
        assert_eq!(last_kept, sent.len());
    }
}

#[test]
fn recovery_refuses_to_overwrite() {
    let tmp = test_dir("overwrite");
    let mut w = BagWriter::create(tmp.path().join("bag"), "run", WriterOptions::default()).unwrap();
    let ch = add_channels(&mut w);
    write_run(&mut w, &ch, 10, 0);
    w.finish().unwrap();
    std::fs::create_dir(tmp.path().join("taken")).unwrap();
    let e = recover(tmp.path().join("bag"), tmp.path().join("taken")).unwrap_err();
    assert!(matches!(e, BagError::OutputExists { .. }), "{e}");
    assert!(e.to_string().contains("taken"), "{e}");
    let e = recover(tmp.path().join("nothing"), tmp.path().join("out")).unwrap_err();
    assert!(e.to_string().contains("nothing"), "{e}");
}

#[test]
fn corrupt_chunk_is_named_and_recovery_stops_before_it() {
    let tmp = test_dir("corrupt");
    let dir = tmp.path().join("bag");
    let mut w = BagWriter::create(&dir, "run", small_chunks(Compression::Zstd)).unwrap();
    let ch = add_channels(&mut w);
    let sent = as_tuples(&write_run(&mut w, &ch, 500, 0));
    w.finish().unwrap();
    let path = dir.join("run_0.mcap");
    let mut b = std::fs::read(&path).unwrap();
    let ends = chunk_ends(&b);
    let victim = ends[1].0 as usize - 100; // inside the second chunk's compressed records
    b[victim] ^= 0xff;
    std::fs::write(&path, &b).unwrap();
    let r = BagReader::open(&dir).unwrap();
    let e = r.messages().unwrap().find_map(|m| m.err()).expect("a corrupt chunk fails");
    assert!(e.to_string().contains("run_0.mcap") && e.to_string().contains("corrupt"), "{e}");
    // Recovery keeps the first chunk only.
    let rep = recover(&dir, tmp.path().join("out")).unwrap();
    assert_eq!(rep.messages_kept, ends[0].1);
    assert_eq!(read_all(&tmp.path().join("out"))[..], sent[..ends[0].1 as usize]);
    let (at, why) = rep.files[0].stopped_at.clone().unwrap();
    assert!(at >= ends[0].0 && at < ends[1].0, "stopped at the second chunk: {at} ({why}), chunks end at {ends:?}");
    assert!(why.contains("chunk"), "{why}");
}

#[test]
fn split_by_size_and_duration_into_numbered_files_with_one_metadata_yaml() {
    let tmp = test_dir("split");
    // By duration: 2000 rounds 2 ms apart = 4 s, split every second.
    let dir = tmp.path().join("by_time");
    let opts = WriterOptions { max_file_duration_ns: 1_000_000_000, ..small_chunks(Compression::Zstd) };
    let mut w = BagWriter::create(&dir, "bag", opts).unwrap();
    let ch = add_channels(&mut w);
    w.write_metadata("furuta_run", &BTreeMap::from([("seed".into(), "5".into())])).unwrap();
    let sent = as_tuples(&write_run(&mut w, &ch, 2000, 0));
    let i = w.finish().unwrap();
    let names: Vec<String> = i.files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["bag_0.mcap", "bag_1.mcap", "bag_2.mcap", "bag_3.mcap"]);
    assert_eq!(read_all(&dir), sent, "the files read as one bag, in order");
    for f in &i.files {
        let one = info(f).unwrap();
        assert!(one.duration_ns() < 1_000_000_000, "{}: {}", f.display(), one.duration_ns());
        let md = BagReader::open(f).unwrap().metadata().unwrap();
        assert_eq!(md[0], ("furuta_run".into(), BTreeMap::from([("seed".into(), "5".into())])), "every file keeps the run's metadata");
    }
    let yaml = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(
        yaml.contains("  relative_file_paths:\n    - \"bag_0.mcap\"\n    - \"bag_1.mcap\"\n    - \"bag_2.mcap\"\n    - \"bag_3.mcap\"\n"),
        "{yaml}"
    );
    assert!(yaml.contains(&format!("  message_count: {}\n", sent.len())), "{yaml}");
    // By time window across files: indexed reads by topic and time.
    let r = BagReader::open(&dir).unwrap();
    let filter = ReadFilter { topics: Some(vec!["/chatter".into()]), start_ns: Some(900_000_000), end_ns: Some(2_100_000_000) };
    let got: Vec<_> =
        r.read(&filter).unwrap().map(|m| m.unwrap()).map(|m| (m.channel.topic.clone(), m.log_time, m.publish_time, m.data)).collect();
    let want: Vec<_> = sent.iter().filter(|m| m.0 == "/chatter" && m.1 >= 900_000_000 && m.1 < 2_100_000_000).cloned().collect();
    assert!(!want.is_empty());
    assert_eq!(got, want);

    // By size: ~60 KB files.
    let dir = tmp.path().join("by_size");
    let opts = WriterOptions { max_file_size: 60_000, ..small_chunks(Compression::None) };
    let mut w = BagWriter::create(&dir, "bag", opts).unwrap();
    let ch = add_channels(&mut w);
    let sent = as_tuples(&write_run(&mut w, &ch, 3000, 0));
    let i = w.finish().unwrap();
    assert!(i.files.len() >= 3, "{:?}", i.files);
    for f in &i.files[..i.files.len() - 1] {
        let size = std::fs::metadata(f).unwrap().len();
        assert!((60_000..60_000 + 3 * (8 << 10)).contains(&size), "{}: {size} B", f.display());
    }
    assert_eq!(read_all(&dir), sent);
    assert_eq!(info(&dir).unwrap().message_count, sent.len() as u64);
}

#[test]
fn topic_filter_selects_what_the_recorder_node_records() {
    use furuta_msgs::{Message, QubeState};
    use furuta_recorder::node::RecorderNode;
    use furuta_runtime::{Context, Node, topics};
    struct Clock(u64);
    impl Context for Clock {
        fn publish(&mut self, _: &str, _: Message) {}
        fn now_ns(&self) -> u64 {
            self.0
        }
        fn request_shutdown(&mut self) {}
    }
    let tmp = test_dir("filter");
    let filter = TopicFilter::new(&[], Some("^/qube/"), &["/qube/joint_states".into()], None).unwrap();
    let mut node =
        RecorderNode::create("recorder", tmp.path(), "bag", WriterOptions::default(), &topics::graph(), &[]).unwrap().with_filter(filter);
    let state = Message::QubeState(QubeState::default());
    let clock = Message::Clock(Default::default());
    for (k, topic) in ["/qube/state", "/clock", "/qube/state", "/qube/joint_states"].iter().enumerate() {
        let m = if topic.starts_with("/qube") { &state } else { &clock };
        let m = if *topic == "/qube/joint_states" { &Message::JointState(Default::default()) } else { m };
        node.on_message(topic, m, &mut Clock(k as u64)).unwrap();
    }
    let i = node.finish().unwrap().unwrap();
    let topics: Vec<(&str, u64)> = i.topics.iter().map(|t| (t.name.as_str(), t.message_count)).collect();
    assert_eq!(topics, [("/qube/state", 2)]);
}

/// Run by `killed_recorder_keeps_every_flushed_message` in a child process; does nothing alone.
#[test]
#[ignore = "helper process for killed_recorder_keeps_every_flushed_message"]
fn child_recorder() {
    let Some(dir) = std::env::var_os("FURUTA_REC_CHILD_DIR") else {
        return;
    };
    let mut w = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap();
    let ch = w.add_channel("/qube/sample", SAMPLE_TYPE, &sample_schema(), &best_effort(10)).unwrap();
    w.write_metadata("config", &BTreeMap::from([("seed".into(), "7".into())])).unwrap();
    let mut out = std::io::stdout().lock();
    let start = Instant::now();
    for k in 0u32.. {
        let t = u64::from(k) * 2_000_000; // 500 Hz: the 1 s bound closes a chunk every 500
        w.write(ch, t, t, &sample_cdr(0, 0, k, f64::from(k), 0)).unwrap();
        if k % 1000 == 999 {
            w.flush().unwrap();
            let _ = writeln!(out, "durable {}", k + 1);
            let _ = out.flush();
        }
        // Pace the child so the kill lands anywhere: mid-chunk, between the 1 s (500-message)
        // chunk closes, or during a flush.
        if k % 97 == 0 {
            std::thread::sleep(Duration::from_micros(300));
        }
        assert!(start.elapsed() < Duration::from_secs(60), "parent never killed us");
    }
}

#[test]
fn killed_recorder_keeps_every_flushed_message() {
    let tmp = test_dir("killed");
    let bag = tmp.path().join("bag");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_recorder", "--ignored", "--nocapture", "--test-threads=1"])
        .env("FURUTA_REC_CHILD_DIR", &bag)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // A thread keeps draining the child's stdout, so the child never sees a broken pipe.
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    let drain = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
            if let Some(n) = line.strip_prefix("durable ") {
                let _ = tx.send(n.parse::<u64>().unwrap());
            }
        }
    });
    let mut durable = 0u64;
    while let Ok(n) = rx.recv_timeout(Duration::from_secs(30)) {
        durable = n;
        if durable >= 30_000 {
            break;
        }
    }
    // Let it run on a little so the kill does not land right after a flush.
    std::thread::sleep(Duration::from_millis(7));
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    drain.join().unwrap();
    // Lines sent after our count was taken are flushed too.
    durable = durable.max(rx.try_iter().last().unwrap_or(0));
    assert!(durable >= 30_000, "child stopped early");
    assert!(!bag.join("metadata.yaml").exists(), "a killed recorder wrote no metadata.yaml");
    assert!(matches!(BagReader::open(&bag), Err(BagError::Truncated { .. })));

    let killed = std::fs::read(bag.join("run_0.mcap")).unwrap();
    let out = tmp.path().join("recovered");
    let rep = recover(&bag, &out).unwrap();
    assert_eq!(std::fs::read(bag.join("run_0.mcap")).unwrap(), killed, "the killed recorder's file is kept as it was");
    assert!(!rep.files[0].was_complete);
    let got = read_all(&out);
    assert_eq!(got.len() as u64, rep.messages_kept);
    assert!(rep.messages_kept >= durable, "{rep:?} but {durable} were reported flushed");
    for (k, m) in got.iter().enumerate() {
        assert_eq!(m.3, sample_cdr(0, 0, k as u32, k as f64, 0), "message {k} is the {k}th sent");
    }
    let md = BagReader::open(&out).unwrap().metadata().unwrap();
    assert_eq!(md[0], ("config".into(), BTreeMap::from([("seed".into(), "7".into())])));
    assert!(out.join("metadata.yaml").exists());
    eprintln!("killed after {durable} flushed; recovered {rep:?}");
}

/// Speed and size figures of the writer on synthetic data, per compression; run with
/// `cargo test --release -p furuta-recorder --test bag -- --ignored --nocapture write_speed`
/// (the training's own stream is measured by `furuta bench bag`).
#[test]
#[ignore = "measurement, prints numbers"]
fn write_speed() {
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let tmp = test_dir(&format!("speed_{compression:?}"));
        let mut w = BagWriter::create(tmp.path(), "run", WriterOptions { compression, ..Default::default() }).unwrap();
        let ch = w.add_channel("/chatter", STRING_TYPE, STRING_SCHEMA, &reliable(10)).unwrap();
        // ~100-byte payloads with varying content (a counter and floats), not all zeros.
        let n = 5_000_000u64;
        let mut payload = vec![0u8; 100];
        payload[..4].copy_from_slice(&[0, 1, 0, 0]);
        let t0 = Instant::now();
        for k in 0..n {
            payload[4..12].copy_from_slice(&k.to_le_bytes());
            payload[12..20].copy_from_slice(&((k as f64) * 1e-3).sin().to_le_bytes());
            payload[20..28].copy_from_slice(&((k as f64) * 1e-3).cos().to_le_bytes());
            w.write(ch, k * 500_000, k * 500_000, &payload).unwrap();
        }
        let info = w.finish().unwrap();
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{compression:?}: {n} msgs of 100 B in {dt:.2} s: {:.2} M msg/s, {:.0} ns/msg, file {:.1} MB",
            n as f64 / dt / 1e6,
            dt / n as f64 * 1e9,
            info.size_bytes as f64 / 1e6
        );
    }
}
