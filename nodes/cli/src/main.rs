//! `furuta`: the command line of furuta-mobo. Each subcommand builds its context from the
//! arguments and the parameter files, then hands over to the graph; bad input exits with code 2 and
//! one line naming the problem, a failure while running with code 1.

mod bag;
mod bench_bag;
mod bench_dds;
mod bench_mobo;
mod bench_realtime;
mod bench_rigtime;
mod bench_sim;
mod bench_viewer;
mod common;
mod episode;
mod evaluate;
mod experiment;
mod launch;
mod lqr;
mod margins;
mod node_cmd;
mod on_qube;
mod qube_cmd;
mod report;
mod scenarios;
mod security_cmd;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use common::InputError;

#[derive(Debug, Parser)]
#[command(name = "furuta", version, about = "Robust model-free control of a Furuta pendulum by multi-objective Bayesian optimisation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once per process: its size costs nothing
enum Command {
    /// Print the LQR gains θ = −K in the controller's convention (u = θ·x).
    Lqr(lqr::LqrArgs),
    /// Evaluate one controller in simulation: performance and one robustness margin.
    Evaluate(evaluate::EvaluateArgs),
    /// Analytic margins of the sampled closed loop next to the evaluator's empirical ones.
    Margins(margins::MarginsArgs),
    /// A controller in every test scenario: E[R] (radians), failure rate, mean failure time.
    Scenarios(scenarios::ScenariosArgs),
    /// Run one episode and write its trajectory as CSV.
    Episode(episode::EpisodeArgs),
    /// Train a controller: optimiser, evaluator, controller, simulated plant and recorder as a
    /// node graph; writes the bag, the Pareto set and front, a plot and a summary.
    Train(train::TrainArgs),
    /// The paper's experiments: many trainings in parallel, their controllers tested on the
    /// hardware twin, Table I / II and the fronts' figures.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Run nodes of the graph over DDS (ROS 2): plant, controller, evaluator, optimizer, recorder.
    Node(node_cmd::NodeArgs),
    /// Start the nodes of a ROS 2 launch XML file (the subset in launch_scripts/) and supervise them.
    Launch(launch::LaunchArgs),
    /// Write the Pareto set and front, plot and summary of a run directory.
    Report(report::ReportArgs),
    /// Describe or recover recorded MCAP bags.
    #[command(subcommand)]
    Bag(bag::BagCommand),
    /// The Qube Servo 2 on the lab PC: `furuta qube check [--motion]`.
    #[command(subcommand)]
    Qube(qube_cmd::QubeCommand),
    /// DDS security: an SROS2 keystore and enclaves, without sros2.
    #[command(subcommand)]
    Security(security_cmd::SecurityCommand),
    /// Benchmarks that print their figures.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Episode, candidate-evaluation and routing speed of the simulated experiment.
    Sim(bench_sim::BenchSimArgs),
    /// A training's bag: size per compression, the recorder's rate, recorded vs unrecorded time.
    Bag(bench_bag::BenchBagArgs),
    /// Raw ros2-client ping-pong and the lockstep loop over DDS between two processes.
    Dds(bench_dds::BenchDdsArgs),
    /// The realtime loop over DDS: state-to-command latency and the plant's tick jitter.
    Realtime(bench_realtime::BenchRealtimeArgs),
    /// Where an evaluation's rig time goes (episodes by phase, resets), on the unpaced twin.
    Rigtime(bench_rigtime::BenchRigtimeArgs),
    /// The optimiser on the standard multi-objective test problems (BoTorch's definitions).
    Mobo(bench_mobo::BenchMoboArgs),
    /// What the viewer node (Foxglove WebSocket) costs the graph, without and with a client.
    Viewer(bench_viewer::BenchViewerArgs),
}

fn main() -> ExitCode {
    // stderr as RUST_LOG says (default: warnings), and /rosout from the DDS nodes (INFO and up).
    use tracing_subscriber::prelude::*;
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(furuta_dds::rosout::stderr_filter()))
        .with(furuta_dds::rosout::layer())
        .init();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Launch(args) => match launch::run(args) {
            Ok(code) => return code,
            Err(error) => Err(error),
        },
        Command::Node(args) => node_cmd::run(args),
        Command::Lqr(args) => lqr::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Margins(args) => margins::run(args),
        Command::Episode(args) => episode::run(args),
        Command::Scenarios(args) => scenarios::run(args),
        Command::Train(args) => train::run(args),
        Command::Experiment(command) => experiment::run(command),
        Command::Bag(command) => bag::run(command),
        Command::Report(args) => report::run(args),
        Command::Qube(command) => qube_cmd::run(command),
        Command::Security(command) => security_cmd::run(command),
        Command::Bench(BenchCommand::Sim(args)) => bench_sim::run(args),
        Command::Bench(BenchCommand::Bag(args)) => bench_bag::run(args),
        Command::Bench(BenchCommand::Mobo(args)) => bench_mobo::run(args),
        Command::Bench(BenchCommand::Dds(args)) => bench_dds::run(args),
        Command::Bench(BenchCommand::Realtime(args)) => bench_realtime::run(args),
        Command::Bench(BenchCommand::Rigtime(args)) => bench_rigtime::run(args),
        Command::Bench(BenchCommand::Viewer(args)) => bench_viewer::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) if common::is_input_error(&error) => {
            let what = error.downcast_ref::<InputError>().map_or_else(|| format!("{error:#}"), |e| e.0.clone());
            eprintln!("error: {what}");
            ExitCode::from(2)
        }
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn command_line_is_well_formed() {
        Cli::command().debug_assert();
    }
}
