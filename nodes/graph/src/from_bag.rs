//! A training from its bag alone: the run's configuration (MCAP metadata), its evaluations (for
//! `furuta report BAG` and `furuta train --resume-from-bag`), its per-episode streams (for
//! `furuta bag export`), and the re-judge of every recorded episode (`furuta bag rejudge`).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use furuta_evaluator::node::{evaluation_message, request_message, spec_of_request};
use furuta_evaluator::{CandidateEvaluator, EpisodeOutcome, EpisodeTracker, EvaluatorConfig, Next, RobustnessKind};
use furuta_msgs::{Candidate, EpisodeRequest, EpisodeResult, Evaluation, Message, QubeCommand, QubeState};
use furuta_optimizer::node::{Checkpoint, Observation, OptimizerNode, objectives};
use furuta_optimizer::{Optimizer, OptimizerConfig};
use furuta_recorder::{BagReader, ReadFilter};
use furuta_runtime::params::ParamSet;
use furuta_runtime::topics;

use crate::train::{TrainMethod, TrainResult};
use crate::{Configs, GraphError};

/// MCAP metadata records a training writes (see `Training::recorder_node`).
pub const RUN_RECORD: &str = "furuta_run";
pub const CONFIG_RECORD: &str = "furuta_config";

fn bag_error(bag: &Path) -> impl Fn(furuta_recorder::BagError) -> GraphError + '_ {
    move |e| GraphError::Inconsistent(format!("bag {}: {e}", bag.display()))
}

/// What a training's bag says about the run.
#[derive(Debug, Clone)]
pub struct RecordedRun {
    pub bag: PathBuf,
    /// The `furuta_run` record: method, seed, scenario, plant_profile, version, record, command.
    pub run: BTreeMap<String, String>,
    pub configs: Configs,
    pub optimizer: OptimizerConfig,
    pub method: TrainMethod,
    pub seed: u64,
    pub scenario: String,
    pub profile: String,
    /// (candidate, its evaluation) in the order the optimiser observed them.
    pub evaluations: Vec<(Candidate, Evaluation)>,
}

/// Config keys added after recordings were made, with the value that does what the code did
/// before the key: (node, key, value).
const KEYS_ADDED_SINCE: &[(&str, &str, &str)] = &[
    // The margin search's nominal level ran 5 runs of its own (2026-12-23).
    ("evaluator", "nominal_level_from_performance", "false"),
    // The margin search bisected (2026-12-24).
    ("evaluator", "search_split", "0.5"),
];

/// A ROS 2 parameter file of the configs recorded in `furuta_config` (one YAML text per node).
fn parameters_of(config: &BTreeMap<String, String>) -> String {
    let mut text = String::new();
    for node in ["plant", "controller", "evaluator", "optimizer"] {
        if let Some(body) = config.get(node) {
            text.push_str(&format!("{node}:\n  ros__parameters:\n"));
            for line in body.lines() {
                text.push_str(&format!("    {line}\n"));
            }
            // A recording made before a key existed is replayed with what it did then, not with
            // today's default.
            for (key, then) in KEYS_ADDED_SINCE.iter().filter(|(n, _, _)| *n == node).map(|(_, k, v)| (k, v)) {
                if !body.lines().any(|l| l.trim_start().strip_prefix(key).is_some_and(|rest| rest.starts_with(':'))) {
                    text.push_str(&format!("    {key}: {then}\n"));
                }
            }
        }
    }
    text
}

fn decode(bag: &Path, m: &furuta_recorder::Message) -> Result<Message, GraphError> {
    Message::from_cdr(&m.channel.type_name, &m.data).map_err(|e| {
        GraphError::Inconsistent(format!("bag {}: {} message at {} ns does not decode: {e}", bag.display(), m.channel.topic, m.log_time))
    })
}

