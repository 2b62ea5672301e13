//! `furuta experiment sim2real | hardware`: the paper's experiments (Table I with Figs 2–3, and
//! Table II) as many independent trainings in parallel processes.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand};
use furuta_experiment::{Kind, Plan, RunOutcome, run_experiment, write_outputs};

use crate::common::input_error;

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// Table I and Figs 2–3: every method × seed trained on the nominal model, each run's
    /// controller tested on the hardware twin (standard, motor noise, sensor noise, +2 g).
    Sim2real(ExperimentArgs),
    /// Table II: scalar BO and MOBO-GM trained for 70 iterations on the hardware twin (standing in
    /// for the Qube), tested there with +5 g, +9 g, +10 g & 8 cm, and +5 g with both noises.
    Hardware(ExperimentArgs),
    /// Test a finished experiment's runs again without training: with parameter files merged at
    /// test time (e.g. a variant of the twin, config/ablations/) or another selection rule.
    Retest(RetestArgs),
}

#[derive(Debug, Args)]
pub struct RetestArgs {
    /// The experiment directory whose trained runs are tested.
    #[arg(value_name = "DIR")]
    experiment: PathBuf,
    /// Parameter file(s) merged over each run's own for the test only (repeatable).
    #[arg(long = "config", value_name = "FILE")]
    configs: Vec<PathBuf>,
    /// How each run's controller is picked: elbow (the paper's), most-robust, best-performance.
    #[arg(long, default_value = "elbow")]
    rule: String,
    /// Test in the scenarios of this table (sim2real: Table I's, hardware: Table II's); default:
    /// the experiment's own.
    #[arg(long, value_name = "KIND")]
    scenarios: Option<Kind>,
    /// Where the tests and the table go (created).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

fn retest(args: &RetestArgs) -> anyhow::Result<()> {
    let mut plan = Plan::load(&args.experiment).map_err(|e| input_error(format!("cannot retest {}: {e}", args.experiment.display())))?;
    // The tests and tables follow the scenarios' table; the runs stay the experiment's.
    if let Some(kind) = args.scenarios {
        plan.kind = kind;
    }
    let rule = args.rule.parse().map_err(input_error)?;
    for c in &args.configs {
        if !c.is_file() {
            return Err(input_error(format!("parameter file {} does not exist", c.display())));
        }
    }
    let options = furuta_experiment::TestOptions { rule, configs: args.configs.clone() };
    let table = furuta_experiment::retest(&args.experiment, &plan, &options, &args.out)?;
    print!("{}", table.markdown(plan.kind));
    println!(
        "
retest of {} written to {}",
        args.experiment.display(),
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Methods, comma separated (default: sim2real scalar-bo,mobo-dm,mobo-gm; hardware
    /// scalar-bo,mobo-gm). Any of mobo-gm, mobo-dm, mobo-ugm, mobo-gm-dm, scalar-bo.
    #[arg(long, value_delimiter = ',')]
    methods: Vec<String>,
    /// Number of seeds per method (seeds 0, 1, …).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Model-based iterations per training (default: sim2real 200, hardware 70).
    #[arg(long)]
    iterations: Option<usize>,
    /// Trainings run at once (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Test runs per scenario for each controller.
    #[arg(long, default_value_t = 5)]
    test_runs: u32,
    /// What each training's bag keeps (see `furuta train --record`): the 500 Hz streams of a
    /// simulated run are regenerated bit for bit from its seed and config, so by default not kept.
    #[arg(long, default_value = "events", value_parser = ["all", "events", "none"])]
    record: String,
    /// Parameter file(s) given to every training (repeatable), e.g. an ablation's setting.
    #[arg(long = "config", value_name = "FILE")]
    configs: Vec<PathBuf>,
    /// Every training draws its plants from this parameter spread (`furuta train --spread`, e.g.
    /// `public`); sim2real only.
    #[arg(long, value_name = "NAME")]
    spread: Option<String>,
    /// Experiment directory (default: runs/experiment-<kind>).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Continue the experiment in DIR as planned: finished runs are kept, killed ones resumed
    /// from their checkpoints.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "methods", "iterations", "configs", "test_runs", "record", "spread"])]
    resume: Option<PathBuf>,
}

pub fn run(command: &ExperimentCommand) -> anyhow::Result<()> {
    let (kind, args) = match command {
        ExperimentCommand::Sim2real(a) => (Kind::Sim2real, a),
        ExperimentCommand::Hardware(a) => (Kind::Hardware, a),
        ExperimentCommand::Retest(a) => return retest(a),
    };
    let (out, plan) = match &args.resume {
        Some(dir) => {
            let plan = Plan::load(dir).map_err(|e| input_error(format!("cannot resume {}: {e}", dir.display())))?;
            if plan.kind != kind {
                return Err(input_error(format!("{} holds a {} experiment, not {}", dir.display(), plan.kind.name(), kind.name())));
            }
            (dir.clone(), plan)
        }
        None => {
            let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("experiment-{}", kind.name())));
            if out.join(furuta_experiment::PLAN_FILE).exists() {
                return Err(input_error(format!(
                    "{} already holds an experiment: pass --resume {0}, or choose another --out",
                    out.display()
                )));
            }
            let methods =
                if args.methods.is_empty() { kind.default_methods().iter().map(|m| m.to_string()).collect() } else { args.methods.clone() };
            let configs = args
                .configs
                .iter()
                .map(|c| std::path::absolute(c).map_err(|e| input_error(format!("--config {}: {e}", c.display()))))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let plan = Plan {
                kind,
                methods,
                seeds: (0..args.seeds).collect(),
                iterations: args.iterations.unwrap_or(kind.default_iterations()),
                test_runs: args.test_runs,
                record: args.record.clone(),
                configs,
                spread: args.spread.clone(),
            };
            (out, plan)
        }
    };
    plan.validate().map_err(|e| input_error(e.to_string()))?;
    // Each parameter file must also make a valid configuration before anything starts.
    let files: Vec<&std::path::Path> = plan.configs.iter().map(PathBuf::as_path).collect();
    let mut configs = furuta_graph::Configs::load(&files)?;
    if let Some(spread) = &plan.spread {
        configs.plant.spread = spread.clone();
        configs.plant.selected_spread().map_err(|e| input_error(format!("--spread: {e}")))?;
    }
    plan.save(&out)?;
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let started = Instant::now();
    eprintln!(
        "experiment {}: {} methods × {} seeds, {} iterations each, {jobs} at a time, in {}",
        kind.name(),
        plan.methods.len(),
        plan.seeds.len(),
        plan.iterations,
        out.display()
    );
    let report = |o: &RunOutcome, done: usize, total: usize| {
        let what = match &o.result {
            Ok(t) if o.skipped => format!("finished earlier (controller #{})", t.candidate_id),
            Ok(t) => {
                let rates: Vec<String> = t.scenarios.iter().map(|r| format!("{:.0}", 100.0 * r.failure_rate)).collect();
                format!(
                    "trained in {:.0} s; controller #{} fails {} % on the {}",
                    o.train_s,
                    t.candidate_id,
                    rates.join(" / "),
                    t.test_profile
                )
            }
            Err(e) => format!("FAILED: {e}"),
        };
        eprintln!("[{done}/{total}] {} seed {}: {what}", o.method, o.seed);
    };
    let exe = std::env::current_exe()?;
    let result = run_experiment(&out, &plan, &exe, jobs, &report);
    // The outputs cover whatever finished, also when some runs failed.
    let table = write_outputs(&out, &plan, Some(started.elapsed().as_secs_f64()))?;
    result?;
    print!("{}", table.markdown(kind));
    println!("\nexperiment directory: {} (summary.md, table.md/.csv/.json, fronts-*.svg/.png)", out.display());
    Ok(())
}
