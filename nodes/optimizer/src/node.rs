//! The optimizer node shell: sends a candidate to every free rig, observes each evaluation as it
//! comes back, publishes the Pareto front (all observations, the front among non-outliers, the
//! elbow), and sends the freed rig the next candidate, until the configured budget is spent. A
//! suggestion made while other candidates are out takes them into account (the optimiser's Kriging
//! believer). After every observation and every dispatch it can checkpoint its whole state, the
//! candidates still out included, so a run killed at any point resumes with no evaluation lost or
//! repeated: the candidates out are sent again, and each suggestion is a pure function of the
//! state. A rig reported lost on `/diagnostics` hands its candidate to another rig.

use std::collections::VecDeque;
use std::path::PathBuf;

use furuta_msgs::rig_time::RigLost;
use furuta_msgs::{Candidate, DiagnosticArray, DiagnosticStatus, Evaluation, Header, KeyValue, Message, ParetoFront, ParetoPoint, Time};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use serde::{Deserialize, Serialize};
use tracing::{error, info, warn};

use crate::{Optimizer, OptimizerState, hypervolume, knee_index, pareto_indices};

/// Everything the node keeps beyond the optimiser's own state: per-observation metadata.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub objectives: Vec<f64>,
    /// The evaluation as the evaluator sent it.
    pub evaluation: Evaluation,
}

/// An evaluation attempt that is not data: the evaluator abandoned it (its episodes kept faulting).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AbandonedAttempt {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    /// Episodes it ran before it was abandoned (faulted ones included).
    pub episodes: u32,
    /// Observations made before it (where it falls in the run).
    pub after_observations: usize,
    pub reason: String,
    /// Rig-seconds it used all the same, and on which rig (0, 0, "" in older checkpoints).
    #[serde(default)]
    pub episode_time: f64,
    #[serde(default)]
    pub reset_time: f64,
    #[serde(default)]
    pub rig: String,
}

/// Rig time of one rig, or of them all: rig-seconds on the rigs' own clocks (simulated seconds on
/// a simulated rig), abandoned attempts included (they used the rig all the same).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RigTimeRow {
    /// The evaluator's node name ("" for the total, or for checkpoints written before rigs were named).
    pub rig: String,
    pub episode_s: f64,
    pub reset_s: f64,
    pub rig_s: f64,
    /// Observations (abandoned attempts not counted).
    pub evaluations: usize,
    pub abandoned: usize,
}

impl RigTimeRow {
    fn add(&mut self, episode_s: f64, reset_s: f64, observation: bool) {
        self.episode_s += episode_s;
        self.reset_s += reset_s;
        self.rig_s = self.episode_s + self.reset_s;
        if observation {
            self.evaluations += 1;
        } else {
            self.abandoned += 1;
        }
    }
}

impl Checkpoint {
    /// The total rig time and each rig's, rigs in the order they first answered.
    pub fn rig_time(&self) -> (RigTimeRow, Vec<RigTimeRow>) {
        rig_time(&self.observations, &self.abandoned)
    }
}

fn rig_time(observations: &[Observation], abandoned: &[AbandonedAttempt]) -> (RigTimeRow, Vec<RigTimeRow>) {
    let mut total = RigTimeRow::default();
    let mut rigs: Vec<RigTimeRow> = Vec::new();
    let entries = observations
        .iter()
        .map(|o| (&o.evaluation.rig, o.evaluation.episode_time, o.evaluation.reset_time, true))
        .chain(abandoned.iter().map(|a| (&a.rig, a.episode_time, a.reset_time, false)));
    for (rig, episode_s, reset_s, observation) in entries {
        total.add(episode_s, reset_s, observation);
        let row = match rigs.iter().position(|r| &r.rig == rig) {
            Some(i) => &mut rigs[i],
            None => {
                rigs.push(RigTimeRow { rig: rig.clone(), ..Default::default() });
                rigs.last_mut().expect("just pushed")
            }
        };
        row.add(episode_s, reset_s, observation);
    }
    (total, rigs)
}

/// The node's checkpoint: the optimiser state plus the observation records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub optimizer: OptimizerState,
    pub observations: Vec<Observation>,
    pub method_name: String,
    /// Attempts that are not data (older checkpoints have none).
    #[serde(default)]
    pub abandoned: Vec<AbandonedAttempt>,
    /// Candidates sent and not yet evaluated, in the order they were sent: `--resume` sends them
    /// again before any new one (older checkpoints have none).
    #[serde(default)]
    pub pending: Vec<PendingCandidate>,
}

/// A candidate sent to a rig and not yet evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PendingCandidate {
    /// The rig's namespace ("" for the one rig at the graph's root; "" too for one waiting for a
    /// free rig).
    pub rig: String,
    pub candidate: Candidate,
}