impl RecordedRun {
    /// Reads the run's metadata and its candidates and evaluations (only those two topics are read).
    pub fn load(bag: &Path) -> Result<Self, GraphError> {
        let err = bag_error(bag);
        let reader = BagReader::open(bag).map_err(&err)?;
        let missing = |what: &str| {
            GraphError::Inconsistent(format!(
                "bag {}: no `{what}` metadata record; was it written by `furuta train` (furuta-mobo 0.1 or later)?",
                bag.display()
            ))
        };
        let run = reader.metadata_record(RUN_RECORD).map_err(&err)?.ok_or_else(|| missing(RUN_RECORD))?;
        let config = reader.metadata_record(CONFIG_RECORD).map_err(&err)?.ok_or_else(|| missing(CONFIG_RECORD))?;
        let mut params = ParamSet::new();
        for (name, text) in crate::configs::DEFAULT_FILES {
            params.add_yaml(text, name).expect("shipped default parameter files are valid");
        }
        params.add_yaml(&parameters_of(&config), &format!("{} (furuta_config)", bag.display()))?;
        let configs = Configs::from_params(params)?;
        let optimizer: OptimizerConfig = configs.params.node("optimizer")?;
        let field =
            |k: &str| run.get(k).cloned().ok_or_else(|| GraphError::Inconsistent(format!("bag {}: furuta_run lacks `{k}`", bag.display())));
        let method: TrainMethod = field("method")?.parse().map_err(GraphError::Inconsistent)?;
        let seed: u64 = field("seed")?.parse().map_err(|e| GraphError::Inconsistent(format!("bag {}: seed: {e}", bag.display())))?;
        let (scenario, profile) = (field("scenario")?, field("plant_profile")?);

        // Every rig's candidates and evaluations (`/optimizer/candidate`, `/rig2/optimizer/candidate`, …).
        let rig_of =
            |topic: &str| topic.strip_suffix(topics::CANDIDATE).or_else(|| topic.strip_suffix(topics::EVALUATION)).map(str::to_string);
        let wanted: Vec<String> = reader.channels().map(|c| c.topic.clone()).filter(|t| rig_of(t).is_some()).collect();
        let mut pending: HashMap<String, Candidate> = HashMap::new();
        let mut evaluations = Vec::new();
        for m in reader.read(&ReadFilter::topics(wanted)).map_err(&err)? {
            let m = m.map_err(&err)?;
            let rig = rig_of(&m.channel.topic).unwrap_or_default();
            match decode(bag, &m)? {
                Message::Candidate(c) => {
                    pending.insert(rig, c);
                }
                // As the optimiser pairs them: the evaluation of the rig's pending candidate. An
                // abandoned one is not data: the optimiser sent its candidate again.
                Message::Evaluation(e)
                    if pending.get(&rig).is_some_and(|c| c.candidate_id == e.candidate_id && c.gains == e.gains)
                        && e.robustness_kind != furuta_optimizer::node::ABANDONED_KIND =>
                {
                    let c = pending.remove(&rig).expect("checked");
                    evaluations.push((c, e));
                }
                _ => {}
            }
        }
        Ok(Self { bag: bag.to_path_buf(), run, configs, optimizer, method, seed, scenario, profile, evaluations })
    }

    /// The optimiser's data rebuilt from the recorded evaluations: the state `furuta train
    /// --resume-from-bag` continues from (hyperparameters are refitted on the next suggestion).
    pub fn checkpoint(&self) -> Result<Checkpoint, GraphError> {
        let opt_err = |e: furuta_optimizer::OptError| GraphError::Inconsistent(format!("bag {}: optimiser: {e}", self.bag.display()));
        let mut optimizer = Optimizer::new(self.optimizer.clone()).map_err(opt_err)?;
        let mut observations = Vec::new();
        for (c, e) in &self.evaluations {
            let y = objectives(e, self.optimizer.objectives);
            optimizer.observe(&c.gains, &y).map_err(opt_err)?;
            observations.push(Observation { candidate_id: c.candidate_id, gains: c.gains, objectives: y, evaluation: e.clone() });
        }
        Ok(Checkpoint {
            optimizer: optimizer.state().clone(),
            observations,
            method_name: self.method.name().to_string(),
            abandoned: Vec::new(),
            pending: Vec::new(),
        })
    }

    /// The recording's evaluator config with a parameter file on top (e.g. another stability box).
    pub fn evaluator_with(&self, file: &Path) -> Result<EvaluatorConfig, GraphError> {
        let mut params = self.configs.params.clone();
        params.add_file(file)?;
        Ok(Configs::from_params(params)?.evaluator)
    }

    /// The run's report data (observations, front, elbow tests) from the bag alone.
    pub fn result(&self) -> Result<TrainResult, GraphError> {
        result_of(self, self.checkpoint()?, &self.configs)
    }
}

