//! End-to-end tests of the recorder library: our reader, a raw record walk, truncation and
//! SIGKILL recovery. The Python readers' verdicts are in tests/python_readers.rs.

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use furuta_recorder::{BagError, BagReader, BagWriter, Compression, Qos, WriterOptions, info, recover};

#[test]
fn round_trip_through_our_reader_and_info() {
    for compression in [Compression::Lz4, Compression::None] {
        let dir = test_dir(&format!("round_trip_{compression:?}"));
        let mut w = BagWriter::create(&dir, "run", small_chunks(compression)).unwrap();
        let ch = add_channels(&mut w);
        w.write_metadata("config", &BTreeMap::from([("seed".into(), "42".into())])).unwrap();
        let sent = write_run(&mut w, &ch, 2000, 1_700_000_000_000_000_000);
        let finished = w.finish().unwrap();

        assert_eq!(read_all(&dir), as_tuples(&sent));
        let i = info(&dir).unwrap();
        assert_eq!(i, finished, "info() from the file agrees with what finish() reported");
        assert_eq!(i.message_count, sent.len() as u64);
        assert_eq!(i.start_ns, sent[0].log_time);
        assert_eq!(i.end_ns, sent.last().unwrap().log_time);
        assert!(i.chunk_count > 10, "small chunks: {}", i.chunk_count);
        assert_eq!(i.compression, if compression == Compression::Lz4 { "lz4" } else { "" });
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
        assert_eq!(sample.offered_qos_profiles, Qos::best_effort(10).to_rosbag2_yaml());

        let yaml = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
        assert!(yaml.starts_with("rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"), "{yaml}");
        assert!(yaml.contains("  relative_file_paths:\n    - \"run_0.mcap\"\n"), "{yaml}");
    }
}

#[test]
fn out_of_order_log_times_come_back_sorted() {
    let dir = test_dir("out_of_order");
    let mut w = BagWriter::create(&dir, "run", small_chunks(Compression::Lz4)).unwrap();
    let ch = w.add_channel("/chatter", STRING_TYPE, STRING_SCHEMA, &Qos::reliable(10)).unwrap();
    // Times jump back and forth across chunk boundaries.
    let times: Vec<u64> = (0..3000u64).map(|i| (i * 7919) % 3001 * 1000).collect();
    for &t in &times {
        w.write(ch, t, t, &string_cdr(&t.to_string())).unwrap();
    }
    w.finish().unwrap();
    let got: Vec<u64> = read_all(&dir).into_iter().map(|m| m.1).collect();
    let mut want = times.clone();
    want.sort();
    assert_eq!(got, want);
}

#[test]
fn misuse_is_named() {
    let dir = test_dir("misuse");
    let mut w = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap();
    w.add_channel("/a", STRING_TYPE, STRING_SCHEMA, &Qos::reliable(1)).unwrap();
    let e = w.add_channel("/a", STRING_TYPE, STRING_SCHEMA, &Qos::reliable(1)).unwrap_err();
    assert!(matches!(e, BagError::DuplicateTopic { .. }), "{e}");
    let e = w.add_channel("/b", STRING_TYPE, "int32 other\n", &Qos::reliable(1)).unwrap_err();
    assert!(e.to_string().contains("std_msgs/msg/String"), "{e}");
    let e = w.write(furuta_recorder::ChannelId(9), 0, 0, &[0, 1, 0, 0]).unwrap_err();
    assert!(e.to_string().contains("no channel 9"), "{e}");
    drop(w); // finishes on drop
    assert!(info(&dir).is_ok());
    let e = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap_err();
    assert!(matches!(e, BagError::AlreadyExists { .. }), "{e}");
}

