//! Prints the DDS benchmark figures (`furuta_dds::bench`): raw ros2-client ping-pong and lockstep
//! steps/s, peers in separate processes, loopback only. Build the node binary first:
//! `cargo build --release -p furuta-dds --bins --examples && target/release/examples/bench_dds [round_trips] [episodes]`.

fn main() {
    use tracing_subscriber::prelude::*;
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(furuta_dds::rosout::stderr_filter()))
        .init();
    let exe = std::env::current_exe().expect("own path");
    let node = exe.parent().and_then(|p| p.parent()).expect("target dir").join("furuta-dds-node");
    assert!(node.exists(), "{} not built: cargo build --release -p furuta-dds --bins", node.display());
    let mut opts = furuta_dds::bench::DdsBenchOptions::new(node, vec![]);
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(n) = args.first() {
        opts.round_trips = n.parse().expect("round trips");
    }
    if let Some(n) = args.get(1) {
        opts.episodes = n.parse().expect("episodes");
    }
    match furuta_dds::bench::run(&opts) {
        Ok(report) => println!("{report}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