/// A TrainResult for the report writer from a checkpoint built off a bag.
fn result_of(run: &RecordedRun, checkpoint: Checkpoint, configs: &Configs) -> Result<TrainResult, GraphError> {
    let node = OptimizerNode::resume("optimizer", checkpoint.clone(), run.method.objective_names())
        .map_err(|e| GraphError::Inconsistent(format!("bag {}: {e}", run.bag.display())))?;
    let front = node.front_message();
    let elbow_tests = match node.observations().iter().find(|o| o.candidate_id == front.elbow_candidate_id) {
        Some(e) => crate::scenarios::scenario_table(
            &crate::DirectRunner::new(configs.clone(), &run.profile)?,
            e.gains,
            crate::scenarios::TEST_SCENARIOS,
            5,
            run.seed,
        )?,
        None => Vec::new(),
    };
    Ok(TrainResult {
        checkpoint,
        front,
        bag: furuta_recorder::info(&run.bag).ok(),
        bag_dir: run.bag.clone(),
        stats: Default::default(),
        elapsed_s: 0.0,
        method: run.method,
        seed: run.seed,
        scenario: run.scenario.clone(),
        profile: run.profile.clone(),
        spread: configs.plant.spread.clone(),
        hardware: run.run.get("plant_hardware").cloned(),
        elbow_tests,
    })
}

// ------------------------------------------------------------------ re-judge

/// One recorded episode after the re-judge.
#[derive(Debug, Clone)]
pub struct Judged {
    pub request: EpisodeRequest,
    pub outcome: EpisodeOutcome,
    /// The result the judge gives now.
    pub result: EpisodeResult,
    /// The result recorded on /episode/result.
    pub recorded: Option<EpisodeResult>,
}

/// A candidate as re-judged.
#[derive(Debug, Clone)]
pub struct Rejudged {
    pub candidate: Candidate,
    /// The recorded evaluation.
    pub recorded: Option<Evaluation>,
    /// The evaluation rebuilt from the re-judged episodes; None when the new judgement asks for an
    /// episode the bag does not hold (see `missing`).
    pub evaluation: Option<Evaluation>,
    pub missing: Option<String>,
}

/// What `furuta bag rejudge` found.
#[derive(Debug, Clone)]
pub struct Rejudge {
    pub run: RecordedRun,
    /// The judge's config used (the recording's, or the one given).
    pub evaluator: EvaluatorConfig,
    /// Whether it is the recording's own config (then every result must be reproduced exactly).
    pub own_config: bool,
    /// Every recorded episode that ran to its end, by id.
    pub episodes: Vec<Judged>,
    pub candidates: Vec<Rejudged>,
    /// Every disagreement with the recording, each naming its episode or candidate (own config only).
    pub mismatches: Vec<String>,
    /// Episode results whose verdict changed (another config).
    pub changed_episodes: usize,
}

