//! `furuta margins`: the analytic margins of the sampled linear loop next to the evaluator's
//! empirical estimates on the nonlinear simulated plant.

use clap::Args;
use furuta_evaluator::RobustnessKind;
use furuta_graph::DirectRunner;

use crate::common::{GainsArg, SimArgs, fmt_gains};

#[derive(Debug, Args)]
pub struct MarginsArgs {
    #[command(flatten)]
    gains: GainsArg,
    /// Perturbation scenario of the plant for the empirical margins.
    #[arg(long, default_value = "standard")]
    scenario: String,
    #[command(flatten)]
    sim: SimArgs,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &MarginsArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = args.gains.resolve(&configs)?;
    let ts = 1.0 / configs.plant.sample_rate_hz;
    let a = configs.controller.filter_coefficient();
    let model = &configs.plant.model;
    let ev = &configs.evaluator;
    let kappa_max = ev.upper_gain_grid.stop;
    let d_max = ev.delay_grid.stop.round() as usize;
    let analytic_lower = furuta_analysis::lower_gain_margin(model, gains, 0, ts, a)?;
    let analytic_upper = furuta_analysis::upper_gain_margin(model, gains, 0, ts, a, kappa_max)?;
    let analytic_delay = furuta_analysis::delay_margin(model, gains, 1.0, ts, a, d_max)?;
    let radius = furuta_analysis::spectral_radius(model, gains, 1.0, 0, ts, a)?;

    let runner = DirectRunner::new(configs.clone(), args.sim.simulated()?)?;
    let lower = runner.evaluate(0, gains, RobustnessKind::Gain, &args.scenario)?;
    let upper = runner.evaluate(0, gains, RobustnessKind::UpperGain, &args.scenario)?;
    let delay = runner.evaluate(0, gains, RobustnessKind::Delay, &args.scenario)?;
    let empirical = |r: &furuta_evaluator::EvaluationReport| r.stable_nominal.then_some(r.robustness_raw);
    let delay_samples = |s: Option<f64>| s.map(|s| (s / ts).round());

    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "gains": gains,
                "spectral_radius": radius,
                "analytic_lower_gain": analytic_lower,
                "empirical_lower_gain": empirical(&lower),
                "analytic_upper_gain": analytic_upper,
                "empirical_upper_gain": empirical(&upper),
                "analytic_delay_samples": analytic_delay,
                "empirical_delay_samples": delay_samples(empirical(&delay)),
                "performance_raw": lower.performance_raw,
                "performance": lower.performance,
                "outliers": {"gain": lower.outlier, "upper_gain": upper.outlier, "delay": delay.outlier},
                "episodes": lower.episodes + upper.episodes + delay.episodes,
                "plant": args.sim.simulated()?,
                "scenario": args.scenario,
            })
        );
        return Ok(());
    }
    let show = |v: Option<f64>, digits: usize| v.map_or("unstable".to_string(), |v| format!("{v:.digits$}"));
    println!("controller theta = {}", fmt_gains(&gains));
    println!("closed loop at kappa = 1, d = 0: spectral radius {radius:.5} ({})", if radius < 1.0 { "stable" } else { "unstable" });
    println!("performance: return {:.4}, normalised {:.4}", lower.performance_raw, lower.performance);
    println!();
    println!("{:<22} {:>12} {:>12}   empirical resolution", "margin", "analytic", "empirical");
    println!(
        "{:<22} {:>12} {:>12}   grid step {}{}",
        "lower gain kappa_min",
        show(analytic_lower, 3),
        show(empirical(&lower), 3),
        ev.lower_gain_grid.step,
        if lower.outlier { " (outlier)" } else { "" }
    );
    println!(
        "{:<22} {:>12} {:>12}   grid step {} (capped at {kappa_max}){}",
        "upper gain kappa_max",
        show(analytic_upper, 3),
        show(empirical(&upper), 3),
        ev.upper_gain_grid.step,
        if upper.outlier { " (outlier)" } else { "" }
    );
    println!(
        "{:<22} {:>12} {:>12}   1 sample = {} ms (capped at {d_max}){}",
        "delay d* (samples)",
        show(analytic_delay.map(|d| d as f64), 0),
        show(delay_samples(empirical(&delay)), 0),
        ts * 1e3,
        if delay.outlier { " (outlier)" } else { "" }
    );
    println!();
    println!(
        "analytic: eigenvalues of the sampled linear loop (ZOH plant, velocity filter, delay, gain), nominal model;\n\
         empirical: {} runs per level of {} s episodes on the nonlinear {} plant, scenario {}; {} episodes in all.",
        ev.runs_per_level,
        ev.episode_duration,
        args.sim.simulated()?,
        args.scenario,
        lower.episodes + upper.episodes + delay.episodes
    );
    Ok(())
}