/// One rig as the optimizer sees it.
#[derive(Debug, Clone)]
struct RigSlot {
    /// `/rig1`, or "" for one rig at the graph's root (today's topic names).
    namespace: String,
    candidate_topic: String,
    evaluation_topic: String,
    /// The candidate it is evaluating.
    busy: Option<Candidate>,
    /// Why it was reported lost (it gets no candidate again).
    lost: Option<String>,
}

impl RigSlot {
    fn new(namespace: &str) -> Self {
        Self {
            namespace: namespace.to_string(),
            candidate_topic: topics::in_namespace(namespace, topics::CANDIDATE),
            evaluation_topic: topics::in_namespace(namespace, topics::EVALUATION),
            busy: None,
            lost: None,
        }
    }
}

/// A rig namespace as the optimizer takes it: `/name` (ROS name characters), no trailing slash.
pub fn check_rig_namespace(namespace: &str) -> Result<(), String> {
    let ok = namespace.strip_prefix('/').is_some_and(|rest| rest.split('/').all(topics::valid_base_name));
    if ok { Ok(()) } else { Err(format!("rig namespace `{namespace}`: expected /name, e.g. /rig1")) }
}

/// The objective vector of an evaluation for the optimiser: normalised performance, then (MOBO)
/// each normalised margin (`margins`; an evaluation without them has `robustness` as its one
/// margin). A rejected or failed evaluation, or a missing margin, scores 0.
pub fn objectives(evaluation: &Evaluation, count: usize) -> Vec<f64> {
    let single = [evaluation.robustness];
    let margins = if evaluation.margins.is_empty() { &single[..] } else { &evaluation.margins[..] };
    std::iter::once(evaluation.performance)
        .chain(margins.iter().copied())
        .chain(std::iter::repeat(0.0))
        .take(count)
        .map(|v| if v.is_finite() { v } else { 0.0 })
        .collect()
}

/// Why an optimizer node of this process stopped its run early, if one did (a node process's exit
/// code reports it).
static STOPPED: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// The reason an optimizer node of this process stopped the training (too many abandoned
/// evaluations), if any.
pub fn stopped_run() -> Option<&'static str> {
    STOPPED.get().map(String::as_str)
}

/// The `robustness_kind` of an evaluation the evaluator abandoned.
pub const ABANDONED_KIND: &str = "failed";

pub struct OptimizerNode {
    name: String,
    optimizer: Optimizer,
    observations: Vec<Observation>,
    /// "mobo-gm", "mobo-dm", "scalar-bo", … as published in candidates.
    method_name: String,
    objective_names: Vec<String>,
    rigs: Vec<RigSlot>,
    /// Candidates to send before any new one: a lost rig's, and those out when the checkpoint
    /// this run resumed from was written.
    waiting: VecDeque<Candidate>,
    checkpoint: Option<PathBuf>,
    /// Called after each observation (progress display), with the node's view.
    progress: Option<ProgressFn>,
    abandoned: Vec<AbandonedAttempt>,
    /// Abandoned evaluations since the last observation.
    abandoned_in_a_row: usize,
    /// Why the node stopped the run before its budget was spent.
    stopped: Option<String>,
}

/// The progress callback of a training run.
pub type ProgressFn = Box<dyn FnMut(&Progress)>;

/// What the progress callback sees after each observation.
#[derive(Debug, Clone)]
pub struct Progress {
    pub observed: usize,
    pub budget: usize,
    pub hypervolume: f64,
    pub fit_s: f64,
    pub acq_s: f64,
}

impl std::fmt::Debug for OptimizerNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OptimizerNode").field("name", &self.name).field("observed", &self.observations.len()).finish()
    }
}

impl OptimizerNode {
    pub fn new(name: &str, optimizer: Optimizer, method_name: &str, objective_names: Vec<String>) -> Self {
        Self {
            name: name.to_string(),
            optimizer,
            observations: Vec::new(),
            method_name: method_name.to_string(),
            objective_names,
            rigs: vec![RigSlot::new("")],
            waiting: VecDeque::new(),
            checkpoint: None,
            progress: None,
            abandoned: Vec::new(),
            abandoned_in_a_row: 0,
            stopped: None,
        }
    }

    /// Continue from a checkpoint file written by an earlier run.
    pub fn resume(name: &str, checkpoint: Checkpoint, objective_names: Vec<String>) -> Result<Self, crate::OptError> {
        let optimizer = Optimizer::from_state(checkpoint.optimizer)?;
        let mut node = Self::new(name, optimizer, &checkpoint.method_name, objective_names);
        node.observations = checkpoint.observations;
        node.abandoned = checkpoint.abandoned;
        node.waiting = checkpoint.pending.into_iter().map(|p| p.candidate).collect();
        Ok(node)
    }

