//! `furuta bench bag`: the bag of a training measured — size per compression, the recorder's
//! rate on the training's own message stream, and a recorded training's time against an
//! unrecorded one (`--record none`). Prints its figures; asserts nothing.

use std::time::Instant;

use clap::Args;
use furuta_graph::train::BagOptions;
use furuta_graph::{Record, TrainMethod, TrainOptions, train};
use furuta_recorder::{BackgroundWriter, BagReader, BagWriter, Compression, WriterOptions, qos_from_yaml};

use crate::common::SimArgs;

#[derive(Debug, Args)]
pub struct BenchBagArgs {
    #[command(flatten)]
    sim: SimArgs,
    /// MOBO-GM iterations after the Sobol design of the measured training.
    #[arg(long, default_value_t = 20)]
    iterations: usize,
    /// Trainings per setting (the fastest is reported).
    #[arg(long, default_value_t = 2)]
    reps: u32,
    /// Messages of the training's stream replayed into the writer per compression.
    #[arg(long, default_value_t = 3_000_000)]
    messages: usize,
}

pub fn run(args: &BenchBagArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let tmp = tempfile::Builder::new().prefix("furuta-bench-bag-").tempdir()?;
    let options = |name: &str, record: Record, compression: Compression| TrainOptions {
        iterations: Some(args.iterations),
        seed: args.sim.seed,
        profile: args.sim.plant.as_str().to_string(),
        joint_state_every: 10,
        record,
        bag: BagOptions { writer: WriterOptions { compression, ..Default::default() }, ..Default::default() },
        ..TrainOptions::new(TrainMethod::MoboGm, tmp.path().join(name))
    };
    println!("training: 10 Sobol + {} MOBO-GM evaluations, fastest of {}", args.iterations, args.reps);
    let mut base = f64::INFINITY;
    let mut episodes = 0u32;
    for (k, (record, compression)) in [
        (Record::None, Compression::None),
        (Record::All, Compression::Zstd),
        (Record::All, Compression::Lz4),
        (Record::All, Compression::None),
    ]
    .into_iter()
    .enumerate()
    {
        let mut best = f64::INFINITY;
        let mut size = 0;
        let mut messages = 0;
        for rep in 0..args.reps {
            let name = format!("run{k}-{rep}");
            let started = Instant::now();
            let result = train(&configs, options(&name, record, compression))?;
            best = best.min(started.elapsed().as_secs_f64());
            episodes = result.checkpoint.observations.iter().map(|o| o.evaluation.episodes).sum();
            if let Some(bag) = &result.bag {
                size = bag.size_bytes;
                messages = bag.message_count;
            }
            if rep + 1 < args.reps || record == Record::None || compression != Compression::Zstd {
                std::fs::remove_dir_all(tmp.path().join(&name))?;
            }
        }
        if record == Record::None {
            base = best;
            println!("  --record none: {best:.2} s ({episodes} episodes)");
        } else {
            println!(
                "  --record all, {:>4}: {best:.2} s ({:+.1} % vs none), bag {:.1} MB, {messages} messages, {:.1} B/message, {:.1} KB/episode",
                name(compression),
                (best / base - 1.0) * 100.0,
                size as f64 / 1e6,
                size as f64 / messages.max(1) as f64,
                size as f64 / episodes.max(1) as f64 / 1e3,
            );
        }
    }

    // The recorder alone on the training's own stream (the zstd run's bag, kept above).
    let bag = tmp.path().join(format!("run1-{}", args.reps - 1)).join("bag");
    let reader = BagReader::open(&bag)?;
    let stream: Vec<furuta_recorder::Message> = reader.messages()?.take(args.messages).collect::<Result<_, _>>()?;
    let bytes: usize = stream.iter().map(|m| m.data.len()).sum();
    println!("recorder on the training's stream: {} messages, {:.1} B CDR payload each", stream.len(), bytes as f64 / stream.len() as f64);
    // (compression, level, message indexes): the default first, then what it was chosen against.
    let settings = [
        (Compression::Zstd, 1, true),
        (Compression::Zstd, 3, true),
        (Compression::Zstd, 1, false),
        (Compression::Lz4, 1, true),
        (Compression::None, 0, true),
    ];
    for (k, (compression, level, message_indexes)) in settings.into_iter().enumerate() {
        let opts = WriterOptions { compression, compression_level: level, message_indexes, ..Default::default() };
        // The default also through the recorder's own writer thread (what a recorded training uses).
        let threads: &[bool] = if k == 0 { &[false, true] } else { &[false] };
        for &background in threads {
            let dir = tmp.path().join("replay");
            let started = Instant::now();
            let size = replay(&stream, &dir, opts, background)?;
            let dt = started.elapsed().as_secs_f64();
            println!(
                "  {:>4} level {level}, message indexes {}{}: {:.2} M messages/s ({:.0} ns each), {:.1} B/message",
                name(compression),
                if message_indexes { "on " } else { "off" },
                if background { ", on the writer thread" } else { "" },
                stream.len() as f64 / dt / 1e6,
                dt / stream.len() as f64 * 1e9,
                size as f64 / stream.len() as f64
            );
            std::fs::remove_dir_all(&dir)?;
        }
    }
    Ok(())
}

/// Writes the stream into a new bag, by the calling thread or a writer thread; the bag's size.
fn replay(stream: &[furuta_recorder::Message], dir: &std::path::Path, opts: WriterOptions, background: bool) -> anyhow::Result<u64> {
    enum Writer {
        Direct(Box<BagWriter>),
        Background(BackgroundWriter),
    }
    let mut w = if background {
        Writer::Background(BackgroundWriter::create(dir, "bag", opts)?)
    } else {
        Writer::Direct(Box::new(BagWriter::create(dir, "bag", opts)?))
    };
    let mut ids = std::collections::HashMap::new();
    for m in stream {
        let c = &m.channel;
        let id = match ids.get(&c.topic) {
            Some(&id) => id,
            None => {
                let qos = qos_from_yaml(&c.offered_qos_profiles).unwrap_or(furuta_runtime::topics::DEFAULT);
                let id = match &mut w {
                    Writer::Direct(w) => w.add_channel(&c.topic, &c.type_name, &c.schema_text, &qos)?,
                    Writer::Background(w) => w.add_channel(&c.topic, &c.type_name, &c.schema_text, &qos)?,
                };
                ids.insert(c.topic.clone(), id);
                id
            }
        };
        match &mut w {
            Writer::Direct(w) => w.write(id, m.log_time, m.publish_time, &m.data)?,
            Writer::Background(w) => w.write(id, m.log_time, m.publish_time, &m.data)?,
        }
    }
    let info = match w {
        Writer::Direct(w) => w.finish()?,
        Writer::Background(w) => w.finish()?,
    };
    Ok(info.size_bytes)
}

fn name(c: Compression) -> &'static str {
    match c {
        Compression::None => "none",
        other => other.name(),
    }
}
