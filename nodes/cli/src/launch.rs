//! `furuta launch FILE [name:=value …]`: the ROS 2 launch-XML subset of `furuta-launch`. Every
//! node is checked (arguments, parameter files, configs) before any process starts: a bad file is
//! one line and exit 2, with nothing started.

use std::path::PathBuf;

use clap::Args;
use furuta_launch::{parse_launch, supervise};

use crate::common::input_error;

#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// A ROS 2 launch XML file (see launch_scripts/).
    file: PathBuf,
    /// Launch arguments, `name:=value`.
    #[arg(value_name = "NAME:=VALUE")]
    args: Vec<String>,
    /// Check the file and every node's configuration, start nothing.
    #[arg(long)]
    check: bool,
}

pub fn run(args: &LaunchArgs) -> anyhow::Result<std::process::ExitCode> {
    let text = std::fs::read_to_string(&args.file).map_err(|e| input_error(format!("cannot read {}: {e}", args.file.display())))?;
    let mut launch_args = Vec::new();
    for a in &args.args {
        let (name, value) = a.split_once(":=").ok_or_else(|| input_error(format!("launch argument `{a}`: expected name:=value")))?;
        launch_args.push((name.to_string(), value.to_string()));
    }
    let plan = parse_launch(&text, &args.file, &launch_args).map_err(|e| input_error(e.to_string()))?;
    for node in &plan.nodes {
        if node.exec != "furuta" {
            return Err(input_error(format!(
                "{}: node `{}` runs `{}`; this launcher starts `furuta` nodes only",
                args.file.display(),
                node.name,
                node.exec
            )));
        }
        match node.args.as_slice() {
            [cmd, spec] if cmd == "node" => {
                let ros_args: Vec<&str> = node.ros_args.iter().map(String::as_str).collect();
                furuta_dds::launch::check(spec, &ros_args)
                    .map_err(|e| input_error(format!("{}: node `{}`: {}", args.file.display(), node.name, e.one_line())))?;
            }
            other => {
                return Err(input_error(format!(
                    "{}: node `{}` has args=\"{}\"; expected \"node KIND\"",
                    args.file.display(),
                    node.name,
                    other.join(" ")
                )));
            }
        }
    }
    if args.check {
        println!("{}: {} nodes, all configurations valid", args.file.display(), plan.nodes.len());
        return Ok(std::process::ExitCode::SUCCESS);
    }
    let exe = std::env::current_exe()?;
    let code = supervise(&plan, |_| exe.clone())?;
    Ok(std::process::ExitCode::from(code.clamp(0, 255) as u8))
}
