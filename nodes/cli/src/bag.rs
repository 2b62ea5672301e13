//! `furuta bag`: describe, recover and check recorded bags.

use std::path::PathBuf;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Topics, types, counts and duration of a bag (file or bag directory), like `ros2 bag info`.
    Info {
        /// The .mcap file or its bag directory.
        path: PathBuf,
    },
    /// Rewrite the bag of a killed recorder, keeping every complete chunk.
    Recover {
        /// The .mcap file or its bag directory.
        path: PathBuf,
    },
}

pub fn run(command: &BagCommand) -> anyhow::Result<()> {
    match command {
        BagCommand::Info { path } => {
            let info = furuta_recorder::info(path).map_err(|e| crate::common::input_error(format!("{}: {e}", path.display())))?;
            println!("{info}");
        }
        BagCommand::Recover { path } => {
            let report = furuta_recorder::recover(path).map_err(|e| crate::common::input_error(format!("{}: {e}", path.display())))?;
            println!(
                "{}: kept {} messages in {} chunks, dropped {} bytes{}",
                report.path.display(),
                report.messages_kept,
                report.chunks_kept,
                report.bytes_dropped,
                match &report.stopped_at {
                    Some((offset, why)) => format!(" (stopped at byte {offset}: {why})"),
                    None if report.was_complete => " (the file was complete; summary rebuilt)".to_string(),
                    None => String::new(),
                }
            );
        }
    }
    Ok(())
}
