//! The furuta-mobo graph in one place: the configs of every node (ROS 2 parameter files in
//! `config/`), the composed graph that runs the real nodes in-process, and the direct runner that
//! drives the same cores (plant, controller, judge, candidate evaluator) in one loop without
//! messages, for speed. A test keeps the two bit-identical.

pub mod configs;
pub mod direct;
pub mod from_bag;
pub mod graph;
pub mod report;
pub mod rig_watch;
pub mod scenarios;
pub mod train;

pub use configs::Configs;
pub use direct::{DirectRunner, TraceRow};
pub use graph::{CandidateSource, ComposedEvaluation, Shared, evaluate_composed, evaluate_composed_from};
pub use train::{Record, TrainMethod, TrainOptions, TrainResult, train};

/// What went wrong, naming the node or the file.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error(transparent)]
    Params(#[from] furuta_runtime::params::ParamError),
    #[error("config: {0}")]
    Inconsistent(String),
    #[error("plant: {0}")]
    Plant(#[from] furuta_plant::PlantError),
    #[error("controller: {0}")]
    Controller(#[from] furuta_controller::ControllerError),
    #[error("evaluator: {0}")]
    Evaluator(#[from] furuta_evaluator::EvaluatorError),
    #[error("graph: {0}")]
    Node(#[from] furuta_runtime::NodeError),
    #[error("graph: {0}")]
    Run(String),
}
