//! `furuta experiment` through the binary, on a small budget: an experiment killed mid-way resumes
//! without repeating a finished run and ends with the uninterrupted experiment's table; the table
//! is the hand-computed mean of the per-run files; each run's test is what `furuta scenarios` gives
//! for its controller; the hardware experiment trains on the twin with Table II's scenarios.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const SMALL: &str = include_str!("../../../tests/fixtures/small.yaml");

/// A temporary directory, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("furuta-experiment-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn furuta() -> Command {
    Command::new(env!("CARGO_BIN_EXE_furuta"))
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn experiment_args(kind: &str, config: &Path, out: &Path, jobs: u32) -> Vec<String> {
    [
        "experiment",
        kind,
        "--methods",
        "scalar-bo,mobo-gm-dm",
        "--seeds",
        "2",
        "--iterations",
        "3",
        "--jobs",
        &jobs.to_string(),
        "--config",
        &config.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .map(String::from)
    .to_vec()
}

fn small_config(tmp: &TempDir) -> PathBuf {
    let config = tmp.0.join("small.yaml");
    std::fs::write(&config, SMALL).unwrap();
    config
}

#[test]
fn a_killed_experiment_resumes_to_the_uninterrupted_table_without_repeating_a_run() {
    let tmp = TempDir::new("resume");
    let config = small_config(&tmp);
    let straight = tmp.0.join("straight");
    let status = furuta().args(experiment_args("sim2real", &config, &straight, 2)).stdout(Stdio::null()).status().unwrap();
    assert!(status.success());

    // One run at a time; kill the experiment once its first run is finished and the second has begun.
    let killed = tmp.0.join("killed");
    let mut child =
        furuta().args(experiment_args("sim2real", &config, &killed, 1)).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let first_test = killed.join("runs/scalar-bo-seed0/test.json");
    let second_checkpoint = killed.join("runs/scalar-bo-seed1/checkpoint.json");
    let started = Instant::now();
    while !(first_test.exists() && second_checkpoint.exists()) {
        assert!(started.elapsed() < Duration::from_secs(120), "the experiment made no progress");
        assert!(child.try_wait().unwrap().is_none(), "the experiment ended before it could be killed");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let first_written = std::fs::metadata(&first_test).unwrap().modified().unwrap();
    assert!(!killed.join("runs/mobo-gm-dm-seed1/test.json").exists(), "killed too late to test anything");

    let output = furuta().args(["experiment", "sim2real", "--resume"]).arg(&killed).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let log = String::from_utf8_lossy(&output.stderr);
    assert!(log.contains("scalar-bo seed 0: finished earlier"), "{log}");
    assert_eq!(std::fs::metadata(&first_test).unwrap().modified().unwrap(), first_written, "a finished run was repeated");
    assert_eq!(json(&killed.join("table.json")), json(&straight.join("table.json")));

    // Starting over an experiment, or resuming one of another kind, is refused with exit code 2.
    let again = furuta().args(experiment_args("sim2real", &config, &killed, 1)).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds an experiment"));
    let wrong = furuta().args(["experiment", "hardware", "--resume"]).arg(&killed).output().unwrap();
    assert_eq!(wrong.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("sim2real"));
    for f in ["summary.md", "table.md", "table.csv", "fronts-mobo-gm-dm.svg", "fronts-mobo-gm-dm.png"] {
        assert!(std::fs::metadata(straight.join(f)).unwrap().len() > 200, "{f} is (nearly) empty");
    }
    let png = std::fs::read(straight.join("fronts-mobo-gm-dm.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    table_is_the_mean_of_the_per_run_files(&straight);
    each_test_is_what_furuta_scenarios_gives(&straight);
    a_retest_picks_by_its_rule_and_tests_on_the_variant(&straight, &tmp.0.join("retest"));
}

/// `experiment retest --rule best-performance --config <twin variant>`: the front point of best
/// performance (found here from pareto_front.json), tested as `furuta scenarios` does with the variant.
fn a_retest_picks_by_its_rule_and_tests_on_the_variant(dir: &Path, out: &Path) {
    let variant = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/ablations/twin_no_latency.yaml");
    let status = furuta()
        .args(["experiment", "retest", "--rule", "best-performance", "--config"])
        .arg(&variant)
        .arg(dir)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let run = dir.join("runs/mobo-gm-dm-seed0");
    let front = json(&run.join("pareto_front.json"));
    let best = front["front"]
        .as_array()
        .unwrap()
        .iter()
        .max_by(|a, b| a["objectives"][0].as_f64().unwrap().total_cmp(&b["objectives"][0].as_f64().unwrap()))
        .unwrap();
    let test = json(&out.join("runs/mobo-gm-dm-seed0/test.json"));
    assert_eq!(test["candidate_id"], best["candidate_id"]);
    assert_eq!(test["rule"], "best-performance");
    let gains: Vec<String> = test["gains"].as_array().unwrap().iter().map(|g| g.as_f64().unwrap().to_string()).collect();
    let output = furuta()
        .args(["scenarios", "--json", "--plant", "twin", "--seed", "0", "--config"])
        .arg(run.join("parameters.yaml"))
        .arg("--config")
        .arg(&variant)
        .arg(format!("--gains={}", gains.join(",")))
        .output()
        .unwrap();
    let all: Value = serde_json::from_slice(&output.stdout).unwrap();
    for x in test["scenarios"].as_array().unwrap() {
        assert_eq!(Some(x), all["scenarios"].as_array().unwrap().iter().find(|y| y["scenario"] == x["scenario"]));
    }
    assert!(out.join("table.md").is_file());
}

/// Per method and scenario: the failure rate and E[R] averaged over seeds, the failure time pooled
/// over every failed test run, recomputed here from the runs' test.json files.
fn table_is_the_mean_of_the_per_run_files(dir: &Path) {
    let table = json(&dir.join("table.json"));
    let rows = table["methods"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 4, "two methods × Table I's four scenarios");
    for row in rows {
        let (method, scenario) = (row["method"].as_str().unwrap(), row["scenario"].as_str().unwrap());
        let (mut rate, mut ret, mut failed, mut fail_time, mut seeds) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for seed in 0..2 {
            let test = json(&dir.join(format!("runs/{method}-seed{seed}/test.json")));
            let x = test["scenarios"].as_array().unwrap().iter().find(|x| x["scenario"] == scenario).unwrap().clone();
            let runs = x["runs"].as_f64().unwrap();
            let r = x["failure_rate"].as_f64().unwrap();
            rate += r;
            ret += x["expected_return"].as_f64().unwrap();
            failed += r * runs;
            fail_time += x["mean_failure_time"].as_f64().unwrap_or(0.0) * r * runs;
            seeds += 1.0;
        }
        let close = |a: &Value, b: f64| (a.as_f64().unwrap() - b).abs() < 1e-9;
        assert!(close(&row["failure_rate"], rate / seeds), "{method} {scenario}: {row}");
        assert!(close(&row["expected_return"], ret / seeds), "{method} {scenario}: {row}");
        if failed > 0.0 {
            assert!(close(&row["mean_failure_time"], fail_time / failed), "{method} {scenario}: {row}");
        } else {
            assert!(row["mean_failure_time"].is_null());
        }
        let markdown = std::fs::read_to_string(dir.join("table.md")).unwrap();
        assert!(markdown.contains(&format!("{:.0} %", 100.0 * rate / seeds)));
    }
}

/// A run's test equals `furuta scenarios` for its controller on the twin with the run's parameters.
fn each_test_is_what_furuta_scenarios_gives(dir: &Path) {
    let test = json(&dir.join("runs/mobo-gm-dm-seed1/test.json"));
    let gains: Vec<String> = test["gains"].as_array().unwrap().iter().map(|g| g.as_f64().unwrap().to_string()).collect();
    let output = furuta()
        .args(["scenarios", "--json", "--plant", "twin", "--seed", "1", "--config"])
        .arg(dir.join("runs/mobo-gm-dm-seed1/parameters.yaml"))
        .arg(format!("--gains={}", gains.join(",")))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let all: Value = serde_json::from_slice(&output.stdout).unwrap();
    for x in test["scenarios"].as_array().unwrap() {
        let y = all["scenarios"].as_array().unwrap().iter().find(|y| y["scenario"] == x["scenario"]).unwrap();
        assert_eq!(x, y, "scenario {}", x["scenario"]);
    }
}

#[test]
fn the_hardware_experiment_trains_on_the_twin_and_tests_table_two() {
    let tmp = TempDir::new("hardware");
    let config = small_config(&tmp);
    let out = tmp.0.join("hw");
    let mut args = experiment_args("hardware", &config, &out, 2);
    args.splice(2..4, ["--methods".to_string(), "mobo-gm".to_string()]);
    let output = furuta().args(&args).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let table = json(&out.join("table.json"));
    assert_eq!(table["scenarios"], serde_json::json!(["mass_5g", "mass_9g", "mass_10g_long", "mass_5g+motor_noise+encoder_noise"]));
    let front = json(&out.join("runs/mobo-gm-seed0/pareto_front.json"));
    assert_eq!(front["plant"], "twin");
    assert_eq!(json(&out.join("runs/mobo-gm-seed0/test.json"))["test_profile"], "twin");
}

#[test]
fn bad_experiment_arguments_are_named() {
    let tmp = TempDir::new("bad");
    let out = tmp.0.join("x");
    let cases: [(&[&str], &str); 4] = [
        (&["--methods", "mobo-xx"], "mobo-xx"),
        (&["--config", "/nonexistent/params.yaml"], "/nonexistent/params.yaml"),
        (&["--test-runs", "0"], "--test-runs"),
        (&["--spread", "pubilc"], "pubilc"),
    ];
    for (extra, named) in cases {
        let output = furuta().args(["experiment", "sim2real", "--out"]).arg(&out).args(extra).output().unwrap();
        assert_eq!(output.status.code(), Some(2), "{extra:?}");
        assert!(String::from_utf8_lossy(&output.stderr).contains(named), "{extra:?}: {}", String::from_utf8_lossy(&output.stderr));
    }
    // The hardware experiment trains on the hardware, which no spread changes.
    let output = furuta().args(["experiment", "hardware", "--spread", "public", "--out"]).arg(&out).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("no spread changes"), "{}", String::from_utf8_lossy(&output.stderr));
    let output = furuta().args(["experiment", "sim2real", "--resume"]).arg(tmp.0.join("nothing")).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("cannot resume"));
}

#[test]
fn a_spread_experiment_trains_over_the_spread_and_its_controllers_retest_in_table_two() {
    let tmp = TempDir::new("spread");
    let config = small_config(&tmp);
    let out = tmp.0.join("spread");
    let mut args = experiment_args("sim2real", &config, &out, 1);
    args.splice(2..6, ["--methods", "scalar-bo", "--seeds", "1", "--spread", "public"].map(String::from));
    let output = furuta().args(&args).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let run = out.join("runs/scalar-bo-seed0");
    assert_eq!(json(&run.join("pareto_front.json"))["spread"], "public");
    assert!(std::fs::read_to_string(run.join("parameters.yaml")).unwrap().contains("spread: public"));
    assert!(std::fs::read_to_string(out.join("summary.md")).unwrap().contains("drawn from spread `public`"));
    // The twin takes no spread: the run's test is `furuta scenarios` on the twin without one.
    let test = json(&run.join("test.json"));
    let gains: Vec<String> = test["gains"].as_array().unwrap().iter().map(|g| g.as_f64().unwrap().to_string()).collect();
    let scenarios = |spread: &str| {
        let output = furuta()
            .args(["scenarios", "--json", "--plant", "twin", "--seed", "0", "--spread", spread, "--config"])
            .arg(run.join("parameters.yaml"))
            .arg(format!("--gains={}", gains.join(",")))
            .output()
            .unwrap();
        (output.status.code(), serde_json::from_slice::<Value>(&output.stdout).ok(), String::from_utf8_lossy(&output.stderr).to_string())
    };
    let (code, all, stderr) = scenarios("none");
    assert_eq!(code, Some(0), "{stderr}");
    let all = all.unwrap();
    for x in test["scenarios"].as_array().unwrap() {
        assert_eq!(Some(x), all["scenarios"].as_array().unwrap().iter().find(|y| y["scenario"] == x["scenario"]));
    }
    // Asking for a spread on the twin is a mistake, named.
    let (code, _, stderr) = scenarios("public");
    assert_eq!(code, Some(2));
    assert!(stderr.contains("--plant twin"), "{stderr}");
    // The same controllers in Table II's scenarios.
    let retest = tmp.0.join("table-two");
    let output = furuta().args(["experiment", "retest", "--scenarios", "hardware"]).arg(&out).arg("--out").arg(&retest).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let table = json(&retest.join("table.json"));
    assert_eq!(table["scenarios"], serde_json::json!(["mass_5g", "mass_9g", "mass_10g_long", "mass_5g+motor_noise+encoder_noise"]));
    assert_eq!(json(&retest.join("runs/scalar-bo-seed0/test.json"))["candidate_id"], test["candidate_id"]);
}
