//! Running an experiment: a pool of `jobs` workers, each taking the next unfinished run, training it
//! as its own `furuta train` process (resumed from its checkpoint if one exists), then testing the
//! run's controller and writing `test.json`. Finished runs (with `test.json`) are never repeated.

use std::collections::VecDeque;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

use furuta_graph::train::{PARAMETERS_FILE, load_front, read_checkpoint};
use furuta_graph::{Configs, DirectRunner, TrainMethod};

use crate::{ExperimentError, Plan, RunTest, TEST_FILE};

/// How one run ended in this invocation.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub method: String,
    pub seed: u64,
    /// Already finished before this invocation.
    pub skipped: bool,
    pub train_s: f64,
    /// Its test; `None` for a run on the Qube, trained and tested later, guided.
    pub result: Result<Option<RunTest>, String>,
}

/// Train and test every unfinished run of `plan` in `out`, `jobs` at a time, with `exe` (the
/// `furuta` binary) for the training processes; `train_args` go to each of them (on the Qube: the
/// card). On the Qube the runs are only trained here. `on_done` is called as each run ends.
pub fn run_experiment(
    out: &Path,
    plan: &Plan,
    exe: &Path,
    jobs: usize,
    train_args: &[String],
    on_done: &(dyn Fn(&RunOutcome, usize, usize) + Sync),
) -> Result<Vec<RunOutcome>, ExperimentError> {
    let queue: Mutex<VecDeque<(String, u64)>> = Mutex::new(plan.runs().into());
    let total = plan.runs().len();
    let outcomes: Mutex<Vec<RunOutcome>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let Some((method, seed)) = queue.lock().expect("queue").pop_front() else { break };
                    let outcome = run_one(out, plan, exe, train_args, &method, seed);
                    let mut done = outcomes.lock().expect("outcomes");
                    done.push(outcome);
                    on_done(done.last().expect("just pushed"), done.len(), total);
                }
            });
        }
    });
    let outcomes = outcomes.into_inner().expect("outcomes");
    let failed: Vec<String> =
        outcomes.iter().filter_map(|o| o.result.as_ref().err().map(|e| format!("{}-seed{}: {e}", o.method, o.seed))).collect();
    if !failed.is_empty() {
        return Err(ExperimentError::RunsFailed { failed: failed.len(), total, details: failed.join("; ") });
    }
    Ok(outcomes)
}

fn run_one(out: &Path, plan: &Plan, exe: &Path, train_args: &[String], method: &str, seed: u64) -> RunOutcome {
    let dir = Plan::run_dir(out, method, seed);
    let started = Instant::now();
    let mut outcome = RunOutcome { method: method.to_string(), seed, skipped: false, train_s: 0.0, result: Err(String::new()) };
    if let Ok(text) = std::fs::read_to_string(dir.join(TEST_FILE))
        && let Ok(test) = serde_json::from_str::<RunTest>(&text)
    {
        outcome.skipped = true;
        outcome.result = Ok(Some(test));
        return outcome;
    }
    outcome.result = (|| {
        let trained = training_finished(&dir, plan)?;
        if !trained {
            train_process(&dir, plan, exe, train_args, method, seed)?;
        }
        outcome.train_s = started.elapsed().as_secs_f64();
        if plan.qube_rigs.is_some() {
            outcome.skipped = trained;
            return Ok(None);
        }
        let test = test_run(&dir, plan, &TestOptions::default()).map_err(|e| e.to_string())?;
        write_test(&dir, &test).map_err(|e| e.to_string())?;
        Ok(Some(test))
    })();
    outcome
}

/// Whether the run in `dir` has all the evaluations the plan asks for.
pub fn training_finished(dir: &Path, plan: &Plan) -> Result<bool, String> {
    Ok(read_checkpoint(dir)
        .map_err(|e| e.to_string())?
        .is_some_and(|c| c.observations.len() >= c.optimizer.config.n_init + plan.iterations))
}

/// One training as its own `furuta train` process, resumed from its checkpoint when it has one;
/// its output goes to `train.log` in the run directory.
fn train_process(dir: &Path, plan: &Plan, exe: &Path, train_args: &[String], method: &str, seed: u64) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let log_path = dir.join("train.log");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| format!("cannot open {}: {e}", log_path.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("train");
    if read_checkpoint(dir).map_err(|e| e.to_string())?.is_some() {
        cmd.arg("--resume").arg(dir);
    } else {
        let plant = if plan.qube_rigs.is_some() { "qube" } else { plan.kind.train_profile() };
        cmd.args(["--method", method, "--seed", &seed.to_string(), "--plant", plant]);
        cmd.arg("--out").arg(dir);
    }
    if let Some(rigs) = plan.qube_rigs {
        cmd.args(["--rigs", &rigs.to_string()]);
    }
    cmd.args(train_args);
    cmd.args(["--iterations", &plan.iterations.to_string(), "--record", &plan.record, "--quiet"]);
    if let Some(spread) = &plan.spread {
        cmd.args(["--spread", spread]);
    }
    for c in &plan.configs {
        cmd.arg("--config").arg(c);
    }
    // The training stops (it checkpoints after every evaluation) if this process dies.
    cmd.env("FURUTA_STOP_WITH_PARENT", "1");
    cmd.stdin(Stdio::null()).stdout(log.try_clone().map_err(|e| e.to_string())?).stderr(log);
    let status = cmd.status().map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    if !status.success() {
        return Err(format!("`furuta train` exited with {status}; see {}", log_path.display()));
    }
    Ok(())
}

