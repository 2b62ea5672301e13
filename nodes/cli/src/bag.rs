//! `furuta bag`: describe, recover, re-judge, export and play recorded bags.

use std::path::{Path, PathBuf};

use clap::Subcommand;

use crate::common::input_error;

#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Topics, types, counts and duration of a bag (file or bag directory), like `ros2 bag info`.
    Info {
        /// The .mcap file or its bag directory.
        path: PathBuf,
    },
    /// Write a new bag from a killed recorder's (or a damaged) bag, keeping every complete chunk and
    /// the complete messages of a cut-off one; the damaged bag is left as it is.
    Recover {
        /// The .mcap file or its bag directory.
        path: PathBuf,
        /// The new bag (default: `<dir>-recovered`, or `<stem>-recovered.mcap` for a file); must not exist.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Re-run the evaluator's judge on every recorded episode (from /qube/state and /qube/command)
    /// and rebuild each candidate's performance and margin. With the recording's own config every
    /// /episode/result and /evaluator/evaluation must be reproduced exactly (exit 1 naming each
    /// difference); with --config, writes the new observations and front.
    Rejudge {
        /// A training's bag (directory or .mcap file), recorded with `--record all`.
        path: PathBuf,
        /// A parameter file applied on top of the recording's (e.g. `evaluator: {ros__parameters:
        /// {stability_alpha_deg: 5.0}}`).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Where to write the re-judged observations and front (default: `<bag>-rejudged`).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Publish a bag's messages onto the live DDS graph at their recorded timing, as `ros2 bag play`:
    /// each topic with its recorded QoS. Keys: space pauses/resumes, s (or →) publishes the next
    /// message while paused.
    Play(PlayArgs),
    /// Per-episode CSVs (t, step, α, β, commanded and applied V, status flags) and an episode index.
    Export {
        /// A training's bag (directory or .mcap file), recorded with `--record all`.
        path: PathBuf,
        /// The directory to write (created).
        #[arg(long, value_name = "DIR")]
        csv: PathBuf,
    },
}

#[derive(Debug, clap::Args)]
pub struct PlayArgs {
    /// The .mcap file or its bag directory.
    path: PathBuf,
    /// Bag time per wall time (2: twice as fast).
    #[arg(short, long, default_value_t = 1.0)]
    rate: f64,
    /// Play again from the start when the bag ends (until Ctrl-C).
    #[arg(short, long = "loop")]
    repeat: bool,
    /// Only these topics (comma-separated or repeated).
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Only the topics matching this regular expression (found anywhere in the name).
    #[arg(short = 'e', long = "regex", value_name = "REGEX")]
    regex: Option<String>,
    /// Not these topics.
    #[arg(long, value_delimiter = ',')]
    exclude: Vec<String>,
    /// Not the topics matching this regular expression.
    #[arg(short = 'x', long = "exclude-regex", value_name = "REGEX")]
    exclude_regex: Option<String>,
    /// Start this many seconds of bag time after the first message.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    start_offset: f64,
    /// Publish /clock with the bag's time (at HZ, default 40 as ros2 bag play), so nodes run with
    /// use_sim_time:=true follow the playback.
    #[arg(long, value_name = "HZ", num_args = 0..=1, default_missing_value = "40")]
    clock: Option<f64>,
    /// Start paused (space plays, s steps).
    #[arg(long)]
    start_paused: bool,
    /// Seconds to wait after creating the publishers (for subscribers to discover them).
    #[arg(short, long, value_name = "SECONDS", default_value_t = 0.5)]
    delay: f64,
    /// Then wait until every played topic (and /clock) has N matched subscriptions, up to 60 s
    /// (an error naming the topics short of them).
    #[arg(long, value_name = "N", default_value_t = 0)]
    wait_for_subscribers: usize,
    /// At the end, wait up to this long for every reliable subscriber to acknowledge every
    /// message.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0)]
    wait_for_all_acked: f64,
    /// Publish a topic under another name: `--remap /qube/state:=/replay/state` (repeatable).
    #[arg(short = 'm', long, value_name = "FROM:=TO")]
    remap: Vec<String>,
    /// DDS domain (default: ROS_DOMAIN_ID, else 0). Discovery stays on loopback unless
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET.
    #[arg(long)]
    domain_id: Option<u16>,
}

fn play(args: &PlayArgs) -> anyhow::Result<()> {
    let seconds = |what: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(std::time::Duration::from_secs_f64(v))
        } else {
            Err(input_error(format!("{what} {v}: must be a number of seconds ≥ 0")))
        }
    };
    let mut dds = furuta_dds::DdsOptions::from_env().map_err(|e| input_error(e.to_string()))?;
    if let Some(d) = args.domain_id {
        if d > 232 {
            return Err(input_error(format!("--domain-id {d}: expected 0..=232")));
        }
        dds.domain_id = d;
    }
    for rule in &args.remap {
        let Some((from, to)) = rule.split_once(":=").filter(|(f, t)| f.starts_with('/') && t.starts_with('/')) else {
            return Err(input_error(format!("--remap {rule}: expected /from:=/to")));
        };
        dds.remap.insert(from.to_string(), to.to_string());
    }
    let filter = furuta_recorder::TopicFilter::new(&args.topics, args.regex.as_deref(), &args.exclude, args.exclude_regex.as_deref())
        .map_err(|e| input_error(e.to_string()))?;
    let opts = furuta_dds::player::PlayOptions {
        dds,
        rate: args.rate,
        repeat: args.repeat,
        filter,
        start_offset: seconds("--start-offset", args.start_offset)?,
        clock_hz: args.clock,
        start_paused: args.start_paused,
        delay: seconds("--delay", args.delay)?,
        wait_for_subscribers: args.wait_for_subscribers,
        wait_timeout: std::time::Duration::from_secs(60),
        wait_for_acked: seconds("--wait-for-all-acked", args.wait_for_all_acked)?,
        keys: true,
    };
    let report = furuta_dds::player::play(&args.path, &opts).map_err(|e| match e {
        furuta_dds::DdsError::Usage(what) => input_error(what),
        other => anyhow::anyhow!(other),
    })?;
    for (topic, n) in &report.published {
        println!("{topic}: {n} messages");
    }
    for (topic, why) in &report.skipped {
        println!("{topic}: not played ({why})");
    }
    if report.clock_messages > 0 {
        println!("/clock: {} messages", report.clock_messages);
    }
    println!("played {} messages, {} pass(es) through {}", report.total(), report.passes, args.path.display());
    Ok(())
}

