//! Arguments and helpers shared by the subcommands.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use furuta_evaluator::{EvaluatorError, RobustnessKind};
use furuta_graph::{Configs, GraphError};
use furuta_plant::PlantError;

/// Bad input from the user (arguments, files): exit code 2.
#[derive(Debug)]
pub struct InputError(pub String);

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for InputError {}

pub fn input_error(message: impl Into<String>) -> anyhow::Error {
    InputError(message.into()).into()
}

/// Whether an error is the user's input (exit 2) rather than a failure while running (exit 1).
pub fn is_input_error(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause.is::<InputError>()
            || cause.downcast_ref::<GraphError>().is_some_and(graph_input)
            || cause.downcast_ref::<EvaluatorError>().is_some_and(evaluator_input)
    })
}

fn graph_input(error: &GraphError) -> bool {
    match error {
        GraphError::Params(_) | GraphError::Inconsistent(_) | GraphError::Controller(_) => true,
        GraphError::Plant(e) => !matches!(e, PlantError::Diverged { .. } | PlantError::Faulted { .. }),
        GraphError::Evaluator(e) => evaluator_input(e),
        _ => false,
    }
}

fn evaluator_input(error: &EvaluatorError) -> bool {
    matches!(error, EvaluatorError::NonFiniteGain { .. } | EvaluatorError::InvalidConfig { .. })
}

/// Plant profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Profile {
    /// The nominal Quanser model (training).
    Nominal,
    /// The hardware twin: identified damping, friction, latency, encoder offset (sim-to-real tests).
    Twin,
    /// The Qube Servo 2 through the Quanser HIL SDK (`train`, `evaluate`, `episode`, `scenarios`).
    Qube,
}

impl Profile {
    pub fn as_str(self) -> &'static str {
        match self {
            Profile::Nominal => "nominal",
            Profile::Twin => "twin",
            Profile::Qube => "qube",
        }
    }
}

impl SimArgs {
    /// The simulated profile of a command that runs the simulation itself; `--plant qube` is an
    /// input error there (the commands that run on the Qube check for it first).
    pub fn simulated(&self) -> anyhow::Result<&'static str> {
        match self.plant {
            Profile::Qube => Err(input_error(
                "--plant qube: this command runs the simulation; on the Qube use `furuta train|evaluate|episode|scenarios --plant qube` or `furuta launch launch_scripts/qube.launch.xml`",
            )),
            p => Ok(p.as_str()),
        }
    }
}

/// Which robustness margin to estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Robustness {
    /// Lower gain margin κ_min.
    Gain,
    /// Upper gain margin κ_max.
    UpperGain,
    /// Delay margin d* (s).
    Delay,
    /// Lower gain margin, then delay margin.
    #[value(name = "gain+delay", alias = "gain-delay")]
    GainDelay,
    /// Performance only.
    None,
}

impl From<Robustness> for RobustnessKind {
    fn from(r: Robustness) -> Self {
        match r {
            Robustness::Gain => RobustnessKind::Gain,
            Robustness::UpperGain => RobustnessKind::UpperGain,
            Robustness::Delay => RobustnessKind::Delay,
            Robustness::GainDelay => RobustnessKind::GainDelay,
            Robustness::None => RobustnessKind::None,
        }
    }
}

/// How a timing bench repeats and prints its measurements (`furuta bench sim`, `bench viewer`).
#[derive(Debug, Clone, Args)]
pub struct MeasureArgs {
    /// Repetitions of each measurement (the best is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: u32,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The simulated setup: parameter files, plant profile, seed.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// ROS 2 parameter file(s) merged over the defaults in config/ (repeatable).
    #[arg(long = "config", value_name = "FILE")]
    pub configs: Vec<PathBuf>,
    /// Plant profile.
    #[arg(long, value_enum, default_value = "nominal")]
    pub plant: Profile,
    /// Seed of the evaluator (initial states and plant noise); default: the config's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Draw every episode's plant from this parameter spread (config/plant.yaml `spreads`, e.g.
    /// `public`) around the nominal model; `none` for the nominal model itself. Default: the
    /// config's `plant.spread`.
    #[arg(long, value_name = "NAME")]
    pub spread: Option<String>,
}

impl SimArgs {
    pub fn configs(&self) -> anyhow::Result<Configs> {
        self.configs_after(&[])
    }

    /// Defaults, then `first` (e.g. a run's own parameters), then the `--config` files.
    pub fn configs_after(&self, first: &[PathBuf]) -> anyhow::Result<Configs> {
        let files: Vec<&std::path::Path> = first.iter().chain(&self.configs).map(PathBuf::as_path).collect();
        let mut configs = Configs::load(&files)?;
        if let Some(seed) = self.seed {
            configs.evaluator.seed = seed;
        }
        if let Some(spread) = &self.spread {
            configs.plant.spread = if spread == "none" { String::new() } else { spread.clone() };
            configs.plant.selected_spread().map_err(|e| input_error(format!("--spread: {e}")))?;
        }
        // A spread in a run's parameter file is fine on the twin (it applies to the nominal model
        // only); asking for one on the hardware is a mistake worth naming.
        if self.spread.is_some() && !configs.plant.spread.is_empty() && self.plant != Profile::Nominal {
            return Err(input_error(format!(
                "spread `{}` with --plant {}: a spread varies the nominal model for training; the twin and the Qube are \
                 the hardware, which no spread changes (use --plant nominal, or --spread none)",
                configs.plant.spread,
                self.plant.as_str()
            )));
        }
        Ok(configs)
    }
}

/// `--gains`: four numbers `T1,T2,T3,T4`, or `lqr` for the discrete LQR of Q = diag(1,10,0,0), R = 8.
#[derive(Debug, Clone, Args)]
pub struct GainsArg {
    /// Controller gains θ (u = θ·[α, β, α̇, β̇]) as T1,T2,T3,T4, or `lqr`.
    #[arg(long, value_name = "T1,T2,T3,T4|lqr", allow_hyphen_values = true)]
    pub gains: String,
}

impl GainsArg {
    pub fn resolve(&self, configs: &Configs) -> anyhow::Result<[f64; 4]> {
        parse_gains(&self.gains, configs)
    }
}

pub fn parse_gains(text: &str, configs: &Configs) -> anyhow::Result<[f64; 4]> {
    if text.trim() == "lqr" {
        return default_lqr(configs);
    }
    let values = parse_list(text, "--gains")?;
    let gains: [f64; 4] = values.try_into().map_err(|v: Vec<f64>| input_error(format!("--gains takes 4 numbers, got {}", v.len())))?;
    if let Some((i, g)) = gains.iter().enumerate().find(|(_, g)| !g.is_finite()) {
        return Err(input_error(format!("--gains: θ[{i}] = {g} is not finite")));
    }
    Ok(gains)
}

pub fn parse_list(text: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|part| part.trim().parse::<f64>().map_err(|_| input_error(format!("{what}: `{}` is not a number", part.trim()))))
        .collect()
}

/// The baseline controller: discrete LQR at the loop rate for the reward's Q and R.
pub fn default_lqr(configs: &Configs) -> anyhow::Result<[f64; 4]> {
    let ts = 1.0 / configs.plant.sample_rate_hz;
    furuta_analysis::lqr_gains(&configs.plant.model, [1.0, 10.0, 0.0, 0.0], 8.0, true, ts).context("LQR design failed")
}

pub fn fmt_gains(g: &[f64; 4]) -> String {
    format!("[{:.4}, {:.4}, {:.4}, {:.4}]", g[0], g[1], g[2], g[3])
}
