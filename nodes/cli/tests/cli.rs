//! The `furuta` command line as a user meets it: outputs, JSON keys, CSV, and one clear line with
//! exit code 2 for bad input.

use std::process::{Command, Output};

fn furuta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_furuta")).args(args).output().expect("furuta runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

thread_local! {
    /// This test's scratch root (libtest runs each test on its own thread): removed with the thread,
    /// pass or fail, so the tests leave nothing in the temp directory.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

fn temp(name: &str) -> std::path::PathBuf {
    ROOT.with(|r| r.path().join(name))
}

#[test]
fn every_command_has_help() {
    let commands: Vec<Vec<&str>> = vec![
        vec![],
        vec!["lqr"],
        vec!["evaluate"],
        vec!["margins"],
        vec!["episode"],
        vec!["scenarios"],
        vec!["train"],
        vec!["report"],
        vec!["node"],
        vec!["launch"],
        vec!["bag", "info"],
        vec!["bag", "recover"],
        vec!["bag", "rejudge"],
        vec!["bag", "export"],
        vec!["bench", "bag"],
        vec!["bench", "sim"],
        vec!["bench", "dds"],
        vec!["bench", "realtime"],
        vec!["bench", "mobo"],
        vec!["bench", "viewer"],
    ];
    for cmd in commands {
        let mut args = cmd.clone();
        args.push("--help");
        let o = furuta(&args);
        assert!(o.status.success(), "{cmd:?} --help failed");
        assert!(stdout(&o).contains("Usage"), "{cmd:?}");
    }
}

#[test]
fn lqr_prints_gains_that_balance() {
    let o = furuta(&["lqr", "--discrete", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let theta: Vec<f64> = serde_json::from_value(v["theta"].clone()).unwrap();
    // Upright balance needs u to push the arm under the falling pendulum: θ_β < 0 with V > 0 ⇒ α̈ > 0
    // (DESIGN §4 signs), and a positive arm gain to bring the arm back.
    assert_eq!(theta.len(), 4);
    assert!(theta[1] < -5.0 && theta[0] > 0.0, "{theta:?}");
}

#[test]
fn evaluate_json_has_the_documented_keys() {
    let o = furuta(&["evaluate", "--gains", "lqr", "--json", "--seed", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    for key in ["performance_raw", "performance", "robustness_raw", "robustness", "robustness_kind", "episodes", "stable_nominal"] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["robustness_kind"], "gain");
    assert_eq!(v["stable_nominal"], true);
    let p = v["performance"].as_f64().unwrap();
    assert!((0.5..=1.0).contains(&p), "LQR performance {p}");
}

#[test]
fn episode_writes_a_trajectory() {
    let csv = temp("ep.csv");
    let o = furuta(&["episode", "--gains", "lqr", "--kappa", "0.8", "--delay", "3", "--csv", csv.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,alpha_true,beta_true,alpha_dot_true,beta_dot_true,alpha_measured,beta_measured,alpha_dot_estimated,beta_dot_estimated,u"
    );
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 2501);
    let res = 2.0 * std::f64::consts::PI / 2048.0;
    for r in &rows {
        // Measured angles are whole encoder counts, within half a count of the truth (nominal plant).
        assert!((r[5] / res - (r[5] / res).round()).abs() < 1e-6 && (r[5] - r[1]).abs() <= res / 2.0 + 1e-12);
        assert!(r[9].abs() <= 10.0);
    }
}

/// `train --viewer PORT` with the port taken: exit 2, one line naming the port, no run started.
#[test]
fn train_viewer_on_a_port_in_use_is_exit_2() {
    let port = 18763;
    let _taken = std::net::TcpListener::bind(("127.0.0.1", port)).unwrap();
    let out = temp("viewer-run");
    let o = furuta(&["train", "--iterations", "0", "--quiet", "--out", out.to_str().unwrap(), "--viewer", &port.to_string()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("port {port}")), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!out.join("checkpoint.json").exists() && stdout(&o).is_empty());
}

#[test]
fn bad_input_gets_one_line_and_exit_code_2() {
    let bad_yaml = temp("bad.yaml");
    std::fs::write(&bad_yaml, "plant:\n  ros__parameters:\n    model:\n      rn: 8.4\n").unwrap();
    let broken_yaml = temp("broken.yaml");
    std::fs::write(&broken_yaml, "plant: [1, 2\n").unwrap();
    let stall_run = temp("stall-run");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["train", "--rig-stall-timeout", "0", "--out", stall_run.to_str().unwrap()], "--rig-stall-timeout 0: a number of seconds > 0"),
        (vec!["evaluate", "--gains", "1,2,3"], "4 numbers"),
        (vec!["evaluate", "--gains", "1,x,3,4"], "`x` is not a number"),
        (vec!["evaluate", "--gains", "1,NaN,3,4"], "not finite"),
        (vec!["evaluate", "--gains", "lqr", "--scenario", "moon"], "unknown scenario `moon`"),
        (vec!["evaluate", "--gains", "lqr", "--config", bad_yaml.to_str().unwrap()], "unknown field `rn`"),
        (vec!["evaluate", "--gains", "lqr", "--config", broken_yaml.to_str().unwrap()], "not a valid YAML"),
        (vec!["evaluate", "--gains", "lqr", "--config", "/nonexistent/f.yaml"], "cannot read parameter file"),
        (vec!["episode", "--gains", "lqr", "--delay", "999", "--csv", "/tmp/x.csv"], "delay"),
        (vec!["evaluate", "--gains", "lqr", "--robustness", "sideways"], "invalid value"),
        (
            vec!["experiment", "sim2real", "--plant", "qube", "--out", stall_run.to_str().unwrap()],
            "only the hardware experiment runs on the Qube",
        ),
        (vec!["experiment", "hardware", "--rigs", "2", "--out", stall_run.to_str().unwrap()], "--rigs is for --plant qube"),
    ];
    for (args, needle) in cases {
        let o = furuta(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: expected `{needle}` in {err}");
        assert!(stdout(&o).is_empty(), "{args:?} printed results");
        if !err.starts_with("error: invalid value") {
            assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: not one line: {err}");
        }
    }
}

#[test]
fn bag_commands_work_from_a_bag_and_name_bad_input() {
    let small = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/small.yaml");
    let run = temp("bagrun");
    let run_s = run.display().to_string();
    let o = furuta(&[
        "train",
        "--method",
        "scalar-bo",
        "--iterations",
        "1",
        "--quiet",
        "--config",
        small,
        "--out",
        &run_s,
        "--max-bag-duration",
        "5",
        "--exclude",
        "/qube/joint_states",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bag = run.join("bag").display().to_string();
    let info = stdout(&furuta(&["bag", "info", &bag]));
    assert!(info.contains("bag_1.mcap") && !info.contains("/qube/joint_states") && info.contains("zstd"), "{info}");
    let o = furuta(&["bag", "rejudge", &bag]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("reproduced exactly"), "{}", stdout(&o));
    let o = furuta(&["report", &bag]);
    assert!(o.status.success() && run.join("bag-report").join("pareto_front.csv").is_file(), "{}", stderr(&o));
    let csv = temp("bagcsv").display().to_string();
    let o = furuta(&["bag", "export", &bag, "--csv", &csv]);
    assert!(o.status.success() && stdout(&o).contains("episodes written"), "{}", stderr(&o));
    // Bad input: one line, exit code 2.
    let nothing = temp("no-such-bag").display().to_string();
    let seed = temp("seed.yaml");
    std::fs::write(&seed, "evaluator:\n  ros__parameters:\n    seed: 99\n").unwrap();
    let seed = seed.display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["bag", "rejudge", &nothing], "no-such-bag"),
        (vec!["bag", "rejudge", &bag, "--config", &seed], "evaluator.seed"),
        (vec!["bag", "export", &nothing, "--csv", &csv], "no-such-bag"),
        (vec!["bag", "recover", &bag, "-o", &run_s], "already exists"),
        (vec!["report", &nothing], "no-such-bag"),
        (vec!["train", "--out", &nothing, "--regex", "(unclosed"], "(unclosed"),
        (vec!["train", "--resume-from-bag", &nothing], "no-such-bag"),
        (vec!["bag", "play", &nothing], "no-such-bag"),
        (vec!["bag", "play", &bag, "--rate", "0"], "--rate 0"),
        (vec!["bag", "play", &bag, "--rate", "NaN"], "--rate NaN"),
        (vec!["bag", "play", &bag, "--clock=-5"], "--clock -5"),
        (vec!["bag", "play", &bag, "--remap", "qube/state"], "--remap qube/state"),
        (vec!["bag", "play", &bag, "--start-offset=-1"], "--start-offset -1"),
        (vec!["bag", "play", &bag, "-x", "(unclosed"], "(unclosed"),
    ];
    for (args, needle) in cases {
        let o = furuta(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle) && err.trim().lines().count() == 1, "{args:?}: {err}");
    }
}

/// Enforced DDS security without its files is refused before anything starts, in one line with
/// exit 2: no keystore (nothing at all is written), or a keystore without a process's enclave (no
/// node process is started; the error names the enclave and the command that makes it).
#[test]
fn enforced_ros_security_without_a_keystore_or_an_enclave_is_one_line_before_anything_starts() {
    let out = temp("secured-run");
    let keystore = temp("ks");
    let run = |args: &[&str], keystore: Option<&std::path::Path>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_furuta"));
        c.args(args)
            .env("ROS_SECURITY_ENABLE", "true")
            .env("ROS_SECURITY_STRATEGY", "Enforce")
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
        match keystore {
            Some(k) => c.env("ROS_SECURITY_KEYSTORE", k),
            None => c.env_remove("ROS_SECURITY_KEYSTORE"),
        };
        c.output().unwrap()
    };
    let train = ["train", "--distributed", "--iterations", "1", "--domain-id", "137", "--out", out.to_str().unwrap()];
    for args in [&["node", "plant"][..], &train] {
        let o = run(args, None);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains("Enforce") && err.contains("ROS_SECURITY_KEYSTORE is not set"), "{args:?}: {err}");
    }
    assert!(!out.exists(), "the refused training wrote {}", out.display());

    let made = furuta(&["security", "create-keystore", keystore.to_str().unwrap(), "--domain-id", "137"]);
    assert!(made.status.success(), "{}", stderr(&made));
    let made = furuta(&["security", "create-enclave", keystore.to_str().unwrap(), "/optimizer_recorder", "--domain-id", "137"]);
    assert!(made.status.success(), "{}", stderr(&made));
    let o = run(&train, Some(&keystore));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no enclave /plant") && err.contains("furuta security create-enclave"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let o = run(&["node", "controller", "--ros-args", "--enclave", "/nowhere"], Some(&keystore));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no enclave /nowhere"), "{}", stderr(&o));
}

