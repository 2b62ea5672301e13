//! A training from its bag alone: the re-judge reproduces every recorded result exactly (and a
//! tampered result is named), a re-judge under another config agrees with a judgement computed here
//! independently from the recorded streams, the report and the resume rebuild the optimiser's data
//! as the checkpoint holds it, and the export writes the recorded samples.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use furuta_evaluator::{AngleUnit, EvaluatorConfig};
use furuta_graph::from_bag::{RecordedRun, export_csv, rejudge};
use furuta_graph::{Configs, TrainMethod, TrainOptions, TrainResult, train};
use furuta_msgs::{EpisodeRequest, EpisodeResult, Message, QubeCommand, QubeState};
use furuta_recorder::{BagReader, BagWriter, WriterOptions, qos_from_yaml};

const SMALL: &str = include_str!("fixtures/small.yaml");

fn small_configs() -> Configs {
    let mut params = Configs::default_params();
    params.add_yaml(SMALL, "small test parameters").unwrap();
    Configs::from_params(params).unwrap()
}

fn options(out: &Path, iterations: usize, method: TrainMethod) -> TrainOptions {
    TrainOptions { iterations: Some(iterations), seed: Some(11), ..TrainOptions::new(method, out) }
}

fn run(out: &Path, iterations: usize) -> TrainResult {
    train(&small_configs(), options(out, iterations, TrainMethod::MoboGm)).unwrap()
}

/// Every recorded episode: its request, states and commands (recorded order) and result.
type Episodes = BTreeMap<u32, (EpisodeRequest, Vec<QubeState>, Vec<QubeCommand>, Option<EpisodeResult>)>;

fn episodes(bag: &Path) -> Episodes {
    let mut out: Episodes = BTreeMap::new();
    for m in BagReader::open(bag).unwrap().messages().unwrap() {
        let m = m.unwrap();
        match Message::from_cdr(&m.channel.type_name, &m.data).unwrap() {
            Message::EpisodeRequest(r) => {
                out.insert(r.episode_id, (r, Vec::new(), Vec::new(), None));
            }
            Message::QubeState(s) => out.get_mut(&s.episode_id).unwrap().1.push(s),
            Message::QubeCommand(c) => out.get_mut(&c.episode_id).unwrap().2.push(c),
            Message::EpisodeResult(r) => {
                let id = r.episode_id;
                out.get_mut(&id).unwrap().3 = Some(r);
            }
            _ => {}
        }
    }
    out
}

/// The judge's contract computed here from the samples alone (not through the evaluator's code):
/// returns (mean reward, stable).
fn judge_by_hand(cfg: &EvaluatorConfig, req: &EpisodeRequest, states: &[QubeState], commands: &[QubeCommand]) -> (f64, bool) {
    let unit = if cfg.angle_unit == AngleUnit::Deg { 180.0 / std::f64::consts::PI } else { 1.0 };
    let u: HashMap<u32, f64> = commands.iter().map(|c| (c.step, c.voltage)).collect();
    let n = (req.duration * cfg.sample_rate_hz).round() as u32;
    let window = n - (cfg.stability_window * cfg.sample_rate_hz).round() as u32;
    let (mut sum, mut count, mut in_box, mut done, mut failed) = (0.0, 0u32, true, false, false);
    for s in states {
        let v = match s.status {
            QubeState::STATUS_RUNNING => match u.get(&s.step) {
                Some(&v) => v,
                None => continue,
            },
            QubeState::STATUS_FAILED => {
                failed = true;
                0.0
            }
            _ => {
                done = s.status == QubeState::STATUS_DONE;
                break;
            }
        };
        let (a, b) = (s.alpha * unit, s.beta * unit);
        sum += -(cfg.reward_q[0] * a * a + cfg.reward_q[1] * b * b + cfg.reward_r * v * v);
        count += 1;
        if failed {
            break;
        }
        if s.step >= window && (s.alpha.abs() > cfg.stability_alpha_deg.to_radians() || s.beta.abs() > cfg.stability_beta_deg.to_radians())
        {
            in_box = false;
        }
    }
    (sum / count as f64, done && !failed && in_box)
}

