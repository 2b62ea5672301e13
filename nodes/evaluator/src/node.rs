//! The evaluator node shell: candidates in, evaluations out. It drives a [`CandidateEvaluator`] per
//! candidate (in arrival order), requests each episode, pairs every `/qube/state` sample with the
//! `/qube/command` that answers it, judges the episode and publishes its result.

use std::collections::{BTreeMap, VecDeque};

use furuta_msgs::rig_time::RigTime;
use furuta_msgs::{Candidate, DiagnosticArray, DiagnosticStatus, EpisodeRequest, Evaluation, Header, KeyValue, Message, Time};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use tracing::error;

use crate::{CandidateEvaluator, EpisodeSpec, EpisodeTracker, EvaluationReport, EvaluatorConfig, Next, RobustnessKind};

/// The evaluation message of a report.
pub fn evaluation_message(report: &EvaluationReport) -> Evaluation {
    Evaluation {
        candidate_id: report.candidate_id,
        gains: report.gains,
        performance_raw: report.performance_raw,
        performance: report.performance,
        robustness_raw: report.robustness_raw,
        robustness: report.robustness,
        robustness_kind: report.robustness_kind.as_str().to_string(),
        episodes: report.episodes,
        stable_nominal: report.stable_nominal,
        outlier: report.outlier,
        margins_raw: report.margins_raw.clone(),
        margins: report.margins.clone(),
        episode_time: report.episode_time,
        reset_time: report.reset_time,
        rig: String::new(),
    }
}

/// The episode spec of a request message (the inverse of [`request_message`]), e.g. to re-run a
/// recorded episode.
pub fn spec_of_request(request: &EpisodeRequest) -> EpisodeSpec {
    EpisodeSpec {
        episode_id: request.episode_id,
        candidate_id: request.candidate_id,
        gains: request.gains,
        kappa: request.kappa,
        delay_steps: request.delay_steps,
        duration: request.duration,
        failure_angle: request.failure_angle,
        seed: request.seed,
        scenario: request.scenario.clone(),
        initial_state: request.initial_state,
    }
}

/// The request message of an episode spec.
pub fn request_message(spec: &EpisodeSpec) -> EpisodeRequest {
    EpisodeRequest {
        episode_id: spec.episode_id,
        candidate_id: spec.candidate_id,
        gains: spec.gains,
        kappa: spec.kappa,
        delay_steps: spec.delay_steps,
        duration: spec.duration,
        failure_angle: spec.failure_angle,
        seed: spec.seed,
        scenario: spec.scenario.clone(),
        initial_state: spec.initial_state,
    }
}

struct Current {
    evaluator: CandidateEvaluator,
    episode: Option<EpisodeTracker>,
}

pub struct EvaluatorNode {
    name: String,
    cfg: EvaluatorConfig,
    kind: RobustnessKind,
    scenario: String,
    queue: VecDeque<Candidate>,
    current: Option<Current>,
    next_episode_id: u32,
    /// The resets the rig reported (its `rig time` diagnostics), by (candidate, episode), until the
    /// candidate's evaluation is published.
    resets: BTreeMap<(u32, u32), f64>,
    /// Reports of every candidate evaluated, for callers that run the node in-process.
    pub reports: Vec<EvaluationReport>,
    /// What its evaluations carry as `rig`.
    rig: String,
}

impl std::fmt::Debug for EvaluatorNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvaluatorNode").field("name", &self.name).field("queued", &self.queue.len()).finish()
    }
}

impl EvaluatorNode {
    pub fn new(name: &str, cfg: EvaluatorConfig, kind: RobustnessKind, scenario: &str) -> Result<Self, crate::EvaluatorError> {
        cfg.validate()?;
        Ok(Self {
            name: name.to_string(),
            cfg,
            kind,
            scenario: scenario.to_string(),
            queue: VecDeque::new(),
            current: None,
            next_episode_id: 0,
            resets: BTreeMap::new(),
            reports: Vec::new(),
            rig: name.to_string(),
        })
    }

    /// The rig name its evaluations carry (default: the node's name), e.g. `/rig2/evaluator` for
    /// the evaluator of a rig in namespace `/rig2`.
    pub fn with_rig(mut self, rig: &str) -> Self {
        self.rig = rig.to_string();
        self
    }

