//! `furuta train`: a training run over the node graph, recorded to MCAP, with its report.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use furuta_dds::{DdsExecutor, DdsOptions, Ready};
use furuta_graph::report::write_run_dir;
use furuta_graph::train::Training;
use furuta_graph::{TrainMethod, TrainOptions};
use furuta_launch::{LaunchPlan, NodeProcess, Supervisor};
use furuta_runtime::{RunStats, topics};

use crate::common::{SimArgs, input_error};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// mobo-gm (performance + lower gain margin), mobo-dm (+ delay margin), mobo-ugm (+ upper gain
    /// margin), mobo-gm-dm (+ lower gain and delay margin: three objectives) or scalar-bo
    /// (performance only). Default mobo-gm; with --resume or --resume-from-bag, the run's own.
    #[arg(long)]
    method: Option<String>,
    /// Model-based iterations after the Sobol design; default: config/optimizer.yaml's.
    #[arg(long)]
    iterations: Option<usize>,
    /// Perturbation scenario of the plant during training.
    #[arg(long, default_value = "standard")]
    scenario: String,
    /// Run directory (created; must not hold a run unless --resume).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Continue the run in DIR from its checkpoint (no evaluation lost or repeated).
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// Publish /qube/joint_states and /tf for viewers every this many samples (0: never).
    #[arg(long, default_value_t = 10)]
    joint_states_every: u32,
    /// What the bag keeps: all (every topic), events (all but the 500 Hz streams /qube/state,
    /// /qube/command, /qube/joint_states, /tf and /clock, which a simulated run regenerates bit for
    /// bit from its seed and config) or none (no bag).
    #[arg(long, default_value = "all", value_parser = ["all", "events", "none"])]
    record: String,
    #[command(flatten)]
    bag: BagArgs,
    /// Start a new run (in --out) from the evaluations recorded in a training's bag: the optimiser's
    /// data is rebuilt from them and the run goes on to --iterations.
    #[arg(long, value_name = "BAG", conflicts_with = "resume")]
    resume_from_bag: Option<PathBuf>,
    #[command(flatten)]
    sim: SimArgs,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
    /// Run plant, controller and evaluator as separate processes over DDS (loopback unless
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET); the optimiser and the recorder run in this process.
    #[arg(long)]
    distributed: bool,
    /// With --distributed: the plant keeps its own 500 Hz clock instead of waiting for each
    /// command. The controller's law then runs in the plant's loop thread, and plant and evaluator
    /// share one process (the rig); the optimiser and the recorder hear it over DDS.
    #[arg(long, requires = "distributed")]
    realtime: bool,
    /// With --realtime or --plant qube: close the 500 Hz loop over DDS instead, through a
    /// controller process (middleware experiments: a stalled peer aborts episodes, which are
    /// re-run; README "Faults").
    #[arg(long)]
    dds_loop: bool,
    /// With --realtime: the simulated twin starts hanging and the bridge's automatic reset (drop,
    /// swing-up, balance, settle) brings it upright before every episode, as on the Qube.
    #[arg(long, requires = "realtime")]
    swing_up_reset: bool,
    /// With --realtime: run the simulated twin S ≥ 1 times faster than real (its 500 Hz loop at
    /// S × 500 Hz of wall time), to test and benchmark realtime scheduling in minutes. Rig time is
    /// counted in the twin's seconds. Refused for --plant qube.
    #[arg(long, value_name = "S", requires = "realtime", default_value_t = 1.0)]
    time_scale: f64,
    /// Evaluate on N rigs at once, each under its namespace /rig1 … /rigN (its own plant,
    /// controller and evaluator): the optimiser sends a free rig the next candidate while the
    /// others are still out (Kriging believer). Composed: N rigs in lockstep in this process,
    /// deterministic. With --distributed: one process (or three) per rig; a rig whose process ends
    /// hands its candidate to another. With --plant qube: rig K is the card with id K-1.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=16))]
    rigs: u32,
    /// With --distributed and several rigs: a rig that has a candidate and has neither requested
    /// nor finished an episode for this many seconds (wall time) is taken for stalled, and its
    /// candidate goes to another rig. The default is well past a reset's worst case (3 attempts of
    /// 40 s) plus an episode.
    #[arg(long, value_name = "SECONDS", default_value_t = 300.0)]
    rig_stall_timeout: f64,
    /// Serve the run live to Foxglove on this port (its WebSocket protocol, 127.0.0.1 only; `furuta
    /// node viewer -p address:=0.0.0.0` serves a lab network): every topic, CDR with ros2msg schemas.
    #[arg(long, value_name = "PORT")]
    viewer: Option<u16>,
    /// With --distributed (or --plant qube): the DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// With --plant qube: the HIL SDK's libhil.so (default: QUANSER_HIL_LIBRARY, else the SDK's
    /// install locations).
    #[arg(long, value_name = "PATH")]
    hil_library: Option<PathBuf>,
}

