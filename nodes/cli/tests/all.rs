//! The integration tests of the `furuta` command line, in one binary: each tests/*.rs file links the
//! whole graph when it is its own binary, and the links were a large share of a clean build
//! (README "The two commands"). The Qube tests keep a binary of their own (`--test qube`).

mod bag_play;
mod cli;
mod distributed;
mod experiment;
mod launch;
mod security;
mod train_kill;

/// Every test file of this directory is a module here or its own `[[test]]` in Cargo.toml
/// (autotests are off), so a new file cannot sit there without running.
#[test]
fn every_test_file_runs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let root = std::fs::read_to_string(dir.join("all.rs")).unwrap();
    let manifest = std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".rs") else { continue };
        if ["all"].contains(&stem) {
            continue;
        }
        let declared = root.lines().any(|l| l.trim() == format!("mod {stem};"));
        let own_binary = manifest.contains(&format!("path = \"tests/{name}\""));
        assert!(declared || own_binary, "{name} is neither a module of all.rs nor a [[test]] of its own");
    }
}