    /// Start the next queued candidate if idle, and issue episodes until one is running.
    fn advance(&mut self, ctx: &mut dyn Context) {
        loop {
            if self.current.is_none() {
                let Some(candidate) = self.queue.pop_front() else { return };
                match CandidateEvaluator::new(&self.cfg, candidate.candidate_id, candidate.gains, self.kind, &self.scenario) {
                    Ok(evaluator) => {
                        let evaluator = evaluator.with_first_episode_id(self.next_episode_id);
                        self.current = Some(Current { evaluator, episode: None });
                    }
                    Err(e) => {
                        // Answer anyway, so the optimiser that sent it is not left waiting.
                        error!(node = %self.name, "candidate rejected: {e}");
                        ctx.publish(topics::EVALUATION, rejected(&candidate).into());
                        continue;
                    }
                }
            }
            let current = self.current.as_mut().expect("set above");
            if current.episode.is_some() {
                return;
            }
            match current.evaluator.next() {
                Next::Run(spec) => {
                    self.next_episode_id = self.next_episode_id.max(spec.episode_id.wrapping_add(1));
                    let tracker = match EpisodeTracker::new(&self.cfg, &spec) {
                        Ok(tracker) => tracker,
                        Err(e) => {
                            error!(node = %self.name, "cannot judge episode {}: {e}", spec.episode_id);
                            self.current = None;
                            continue;
                        }
                    };
                    ctx.publish(topics::EPISODE_REQUEST, request_message(&spec).into());
                    current.episode = Some(tracker);
                    return;
                }
                Next::Done(mut report) => {
                    report.reset_time = take_resets(&mut self.resets, &current.evaluator);
                    let message = Evaluation { rig: self.rig.clone(), ..evaluation_message(&report) };
                    ctx.publish(topics::EVALUATION, message.into());
                    self.reports.push(report);
                    self.next_episode_id = self.next_episode_id.max(current.evaluator.next_episode_id());
                    self.current = None;
                }
                Next::Failed(e) => {
                    // Answer with zero scores and kind "failed", so the optimiser is not left waiting.
                    error!(node = %self.name, "evaluation abandoned: {e}");
                    let gains = current.evaluator.gains();
                    let candidate = Candidate { candidate_id: current.evaluator.candidate_id(), gains, method: String::new() };
                    // With the episodes it did run, so the bag and observations count every episode.
                    let (episodes, _) = current.evaluator.episodes_run();
                    let (episode_time, reset_time) = (current.evaluator.episode_time(), take_resets(&mut self.resets, &current.evaluator));
                    ctx.publish(
                        topics::EVALUATION,
                        Evaluation {
                            robustness_kind: "failed".into(),
                            episodes,
                            episode_time,
                            reset_time,
                            rig: self.rig.clone(),
                            ..rejected(&candidate)
                        }
                        .into(),
                    );
                    self.next_episode_id = self.next_episode_id.max(current.evaluator.next_episode_id());
                    self.current = None;
                }
            }
        }
    }

    /// The episode is over: judge it, publish the result, report it and move on.
    fn finish(&mut self, ctx: &mut dyn Context) {
        let Some(current) = self.current.as_mut() else { return };
        let Some(episode) = current.episode.take() else { return };
        let (outcome, result) = episode.result();
        let (realised_delay, jitter) = (result.realised_delay, result.jitter);
        // The delay and jitter that really happened (the injected delay is on top), for viewers.
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        ctx.publish(
            topics::DIAGNOSTICS,
            DiagnosticArray {
                header: Header { stamp: Time::from_nanos(ctx.now_ns()), frame_id: String::new() },
                status: vec![DiagnosticStatus {
                    level: if outcome.fault { DiagnosticStatus::WARN } else { DiagnosticStatus::OK },
                    name: format!("{}: realised loop timing", self.name),
                    message: if outcome.fault { "episode faulted; re-run".into() } else { "episode judged".into() },
                    hardware_id: String::new(),
                    values: vec![
                        kv("episode_id", episode.spec().episode_id.to_string()),
                        kv("state_to_command_latency_mean_s", format!("{realised_delay:e}")),
                        kv("sample_period_std_s", format!("{jitter:e}")),
                        kv("injected_delay_steps", episode.spec().delay_steps.to_string()),
                    ],
                }],
            }
            .into(),
        );
        ctx.publish(topics::EPISODE_RESULT, result.into());
        if let Err(e) = current.evaluator.report(episode.spec().episode_id, outcome) {
            error!(node = %self.name, "{e}");
        }
        self.advance(ctx);
    }
}

