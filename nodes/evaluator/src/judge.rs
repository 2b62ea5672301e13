use serde::Serialize;

use crate::{EvaluatorConfig, EvaluatorError, Reward};

/// The judgement of one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeOutcome {
    /// The return: average reward over the samples received (0 when none arrived).
    pub mean_reward: f64,
    /// Steps run: last step seen + 1 (fewer than duration / Ts after a failure).
    pub steps: u32,
    /// The stability box held over the whole window, on a complete, unfailed, unfaulted episode.
    pub stable: bool,
    pub failed: bool,
    /// step · Ts of the failing sample (s); 0 when not failed.
    pub fail_time: f64,
    /// Unjudgeable: the caller reported a fault, or a sample was not finite.
    pub fault: bool,
    /// Steps below `steps` that never arrived (lost samples; the judge uses what it saw).
    pub missed: u32,
}

impl EpisodeOutcome {
    /// An outcome that says only "faulted", for a caller that had no judge running.
    pub fn faulted() -> Self {
        Self { mean_reward: 0.0, steps: 0, stable: false, failed: false, fail_time: 0.0, fault: true, missed: 0 }
    }
}

/// Judges one episode fed one sample at a time, from the measured angles (rad) and the commanded
/// voltage (V).
///
/// An episode has n = round(duration · rate) samples, steps 0 … n−1 (t = step · Ts). The stability
/// window is the last round(stability_window · rate) samples of the episode whatever its length
/// (default: steps 2000 … 2499, t ∈ [4, 5) s, of a 5 s episode; the last second of a 10 s re-check
/// too: the question is whether the loop has settled at the end, and a fixed window keeps long and
/// short episodes judged alike). A window longer than the episode covers all of it.
#[derive(Debug, Clone)]
pub struct EpisodeJudge {
    ts: f64,
    samples: u32,
    window_start: u32,
    failure_angle: f64,
    alpha_box: f64,
    beta_box: f64,
    reward: Reward,
    uses_velocity: bool,
    previous: Option<(u32, [f64; 2])>,
    reward_sum: f64,
    received: u32,
    window_seen: bool,
    window_ok: bool,
    failed_at: Option<u32>,
    fault: bool,
    complete: bool,
}

impl EpisodeJudge {
    /// `duration` in s, `failure_angle` in rad (0 = never fail), the rest from `cfg`.
    pub fn new(cfg: &EvaluatorConfig, duration: f64, failure_angle: f64) -> Result<Self, EvaluatorError> {
        cfg.validate()?;
        if !(duration.is_finite() && duration > 0.0) {
            return Err(EvaluatorError::InvalidConfig {
                field: "duration",
                reason: format!("of the episode must be finite and > 0, got {duration}"),
            });
        }
        let samples = (duration * cfg.sample_rate_hz).round().max(1.0) as u32;
        let window = (cfg.stability_window * cfg.sample_rate_hz).round().max(1.0) as u32;
        Ok(Self {
            ts: cfg.sample_period(),
            samples,
            window_start: samples.saturating_sub(window),
            failure_angle,
            alpha_box: cfg.stability_alpha_deg.to_radians(),
            beta_box: cfg.stability_beta_deg.to_radians(),
            reward: cfg.reward(),
            uses_velocity: cfg.reward_q[2] != 0.0 || cfg.reward_q[3] != 0.0,
            previous: None,
            reward_sum: 0.0,
            received: 0,
            window_seen: false,
            window_ok: true,
            failed_at: None,
            fault: false,
            complete: false,
        })
    }

    /// For an episode request built by [`crate::CandidateEvaluator`].
    pub fn for_spec(cfg: &EvaluatorConfig, spec: &crate::EpisodeSpec) -> Result<Self, EvaluatorError> {
        Self::new(cfg, spec.duration, spec.failure_angle)
    }

    /// Samples in the episode (n) and the first step of the stability window.
    pub fn samples(&self) -> u32 {
        self.samples
    }
    pub fn window_start(&self) -> u32 {
        self.window_start
    }

