//! `furuta-dds-node <plant|controller|evaluator>[+…] [--ros-args …]`: the same launcher as
//! `furuta node`, as a binary of this crate so its tests (and CI) can start node processes without
//! the CLI crate. Exit codes: 0 stopped (a node, SIGINT or SIGTERM), 2 bad input, 1 failure.

use std::process::ExitCode;

fn main() -> ExitCode {
    // stderr as RUST_LOG says (default: warnings), and /rosout from the DDS nodes (INFO and up).
    use tracing_subscriber::prelude::*;
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(furuta_dds::rosout::stderr_filter()))
        .with(furuta_dds::rosout::layer())
        .init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((spec, rest)) = args.split_first() else {
        eprintln!("error: usage: furuta-dds-node <{}>[+…] [--ros-args …]", furuta_dds::launch::node_kinds().join("|"));
        return ExitCode::from(2);
    };
    match furuta_dds::launch::run(spec, rest) {
        Ok(_) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {}", error.one_line());
            ExitCode::from(error.exit_code())
        }
    }
}
