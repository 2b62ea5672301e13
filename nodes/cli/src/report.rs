//! `furuta report DIR|BAG`: the Pareto set and front, plot and summary of a run directory (from
//! its checkpoint and parameters), or of a training's bag alone (its recorded evaluations and
//! configuration), e.g. when the checkpoint is lost.

use std::path::{Path, PathBuf};

use clap::Args;
use furuta_graph::report::write_run_dir;
use furuta_graph::train::load_result;

use crate::common::{Profile, input_error};

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run directory (holds checkpoint.json and parameters.yaml), or a training's bag (its
    /// directory or .mcap file).
    dir: PathBuf,
    /// Where to write the report of a bag (default: `<bag>-report`); a run directory gets its own.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Plant profile the run trained on (for the elbow controller's scenario table; a bag says it itself).
    #[arg(long, value_enum, default_value = "nominal")]
    plant: Profile,
    /// Scenario the run trained in (for the summary; a bag says it itself).
    #[arg(long, default_value = "standard")]
    scenario: String,
}

/// A bag directory or an MCAP file (not a run directory).
pub fn is_bag(path: &Path) -> bool {
    path.extension().is_some_and(|x| x == "mcap") || (path.is_dir() && path.join("metadata.yaml").is_file())
}

pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let (out, result) = if args.dir.join("checkpoint.json").is_file() {
        (args.dir.clone(), load_result(&args.dir, args.plant.as_str(), &args.scenario)?)
    } else if is_bag(&args.dir) {
        let run = furuta_graph::from_bag::RecordedRun::load(&args.dir).map_err(|e| input_error(e.to_string()))?;
        if run.evaluations.is_empty() {
            return Err(input_error(format!("bag {}: no evaluation recorded (no /evaluator/evaluation messages)", args.dir.display())));
        }
        let out = args.out.clone().unwrap_or_else(|| suffixed(&args.dir, "-report"));
        std::fs::create_dir_all(&out)?;
        (out, run.result()?)
    } else {
        return Err(input_error(format!(
            "{} holds no run (no checkpoint.json) and is no bag (no metadata.yaml, not .mcap)",
            args.dir.display()
        )));
    };
    let files = write_run_dir(&out, &result)?;
    println!("{}", std::fs::read_to_string(&files.summary_md)?);
    println!("report directory: {}", out.display());
    Ok(())
}

/// `path` with a suffix on its last component (`runs/a/bag` → `runs/a/bag-report`).
pub fn suffixed(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "bag".into());
    path.with_file_name(format!("{name}{suffix}"))
}