fn eta(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s >= 60 { format!("{}m{:02}s", s / 60, s % 60) } else { format!("{s}s") }
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    // Started by `furuta experiment`: stop when it dies (the checkpoint keeps every evaluation).
    furuta_dds::launch::stop_with_launcher();
    let recorded = match &args.resume_from_bag {
        Some(bag) => Some(furuta_graph::from_bag::RecordedRun::load(bag).map_err(|e| input_error(e.to_string()))?),
        None => None,
    };
    let method: TrainMethod = match (&args.method, &args.resume, &recorded) {
        (Some(m), _, _) => m.parse().map_err(input_error)?,
        (None, Some(dir), _) => {
            furuta_graph::train::run_method(dir).map_err(|e| input_error(format!("{} holds no run to resume: {e}", dir.display())))?
        }
        (None, None, Some(run)) => run.method,
        (None, None, None) => TrainMethod::MoboGm,
    };
    let (out, resume) = match (&args.out, &args.resume) {
        (_, Some(dir)) => (dir.clone(), true),
        (Some(dir), None) => (dir.clone(), false),
        (None, None) => (PathBuf::from("runs").join(format!("{}-seed{}", method.name(), args.sim.seed.unwrap_or(0))), false),
    };
    // A resumed run is configured as it began (its parameters.yaml), then by any --config given.
    let configs = if resume {
        let parameters = out.join(furuta_graph::train::PARAMETERS_FILE);
        if !parameters.is_file() {
            return Err(input_error(format!("{} holds no run to resume (no {})", out.display(), parameters.display())));
        }
        args.sim.configs_after(&[parameters])?
    } else if let Some(run) = &recorded {
        // The bag's configs, then any --config given.
        let tmp = tempfile_parameters(&run.configs, &run.optimizer)?;
        args.sim.configs_after(&[tmp.path().to_path_buf()])?
    } else {
        args.sim.configs()?
    };
    let from_checkpoint = match &recorded {
        Some(run) => Some(run.checkpoint().map_err(|e| input_error(e.to_string()))?),
        None => None,
    };
    let started = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let quiet = args.quiet;
    let progress = Box::new(move |p: &furuta_optimizer::node::Progress| {
        if quiet {
            return;
        }
        let elapsed = started.elapsed().as_secs_f64();
        let rate = elapsed / p.observed.max(1) as f64;
        let line = format!(
            "iteration {:>4}/{}  hypervolume {:.4}  fit {:>4.0} ms  acq {:>4.0} ms  elapsed {}  ETA {}",
            p.observed,
            p.budget,
            p.hypervolume,
            p.fit_s * 1e3,
            p.acq_s * 1e3,
            eta(elapsed),
            eta(rate * (p.budget - p.observed) as f64)
        );
        // A live line on a terminal; one line per 10 evaluations in logs and CI.
        if tty {
            eprint!("\r{line}");
            if p.observed == p.budget {
                eprintln!();
            }
        } else if p.observed.is_multiple_of(10) || p.observed == p.budget {
            eprintln!("{line}");
        }
        let _ = std::io::stderr().flush();
    });
    let qube = args.sim.plant == crate::common::Profile::Qube;
    if args.dds_loop && !(args.realtime || qube) {
        return Err(input_error("--dds-loop: needs --distributed --realtime or --plant qube (a lockstep loop is closed over DDS anyway)"));
    }
    if args.time_scale != 1.0 && (qube || args.dds_loop || !(args.time_scale.is_finite() && args.time_scale >= 1.0)) {
        return Err(input_error(format!(
            "--time-scale {}: a number ≥ 1, for the simulated twin with its local loop only (a Qube runs in real time, and a \
             loop over DDS keeps the network's real latency)",
            args.time_scale
        )));
    }
    if !(args.rig_stall_timeout.is_finite() && args.rig_stall_timeout > 0.0) {
        return Err(input_error(format!("--rig-stall-timeout {}: a number of seconds > 0", args.rig_stall_timeout)));
    }
    let mut metadata: std::collections::BTreeMap<String, String> =
        [("command_line".to_string(), std::env::args().collect::<Vec<_>>().join(" "))].into_iter().collect();
    if qube {
        // Trained on the hardware; the summary's scenario table runs on the simulated twin.
        let cards = if args.rigs > 1 { format!("cards 0–{} (/rig1 … /rig{})", args.rigs - 1, args.rigs) } else { "card 0".to_string() };
        metadata.insert("plant_hardware".into(), format!("qube_servo2_usb {cards} (Quanser HIL SDK)"));
    }
    let options = TrainOptions {
        method,
        iterations: args.iterations,
        seed: args.sim.seed,
        out: out.clone(),
        resume,
        profile: if qube { "twin".to_string() } else { args.sim.plant.as_str().to_string() },
        scenario: args.scenario.clone(),
        joint_state_every: args.joint_states_every,
        record: args.record.parse().map_err(input_error)?,
        bag: args.bag.options()?,
        from_checkpoint,
        progress: Some(progress),
        metadata,
        rigs: furuta_graph::train::numbered_rigs(args.rigs as usize),
    };
    let viewer = match args.viewer {
        Some(port) => {
            let cfg = furuta_viewer::ViewerConfig { port, ..Default::default() };
            let node = furuta_viewer::ViewerNode::start("viewer", &cfg, &rig_topics(args.rigs))
                .map_err(|e| if e.is_input() { input_error(e.to_string()) } else { anyhow::anyhow!(e) })?;
            eprintln!("viewer: Foxglove WebSocket on ws://{}", node.local_addr());
            Some(Box::new(node) as Box<dyn furuta_runtime::Node>)
        }
        None => None,
    };
    let result = if args.distributed || qube {
        train_distributed(&configs, options, args, viewer)?
    } else {
        furuta_graph::train::train_with(&configs, options, viewer.into_iter().collect())?
    };
    let files = write_run_dir(&out, &result)?;
    println!("{}", std::fs::read_to_string(&files.summary_md)?);
    println!("run directory: {}", out.display());
    Ok(())
}