/// Re-runs the evaluator's judge on every episode recorded in `bag` (from its `/qube/state` and
/// `/qube/command` streams) with `evaluator` (None: the recording's own config), and rebuilds
/// every candidate's performance and margin with the evaluator's own ask/tell core.
///
/// With the recording's config every `/episode/result` and `/evaluator/evaluation` must come out
/// equal, bit for bit (each difference is listed). With another config a candidate's evaluation
/// is rebuilt from the recorded episodes at the levels it asks for (κ, delay, duration), in the
/// order they were run; when it asks for a level the recording never ran, it is listed as missing.
/// Fields of the config that change what the plant was asked to do (seed, sample rate, episode
/// length, failure angle, initial-state range) are refused: the bag cannot answer for them.
pub fn rejudge(bag: &Path, evaluator: Option<EvaluatorConfig>) -> Result<Rejudge, GraphError> {
    let run = RecordedRun::load(bag)?;
    let recorded_cfg = run.configs.evaluator.clone();
    let own_config = evaluator.as_ref().is_none_or(|c| *c == recorded_cfg);
    let cfg = evaluator.unwrap_or_else(|| recorded_cfg.clone());
    cfg.validate()?;
    check_answerable(&recorded_cfg, &cfg)?;
    let err = bag_error(bag);
    let reader = BagReader::open(bag).map_err(&err)?;
    one_rig_only(bag, &reader, "re-judging")?;
    let counts: HashMap<String, u64> =
        furuta_recorder::info(bag).map_err(&err)?.topics.into_iter().map(|t| (t.name, t.message_count)).collect();
    if counts.get(topics::STATE).copied().unwrap_or(0) == 0 || counts.get(topics::EPISODE_REQUEST).copied().unwrap_or(0) == 0 {
        return Err(GraphError::Inconsistent(format!(
            "bag {}: no /qube/state or /episode/request messages to re-judge (recorded with `--record events`?)",
            bag.display()
        )));
    }

    // Stream the episodes: one tracker per requested episode, fed its loop messages in recorded order.
    let mut trackers: HashMap<u32, (EpisodeRequest, EpisodeTracker, bool)> = HashMap::new();
    let mut judged: BTreeMap<u32, Judged> = BTreeMap::new();
    let mut recorded_results: HashMap<u32, EpisodeResult> = HashMap::new();
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut recorded_evaluations: HashMap<u32, Evaluation> = HashMap::new();
    let mut mismatches = Vec::new();
    let wanted = [topics::CANDIDATE, topics::EPISODE_REQUEST, topics::STATE, topics::COMMAND, topics::EPISODE_RESULT, topics::EVALUATION];
    let close = |id: u32, t: &EpisodeTracker, request: &EpisodeRequest, judged: &mut BTreeMap<u32, Judged>| {
        let (outcome, result) = t.result();
        judged.insert(id, Judged { request: request.clone(), outcome, result, recorded: None });
    };
    for m in reader.read(&ReadFilter::topics(wanted)).map_err(&err)? {
        let m = m.map_err(&err)?;
        match decode(bag, &m)? {
            Message::Candidate(c) => candidates.push(c),
            Message::EpisodeRequest(r) => {
                // The evaluator asks for the next episode only once the last one ended: one still
                // waiting for commands after its closing sample ends here, without them.
                for (id, (request, t, done)) in trackers.iter_mut() {
                    if !*done && t.flush()? {
                        *done = true;
                        close(*id, t, request, &mut judged);
                    }
                }
                let tracker = EpisodeTracker::new(&cfg, &spec_of_request(&r))?.for_recording();
                trackers.insert(r.episode_id, (r, tracker, false));
            }
            Message::QubeState(s) => {
                if let Some((request, t, done)) = trackers.get_mut(&s.episode_id)
                    && !*done
                    && t.on_state(&s).map_err(|e| GraphError::Inconsistent(format!("episode {}: {e}", s.episode_id)))?
                {
                    *done = true;
                    close(s.episode_id, t, request, &mut judged);
                }
            }
            Message::QubeCommand(c) => {
                if let Some((request, t, done)) = trackers.get_mut(&c.episode_id)
                    && !*done
                    && t.on_command(&c).map_err(|e| GraphError::Inconsistent(format!("episode {}: {e}", c.episode_id)))?
                {
                    *done = true;
                    close(c.episode_id, t, request, &mut judged);
                }
            }
            Message::EpisodeResult(r) => {
                recorded_results.insert(r.episode_id, r);
            }
            Message::Evaluation(e) => {
                recorded_evaluations.insert(e.candidate_id, e);
            }
            _ => {}
        }
    }
    // The bag ended: episodes still waiting for commands after their closing sample end now.
    for (id, (request, t, done)) in trackers.iter_mut() {
        if !*done && t.flush()? {
            *done = true;
            close(*id, t, request, &mut judged);
        }
    }
    let mut changed_episodes = 0;
    for (id, j) in judged.iter_mut() {
        j.recorded = recorded_results.get(id).cloned();
        match &j.recorded {
            Some(r) if own_config && *r != j.result => mismatches.push(format!(
                "episode {id} (candidate {}): recorded {}, re-judged {}",
                j.request.candidate_id,
                result_text(r),
                result_text(&j.result)
            )),
            Some(r) if (r.stable, r.failed, r.fault) != (j.result.stable, j.result.failed, j.result.fault) => changed_episodes += 1,
            None if own_config => mismatches.push(format!("episode {id}: judged, but the bag holds no /episode/result for it")),
            _ => {}
        }
    }
    if own_config {
        for id in recorded_results.keys().filter(|id| !judged.contains_key(id)) {
            mismatches.push(format!("episode {id}: a result was recorded, but its samples end before the episode does"));
        }
    }

    // Rebuild each candidate with the evaluator's own core.
    let kind = run.method.robustness();
    let mut by_candidate: HashMap<u32, Vec<&Judged>> = HashMap::new();
    for j in judged.values() {
        by_candidate.entry(j.request.candidate_id).or_default().push(j);
    }
    let mut out = Vec::new();
    for c in &candidates {
        let episodes = by_candidate.get(&c.candidate_id).cloned().unwrap_or_default();
        let recorded = recorded_evaluations.get(&c.candidate_id).cloned();
        let (mut evaluation, missing) = rebuild(&cfg, kind, &run.scenario, c, &episodes, own_config, &mut mismatches)?;
        // Which rig ran it and how long its resets took are the rig's measurements, not the
        // judge's: they carry over from the recording (the episodes' time is judged again).
        if let (Some(r), Some(e)) = (&recorded, &mut evaluation) {
            e.rig.clone_from(&r.rig);
            e.reset_time = r.reset_time;
        }
        if own_config
            && let (Some(r), Some(e)) = (&recorded, &evaluation)
            && r != e
        {
            mismatches.push(format!("candidate {}: recorded evaluation {r:?}, rebuilt {e:?}", c.candidate_id));
        }
        out.push(Rejudged { candidate: c.clone(), recorded, evaluation, missing });
    }
    Ok(Rejudge { run, evaluator: cfg, own_config, episodes: judged.into_values().collect(), candidates: out, mismatches, changed_episodes })
}