#[test]
fn rejudge_with_the_recordings_config_reproduces_every_result_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let result = run(&tmp.path().join("run"), 2);
    let r = rejudge(&result.bag_dir, None).unwrap();
    assert!(r.own_config);
    assert_eq!(r.mismatches, Vec::<String>::new());
    let recorded = episodes(&result.bag_dir);
    assert_eq!(r.episodes.len(), recorded.len());
    assert!(r.episodes.iter().all(|j| j.recorded.as_ref() == Some(&j.result)));
    // Against the optimiser's own record of what it observed (checkpoint, not the bag).
    let observed: Vec<_> = result.checkpoint.observations.iter().map(|o| o.evaluation.clone()).collect();
    let rebuilt: Vec<_> = r.candidates.iter().map(|c| c.evaluation.clone().unwrap()).collect();
    assert_eq!(rebuilt, observed);
    assert!(observed.iter().any(|e| e.robustness > 0.0), "the margin search ran, not only performance episodes");

    // A bag with one result altered: the re-judge names that episode.
    let (victim, _) = recorded.iter().find(|(_, e)| e.3.as_ref().is_some_and(|r| r.stable)).unwrap();
    let tampered = tmp.path().join("tampered");
    let reader = BagReader::open(&result.bag_dir).unwrap();
    let mut w = BagWriter::create(&tampered, "bag", WriterOptions::default()).unwrap();
    for (name, map) in reader.metadata().unwrap().into_iter().filter(|(n, _)| n != "rosbag2") {
        w.write_metadata(&name, &map).unwrap();
    }
    let mut ids = HashMap::new();
    for m in reader.messages().unwrap() {
        let m = m.unwrap();
        let c = &m.channel;
        let id = *ids.entry(c.topic.clone()).or_insert_with(|| {
            w.add_channel(&c.topic, &c.type_name, &c.schema_text, &qos_from_yaml(&c.offered_qos_profiles).unwrap()).unwrap()
        });
        let mut data = m.data.clone();
        if let Message::EpisodeResult(mut e) = Message::from_cdr(&c.type_name, &data).unwrap()
            && e.episode_id == *victim
        {
            e.mean_reward += 1e-9;
            data = Message::EpisodeResult(e).to_cdr().unwrap();
        }
        w.write(id, m.log_time, m.publish_time, &data).unwrap();
    }
    w.finish().unwrap();
    let r = rejudge(&tampered, None).unwrap();
    assert_eq!(r.mismatches.len(), 1, "{:?}", r.mismatches);
    assert!(r.mismatches[0].starts_with(&format!("episode {victim} ")), "{}", r.mismatches[0]);
}

#[test]
fn rejudge_with_another_config_agrees_with_a_judgement_from_the_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let result = run(&tmp.path().join("run"), 2);
    let recorded = episodes(&result.bag_dir);
    let run = RecordedRun::load(&result.bag_dir).unwrap();
    // A tighter stability box and the reward in radians.
    let cfg =
        EvaluatorConfig { stability_alpha_deg: 3.0, stability_beta_deg: 1.5, angle_unit: AngleUnit::Rad, ..run.configs.evaluator.clone() };
    let r = rejudge(&result.bag_dir, Some(cfg.clone())).unwrap();
    assert!(!r.own_config && r.mismatches.is_empty());
    assert_eq!(r.episodes.len(), recorded.len());
    let mut changed = 0;
    for j in &r.episodes {
        let (req, states, commands, rec) = &recorded[&j.request.episode_id];
        let (mean, stable) = judge_by_hand(&cfg, req, states, commands);
        assert!(
            (j.result.mean_reward - mean).abs() <= 1e-12 * mean.abs().max(1.0),
            "episode {}: {} vs {mean}",
            req.episode_id,
            j.result.mean_reward
        );
        assert_eq!(j.result.stable, stable, "episode {}", req.episode_id);
        changed += usize::from(rec.as_ref().unwrap().stable != stable);
        // The recorded verdict under the recording's config, by the same hand judgement.
        let (_, was_stable) = judge_by_hand(&run.configs.evaluator, req, states, commands);
        assert_eq!(rec.as_ref().unwrap().stable, was_stable, "episode {}", req.episode_id);
    }
    assert!(changed > 0, "the tighter box changes some verdicts");
    // A tighter box can only shrink the set of stable levels: no margin grows.
    for c in &r.candidates {
        if let (Some(new), Some(old)) = (&c.evaluation, &c.recorded) {
            assert!(new.robustness <= old.robustness + 1e-12, "candidate {}", c.candidate.candidate_id);
        }
    }
    // The new front, written like a run directory.
    let res = r.result().unwrap();
    assert_eq!(res.checkpoint.observations.len(), r.candidates.iter().filter(|c| c.evaluation.is_some()).count());
    // A config the bag cannot answer for is refused, naming the field.
    let e = rejudge(&result.bag_dir, Some(EvaluatorConfig { seed: 1, ..cfg })).unwrap_err().to_string();
    assert!(e.contains("evaluator.seed"), "{e}");
}

