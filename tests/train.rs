//! The training run end to end (composed graph, small budget): the run directory, the bag read
//! back by our reader and by the independent Python readers, and resume = uninterrupted run.

use std::path::{Path, PathBuf};
use std::process::Command;

use furuta_graph::report::write_run_dir;
use furuta_graph::{Configs, TrainMethod, TrainOptions, TrainResult, train};
use furuta_msgs::{EpisodeRequest, EpisodeResult, Evaluation, RosMessage};

/// Few, short episodes and a small optimiser budget, so a run takes about a second.
const SMALL: &str = include_str!("fixtures/small.yaml");

fn small_configs() -> Configs {
    let mut params = Configs::default_params();
    params.add_yaml(SMALL, "small test parameters").unwrap();
    Configs::from_params(params).unwrap()
}

thread_local! {
    /// This test's scratch root (libtest runs each test on its own thread): removed with the thread,
    /// pass or fail, so the tests leave nothing in the temp directory.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = ROOT.with(|r| r.path().join(name));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run(out: &Path, iterations: usize, resume: bool, method: TrainMethod) -> TrainResult {
    run_recording(out, iterations, resume, method, furuta_graph::Record::All)
}

fn run_recording(out: &Path, iterations: usize, resume: bool, method: TrainMethod, record: furuta_graph::Record) -> TrainResult {
    train(
        &small_configs(),
        TrainOptions {
            iterations: Some(iterations),
            seed: Some(5),
            resume,
            joint_state_every: 50,
            record,
            ..TrainOptions::new(method, out)
        },
    )
    .unwrap()
}

#[test]
fn a_run_writes_its_directory_and_a_bag_that_holds_every_evaluation() {
    let out = temp_dir("full");
    // Scalar BO runs only the performance episodes: a small bag the Python readers decode quickly.
    let result = run(&out, 3, false, TrainMethod::ScalarBo);
    let files = write_run_dir(&out, &result).unwrap();
    let observations = &result.checkpoint.observations;
    assert_eq!(observations.len(), 6);
    for path in [&files.observations_csv, &files.front_csv, &files.front_json, &files.plot_svg, &files.summary_md] {
        assert!(std::fs::metadata(path).unwrap().len() > 100, "{} is (nearly) empty", path.display());
    }
    assert_eq!(std::fs::read_to_string(&files.observations_csv).unwrap().lines().count(), 7);
    // The run's parameters.yaml gives back exactly the configs it ran with.
    let recorded = Configs::load(&[&out.join(furuta_graph::train::PARAMETERS_FILE)]).unwrap();
    let mut expected = small_configs();
    expected.evaluator.seed = 5;
    assert_eq!((recorded.plant, recorded.controller, recorded.evaluator), (expected.plant, expected.controller, expected.evaluator));
    assert_eq!(furuta_graph::train::optimizer_config(&Configs::load(&[&out.join("parameters.yaml")]).unwrap()).unwrap().seed, 5);
    assert!(std::fs::read_to_string(&files.summary_md).unwrap().contains("## Elbow controller"));
    let svg = std::fs::read_to_string(&files.plot_svg).unwrap();
    assert_eq!(
        svg.matches("<circle").count(),
        observations.len() + 4 + usize::from(result.front.elbow_candidate_id != u32::MAX),
        "one dot per observation, the legend and the elbow ring"
    );

    // The bag, read back: every evaluation the optimiser saw, and every episode it cost.
    let bag = furuta_recorder::BagReader::open(&result.bag_dir).unwrap();
    let mut evaluations = Vec::new();
    let mut requests = 0u32;
    let mut samples = 0u64;
    for message in bag.messages().unwrap() {
        let message = message.unwrap();
        match message.channel.topic.as_str() {
            "/evaluator/evaluation" => evaluations.push(Evaluation::from_cdr(&message.data).unwrap()),
            "/episode/request" => {
                EpisodeRequest::from_cdr(&message.data).unwrap();
                requests += 1;
            }
            "/episode/result" => samples += u64::from(EpisodeResult::from_cdr(&message.data).unwrap().steps),
            _ => {}
        }
    }
    // Rig time: every episode's steps as the bag's results give them, no resets in lockstep; the
    // composed evaluator is the one rig.
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&files.summary_json).unwrap()).unwrap();
    let ts = 1.0 / small_configs().evaluator.sample_rate_hz;
    let close = |key: &str, expected: f64| {
        let got = summary[key].as_f64().unwrap_or_else(|| panic!("{key} in {summary}"));
        assert!((got - expected).abs() < 1e-6, "{key}: {got} against {expected}");
    };
    close("episode_s", samples as f64 * ts);
    close("reset_s", 0.0);
    close("rig_s", samples as f64 * ts);
    assert!(summary["wall_s"].as_f64().unwrap() > 0.0);
    assert_eq!(summary["evaluations"], 6);
    let rigs = summary["rigs"].as_array().unwrap();
    assert_eq!((rigs.len(), rigs[0]["rig"].as_str(), rigs[0]["evaluations"].as_u64()), (1, Some("evaluator"), Some(6)), "{summary}");
    assert_eq!(evaluations.len(), observations.len());
    for (e, o) in evaluations.iter().zip(observations) {
        assert_eq!(
            (e.candidate_id, e.gains, e.performance, e.robustness),
            (o.candidate_id, o.gains, o.evaluation.performance, o.evaluation.robustness)
        );
    }
    assert_eq!(requests, observations.iter().map(|o| o.evaluation.episodes).sum::<u32>());

    // The independent readers (mcap-ros2-support, rosbags, pymcap-cli doctor) on the directory.
    let python = std::env::var("FURUTA_PYTHON").expect("FURUTA_PYTHON is not set: run the README's test command (tests/run.sh)");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/validate_bag.py");
    let status = Command::new(python).arg(&script).arg(&result.bag_dir).status().unwrap();
    assert!(status.success(), "validate_bag.py rejected {}", result.bag_dir.display());
}

