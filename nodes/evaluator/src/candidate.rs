use serde::Serialize;

use crate::{EpisodeOutcome, EvaluatorConfig, EvaluatorError, MarginResult, MarginSearch, MarginStep, RobustnessKind, SplitMix64, mix};

/// One episode to run (mirrors `EpisodeRequest.msg`; angles in rad).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeSpec {
    pub episode_id: u32,
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub kappa: f64,
    pub delay_steps: u32,
    pub duration: f64,
    /// rad
    pub failure_angle: f64,
    pub seed: u64,
    pub scenario: String,
    /// [α, β, α̇, β̇] in rad and rad/s.
    pub initial_state: [f64; 4],
}

/// The part of the evaluation an episode belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    Performance,
    Search,
    Recheck,
}

/// One episode run for the evaluation, faulted ones included (for the record).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub phase: Phase,
    pub spec: EpisodeSpec,
    pub outcome: EpisodeOutcome,
}

/// The evaluation of one candidate (mirrors `Evaluation.msg`, plus the record).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluationReport {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    /// Mean return of the performance episodes.
    pub performance_raw: f64,
    pub performance: f64,
    /// κ_min, κ_max, or the delay margin (s); 0 when not nominally stable or kind `none`. With
    /// two margins (`gain+delay`), the first.
    pub robustness_raw: f64,
    pub robustness: f64,
    pub robustness_kind: RobustnessKind,
    /// Every margin of the kind, in its search order (raw, as `robustness_raw`); 0 for a margin not
    /// searched because the loop was not nominally stable.
    pub margins_raw: Vec<f64>,
    /// The same, normalised.
    pub margins: Vec<f64>,
    /// The margin level found (κ, or d* in samples), if any.
    pub margin_level: Option<f64>,
    /// Every episode run, faulted re-runs included.
    pub episodes: u32,
    /// Episodes that faulted and were re-run.
    pub faults: u32,
    /// κ = 1, d = 0 was stable in every run (kind `none`: in every performance episode).
    pub stable_nominal: bool,
    /// The long re-check contradicted the margin (which is kept as found).
    pub outlier: bool,
    /// Rig-seconds in the episodes (steps × Ts, faulted ones included).
    pub episode_time: f64,
    /// Rig-seconds in the automatic resets before them, as the rig reported them (0 without a
    /// reset; the caller that hears the rig fills it in).
    pub reset_time: f64,
    /// Every episode of the evaluation (left out of the JSON when empty, as in [`Self::without_records`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub records: Vec<EpisodeRecord>,
}

impl EvaluationReport {
    /// The report without its episode records: what compares two runs' scores, and the compact JSON
    /// form `furuta evaluate --json` prints.
    pub fn without_records(&self) -> Self {
        Self { records: Vec::new(), ..self.clone() }
    }
}

/// What the evaluator wants next.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    Run(EpisodeSpec),
    Done(EvaluationReport),
    /// The evaluation was abandoned (an episode kept faulting); the error says which.
    Failed(EvaluatorError),
}

#[derive(Debug, Clone)]
enum Stage {
    Performance,
    /// The `index`-th search of the kind.
    Search {
        index: usize,
        search: MarginSearch,
    },
    Recheck {
        index: usize,
        level: f64,
    },
    Done,
}

#[derive(Debug, Clone)]
struct Pending {
    phase: Phase,
    spec: EpisodeSpec,
    attempts: u32,
}

/// The whole evaluation of one candidate, ask/tell: `next` gives the episode to run, `report` takes
/// its outcome. Sequence: `performance_episodes` at κ = 1, d = 0; the margin search of `kind` (the
/// first `runs_per_level` of those episodes are runs of its nominal level when
/// `nominal_level_from_performance`); if
/// the normalised margin reaches `recheck.threshold`, `recheck.runs` long episodes at the margin level
/// (stopping at the first unstable one, which flags an outlier). Kind `gain+delay` runs the gain
/// search and its re-check, then the delay search and its re-check (skipped when the nominal loop
/// was not stable: both margins are then 0).
///
/// Randomness, all derived from (cfg.seed, candidate id) so a candidate's specs never depend on what
/// ran before it: key = mix(seed, candidate_id); initial states come from SplitMix64(mix(key, 2⁶⁴−1)),
/// four uniforms per new episode in issue order; the plant seed of the i-th new episode (i = 0, 1, …)
/// is mix(key, i). A faulted episode is re-issued with the same spec (seed, initial state, κ, d) under
/// a new episode id.
#[derive(Debug, Clone)]
pub struct CandidateEvaluator {
    cfg: EvaluatorConfig,
    candidate_id: u32,
    gains: [f64; 4],
    kind: RobustnessKind,
    scenario: String,
    key: u64,
    initial_rng: SplitMix64,
    next_id: u32,
    issued: u64,
    stage: Stage,
    pending: Option<Pending>,
    returns: Vec<f64>,
    /// Whether each performance episode was stable, in order: the first `runs_per_level` are runs
    /// of the margin searches' nominal level when `nominal_level_from_performance`.
    performance_stable: Vec<bool>,
    margins: Vec<MarginResult>,
    rechecks: u32,
    outlier: bool,
    records: Vec<EpisodeRecord>,
    faults: u32,
    failure: Option<EvaluatorError>,
}