/// One sample of a traced episode: the state as measured and the command that answered it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    pub step: u32,
    pub alpha: f64,
    pub beta: f64,
    /// The commanded voltage answering this state (NaN if none arrived).
    pub voltage: f64,
}

/// Runs a fixed list of episodes one after the other and judges each as the evaluator does: a
/// faulted episode (a lost sample, a stalled loop) is re-run with the same spec under a new id, up
/// to `max_fault_retries` times, and never counted as data. The test scenarios and single episodes of
/// `furuta scenarios|episode --plant qube`, where the plant is a rig and not a function call.
pub struct EpisodeListNode {
    name: String,
    cfg: EvaluatorConfig,
    specs: Vec<EpisodeSpec>,
    attempts: u32,
    next_id: u32,
    current: Option<EpisodeTracker>,
    /// The outcome of every spec run so far, in order.
    pub outcomes: Vec<crate::EpisodeOutcome>,
    /// Faulted attempts, re-run.
    pub faults: u32,
    /// Why the list stopped before its end (an episode that kept faulting).
    pub failure: Option<String>,
    /// With [`Self::traced`]: the samples of the last episode run.
    pub trace: Option<Vec<TraceRow>>,
}

impl std::fmt::Debug for EpisodeListNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeListNode")
            .field("name", &self.name)
            .field("specs", &self.specs.len())
            .field("done", &self.outcomes.len())
            .finish()
    }
}

impl EpisodeListNode {
    pub fn new(name: &str, cfg: EvaluatorConfig, specs: Vec<EpisodeSpec>) -> Result<Self, crate::EvaluatorError> {
        cfg.validate()?;
        let next_id = specs.iter().map(|s| s.episode_id.wrapping_add(1)).max().unwrap_or(0);
        Ok(Self {
            name: name.to_string(),
            cfg,
            specs,
            attempts: 0,
            next_id,
            current: None,
            outcomes: Vec::new(),
            faults: 0,
            failure: None,
            trace: None,
        })
    }

    /// Keep every sample of the episodes run (the last one's), for a trajectory file.
    pub fn traced(mut self) -> Self {
        self.trace = Some(Vec::new());
        self
    }

    /// Request the next spec (or the current one again), or stop when the list is done.
    fn issue(&mut self, ctx: &mut dyn Context, spec: EpisodeSpec) {
        match EpisodeTracker::new(&self.cfg, &spec) {
            Ok(tracker) => {
                if let Some(trace) = &mut self.trace {
                    trace.clear();
                }
                ctx.publish(topics::EPISODE_REQUEST, request_message(&spec).into());
                self.current = Some(tracker);
            }
            Err(e) => {
                self.failure = Some(format!("cannot judge episode {}: {e}", spec.episode_id));
                ctx.request_shutdown();
            }
        }
    }

    fn next_spec(&mut self, ctx: &mut dyn Context) {
        match self.specs.get(self.outcomes.len()).cloned() {
            Some(spec) => {
                self.attempts = 1;
                self.issue(ctx, spec);
            }
            None => ctx.request_shutdown(),
        }
    }

    fn finish(&mut self, ctx: &mut dyn Context) {
        let Some(episode) = self.current.take() else { return };
        let (outcome, result) = episode.result();
        ctx.publish(topics::EPISODE_RESULT, result.into());
        if !outcome.fault {
            self.outcomes.push(outcome);
            return self.next_spec(ctx);
        }
        self.faults += 1;
        if self.attempts > self.cfg.max_fault_retries {
            self.failure = Some(format!(
                "episode {} faulted {} times in a row (max_fault_retries {}): see /diagnostics for the cause",
                episode.spec().episode_id,
                self.attempts,
                self.cfg.max_fault_retries
            ));
            return ctx.request_shutdown();
        }
        error!(node = %self.name, "episode {} faulted; re-run", episode.spec().episode_id);
        self.attempts += 1;
        let spec = EpisodeSpec { episode_id: self.next_id, ..episode.spec().clone() };
        self.next_id = self.next_id.wrapping_add(1);
        self.issue(ctx, spec);
    }
}

