//! `furuta report DIR`: the Pareto set and front, plot and summary of a run directory, from its
//! checkpoint, parameters and bag (for runs driven by a launch file or stopped early).

use std::path::PathBuf;

use clap::Args;
use furuta_graph::report::write_run_dir;
use furuta_graph::train::load_result;

use crate::common::{Profile, input_error};

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run directory (holds checkpoint.json and parameters.yaml).
    dir: PathBuf,
    /// Plant profile the run trained on (for the elbow controller's scenario table).
    #[arg(long, value_enum, default_value = "nominal")]
    plant: Profile,
    /// Scenario the run trained in (for the summary).
    #[arg(long, default_value = "standard")]
    scenario: String,
}

pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    if !args.dir.join("checkpoint.json").is_file() {
        return Err(input_error(format!("{} holds no run (no checkpoint.json)", args.dir.display())));
    }
    let result = load_result(&args.dir, args.plant.as_str(), &args.scenario)?;
    let files = write_run_dir(&args.dir, &result)?;
    println!("{}", std::fs::read_to_string(&files.summary_md)?);
    Ok(())
}