/// How a run's controller is picked from its front.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// The paper's: the elbow (knee) of the front; scalar BO's one-dimensional front is its best
    /// performance.
    #[default]
    Elbow,
    /// The front point with the largest margin (the first robustness objective; ties: performance).
    MostRobust,
    /// The front point with the best performance.
    BestPerformance,
}

impl Rule {
    pub fn name(self) -> &'static str {
        match self {
            Rule::Elbow => "elbow",
            Rule::MostRobust => "most-robust",
            Rule::BestPerformance => "best-performance",
        }
    }
}

impl std::str::FromStr for Rule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "elbow" => Ok(Rule::Elbow),
            "most-robust" => Ok(Rule::MostRobust),
            "best-performance" => Ok(Rule::BestPerformance),
            other => Err(format!("unknown rule `{other}`; known: elbow, most-robust, best-performance")),
        }
    }
}

/// How a finished run's controller is tested.
#[derive(Debug, Clone, Default)]
pub struct TestOptions {
    pub rule: Rule,
    /// Parameter files merged over the run's own for the test only (e.g. a twin variant).
    pub configs: Vec<std::path::PathBuf>,
}

/// The controller of a finished run, picked by `options.rule` from its front (the paper: the elbow),
/// tested `plan.test_runs` times in each of the plan's scenarios on the test plant, with the run's
/// own parameters (then `options.configs`) and seed.
pub fn test_run(dir: &Path, plan: &Plan, options: &TestOptions) -> Result<RunTest, ExperimentError> {
    let picked = pick(dir, options)?;
    let runner = DirectRunner::new(picked.configs.clone(), plan.kind.test_profile())?;
    let rows =
        furuta_graph::scenarios::scenario_table(&runner, picked.test.gains, plan.kind.scenarios(), plan.test_runs, picked.test.seed)?;
    Ok(RunTest { test_profile: plan.kind.test_profile().to_string(), scenarios: rows, ..picked.test })
}

/// A finished run's controller, picked by `options.rule`, and the configuration it is tested with.
#[derive(Debug, Clone)]
pub struct Picked {
    /// Its test without scenarios (`test_profile` and `scenarios` to fill in).
    pub test: RunTest,
    /// The run's own parameters, then `options.configs`, with the run's seed.
    pub configs: Configs,
}

/// The controller of a finished run by `options.rule` from its front (the paper: the elbow).
pub fn pick(dir: &Path, options: &TestOptions) -> Result<Picked, ExperimentError> {
    let (checkpoint, method, front) = load_front(dir)?;
    let seed = checkpoint.optimizer.config.seed;
    let on_front = checkpoint.observations.iter().zip(&front.points).filter(|(_, p)| p.on_front).map(|(o, _)| o);
    let by = |j: usize| {
        move |a: &&furuta_optimizer::node::Observation, b: &&furuta_optimizer::node::Observation| {
            let key = |o: &furuta_optimizer::node::Observation| (o.objectives.get(j).copied().unwrap_or(0.0), o.objectives[0]);
            key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal)
        }
    };
    let chosen = match options.rule {
        Rule::Elbow => checkpoint.observations.iter().find(|o| o.candidate_id == front.elbow_candidate_id),
        Rule::MostRobust => on_front.max_by(by(1)),
        Rule::BestPerformance => on_front.max_by(by(0)),
    }
    .ok_or_else(|| ExperimentError::Invalid(format!("{}: the front is empty (no stable controller found)", dir.display())))?;
    let mut files = vec![dir.join(PARAMETERS_FILE)];
    files.extend(options.configs.iter().cloned());
    let files: Vec<&Path> = files.iter().map(|p| p.as_path()).collect();
    let mut configs = Configs::load(&files)?;
    configs.evaluator.seed = seed;
    let rule = match (options.rule, method) {
        (Rule::Elbow, TrainMethod::ScalarBo) => "best performance".to_string(),
        (Rule::Elbow, _) => "elbow of the front".to_string(),
        (r, _) => r.name().to_string(),
    };
    let test = RunTest {
        method: method.name().to_string(),
        seed,
        rule,
        candidate_id: chosen.candidate_id,
        gains: chosen.gains,
        objectives: chosen.objectives.clone(),
        evaluations: checkpoint.observations.len(),
        hypervolume: front.hypervolume,
        test_profile: String::new(),
        scenarios: Vec::new(),
    };
    Ok(Picked { test, configs })
}

/// Test every finished run of the experiment in `dir` again with other test options (a twin
/// variant, another rule), writing the runs' tests and the table into `out` (no training).
pub fn retest(dir: &Path, plan: &Plan, options: &TestOptions, out: &Path) -> Result<crate::Table, ExperimentError> {
    for (method, seed) in plan.runs() {
        let run = Plan::run_dir(dir, &method, seed);
        if !training_finished(&run, plan).map_err(ExperimentError::Invalid)? {
            continue;
        }
        let target = Plan::run_dir(out, &method, seed);
        std::fs::create_dir_all(&target).map_err(|e| ExperimentError::io("cannot create", &target, e))?;
        write_test(&target, &test_run(&run, plan, options)?)?;
    }
    crate::write_tables(out, plan)
}

/// A run's test, as `TEST_FILE` in its directory (what marks the run finished and the table reads).
pub fn write_test(dir: &Path, test: &RunTest) -> Result<(), ExperimentError> {
    let path = dir.join(TEST_FILE);
    std::fs::write(&path, serde_json::to_string_pretty(test).expect("plain data"))
        .map_err(|e| ExperimentError::io("cannot write", &path, e))
}