impl Node for EpisodeListNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface { publishes: episode_topics().to_vec(), subscribes: loop_topics().to_vec() }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.next_spec(ctx);
        Ok(())
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        let Some(episode) = self.current.as_mut() else { return Ok(()) };
        let id = episode.spec().episode_id;
        let done = match message {
            Message::QubeState(state) => {
                if let Some(trace) = self.trace.as_mut().filter(|_| state.episode_id == id) {
                    trace.push(TraceRow { step: state.step, alpha: state.alpha, beta: state.beta, voltage: f64::NAN });
                }
                episode.on_state(state)
            }
            Message::QubeCommand(command) => {
                if let Some(row) = self
                    .trace
                    .as_mut()
                    .filter(|_| command.episode_id == id)
                    .and_then(|t| t.iter_mut().rev().find(|r| r.step == command.step))
                {
                    row.voltage = command.voltage;
                }
                episode.on_command(command)
            }
            other => return Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        };
        if done.map_err(|e| NodeError::new(&self.name, e.to_string()))? {
            self.finish(ctx);
        }
        Ok(())
    }
}

/// What a node that requests and judges episodes publishes.
fn episode_topics() -> [TopicSpec; 2] {
    [
        TopicSpec::new(topics::EPISODE_REQUEST, "furuta_msgs/msg/EpisodeRequest", topics::EPISODE),
        TopicSpec::new(topics::EPISODE_RESULT, "furuta_msgs/msg/EpisodeResult", topics::EPISODE),
    ]
}

/// The loop's streams it judges them from.
fn loop_topics() -> [TopicSpec; 2] {
    [
        TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
        TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP),
    ]
}

/// The rig-seconds of the resets before the evaluation's episodes, as the rig reported them;
/// forgets that candidate's records.
fn take_resets(resets: &mut BTreeMap<(u32, u32), f64>, evaluator: &CandidateEvaluator) -> f64 {
    let candidate = evaluator.candidate_id();
    // fold from +0.0: a float `sum` of nothing is −0.0, which the JSON would show.
    let total = evaluator.episode_ids().filter_map(|id| resets.get(&(candidate, id))).fold(0.0, |a, b| a + b);
    resets.retain(|&(c, _), _| c != candidate);
    total
}

fn rejected(candidate: &Candidate) -> Evaluation {
    Evaluation { candidate_id: candidate.candidate_id, gains: candidate.gains, robustness_kind: "rejected".into(), ..Default::default() }
}