impl CandidateEvaluator {
    pub fn new(
        cfg: &EvaluatorConfig,
        candidate_id: u32,
        gains: [f64; 4],
        kind: RobustnessKind,
        scenario: &str,
    ) -> Result<Self, EvaluatorError> {
        cfg.validate()?;
        if let Some((index, &value)) = gains.iter().enumerate().find(|(_, g)| !g.is_finite()) {
            return Err(EvaluatorError::NonFiniteGain { candidate_id, index, value });
        }
        let key = mix(cfg.seed, candidate_id as u64);
        Ok(Self {
            cfg: cfg.clone(),
            candidate_id,
            gains,
            kind,
            scenario: scenario.to_owned(),
            key,
            initial_rng: SplitMix64::new(mix(key, u64::MAX)),
            next_id: 0,
            issued: 0,
            stage: Stage::Performance,
            pending: None,
            returns: Vec::new(),
            performance_stable: Vec::new(),
            margins: Vec::new(),
            rechecks: 0,
            outlier: false,
            records: Vec::new(),
            faults: 0,
            failure: None,
        })
    }

    /// Episode ids start here (default 0): give each candidate a fresh range so that late messages of
    /// an earlier episode can never be mistaken for the current one.
    pub fn with_first_episode_id(mut self, first: u32) -> Self {
        self.next_id = first;
        self
    }

    pub fn candidate_id(&self) -> u32 {
        self.candidate_id
    }

    pub fn gains(&self) -> [f64; 4] {
        self.gains
    }

    /// The id the next new or re-issued episode will get (to continue a node-wide counter).
    pub fn next_episode_id(&self) -> u32 {
        self.next_id
    }

    /// Episodes run so far, faulted re-runs included, and how many of them faulted (also known
    /// when the evaluation fails: the episodes were run all the same).
    pub fn episodes_run(&self) -> (u32, u32) {
        (self.records.len() as u32, self.faults)
    }

    /// Rig-seconds in the episodes run so far (steps × Ts, faulted ones included).
    pub fn episode_time(&self) -> f64 {
        self.records.iter().map(|r| f64::from(r.outcome.steps)).fold(0.0, |a, b| a + b) * self.cfg.sample_period()
    }