    /// Feeds one sample; returns whether the episode is over. Samples after the end are ignored (a
    /// plant may send a closing sample); a step that does not increase is an error. A non-finite
    /// sample makes the episode a fault.
    pub fn push(&mut self, step: u32, alpha_meas: f64, beta_meas: f64, commanded_u: f64) -> Result<bool, EvaluatorError> {
        if self.is_done() {
            return Ok(true);
        }
        if step >= self.samples {
            self.complete = true; // the last sample(s) were lost; the episode is over all the same
            return Ok(true);
        }
        if let Some((previous, _)) = self.previous
            && step <= previous
        {
            return Err(EvaluatorError::StepOutOfOrder { previous, got: step });
        }
        if !(alpha_meas.is_finite() && beta_meas.is_finite() && commanded_u.is_finite()) {
            self.fault = true;
            return Ok(true);
        }
        let angles = [alpha_meas, beta_meas];
        // Velocities only when weighted: finite differences of the measured angles over the steps
        // elapsed (0 at the first sample). The controller's filtered estimate is not seen here.
        let mut velocity = [0.0; 2];
        if self.uses_velocity
            && let Some((previous, last)) = self.previous
        {
            let dt = (step - previous) as f64 * self.ts;
            velocity = [(angles[0] - last[0]) / dt, (angles[1] - last[1]) / dt];
        }
        self.reward_sum += self.reward.of([alpha_meas, beta_meas, velocity[0], velocity[1]], commanded_u);
        self.received += 1;
        self.previous = Some((step, angles));

        if self.failure_angle > 0.0 && beta_meas.abs() > self.failure_angle {
            self.failed_at = Some(step);
            return Ok(true);
        }
        if step >= self.window_start {
            self.window_seen = true;
            if alpha_meas.abs() > self.alpha_box || beta_meas.abs() > self.beta_box {
                self.window_ok = false;
            }
        }
        if step + 1 == self.samples {
            self.complete = true;
        }
        Ok(self.is_done())
    }

    /// The caller saw a fault (lost commands, plant fault): the episode is over and unjudgeable.
    pub fn report_fault(&mut self) {
        self.fault = true;
    }

    /// Failed, faulted, or all samples seen.
    pub fn is_done(&self) -> bool {
        self.fault || self.failed_at.is_some() || self.complete
    }

