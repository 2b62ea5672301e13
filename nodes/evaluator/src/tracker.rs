//! One episode's loop messages → its judgement and `EpisodeResult`, as the evaluator node does it
//! live and `furuta bag rejudge` does it again from a bag: the same code for both.

use std::collections::BTreeMap;

use furuta_msgs::{EpisodeResult, QubeCommand, QubeState};

use crate::{EpisodeJudge, EpisodeOutcome, EpisodeSpec, EvaluatorConfig, EvaluatorError};

/// Pairs every `/qube/state` sample of one episode with the `/qube/command` answering it (by step:
/// DDS does not order across topics), feeds the pairs to an [`EpisodeJudge`], and measures the
/// realised state → command latency and the sample-period jitter.
///
/// The judge's contract: a RUNNING sample enters the return once its command arrives, with the
/// commanded voltage; a FAILED sample (|β| past the failure angle, motor off) enters with u = 0 and
/// ends the episode; a DONE sample ends it; any other status (a plant or communication fault) makes
/// the episode a fault, unjudged. Messages of other episodes are ignored.
#[derive(Debug, Clone)]
pub struct EpisodeTracker {
    spec: EpisodeSpec,
    judge: EpisodeJudge,
    /// States not yet answered, by step.
    unanswered: BTreeMap<u32, QubeState>,
    latency_sum: f64,
    latency_count: u32,
    last_state_ns: Option<i64>,
    periods: Vec<f64>,
}

impl EpisodeTracker {
    pub fn new(cfg: &EvaluatorConfig, spec: &EpisodeSpec) -> Result<Self, EvaluatorError> {
        Ok(Self {
            spec: spec.clone(),
            judge: EpisodeJudge::for_spec(cfg, spec)?,
            unanswered: BTreeMap::new(),
            latency_sum: 0.0,
            latency_count: 0,
            last_state_ns: None,
            periods: Vec::new(),
        })
    }

    pub fn spec(&self) -> &EpisodeSpec {
        &self.spec
    }

    /// One state sample; true when it ends the episode.
    pub fn on_state(&mut self, state: &QubeState) -> Result<bool, EvaluatorError> {
        if state.episode_id != self.spec.episode_id {
            return Ok(false); // a late sample of an earlier episode
        }
        let ns = state.stamp.as_nanos();
        if let Some(last) = self.last_state_ns.replace(ns) {
            self.periods.push((ns - last) as f64 * 1e-9);
        }
        match state.status {
            QubeState::STATUS_RUNNING => {
                self.unanswered.insert(state.step, *state);
                Ok(false)
            }
            QubeState::STATUS_FAILED => {
                // The plant switched the motor off at this sample: judged with u = 0.
                self.judge.push(state.step, state.alpha, state.beta, 0.0)?;
                Ok(true)
            }
            QubeState::STATUS_DONE => Ok(true),
            _ => {
                self.judge.report_fault();
                Ok(true)
            }
        }
    }

    /// One command; an error if it answers a state never seen.
    pub fn on_command(&mut self, command: &QubeCommand) -> Result<(), String> {
        if command.episode_id != self.spec.episode_id {
            return Ok(());
        }
        let Some(state) = self.unanswered.remove(&command.step) else {
            return Err(format!("command for step {} of episode {} without its state", command.step, command.episode_id));
        };
        self.latency_sum += (command.stamp.as_nanos() - state.stamp.as_nanos()) as f64 * 1e-9;
        self.latency_count += 1;
        self.judge.push(state.step, state.alpha, state.beta, command.voltage).map_err(|e| e.to_string())?;
        Ok(())
    }

    /// The judgement and the result message (realised delay: mean latency; jitter: the standard
    /// deviation of the sample periods).
    pub fn result(&self) -> (EpisodeOutcome, EpisodeResult) {
        let outcome = self.judge.outcome();
        let jitter = std_dev(&self.periods);
        let realised_delay = if self.latency_count > 0 { self.latency_sum / self.latency_count as f64 } else { 0.0 };
        let result = EpisodeResult {
            episode_id: self.spec.episode_id,
            candidate_id: self.spec.candidate_id,
            mean_reward: outcome.mean_reward,
            steps: outcome.steps,
            stable: outcome.stable,
            failed: outcome.failed,
            fail_time: outcome.fail_time,
            fault: outcome.fault,
            realised_delay,
            jitter,
        };
        (outcome, result)
    }
}

fn std_dev(values: &[f64]) -> f64 {
    if values.len() < 2 {
        return 0.0;
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (values.len() - 1) as f64).sqrt()
}
