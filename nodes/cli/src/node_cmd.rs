//! `furuta node <name>[+<name>…] [--ros-args …]`: nodes of the graph in this process over DDS
//! (ros2-client / RustDDS), e.g. `furuta node plant+controller` and `furuta node evaluator` in two
//! terminals. The launcher is `furuta_dds::launch` (ROS arguments, parameter files, node options,
//! readiness); this module only mounts it. Environment: `ROS_DOMAIN_ID`,
//! `ROS_AUTOMATIC_DISCOVERY_RANGE` (default LOCALHOST; SUBNET for a lab network),
//! `ROS_LOCALHOST_ONLY`. SIGINT/SIGTERM stop the nodes through their `on_shutdown` (exit 0).

use clap::Args;

use crate::common::input_error;

#[derive(Debug, Args)]
pub struct NodeArgs {
    /// The node(s) to run: plant, controller, evaluator; `+` joins several in one process
    /// (e.g. plant+controller).
    pub name: String,
    /// ROS arguments: --ros-args [-r __node:=NAME] [-r __ns:=/NS] [-r FROM:=TO] [-p NAME:=VALUE]
    /// [--params-file FILE]. Node options as -p: profile:=nominal|twin, joint_state_every:=N,
    /// scenario:=NAME, use_sim_time:=true.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ROS_ARGS")]
    pub ros_args: Vec<String>,
}

pub fn run(args: &NodeArgs) -> anyhow::Result<()> {
    match furuta_dds::launch::run(&args.name, &args.ros_args) {
        Ok(_) => Ok(()),
        Err(error) if error.is_input() => Err(input_error(error.one_line())),
        Err(error) => Err(anyhow::anyhow!(error.one_line())),
    }
}
