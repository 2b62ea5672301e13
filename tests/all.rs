//! The end-to-end tests in one binary (one link instead of one a file, README "The two commands").

mod determinism;
mod from_bag;
mod margins;
mod train;

/// Every test file of this directory is a module here or its own `[[test]]` in Cargo.toml
/// (autotests are off), so a new file cannot sit there without running.
#[test]
fn every_test_file_runs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = std::fs::read_to_string(dir.join("all.rs")).unwrap();
    let manifest = std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".rs") else { continue };
        if ["all", "support"].contains(&stem) {
            continue;
        }
        let declared = root.lines().any(|l| l.trim() == format!("mod {stem};"));
        let own_binary = manifest.contains(&format!("path = \"{name}\""));
        assert!(declared || own_binary, "{name} is neither a module of all.rs nor a [[test]] of its own");
    }
}
