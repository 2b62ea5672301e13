//! The serde mirrors of the `.msg` definitions, field for field and in the same order
//! (`definition::tests` checks every struct against its file).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// A time from nanoseconds since the epoch of the clock (sim time starts at 0).
    pub fn from_nanos(ns: u64) -> Self {
        Self { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }

    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    /// The UTC calendar date and time of `secs` seconds since the Unix epoch: (year, month 1–12,
    /// day 1–31, hour, minute, second), by Howard Hinnant's civil_from_days.
    pub fn utc_civil(secs: u64) -> (i64, u32, u32, u32, u32, u32) {
        let days = (secs / 86_400) as i64;
        let rem = (secs % 86_400) as u32;
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z.rem_euclid(146_097);
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let month = (if mp < 10 { mp + 3 } else { mp - 9 }) as u32;
        let year = yoe + era * 400 + i64::from(month <= 2);
        (year, month, day, rem / 3600, rem % 3600 / 60, rem % 60)
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `rosgraph_msgs/msg/Clock`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `rcl_interfaces/msg/Log`: a node's log record on `/rosout` (what rqt_console shows).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Log {
    pub stamp: Time,
    /// [`Log::INFO`] etc.
    pub level: u8,
    /// The node's name.
    pub name: String,
    pub msg: String,
    pub file: String,
    pub function: String,
    pub line: u32,
}

impl Log {
    pub const DEBUG: u8 = 10;
    pub const INFO: u8 = 20;
    pub const WARN: u8 = 30;
    pub const ERROR: u8 = 40;
    pub const FATAL: u8 = 50;
}

/// `std_msgs/msg/String` (named so as not to shadow Rust's `String`; serde sees `String`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename = "String")]
pub struct StringMsg {
    pub data: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w; the identity is w = 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity, as the `.msg` file's defaults.
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[allow(clippy::upper_case_acronyms)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// `furuta_msgs/msg/QubeState`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct QubeState {
    pub stamp: Time,
    pub episode_id: u32,
    pub step: u32,
    pub alpha: f64,
    pub beta: f64,
    pub voltage: f64,
    pub status: u8,
}

impl QubeState {
    pub const STATUS_RUNNING: u8 = 0;
    pub const STATUS_DONE: u8 = 1;
    pub const STATUS_FAILED: u8 = 2;
    pub const STATUS_FAULT: u8 = 3;
    pub const STATUS_COMM_FAULT: u8 = 4;

    /// The last sample of its episode: no command is expected for it.
    pub fn is_final(&self) -> bool {
        self.status != Self::STATUS_RUNNING
    }
}

/// `furuta_msgs/msg/QubeCommand`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct QubeCommand {
    pub stamp: Time,
    pub episode_id: u32,
    pub step: u32,
    pub voltage: f64,
}

/// `furuta_msgs/msg/EpisodeRequest`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeRequest {
    pub episode_id: u32,
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub kappa: f64,
    pub delay_steps: u32,
    pub duration: f64,
    pub failure_angle: f64,
    pub seed: u64,
    pub scenario: String,
    pub initial_state: [f64; 4],
}

/// `furuta_msgs/msg/EpisodeResult`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub episode_id: u32,
    pub candidate_id: u32,
    pub mean_reward: f64,
    pub steps: u32,
    pub stable: bool,
    pub failed: bool,
    pub fail_time: f64,
    pub fault: bool,
    pub realised_delay: f64,
    pub jitter: f64,
}

/// `furuta_msgs/msg/Candidate`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Candidate {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub method: String,
}

/// `furuta_msgs/msg/Evaluation`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Evaluation {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub performance_raw: f64,
    pub performance: f64,
    pub robustness_raw: f64,
    pub robustness: f64,
    pub robustness_kind: String,
    pub episodes: u32,
    pub stable_nominal: bool,
    pub outlier: bool,
    /// Defaults to empty when reading JSON written before these fields existed (checkpoints).
    #[serde(default)]
    pub margins_raw: Vec<f64>,
    #[serde(default)]
    pub margins: Vec<f64>,
    /// Rig-seconds in episodes and in resets, and which rig: 0, 0, "" in checkpoints written
    /// before these fields existed.
    #[serde(default)]
    pub episode_time: f64,
    #[serde(default)]
    pub reset_time: f64,
    #[serde(default)]
    pub rig: String,
}

/// `furuta_msgs/msg/ParetoPoint`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParetoPoint {
    pub candidate_id: u32,
    pub gains: [f64; 4],
    pub objectives: Vec<f64>,
    pub on_front: bool,
    pub outlier: bool,
}

/// `furuta_msgs/msg/ParetoFront`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParetoFront {
    pub iteration: u32,
    pub hypervolume: f64,
    pub objective_names: Vec<String>,
    pub points: Vec<ParetoPoint>,
    pub elbow_candidate_id: u32,
}