    /// Serve these rigs (namespaces `/rig1`, …: candidates on `/rigK/optimizer/candidate`,
    /// evaluations from `/rigK/evaluator/evaluation`) instead of the one rig at the graph's root.
    pub fn with_rigs(mut self, namespaces: &[String]) -> Result<Self, crate::OptError> {
        for (i, ns) in namespaces.iter().enumerate() {
            check_rig_namespace(ns).map_err(crate::OptError::Config)?;
            if namespaces[..i].contains(ns) {
                return Err(crate::OptError::Config(format!("rig namespace `{ns}` given twice")));
            }
        }
        if namespaces.is_empty() {
            return Err(crate::OptError::Config("no rig to serve".into()));
        }
        self.rigs = namespaces.iter().map(|ns| RigSlot::new(ns)).collect();
        Ok(self)
    }
    /// Write the checkpoint here (atomically) after every observation.
    pub fn with_checkpoint(mut self, path: PathBuf) -> Self {
        self.checkpoint = Some(path);
        self
    }

    pub fn with_progress(mut self, progress: ProgressFn) -> Self {
        self.progress = Some(progress);
        self
    }

    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    pub fn optimizer(&self) -> &Optimizer {
        &self.optimizer
    }

    /// Evaluation attempts that were not used as data, in order.
    pub fn abandoned(&self) -> &[AbandonedAttempt] {
        &self.abandoned
    }

    /// Why the node stopped the run before its budget was spent (too many abandoned evaluations).
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    pub fn checkpoint_data(&self) -> Checkpoint {
        Checkpoint {
            optimizer: self.optimizer.state().clone(),
            observations: self.observations.clone(),
            method_name: self.method_name.clone(),
            abandoned: self.abandoned.clone(),
            pending: self.pending().collect(),
        }
    }

