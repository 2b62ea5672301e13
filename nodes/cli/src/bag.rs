//! `furuta bag`: describe, recover, re-judge, export and play recorded bags.

use std::path::{Path, PathBuf};

use clap::Subcommand;

use crate::common::input_error;

#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Topics, types, counts and duration of a bag (file or bag directory), like `ros2 bag info`.
    Info {
        /// The .mcap file or its bag directory.
        path: PathBuf,
    },
    /// Write a new bag from a killed recorder's (or a damaged) bag, keeping every complete chunk and
    /// the complete messages of a cut-off one; the damaged bag is left as it is.
    Recover {
        /// The .mcap file or its bag directory.
        path: PathBuf,
        /// The new bag (default: `<dir>-recovered`, or `<stem>-recovered.mcap` for a file); must not exist.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Re-run the evaluator's judge on every recorded episode (from /qube/state and /qube/command)
    /// and rebuild each candidate's performance and margin. With the recording's own config every
    /// /episode/result and /evaluator/evaluation must be reproduced exactly (exit 1 naming each
    /// difference); with --config, writes the new observations and front.
    Rejudge {
        /// A training's bag (directory or .mcap file), recorded with `--record all`.
        path: PathBuf,
        /// A parameter file applied on top of the recording's (e.g. `evaluator: {ros__parameters:
        /// {stability_alpha_deg: 5.0}}`).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Where to write the re-judged observations and front (default: `<bag>-rejudged`).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Per-episode CSVs (t, step, α, β, commanded and applied V, status flags) and an episode index.
    Export {
        /// A training's bag (directory or .mcap file), recorded with `--record all`.
        path: PathBuf,
        /// The directory to write (created).
        #[arg(long, value_name = "DIR")]
        csv: PathBuf,
    },
}

pub fn run(command: &BagCommand) -> anyhow::Result<()> {
    match command {
        BagCommand::Info { path } => {
            let info = furuta_recorder::info(path).map_err(|e| input_error(e.to_string()))?;
            println!("{info}");
        }
        BagCommand::Recover { path, output } => {
            let output = output.clone().unwrap_or_else(|| furuta_recorder::default_recovery_output(path));
            let report = furuta_recorder::recover(path, &output).map_err(|e| input_error(e.to_string()))?;
            for f in &report.files {
                println!(
                    "{} -> {}: kept {} messages ({} whole chunks{}), dropped {} bytes{}",
                    f.input.display(),
                    f.output.display(),
                    f.messages_kept,
                    f.chunks_kept,
                    if f.salvaged > 0 { format!(", {} from a cut-off chunk", f.salvaged) } else { String::new() },
                    f.bytes_dropped,
                    match &f.stopped_at {
                        Some((offset, why)) => format!(" (stopped at byte {offset}: {why})"),
                        None if f.was_complete => " (the file was complete; summary rebuilt)".to_string(),
                        None => String::new(),
                    }
                );
            }
            println!("recovered bag: {} ({} messages); {} is unchanged", report.output.display(), report.messages_kept, path.display());
        }
        BagCommand::Rejudge { path, config, out } => return rejudge(path, config.as_deref(), out.as_deref()),
        BagCommand::Export { path, csv } => {
            let n = furuta_graph::from_bag::export_csv(path, csv).map_err(|e| input_error(e.to_string()))?;
            println!("{n} episodes written to {} (episode_<id>.csv, episodes.csv)", csv.display());
        }
    }
    Ok(())
}

fn rejudge(path: &Path, config: Option<&Path>, out: Option<&Path>) -> anyhow::Result<()> {
    use furuta_graph::from_bag::{RecordedRun, rejudge};
    let evaluator = match config {
        Some(file) => {
            let run = RecordedRun::load(path).map_err(|e| input_error(e.to_string()))?;
            Some(run.evaluator_with(file).map_err(|e| input_error(e.to_string()))?)
        }
        None => None,
    };
    let r = rejudge(path, evaluator).map_err(|e| input_error(e.to_string()))?;
    let rebuilt = r.candidates.iter().filter(|c| c.evaluation.is_some()).count();
    if r.own_config {
        println!(
            "re-judged {} episodes of {} candidates with the recording's own config; {rebuilt} evaluations rebuilt",
            r.episodes.len(),
            r.candidates.len()
        );
        if !r.mismatches.is_empty() {
            for m in &r.mismatches {
                eprintln!("mismatch: {m}");
            }
            anyhow::bail!("{} results differ from the recording", r.mismatches.len());
        }
        println!("every /episode/result and /evaluator/evaluation reproduced exactly");
        return Ok(());
    }
    println!(
        "re-judged {} episodes of {} candidates with {}: {} episode verdicts changed; {rebuilt} evaluations rebuilt",
        r.episodes.len(),
        r.candidates.len(),
        config.map(|c| c.display().to_string()).unwrap_or_default(),
        r.changed_episodes
    );
    println!("candidate  performance (recorded → re-judged)  robustness (recorded → re-judged)");
    for c in &r.candidates {
        let old = c.recorded.as_ref().map(|e| (e.performance, e.robustness));
        match (&c.evaluation, old) {
            (Some(e), Some((p, q))) => {
                println!("{:>9}  {p:.4} → {:.4}  {q:.4} → {:.4}", c.candidate.candidate_id, e.performance, e.robustness)
            }
            (Some(e), None) => println!("{:>9}  (none) → {:.4}  (none) → {:.4}", c.candidate.candidate_id, e.performance, e.robustness),
            (None, _) => println!("{:>9}  not rebuilt: {}", c.candidate.candidate_id, c.missing.as_deref().unwrap_or("?")),
        }
    }
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| crate::report::suffixed(path, "-rejudged"));
    std::fs::create_dir_all(&out)?;
    let result = r.result()?;
    let files = furuta_graph::report::write_run_dir(&out, &result)?;
    println!(
        "hypervolume {:.4}; observations {}, front {}",
        result.front.hypervolume,
        files.observations_csv.display(),
        files.front_csv.display()
    );
    Ok(())
}