#[test]
fn drop_without_finish_still_finishes() {
    let dir = test_dir("drop");
    let mut w = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap();
    let ch = add_channels(&mut w);
    let sent = write_run(&mut w, &ch, 100, 0);
    drop(w);
    assert_eq!(read_all(&dir), as_tuples(&sent));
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

#[test]
fn truncation_at_many_offsets_keeps_every_complete_chunk() {
    for compression in [Compression::Lz4, Compression::None] {
        let dir = test_dir(&format!("truncate_src_{compression:?}"));
        let mut w = BagWriter::create(&dir, "run", small_chunks(compression)).unwrap();
        let ch = add_channels(&mut w);
        w.write_metadata("config", &BTreeMap::from([("k".into(), "v".into())])).unwrap();
        let sent = as_tuples(&write_run(&mut w, &ch, 1500, 5_000_000_000));
        w.finish().unwrap();
        let full = std::fs::read(dir.join("run_0.mcap")).unwrap();
        let ends = chunk_ends(&full);
        assert!(ends.len() > 10);

        let mut offsets: Vec<u64> = (0..150).map(|i| 8 + i * (full.len() as u64 - 8) / 150).collect();
        for &(e, _) in &ends {
            offsets.extend([e - 1, e, e + 1]);
        }
        offsets.push(full.len() as u64);
        offsets.sort();
        offsets.dedup();
        let work = test_dir(&format!("truncate_work_{compression:?}"));
        let mut last_kept = 0;
        for &cut in &offsets {
            let cut = cut.min(full.len() as u64);
            let f = work.join("run_0.mcap");
            std::fs::write(&f, &full[..cut as usize]).unwrap();
            if cut < full.len() as u64 {
                let e = BagReader::open(&f).unwrap_err();
                assert!(matches!(e, BagError::Truncated { .. } | BagError::NotMcap { .. }), "cut {cut}: {e}");
            }
            if cut < 8 + 9 {
                // Not even a whole header: nothing to recover.
                continue;
            }
            let rep = recover(&f).unwrap_or_else(|e| panic!("cut {cut}: {e}"));
            let want: u64 = ends.iter().filter(|&&(e, _)| e <= cut).map(|&(_, n)| n).sum();
            assert_eq!(rep.messages_kept, want, "cut {cut}: {rep:?}");
            let got = read_all(&work);
            assert_eq!(got.len() as u64, want, "cut {cut}");
            assert_eq!(got[..], sent[..got.len()], "cut {cut}: recovered messages are a prefix of the sent ones");
            assert!(got.len() >= last_kept);
            last_kept = got.len();
            let i = info(&work).unwrap();
            assert_eq!(i.message_count, want);
            // Recovery of a recovered file changes nothing.
            let again = recover(&f).unwrap();
            assert!(again.was_complete && again.messages_kept == want && again.bytes_dropped == 0);
            if cut >= ends[0].0 {
                let md = BagReader::open(&f).unwrap().metadata().unwrap();
                assert_eq!(md[0].0, "config", "metadata written before the chunks survives");
            }
            std::fs::remove_file(&f).unwrap();
        }
        assert_eq!(last_kept, sent.len());
    }
}

#[test]
fn corrupt_chunk_is_named_by_offset() {
    let dir = test_dir("corrupt");
    let mut w = BagWriter::create(&dir, "run", small_chunks(Compression::Lz4)).unwrap();
    let ch = add_channels(&mut w);
    write_run(&mut w, &ch, 500, 0);
    w.finish().unwrap();
    let path = dir.join("run_0.mcap");
    let mut b = std::fs::read(&path).unwrap();
    let ends = chunk_ends(&b);
    let victim = ends[1].0 as usize - 100; // inside the second chunk's compressed records
    b[victim] ^= 0xff;
    std::fs::write(&path, &b).unwrap();
    let r = BagReader::open(&path).unwrap();
    let e = r.messages().unwrap().find_map(|m| m.err()).expect("a corrupt chunk fails");
    let msg = e.to_string();
    assert!(msg.contains(&format!("byte {}", ends[0].0)) || msg.contains("corrupt MCAP at byte"), "{msg}");
    // Recovery keeps the first chunk only.
    let rep = recover(&path).unwrap();
    assert_eq!(rep.messages_kept, ends[0].1);
    assert!(rep.stopped_at.unwrap().0 >= ends[0].0);
}

/// Run by `killed_recorder_keeps_every_flushed_message` in a child process; does nothing alone.
#[test]
#[ignore = "helper process for killed_recorder_keeps_every_flushed_message"]
fn child_recorder() {
    let Some(dir) = std::env::var_os("FURUTA_REC_CHILD_DIR") else {
        return;
    };
    let mut w = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap();
    let ch = w.add_channel("/qube/sample", SAMPLE_TYPE, &sample_schema(), &Qos::best_effort(10)).unwrap();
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
    let dir = test_dir("killed");
    let bag = dir.join("bag");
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

    let rep = recover(&bag).unwrap();
    assert!(!rep.was_complete);
    let got = read_all(&bag);
    assert_eq!(got.len() as u64, rep.messages_kept);
    assert!(rep.messages_kept >= durable, "{rep:?} but {durable} were reported flushed");
    assert_eq!(rep.messages_kept % 500, 0, "only whole chunks are kept: {rep:?}");
    for (k, m) in got.iter().enumerate() {
        assert_eq!(m.3, sample_cdr(0, 0, k as u32, k as f64, 0), "message {k} is the {k}th sent");
    }
    let md = BagReader::open(&bag).unwrap().metadata().unwrap();
    assert_eq!(md[0], ("config".into(), BTreeMap::from([("seed".into(), "7".into())])));
    eprintln!("killed after {durable} flushed; recovered {rep:?}");
}

/// Speed and size numbers; run with
/// `cargo test --release -p furuta-recorder --test bag -- --ignored --nocapture write_speed`.
#[test]
#[ignore = "measurement, prints numbers"]
fn write_speed() {
    for compression in [Compression::Lz4, Compression::None] {
        let dir = test_dir(&format!("speed_{compression:?}"));
        let mut w = BagWriter::create(&dir, "run", WriterOptions { compression, ..Default::default() }).unwrap();
        let ch = w.add_channel("/chatter", STRING_TYPE, STRING_SCHEMA, &Qos::reliable(10)).unwrap();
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
            "{compression:?}: {n} msgs of 100 B in {dt:.2} s: {:.2} M msg/s, {:.0} ns/msg, {:.0} MB/s payload, file {:.1} MB",
            n as f64 / dt / 1e6,
            dt / n as f64 * 1e9,
            (n * 100) as f64 / dt / 1e6,
            info.size_bytes as f64 / 1e6
        );
    }
    episode_size();
}