    /// The ids of the episodes run so far, faulted ones included.
    pub fn episode_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.records.iter().map(|r| r.spec.episode_id)
    }

    /// The next episode to run (the same one again until its outcome is reported), or the report.
    #[allow(clippy::should_implement_trait)] // the brief's name; this is no iterator (it never ends by None)
    pub fn next(&mut self) -> Next {
        if let Some(error) = &self.failure {
            return Next::Failed(error.clone());
        }
        if let Some(pending) = &self.pending {
            return Next::Run(pending.spec.clone());
        }
        loop {
            let (phase, kappa, delay_steps, duration) = match &mut self.stage {
                Stage::Performance if self.returns.len() < self.cfg.performance_episodes as usize => {
                    (Phase::Performance, 1.0, 0, self.cfg.episode_duration)
                }
                Stage::Performance => {
                    self.stage = self.search_stage(0);
                    continue;
                }
                Stage::Search { index, search } => match search.next() {
                    MarginStep::Run { level } => {
                        let (kappa, delay) = level_to_kappa_delay(self.kind.searches()[*index], level);
                        (Phase::Search, kappa, delay, self.cfg.episode_duration)
                    }
                    MarginStep::Done(result) => {
                        let index = *index;
                        let recheck = self.cfg.recheck.enabled && result.normalised >= self.cfg.recheck.threshold && result.level.is_some();
                        let stable_nominal = result.stable_nominal;
                        self.stage = match result.level {
                            Some(level) if recheck => Stage::Recheck { index, level },
                            _ if stable_nominal => self.search_stage(index + 1),
                            _ => Stage::Done,
                        };
                        self.margins.push(result);
                        self.rechecks = 0;
                        continue;
                    }
                },
                Stage::Recheck { index, level } => {
                    let (index, level) = (*index, *level);
                    if self.outlier || self.rechecks >= self.cfg.recheck.runs {
                        self.stage = self.search_stage(index + 1);
                        continue;
                    }
                    let (kappa, delay) = level_to_kappa_delay(self.kind.searches()[index], level);
                    (Phase::Recheck, kappa, delay, self.cfg.recheck.duration)
                }
                Stage::Done => return Next::Done(self.build_report()),
            };
            let spec = self.new_spec(kappa, delay_steps, duration);
            self.pending = Some(Pending { phase, spec: spec.clone(), attempts: 1 });
            return Next::Run(spec);
        }
    }

    /// The outcome of the pending episode. A faulted outcome re-issues the same spec under a new id
    /// (up to `max_fault_retries` times, then the evaluation fails).
    pub fn report(&mut self, episode_id: u32, outcome: EpisodeOutcome) -> Result<(), EvaluatorError> {
        if let Some(error) = &self.failure {
            return Err(error.clone());
        }
        let candidate_id = self.candidate_id;
        let Some(pending) = &mut self.pending else {
            return Err(EvaluatorError::NoEpisodePending { candidate_id, got: episode_id });
        };
        if pending.spec.episode_id != episode_id {
            return Err(EvaluatorError::WrongEpisode { candidate_id, expected: pending.spec.episode_id, got: episode_id });
        }
        if !outcome.fault && !outcome.mean_reward.is_finite() {
            return Err(EvaluatorError::InvalidOutcome { candidate_id, episode_id, reason: "non-finite mean reward" });
        }
        self.records.push(EpisodeRecord { phase: pending.phase, spec: pending.spec.clone(), outcome: outcome.clone() });
        if outcome.fault {
            self.faults += 1;
            if pending.attempts > self.cfg.max_fault_retries {
                let error = EvaluatorError::TooManyFaults {
                    candidate_id,
                    episode_id,
                    attempts: pending.attempts,
                    max_retries: self.cfg.max_fault_retries,
                };
                self.failure = Some(error.clone());
                return Err(error);
            }
            pending.attempts += 1;
            pending.spec.episode_id = self.next_id;
            self.next_id = self.next_id.wrapping_add(1);
            return Ok(());
        }
        let stable = outcome.stable;
        match (pending.phase, &mut self.stage) {
            (Phase::Performance, _) => {
                self.returns.push(outcome.mean_reward);
                self.performance_stable.push(stable);
            }
            (Phase::Search, Stage::Search { search, .. }) => search.tell(stable),
            (Phase::Recheck, _) => {
                self.rechecks += 1;
                self.outlier |= !stable;
            }
            (Phase::Search, _) => unreachable!("a search episode is only pending during the search"),
        }
        self.pending = None;
        Ok(())
    }

    /// The `index`-th search of the kind, or Done past the last.
    fn search_stage(&self, index: usize) -> Stage {
        match self.kind.searches().get(index) {
            None => Stage::Done,
            Some(&kind) => {
                let grid = self.cfg.grid(kind).expect("validated in new").expect("a single margin has a grid");
                let mut search = MarginSearch::new(kind, &grid, self.cfg.runs_per_level, self.cfg.sample_period())
                    .expect("grid validated in new")
                    .splitting_at(self.cfg.search_split);
                if self.cfg.nominal_level_from_performance {
                    // The search stops taking them at the first unstable one, or once the level
                    // has its runs; with fewer performance episodes it runs the rest itself.
                    for &stable in self.performance_stable.iter().take(self.cfg.runs_per_level as usize) {
                        search.tell_nominal_run_made_elsewhere(stable);
                    }
                }
                Stage::Search { index, search }
            }
        }
    }

    fn new_spec(&mut self, kappa: f64, delay_steps: u32, duration: f64) -> EpisodeSpec {
        let range = self.cfg.initial_state_range_deg;
        let initial_state = std::array::from_fn(|i| range[i].to_radians() * (2.0 * self.initial_rng.next_f64() - 1.0));
        let spec = EpisodeSpec {
            episode_id: self.next_id,
            candidate_id: self.candidate_id,
            gains: self.gains,
            kappa,
            delay_steps,
            duration,
            failure_angle: self.cfg.failure_angle_deg.to_radians(),
            seed: mix(self.key, self.issued),
            scenario: self.scenario.clone(),
            initial_state,
        };
        self.next_id = self.next_id.wrapping_add(1);
        self.issued += 1;
        spec
    }

    fn build_report(&self) -> EvaluationReport {
        let performance_raw = self.returns.iter().sum::<f64>() / self.returns.len() as f64;
        let (robustness_raw, robustness, margin_level, stable_nominal) = match self.margins.first() {
            Some(m) => (m.raw, m.normalised, m.level, m.stable_nominal),
            None => (0.0, 0.0, None, self.performance_stable.iter().all(|&s| s)),
        };
        let searched = self.kind.searches().len();
        let margin = |i: usize, f: fn(&MarginResult) -> f64| self.margins.get(i).map_or(0.0, f);
        EvaluationReport {
            candidate_id: self.candidate_id,
            gains: self.gains,
            performance_raw,
            performance: self.cfg.normalise_performance(performance_raw),
            robustness_raw,
            robustness,
            robustness_kind: self.kind,
            margins_raw: (0..searched).map(|i| margin(i, |m| m.raw)).collect(),
            margins: (0..searched).map(|i| margin(i, |m| m.normalised)).collect(),
            margin_level,
            episodes: self.records.len() as u32,
            faults: self.faults,
            episode_time: self.episode_time(),
            reset_time: 0.0,
            stable_nominal,
            outlier: self.outlier,
            records: self.records.clone(),
        }
    }
}