/// Every topic of a training on `rigs` rigs (each rig's under its namespace).
fn rig_topics(rigs: u32) -> Vec<furuta_runtime::TopicSpec> {
    topics::graph_of_rigs(&furuta_graph::train::numbered_rigs(rigs as usize))
}

/// The node processes of a distributed training (per rig: plant, controller, evaluator, or the
/// realtime rig's one process), configured from the run's own parameters.yaml. A rig's processes
/// are named after its namespace (`/rig2/plant+evaluator`).
fn simulation_processes(training: &Training, args: &TrainArgs, domain: u16) -> LaunchPlan {
    let params = training.out().join(furuta_graph::train::PARAMETERS_FILE).display().to_string();
    let mut nodes = Vec::new();
    for (k, namespace) in training.rig_namespaces().iter().enumerate() {
        let node = |kind: &str, extra: Vec<String>| {
            let mut ros_args = vec!["--params-file".to_string(), params.clone()];
            if !namespace.is_empty() {
                ros_args.extend(["-r".to_string(), format!("__ns:={namespace}")]);
            }
            ros_args.extend(extra.into_iter().flat_map(|p| ["-p".to_string(), p]));
            let mut process = NodeProcess::furuta_node(kind, ros_args);
            process.name = format!("{namespace}{}{kind}", if namespace.is_empty() { "" } else { "/" });
            process
        };
        let mut plant = vec![format!("profile:={}", args.sim.plant.as_str()), format!("joint_state_every:={}", args.joint_states_every)];
        // The Qube is realtime by nature (its card's clock); the simulation when asked.
        if args.realtime || args.sim.plant == crate::common::Profile::Qube {
            plant.push("timing:=realtime".into());
        }
        if args.sim.plant == crate::common::Profile::Qube && args.rigs > 1 {
            plant.push(format!("card_id:={k}"));
        }
        if args.swing_up_reset {
            plant.push("reset:=swing_up".into());
        }
        if args.time_scale != 1.0 {
            plant.push(format!("time_scale:={}", args.time_scale));
        }
        let mut evaluator =
            vec![format!("scenario:={}", args.scenario), format!("evaluator:robustness_kind:={}", training.method().robustness().as_str())];
        let realtime = args.realtime || args.sim.plant == crate::common::Profile::Qube;
        if realtime && !args.dds_loop {
            // The rig: plant (with the law in its loop) and evaluator in one process, so the 500 Hz
            // loop and its judgement never cross a network hop. A recorder here hears every sample.
            plant.append(&mut evaluator);
            if args.record != "none" {
                plant.push("telemetry_listeners:=1".into());
            }
            nodes.push(node("plant+evaluator", plant));
        } else {
            if args.dds_loop {
                plant.push("loop:=dds".into());
            }
            nodes.extend([node("plant", plant), node("controller", vec![]), node("evaluator", evaluator)]);
        }
    }
    let mut env = vec![("ROS_DOMAIN_ID".into(), domain.to_string())];
    if let Some(lib) = &args.hil_library {
        env.push((furuta_qube_env().into(), lib.display().to_string()));
    }
    LaunchPlan { file: "furuta train --distributed".into(), args: Default::default(), nodes, env }
}

