//! Bags checked by independent readers: tests/python/validate_bag.py runs mcap-ros2-support,
//! rosbags and `pymcap-cli doctor` and compares decoded values with what we sent.
//!
//! Needs FURUTA_PYTHON: a Python with tests/python/requirements.txt installed (the README's test
//! command sets it). Unset, the test fails rather than pass without checking anything.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use furuta_recorder::{BagWriter, Compression, WriterOptions, recover};

fn python() -> PathBuf {
    match std::env::var_os("FURUTA_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => panic!(
            "FURUTA_PYTHON is not set: run the test command from the README (it sets FURUTA_PYTHON to \
             the project venv), or set FURUTA_PYTHON to a Python with tests/python/requirements.txt installed"
        ),
    }
}

fn validate(bag: &Path, sent: &[Sent], extra: &[&str]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/validate_bag.py");
    // In a directory of its own: beside the bag it would land outside the test's directory when
    // the bag is that directory (the empty bag), and stay in the temp directory.
    let scratch = test_dir("expect");
    let expect = scratch.path().join("expect.json");
    std::fs::write(&expect, expect_json(sent)).unwrap();
    let out = Command::new(python())
        .arg(&script)
        .arg(bag)
        .arg("--expect")
        .arg(&expect)
        .args(extra)
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", python().display()));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("validate_bag.py {}:\n{text}", bag.display());
    assert!(out.status.success(), "independent readers rejected {}:\n{text}", bag.display());
    assert!(text.contains("all checks passed"), "{text}");
}

fn write_bag(name: &str, opts: WriterOptions, rounds: u32) -> (tempfile::TempDir, PathBuf, Vec<Sent>) {
    let tmp = test_dir(name);
    let dir = tmp.path().join("bag");
    let mut w = BagWriter::create(&dir, "run", opts).unwrap();
    let ch = add_channels(&mut w);
    // A topic that never gets a message (as /diagnostics may be).
    w.add_channel("/unused", "std_msgs/msg/Empty", "", &reliable(1)).unwrap();
    w.write_metadata("config", &BTreeMap::from([("seed".into(), "42".into()), ("yaml".into(), "a: 1\n".into())])).unwrap();
    let sent = write_run(&mut w, &ch, rounds, 1_000_000_000);
    w.finish().unwrap();
    (tmp, dir, sent)
}

#[test]
fn independent_readers_accept_our_bags() {
    // Default options (zstd): one or two 1 MiB chunks.
    let (_t1, dir, sent) = write_bag("py_default", WriterOptions::default(), 3000);
    validate(&dir, &sent, &[]);
    // Many small chunks of each compression.
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let (_t, dir, sent) = write_bag(&format!("py_{compression:?}"), small_chunks(compression), 2000);
        validate(&dir, &sent, &[]);
    }
    // The .mcap file alone (as `ros2 bag info FILE.mcap`): moved out of its directory.
    let lone_dir = test_dir("py_lone");
    let lone = lone_dir.path().join("run_0.mcap");
    std::fs::copy(dir.join("run_0.mcap"), &lone).unwrap();
    validate(&lone, &sent, &[]);
}

#[test]
fn independent_readers_accept_a_split_bag() {
    let tmp = test_dir("py_split");
    let dir = tmp.path().join("bag");
    let opts = WriterOptions { max_file_duration_ns: 1_000_000_000, ..small_chunks(Compression::Zstd) };
    let mut w = BagWriter::create(&dir, "run", opts).unwrap();
    let ch = add_channels(&mut w);
    let sent = write_run(&mut w, &ch, 1500, 1_000_000_000);
    assert_eq!(w.finish().unwrap().files.len(), 3);
    validate(&dir, &sent, &["--split"]);
}

#[test]
fn independent_readers_accept_a_recovered_bag() {
    let (tmp, dir, sent) = write_bag("py_recovered", small_chunks(Compression::Zstd), 2000);
    let f = dir.join("run_0.mcap");
    let len = std::fs::metadata(&f).unwrap().len();
    // Cut in the middle of the data, as a SIGKILL would leave it; drop metadata.yaml too.
    let file = std::fs::OpenOptions::new().write(true).open(&f).unwrap();
    file.set_len(len * 3 / 5).unwrap();
    drop(file);
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let out = tmp.path().join("recovered");
    let rep = recover(&dir, &out).unwrap();
    assert!(rep.messages_kept > 0 && (rep.messages_kept as usize) < sent.len(), "{rep:?}");
    validate(&out, &sent[..rep.messages_kept as usize], &[]);
}

#[test]
fn independent_readers_accept_an_empty_bag() {
    let tmp = test_dir("py_empty");
    let mut w = BagWriter::create(tmp.path(), "run", WriterOptions::default()).unwrap();
    add_channels(&mut w);
    w.finish().unwrap();
    validate(tmp.path(), &[], &[]);
}