/// One 5 s episode at 500 Hz: /qube/state, /qube/command, /clock, /qube/joint_states with
/// realistic payload sizes and values.
fn episode_size() {
    for compression in [Compression::Lz4, Compression::None] {
        let dir = test_dir(&format!("episode_{compression:?}"));
        let mut w = BagWriter::create(&dir, "run", WriterOptions { compression, ..Default::default() }).unwrap();
        let state = w.add_channel("/qube/state", "furuta_msgs/msg/QubeState", "x", &Qos::best_effort(10)).unwrap();
        let cmd = w.add_channel("/qube/command", "furuta_msgs/msg/QubeCommand", "x", &Qos::best_effort(10)).unwrap();
        let clock = w.add_channel("/clock", CLOCK_TYPE, &clock_schema(), &Qos::best_effort(1)).unwrap();
        let js = w.add_channel("/qube/joint_states", "sensor_msgs/msg/JointState", "x", &Qos::best_effort(10)).unwrap();
        for k in 0..2500u64 {
            let t = k * 2_000_000;
            let (a, b) = ((k as f64 * 0.013).sin() * 0.3, (k as f64 * 0.021).cos() * 0.05);
            let stamp = clock_cdr(t);
            // QubeState: stamp, episode_id, step, alpha, beta, voltage, status = 45 B.
            let mut s = stamp.clone();
            s.extend_from_slice(&3u32.to_le_bytes());
            s.extend_from_slice(&(k as u32).to_le_bytes());
            for v in [a, b, a * 4.0] {
                s.extend_from_slice(&v.to_le_bytes());
            }
            s.push(0);
            // QubeCommand: stamp, episode_id, step, voltage = 28 B (+ pad) .
            let mut c = stamp.clone();
            c.extend_from_slice(&3u32.to_le_bytes());
            c.extend_from_slice(&(k as u32).to_le_bytes());
            c.extend_from_slice(&(a * 4.0).to_le_bytes());
            // JointState: header(stamp, frame_id ""), name[arm, pendulum], position[2], velocity[2], effort[].
            let mut j = stamp.clone();
            j.extend_from_slice(&1u32.to_le_bytes());
            j.extend_from_slice(&[0, 0, 0, 0]); // "" + pad
            j.extend_from_slice(&2u32.to_le_bytes());
            j.extend_from_slice(&4u32.to_le_bytes());
            j.extend_from_slice(b"arm\0");
            j.extend_from_slice(&9u32.to_le_bytes());
            j.extend_from_slice(b"pendulum\0\0\0\0");
            j.extend_from_slice(&2u32.to_le_bytes());
            for v in [a, b] {
                j.extend_from_slice(&v.to_le_bytes());
            }
            j.extend_from_slice(&2u32.to_le_bytes());
            j.extend_from_slice(&[0; 4]);
            for v in [a * 10.0, b * 10.0] {
                j.extend_from_slice(&v.to_le_bytes());
            }
            j.extend_from_slice(&0u32.to_le_bytes());
            w.write(clock, t, t, &stamp).unwrap();
            w.write(state, t, t, &s).unwrap();
            w.write(js, t, t, &j).unwrap();
            w.write(cmd, t + 100_000, t + 90_000, &c).unwrap();
        }
        let info = w.finish().unwrap();
        println!(
            "episode 5 s @ 500 Hz, 4 topics, {} msgs, {compression:?}: {:.1} KiB ({:.1} B/msg)",
            info.message_count,
            info.size_bytes as f64 / 1024.0,
            info.size_bytes as f64 / info.message_count as f64
        );
    }
}
