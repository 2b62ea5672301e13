//! `furuta bench mobo`: the optimiser on BoTorch's standard problems (thin shell over
//! `furuta_optimizer::bench`).

use anyhow::Context;
use furuta_optimizer::ModelKind;
use furuta_optimizer::bench::{self, BenchMethod, BenchOptions};
use furuta_optimizer::problems::Problem;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchMoboArgs {
    /// branin-currin | dtlz2 | zdt1
    #[arg(long, value_parser = ["branin-currin", "dtlz2", "zdt1"])]
    pub problem: String,
    /// Input dimension (dtlz2, zdt1; default 4).
    #[arg(long)]
    pub dim: Option<usize>,
    /// Model-based iterations after the initial design.
    #[arg(long, default_value_t = 40)]
    pub iters: usize,
    /// Sobol points of the initial design.
    #[arg(long, default_value_t = 10)]
    pub init: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// ehi | ehi-correlated | ei | sobol
    #[arg(long, default_value = "ehi", value_parser = ["ehi", "ehi-correlated", "ei", "sobol"])]
    pub method: String,
    /// icm | independent
    #[arg(long, default_value = "icm", value_parser = ["icm", "independent"])]
    pub model: String,
    /// Evaluations run at once: the optimiser proposes for a free rig while the others are still
    /// out (Kriging believer); they come back in the order they were sent.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub rigs: u32,
    /// Refit the GP's hyperparameters every this many model-based iterations (default: the
    /// shipped `fit.refit_every`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub refit_every: Option<u32>,
    /// Refit at every suggestion while fewer points than this are observed (default: the shipped
    /// `fit.refit_every_point_below`).
    #[arg(long)]
    pub refit_every_point_below: Option<usize>,
    /// With several rigs, how a suggestion takes the points still out into account: believer |
    /// fantasies (default: the shipped `acquisition.pending`).
    #[arg(long, value_parser = ["believer", "fantasies"])]
    pub pending: Option<String>,
    /// Posterior draws at the pending points for `--pending fantasies` (default: the shipped
    /// `acquisition.fantasies`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub fantasies: Option<u32>,
    /// One JSON object per evaluation instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &BenchMoboArgs) -> anyhow::Result<()> {
    let opts = BenchOptions {
        problem: Problem::parse(&args.problem, args.dim)?,
        iters: args.iters,
        init: args.init,
        seed: args.seed,
        method: args.method.parse::<BenchMethod>()?,
        model: args.model.parse::<ModelKind>()?,
        rigs: args.rigs as usize,
        refit: (args.refit_every.is_some() || args.refit_every_point_below.is_some()).then(|| {
            let shipped = furuta_optimizer::FitConfig::default();
            (
                args.refit_every.map_or(shipped.refit_every, |n| n as usize),
                args.refit_every_point_below.unwrap_or(shipped.refit_every_point_below),
            )
        }),
        pending: (args.pending.is_some() || args.fantasies.is_some()).then(|| {
            let shipped = furuta_optimizer::AcquisitionConfig::default();
            let strategy = match args.pending.as_deref() {
                Some("fantasies") => furuta_optimizer::PendingStrategy::Fantasies,
                Some(_) => furuta_optimizer::PendingStrategy::Believer,
                None => shipped.pending,
            };
            (strategy, args.fantasies.map_or(shipped.fantasies, |n| n as usize))
        }),
    };
    let json = args.json;
    let acquisition = bench::bench_config(&opts).acquisition;
    if !json {
        println!(
            "# {} method={} model={} seed={} init={} iters={} rigs={} pending={:?} fantasies={}",
            opts.problem.name(),
            args.method,
            args.model,
            args.seed,
            args.init,
            args.iters,
            args.rigs,
            acquisition.pending,
            acquisition.fantasies
        );
        println!("# eval  hypervolume   fit_s    acq_s");
    }
    let summary = bench::run(&opts, |r| {
        if json {
            println!("{}", serde_json::to_string(r).expect("record serialises"));
        } else {
            println!("{:>6}  {:>11.6}  {:>7.4}  {:>7.4}", r.evaluation, r.hypervolume, r.fit_s, r.acq_s);
        }
    })
    .context("benchmark run failed")?;
    if !json {
        println!(
            "# final hypervolume {:.6} (max {:.6}); mean per model iteration: fit {:.4} s, acquisition {:.4} s",
            summary.final_hypervolume, summary.max_hypervolume, summary.mean_fit_s, summary.mean_acq_s
        );
    }
    Ok(())
}