/// The environment variable the bridge reads the library's path from.
fn furuta_qube_env() -> &'static str {
    "QUANSER_HIL_LIBRARY"
}

/// Training with the simulation in three DDS processes and the optimiser and recorder here.
fn train_distributed(
    configs: &furuta_graph::Configs,
    options: TrainOptions,
    args: &TrainArgs,
    viewer: Option<Box<dyn furuta_runtime::Node>>,
) -> anyhow::Result<furuta_graph::TrainResult> {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    let mut dds = DdsOptions::from_env().map_err(|e| input_error(e.to_string()))?;
    if let Some(domain) = args.domain_id {
        dds.domain_id = domain;
    }
    dds.handle_signals = true;
    if viewer.is_some() {
        dds.security.refuse_two_loop_readers("--viewer beside the recorder").map_err(|e| input_error(e.to_string()))?;
    }
    let mut training = Training::prepare(configs, options)?;
    // The optimiser speaks first, and the recorder must hear each rig's loop from its first sample
    // (with no recorder here, nothing here reads the loop: waiting for its writers would never end).
    let recording = args.record != "none";
    dds.ready = training
        .rig_namespaces()
        .iter()
        .flat_map(|ns| {
            let t = |topic: &str| topics::in_namespace(ns, topic);
            let mut rules = vec![
                Ready::Subscribers { topic: t(topics::CANDIDATE), count: 1 },
                Ready::Publishers { topic: t(topics::EVALUATION), count: 1 },
            ];
            if recording {
                for stream in [topics::STATE, topics::COMMAND, topics::EPISODE_REQUEST] {
                    rules.push(Ready::Publishers { topic: t(stream), count: 1 });
                }
            }
            rules
        })
        .collect();
    dds.ready_timeout = std::time::Duration::from_secs(30);
    let topics = topics::graph_of_rigs(training.rig_namespaces());
    dds.wildcard_topics = Some(topics.clone());
    // Secured, this process is the enclave of what it runs (the rig watch is the optimizer's).
    let mut kinds = vec!["optimizer"];
    kinds.extend(recording.then_some("recorder"));
    kinds.extend(viewer.is_some().then_some("viewer"));
    dds.enclave = Some(furuta_dds::security::default_enclave("/", &kinds));
    let mut exec = DdsExecutor::new(dds.clone())?;
    exec.add(training.optimizer_node())?;
    if let Some(recorder) = training.recorder_node(&topics)? {
        exec.add(recorder)?;
    }
    if let Some(viewer) = viewer {
        exec.add(viewer)?;
    }
    let several = training.rig_namespaces().len() > 1;
    let (rig_watch, lost_rigs) = furuta_graph::rig_watch::RigWatch::new();
    if several {
        let timeout = std::time::Duration::from_secs_f64(args.rig_stall_timeout);
        exec.add(Box::new(rig_watch.watching(training.rig_namespaces(), timeout)))?;
    }

    let plan = simulation_processes(&training, args, dds.domain_id);
    // Secured, every process's enclave must be in the keystore (Enforce): one error naming the
    // first missing, before any process starts.
    let enclaves = plan.nodes.iter().map(|p| format!("/{}", p.name.trim_start_matches('/').replace('+', "_")));
    for enclave in dds.enclave.clone().into_iter().chain(enclaves) {
        dds.security.enclave_dir(&enclave).map_err(|e| input_error(e.to_string()))?;
    }
    let exe = std::env::current_exe()?;
    let mut supervisor = Supervisor::start(&plan, |_| exe.clone())?;
    // With one rig, a node process that ends, cleanly or not, stops the run (its evaluation cannot
    // finish), rather than a hang. With several, the rig it belongs to is reported lost and the
    // optimizer hands its candidate to another rig; the optimizer stops the run once none is left.
    let namespaces = training.rig_namespaces().to_vec();
    let stop = exec.stop_handle();
    let done = Arc::new(AtomicBool::new(false));
    let watcher = {
        let done = done.clone();
        std::thread::spawn(move || {
            let mut failure = None;
            while !done.load(Ordering::Relaxed) {
                for (name, how) in supervisor.newly_ended() {
                    let rig = namespaces.iter().find(|ns| !ns.is_empty() && name.starts_with(&format!("{ns}/")));
                    match rig {
                        Some(rig) if several => {
                            tracing::warn!("{how}: rig {rig} lost");
                            lost_rigs.report(furuta_msgs::rig_time::RigLost { rig: rig.clone(), reason: how });
                        }
                        _ if failure.is_none() => {
                            failure = Some(how);
                            stop.stop();
                        }
                        _ => {}
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            (supervisor.stop(), failure)
        })
    };
    let run = exec.run();
    done.store(true, Ordering::Relaxed);
    let (code, failure) = watcher.join().map_err(|_| anyhow::anyhow!("the process watcher panicked"))?;
    let stats = run?;
    if let Some(failure) = failure {
        anyhow::bail!(
            "a node process ended before the training: {failure}; the run can be continued with --resume {}",
            training.out().display()
        );
    }
    if code != 0 {
        tracing::warn!(code, "a node process did not stop cleanly");
    }
    let stats = RunStats {
        published: stats.published,
        delivered: stats.delivered,
        node_errors: stats.node_errors,
        dropped_undeclared: stats.dropped_undeclared,
    };
    Ok(training.finish(stats)?)
}

/// The recorder's options, as `ros2 bag record` has them.
#[derive(Debug, Args)]
pub struct BagArgs {
    /// Record only these topics (comma-separated names; with --regex: these and the matches).
    #[arg(long = "topics", value_delimiter = ',', value_name = "TOPIC,...")]
    topics: Vec<String>,
    /// Record the topics whose name matches this regular expression (anywhere in the name).
    #[arg(long, short = 'e', value_name = "REGEX")]
    regex: Option<String>,
    /// Leave these topics out (comma-separated names).
    #[arg(long, value_delimiter = ',', value_name = "TOPIC,...")]
    exclude: Vec<String>,
    /// Leave out the topics matching this regular expression.
    #[arg(long, short = 'x', value_name = "REGEX")]
    exclude_regex: Option<String>,
    /// Chunk compression of the bag: zstd (default), lz4 or none.
    #[arg(long, default_value = "zstd", value_parser = ["zstd", "lz4", "none"])]
    compression: String,
    /// Compression level (zstd 1–19, lz4 0–12; 0: the compressor's own default). Level 1 is the
    /// default: on a training's stream zstd 1 was both faster and smaller than zstd 3.
    #[arg(long, default_value_t = 1)]
    compression_level: u32,
    /// Leave out the MCAP message indexes (16 bytes a message, about half of a zstd bag): smaller,
    /// but rosbags and Foxglove's @mcap/core indexed reader then find no message (measured).
    #[arg(long)]
    no_message_indexes: bool,
    /// Start a new bag file (bag_1.mcap, bag_2.mcap, …) once the current one has this many bytes.
    #[arg(long, value_name = "BYTES", default_value_t = 0)]
    max_bag_size: u64,
    /// …or spans this many seconds of log time.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    max_bag_duration: f64,
}

impl BagArgs {
    fn options(&self) -> anyhow::Result<furuta_graph::train::BagOptions> {
        if !(self.max_bag_duration.is_finite() && self.max_bag_duration >= 0.0) {
            return Err(input_error(format!("--max-bag-duration {}: must be a number of seconds ≥ 0", self.max_bag_duration)));
        }
        let filter = furuta_recorder::TopicFilter::new(&self.topics, self.regex.as_deref(), &self.exclude, self.exclude_regex.as_deref())
            .map_err(|e| input_error(e.to_string()))?;
        let writer = furuta_recorder::WriterOptions {
            compression: self.compression.parse().map_err(input_error)?,
            compression_level: self.compression_level,
            message_indexes: !self.no_message_indexes,
            max_file_size: self.max_bag_size,
            max_file_duration_ns: (self.max_bag_duration * 1e9) as u64,
            ..Default::default()
        };
        Ok(furuta_graph::train::BagOptions { writer, filter })
    }
}

/// The bag's configs as a parameter file, so `--config` files apply on top of them as usual.
fn tempfile_parameters(
    configs: &furuta_graph::Configs,
    optimizer: &furuta_optimizer::OptimizerConfig,
) -> anyhow::Result<tempfile::NamedTempFile> {
    let mut file = tempfile::Builder::new().prefix("furuta-bag-parameters-").suffix(".yaml").tempfile()?;
    file.write_all(furuta_graph::train::parameters_yaml(configs, optimizer).as_bytes())?;
    file.flush()?;
    Ok(file)
}
