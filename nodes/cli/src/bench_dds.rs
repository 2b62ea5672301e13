//! `furuta bench dds`: a raw ros2-client ping-pong and the lockstep loop (plant and controller in
//! separate processes) over DDS on loopback, measured the same way.

use clap::Args;

#[derive(Debug, Args)]
pub struct BenchDdsArgs {
    /// Round trips of the raw ping-pong.
    #[arg(long, default_value_t = 10_000)]
    round_trips: u32,
    /// Lockstep episodes of 5 s (2500 steps each).
    #[arg(long, default_value_t = 4)]
    episodes: u32,
    /// First of the two DDS domains used (loopback only).
    #[arg(long, default_value_t = 150)]
    domain: u16,
}

pub fn run(args: &BenchDdsArgs) -> anyhow::Result<()> {
    let mut options = furuta_dds::bench::DdsBenchOptions::new(std::env::current_exe()?, vec!["node".into()]);
    options.round_trips = args.round_trips;
    options.episodes = args.episodes;
    options.domain_id = args.domain;
    println!("{}", furuta_dds::bench::run(&options)?);
    Ok(())
}
