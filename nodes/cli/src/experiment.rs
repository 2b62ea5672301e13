//! `furuta experiment sim2real | hardware`: the paper's experiments (Table I with Figs 2–3, and
//! Table II) as many independent trainings in parallel processes.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use clap::{Args, Subcommand};
use furuta_evaluator::AngleUnit;
use furuta_experiment::{
    Kind, Plan, RunOutcome, RunTest, TEST_FILE, TestOptions, pick, run_experiment, training_finished, write_outputs, write_test,
};
use furuta_graph::scenarios::{ScenarioRow, scenario_rows, scenario_specs};

use crate::common::input_error;
use crate::on_qube::{Operator, QubeArgs, operator_steps};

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
    /// from their checkpoints (on the Qube: also the tests, scenario by scenario).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "methods", "iterations", "configs", "test_runs", "record", "spread", "plant", "rigs"])]
    resume: Option<PathBuf>,
    /// The hardware experiment on the Qube (`qube`): every training there with the automatic
    /// reset, one at a time, then the tests there, the operator asked to change the hardware for
    /// each scenario; default: on the twin.
    #[arg(long, value_parser = ["twin", "qube"])]
    plant: Option<String>,
    /// With --plant qube: the Qubes every training uses at once (card ids 0 … N−1, as `furuta
    /// train --plant qube --rigs N`); the tests run on --card-id.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    rigs: Option<u32>,
    #[command(flatten)]
    qube: QubeArgs,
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
                qube_rigs: match (args.plant.as_deref(), args.rigs) {
                    (Some("qube"), rigs) => Some(rigs.unwrap_or(1)),
                    (_, Some(_)) => return Err(input_error("--rigs is for --plant qube (the twin trains in its own processes, --jobs)")),
                    _ => None,
                },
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
    // On the Qube one training at a time has every rig.
    let jobs =
        if plan.qube_rigs.is_some() { 1 } else { args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())) };
    let mut train_args = Vec::new();
    if let Some(lib) = &args.qube.hil_library {
        train_args.extend(["--hil-library".to_string(), lib.display().to_string()]);
    }
    if let Some(domain) = args.qube.domain_id {
        train_args.extend(["--domain-id".to_string(), domain.to_string()]);
    }
    let started = Instant::now();
    // Wall time of the trainings run in this invocation, for the ETA.
    let trained_s: Mutex<Vec<f64>> = Mutex::new(Vec::new());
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
            Ok(Some(t)) if o.skipped => format!("finished earlier (controller #{})", t.candidate_id),
            Ok(None) if o.skipped => "trained earlier; its test on the Qube follows the trainings".to_string(),
            Ok(None) => {
                let mut times = trained_s.lock().expect("times");
                times.push(o.train_s);
                let left = (total - done) as f64 * times.iter().sum::<f64>() / times.len() as f64;
                format!("trained in {:.2} h; the trainings' ETA {:.1} h, then the tests on the Qube", o.train_s / 3600.0, left / 3600.0)
            }
            Ok(Some(t)) => {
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
    let mut result = run_experiment(&out, &plan, &exe, jobs, &train_args, &report).map(|_| ());
    if result.is_ok() && plan.qube_rigs.is_some() {
        // The outputs are written below whatever happened to the tests (the finished ones are kept).
        if let Err(e) = test_on_the_qube(&out, &plan, &args.qube) {
            write_outputs(&out, &plan, Some(started.elapsed().as_secs_f64()))?;
            return Err(e.context(format!("the tests on the Qube stopped; `--resume {}` goes on from there", out.display())));
        }
        result = Ok(());
    }
    // The outputs cover whatever finished, also when some runs failed.
    let table = write_outputs(&out, &plan, Some(started.elapsed().as_secs_f64()))?;
    result?;
    print!("{}", table.markdown(kind));
    println!("\nexperiment directory: {} (summary.md, table.md/.csv/.json, fronts-*.svg/.png)", out.display());
    Ok(())
}

/// A run's test in one scenario on the Qube (`test-<scenario>.json` in its directory): kept as it
/// finishes, so that a resumed experiment goes on from the next.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct ScenarioTest {
    row: ScenarioRow,
    /// Faulted episodes run again (never counted).
    faulted_reruns: u32,
}

fn scenario_test_path(run: &Path, scenario: &str) -> PathBuf {
    run.join(format!("test-{scenario}.json"))
}

/// The hardware experiment's tests on the Qube, guided: scenario by scenario in the table's order,
/// the operator asked once to change the hardware (card closed, motor off), then every trained
/// run's controller tested `test_runs` times with the automatic reset before each episode, with
/// the same episodes (initial states, noise seeds) as on the twin. Each run's `test.json` is
/// written once all its scenarios are done.
fn test_on_the_qube(out: &Path, plan: &Plan, qube: &QubeArgs) -> anyhow::Result<()> {
    let names = plan.kind.scenarios();
    let mut runs = Vec::new();
    for (method, seed) in plan.runs() {
        let dir = Plan::run_dir(out, &method, seed);
        if dir.join(TEST_FILE).exists() || !training_finished(&dir, plan).map_err(anyhow::Error::msg)? {
            continue;
        }
        let picked = pick(&dir, &TestOptions::default())?;
        runs.push((dir, picked));
    }
    let Some((_, first)) = runs.first() else { return Ok(()) };
    let todo: Vec<&str> = names.iter().copied().filter(|n| runs.iter().any(|(d, _)| !scenario_test_path(d, n).exists())).collect();
    let (steps, end) = operator_steps(&first.configs, &todo)?;
    let mut operator = Operator::new(qube)?;
    let total = todo.iter().map(|n| runs.iter().filter(|(d, _)| !scenario_test_path(d, n).exists()).count()).sum::<usize>();
    let (started, mut done) = (Instant::now(), 0);
    let per_run = plan.test_runs as usize;
    for (name, step) in todo.iter().zip(&steps) {
        if let Some(what) = step {
            operator.ask(what)?;
        }
        let index = names.iter().position(|n| n == name).expect("from names");
        for (dir, picked) in &runs {
            let path = scenario_test_path(dir, name);
            if path.exists() {
                continue;
            }
            let mut ev = picked.configs.evaluator.clone();
            ev.angle_unit = AngleUnit::Rad;
            let specs = scenario_specs(&ev, picked.test.gains, names, plan.test_runs, ev.seed);
            let chunk = specs[index * per_run..(index + 1) * per_run].to_vec();
            let (outcomes, faulted_reruns) = crate::scenarios::episodes_on_the_qube(&picked.configs, qube, &ev, chunk, name)?;
            let row = scenario_rows(&[name], plan.test_runs, &outcomes).remove(0);
            let text = serde_json::to_string_pretty(&ScenarioTest { row, faulted_reruns }).expect("plain data");
            std::fs::write(&path, text).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
            done += 1;
            let left = started.elapsed().as_secs_f64() / done as f64 * (total - done) as f64;
            eprintln!("[test {done}/{total}] {} seed {} in {name}: ETA {:.1} h", picked.test.method, picked.test.seed, left / 3600.0);
        }
    }
    if let Some(what) = end {
        operator.ask(&what)?;
    }
    for (dir, picked) in runs {
        let mut scenarios = Vec::new();
        for name in names {
            let path = scenario_test_path(&dir, name);
            let text = std::fs::read_to_string(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
            let test: ScenarioTest = serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            scenarios.push(test.row);
        }
        write_test(&dir, &RunTest { test_profile: qube.card_name(), scenarios, ..picked.test })?;
    }
    Ok(())
}
