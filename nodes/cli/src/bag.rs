//! `furuta bag`: describe, recover, re-judge, export and play recorded bags.

use std::path::PathBuf;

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
    }
    Ok(())
}
