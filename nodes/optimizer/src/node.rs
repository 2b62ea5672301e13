//! The optimizer node shell: suggests a candidate, waits for its evaluation, observes it, publishes
//! the Pareto front (all observations, the front among non-outliers, the elbow), and suggests the
//! next one until the configured budget is spent. After every observation it can checkpoint its
//! whole state, so a run killed at any point resumes with no evaluation lost or repeated (the
//! suggestion for n observations is a pure function of the state).

use std::path::PathBuf;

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
    pending: Option<Candidate>,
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
            pending: None,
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
        Ok(node)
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
        }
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

    fn suggest_next(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if self.optimizer.finished() {
            info!(node = %self.name, observed = self.observations.len(), "budget spent");
            ctx.request_shutdown();
            return Ok(());
        }
        let theta = self.optimizer.suggest().map_err(|e| NodeError::new(&self.name, format!("suggest: {e}")))?;
        let gains: [f64; 4] = theta
            .try_into()
            .map_err(|t: Vec<f64>| NodeError::new(&self.name, format!("the optimiser has {} inputs, the controller takes 4", t.len())))?;
        let candidate = Candidate { candidate_id: self.optimizer.n_observations() as u32, gains, method: self.method_name.clone() };
        ctx.publish(topics::CANDIDATE, candidate.clone().into());
        self.pending = Some(candidate);
        Ok(())
    }

    /// An abandoned evaluation: recorded, never observed; the same candidate is tried again
    /// unless the policy says the rig is broken, then the run stops with the cause.
    fn on_abandoned(&mut self, evaluation: &Evaluation, ctx: &mut dyn Context) -> Result<(), NodeError> {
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
            let why = format!("training stopped: {why}; the rig's faults are on /diagnostics and in the log");
            error!(node = %self.name, "{why}");
            let _ = STOPPED.set(why.clone());
            self.stopped = Some(why);
            self.pending = None;
            ctx.request_shutdown();
            return Ok(());
        }
        warn!(node = %self.name, candidate = evaluation.candidate_id, "evaluation abandoned: not data; trying the candidate again");
        let candidate = self.pending.clone().expect("checked by on_message");
        ctx.publish(topics::CANDIDATE, candidate.into());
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
        Interface {
            publishes: vec![
                TopicSpec::new(topics::CANDIDATE, "furuta_msgs/msg/Candidate", topics::OPTIMIZATION),
                TopicSpec::new(topics::PARETO_FRONT, "furuta_msgs/msg/ParetoFront", topics::LATCHED),
                TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT),
            ],
            subscribes: vec![TopicSpec::new(topics::EVALUATION, "furuta_msgs/msg/Evaluation", topics::OPTIMIZATION)],
        }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if !self.observations.is_empty() {
            ctx.publish(topics::PARETO_FRONT, self.front_message().into());
        }
        self.suggest_next(ctx)
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        let Message::Evaluation(evaluation) = message else {
            return Err(NodeError::new(&self.name, format!("unexpected {}", message.type_name())));
        };
        let Some(pending) = &self.pending else {
            warn!(node = %self.name, candidate = evaluation.candidate_id, "evaluation with no candidate pending: ignored");
            return Ok(());
        };
        if evaluation.candidate_id != pending.candidate_id || evaluation.gains != pending.gains {
            warn!(node = %self.name, candidate = evaluation.candidate_id, expected = pending.candidate_id, "evaluation of another candidate: ignored");
            return Ok(());
        }
        if evaluation.robustness_kind == ABANDONED_KIND {
            return self.on_abandoned(evaluation, ctx);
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
        self.pending = None;
        self.save_checkpoint();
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
        self.suggest_next(ctx)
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
            n.on_message("", &e.into(), &mut p).unwrap();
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

    #[test]
    fn an_abandoned_evaluation_is_not_observed_and_its_candidate_is_tried_again() {
        let mut n = node(OptimizerConfig { n_init: 2, iterations: 0, ..Default::default() });
        let mut p = Probe::default();
        n.on_start(&mut p).unwrap();
        let first = candidates(&p)[0].clone();
        n.on_message("", &evaluation(&first, ABANDONED_KIND, 0.0), &mut p).unwrap();
        assert_eq!(n.observations().len(), 0, "an abandoned evaluation is no data point");
        assert_eq!(n.optimizer().n_observations(), 0);
        let again = candidates(&p);
        assert_eq!(again.len(), 2);
        assert_eq!(again[1], first, "the same candidate again");
        assert_eq!(n.abandoned().len(), 1);
        assert!(n.abandoned()[0].reason.contains("7 episodes"), "{:?}", n.abandoned()[0]);
        // Its evaluation on the second try is the data point; then the next candidate.
        n.on_message("", &evaluation(&first, "gain", 0.6), &mut p).unwrap();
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
            n.on_message("", &evaluation(&c, ABANDONED_KIND, 0.0), &mut p).unwrap();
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
        n.on_message("", &evaluation(&c, "gain", 0.5), &mut p).unwrap();
        let c = candidates(&p)[1].clone();
        n.on_message("", &evaluation(&c, "gain", 0.5), &mut p).unwrap();
        assert!(n.stopped().is_none());
        let c = candidates(&p)[2].clone();
        n.on_message("", &evaluation(&c, ABANDONED_KIND, 0.0), &mut p).unwrap();
        let why = n.stopped().expect("1 of 3 attempts > 20 %");
        assert!(why.contains("1 of 3 evaluation attempts were abandoned (33 % > abandoned.max_fraction = 20 %)"), "{why}");
    }
}
