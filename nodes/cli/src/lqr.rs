//! `furuta lqr`: the LQR baseline in the controller's convention.

use clap::Args;
use furuta_graph::Configs;

use crate::common::{fmt_gains, input_error, parse_list};

#[derive(Debug, Args)]
pub struct LqrArgs {
    /// Diagonal of Q on [α, β, α̇, β̇].
    #[arg(long, default_value = "1,10,0,0", allow_hyphen_values = true)]
    q: String,
    /// Weight R of the voltage.
    #[arg(long, default_value_t = 8.0)]
    r: f64,
    /// Design for the sampled loop (DARE at the loop rate) instead of the continuous one (CARE).
    #[arg(long)]
    discrete: bool,
    /// Print θ as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &LqrArgs) -> anyhow::Result<()> {
    let configs = Configs::load(&[])?;
    let q: [f64; 4] =
        parse_list(&args.q, "--q")?.try_into().map_err(|v: Vec<f64>| input_error(format!("--q takes 4 numbers, got {}", v.len())))?;
    if q.iter().any(|v| !v.is_finite() || *v < 0.0) || !(args.r.is_finite() && args.r > 0.0) {
        return Err(input_error("--q must be finite and >= 0, --r finite and > 0"));
    }
    let ts = 1.0 / configs.plant.sample_rate_hz;
    let theta = furuta_analysis::lqr_gains(&configs.plant.model, q, args.r, args.discrete, ts)?;
    if args.json {
        println!("{}", serde_json::json!({"theta": theta, "discrete": args.discrete, "q": q, "r": args.r}));
    } else {
        let kind = if args.discrete { format!("discrete, Ts = {ts} s") } else { "continuous".into() };
        println!("LQR ({kind}), Q = diag{q:?}, R = {}", args.r);
        println!("theta = {}   (u = theta . [alpha, beta, alpha_dot, beta_dot], theta = -K)", fmt_gains(&theta));
        println!("{},{},{},{}", theta[0], theta[1], theta[2], theta[3]);
    }
    Ok(())
}