    /// The candidates out (on a rig, or waiting for one), in the order they were sent.
    fn pending(&self) -> impl Iterator<Item = PendingCandidate> + '_ {
        let mut out: Vec<PendingCandidate> = self
            .rigs
            .iter()
            .filter_map(|r| r.busy.clone().map(|candidate| PendingCandidate { rig: r.namespace.clone(), candidate }))
            .chain(self.waiting.iter().map(|c| PendingCandidate { rig: String::new(), candidate: c.clone() }))
            .collect();
        out.sort_by_key(|p| p.candidate.candidate_id);
        out.into_iter()
    }

    fn budget(&self) -> usize {
        let c = self.optimizer.config();
        c.n_init + c.iterations
    }

    /// The front message: every observation, the front among the non-outliers, and the elbow.
    pub fn front_message(&self) -> ParetoFront {
        let reference = &self.optimizer.config().reference_point;
        let kept: Vec<usize> = (0..self.observations.len()).filter(|&i| !self.observations[i].evaluation.outlier).collect();
        let values: Vec<Vec<f64>> = kept.iter().map(|&i| self.observations[i].objectives.clone()).collect();
        let front: Vec<usize> = pareto_indices(&values).into_iter().map(|k| kept[k]).collect();
        let front_values: Vec<Vec<f64>> = front.iter().map(|&i| self.observations[i].objectives.clone()).collect();
        let elbow = knee_index(&front_values).map(|k| self.observations[front[k]].candidate_id).unwrap_or(u32::MAX);
        ParetoFront {
            iteration: self.observations.len() as u32,
            hypervolume: hypervolume(&values, reference),
            objective_names: self.objective_names.clone(),
            points: self
                .observations
                .iter()
                .enumerate()
                .map(|(i, o)| ParetoPoint {
                    candidate_id: o.candidate_id,
                    gains: o.gains,
                    objectives: o.objectives.clone(),
                    on_front: front.contains(&i),
                    outlier: o.evaluation.outlier,
                })
                .collect(),
            elbow_candidate_id: elbow,
        }
    }

    /// Give every free rig a candidate (a waiting one first, else a new suggestion that takes the
    /// candidates out into account), stop the run once the budget is observed, and checkpoint.
    fn dispatch(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if self.optimizer.finished() {
            info!(node = %self.name, observed = self.observations.len(), "budget spent");
            self.save_checkpoint();
            ctx.request_shutdown();
            return Ok(());
        }
        for rig in 0..self.rigs.len() {
            if self.rigs[rig].busy.is_some() || self.rigs[rig].lost.is_some() {
                continue;
            }
            let candidate = match self.waiting.pop_front() {
                Some(candidate) => candidate,
                None => {
                    let out: Vec<Vec<f64>> = self.pending().map(|p| p.candidate.gains.to_vec()).collect();
                    if self.observations.len() + out.len() >= self.budget() {
                        break;
                    }
                    let theta =
                        self.optimizer.suggest_with_pending(&out).map_err(|e| NodeError::new(&self.name, format!("suggest: {e}")))?;
                    let gains: [f64; 4] = theta.try_into().map_err(|t: Vec<f64>| {
                        NodeError::new(&self.name, format!("the optimiser has {} inputs, the controller takes 4", t.len()))
                    })?;
                    // Ids in the order sent: every candidate sent is either observed or out.
                    let candidate_id = (self.observations.len() + out.len()) as u32;
                    Candidate { candidate_id, gains, method: self.method_name.clone() }
                }
            };
            ctx.publish(&self.rigs[rig].candidate_topic, candidate.clone().into());
            self.rigs[rig].busy = Some(candidate);
        }
        self.save_checkpoint();
        if self.rigs.iter().all(|r| r.lost.is_some()) {
            let reasons: Vec<String> = self.rigs.iter().map(|r| format!("{}: {}", r.namespace, r.lost.as_deref().unwrap_or(""))).collect();
            self.stop(ctx, format!("training stopped: every rig was lost ({})", reasons.join("; ")));
        }
        Ok(())
    }

    /// Stop the run before its budget is spent: the cause is logged, kept, and the exit code's.
    fn stop(&mut self, ctx: &mut dyn Context, why: String) {
        error!(node = %self.name, "{why}");
        let _ = STOPPED.set(why.clone());
        self.stopped = Some(why);
        ctx.request_shutdown();
    }

    /// A rig reported lost: its candidate goes to the next free rig (before any new one), and an
    /// evaluation it might still send is not taken.
    fn on_rig_lost(&mut self, lost: &RigLost, ctx: &mut dyn Context) -> Result<(), NodeError> {
        let Some(rig) = self.rigs.iter().position(|r| r.namespace == lost.rig && r.lost.is_none()) else {
            return Ok(());
        };
        warn!(node = %self.name, rig = %lost.rig, reason = %lost.reason, "rig lost: its candidate goes to another rig");
        self.rigs[rig].lost = Some(lost.reason.clone());
        if let Some(candidate) = self.rigs[rig].busy.take() {
            self.waiting.push_front(candidate);
        }
        if self.stopped.is_some() {
            return Ok(());
        }
        self.dispatch(ctx)
    }

    /// An abandoned evaluation: recorded, never observed; the same candidate is tried again
    /// unless the policy says the rig is broken, then the run stops with the cause.
    fn on_abandoned(&mut self, rig: usize, evaluation: &Evaluation, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.abandoned_in_a_row += 1;
        let reason = format!(
            "abandoned by the evaluator after {} episodes: its episodes kept faulting past max_fault_retries (a rig or \
             communication fault, not the candidate's result)",
            evaluation.episodes
        );
        self.abandoned.push(AbandonedAttempt {
            candidate_id: evaluation.candidate_id,
            gains: evaluation.gains,
            episodes: evaluation.episodes,
            after_observations: self.observations.len(),
            reason,
            episode_time: evaluation.episode_time,
            reset_time: evaluation.reset_time,
            rig: evaluation.rig.clone(),
        });
        self.publish_rig_time(ctx);
        self.save_checkpoint();
        let policy = &self.optimizer.config().abandoned;
        let attempts = self.observations.len() + self.abandoned.len();
        let share = self.abandoned.len() as f64 / attempts as f64;
        let stop = if self.abandoned_in_a_row >= policy.max_in_a_row {
            Some(format!(
                "{} evaluations in a row were abandoned (abandoned.max_in_a_row = {})",
                self.abandoned_in_a_row, policy.max_in_a_row
            ))
        } else if attempts >= policy.min_attempts && share > policy.max_fraction {
            Some(format!(
                "{} of {attempts} evaluation attempts were abandoned ({:.0} % > abandoned.max_fraction = {:.0} %)",
                self.abandoned.len(),
                share * 100.0,
                policy.max_fraction * 100.0
            ))
        } else {
            None
        };
        if let Some(why) = stop {
            // The candidate stays out: --resume sends it again.
            self.stop(ctx, format!("training stopped: {why}; the rig's faults are on /diagnostics and in the log"));
            return Ok(());
        }
        warn!(node = %self.name, candidate = evaluation.candidate_id, "evaluation abandoned: not data; trying the candidate again");
        let slot = &self.rigs[rig];
        let candidate = slot.busy.clone().expect("checked by on_message");
        ctx.publish(&slot.candidate_topic, candidate.into());
        Ok(())
    }

    /// The training's rig time so far on /diagnostics: the total, then one status per rig.
    fn publish_rig_time(&self, ctx: &mut dyn Context) {
        let (total, rigs) = rig_time(&self.observations, &self.abandoned);
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        let status = |name: String, row: &RigTimeRow| DiagnosticStatus {
            level: DiagnosticStatus::OK,
            name,
            message: format!("{:.1} rig-s over {} evaluations ({} abandoned)", row.rig_s, row.evaluations, row.abandoned),
            hardware_id: String::new(),
            values: vec![
                kv("rig_s", format!("{:.3}", row.rig_s)),
                kv("episode_s", format!("{:.3}", row.episode_s)),
                kv("reset_s", format!("{:.3}", row.reset_s)),
                kv("evaluations", row.evaluations.to_string()),
                kv("abandoned", row.abandoned.to_string()),
            ],
        };
        let mut statuses = vec![status(format!("{}: training rig time", self.name), &total)];
        statuses.extend(rigs.iter().map(|r| status(format!("{}: rig time of {}", self.name, r.rig), r)));
        let header = Header { stamp: Time::from_nanos(ctx.now_ns()), frame_id: String::new() };
        ctx.publish(topics::DIAGNOSTICS, DiagnosticArray { header, status: statuses }.into());
    }

    fn save_checkpoint(&self) {
        let Some(path) = &self.checkpoint else { return };
        let text = match serde_json::to_string(&self.checkpoint_data()) {
            Ok(text) => text,
            Err(e) => return error!(node = %self.name, "checkpoint not serialisable: {e}"),
        };
        // Temp file + rename: a crash mid-write leaves the previous checkpoint intact.
        let tmp = path.with_extension("json.tmp");
        if let Err(e) = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path)) {
            error!(node = %self.name, "cannot write checkpoint {}: {e}", path.display());
        }
    }
}

