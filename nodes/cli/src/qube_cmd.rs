//! `furuta qube check`: the Qube's first test on the lab PC (see furuta_qube::check).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use furuta_qube::{BridgeConfig, CardOptions};

use crate::common::input_error;

#[derive(Debug, Subcommand)]
pub enum QubeCommand {
    /// Open the card, read both encoders while you move the arm and the pendulum, cycle the LED,
    /// write 0 V and close; each step said in words. `--motion` adds a gentle motion test.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// HIL card type.
    #[arg(long, default_value = "qube_servo2_usb")]
    card: String,
    /// HIL card identifier.
    #[arg(long, default_value = "0")]
    card_id: String,
    /// libhil.so (default: QUANSER_HIL_LIBRARY, else the SDK's install locations).
    #[arg(long, value_name = "PATH")]
    hil_library: Option<PathBuf>,
    /// How long to read the encoders while you move the arm and the pendulum (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Also move the motor: ±1 V for 0.2 s each way, amplifier on only then, watchdog armed; says
    /// whether V > 0 drives the arm angle positive (the model's convention).
    #[arg(long)]
    motion: bool,
    /// Parameter file(s) with a `qube` section (encoder signs, watchdog timeout).
    #[arg(long = "config", value_name = "FILE")]
    configs: Vec<PathBuf>,
}

pub fn run(command: &QubeCommand) -> anyhow::Result<()> {
    let QubeCommand::Check(args) = command;
    if !(args.seconds.is_finite() && args.seconds >= 0.0) {
        return Err(input_error(format!("--seconds {}: expected a duration >= 0", args.seconds)));
    }
    let files: Vec<&std::path::Path> = args.configs.iter().map(PathBuf::as_path).collect();
    let configs = furuta_graph::Configs::load(&files)?;
    let cfg: BridgeConfig = configs.params.node("qube").map_err(|e| input_error(e.to_string()))?;
    cfg.validate().map_err(|e| input_error(e.to_string()))?;
    let options = CardOptions { card: args.card.clone(), card_id: args.card_id.clone(), hil_library: args.hil_library.clone() };
    let mut say = |line: &str| println!("{line}");
    match furuta_qube::check::run(&options, &cfg, args.seconds, args.motion, &mut say) {
        Ok(_) => Ok(()),
        Err(e) if e.is_input() => Err(input_error(e.to_string())),
        Err(e) => Err(anyhow::anyhow!("{e}")),
    }
}
