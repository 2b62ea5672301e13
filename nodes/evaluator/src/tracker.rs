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
    /// Commands that came before their state, by step: a loop closed in one process publishes
    /// state k and command k together, and a recorder in another process may hear them in either
    /// order (two DDS topics). They pair when the state comes; both streams are in step order, so
    /// pairs still complete in step order.
    early: BTreeMap<u32, QubeCommand>,
    /// The closing sample, when it came before the last commands.
    closing: Option<QubeState>,
    /// Wait for the commands of states before the closing sample (a recorded bag, whose two loop
    /// topics were heard in either order); live, the episode ends at its closing sample, as a
    /// controller that died may never send them.
    await_late_commands: bool,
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
            early: BTreeMap::new(),
            closing: None,
            await_late_commands: false,
            latency_sum: 0.0,
            latency_count: 0,
            last_state_ns: None,
            periods: Vec::new(),
        })
    }

    /// Judge a recording: commands that come after the closing sample still count (see
    /// `await_late_commands`).
    pub fn for_recording(mut self) -> Self {
        self.await_late_commands = true;
        self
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
        if state.status == QubeState::STATUS_RUNNING {
            self.unanswered.insert(state.step, *state);
            if let Some(command) = self.early.remove(&state.step) {
                self.pair(&command)?;
            }
            return Ok(false);
        }
        // A recording's closing sample is judged once every state before it has its command (or
        // at `flush`, when the recording has moved on).
        if self.unanswered.is_empty() || !self.await_late_commands {
            self.close(state)?;
            return Ok(true);
        }
        self.closing = Some(*state);
        Ok(false)
    }

    /// One command; true when it completes an episode whose closing sample came first.
    pub fn on_command(&mut self, command: &QubeCommand) -> Result<bool, EvaluatorError> {
        if command.episode_id != self.spec.episode_id {
            return Ok(false);
        }
        if !self.unanswered.contains_key(&command.step) {
            self.early.insert(command.step, *command);
            return Ok(false);
        }
        self.pair(command)?;
        match self.closing {
            Some(last) if self.unanswered.is_empty() => {
                self.closing = None;
                self.close(&last)?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    /// A recording has moved on (the next episode was requested, or the bag ended): an episode
    /// still waiting for commands after its closing sample ends now, without them. True if it
    /// was waiting.
    pub fn flush(&mut self) -> Result<bool, EvaluatorError> {
        match self.closing.take() {
            Some(last) => {
                self.close(&last)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// A command with its state (present in `unanswered`): one sample for the judge.
    fn pair(&mut self, command: &QubeCommand) -> Result<(), EvaluatorError> {
        let state = self.unanswered.remove(&command.step).expect("callers checked");
        self.latency_sum += (command.stamp.as_nanos() - state.stamp.as_nanos()) as f64 * 1e-9;
        self.latency_count += 1;
        self.judge.push(state.step, state.alpha, state.beta, command.voltage)?;
        Ok(())
    }

    /// The episode's closing sample: FAILED enters the return with u = 0 (the plant switched the
    /// motor off there), DONE ends it, any other status (a plant or communication fault) makes it a
    /// fault, unjudged.
    fn close(&mut self, state: &QubeState) -> Result<(), EvaluatorError> {
        if !self.early.is_empty() {
            // Commands whose states never came: samples were lost, so the episode is no data.
            self.judge.report_fault();
            return Ok(());
        }
        match state.status {
            QubeState::STATUS_FAILED => {
                self.judge.push(state.step, state.alpha, state.beta, 0.0)?;
            }
            QubeState::STATUS_DONE => {}
            _ => self.judge.report_fault(),
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_msgs::{Message, Time};

    fn spec(duration: f64) -> EpisodeSpec {
        EpisodeSpec {
            episode_id: 3,
            candidate_id: 1,
            gains: [0.0; 4],
            kappa: 1.0,
            delay_steps: 0,
            duration,
            failure_angle: 0.35,
            seed: 0,
            scenario: "standard".into(),
            initial_state: [0.0; 4],
        }
    }

    /// An episode of `n` samples (steps 0 … n−1 answered, step n closes it), as the loop publishes
    /// it: state k then command k.
    fn episode(n: u32, closing: u8) -> Vec<Message> {
        let mut out = Vec::new();
        for k in 0..=n {
            let stamp = Time::from_nanos(u64::from(k) * 2_000_000);
            let beta = 0.01 * (f64::from(k) * 0.3).sin();
            let status = if k == n { closing } else { QubeState::STATUS_RUNNING };
            out.push(Message::QubeState(QubeState { stamp, episode_id: 3, step: k, alpha: 0.002, beta, voltage: 0.5, status }));
            if k < n {
                out.push(Message::QubeCommand(QubeCommand { stamp, episode_id: 3, step: k, voltage: -0.2 * beta }));
            }
        }
        out
    }

    /// Feeds messages in order; the result once the tracker says the episode is over.
    fn feed(messages: &[Message]) -> Option<EpisodeResult> {
        let cfg = EvaluatorConfig::default();
        let mut t = EpisodeTracker::new(&cfg, &spec(0.2)).unwrap().for_recording();
        for m in messages {
            let done = match m {
                Message::QubeState(s) => t.on_state(s).unwrap(),
                Message::QubeCommand(c) => t.on_command(c).unwrap(),
                _ => false,
            };
            if done {
                return Some(t.result().1);
            }
        }
        None
    }

    /// The same messages as a recorder in another process may hear the two topics: each command
    /// ahead of its state (`early`), or each command behind the next state (`late`: the closing
    /// state then comes before the last command).
    fn reordered(messages: &[Message], early: bool) -> Vec<Message> {
        let states: Vec<&Message> = messages.iter().filter(|m| matches!(m, Message::QubeState(_))).collect();
        let commands: Vec<&Message> = messages.iter().filter(|m| matches!(m, Message::QubeCommand(_))).collect();
        let mut out = Vec::new();
        for (k, s) in states.iter().enumerate() {
            if early {
                out.extend(commands.get(k).map(|c| (*c).clone()));
                out.push((*s).clone());
            } else {
                out.push((*s).clone());
                out.extend(k.checked_sub(1).and_then(|j| commands.get(j)).map(|c| (*c).clone()));
            }
        }
        out
    }

    #[test]
    fn the_order_two_topics_arrive_in_does_not_change_the_judgement() {
        for closing in [QubeState::STATUS_DONE, QubeState::STATUS_FAILED, QubeState::STATUS_COMM_FAULT] {
            let ordered = episode(100, closing);
            let (early, late) = (reordered(&ordered, true), reordered(&ordered, false));
            assert!(matches!(early[0], Message::QubeCommand(_)) && matches!(late.last(), Some(Message::QubeCommand(_))));
            let a = feed(&ordered).expect("ends");
            assert_eq!(feed(&early).expect("ends"), a, "status {closing}, commands first");
            assert_eq!(feed(&late).expect("ends"), a, "status {closing}, commands behind");
            assert_eq!(a.fault, closing == QubeState::STATUS_COMM_FAULT);
            if closing == QubeState::STATUS_DONE {
                assert_eq!(a.steps, 100, "every answered sample judged: {a:?}");
            }
        }
    }

    #[test]
    fn live_the_episode_ends_at_its_closing_sample_even_without_the_last_commands() {
        // A controller that died in the last samples: states 97–99 are never answered.
        let messages: Vec<Message> =
            episode(100, QubeState::STATUS_DONE).into_iter().filter(|m| !matches!(m, Message::QubeCommand(c) if c.step >= 97)).collect();
        let cfg = EvaluatorConfig::default();
        let mut live = EpisodeTracker::new(&cfg, &spec(0.2)).unwrap();
        let mut ended = false;
        for m in &messages {
            ended = match m {
                Message::QubeState(s) => live.on_state(s).unwrap(),
                Message::QubeCommand(c) => live.on_command(c).unwrap(),
                _ => false,
            };
        }
        assert!(ended, "the evaluator is never left waiting");
        assert_eq!(live.result().1.steps, 97);
        assert_eq!(feed(&messages), None, "a recording waits for commands that never came, until it moves on");
        let cfg = EvaluatorConfig::default();
        let mut recorded = EpisodeTracker::new(&cfg, &spec(0.2)).unwrap().for_recording();
        for m in &messages {
            match m {
                Message::QubeState(s) => assert!(!recorded.on_state(s).unwrap()),
                Message::QubeCommand(c) => assert!(!recorded.on_command(c).unwrap()),
                _ => {}
            }
        }
        assert!(recorded.flush().unwrap(), "it was waiting");
        assert_eq!(recorded.result().1, live.result().1, "then judged as live");
    }

    #[test]
    fn a_state_that_never_came_makes_the_episode_a_fault() {
        let mut messages = episode(100, QubeState::STATUS_DONE);
        // Drop state 40 (its command stays).
        messages.retain(|m| !matches!(m, Message::QubeState(s) if s.step == 40));
        let r = feed(&messages).expect("ends");
        assert!(r.fault, "a lost sample is no data point: {r:?}");
    }
}