fn result_text(r: &EpisodeResult) -> String {
    format!(
        "return {:e}, steps {}, stable {}, failed {} at {} s, fault {}, delay {:e} s, jitter {:e} s",
        r.mean_reward, r.steps, r.stable, r.failed, r.fail_time, r.fault, r.realised_delay, r.jitter
    )
}

/// The config fields a re-judge may not change: they set what the plant was asked to run.
fn check_answerable(recorded: &EvaluatorConfig, new: &EvaluatorConfig) -> Result<(), GraphError> {
    let fixed = [
        ("seed", recorded.seed == new.seed),
        ("sample_rate_hz", recorded.sample_rate_hz == new.sample_rate_hz),
        ("episode_duration", recorded.episode_duration == new.episode_duration),
        ("failure_angle_deg", recorded.failure_angle_deg == new.failure_angle_deg),
        ("initial_state_range_deg", recorded.initial_state_range_deg == new.initial_state_range_deg),
    ];
    match fixed.iter().find(|(_, same)| !same) {
        Some((field, _)) => Err(GraphError::Inconsistent(format!(
            "evaluator.{field} differs from the recording's: it changes what the plant was asked to run, which a bag cannot answer \
             (a re-judge may change the stability box and window, the reward, its unit and normalisation, the margin grids and re-check)"
        ))),
        None => Ok(()),
    }
}

/// One candidate's evaluation from its re-judged episodes, driven by `CandidateEvaluator`.
fn rebuild(
    cfg: &EvaluatorConfig,
    kind: RobustnessKind,
    scenario: &str,
    candidate: &Candidate,
    episodes: &[&Judged],
    exact: bool,
    mismatches: &mut Vec<String>,
) -> Result<(Option<Evaluation>, Option<String>), GraphError> {
    let Some(first) = episodes.first() else {
        return Ok((None, Some(format!("candidate {}: no episode recorded", candidate.candidate_id))));
    };
    let mut ev = CandidateEvaluator::new(cfg, candidate.candidate_id, candidate.gains, kind, scenario)?
        .with_first_episode_id(first.request.episode_id);
    let mut used = vec![false; episodes.len()];
    loop {
        match ev.next() {
            Next::Run(spec) => {
                let found = if exact {
                    episodes.iter().position(|j| j.request.episode_id == spec.episode_id)
                } else {
                    let same = |r: &EpisodeRequest| {
                        r.kappa.to_bits() == spec.kappa.to_bits()
                            && r.delay_steps == spec.delay_steps
                            && r.duration.to_bits() == spec.duration.to_bits()
                    };
                    episodes.iter().enumerate().position(|(i, j)| !used[i] && same(&j.request))
                };
                let Some(i) = found else {
                    let what = format!(
                        "candidate {}: needs an episode at kappa {}, delay {} samples, {} s, which the recording never ran",
                        candidate.candidate_id, spec.kappa, spec.delay_steps, spec.duration
                    );
                    if exact {
                        mismatches.push(format!("episode {}: {what}", spec.episode_id));
                    }
                    return Ok((None, Some(what)));
                };
                used[i] = true;
                if exact && episodes[i].request != request_message(&spec) {
                    mismatches.push(format!(
                        "episode {}: recorded request {:?}, the evaluator asks for {:?}",
                        spec.episode_id,
                        episodes[i].request,
                        request_message(&spec)
                    ));
                    return Ok((None, Some(format!("episode {} differs", spec.episode_id))));
                }
                ev.report(spec.episode_id, episodes[i].outcome.clone())?;
            }
            Next::Done(report) => return Ok((Some(evaluation_message(&report)), None)),
            Next::Failed(_) => {
                // As the evaluator node answers an abandoned evaluation.
                let rejected = Evaluation {
                    candidate_id: candidate.candidate_id,
                    gains: candidate.gains,
                    robustness_kind: furuta_optimizer::node::ABANDONED_KIND.into(),
                    ..Default::default()
                };
                return Ok((Some(rejected), None));
            }
        }
    }
}

