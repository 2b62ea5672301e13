//! The realtime rig with its clock taken out: the bridge (reset, local law, safety checks) over the
//! simulated twin, sample after sample as fast as the CPU goes, and the evaluator's ask/tell core
//! judging the episodes. The same code as a realtime rig runs, minus the waiting, so what it
//! measures in rig time (episodes, resets) is what a realtime rig at any time scale spends, and it
//! is deterministic. For `furuta bench rigtime` and the tests of the reset and of rig-time cuts.

use furuta_evaluator::node::request_message;
use furuta_evaluator::{CandidateEvaluator, EpisodeTracker, EvaluationReport, EvaluatorConfig, Next, RobustnessKind};
use furuta_msgs::Message;
use furuta_msgs::rig_time::RigTime;
use furuta_plant::PlantConfig;

use crate::bridge::{Bridge, InnerLoop, RigSpec};
use crate::config::BridgeConfig;
use crate::rig::{Rig, SimRig};

/// One rig with no clock: the twin hangs at rest when it is built, as a rig does when switched on.
pub struct UnpacedRig {
    rig: SimRig,
    bridge: Bridge,
    ts: f64,
    /// Samples run so far (the rig's clock).
    k: u64,
    /// Every reset's rig-seconds, in order (the bench's distribution).
    pub resets: Vec<f64>,
}

impl std::fmt::Debug for UnpacedRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UnpacedRig").field("k", &self.k).finish()
    }
}

/// Why an evaluation on the unpaced rig could not finish: the bridge stopped (failed resets, a
/// safety trip, a twin that diverged), an episode ran past any sensible length, or the evaluator
/// refused (its error's text).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct RigStopped(pub String);

impl UnpacedRig {
    pub fn new(
        plant: &PlantConfig,
        profile: &str,
        cfg: BridgeConfig,
        evaluator: &EvaluatorConfig,
        controller: furuta_controller::ControllerConfig,
        seed: u64,
    ) -> Result<Self, crate::QubeError> {
        cfg.validate()?;
        let rig = SimRig::new(plant, profile, &cfg, seed, f64::INFINITY).map_err(|e| crate::QubeError::Config(e.to_string()))?;
        let bridge = Bridge::new("plant", cfg, RigSpec::of(plant), evaluator.initial_state_range_deg, 5, true, "unpaced twin")
            .with_inner_loop(InnerLoop::Local(controller))
            .with_scenario_noise(plant);
        Ok(Self { rig, bridge, ts: plant.sample_time(), k: 0, resets: Vec::new() })
    }

    /// Rig-seconds run so far.
    pub fn rig_seconds(&self) -> f64 {
        self.k as f64 * self.ts
    }

