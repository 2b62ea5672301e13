//! `furuta evaluate`: one controller through the evaluator, over the composed node graph (default)
//! or the direct runner; or on the Qube (`--plant qube`), the evaluator beside the bridge.

use clap::{Args, ValueEnum};
use furuta_graph::{DirectRunner, evaluate_composed_from};

use crate::common::{GainsArg, Profile, Robustness, SimArgs, fmt_gains};
use crate::on_qube::{QubeArgs, run_beside_the_qube};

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
    #[command(flatten)]
    qube: QubeArgs,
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
    let on_qube = args.sim.plant == Profile::Qube;
    let plant = if on_qube { args.qube.card_name() } else { args.sim.simulated()?.to_string() };
    let profile = plant.as_str();
    let started = std::time::Instant::now();
    let report = match args.executor {
        _ if on_qube => on_the_qube(&configs, &args.qube, args.candidate, gains, kind, &args.scenario)?,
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
    if on_qube {
        println!("time         {elapsed:.1} s on the Qube, resets included");
    } else {
        println!("time         {elapsed:.3} s ({:?} executor)", args.executor);
    }
    Ok(())
}

/// The evaluator beside the Qube bridge: the same evaluation, episode for episode, as on the
/// simulated plant (its seeds and initial states), with a reset before each episode.
fn on_the_qube(
    configs: &furuta_graph::Configs,
    qube: &QubeArgs,
    candidate: u32,
    gains: [f64; 4],
    kind: furuta_evaluator::RobustnessKind,
    scenario: &str,
) -> anyhow::Result<furuta_evaluator::EvaluationReport> {
    use std::{cell::RefCell, rc::Rc};
    configs.plant.scenario(scenario).map_err(|e| crate::common::input_error(e.to_string()))?;
    if let Some(what) = crate::on_qube::hardware_change(configs, scenario)? {
        crate::on_qube::Operator::new(qube)?.ask(&what)?;
    }
    let source = Rc::new(RefCell::new(furuta_graph::CandidateSource::new(&[gains], "manual").numbered_from(candidate)));
    let evaluator =
        Rc::new(RefCell::new(furuta_evaluator::node::EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, scenario)?));
    run_beside_the_qube(configs, qube, vec![furuta_graph::Shared::boxed(&evaluator), furuta_graph::Shared::boxed(&source)])?;
    let evaluation = source.borrow().evaluations.first().cloned();
    match evaluation {
        Some(e) if e.robustness_kind == "failed" || e.robustness_kind == "rejected" => {
            anyhow::bail!("the evaluation was {} (episodes kept faulting: see the log); no result", e.robustness_kind)
        }
        Some(_) => evaluator.borrow_mut().reports.pop().ok_or_else(|| anyhow::anyhow!("the evaluator produced no report")),
        None => anyhow::bail!("the run stopped before the evaluation finished"),
    }
}