/// The (κ, delay) of a search level of `kind`.
fn level_to_kappa_delay(kind: RobustnessKind, level: f64) -> (f64, u32) {
    match kind {
        RobustnessKind::Delay => (1.0, level as u32),
        _ => (level, 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::splitmix64;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn outcome(stable: bool, mean_reward: f64) -> EpisodeOutcome {
        EpisodeOutcome { mean_reward, steps: 2500, stable, failed: false, fail_time: 0.0, fault: false, missed: 0 }
    }

    /// The scripted plant: stable iff κ ≥ 0.37 and d ≤ 12; the return depends on the initial state.
    fn oracle(spec: &EpisodeSpec) -> EpisodeOutcome {
        outcome(spec.kappa >= 0.37 && spec.delay_steps <= 12, scripted_return(spec))
    }
    fn scripted_return(spec: &EpisodeSpec) -> f64 {
        -(5.0 + 100.0 * spec.initial_state[0].abs())
    }

    /// Runs an evaluation to its end with `plant`; returns the report and every spec issued.
    fn drive(ev: &mut CandidateEvaluator, mut plant: impl FnMut(&EpisodeSpec) -> EpisodeOutcome) -> (EvaluationReport, Vec<EpisodeSpec>) {
        let mut specs = Vec::new();
        loop {
            match ev.next() {
                Next::Run(spec) => {
                    let o = plant(&spec);
                    ev.report(spec.episode_id, o).unwrap();
                    specs.push(spec);
                }
                Next::Done(report) => return (report, specs),
                Next::Failed(e) => panic!("{e}"),
            }
        }
    }

    /// The default protocol with the margin search bisecting (`search_split: 0.5`), the search
    /// the hand-traced level sequences below follow; the default split has a test of its own.
    fn bisecting() -> EvaluatorConfig {
        EvaluatorConfig { search_split: 0.5, ..EvaluatorConfig::default() }
    }

    fn evaluator(kind: RobustnessKind) -> CandidateEvaluator {
        CandidateEvaluator::new(&bisecting(), 7, [-2.0, 30.0, -1.5, 2.5], kind, "standard").unwrap()
    }

    /// The margin search's nominal level on runs of its own (`nominal_level_from_performance: false`).
    fn evaluator_own_nominal(kind: RobustnessKind) -> CandidateEvaluator {
        let cfg = EvaluatorConfig { nominal_level_from_performance: false, ..bisecting() };
        CandidateEvaluator::new(&cfg, 7, [-2.0, 30.0, -1.5, 2.5], kind, "standard").unwrap()
    }

    fn count(specs: &[EpisodeSpec], f: impl Fn(&EpisodeSpec) -> bool) -> usize {
        specs.iter().filter(|s| f(s)).count()
    }

    #[test]
    fn gain_and_delay_margins_are_both_searched_in_order() {
        let (both, specs) = drive(&mut evaluator(RobustnessKind::GainDelay), oracle);
        let (gain, _) = drive(&mut evaluator(RobustnessKind::Gain), oracle);
        let (delay, _) = drive(&mut evaluator(RobustnessKind::Delay), oracle);
        // The oracle's boundaries: κ_min = 0.37, d* = 12 samples = 24 ms of a 60-sample grid.
        assert_eq!(both.margins_raw, vec![0.37, 12.0 * 0.002]);
        assert!((both.margins[0] - 0.63).abs() < 1e-12 && (both.margins[1] - 0.2).abs() < 1e-12, "{:?}", both.margins);
        assert_eq!((both.robustness_raw, both.robustness), (gain.robustness_raw, gain.robustness));
        assert_eq!(gain.margins, vec![gain.robustness]);
        // One set of performance episodes, then each search (and re-check) as it runs alone.
        let perf = EvaluatorConfig::default().performance_episodes;
        assert_eq!(both.episodes, gain.episodes + delay.episodes - perf);
        // Gain levels (d = 0) all come before the first delayed episode.
        let first_delay = specs.iter().position(|s| s.delay_steps > 0).unwrap();
        assert!(specs[first_delay..].iter().all(|s| s.kappa == 1.0));
        assert!(specs[..first_delay].iter().any(|s| s.kappa < 1.0));
        // Not nominally stable: neither search goes past the nominal level; both margins are 0.
        let (none, _) = drive(&mut evaluator(RobustnessKind::GainDelay), |s| outcome(false, scripted_return(s)));
        assert_eq!((none.margins.clone(), none.stable_nominal), (vec![0.0, 0.0], false));
        assert_eq!(none.episodes, perf, "the nominal level is decided on the performance episodes");
    }

    #[test]
    fn gain_margin_with_recheck() {
        let (r, specs) = drive(&mut evaluator_own_nominal(RobustnessKind::Gain), oracle);
        assert_eq!(r.margin_level, Some(0.37));
        assert_eq!(r.robustness_raw, 0.37);
        assert!((r.robustness - 0.63).abs() < 1e-12);
        // Hand-traced bisection over 1.00, 0.99, …, 0.01 (index j ↔ κ = 1 − j/100, stable iff j ≤ 63):
        // nominal (5 runs); 50 ✓, 75 ✗, 62 ✓, 68 ✗, 65 ✗, 63 ✓, 64 ✗ → 5 + 3·5 + 4·1 = 24 search runs;
        // 0.63 ≥ 0.5 ⇒ 5 re-checks at κ = 0.37 for 10 s. Total 10 + 24 + 5.
        assert_eq!(r.episodes, 39);
        assert_eq!(specs.len(), 39);
        assert_eq!(count(&specs[..10], |s| s.kappa == 1.0 && s.delay_steps == 0 && s.duration == 5.0), 10);
        let search: Vec<f64> = specs[10..34].iter().map(|s| s.kappa).collect();
        let expected: Vec<f64> = [(1.0, 5), (0.5, 5), (0.25, 1), (0.38, 5), (0.32, 1), (0.35, 1), (0.37, 5), (0.36, 1)]
            .iter()
            .flat_map(|&(k, n)| std::iter::repeat_n(k, n))
            .collect();
        assert_eq!(search, expected);
        assert_eq!(count(&specs[34..], |s| s.kappa == 0.37 && s.duration == 10.0 && s.delay_steps == 0), 5);
        assert!(r.stable_nominal && !r.outlier);
        assert_eq!(r.robustness_kind, RobustnessKind::Gain);
        // Performance: mean of the ten scripted returns, normalised on [−20, 0] → [0.5, 1].
        let mean = specs[..10].iter().map(scripted_return).sum::<f64>() / 10.0;
        assert!((r.performance_raw - mean).abs() < 1e-12);
        assert!((r.performance - (0.5 + 0.5 * (mean + 20.0) / 20.0)).abs() < 1e-12);
        assert!(specs.iter().all(|s| s.failure_angle == 20.0 * DEG && s.scenario == "standard" && s.candidate_id == 7));
        assert_eq!(r.records.len(), 39);
        assert_eq!(r.records.iter().filter(|x| x.phase == Phase::Recheck).count(), 5);
    }

    /// The default protocol (the nominal level from the performance episodes, the search split at
    /// 0.75) finds the same κ_min on the scripted plant as bisection, in fewer runs.
    #[test]
    fn the_default_split_finds_the_same_margin_in_fewer_runs() {
        let mut ev =
            CandidateEvaluator::new(&EvaluatorConfig::default(), 7, [-2.0, 30.0, -1.5, 2.5], RobustnessKind::Gain, "standard").unwrap();
        let (r, specs) = drive(&mut ev, oracle);
        assert_eq!(r.margin_level, Some(0.37));
        // Hand-traced (index j ↔ κ = 1 − j/100, stable iff j ≤ 63; next = stable + ⌊0.75 · width⌋):
        // (0, 100) → 75 ✗; (0, 75) → 56 ✓; (56, 75) → 70 ✗; (56, 70) → 66 ✗; (56, 66) → 63 ✓;
        // (63, 66) → 65 ✗; (63, 65) → 64 ✗: 2·5 + 5·1 = 15 search runs (bisection: 19), then the
        // 5 re-checks. Total 10 + 15 + 5.
        let search: Vec<f64> = specs[10..25].iter().map(|s| s.kappa).collect();
        let expected: Vec<f64> = [(0.25, 1), (0.44, 5), (0.30, 1), (0.34, 1), (0.37, 5), (0.35, 1), (0.36, 1)]
            .iter()
            .flat_map(|&(k, n)| std::iter::repeat_n(k, n))
            .collect();
        assert_eq!(search, expected);
        assert_eq!(count(&specs[25..], |s| s.kappa == 0.37 && s.duration == 10.0), 5);
        assert_eq!((r.episodes, specs.len()), (30, 30));
    }

    #[test]
    fn delay_margin_without_recheck() {
        let (r, specs) = drive(&mut evaluator_own_nominal(RobustnessKind::Delay), oracle);
        // Bisection over 0…60 (stable iff d ≤ 12): nominal; 30 ✗, 15 ✗, 7 ✓, 11 ✓, 13 ✗, 12 ✓
        // → 5 + 3·5 + 3·1 = 23; 12/60 = 0.2 < 0.5: no re-check.
        assert_eq!(r.margin_level, Some(12.0));
        assert!((r.robustness_raw - 12.0 * 0.002).abs() < 1e-15);
        assert!((r.robustness - 0.2).abs() < 1e-15);
        assert_eq!(r.episodes, 33);
        let delays: Vec<u32> = specs[10..].iter().map(|s| s.delay_steps).collect();
        let expected: Vec<u32> =
            [(0, 5), (30, 1), (15, 1), (7, 5), (11, 5), (13, 1), (12, 5)].iter().flat_map(|&(d, n)| std::iter::repeat_n(d, n)).collect();
        assert_eq!(delays, expected);
        assert!(specs.iter().all(|s| s.kappa == 1.0));
    }

    #[test]
    fn upper_gain_margin_at_the_grid_end() {
        let (r, specs) = drive(&mut evaluator_own_nominal(RobustnessKind::UpperGain), oracle);
        // Always stable above 1: bisection of 81 levels needs ⌈log₂ 81⌉ = 7 levels after the nominal,
        // all stable: 10 + 8·5 + 5 re-checks at κ = 5.
        assert_eq!((r.margin_level, r.robustness), (Some(5.0), 1.0));
        assert_eq!(r.episodes, 55);
        assert_eq!(count(&specs, |s| s.duration == 10.0 && s.kappa == 5.0), 5);
    }

    #[test]
    fn kind_none_runs_only_the_performance_episodes() {
        let (r, _) = drive(&mut evaluator(RobustnessKind::None), oracle);
        assert_eq!((r.episodes, r.robustness, r.robustness_raw, r.margin_level), (10, 0.0, 0.0, None));
        assert!(r.stable_nominal);
        let (r, _) = drive(&mut evaluator(RobustnessKind::None), |s| outcome(s.episode_id != 3, -1.0));
        assert!(!r.stable_nominal);
    }

    #[test]
    fn unstable_nominal_gives_zero_robustness() {
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay] {
            let (r, _) = drive(&mut evaluator_own_nominal(kind), |s| outcome(false, scripted_return(s)));
            // 10 performance episodes, then the nominal level fails at its first run.
            assert_eq!(r.episodes, 11, "{kind:?}");
            assert_eq!((r.robustness, r.robustness_raw, r.stable_nominal, r.outlier), (0.0, 0.0, false, false));
            assert_eq!(r.robustness_kind, kind);
            // Judged on the performance episodes: nothing runs after them.
            let (r, _) = drive(&mut evaluator(kind), |s| outcome(false, scripted_return(s)));
            assert_eq!(r.episodes, 10, "{kind:?}");
            assert_eq!((r.robustness, r.robustness_raw, r.stable_nominal, r.outlier), (0.0, 0.0, false, false));
        }
    }

    #[test]
    fn the_nominal_level_is_judged_on_the_first_performance_episodes() {
        // Hand-traced as in `gain_margin_with_recheck`, the nominal level's 5 runs now being the
        // first 5 performance episodes: 50 ✓, 75 ✗, 62 ✓, 68 ✗, 65 ✗, 63 ✓, 64 ✗ → 3·5 + 4·1 = 19
        // search runs, then 5 re-checks. Total 10 + 19 + 5.
        let (r, specs) = drive(&mut evaluator(RobustnessKind::Gain), oracle);
        assert_eq!((r.episodes, specs.len()), (34, 34));
        assert!(specs[..10].iter().all(|s| s.kappa == 1.0 && s.delay_steps == 0 && s.duration == 5.0));
        let search: Vec<f64> = specs[10..29].iter().map(|s| s.kappa).collect();
        let expected: Vec<f64> = [(0.5, 5), (0.25, 1), (0.38, 5), (0.32, 1), (0.35, 1), (0.37, 5), (0.36, 1)]
            .iter()
            .flat_map(|&(k, n)| std::iter::repeat_n(k, n))
            .collect();
        assert_eq!(search, expected);
        assert_eq!(count(&specs[29..], |s| s.kappa == 0.37 && s.duration == 10.0), 5);
        assert!(r.stable_nominal && !r.outlier && r.margin_level == Some(0.37));
        // Where stability depends on the level alone, every kind finds the margin it found with a
        // nominal level of its own, runs_per_level episodes sooner per search.
        let per_level = EvaluatorConfig::default().runs_per_level;
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay, RobustnessKind::GainDelay] {
            let (new, _) = drive(&mut evaluator(kind), oracle);
            let (old, _) = drive(&mut evaluator_own_nominal(kind), oracle);
            assert_eq!(
                (&new.margins_raw, new.stable_nominal, new.outlier),
                (&old.margins_raw, old.stable_nominal, old.outlier),
                "{kind:?}"
            );
            assert_eq!(new.episodes + per_level * kind.searches().len() as u32, old.episodes, "{kind:?}");
        }
        // Only the first runs_per_level performance episodes count: an unstable 6th leaves the
        // nominal level stable (as 5 runs of its own would have been), an unstable 5th does not.
        let (r, _) = drive(&mut evaluator(RobustnessKind::Gain), |s| outcome(s.episode_id != 5 && s.kappa >= 0.37, -1.0));
        assert_eq!((r.stable_nominal, r.margin_level), (true, Some(0.37)));
        let (r, _) = drive(&mut evaluator(RobustnessKind::Gain), |s| outcome(s.episode_id != 4 && s.kappa >= 0.37, -1.0));
        assert_eq!((r.stable_nominal, r.margin_level, r.episodes), (false, None, 10));
        // With 2 performance episodes the nominal level runs the other 3 of its 5 itself.
        let cfg = EvaluatorConfig { performance_episodes: 2, ..bisecting() };
        let (r, specs) = drive(&mut CandidateEvaluator::new(&cfg, 7, [0.0; 4], RobustnessKind::Gain, "standard").unwrap(), oracle);
        assert!(specs[..5].iter().all(|s| s.kappa == 1.0) && specs[5].kappa == 0.5, "{:?}", &specs[..6]);
        assert_eq!((r.margin_level, r.episodes), (Some(0.37), 2 + 3 + 19 + 5));
    }

    #[test]
    fn same_seed_same_specs_and_documented_derivation() {
        let (_, a) = drive(&mut evaluator(RobustnessKind::Gain), oracle);
        let (_, b) = drive(&mut evaluator(RobustnessKind::Gain), oracle);
        assert_eq!(a, b);
        // Plant seed of the i-th episode = mix(mix(seed, candidate), i), with mix(a, b) =
        // splitmix64(a ^ splitmix64(b)) written out here.
        let (config_seed, candidate) = (0u64, 7u64);
        let key = splitmix64(config_seed ^ splitmix64(candidate));
        for (i, spec) in a.iter().enumerate() {
            assert_eq!(spec.seed, splitmix64(key ^ splitmix64(i as u64)));
            assert_eq!(spec.episode_id, i as u32);
        }
        // Initial states inside the box, not all alike.
        let range = [2.0 * DEG, 2.0 * DEG, 5.0 * DEG, 5.0 * DEG];
        assert!(a.iter().all(|s| (0..4).all(|i| s.initial_state[i].abs() <= range[i])));
        assert!(a.windows(2).all(|w| w[0].initial_state != w[1].initial_state));
        // Another candidate or config seed gives other seeds and states.
        let cfg = EvaluatorConfig::default();
        let mut other = CandidateEvaluator::new(&cfg, 8, [-2.0, 30.0, -1.5, 2.5], RobustnessKind::Gain, "standard").unwrap();
        let (_, c) = drive(&mut other, oracle);
        assert!(a.iter().zip(&c).all(|(x, y)| x.seed != y.seed && x.initial_state != y.initial_state));
        let cfg = EvaluatorConfig { seed: 1, ..bisecting() };
        let mut other = CandidateEvaluator::new(&cfg, 7, [-2.0, 30.0, -1.5, 2.5], RobustnessKind::Gain, "standard").unwrap();
        let (_, d) = drive(&mut other, oracle);
        assert!(a.iter().zip(&d).all(|(x, y)| x.seed != y.seed));
    }

    #[test]
    fn initial_states_are_uniform_in_the_range() {
        // Monte Carlo over many candidates: each component has mean 0 and variance range²/3.
        let cfg = EvaluatorConfig::default();
        let mut xs = Vec::new();
        for candidate in 0..400 {
            let mut ev = CandidateEvaluator::new(&cfg, candidate, [0.0; 4], RobustnessKind::None, "standard").unwrap();
            xs.extend(drive(&mut ev, oracle).1.into_iter().map(|s| s.initial_state));
        }
        let n = xs.len() as f64;
        for (i, range) in [2.0 * DEG, 2.0 * DEG, 5.0 * DEG, 5.0 * DEG].into_iter().enumerate() {
            let mean = xs.iter().map(|x| x[i]).sum::<f64>() / n;
            let var = xs.iter().map(|x| x[i] * x[i]).sum::<f64>() / n;
            let se = (range * range / 3.0 / n).sqrt();
            assert!(mean.abs() < 5.0 * se, "component {i}: mean {mean}");
            assert!((var / (range * range / 3.0) - 1.0).abs() < 0.05, "component {i}: var {var}");
        }
    }

    #[test]
    fn first_episode_id_is_honoured() {
        let mut ev = evaluator(RobustnessKind::Delay).with_first_episode_id(1000);
        let (_, specs) = drive(&mut ev, oracle);
        assert!(specs.iter().enumerate().all(|(i, s)| s.episode_id == 1000 + i as u32));
        assert_eq!(ev.next_episode_id(), 1000 + specs.len() as u32);
    }

    #[test]
    fn faulted_episode_is_reissued_with_the_same_spec() {
        let mut ev = evaluator(RobustnessKind::Delay);
        let (clean, _) = drive(&mut evaluator(RobustnessKind::Delay), oracle);
        // Fault the 3rd episode issued once, and the 15th three times in a row (attempts 1–3 of 4).
        let mut issued = Vec::new();
        let (r, specs) = drive(&mut ev, |s| {
            issued.push(s.clone());
            match issued.len() {
                3 | 15 | 16 | 17 => EpisodeOutcome::faulted(),
                _ => oracle(s),
            }
        });
        let same_but_id = |a: &EpisodeSpec, b: &EpisodeSpec| EpisodeSpec { episode_id: b.episode_id, ..a.clone() } == *b;
        assert!(same_but_id(&specs[2], &specs[3]) && specs[3].episode_id == specs[2].episode_id + 1);
        assert!(same_but_id(&specs[15], &specs[16]) && same_but_id(&specs[15], &specs[17]));
        assert!(!same_but_id(&specs[3], &specs[4]));
        // The margins are those of the clean run; the re-runs are counted.
        assert_eq!((r.margin_level, r.robustness, r.performance_raw), (clean.margin_level, clean.robustness, clean.performance_raw));
        assert_eq!((r.episodes, r.faults), (clean.episodes + 4, 4));
        assert_eq!(r.records.iter().filter(|x| x.outcome.fault).count(), 4);
    }

    #[test]
    fn too_many_faults_abandon_the_evaluation() {
        let mut ev = evaluator(RobustnessKind::Gain); // max_fault_retries = 3: 4 attempts
        for attempt in 1..=4 {
            let Next::Run(spec) = ev.next() else { panic!("expected an episode") };
            let result = ev.report(spec.episode_id, EpisodeOutcome::faulted());
            if attempt < 4 {
                result.unwrap();
            } else {
                let err = result.unwrap_err();
                assert!(matches!(err, EvaluatorError::TooManyFaults { attempts: 4, max_retries: 3, .. }), "{err}");
                assert!(matches!(ev.next(), Next::Failed(e) if e == err));
            }
        }
        assert_eq!(ev.episodes_run(), (4, 4), "every attempt ran and faulted");
    }

    #[test]
    fn outlier_is_flagged_and_the_margin_kept() {
        // Stable in 5 s episodes, unstable in the 10 s re-check.
        let plant = |s: &EpisodeSpec| outcome(s.kappa >= 0.37 && s.duration <= 5.0, -3.0);
        let (r, specs) = drive(&mut evaluator(RobustnessKind::Gain), plant);
        assert!(r.outlier);
        assert_eq!(r.margin_level, Some(0.37));
        assert!((r.robustness - 0.63).abs() < 1e-12);
        assert_eq!(r.episodes, 10 + 19 + 1, "the re-check stops at its first unstable run");
        assert_eq!(specs.last().unwrap().duration, 10.0);
        // Below the threshold nothing is re-checked, so nothing is flagged.
        let cfg = EvaluatorConfig { recheck: crate::RecheckConfig { threshold: 0.7, ..Default::default() }, ..bisecting() };
        let mut ev = CandidateEvaluator::new(&cfg, 7, [0.0; 4], RobustnessKind::Gain, "standard").unwrap();
        let (r, _) = drive(&mut ev, plant);
        assert_eq!((r.outlier, r.episodes), (false, 29));
    }

    #[test]
    fn wrong_or_unknown_ids_are_errors() {
        let mut ev = evaluator(RobustnessKind::Gain);
        assert_eq!(ev.report(0, outcome(true, -1.0)), Err(EvaluatorError::NoEpisodePending { candidate_id: 7, got: 0 }));
        let Next::Run(spec) = ev.next() else { panic!() };
        assert_eq!(ev.next(), Next::Run(spec.clone()), "next repeats the pending episode");
        assert_eq!(
            ev.report(spec.episode_id + 5, outcome(true, -1.0)),
            Err(EvaluatorError::WrongEpisode { candidate_id: 7, expected: spec.episode_id, got: spec.episode_id + 5 })
        );
        assert!(matches!(ev.report(spec.episode_id, outcome(true, f64::NAN)), Err(EvaluatorError::InvalidOutcome { .. })));
        ev.report(spec.episode_id, outcome(true, -1.0)).unwrap();
        assert!(matches!(ev.report(spec.episode_id, outcome(true, -1.0)), Err(EvaluatorError::NoEpisodePending { .. })));
        let Next::Run(second) = ev.next() else { panic!() };
        assert_eq!(second.episode_id, spec.episode_id + 1);
    }

    #[test]
    fn non_finite_gains_are_rejected() {
        let err = CandidateEvaluator::new(&EvaluatorConfig::default(), 3, [0.0, f64::NAN, 0.0, 0.0], RobustnessKind::Gain, "standard")
            .unwrap_err();
        assert!(matches!(err, EvaluatorError::NonFiniteGain { candidate_id: 3, index: 1, .. }));
        assert!(err.to_string().contains("θ[1]"));
    }

    #[test]
    fn summary_serialises_with_the_message_keys() {
        let (r, _) = drive(&mut evaluator_own_nominal(RobustnessKind::UpperGain), oracle);
        let json = serde_json::to_value(r.without_records()).unwrap();
        for key in
            ["performance_raw", "performance", "robustness_raw", "robustness", "robustness_kind", "episodes", "stable_nominal", "outlier"]
        {
            assert!(json.get(key).is_some(), "missing {key}: {json}");
        }
        assert_eq!(json["robustness_kind"], "upper-gain");
        assert_eq!(json["episodes"], 55);
        assert_eq!(json["robustness"], 1.0);
        assert!(json.get("records").is_none());
        // The full report serialises too, records included.
        let full = serde_json::to_value(&r).unwrap();
        assert_eq!(full["records"].as_array().unwrap().len(), 55);
        assert_eq!(full["records"][0]["phase"], "performance");
    }
}