pub fn run(command: &BagCommand) -> anyhow::Result<()> {
    match command {
        BagCommand::Info { path } => {
            let info = furuta_recorder::info(path).map_err(|e| input_error(e.to_string()))?;
            println!("{info}");
        }
        BagCommand::Recover { path, output } => {
            let output = output.clone().unwrap_or_else(|| furuta_recorder::default_recovery_output(path));
            let report = furuta_recorder::recover(path, &output).map_err(|e| input_error(e.to_string()))?;
            for f in &report.files {
                println!(
                    "{} -> {}: kept {} messages ({} whole chunks{}), dropped {} bytes{}",
                    f.input.display(),
                    f.output.display(),
                    f.messages_kept,
                    f.chunks_kept,
                    if f.salvaged > 0 { format!(", {} from a cut-off chunk", f.salvaged) } else { String::new() },
                    f.bytes_dropped,
                    match &f.stopped_at {
                        Some((offset, why)) => format!(" (stopped at byte {offset}: {why})"),
                        None if f.was_complete => " (the file was complete; summary rebuilt)".to_string(),
                        None => String::new(),
                    }
                );
            }
            println!("recovered bag: {} ({} messages); {} is unchanged", report.output.display(), report.messages_kept, path.display());
        }
        BagCommand::Rejudge { path, config, out } => return rejudge(path, config.as_deref(), out.as_deref()),
        BagCommand::Play(args) => return play(args),
        BagCommand::Export { path, csv } => {
            let n = furuta_graph::from_bag::export_csv(path, csv).map_err(|e| input_error(e.to_string()))?;
            println!("{n} episodes written to {} (episode_<id>.csv, episodes.csv)", csv.display());
        }
    }
    Ok(())
}

fn rejudge(path: &Path, config: Option<&Path>, out: Option<&Path>) -> anyhow::Result<()> {
    use furuta_graph::from_bag::{RecordedRun, rejudge};
    let evaluator = match config {
        Some(file) => {
            let run = RecordedRun::load(path).map_err(|e| input_error(e.to_string()))?;
            Some(run.evaluator_with(file).map_err(|e| input_error(e.to_string()))?)
        }
        None => None,
    };
    let r = rejudge(path, evaluator).map_err(|e| input_error(e.to_string()))?;
    let rebuilt = r.candidates.iter().filter(|c| c.evaluation.is_some()).count();
    if r.own_config {
        println!(
            "re-judged {} episodes of {} candidates with the recording's own config; {rebuilt} evaluations rebuilt",
            r.episodes.len(),
            r.candidates.len()
        );
        if !r.mismatches.is_empty() {
            for m in &r.mismatches {
                eprintln!("mismatch: {m}");
            }
            anyhow::bail!("{} results differ from the recording", r.mismatches.len());
        }
        println!("every /episode/result and /evaluator/evaluation reproduced exactly");
        return Ok(());
    }
    println!(
        "re-judged {} episodes of {} candidates with {}: {} episode verdicts changed; {rebuilt} evaluations rebuilt",
        r.episodes.len(),
        r.candidates.len(),
        config.map(|c| c.display().to_string()).unwrap_or_default(),
        r.changed_episodes
    );
    println!("candidate  performance (recorded → re-judged)  robustness (recorded → re-judged)");
    for c in &r.candidates {
        let old = c.recorded.as_ref().map(|e| (e.performance, e.robustness));
        match (&c.evaluation, old) {
            (Some(e), Some((p, q))) => {
                println!("{:>9}  {p:.4} → {:.4}  {q:.4} → {:.4}", c.candidate.candidate_id, e.performance, e.robustness)
            }
            (Some(e), None) => println!("{:>9}  (none) → {:.4}  (none) → {:.4}", c.candidate.candidate_id, e.performance, e.robustness),
            (None, _) => println!("{:>9}  not rebuilt: {}", c.candidate.candidate_id, c.missing.as_deref().unwrap_or("?")),
        }
    }
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| crate::report::suffixed(path, "-rejudged"));
    std::fs::create_dir_all(&out)?;
    let result = r.result()?;
    let files = furuta_graph::report::write_run_dir(&out, &result)?;
    println!(
        "hypervolume {:.4}; observations {}, front {}",
        result.front.hypervolume,
        files.observations_csv.display(),
        files.front_csv.display()
    );
    Ok(())
}
