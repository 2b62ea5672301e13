//! `furuta evaluate`: one controller through the evaluator, over the composed node graph (default)
//! or the direct runner.

use clap::{Args, ValueEnum};
use furuta_graph::{DirectRunner, evaluate_composed_from};

use crate::common::{GainsArg, Robustness, SimArgs, fmt_gains};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Executor {
    /// The node graph, in-process and in lockstep.
    Composed,
    /// The same cores in one loop, without messages (fastest; bit-identical results).
    Direct,
}

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    #[command(flatten)]
    gains: GainsArg,
    /// Which robustness margin to estimate.
    #[arg(long, value_enum, default_value = "gain")]
    robustness: Robustness,
    /// Perturbation scenario of the plant (see config/plant.yaml).
    #[arg(long, default_value = "standard")]
    scenario: String,
    #[command(flatten)]
    sim: SimArgs,
    /// The candidate id, which seeds the episodes (initial states, noise, spread draws): a
    /// training's candidate N is reproduced with `--candidate N`.
    #[arg(long, default_value_t = 0)]
    candidate: u32,
    /// How to run the nodes.
    #[arg(long, value_enum, default_value = "composed")]
    executor: Executor,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = args.gains.resolve(&configs)?;
    let kind = args.robustness.into();
    let profile = args.sim.simulated()?;
    let started = std::time::Instant::now();
    let report = match args.executor {
        Executor::Direct => DirectRunner::new(configs.clone(), profile)?.evaluate(args.candidate, gains, kind, &args.scenario)?,
        Executor::Composed => {
            let mut run = evaluate_composed_from(args.candidate, &configs, profile, &[gains], kind, &args.scenario, Vec::new())?;
            run.reports.pop().ok_or_else(|| anyhow::anyhow!("the evaluator produced no report"))?
        }
    };
    let elapsed = started.elapsed().as_secs_f64();
    if args.json {
        let mut value = serde_json::to_value(report.without_records())?;
        value["scenario"] = args.scenario.clone().into();
        value["plant"] = profile.into();
        value["seed"] = configs.evaluator.seed.into();
        value["angle_unit"] = serde_json::to_value(configs.evaluator.angle_unit)?;
        value["elapsed_s"] = elapsed.into();
        println!("{value}");
        return Ok(());
    }
    let unit = serde_json::to_value(configs.evaluator.angle_unit)?;
    println!("controller   theta = {}", fmt_gains(&gains));
    println!(
        "setup        plant {profile}, scenario {}, seed {}, reward angles in {}",
        args.scenario,
        configs.evaluator.seed,
        unit.as_str().unwrap_or("?")
    );
    println!(
        "performance  return {:.4} (mean of {} episodes), normalised {:.4}",
        report.performance_raw, configs.evaluator.performance_episodes, report.performance
    );
    let raw = match report.robustness_kind.as_str() {
        "gain" => format!("kappa_min = {:.2}", report.robustness_raw),
        "upper-gain" => format!("kappa_max = {:.2}", report.robustness_raw),
        "delay" => format!(
            "delay margin = {:.4} s ({} samples)",
            report.robustness_raw,
            (report.robustness_raw * configs.evaluator.sample_rate_hz).round()
        ),
        _ => "-".to_string(),
    };
    println!("robustness   {} : {raw}, normalised {:.4}", report.robustness_kind.as_str(), report.robustness);
    println!(
        "episodes     {} (faults re-run: {}), stable at kappa = 1, d = 0: {}, outlier: {}",
        report.episodes,
        report.faults,
        if report.stable_nominal { "yes" } else { "no" },
        if report.outlier { "yes" } else { "no" }
    );
    println!("time         {elapsed:.3} s ({:?} executor)", args.executor);
    Ok(())
}