/// The robot model as viewers get it from a bag: the recorded URDF parsed by urdf_parser_py and
/// checked against the plant's parameters, every recorded `/tf` against that URDF's forward
/// kinematics at the joint state of the same stamp (tests/python/check_robot.py).
#[test]
fn the_bag_shows_the_pendulum_as_its_urdf_and_joint_states_say() {
    let out = temp_dir("robot");
    let result = train(
        &small_configs(),
        TrainOptions { iterations: Some(1), seed: Some(5), joint_state_every: 10, ..TrainOptions::new(TrainMethod::ScalarBo, &out) },
    )
    .unwrap();
    let model = small_configs().plant.model;
    let python = std::env::var("FURUTA_PYTHON").expect("FURUTA_PYTHON is not set: run the README's test command (tests/run.sh)");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/check_robot.py");
    let output = Command::new(python)
        .arg(&script)
        .arg(&result.bag_dir)
        .args(["--lr", &model.lr.to_string(), "--lp", &model.lp.to_string(), "--mr", &model.mr.to_string()])
        .args(["--mp", &model.mp.to_string(), "--jr", &model.jr().to_string(), "--jp", &model.jp().to_string()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "check_robot.py failed:\n{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(stdout.matches("PASS").count(), 2, "{stdout}");
    println!("{stdout}");
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    for method in [TrainMethod::MoboGm, TrainMethod::MoboDm] {
        let straight = run(&temp_dir(&format!("straight-{}", method.name())), 4, false, method);
        let out = temp_dir(&format!("resumed-{}", method.name()));
        let first = run(&out, 1, false, method);
        assert_eq!(first.checkpoint.observations.len(), 4);
        let resumed = run(&out, 4, true, method);
        assert_eq!(resumed.checkpoint.observations, straight.checkpoint.observations, "{}", method.name());
        assert_eq!(resumed.checkpoint.optimizer, straight.checkpoint.optimizer, "{}", method.name());
        assert!(resumed.bag_dir.ends_with("bag_resume_1"), "the first bag is left as it was");
        // Resuming into a run that is not there, or starting over one that is, is refused.
        let err = train(&small_configs(), TrainOptions { resume: false, ..options(&out, method) }).unwrap_err().to_string();
        assert!(err.contains("already holds a run"), "{err}");
    }
}

fn options(out: &Path, method: TrainMethod) -> TrainOptions {
    TrainOptions { iterations: Some(1), seed: Some(5), ..TrainOptions::new(method, out) }
}

/// Every message of a bag as (topic, log time, CDR bytes), in file order.
fn bag_messages(dir: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bag = furuta_recorder::BagReader::open(dir).unwrap();
    bag.messages().unwrap().map(|m| m.unwrap()).map(|m| (m.channel.topic.clone(), m.log_time, m.data)).collect()
}

#[test]
fn a_run_recorded_without_its_streams_regenerates_them_bit_for_bit() {
    use furuta_graph::Record;
    const STREAMS: [&str; 5] = ["/qube/state", "/qube/command", "/qube/joint_states", "/tf", "/clock"];
    let full = run_recording(&temp_dir("record-all"), 2, false, TrainMethod::MoboDm, Record::All);
    let events_dir = temp_dir("record-events");
    let events = run_recording(&events_dir, 2, false, TrainMethod::MoboDm, Record::Events);
    assert_eq!(events.checkpoint, full.checkpoint, "what is recorded must not change the run");
    let all = bag_messages(&full.bag_dir);
    let kept = bag_messages(&events.bag_dir);
    assert!(all.iter().filter(|m| STREAMS.contains(&m.0.as_str())).count() > 10_000);
    assert!(kept.iter().all(|m| !STREAMS.contains(&m.0.as_str())), "the events bag holds a 500 Hz stream");
    let full_events: Vec<_> = all.iter().filter(|m| !STREAMS.contains(&m.0.as_str())).cloned().collect();
    assert_eq!(kept, full_events, "the events bag is the full bag without its streams");
    // Regenerate: a new run from nothing but the events run's own parameters.yaml and seed, recording
    // everything, gives the full recording again, byte for byte.
    let mut params = Configs::default_params();
    params.add_file(&events_dir.join(furuta_graph::train::PARAMETERS_FILE)).unwrap();
    let configs = Configs::from_params(params).unwrap();
    let regenerated = train(
        &configs,
        TrainOptions {
            record: Record::All,
            joint_state_every: 50,
            iterations: Some(2),
            seed: None, // the parameters' own
            out: temp_dir("record-regenerated"),
            ..options(&events_dir, TrainMethod::MoboDm)
        },
    )
    .unwrap();
    assert_eq!(bag_messages(&regenerated.bag_dir), all);
    for dir in ["record-all", "record-events", "record-regenerated"] {
        let _ = std::fs::remove_dir_all(temp_dir(dir));
    }
}

#[test]
fn a_training_over_the_spread_is_deterministic_and_each_candidates_plants_are_its_own() {
    use furuta_graph::Record;
    let spread_configs = || {
        let mut configs = small_configs();
        configs.plant.spread = "public".into();
        configs
    };
    let train_in = |name: &str, configs: &Configs| {
        let out = temp_dir(name);
        let result =
            train(configs, TrainOptions { record: Record::All, iterations: Some(2), ..options(&out, TrainMethod::MoboGm) }).unwrap();
        (result, out)
    };
    let (a, _) = train_in("spread-a", &spread_configs());
    let (b, _) = train_in("spread-b", &spread_configs());
    let recorded = bag_messages(&a.bag_dir);
    assert!(recorded.len() > 10_000, "only {} messages", recorded.len());
    assert_eq!(recorded, bag_messages(&b.bag_dir), "two trainings over the spread with one seed differ");
    assert_eq!(a.checkpoint, b.checkpoint);
    assert_eq!(a.spread_in_use(), Some("public"));
    // The spread is in effect: the nominal model alone gives other evaluations.
    let (nominal, _) = train_in("spread-none", &small_configs());
    assert_ne!(nominal.checkpoint.observations, a.checkpoint.observations);
    // A candidate's plants are keyed by (seed, candidate, episode) alone: each candidate evaluated
    // on its own, by a fresh direct runner, gives the training's objectives bit for bit.
    let mut configs = spread_configs();
    configs.evaluator.seed = 5;
    let runner = furuta_graph::DirectRunner::new(configs, "nominal").unwrap();
    for o in a.checkpoint.observations.iter().rev() {
        let report = runner.evaluate(o.candidate_id, o.gains, furuta_evaluator::RobustnessKind::Gain, "standard").unwrap();
        assert_eq!(report.performance.to_bits(), o.objectives[0].to_bits(), "candidate {}", o.candidate_id);
        assert_eq!(report.robustness.to_bits(), o.objectives[1].to_bits(), "candidate {}", o.candidate_id);
    }
    for dir in ["spread-a", "spread-b", "spread-none"] {
        let _ = std::fs::remove_dir_all(temp_dir(dir));
    }
}

fn rig_options(out: &Path, rigs: usize, iterations: usize) -> TrainOptions {
    TrainOptions {
        iterations: Some(iterations),
        seed: Some(5),
        joint_state_every: 50,
        rigs: furuta_graph::train::numbered_rigs(rigs),
        ..TrainOptions::new(TrainMethod::MoboGm, out)
    }
}

/// The evaluation of one candidate by the one-rig graph at the root, with the run's seed.
fn evaluated_alone(candidate_id: u32, gains: [f64; 4]) -> Evaluation {
    let mut configs = small_configs();
    configs.evaluator.seed = 5;
    let run = furuta_graph::evaluate_composed_from(
        candidate_id,
        &configs,
        "nominal",
        &[gains],
        furuta_evaluator::RobustnessKind::Gain,
        "standard",
        Vec::new(),
    )
    .unwrap();
    run.evaluations[0].clone()
}

/// Several rigs in lockstep: the same seed gives the same run bit for bit, bag included; each
/// candidate is observed once, and its evaluation is the one the one-rig graph gives it (a rig in
/// a namespace evaluates as the root rig does); the bag holds each rig's topics under its
/// namespace, and the bag reader pairs each rig's candidates with its evaluations.
#[test]
fn several_composed_rigs_are_deterministic_and_evaluate_as_one_rig_does() {
    let a = train(&small_configs(), rig_options(&temp_dir("rigs-a"), 3, 4)).unwrap();
    let b = train(&small_configs(), rig_options(&temp_dir("rigs-b"), 3, 4)).unwrap();
    assert_eq!(a.checkpoint, b.checkpoint);
    let messages = bag_messages(&a.bag_dir);
    assert_eq!(messages, bag_messages(&b.bag_dir), "the two bags differ");
    let observations = &a.checkpoint.observations;
    let mut ids: Vec<u32> = observations.iter().map(|o| o.candidate_id).collect();
    ids.sort();
    assert_eq!(ids, (0..7).collect::<Vec<u32>>(), "each candidate observed once");
    assert!(a.checkpoint.pending.is_empty());
    let (_, per_rig) = a.checkpoint.rig_time();
    let mut rigs: Vec<&str> = per_rig.iter().map(|r| r.rig.as_str()).collect();
    rigs.sort();
    assert_eq!(rigs, ["/rig1/evaluator", "/rig2/evaluator", "/rig3/evaluator"]);
    for o in observations {
        let alone = evaluated_alone(o.candidate_id, o.gains);
        assert_eq!(
            Evaluation { rig: String::new(), ..o.evaluation.clone() },
            Evaluation { rig: String::new(), ..alone },
            "{}",
            o.candidate_id
        );
    }
    for rig in ["/rig1", "/rig2", "/rig3"] {
        for topic in ["/qube/state", "/optimizer/candidate", "/evaluator/evaluation", "/episode/request"] {
            assert!(messages.iter().any(|m| m.0 == format!("{rig}{topic}")), "no {rig}{topic} in the bag");
        }
    }
    assert!(!messages.iter().any(|m| m.0 == "/qube/state"), "a rig's stream at the root");
    let recorded = furuta_graph::from_bag::RecordedRun::load(&a.bag_dir).unwrap();
    let from_bag = recorded.checkpoint().unwrap();
    assert_eq!(from_bag.observations, a.checkpoint.observations, "the bag's evaluations, paired per rig");
    let refused = furuta_graph::from_bag::rejudge(&a.bag_dir, None).err().unwrap().to_string();
    assert!(refused.contains("a training on 3 rigs (/rig1, /rig2, /rig3)"), "{refused}");
}

/// A run stopped while candidates are out (as by a kill) keeps them in its checkpoint; resumed, it
/// sends them again first: every candidate is observed once, those that were out with the gains
/// they were sent with and the evaluation they would have had.
#[test]
fn a_run_stopped_with_candidates_out_sends_them_again_on_resume() {
    use furuta_runtime::ComposedExecutor;
    let out = temp_dir("rigs-stopped");
    let options = rig_options(&out, 2, 4);
    let mut training =
        furuta_graph::train::Training::prepare(&small_configs(), TrainOptions { record: furuta_graph::Record::None, ..options }).unwrap();
    let mut exec = ComposedExecutor::new();
    exec.add(training.optimizer_node(), &Default::default()).unwrap();
    for namespace in training.rig_namespaces().to_vec() {
        for (node, remap) in training.rig_nodes(&namespace).unwrap() {
            exec.add(node, &remap).unwrap();
        }
    }
    assert!(training.recorder_node(&exec.topics()).unwrap().is_none());
    // Stopped mid-run once two evaluations are in (as by a kill: nodes and all dropped without a
    // shut-down).
    while furuta_graph::train::read_checkpoint(&out).unwrap().is_none_or(|c| c.observations.len() < 2) {
        exec.run(Some(5_000));
    }
    drop(exec);
    drop(training);
    let stopped = furuta_graph::train::load_checkpoint(&out).unwrap();
    let observed = stopped.observations.len();
    assert!((1..7).contains(&observed), "{observed} observations when stopped");
    assert_eq!(stopped.pending.len(), 2, "both rigs were evaluating");
    let resumed = train(&small_configs(), TrainOptions { resume: true, ..rig_options(&out, 2, 4) }).unwrap();
    let mut ids: Vec<u32> = resumed.checkpoint.observations.iter().map(|o| o.candidate_id).collect();
    ids.sort();
    assert_eq!(ids, (0..7).collect::<Vec<u32>>(), "no evaluation lost or repeated");
    assert_eq!(resumed.checkpoint.observations[..observed], stopped.observations[..], "what was observed is kept");
    for pending in &stopped.pending {
        let o = resumed.checkpoint.observations.iter().find(|o| o.candidate_id == pending.candidate.candidate_id).unwrap();
        assert_eq!(o.gains, pending.candidate.gains, "candidate {} was sent again as it was", o.candidate_id);
        let alone = evaluated_alone(o.candidate_id, o.gains);
        assert_eq!(Evaluation { rig: String::new(), ..o.evaluation.clone() }, Evaluation { rig: String::new(), ..alone });
    }
}
