//! furuta-evaluator: judging episodes and estimating robustness margins, as a pure core.
//!
//! - [`Reward`], [`EpisodeJudge`]: one episode, one sample at a time → [`EpisodeOutcome`].
//! - [`normalise_performance`]: return → [0, 1].
//! - [`MarginSearch`]: ask/tell binary search for a gain or delay margin.
//! - [`CandidateEvaluator`]: the whole evaluation of one candidate as an ask/tell state machine
//!   (performance episodes, margin search, long re-check), free of any plant and any transport.

mod candidate;
mod config;
mod judge;
mod margin;
pub mod node;
mod reward;
mod seed;
mod tracker;

pub use candidate::{CandidateEvaluator, EpisodeRecord, EpisodeSpec, EvaluationReport, Next, Phase};
pub use config::{EvaluatorConfig, GridSpec, RecheckConfig};
pub use judge::{EpisodeJudge, EpisodeOutcome};
pub use margin::{MarginResult, MarginSearch, MarginStep, RobustnessKind};
pub use reward::{AngleUnit, Reward, normalise_performance};
pub use seed::{SplitMix64, mix, splitmix64};
pub use tracker::EpisodeTracker;

/// What is wrong, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvaluatorError {
    #[error("evaluator config: `{field}` {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("candidate {candidate_id}: gain θ[{index}] = {value} is not finite")]
    NonFiniteGain { candidate_id: u32, index: usize, value: f64 },
    #[error("episode judge: step {got} arrived after step {previous} (steps must increase)")]
    StepOutOfOrder { previous: u32, got: u32 },
    #[error("candidate {candidate_id}: outcome for episode {got}, but no episode is pending")]
    NoEpisodePending { candidate_id: u32, got: u32 },
    #[error("candidate {candidate_id}: outcome for episode {got}, but episode {expected} is pending")]
    WrongEpisode { candidate_id: u32, expected: u32, got: u32 },
    #[error("candidate {candidate_id}, episode {episode_id}: invalid outcome ({reason})")]
    InvalidOutcome { candidate_id: u32, episode_id: u32, reason: &'static str },
    #[error(
        "candidate {candidate_id}: episode {episode_id} faulted {attempts} times in a row \
         (max_fault_retries = {max_retries}); evaluation abandoned"
    )]
    TooManyFaults { candidate_id: u32, episode_id: u32, attempts: u32, max_retries: u32 },
    #[error("margin search: only a single margin (gain, upper-gain, delay) has one search")]
    NoSearch,
}