    /// The judgement so far; `stable` only once the episode has run to its end.
    pub fn outcome(&self) -> EpisodeOutcome {
        let steps = match (self.failed_at, self.complete) {
            (Some(step), _) => step + 1,
            (None, true) => self.samples,
            (None, false) => self.previous.map_or(0, |(step, _)| step + 1),
        };
        EpisodeOutcome {
            mean_reward: if self.received > 0 { self.reward_sum / self.received as f64 } else { 0.0 },
            steps,
            stable: !self.fault && self.failed_at.is_none() && self.complete && self.window_seen && self.window_ok,
            failed: self.failed_at.is_some(),
            fail_time: self.failed_at.map_or(0.0, |step| step as f64 * self.ts),
            fault: self.fault,
            missed: steps - self.received,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn judge(duration: f64) -> EpisodeJudge {
        EpisodeJudge::new(&EvaluatorConfig::default(), duration, 20.0 * DEG).unwrap()
    }

    /// Runs a whole episode whose angles come from `f(step)`; u = 0.1 V.
    fn run(j: &mut EpisodeJudge, f: impl Fn(u32) -> (f64, f64)) -> EpisodeOutcome {
        for step in 0.. {
            let (a, b) = f(step);
            if j.push(step, a, b, 0.1).unwrap() {
                break;
            }
        }
        j.outcome()
    }

    #[test]
    fn calm_episode_is_stable_with_the_hand_computed_return() {
        let mut j = judge(5.0);
        let o = run(&mut j, |_| (1.0 * DEG, 0.5 * DEG));
        // −(1·1² + 10·0.5² + 8·0.1²) = −3.58 at every step.
        assert!((o.mean_reward + 3.58).abs() < 1e-12, "{}", o.mean_reward);
        assert_eq!((o.steps, o.stable, o.failed, o.fail_time, o.fault, o.missed), (2500, true, false, 0.0, false, 0));
    }

    #[test]
    fn window_is_the_last_second() {
        // 5 s: window = steps 2000…2499 (t = 4.0 s on). A box violation just before stays harmless.
        for (duration, first) in [(5.0, 2000u32), (10.0, 4500)] {
            let j = judge(duration);
            assert_eq!((j.samples(), j.window_start()), ((duration * 500.0) as u32, first));
            let out_of_box = |at: u32| move |step: u32| if step == at { (8.5 * DEG, 0.0) } else { (0.0, 0.0) };
            assert!(run(&mut judge(duration), out_of_box(first - 1)).stable, "{duration}");
            assert!(!run(&mut judge(duration), out_of_box(first)).stable, "{duration}");
            assert!(!run(&mut judge(duration), out_of_box(first + 499)).stable, "{duration}");
            let beta_out = move |step: u32| if step == first + 10 { (0.0, -4.1 * DEG) } else { (0.0, 3.9 * DEG) };
            assert!(!run(&mut judge(duration), beta_out).stable);
        }
    }

    #[test]
    fn failure_stops_the_episode_and_averages_over_the_steps_run() {
        let mut j = judge(5.0);
        // β ramps 0.01°/step: |β| > 20° first at step 2001 (20.01°).
        let o = run(&mut j, |step| (0.0, step as f64 * 0.01 * DEG));
        assert_eq!((o.failed, o.stable, o.steps), (true, false, 2002));
        assert!((o.fail_time - 2001.0 * 0.002).abs() < 1e-12);
        // mean of −(10 β_k² + 8·0.01) over k = 0…2001, β_k = 0.01 k degrees: Σk² = n(n−1)(2n−1)/6.
        let n = 2002.0f64;
        let expected = -(10.0 * 1e-4 * (n - 1.0) * (2.0 * n - 1.0) / 6.0 + 0.08);
        assert!((o.mean_reward - expected).abs() < 1e-9, "{} vs {expected}", o.mean_reward);
        assert!(j.push(2002, 0.0, 0.0, 0.0).unwrap(), "samples after the end are ignored");
        assert_eq!(j.outcome(), o);
    }

    #[test]
    fn zero_failure_angle_never_fails() {
        let mut j = EpisodeJudge::new(&EvaluatorConfig::default(), 1.0, 0.0).unwrap();
        let o = run(&mut j, |_| (0.0, 90.0 * DEG));
        assert_eq!((o.failed, o.stable, o.steps), (false, false, 500));
    }

    #[test]
    fn faults_make_the_episode_unjudgeable() {
        let mut j = judge(5.0);
        for step in 0..100 {
            j.push(step, 0.0, 0.0, 0.0).unwrap();
        }
        j.report_fault();
        let o = j.outcome();
        assert!(j.is_done() && o.fault && !o.stable);

        let mut j = judge(5.0);
        j.push(0, 0.0, 0.0, 0.0).unwrap();
        assert!(j.push(1, f64::NAN, 0.0, 0.0).unwrap());
        assert!(j.outcome().fault && !j.outcome().stable);
    }

    #[test]
    fn unfinished_episode_is_not_stable() {
        let mut j = judge(5.0);
        for step in 0..2400 {
            assert!(!j.push(step, 0.0, 0.0, 0.0).unwrap());
        }
        let o = j.outcome();
        assert_eq!((o.steps, o.stable, o.failed), (2400, false, false));
    }

    #[test]
    fn steps_must_increase_and_gaps_are_counted() {
        let mut j = judge(5.0);
        j.push(0, 0.0, 0.0, 0.0).unwrap();
        j.push(5, 0.0, 0.0, 0.0).unwrap();
        assert_eq!(j.push(5, 0.0, 0.0, 0.0), Err(EvaluatorError::StepOutOfOrder { previous: 5, got: 5 }));
        assert_eq!(j.push(3, 0.0, 0.0, 0.0), Err(EvaluatorError::StepOutOfOrder { previous: 5, got: 3 }));
        for step in 6..2499 {
            j.push(step, 0.0, 0.0, 0.0).unwrap();
        }
        // The last sample is lost; the plant's closing sample (step n) ends the episode.
        assert!(j.push(2500, 0.0, 0.0, 0.0).unwrap());
        let o = j.outcome();
        assert_eq!((o.steps, o.missed, o.stable), (2500, 5, true));
    }

    #[test]
    fn velocity_weights_use_finite_differences_of_the_measured_angles() {
        // Q = diag(0, 0, 1, 0), α ramps at c deg/s: reward −c² from step 1 on, 0 at step 0.
        let cfg = EvaluatorConfig { reward_q: [0.0, 0.0, 1.0, 0.0], reward_r: 0.0, ..Default::default() };
        let mut j = EpisodeJudge::new(&cfg, 1.0, 20.0 * DEG).unwrap();
        let c = 3.0;
        let o = run(&mut j, |step| (c * DEG * step as f64 * 0.002, 0.0));
        let n = 500.0;
        assert!((o.mean_reward + c * c * (n - 1.0) / n).abs() < 1e-9, "{}", o.mean_reward);
    }

    #[test]
    fn radians_setting_changes_the_reward_scale() {
        let cfg = EvaluatorConfig { angle_unit: crate::AngleUnit::Rad, ..Default::default() };
        let mut j = EpisodeJudge::new(&cfg, 1.0, 20.0 * DEG).unwrap();
        let o = run(&mut j, |_| (0.1, 0.05));
        // −(0.01 + 10·0.0025 + 8·0.01)
        assert!((o.mean_reward + 0.115).abs() < 1e-12, "{}", o.mean_reward);
    }
}