/// `furuta security create-enclave` grants a process the topics of the node kinds its name says,
/// and refuses a name that says none, naming the kinds and `--allow-all`.
#[test]
fn an_enclave_is_granted_by_its_node_kinds_or_refused_by_name() {
    let keystore = temp("ks");
    assert!(furuta(&["security", "create-keystore", keystore.to_str().unwrap()]).status.success());
    let o = furuta(&["security", "create-enclave", keystore.to_str().unwrap(), "/rig1/plant_evaluator", "/lab/qube_bridge"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`qube_bridge` names no node kind") && stderr(&o).contains("--allow-all"), "{}", stderr(&o));
    let xml = std::fs::read_to_string(keystore.join("enclaves/rig1/plant_evaluator/permissions.xml")).unwrap();
    let (publishes, subscribes) = xml.split_once("<subscribe>").unwrap();
    for t in ["rt/rig1/qube/state", "rt/rig1/evaluator/evaluation", "rt/rig1/episode/request"] {
        assert!(publishes.contains(&format!("<topic>{t}</topic>")), "{t}: {xml}");
    }
    assert!(subscribes.contains("<topic>rt/rig1/optimizer/candidate</topic>") && !publishes.contains("optimizer/candidate"), "{xml}");
    assert!(!xml.contains("rt/rig2/") && !xml.contains("<topic>rt/*</topic>"), "{xml}");
}

/// Where a secured stream would stall (two subscribers of the 500 Hz loop in one process), the
/// command refuses in one line instead (exit 2), before anything starts.
#[test]
fn a_secured_process_with_two_loop_subscribers_is_refused_before_it_starts() {
    let out = temp("viewed");
    let runs: [Vec<&str>; 2] = [
        vec!["train", "--distributed", "--iterations", "1", "--domain-id", "147", "--viewer", "18765", "--out", out.to_str().unwrap()],
        vec!["node", "recorder+viewer", "--ros-args", "-p", "bag:=/nonexistent/bag"],
    ];
    for args in runs {
        let o = Command::new(env!("CARGO_BIN_EXE_furuta"))
            .args(&args)
            .env("ROS_SECURITY_ENABLE", "true")
            .env("ROS_SECURITY_KEYSTORE", temp("no_keystore"))
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .output()
            .unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("two subscribers of the 500 Hz loop") && err.lines().filter(|l| l.starts_with("error")).count() == 1,
            "{args:?}: {err}"
        );
    }
    assert!(!out.exists());
}