#[test]
fn report_resume_and_export_from_the_bag_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let result = run(&tmp.path().join("run"), 2);
    let run = RecordedRun::load(&result.bag_dir).unwrap();
    assert_eq!((run.method, run.seed, run.scenario.as_str()), (TrainMethod::MoboGm, 11, "standard"));
    // The optimiser's data as its checkpoint holds it (hyperparameters are refitted).
    let checkpoint = run.checkpoint().unwrap();
    assert_eq!(checkpoint.observations, result.checkpoint.observations);
    assert_eq!((&checkpoint.optimizer.x, &checkpoint.optimizer.y), (&result.checkpoint.optimizer.x, &result.checkpoint.optimizer.y));
    assert_eq!(checkpoint.optimizer.config, result.checkpoint.optimizer.config);
    let report = run.result().unwrap();
    assert_eq!(report.front, result.front, "the front from the bag equals the run's");

    // Resume from the bag into a new run directory, two more iterations.
    let mut opts = options(&tmp.path().join("resumed"), 4, TrainMethod::MoboGm);
    opts.from_checkpoint = Some(checkpoint);
    let resumed = train(&small_configs(), opts).unwrap();
    let n = result.checkpoint.observations.len();
    assert_eq!(resumed.checkpoint.observations.len(), n + 2);
    assert_eq!(resumed.checkpoint.observations[..n], result.checkpoint.observations[..]);

    // Export: one CSV per episode holding its recorded samples.
    let dir = tmp.path().join("csv");
    let recorded = episodes(&result.bag_dir);
    assert_eq!(export_csv(&result.bag_dir, &dir).unwrap(), recorded.len());
    let index = std::fs::read_to_string(dir.join("episodes.csv")).unwrap();
    assert_eq!(index.lines().count(), recorded.len() + 1);
    for (id, (_, states, commands, _)) in recorded.iter().take(5) {
        let text = std::fs::read_to_string(dir.join(format!("episode_{id}.csv"))).unwrap();
        let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), states.len());
        for (row, s) in rows.iter().zip(states) {
            assert_eq!(
                (row[1].parse::<u32>().unwrap(), row[2].parse::<f64>().unwrap(), row[3].parse::<f64>().unwrap()),
                (s.step, s.alpha, s.beta)
            );
            let u = commands.iter().find(|c| c.step == s.step).map(|c| c.voltage);
            assert_eq!(row[4].parse::<f64>().ok(), u);
            assert_eq!(row[9], if s.status == QubeState::STATUS_FAILED { "1" } else { "0" });
        }
    }
}

#[test]
fn bags_without_the_runs_records_or_streams_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let mut w = BagWriter::create(tmp.path().join("plain"), "bag", WriterOptions::default()).unwrap();
    w.add_channel("/x", "std_msgs/msg/String", "string data\n", &furuta_runtime::topics::DEFAULT).unwrap();
    w.finish().unwrap();
    let e = RecordedRun::load(&tmp.path().join("plain")).unwrap_err().to_string();
    assert!(e.contains("furuta_run") && e.contains("plain"), "{e}");
    let mut opts = options(&tmp.path().join("events"), 1, TrainMethod::ScalarBo);
    opts.record = furuta_graph::Record::Events;
    let result = train(&small_configs(), opts).unwrap();
    let e = rejudge(&result.bag_dir, None).unwrap_err().to_string();
    assert!(e.contains("--record events"), "{e}");
}