impl Rejudge {
    /// The run's observations and front under the re-judge (candidates that could not be rebuilt
    /// are left out), as a report the run-directory writer takes.
    pub fn result(&self) -> Result<TrainResult, GraphError> {
        let mut run = self.run.clone();
        run.evaluations = self.candidates.iter().filter_map(|c| c.evaluation.clone().map(|e| (c.candidate.clone(), e))).collect();
        let mut configs = run.configs.clone();
        configs.evaluator = self.evaluator.clone();
        let checkpoint = run.checkpoint()?;
        result_of(&run, checkpoint, &configs)
    }
}

/// A bag of several rigs (`/rig1/optimizer/candidate`, …) is refused by the commands that read one
/// rig's episodes: each rig numbers its episodes from 0, so they would be mixed up.
fn one_rig_only(bag: &Path, reader: &BagReader, what: &str) -> Result<(), GraphError> {
    let mut rigs: Vec<String> =
        reader.channels().filter_map(|c| c.topic.strip_suffix(topics::CANDIDATE).filter(|ns| !ns.is_empty()).map(str::to_string)).collect();
    rigs.sort();
    rigs.dedup();
    if rigs.is_empty() {
        return Ok(());
    }
    Err(GraphError::Inconsistent(format!(
        "bag {}: a training on {} rigs ({}); {what} reads one rig's episodes and does not take a bag of several yet",
        bag.display(),
        rigs.len(),
        rigs.join(", ")
    )))
}

// ------------------------------------------------------------------ export

