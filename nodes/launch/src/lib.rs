//! The subset of ROS 2 launch XML that furuta-mobo's launcher implements, so the same
//! `launch_scripts/*.launch.xml` run with `ros2 launch` where ROS 2 is installed and with
//! `furuta launch` where it is not.
//!
//! Supported: `<launch>`; `<arg name default description>`; `<let name value>`; `<node pkg exec
//! name namespace args output on_exit>` with `<param name value>`, `<param from>` and `<remap from
//! to>` inside; substitutions `$(var NAME)`, `$(env NAME [DEFAULT])` and `$(dirname)`. Anything
//! else is an error naming the element, so a file never half-works.

mod parse;
mod supervise;

pub use parse::{LaunchPlan, NodeProcess, parse_launch};
pub use supervise::{Supervisor, supervise};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
    #[error("{file}, line {line}: {message}")]
    At { file: String, line: u32, message: String },
    #[error("cannot start node `{node}` ({program}): {source}")]
    Spawn { node: String, program: String, source: std::io::Error },
    #[error("launcher: {0}")]
    Io(#[from] std::io::Error),
}
