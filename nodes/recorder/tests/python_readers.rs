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
    let expect = bag.with_extension("expect.json");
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

fn write_bag(name: &str, opts: WriterOptions, rounds: u32) -> (PathBuf, Vec<Sent>) {
    let dir = test_dir(name);
    let mut w = BagWriter::create(&dir, "run", opts).unwrap();
    let ch = add_channels(&mut w);
    // A topic that never gets a message (as /diagnostics may be).
    w.add_channel("/unused", "std_msgs/msg/Empty", "", &furuta_recorder::Qos::reliable(1)).unwrap();
    w.write_metadata("config", &BTreeMap::from([("seed".into(), "42".into()), ("yaml".into(), "a: 1\n".into())])).unwrap();
    let sent = write_run(&mut w, &ch, rounds, 1_000_000_000);
    w.finish().unwrap();
    (dir, sent)
}

#[test]
fn independent_readers_accept_our_bags() {
    // Default options: one or two 1 MiB chunks.
    let (dir, sent) = write_bag("py_default", WriterOptions::default(), 3000);
    validate(&dir, &sent, &[]);
    // Many small lz4 chunks, and uncompressed chunks.
    let (dir, sent) = write_bag("py_lz4_small", small_chunks(Compression::Lz4), 2000);
    validate(&dir, &sent, &[]);
    let (dir, sent) = write_bag("py_none", small_chunks(Compression::None), 2000);
    validate(&dir, &sent, &[]);
    // The .mcap file alone (as `ros2 bag info FILE.mcap`): move it out of its directory.
    let lone = test_dir("py_lone").join("run_0.mcap");
    std::fs::copy(dir.join("run_0.mcap"), &lone).unwrap();
    validate(&lone, &sent, &[]);
}

#[test]
fn independent_readers_accept_a_recovered_bag() {
    let (dir, sent) = write_bag("py_recovered", small_chunks(Compression::Lz4), 2000);
    let f = dir.join("run_0.mcap");
    let len = std::fs::metadata(&f).unwrap().len();
    // Cut in the middle of the data, as a SIGKILL would leave it; drop metadata.yaml too.
    let file = std::fs::OpenOptions::new().write(true).open(&f).unwrap();
    file.set_len(len * 3 / 5).unwrap();
    drop(file);
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let rep = recover(&dir).unwrap();
    assert!(rep.messages_kept > 0 && (rep.messages_kept as usize) < sent.len(), "{rep:?}");
    validate(&dir, &sent[..rep.messages_kept as usize], &[]);
}

#[test]
fn independent_readers_accept_an_empty_bag() {
    let dir = test_dir("py_empty");
    let mut w = BagWriter::create(&dir, "run", WriterOptions::default()).unwrap();
    add_channels(&mut w);
    w.finish().unwrap();
    validate(&dir, &[], &[]);
}
