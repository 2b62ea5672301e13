//! `furuta scenarios`: a controller in every test scenario (the paper's test protocol).

use clap::Args;
use furuta_graph::DirectRunner;
use furuta_graph::scenarios::{TEST_SCENARIOS, scenario_markdown, scenario_table};

use crate::common::{GainsArg, SimArgs, fmt_gains};

#[derive(Debug, Args)]
pub struct ScenariosArgs {
    #[command(flatten)]
    gains: GainsArg,
    /// Runs per scenario.
    #[arg(long, default_value_t = 5)]
    runs: u32,
    #[command(flatten)]
    sim: SimArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &ScenariosArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = args.gains.resolve(&configs)?;
    let seed = configs.evaluator.seed;
    let runner = DirectRunner::new(configs, args.sim.simulated()?)?;
    let rows = scenario_table(&runner, gains, TEST_SCENARIOS, args.runs, seed)?;
    if args.json {
        println!("{}", serde_json::json!({"gains": gains, "plant": args.sim.simulated()?, "seed": seed, "scenarios": rows}));
    } else {
        println!("controller theta = {} on the {} plant, seed {seed}\n", fmt_gains(&gains), args.sim.simulated()?);
        print!("{}", scenario_markdown(&rows));
    }
    Ok(())
}
