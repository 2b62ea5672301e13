//! Runs the CLI module `furuta bench mobo` as it is, before it is wired into the CLI:
//! `cargo run --release -p furuta-optimizer --example bench_mobo -- --problem dtlz2 --iters 40`.

#[path = "../../cli/src/bench_mobo.rs"]
mod bench_mobo;

use clap::Parser;

#[derive(Parser, Debug)]
struct Cli {
    #[command(flatten)]
    args: bench_mobo::BenchMoboArgs,
}

fn main() -> anyhow::Result<()> {
    bench_mobo::run(&Cli::parse().args)
}
