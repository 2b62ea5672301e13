//! `furuta launch` with the shipped launch files: checks, bad files (one line, exit 2, nothing
//! started), and a whole training as five DDS processes (domain 144) equal to the composed run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const SMALL: &str = include_str!("../../../tests/fixtures/small.yaml");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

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

fn furuta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_furuta"))
        .args(args)
        .env("ROS_DOMAIN_ID", "144")
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn shipped_launch_files_check_and_bad_ones_start_nothing() {
    let sim = root().join("launch_scripts/sim.launch.xml");
    let train = root().join("launch_scripts/train.launch.xml");
    let out = dir("check");
    assert!(furuta(&["launch", sim.to_str().unwrap(), "--check"]).status.success());
    let o = furuta(&["launch", train.to_str().unwrap(), &format!("out:={}", out.display()), "--check"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.exists(), "--check created the run directory");

    let broken = dir("broken").with_extension("launch.xml");
    let text = std::fs::read_to_string(&sim).unwrap();
    let cases: Vec<(String, Vec<String>, &str)> = vec![
        (text.replace("<node pkg", "<node colour=\"red\" pkg"), vec![], "no attribute `colour`"),
        (text.clone(), vec!["robustness:=sideways".into()], "unknown variant `sideways`"),
        (text.clone(), vec!["profil:=twin".into()], "argument `profil` is not declared"),
        (text.replace("config/plant.yaml", "config/plant_typo.yaml"), vec![], "plant_typo.yaml` does not exist"),
        (text.replace("</launch>", ""), vec![], "not valid XML"),
    ];
    for (content, args, needle) in cases {
        std::fs::write(&broken, content.replace("$(dirname)/../config", &root().join("config").display().to_string())).unwrap();
        let mut argv = vec!["launch".to_string(), broken.display().to_string()];
        argv.extend(args);
        let argv: Vec<&str> = argv.iter().map(String::as_str).collect();
        let o = furuta(&argv);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{needle}: {err}");
        assert!(err.contains(needle), "expected `{needle}` in {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
        assert!(!err.contains("[plant]"), "a node was started: {err}");
    }
}

#[test]
fn a_launched_training_equals_the_composed_one_and_reports() {
    let params = dir("small").with_extension("yaml");
    std::fs::write(&params, SMALL).unwrap();
    let composed = dir("composed");
    let o = furuta(&["train", "--quiet", "--iterations", "2", "--config", params.to_str().unwrap(), "--out", composed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));

    let launched = dir("launched");
    let train = root().join("launch_scripts/train.launch.xml");
    let o = furuta(&[
        "launch",
        train.to_str().unwrap(),
        &format!("out:={}", launched.display()),
        "iterations:=2",
        &format!("params_file:={}", params.display()),
    ]);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    for node in ["plant", "controller", "evaluator", "recorder", "optimizer"] {
        assert!(log.contains(&format!("[{node}] furuta node {node}: stopped")), "{node} did not stop through on_shutdown:\n{log}");
    }
    let o = furuta(&["report", launched.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let observations = |run: &Path| {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("checkpoint.json")).unwrap()).unwrap();
        v["observations"].clone()
    };
    assert_eq!(observations(&launched), observations(&composed));
    for file in ["pareto_front.csv", "pareto_front.json", "pareto_front.svg", "summary.md"] {
        assert!(launched.join(file).is_file(), "{file}");
    }
    // The recorder, stopped by SIGINT from the launcher, finished its bag: the independent readers
    // accept it.
    let python = std::env::var("FURUTA_PYTHON").expect("FURUTA_PYTHON is not set: run the README's test command (tests/run.sh)");
    let status = Command::new(python)
        .arg(root().join("tests/python/validate_bag.py"))
        .arg(launched.join("bag"))
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success(), "validate_bag.py rejected the launched run's bag");
}
