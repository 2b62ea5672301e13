//! The integration tests of furuta-qube, in one binary, against the fake card (furuta-fake-hil).

mod fake_card;
mod signs;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The fake `libhil.so` (and its `fake-qube-device` next to it): built by tests/run.sh, else here.
pub fn fake_library() -> PathBuf {
    // target/<profile>/deps/<test> → target/<profile>/libhil.so
    let dir = std::env::current_exe().unwrap().parent().unwrap().parent().unwrap().to_path_buf();
    let lib = dir.join("libhil.so");
    if !lib.exists() || !dir.join("fake-qube-device").exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let release = dir.file_name().is_some_and(|n| n == "release");
        let mut c = Command::new(cargo);
        c.args(["build", "--locked", "-p", "furuta-fake-hil"]).current_dir(Path::new(env!("CARGO_MANIFEST_DIR")));
        if release {
            c.arg("--release");
        }
        assert!(c.status().unwrap().success(), "building the fake HIL library");
    }
    lib
}

/// Every test file of this directory is a module here (autotests are off), so a new file cannot sit
/// there without running.
#[test]
fn every_test_file_runs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let root = std::fs::read_to_string(dir.join("all.rs")).unwrap();
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".rs") else { continue };
        assert!(stem == "all" || root.lines().any(|l| l.trim() == format!("mod {stem};")), "{name} is not a module of all.rs");
    }
}
