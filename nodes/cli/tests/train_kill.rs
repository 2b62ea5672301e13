//! `furuta train` killed with SIGKILL mid-run: the bag's complete chunks are recovered, and
//! `--resume` continues from the checkpoint with no evaluation lost or repeated — the result equals
//! an uninterrupted run's, bit for bit.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SMALL: &str = include_str!("../../../tests/fixtures/small.yaml");

thread_local! {
    /// This test's scratch root (libtest runs each test on its own thread): removed with the thread,
    /// pass or fail, so the tests leave nothing in the temp directory.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

fn dir(name: &str) -> PathBuf {
    let d = ROOT.with(|r| r.path().join(name));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn furuta() -> Command {
    Command::new(env!("CARGO_BIN_EXE_furuta"))
}

fn observations(run: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.join("checkpoint.json")).unwrap_or_default();
    serde_json::from_str::<serde_json::Value>(&text).ok().and_then(|v| v["observations"].as_array().cloned()).unwrap_or_default()
}

#[test]
fn killed_training_recovers_its_bag_and_resumes_to_the_same_result() {
    let config = dir("cfg").with_extension("yaml");
    std::fs::write(&config, SMALL).unwrap();
    let args = |out: &Path| {
        vec![
            "train".to_string(),
            "--method".into(),
            "mobo-dm".into(),
            "--iterations".into(),
            "40".into(),
            "--seed".into(),
            "9".into(),
            "--quiet".into(),
            "--config".into(),
            config.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };

    let straight = dir("straight");
    let status = furuta().args(args(&straight)).stdout(Stdio::null()).status().unwrap();
    assert!(status.success());
    let expected = observations(&straight);
    assert_eq!(expected.len(), 43);

    let killed = dir("killed");
    let mut child = furuta().args(args(&killed)).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let started = Instant::now();
    while observations(&killed).len() < 5 {
        assert!(started.elapsed() < Duration::from_secs(120), "the run made no progress");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let kept = observations(&killed).len();
    assert!((5..43).contains(&kept), "killed after {kept} evaluations");

    // The bag of the killed recorder has no footer; recovery keeps its complete chunks.
    let info = furuta().args(["bag", "info", &killed.join("bag").display().to_string()]).output().unwrap();
    assert_eq!(info.status.code(), Some(2), "an unfinished bag is reported as such");
    assert!(String::from_utf8_lossy(&info.stderr).contains("recover"), "{}", String::from_utf8_lossy(&info.stderr));
    let damaged = std::fs::read(killed.join("bag").join("bag_0.mcap")).unwrap();
    let recovered = furuta().args(["bag", "recover", &killed.join("bag").display().to_string()]).output().unwrap();
    assert!(recovered.status.success(), "{}", String::from_utf8_lossy(&recovered.stderr));
    assert_eq!(std::fs::read(killed.join("bag").join("bag_0.mcap")).unwrap(), damaged, "recovery leaves the damaged bag as it was");
    let info = furuta().args(["bag", "info", &killed.join("bag-recovered").display().to_string()]).output().unwrap();
    assert!(info.status.success() && String::from_utf8_lossy(&info.stdout).contains("/evaluator/evaluation"));
    // The recovered bag holds every evaluation the checkpoint holds, but for at most the last one: the
    // optimiser checkpoints it before the recorder (routed after it) has flushed it.
    let report = furuta().args(["bag", "info", &killed.join("bag-recovered").display().to_string()]).output().unwrap();
    let text = String::from_utf8_lossy(&report.stdout).into_owned();
    let line = text.lines().find(|l| l.contains("/evaluator/evaluation")).unwrap();
    let count: usize = line.split("Count: ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(count + 1 >= kept, "{count} recorded evaluations, {kept} in the checkpoint: {line}");

    // Resume without repeating the configuration: the run's parameters.yaml carries it.
    let resumed = furuta()
        .args(["train", "--method", "mobo-dm", "--iterations", "40", "--quiet", "--resume", &killed.display().to_string()])
        .stdout(Stdio::null())
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert_eq!(observations(&killed), expected, "resumed run differs from the uninterrupted one");
    assert!(killed.join("bag_resume_1").join("metadata.yaml").is_file());
}

#[test]
fn resume_of_nothing_and_a_second_start_are_refused() {
    let empty = dir("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = furuta().args(["train", "--resume", &empty.display().to_string()]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no run to resume"));
    let o = furuta().args(["train", "--method", "sideways"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown method `sideways`"));
}
