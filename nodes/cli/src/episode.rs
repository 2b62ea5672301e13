//! `furuta episode`: one episode on the simulated plant, or on the Qube (`--plant qube`, after the
//! bridge's reset), its trajectory written as CSV.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use furuta_evaluator::EpisodeSpec;
use furuta_graph::DirectRunner;

use crate::common::{GainsArg, Profile, SimArgs, input_error, parse_list};
use crate::on_qube::{QubeArgs, run_beside_the_qube};

#[derive(Debug, Args)]
pub struct EpisodeArgs {
    #[command(flatten)]
    gains: GainsArg,
    /// Gain factor κ.
    #[arg(long, default_value_t = 1.0)]
    kappa: f64,
    /// Injected measurement delay (samples).
    #[arg(long, default_value_t = 0)]
    delay: u32,
    /// Episode length (s); default: the evaluator's episode duration.
    #[arg(long)]
    duration: Option<f64>,
    /// Initial true state α, β, α̇, β̇ in degrees and degrees/s (simulation; on the Qube the reset
    /// brings it into the evaluator's initial-state box).
    #[arg(long, default_value = "2,2,0,0", allow_hyphen_values = true)]
    initial: String,
    /// Perturbation scenario of the plant.
    #[arg(long, default_value = "standard")]
    scenario: String,
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    qube: QubeArgs,
    /// Output CSV file.
    #[arg(long, value_name = "FILE")]
    csv: PathBuf,
}

pub fn run(args: &EpisodeArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = args.gains.resolve(&configs)?;
    let initial: [f64; 4] = parse_list(&args.initial, "--initial")?
        .try_into()
        .map_err(|v: Vec<f64>| input_error(format!("--initial takes 4 numbers, got {}", v.len())))?;
    let duration = args.duration.unwrap_or(configs.evaluator.episode_duration);
    if !(duration.is_finite() && duration > 0.0) {
        return Err(input_error(format!("--duration must be > 0, got {duration}")));
    }
    let spec = EpisodeSpec {
        episode_id: 0,
        candidate_id: 0,
        gains,
        kappa: args.kappa,
        delay_steps: args.delay,
        duration,
        failure_angle: configs.evaluator.failure_angle_deg.to_radians(),
        seed: configs.evaluator.seed,
        scenario: args.scenario.clone(),
        initial_state: initial.map(f64::to_radians),
    };
    if args.sim.plant == Profile::Qube {
        return on_the_qube(args, &configs, spec);
    }
    let runner = DirectRunner::new(configs, args.sim.simulated()?)?;
    let mut rows = Vec::new();
    let outcome = runner.run_episode(&spec, Some(&mut rows))?;
    let file = std::fs::File::create(&args.csv).map_err(|e| input_error(format!("cannot create {}: {e}", args.csv.display())))?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(
        out,
        "t,alpha_true,beta_true,alpha_dot_true,beta_dot_true,alpha_measured,beta_measured,alpha_dot_estimated,beta_dot_estimated,u"
    )?;
    for r in &rows {
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{}",
            r.t,
            r.alpha_true,
            r.beta_true,
            r.alpha_dot_true,
            r.beta_dot_true,
            r.alpha_measured,
            r.beta_measured,
            r.alpha_dot_estimated,
            r.beta_dot_estimated,
            r.u
        )?;
    }
    out.flush().with_context(|| format!("writing {}", args.csv.display()))?;
    println!(
        "{} samples to {} (angles rad, velocities rad/s, u V); return {:.4}, stable {}, failed {}{}",
        rows.len(),
        args.csv.display(),
        outcome.mean_reward,
        outcome.stable,
        outcome.failed,
        if outcome.failed { format!(" at {:.3} s", outcome.fail_time) } else { String::new() }
    );
    Ok(())
}

/// The episode beside the Qube bridge, judged as on the simulated plant; the CSV holds what the
/// hardware gives: the measured angles and the command that answered each sample.
fn on_the_qube(args: &EpisodeArgs, configs: &furuta_graph::Configs, spec: EpisodeSpec) -> anyhow::Result<()> {
    use furuta_evaluator::node::EpisodeListNode;
    use std::{cell::RefCell, rc::Rc};
    configs.plant.scenario(&spec.scenario).map_err(|e| input_error(e.to_string()))?;
    if let Some(what) = crate::on_qube::hardware_change(configs, &spec.scenario)? {
        crate::on_qube::Operator::new(&args.qube)?.ask(&what)?;
    }
    let file = std::fs::File::create(&args.csv).map_err(|e| input_error(format!("cannot create {}: {e}", args.csv.display())))?;
    let list = Rc::new(RefCell::new(EpisodeListNode::new("episode", configs.evaluator.clone(), vec![spec])?.traced()));
    run_beside_the_qube(configs, &args.qube, vec![furuta_graph::Shared::boxed(&list)])?;
    let list = list.borrow();
    if let Some(failure) = &list.failure {
        anyhow::bail!("{failure}");
    }
    let outcome = list.outcomes.first().ok_or_else(|| anyhow::anyhow!("the run stopped before the episode ended"))?;
    let ts = 1.0 / configs.evaluator.sample_rate_hz;
    let rows = list.trace.as_deref().unwrap_or_default();
    let mut out = std::io::BufWriter::new(file);
    writeln!(out, "t,alpha_measured,beta_measured,u")?;
    for r in rows {
        let u = if r.voltage.is_nan() { String::new() } else { r.voltage.to_string() };
        writeln!(out, "{},{},{},{u}", f64::from(r.step) * ts, r.alpha, r.beta)?;
    }
    out.flush().with_context(|| format!("writing {}", args.csv.display()))?;
    println!(
        "{} samples on the {} to {} (angles rad, u V; u empty where none answered); return {:.4}, stable {}, failed {}{}; faults re-run: {}",
        rows.len(),
        args.qube.card_name(),
        args.csv.display(),
        outcome.mean_reward,
        outcome.stable,
        outcome.failed,
        if outcome.failed { format!(" at {:.3} s", outcome.fail_time) } else { String::new() },
        list.faults
    );
    Ok(())
}
