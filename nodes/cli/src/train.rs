//! `furuta train`: a training run over the node graph, recorded to MCAP, with its report.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use furuta_graph::report::write_run_dir;
use furuta_graph::{TrainMethod, TrainOptions, train};

use crate::common::{SimArgs, input_error};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// mobo-gm (performance + lower gain margin), mobo-dm (+ delay margin), mobo-ugm (+ upper gain
    /// margin) or scalar-bo (performance only).
    #[arg(long, default_value = "mobo-gm")]
    method: String,
    /// Model-based iterations after the Sobol design; default: config/optimizer.yaml's.
    #[arg(long)]
    iterations: Option<usize>,
    /// Perturbation scenario of the plant during training.
    #[arg(long, default_value = "standard")]
    scenario: String,
    /// Run directory (created; must not hold a run unless --resume).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Continue the run in DIR from its checkpoint (no evaluation lost or repeated).
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// Publish /qube/joint_states for viewers every this many samples (0: never).
    #[arg(long, default_value_t = 10)]
    joint_states_every: u32,
    #[command(flatten)]
    sim: SimArgs,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

fn eta(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s >= 60 { format!("{}m{:02}s", s / 60, s % 60) } else { format!("{s}s") }
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let method: TrainMethod = args.method.parse().map_err(input_error)?;
    let (out, resume) = match (&args.out, &args.resume) {
        (_, Some(dir)) => (dir.clone(), true),
        (Some(dir), None) => (dir.clone(), false),
        (None, None) => (PathBuf::from("runs").join(format!("{}-seed{}", method.name(), args.sim.seed.unwrap_or(0))), false),
    };
    // A resumed run is configured as it began (its parameters.yaml), then by any --config given.
    let configs = if resume {
        let parameters = out.join(furuta_graph::train::PARAMETERS_FILE);
        if !parameters.is_file() {
            return Err(input_error(format!("{} holds no run to resume (no {})", out.display(), parameters.display())));
        }
        args.sim.configs_after(&[parameters])?
    } else {
        args.sim.configs()?
    };
    let started = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let quiet = args.quiet;
    let progress = Box::new(move |p: &furuta_optimizer::node::Progress| {
        if quiet {
            return;
        }
        let elapsed = started.elapsed().as_secs_f64();
        let rate = elapsed / p.observed.max(1) as f64;
        let line = format!(
            "iteration {:>4}/{}  hypervolume {:.4}  fit {:>4.0} ms  acq {:>4.0} ms  elapsed {}  ETA {}",
            p.observed,
            p.budget,
            p.hypervolume,
            p.fit_s * 1e3,
            p.acq_s * 1e3,
            eta(elapsed),
            eta(rate * (p.budget - p.observed) as f64)
        );
        // A live line on a terminal; one line per 10 evaluations in logs and CI.
        if tty {
            eprint!("\r{line}");
            if p.observed == p.budget {
                eprintln!();
            }
        } else if p.observed.is_multiple_of(10) || p.observed == p.budget {
            eprintln!("{line}");
        }
        let _ = std::io::stderr().flush();
    });
    let metadata = [("command_line".to_string(), std::env::args().collect::<Vec<_>>().join(" "))].into_iter().collect();
    let result = train(
        &configs,
        TrainOptions {
            method,
            iterations: args.iterations,
            seed: args.sim.seed,
            out: out.clone(),
            resume,
            profile: args.sim.plant.as_str().to_string(),
            scenario: args.scenario.clone(),
            joint_state_every: args.joint_states_every,
            progress: Some(progress),
            metadata,
        },
    )?;
    let files = write_run_dir(&out, &result)?;
    println!("{}", std::fs::read_to_string(&files.summary_md)?);
    println!("run directory: {}", out.display());
    Ok(())
}