impl Node for OptimizerNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        let mut publishes: Vec<TopicSpec> =
            self.rigs.iter().map(|r| TopicSpec::new(&r.candidate_topic, "furuta_msgs/msg/Candidate", topics::OPTIMIZATION)).collect();
        publishes.push(TopicSpec::new(topics::PARETO_FRONT, "furuta_msgs/msg/ParetoFront", topics::LATCHED));
        publishes.push(TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT));
        let mut subscribes: Vec<TopicSpec> =
            self.rigs.iter().map(|r| TopicSpec::new(&r.evaluation_topic, "furuta_msgs/msg/Evaluation", topics::OPTIMIZATION)).collect();
        // Rig-lost records.
        subscribes.push(TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT));
        Interface { publishes, subscribes }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if !self.observations.is_empty() {
            ctx.publish(topics::PARETO_FRONT, self.front_message().into());
        }
        self.dispatch(ctx)
    }

    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Message::DiagnosticArray(array) = message {
            for lost in array.status.iter().filter_map(RigLost::parse) {
                self.on_rig_lost(&lost, ctx)?;
            }
            return Ok(());
        }
        let Message::Evaluation(evaluation) = message else {
            return Err(NodeError::new(&self.name, format!("unexpected {}", message.type_name())));
        };
        if self.stopped.is_some() {
            return Ok(());
        }
        let Some(rig) = self.rigs.iter().position(|r| r.evaluation_topic == topic) else {
            return Err(NodeError::new(&self.name, format!("an evaluation on {topic}, which is no rig's")));
        };
        let slot = &self.rigs[rig];
        if slot.lost.is_some() {
            warn!(node = %self.name, rig = %slot.namespace, candidate = evaluation.candidate_id, "evaluation from a rig reported lost: ignored (its candidate went to another rig)");
            return Ok(());
        }
        let Some(pending) = slot.busy.clone() else {
            warn!(node = %self.name, candidate = evaluation.candidate_id, "evaluation with no candidate pending: ignored");
            return Ok(());
        };
        if evaluation.candidate_id != pending.candidate_id || evaluation.gains != pending.gains {
            warn!(node = %self.name, candidate = evaluation.candidate_id, expected = pending.candidate_id, "evaluation of another candidate: ignored");
            return Ok(());
        }
        if evaluation.robustness_kind == ABANDONED_KIND {
            return self.on_abandoned(rig, evaluation, ctx);
        }
        self.abandoned_in_a_row = 0;
        let y = objectives(evaluation, self.optimizer.config().objectives);
        self.optimizer.observe(&pending.gains, &y).map_err(|e| NodeError::new(&self.name, format!("observe: {e}")))?;
        self.observations.push(Observation {
            candidate_id: evaluation.candidate_id,
            gains: evaluation.gains,
            objectives: y,
            evaluation: evaluation.clone(),
        });
        self.rigs[rig].busy = None;
        let front = self.front_message();
        let budget = self.budget();
        if let Some(progress) = &mut self.progress {
            let timing = self.optimizer.last_timing();
            progress(&Progress {
                observed: self.observations.len(),
                budget,
                hypervolume: front.hypervolume,
                fit_s: timing.fit_s,
                acq_s: timing.acq_s,
            });
        }
        ctx.publish(topics::PARETO_FRONT, front.into());
        self.publish_rig_time(ctx);
        // Checkpoints too (the observation and what is out).
        self.dispatch(ctx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::OptimizerConfig;
    use furuta_runtime::Probe;

    fn candidates(p: &Probe) -> Vec<Candidate> {
        p.messages().filter_map(|m| if let Message::Candidate(c) = m { Some(c.clone()) } else { None }).collect()
    }

    fn evaluation(c: &Candidate, kind: &str, performance: f64) -> Message {
        Evaluation {
            candidate_id: c.candidate_id,
            gains: c.gains,
            performance,
            robustness: performance,
            robustness_kind: kind.into(),
            episodes: 7,
            ..Default::default()
        }
        .into()
    }

    fn node(cfg: OptimizerConfig) -> OptimizerNode {
        OptimizerNode::new("optimizer", Optimizer::new(cfg).unwrap(), "mobo-gm", vec!["performance".into(), "gain_margin".into()])
    }

    /// The training's rig time over two rigs, an abandoned attempt included, summed by hand; and
    /// the last `/diagnostics` the node published says the same.
    #[test]
    fn rig_time_sums_each_rig_and_the_abandoned_attempts_and_goes_on_diagnostics() {
        let mut n = node(OptimizerConfig { n_init: 4, iterations: 0, ..Default::default() });
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        // (rig, kind, episode s, reset s) of the answers, in order; the abandoned one is tried again.
        let answers = [
            ("/rig1/evaluator", "gain", 50.0, 20.0),
            ("/rig2/evaluator", "gain", 40.0, 30.5),
            ("/rig1/evaluator", ABANDONED_KIND, 7.5, 2.0),
            ("/rig1/evaluator", "gain", 10.0, 1.0),
        ];
        for (rig, kind, episode_time, reset_time) in answers {
            let c = candidates(&p).last().unwrap().clone();
            let Message::Evaluation(e) = evaluation(&c, kind, 0.5) else { unreachable!() };
            let e = Evaluation { rig: rig.into(), episode_time, reset_time, ..e };
            n.on_message(topics::EVALUATION, &e.into(), &mut p).unwrap();
        }
        let (total, rigs) = n.checkpoint_data().rig_time();
        assert_eq!((total.episode_s, total.reset_s, total.rig_s), (107.5, 53.5, 161.0));
        assert_eq!((total.evaluations, total.abandoned), (3, 1));
        assert_eq!(rigs.iter().map(|r| r.rig.as_str()).collect::<Vec<_>>(), ["/rig1/evaluator", "/rig2/evaluator"]);
        assert_eq!((rigs[0].rig_s, rigs[0].evaluations, rigs[0].abandoned), (90.5, 2, 1));
        assert_eq!((rigs[1].rig_s, rigs[1].evaluations, rigs[1].abandoned), (70.5, 1, 0));
        let last = p.messages().rev().find_map(|m| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None }).unwrap();
        let value = |i: usize, key: &str| last.status[i].values.iter().find(|kv| kv.key == key).unwrap().value.clone();
        assert_eq!(last.status.len(), 3, "the total and one status per rig");
        assert_eq!((value(0, "rig_s"), value(0, "evaluations"), value(0, "abandoned")), ("161.000".into(), "3".into(), "1".into()));
        assert_eq!(value(2, "rig_s"), "70.500");
    }

    fn rigs(cfg: OptimizerConfig, names: &[&str]) -> OptimizerNode {
        node(cfg).with_rigs(&names.iter().map(|n| n.to_string()).collect::<Vec<_>>()).unwrap()
    }

    /// (topic, candidate) of every candidate published, in order.
    fn sent(p: &Probe) -> Vec<(String, Candidate)> {
        p.out.iter().filter_map(|(t, m)| if let Message::Candidate(c) = m { Some((t.clone(), c.clone())) } else { None }).collect()
    }

    fn answer(n: &mut OptimizerNode, p: &mut Probe, rig: &str, c: &Candidate, performance: f64) {
        let Message::Evaluation(e) = evaluation(c, "gain", performance) else { unreachable!() };
        let e = Evaluation { rig: format!("{rig}/evaluator"), ..e };
        n.on_message(&format!("{rig}{}", topics::EVALUATION), &e.into(), p).unwrap();
    }

    #[test]
    fn every_rig_gets_a_candidate_and_a_freed_rig_the_next_with_the_others_still_out() {
        let mut n = rigs(OptimizerConfig { n_init: 5, iterations: 0, ..Default::default() }, &["/rig1", "/rig2"]);
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let first = sent(&p);
        assert_eq!(
            first.iter().map(|(t, c)| (t.as_str(), c.candidate_id)).collect::<Vec<_>>(),
            [("/rig1/optimizer/candidate", 0), ("/rig2/optimizer/candidate", 1)]
        );
        // The design's points in the order sent, whatever order they come back in.
        let config = n.optimizer().config().clone();
        let sobol = crate::sobol::Sobol::scrambled(4, config.seed).unwrap();
        let in_box = |k: u64| -> Vec<f64> { sobol.point(k).iter().zip(&config.bounds).map(|(u, b)| b[0] + u * (b[1] - b[0])).collect() };
        assert_eq!(first[1].1.gains.to_vec(), in_box(1));
        answer(&mut n, &mut p, "/rig2", &first[1].1, 0.4);
        assert_eq!(sent(&p)[2].0, "/rig2/optimizer/candidate", "the freed rig gets the next");
        assert_eq!(sent(&p)[2].1.candidate_id, 2);
        assert_eq!(sent(&p)[2].1.gains.to_vec(), in_box(2), "point 2: points 0 (out) and 1 (observed) are taken");
        // Rig 1's candidate answered on rig 2's topic is not rig 2's: ignored.
        answer(&mut n, &mut p, "/rig2", &first[0].1, 0.9);
        assert_eq!(n.observations().len(), 1);
        answer(&mut n, &mut p, "/rig1", &first[0].1, 0.5);
        let pending: Vec<(String, u32)> = n.checkpoint_data().pending.iter().map(|q| (q.rig.clone(), q.candidate.candidate_id)).collect();
        assert_eq!(pending, [("/rig2".to_string(), 2), ("/rig1".to_string(), 3)], "the checkpoint keeps what is out");
        for (rig, c) in [("/rig2", sent(&p)[2].1.clone()), ("/rig1", sent(&p)[3].1.clone())] {
            answer(&mut n, &mut p, rig, &c, 0.5);
        }
        // Budget 5: the last one goes out, nothing more.
        assert_eq!(sent(&p).len(), 5);
        let last = sent(&p)[4].clone();
        answer(&mut n, &mut p, last.0.trim_end_matches(topics::CANDIDATE), &last.1, 0.5);
        assert!(n.optimizer().finished());
        let mut ids: Vec<u32> = n.observations().iter().map(|o| o.candidate_id).collect();
        ids.sort();
        assert_eq!(ids, [0, 1, 2, 3, 4], "each candidate observed once");
        assert!(n.checkpoint_data().pending.is_empty());
    }

    #[test]
    fn a_lost_rig_hands_its_candidate_to_the_next_free_rig_and_is_not_heard_again() {
        let mut n = rigs(OptimizerConfig { n_init: 6, iterations: 0, ..Default::default() }, &["/rig1", "/rig2"]);
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let (c0, c1) = (sent(&p)[0].1.clone(), sent(&p)[1].1.clone());
        let lost = RigLost { rig: "/rig1".into(), reason: "/rig1/plant exited (signal: 9)".into() };
        let diagnostics = |lost: &RigLost| DiagnosticArray { header: Header::default(), status: vec![lost.status()] }.into();
        n.on_message(topics::DIAGNOSTICS, &diagnostics(&lost), &mut p).unwrap();
        assert_eq!(sent(&p).len(), 2, "no rig is free: candidate 0 waits");
        assert_eq!(n.checkpoint_data().pending.len(), 2, "and is still out");
        answer(&mut n, &mut p, "/rig2", &c1, 0.4);
        assert_eq!(sent(&p)[2], ("/rig2/optimizer/candidate".to_string(), c0.clone()), "rig 1's candidate, not a new one");
        // The lost rig's late answer is not taken; rig 2's is.
        answer(&mut n, &mut p, "/rig1", &c0, 0.9);
        assert_eq!(n.observations().len(), 1);
        answer(&mut n, &mut p, "/rig2", &c0, 0.3);
        assert_eq!(n.observations().iter().map(|o| (o.candidate_id, o.objectives[0])).collect::<Vec<_>>(), [(1, 0.4), (0, 0.3)]);
        assert_eq!(sent(&p)[3].1.candidate_id, 2);
        // The last rig lost: the run stops with both causes; candidate 2 stays out for --resume.
        n.on_message(topics::DIAGNOSTICS, &diagnostics(&RigLost { rig: "/rig2".into(), reason: "stalled".into() }), &mut p).unwrap();
        let why = n.stopped().expect("no rig left");
        assert!(why.contains("every rig was lost") && why.contains("/rig1: /rig1/plant exited") && why.contains("/rig2: stalled"), "{why}");
        assert_eq!(n.checkpoint_data().pending.iter().map(|q| q.candidate.candidate_id).collect::<Vec<_>>(), [2]);
    }

    #[test]
    fn a_resumed_run_sends_the_candidates_that_were_out_first() {
        let cfg = OptimizerConfig { n_init: 6, iterations: 0, ..Default::default() };
        let mut n = rigs(cfg.clone(), &["/rig1", "/rig2", "/rig3"]);
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let out = sent(&p);
        answer(&mut n, &mut p, "/rig2", &out[1].1, 0.4);
        let checkpoint = n.checkpoint_data();
        assert_eq!(checkpoint.pending.len(), 3);
        // Resumed on two rigs: the oldest two go out again first, the third waits for a free rig.
        let mut resumed = OptimizerNode::resume("optimizer", checkpoint, vec!["performance".into(), "gain_margin".into()])
            .unwrap()
            .with_rigs(&["/rig1".to_string(), "/rig2".to_string()])
            .unwrap();
        let mut q = Probe::default();
        resumed.on_start(&mut q).unwrap();
        let again: Vec<u32> = sent(&q).iter().map(|(_, c)| c.candidate_id).collect();
        assert_eq!(again, [0, 2]);
        assert_eq!(sent(&q)[0].1, out[0].1, "the same candidate, gains and all");
        assert_eq!(resumed.checkpoint_data().pending.iter().map(|q| q.candidate.candidate_id).collect::<Vec<_>>(), [0, 2, 3]);
    }

    #[test]
    fn rig_namespaces_are_checked() {
        for bad in ["", "/", "rig1", "/rig1/", "/1rig", "/rig 1", "//rig"] {
            assert!(check_rig_namespace(bad).is_err(), "{bad:?}");
        }
        assert!(check_rig_namespace("/lab/qube_2").is_ok());
        let twice = node(OptimizerConfig::default()).with_rigs(&["/a".to_string(), "/a".to_string()]).unwrap_err();
        assert!(twice.to_string().contains("given twice"), "{twice}");
    }

    #[test]
    fn an_abandoned_evaluation_is_not_observed_and_its_candidate_is_tried_again() {
        let mut n = node(OptimizerConfig { n_init: 2, iterations: 0, ..Default::default() });
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let first = candidates(&p)[0].clone();
        n.on_message(topics::EVALUATION, &evaluation(&first, ABANDONED_KIND, 0.0), &mut p).unwrap();
        assert_eq!(n.observations().len(), 0, "an abandoned evaluation is no data point");
        assert_eq!(n.optimizer().n_observations(), 0);
        let again = candidates(&p);
        assert_eq!(again.len(), 2);
        assert_eq!(again[1], first, "the same candidate again");
        assert_eq!(n.abandoned().len(), 1);
        assert!(n.abandoned()[0].reason.contains("7 episodes"), "{:?}", n.abandoned()[0]);
        // Its evaluation on the second try is the data point; then the next candidate.
        n.on_message(topics::EVALUATION, &evaluation(&first, "gain", 0.6), &mut p).unwrap();
        assert_eq!(n.observations().len(), 1);
        assert_eq!(n.observations()[0].objectives, vec![0.6, 0.6]);
        assert_eq!(n.checkpoint_data().abandoned.len(), 1, "the checkpoint keeps every attempt");
        assert_eq!(candidates(&p).len(), 3);
        assert!(n.stopped().is_none());
    }

    #[test]
    fn abandoned_evaluations_in_a_row_or_too_often_stop_the_run_with_the_cause() {
        let mut n = node(OptimizerConfig { n_init: 5, iterations: 0, ..Default::default() });
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        for _ in 0..3 {
            let c = candidates(&p).last().unwrap().clone();
            n.on_message(topics::EVALUATION, &evaluation(&c, ABANDONED_KIND, 0.0), &mut p).unwrap();
        }
        let why = n.stopped().expect("3 in a row (the default max_in_a_row) stop the run");
        assert!(why.contains("3 evaluations in a row were abandoned"), "{why}");
        assert_eq!(candidates(&p).len(), 3, "no candidate after the stop");
        assert_eq!(n.observations().len(), 0);

        // The share: 1 abandoned in 3 attempts is over 20 % once min_attempts = 3 were made.
        let abandoned = crate::AbandonedConfig { max_in_a_row: 10, max_fraction: 0.2, min_attempts: 3 };
        let mut n = node(OptimizerConfig { n_init: 5, iterations: 0, abandoned, ..Default::default() });
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let c = candidates(&p)[0].clone();
        n.on_message(topics::EVALUATION, &evaluation(&c, "gain", 0.5), &mut p).unwrap();
        let c = candidates(&p)[1].clone();
        n.on_message(topics::EVALUATION, &evaluation(&c, "gain", 0.5), &mut p).unwrap();
        assert!(n.stopped().is_none());
        let c = candidates(&p)[2].clone();
        n.on_message(topics::EVALUATION, &evaluation(&c, ABANDONED_KIND, 0.0), &mut p).unwrap();
        let why = n.stopped().expect("1 of 3 attempts > 20 %");
        assert!(why.contains("1 of 3 evaluation attempts were abandoned (33 % > abandoned.max_fraction = 20 %)"), "{why}");
    }
}