impl Node for EvaluatorNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface {
            publishes: [
                episode_topics().as_slice(),
                &[
                    TopicSpec::new(topics::EVALUATION, "furuta_msgs/msg/Evaluation", topics::OPTIMIZATION),
                    TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT),
                ],
            ]
            .concat(),
            subscribes: [
                &[
                    TopicSpec::new(topics::CANDIDATE, "furuta_msgs/msg/Candidate", topics::OPTIMIZATION),
                    // The rig's `rig time` records (its resets); every other status is ignored.
                    TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT),
                ],
                loop_topics().as_slice(),
            ]
            .concat(),
        }
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::Candidate(candidate) => {
                self.queue.push_back(candidate.clone());
                self.advance(ctx);
            }
            Message::QubeState(state) => {
                let Some(episode) = self.current.as_mut().and_then(|c| c.episode.as_mut()) else { return Ok(()) };
                if episode.on_state(state).map_err(|e| NodeError::new(&self.name, e.to_string()))? {
                    self.finish(ctx);
                }
            }
            Message::QubeCommand(command) => {
                let Some(episode) = self.current.as_mut().and_then(|c| c.episode.as_mut()) else { return Ok(()) };
                if episode.on_command(command).map_err(|e| NodeError::new(&self.name, e.to_string()))? {
                    self.finish(ctx);
                }
            }
            Message::DiagnosticArray(array) => {
                for record in array.status.iter().filter_map(RigTime::parse) {
                    // Only for candidates this node has (a record of another rig's is not ours).
                    let ours = self.current.as_ref().is_some_and(|c| c.evaluator.candidate_id() == record.candidate_id)
                        || self.queue.iter().any(|c| c.candidate_id == record.candidate_id);
                    if ours {
                        *self.resets.entry((record.candidate_id, record.episode_id)).or_default() += record.reset_s;
                    }
                }
            }
            other => return Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_msgs::{QubeCommand, QubeState};
    use furuta_runtime::Probe;

    /// The evaluation's rig time: its episodes' samples, and the resets its rig reported for them.
    #[test]
    fn an_evaluation_counts_its_episode_samples_and_the_resets_its_rig_reported() {
        let cfg = EvaluatorConfig { performance_episodes: 3, episode_duration: 0.02, ..EvaluatorConfig::default() };
        let ts = cfg.sample_period();
        let mut node = EvaluatorNode::new("/rig1/evaluator", cfg, RobustnessKind::None, "standard").unwrap();
        let mut probe = Probe::default();
        let candidate = Candidate { candidate_id: 7, gains: [0.35, -19.7, 0.79, -1.24], method: "mobo".into() };
        node.on_message("", &candidate.into(), &mut probe).unwrap();
        let rig_time = |candidate_id, episode_id, reset_s| -> Message {
            let record = RigTime { candidate_id, episode_id, reset_s, ..Default::default() };
            DiagnosticArray { header: Header::default(), status: vec![record.status("/rig1/plant", "twin")] }.into()
        };
        let mut fed = 0;
        for (k, reset_s) in [1.25, 0.5, 2.0].into_iter().enumerate() {
            let request = probe.messages().rev().find_map(|m| if let Message::EpisodeRequest(r) = m { Some(r.clone()) } else { None });
            let id = request.expect("a request").episode_id;
            node.on_message("", &rig_time(7, id, reset_s), &mut probe).unwrap();
            // Another candidate's record (another rig's) is not this evaluation's.
            node.on_message("", &rig_time(8, id, 100.0), &mut probe).unwrap();
            // The first episode fails at step 4; the others run their 10 samples.
            let last = if k == 0 { 4 } else { 10 };
            for step in 0..=last {
                let status = match (k, step) {
                    (0, 4) => QubeState::STATUS_FAILED,
                    (_, 10) => QubeState::STATUS_DONE,
                    _ => QubeState::STATUS_RUNNING,
                };
                let beta = if status == QubeState::STATUS_FAILED { 1.0 } else { 0.0 };
                node.on_message("", &QubeState { episode_id: id, step, beta, status, ..Default::default() }.into(), &mut probe).unwrap();
                if status == QubeState::STATUS_RUNNING {
                    fed += 1;
                    node.on_message("", &QubeCommand { episode_id: id, step, ..Default::default() }.into(), &mut probe).unwrap();
                }
            }
        }
        let evaluation = probe.messages().find_map(|m| if let Message::Evaluation(e) = m { Some(e.clone()) } else { None });
        let evaluation = evaluation.expect("the evaluation");
        assert_eq!(fed, 4 + 10 + 10);
        assert!((evaluation.reset_time - 3.75).abs() < 1e-12, "{evaluation:?}");
        // Steps run: the failed episode's 5 (its failing sample included), then 10 and 10.
        assert!((evaluation.episode_time - 25.0 * ts).abs() < 1e-12, "{evaluation:?}");
        assert_eq!(evaluation.rig, "/rig1/evaluator");
    }

    #[test]
    fn an_evaluation_abandoned_after_too_many_faults_still_counts_its_episodes() {
        let cfg = EvaluatorConfig::default();
        let attempts = cfg.max_fault_retries + 1;
        let mut node = EvaluatorNode::new("evaluator", cfg, RobustnessKind::Gain, "standard").unwrap();
        let mut probe = Probe::default();
        let candidate = Candidate { candidate_id: 7, gains: [0.35, -19.7, 0.79, -1.24], method: "mobo".into() };
        node.on_message("", &candidate.into(), &mut probe).unwrap();
        // Every episode the evaluator asks for ends in a communication fault at its first sample.
        for _ in 0..attempts {
            let Some(Message::EpisodeRequest(request)) = probe.messages().rev().find(|m| matches!(m, Message::EpisodeRequest(_))).cloned()
            else {
                panic!("no request")
            };
            let fault = QubeState { episode_id: request.episode_id, step: 0, status: QubeState::STATUS_COMM_FAULT, ..Default::default() };
            node.on_message("", &fault.into(), &mut probe).unwrap();
        }
        let requests = probe.messages().filter(|m| matches!(m, Message::EpisodeRequest(_))).count() as u32;
        let evaluation = probe.messages().find_map(|m| if let Message::Evaluation(e) = m { Some(e.clone()) } else { None });
        let evaluation = evaluation.expect("the optimiser is answered");
        assert_eq!((evaluation.robustness_kind.as_str(), evaluation.candidate_id), ("failed", 7));
        assert_eq!((evaluation.episodes, requests), (attempts, attempts), "every requested episode is counted");
    }
}
