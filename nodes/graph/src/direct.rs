//! The direct runner: the plant, controller and judge cores driven in one loop, in the same order
//! as the composed graph delivers their messages (state k → command k → step), but without
//! building a single message. This is the fast path of the evaluation benchmarks and the
//! simulator behind `furuta episode`; `tests` keep it bit-identical with the composed graph.

use furuta_controller::StateFeedback;
use furuta_evaluator::{CandidateEvaluator, EpisodeJudge, EpisodeOutcome, EpisodeSpec, EvaluationReport, Next, RobustnessKind};
use furuta_msgs::QubeState;
use furuta_plant::Plant;
use furuta_plant::node::{episode_samples, sample_status};
use serde::Serialize;

use crate::{Configs, GraphError};

/// One sample of an episode, for `furuta episode --csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    pub t: f64,
    pub alpha_true: f64,
    pub beta_true: f64,
    pub alpha_dot_true: f64,
    pub beta_dot_true: f64,
    pub alpha_measured: f64,
    pub beta_measured: f64,
    pub alpha_dot_estimated: f64,
    pub beta_dot_estimated: f64,
    /// Commanded voltage (V); 0 once the episode has ended.
    pub u: f64,
}

/// Runs episodes and whole evaluations on the simulated plant.
#[derive(Debug, Clone)]
pub struct DirectRunner {
    pub configs: Configs,
    /// Plant profile: `nominal` or `twin`.
    pub profile: String,
}

impl DirectRunner {
    pub fn new(configs: Configs, profile: &str) -> Result<Self, GraphError> {
        // Reject an unknown profile before any episode runs.
        Plant::new(&configs.plant, profile, "standard", 0, [0.0; 4])?;
        Ok(Self { configs, profile: profile.to_string() })
    }

    /// One episode; with `trace`, every sample is appended to it.
    pub fn run_episode(&self, spec: &EpisodeSpec, mut trace: Option<&mut Vec<TraceRow>>) -> Result<EpisodeOutcome, GraphError> {
        let cfg = &self.configs;
        let mut plant = Plant::new(&cfg.plant, &self.profile, &spec.scenario, spec.seed, spec.initial_state)?;
        let mut law = StateFeedback::new(&cfg.controller, spec.gains, spec.kappa, spec.delay_steps)?;
        let mut judge = EpisodeJudge::for_spec(&cfg.evaluator, spec)?;
        let samples = episode_samples(spec.duration, cfg.plant.sample_rate_hz);
        let ts = plant.sample_time();
        for step in 0..=samples {
            let m = plant.measure();
            let status = sample_status(step, samples, m.beta, spec.failure_angle, plant.fault().is_some());
            let u = if status == QubeState::STATUS_RUNNING { law.command(m.alpha, m.beta) } else { 0.0 };
            if let Some(rows) = trace.as_deref_mut() {
                let x = plant.state();
                let estimate = law.estimate();
                rows.push(TraceRow {
                    t: step as f64 * ts,
                    alpha_true: x[0],
                    beta_true: x[1],
                    alpha_dot_true: x[2],
                    beta_dot_true: x[3],
                    alpha_measured: m.alpha,
                    beta_measured: m.beta,
                    alpha_dot_estimated: estimate[2],
                    beta_dot_estimated: estimate[3],
                    u,
                });
            }
            match status {
                QubeState::STATUS_RUNNING => {
                    judge.push(step, m.alpha, m.beta, u)?;
                    // A divergence is caught by the plant; the next sample reports the fault.
                    let _ = plant.step(u);
                }
                QubeState::STATUS_FAILED => {
                    judge.push(step, m.alpha, m.beta, 0.0)?;
                    break;
                }
                QubeState::STATUS_DONE => break,
                _ => {
                    judge.report_fault();
                    break;
                }
            }
        }
        Ok(judge.outcome())
    }

    /// The whole evaluation of one candidate (performance, margin search, re-check).
    pub fn evaluate(
        &self,
        candidate_id: u32,
        gains: [f64; 4],
        kind: RobustnessKind,
        scenario: &str,
    ) -> Result<EvaluationReport, GraphError> {
        let mut evaluator = CandidateEvaluator::new(&self.configs.evaluator, candidate_id, gains, kind, scenario)?;
        loop {
            match evaluator.next() {
                Next::Run(spec) => {
                    let outcome = self.run_episode(&spec, None)?;
                    evaluator.report(spec.episode_id, outcome)?;
                }
                Next::Done(report) => return Ok(report),
                Next::Failed(e) => return Err(e.into()),
            }
        }
    }
}