/// Per-episode CSVs of a training's bag: `episode_<id>.csv` with t, step, α, β (rad, measured), the
/// commanded and applied voltage, and the sample's status flags; plus `episodes.csv` listing each
/// episode's request and recorded result. Returns the number of episodes written.
pub fn export_csv(bag: &Path, dir: &Path) -> Result<usize, GraphError> {
    use std::fmt::Write as _;
    let err = bag_error(bag);
    let reader = BagReader::open(bag).map_err(&err)?;
    one_rig_only(bag, &reader, "the export")?;
    std::fs::create_dir_all(dir).map_err(|e| GraphError::Run(format!("cannot create {}: {e}", dir.display())))?;
    let io = |p: &Path, e: std::io::Error| GraphError::Run(format!("cannot write {}: {e}", p.display()));
    struct Ep {
        request: EpisodeRequest,
        states: Vec<QubeState>,
        commands: HashMap<u32, QubeCommand>,
        result: Option<EpisodeResult>,
    }
    let mut episodes: BTreeMap<u32, Ep> = BTreeMap::new();
    let wanted = [topics::EPISODE_REQUEST, topics::STATE, topics::COMMAND, topics::EPISODE_RESULT];
    let write_episode = |id: u32, e: &Ep| -> Result<(), GraphError> {
        let mut text = String::from("t,step,alpha,beta,voltage_commanded,voltage_applied,status,running,done,failed,fault\n");
        let t0 = e.states.first().map_or(0, |s| s.stamp.as_nanos());
        for s in &e.states {
            let u = e.commands.get(&s.step).map_or(String::new(), |c| c.voltage.to_string());
            let st = s.status;
            let _ = writeln!(
                text,
                "{},{},{},{},{u},{},{st},{},{},{},{}",
                (s.stamp.as_nanos() - t0) as f64 * 1e-9,
                s.step,
                s.alpha,
                s.beta,
                s.voltage,
                u8::from(st == QubeState::STATUS_RUNNING),
                u8::from(st == QubeState::STATUS_DONE),
                u8::from(st == QubeState::STATUS_FAILED),
                u8::from(st == QubeState::STATUS_FAULT || st == QubeState::STATUS_COMM_FAULT),
            );
        }
        let path = dir.join(format!("episode_{id}.csv"));
        std::fs::write(&path, text).map_err(|e| io(&path, e))
    };
    let mut written = 0;
    for m in reader.read(&ReadFilter::topics(wanted)).map_err(&err)? {
        let m = m.map_err(&err)?;
        match decode(bag, &m)? {
            Message::EpisodeRequest(r) => {
                episodes.insert(r.episode_id, Ep { request: r, states: Vec::new(), commands: HashMap::new(), result: None });
            }
            Message::QubeState(s) => {
                if let Some(e) = episodes.get_mut(&s.episode_id) {
                    e.states.push(s);
                }
            }
            Message::QubeCommand(c) => {
                if let Some(e) = episodes.get_mut(&c.episode_id) {
                    e.commands.insert(c.step, c);
                }
            }
            Message::EpisodeResult(r) => {
                if let Some(e) = episodes.get_mut(&r.episode_id) {
                    // Written as soon as its result is in, so memory holds one episode at a time.
                    e.result = Some(r.clone());
                    write_episode(r.episode_id, e)?;
                    e.states = Vec::new();
                    e.commands = HashMap::new();
                    written += 1;
                }
            }
            _ => {}
        }
    }
    if episodes.is_empty() {
        return Err(GraphError::Inconsistent(format!("bag {}: no /episode/request messages: nothing to export", bag.display())));
    }
    let mut index = String::from(
        "episode_id,candidate_id,kappa,delay_steps,duration,seed,scenario,mean_reward,steps,stable,failed,fail_time,fault,file\n",
    );
    for (id, e) in &episodes {
        let r = &e.request;
        let (res, file) = match &e.result {
            Some(x) => (
                format!("{},{},{},{},{},{}", x.mean_reward, x.steps, x.stable, x.failed, x.fail_time, x.fault),
                format!("episode_{id}.csv"),
            ),
            None => (",,,,,".to_string(), String::new()),
        };
        let _ =
            writeln!(index, "{id},{},{},{},{},{},{},{res},{file}", r.candidate_id, r.kappa, r.delay_steps, r.duration, r.seed, r.scenario);
    }
    let path = dir.join("episodes.csv");
    std::fs::write(&path, index).map_err(|e| io(&path, e))?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The evaluator's config as a bag records it, through the same path `RecordedRun::load` takes.
    fn replayed(evaluator_body: &str) -> EvaluatorConfig {
        let mut params = ParamSet::new();
        for (name, text) in crate::configs::DEFAULT_FILES {
            params.add_yaml(text, name).unwrap();
        }
        let config = BTreeMap::from([("evaluator".to_string(), evaluator_body.to_string())]);
        params.add_yaml(&parameters_of(&config), "bag").unwrap();
        Configs::from_params(params).unwrap().evaluator
    }

    #[test]
    fn a_recording_from_before_the_nominal_level_key_replays_with_its_own_nominal_runs() {
        let today = serde_yaml_ng::to_string(&EvaluatorConfig::default()).unwrap();
        assert!(replayed(&today).nominal_level_from_performance);
        let before: String = today.lines().filter(|l| !l.starts_with("nominal_level_from_performance")).map(|l| format!("{l}\n")).collect();
        assert_ne!(before, today);
        let old = replayed(&before);
        assert!(!old.nominal_level_from_performance);
        assert_eq!(old, EvaluatorConfig { nominal_level_from_performance: false, ..EvaluatorConfig::default() });
        // From before the margin search's split too: it bisected.
        let older: String = before.lines().filter(|l| !l.starts_with("search_split")).map(|l| format!("{l}\n")).collect();
        assert_ne!(older, before);
        let older = replayed(&older);
        assert_eq!(older, EvaluatorConfig { nominal_level_from_performance: false, search_split: 0.5, ..EvaluatorConfig::default() });
    }
}
