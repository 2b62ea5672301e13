//! `furuta scenarios`: a controller in every test scenario (the paper's test protocol), on the
//! simulated plant or on the Qube (`--plant qube`: the operator is asked to tape each scenario's
//! mass on, the bridge injects its noise).

use std::cell::RefCell;
use std::rc::Rc;

use clap::Args;
use furuta_evaluator::AngleUnit;
use furuta_evaluator::node::EpisodeListNode;
use furuta_graph::scenarios::{ScenarioRow, TEST_SCENARIOS, scenario_markdown, scenario_rows, scenario_specs, scenario_table};
use furuta_graph::{Configs, DirectRunner, Shared};

use crate::common::{GainsArg, Profile, SimArgs, fmt_gains, input_error};
use crate::on_qube::{Operator, QubeArgs, operator_steps, run_beside_the_qube};

#[derive(Debug, Args)]
pub struct ScenariosArgs {
    #[command(flatten)]
    gains: GainsArg,
    /// Runs per scenario.
    #[arg(long, default_value_t = 5)]
    runs: u32,
    /// Only these scenarios, comma separated (default: the paper's eight).
    #[arg(long, value_delimiter = ',')]
    scenarios: Vec<String>,
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    qube: QubeArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &ScenariosArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = args.gains.resolve(&configs)?;
    let seed = configs.evaluator.seed;
    let names: Vec<&str> =
        if args.scenarios.is_empty() { TEST_SCENARIOS.to_vec() } else { args.scenarios.iter().map(String::as_str).collect() };
    for name in &names {
        configs.plant.scenario(name).map_err(|e| input_error(e.to_string()))?;
    }
    // A simulated plant never faults; on the Qube a faulted episode is run again, never counted.
    let (rows, faulted_reruns, plant) = if args.sim.plant == Profile::Qube {
        let (rows, faults) = on_the_qube(&configs, &args.qube, gains, &names, args.runs)?;
        (rows, faults, args.qube.card_name())
    } else {
        let runner = DirectRunner::new(configs, args.sim.simulated()?)?;
        (scenario_table(&runner, gains, &names, args.runs, seed)?, 0, args.sim.plant.as_str().to_string())
    };
    if args.json {
        println!(
            "{}",
            serde_json::json!({"gains": gains, "plant": plant, "seed": seed, "faulted_reruns": faulted_reruns, "scenarios": rows})
        );
    } else {
        println!("controller theta = {} on the {plant} plant, seed {seed}\n", fmt_gains(&gains));
        print!("{}", scenario_markdown(&rows));
    }
    Ok(())
}

/// The same episodes as on the simulated plant (initial states and noise seeds), scenario by
/// scenario, each after the operator has changed the hardware it needs (with the card closed, so
/// the motor is off); the same judgement and table. Also gives the faulted episodes run again.
pub fn on_the_qube(
    configs: &Configs,
    qube: &QubeArgs,
    gains: [f64; 4],
    names: &[&str],
    runs: u32,
) -> anyhow::Result<(Vec<ScenarioRow>, u32)> {
    let mut operator = Operator::new(qube)?;
    let mut ev = configs.evaluator.clone();
    ev.angle_unit = AngleUnit::Rad;
    let specs = scenario_specs(&ev, gains, names, runs, ev.seed);
    let mut outcomes = Vec::new();
    let mut faults = 0;
    let (steps, end) = operator_steps(configs, names)?;
    for (i, (name, step)) in names.iter().zip(&steps).enumerate() {
        if let Some(what) = step {
            operator.ask(what)?;
        }
        let chunk = specs[i * runs as usize..(i + 1) * runs as usize].to_vec();
        let (done, faulted) = episodes_on_the_qube(configs, qube, &ev, chunk, name)?;
        faults += faulted;
        outcomes.extend(done);
    }
    if let Some(what) = end {
        operator.ask(&what)?;
    }
    Ok((scenario_rows(names, runs, &outcomes), faults))
}

/// One scenario's episodes (`specs`, in order) on the Qube with the mass already on, each after the
/// bridge's reset: their outcomes, and how many faulted episodes were run again (never counted).
pub fn episodes_on_the_qube(
    configs: &Configs,
    qube: &QubeArgs,
    ev: &furuta_evaluator::EvaluatorConfig,
    specs: Vec<furuta_evaluator::EpisodeSpec>,
    name: &str,
) -> anyhow::Result<(Vec<furuta_evaluator::EpisodeOutcome>, u32)> {
    let runs = specs.len();
    let list = Rc::new(RefCell::new(EpisodeListNode::new("episodes", ev.clone(), specs)?));
    eprintln!("scenario {name}: {runs} runs on the Qube");
    run_beside_the_qube(configs, qube, vec![Shared::boxed(&list)])?;
    let list = list.borrow();
    if let Some(failure) = &list.failure {
        anyhow::bail!("scenario {name}: {failure}");
    }
    if list.outcomes.len() != runs {
        anyhow::bail!("scenario {name}: the run stopped after {} of {runs} episodes", list.outcomes.len());
    }
    if list.faults > 0 {
        eprintln!("scenario {name}: {} faulted episode(s) run again, not counted (see /diagnostics for the cause)", list.faults);
    }
    Ok((list.outcomes.clone(), list.faults))
}