    /// One whole evaluation, every episode after the bridge's reset; the report with its rig time.
    pub fn evaluate(
        &mut self,
        cfg: &EvaluatorConfig,
        candidate_id: u32,
        gains: [f64; 4],
        kind: RobustnessKind,
        scenario: &str,
    ) -> Result<EvaluationReport, RigStopped> {
        let bad = |e: furuta_evaluator::EvaluatorError| RigStopped(e.to_string());
        let mut evaluator = CandidateEvaluator::new(cfg, candidate_id, gains, kind, scenario).map_err(bad)?;
        let mut reset_time = 0.0;
        let mut out = Vec::with_capacity(16);
        loop {
            let spec = match evaluator.next() {
                Next::Run(spec) => spec,
                Next::Done(mut report) => {
                    report.reset_time = reset_time;
                    return Ok(report);
                }
                Next::Failed(e) => return Err(bad(e)),
            };
            let mut tracker = EpisodeTracker::new(cfg, &spec).map_err(bad)?;
            let request = request_message(&spec);
            self.rig.prepare(&request);
            self.bridge.request(request);
            // A reset may take its attempts; an episode its duration: far less than this.
            let limit = self.k + (600.0 / self.ts) as u64;
            let done = loop {
                if self.k > limit {
                    return Err(RigStopped(format!("episode {} did not end within 600 rig-seconds", spec.episode_id)));
                }
                let inputs = self.rig.read().map_err(|e| RigStopped(e.to_string()))?;
                let outputs = self.bridge.sample(&inputs, (self.k as f64 * self.ts * 1e9) as u64, &mut out);
                self.k += 1;
                self.rig.write(&outputs).map_err(|e| RigStopped(e.to_string()))?;
                let mut done = false;
                for (_, m) in out.drain(..) {
                    done |= match &m {
                        Message::QubeState(s) => tracker.on_state(s).map_err(bad)?,
                        Message::QubeCommand(c) => tracker.on_command(c).map_err(bad)?,
                        Message::DiagnosticArray(d) => {
                            for r in d.status.iter().filter_map(RigTime::parse) {
                                reset_time += r.reset_s;
                                self.resets.push(r.reset_s);
                            }
                            false
                        }
                        _ => false,
                    };
                }
                if let Some(reason) = self.bridge.stop_reason() {
                    return Err(RigStopped(reason.to_string()));
                }
                if done {
                    break tracker.result().0;
                }
            };
            evaluator.report(spec.episode_id, done).map_err(bad)?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stiff balance controller on the unpaced twin, every episode after a reset from hanging:
    /// its rig time is its episodes' steps and the resets the rig reported, and it is judged as
    /// the lockstep twin judges it (`furuta evaluate --plant twin`: nominally stable, normalised
    /// gain margin 0.68; the reset's hand-over states differ from the lockstep's initial states,
    /// hence the band).
    /// The reset's own balance gains (LQR of Q = diag(50, 50, 0, 0), R = 1, discrete) evaluated
    /// on a fresh unpaced twin in `scenario`, with few episodes.
    fn stiff_evaluation(scenario: &str) -> (UnpacedRig, EvaluationReport) {
        let plant = PlantConfig::default();
        let cfg = EvaluatorConfig { performance_episodes: 3, runs_per_level: 2, ..EvaluatorConfig::default() };
        let controller = furuta_controller::ControllerConfig::default();
        let mut rig = UnpacedRig::new(&plant, "twin", BridgeConfig::default(), &cfg, controller, 1).unwrap();
        let stiff = [6.8271, -46.9111, 2.5836, -3.3159];
        let report = rig.evaluate(&cfg, 0, stiff, RobustnessKind::Gain, scenario).unwrap();
        (rig, report)
    }

    #[test]
    fn an_evaluation_with_resets_counts_its_rig_time_and_is_judged_stable() {
        let plant = PlantConfig::default();
        let (rig, report) = stiff_evaluation("standard");
        assert!(report.stable_nominal && (0.5..=0.8).contains(&report.robustness), "{:?}", report.without_records());
        let steps: u32 = report.records.iter().map(|r| r.outcome.steps).sum();
        assert!((report.episode_time - f64::from(steps) * plant.sample_time()).abs() < 1e-9);
        assert_eq!(rig.resets.len(), report.records.len(), "one reset before each episode");
        // The first reset swings the hanging twin up: seconds, not one settle time.
        assert!(rig.resets[0] > 1.0, "{:?}", rig.resets);
        // Every second of the rig is an episode's, a reset's, or the sample after an episode
        // (motor off before the next request) — nothing else in between.
        let accounted = report.episode_time + report.reset_time;
        assert!(
            (rig.rig_seconds() - accounted).abs() <= report.records.len() as f64 * plant.sample_time() + 1e-9,
            "{accounted} of {}",
            rig.rig_seconds()
        );
    }

    /// A whole evaluation with 9 g taped on the twin: the bridge hands the reset the mass of the
    /// request's scenario, and every episode starts after a reset, none failed (with the bare
    /// pendulum's reset model no attempt got there: `bench rigtime --scenario mass_9g`, README).
    #[test]
    fn an_evaluation_with_a_mass_taped_on_is_reset_before_every_episode() {
        let (rig, report) = stiff_evaluation("mass_9g");
        assert_eq!(rig.resets.len(), report.records.len(), "one reset before each episode");
        assert!(report.stable_nominal, "{:?}", report.without_records());
        assert!(report.records.iter().all(|r| r.spec.scenario == "mass_9g"));
    }
}
