//! `furuta bench realtime`: a soak of the realtime loop at the protocol's real length — full 5 s
//! episodes of the LQR, one after another, on the realtime twin (with the automatic reset before
//! each, by default) or on a Qube (the real one, or the fake card), through the same nodes a
//! training runs. It prints what a lab needs to trust the loop: episodes, communication faults,
//! realtime faults (samples lost or too late), missed samples, the loop's period jitter and its
//! sample lateness, and the state → command latency. Prints figures; asserts nothing.
//!
//! `--loop local` (default) is the training's rig: plant (with the law in its loop thread) and
//! evaluator in this process. `--loop dds` closes the loop over DDS through a controller process,
//! as middleware experiments do.

use std::cell::RefCell;
use std::collections::HashMap;
use std::io::Write as _;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use furuta_dds::{DdsExecutor, DdsOptions};
use furuta_graph::{CandidateSource, Shared};
use furuta_launch::{LaunchPlan, NodeProcess, Supervisor};
use furuta_msgs::{DiagnosticArray, EpisodeResult, Message, QubeCommand, QubeState, RosMessage};
use furuta_runtime::ticker::percentile;
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};

use crate::common::{SimArgs, default_lqr, input_error};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Rig {
    /// The simulated plant (--plant) in real time, swung up before every episode as on the Qube.
    Reset,
    /// The simulated plant in real time, each episode started where its request says.
    Placed,
    /// A Qube through the HIL SDK (--hil-library, or the fake card's libhil.so).
    Qube,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LoopKind {
    /// The law in the plant's loop thread (the training's rig).
    Local,
    /// The law in a controller process over DDS.
    Dds,
}

#[derive(Debug, Args)]
pub struct BenchRealtimeArgs {
    /// Episodes (of the config's episode_duration, 5 s by default); faulted ones are re-run and
    /// counted on top.
    #[arg(long, default_value_t = 4)]
    episodes: u32,
    /// What the loop runs on.
    #[arg(long, value_enum, default_value = "reset")]
    rig: Rig,
    /// Where the law runs.
    #[arg(long = "loop", value_enum, default_value = "local")]
    inner_loop: LoopKind,
    /// With --rig qube: the HIL SDK's libhil.so (default: QUANSER_HIL_LIBRARY, else the SDK's
    /// install locations).
    #[arg(long, value_name = "PATH")]
    hil_library: Option<PathBuf>,
    /// DDS domain (loopback only).
    #[arg(long, default_value_t = 155)]
    domain: u16,
    #[command(flatten)]
    sim: SimArgs,
}

/// What the soak hears: every state, command, episode result and loop diagnostic.
#[derive(Default)]
struct Soak {
    states: HashMap<(u32, u32), i64>,
    last_state_ns: HashMap<u32, i64>,
    latencies_us: Vec<f64>,
    period_jitter_us: Vec<f64>,
    lateness_p50_us: Vec<f64>,
    lateness_p99_us: Vec<f64>,
    lateness_max_us: Vec<f64>,
    missed_samples: u64,
    comm_faults: u32,
    realtime_faults: u32,
    results: u32,
    faulted_results: u32,
    started: Option<Instant>,
    period_ns: f64,
}

impl Node for Soak {
    fn name(&self) -> &str {
        "soak"
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![],
            subscribes: vec![
                TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::COMMAND, QubeCommand::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::EPISODE_RESULT, EpisodeResult::TYPE_NAME, topics::EPISODE),
                TopicSpec::new(topics::DIAGNOSTICS, DiagnosticArray::TYPE_NAME, topics::DEFAULT),
            ],
        }
    }
    fn on_message(&mut self, _: &str, message: &Message, _: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::QubeState(s) => {
                self.started.get_or_insert_with(Instant::now);
                let ns = s.stamp.as_nanos();
                self.states.insert((s.episode_id, s.step), ns);
                // Period jitter: how far each sample's time is from one period after the previous one.
                if let Some(last) = self.last_state_ns.insert(s.episode_id, ns) {
                    self.period_jitter_us.push(((ns - last) as f64 - self.period_ns).abs() * 1e-3);
                }
                if s.status == QubeState::STATUS_COMM_FAULT {
                    self.comm_faults += 1;
                }
            }
            Message::QubeCommand(c) => {
                if let Some(sent) = self.states.remove(&(c.episode_id, c.step)) {
                    self.latencies_us.push((c.stamp.as_nanos() - sent) as f64 * 1e-3);
                }
            }
            Message::EpisodeResult(r) => {
                self.results += 1;
                self.faulted_results += u32::from(r.fault);
                self.states.retain(|(e, _), _| *e > r.episode_id);
                self.last_state_ns.remove(&r.episode_id);
                if self.results.is_multiple_of(25) {
                    let minutes = self.started.map_or(0.0, |t| t.elapsed().as_secs_f64() / 60.0);
                    eprintln!("  {} episodes, {} faulted ({minutes:.1} min)", self.results, self.faulted_results);
                    let _ = std::io::stderr().flush();
                }
            }
            Message::DiagnosticArray(d) => {
                for status in d.status.iter().filter(|s| s.name.ends_with(": episode")) {
                    let value = |key: &str| status.values.iter().find(|kv| kv.key == key).map(|kv| kv.value.as_str());
                    let number = |key: &str| value(key).and_then(|v| v.parse::<f64>().ok());
                    if let (Some(p50), Some(p99), Some(max)) =
                        (number("sample_lateness_p50_us"), number("sample_lateness_p99_us"), number("sample_lateness_max_us"))
                    {
                        self.lateness_p50_us.push(p50);
                        self.lateness_p99_us.push(p99);
                        self.lateness_max_us.push(max);
                    }
                    self.missed_samples += number("missed_samples").unwrap_or(0.0) as u64;
                    if status.level >= furuta_msgs::DiagnosticStatus::ERROR && status.message.contains("realtime fault") {
                        self.realtime_faults += 1;
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }
}

pub fn run(args: &BenchRealtimeArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = default_lqr(&configs)?;
    // The soak's protocol on top of the user's files: N performance episodes, no margin search.
    let dir = tempfile::tempdir()?;
    let protocol = dir.path().join("soak.yaml");
    std::fs::write(
        &protocol,
        format!(
            "evaluator:\n  ros__parameters:\n    performance_episodes: {}\n    robustness_kind: none\n    max_fault_retries: 1000\n    recheck: {{enabled: false}}\n",
            args.episodes
        ),
    )?;
    let mut ros_args: Vec<String> = vec!["--ros-args".into()];
    for file in args.sim.configs.iter().chain([&protocol]) {
        ros_args.extend(["--params-file".into(), file.display().to_string()]);
    }
    let mut plant =
        vec![format!("profile:={}", if args.rig == Rig::Qube { "qube" } else { args.sim.plant.as_str() }), "timing:=realtime".into()];
    if args.rig == Rig::Reset {
        plant.push("reset:=swing_up".into());
    }
    if let Some(lib) = &args.hil_library {
        plant.push(format!("hil_library:={}", lib.display()));
    }
    if let Some(seed) = args.sim.seed {
        plant.push(format!("evaluator:seed:={seed}"));
    }
    let options = |extra: &[String]| -> Vec<String> {
        let mut all = ros_args.clone();
        all.extend(extra.iter().flat_map(|p| ["-p".to_string(), p.clone()]));
        all
    };
    // Secured where the environment says so (ROS_SECURITY_*), as the nodes it starts are.
    let base = DdsOptions { security: furuta_dds::security::SecurityEnv::from_env(), ..DdsOptions::localhost(args.domain) };
    if args.inner_loop == LoopKind::Dds {
        base.security
            .refuse_two_loop_readers("--loop dds (the evaluator and the benchmark's tap)")
            .map_err(|e| input_error(e.to_string()))?;
    }
    let soak = Rc::new(RefCell::new(Soak { period_ns: 1e9 / configs.plant.sample_rate_hz, ..Soak::default() }));
    let source = Rc::new(RefCell::new(CandidateSource::new(&[gains], "bench")));
    let (spec, supervisor) = match args.inner_loop {
        LoopKind::Local => ("plant+evaluator", None),
        LoopKind::Dds => {
            // Plant and controller as node processes, the evaluator here.
            plant.push("loop:=dds".into());
            let exe = std::env::current_exe()?;
            let plan = LaunchPlan {
                file: "furuta bench realtime".into(),
                args: Default::default(),
                nodes: vec![
                    NodeProcess::furuta_node("plant", options(&plant)[1..].to_vec()),
                    NodeProcess::furuta_node("controller", ros_args[1..].to_vec()),
                ],
                env: vec![("ROS_DOMAIN_ID".into(), args.domain.to_string()), ("ROS_AUTOMATIC_DISCOVERY_RANGE".into(), "LOCALHOST".into())],
            };
            ("evaluator", Some(Supervisor::start(&plan, |_| exe.clone())?))
        }
    };
    let here = if spec == "evaluator" { options(&[]) } else { options(&plant) };
    let prepared = furuta_dds::launch::prepare(spec, &here, base).map_err(|e| anyhow::anyhow!(e.one_line()))?;
    let mut opts = prepared.options.clone();
    opts.ready_timeout = Duration::from_secs(30);
    opts.handle_signals = true;
    let mut exec = DdsExecutor::new(opts)?;
    for node in prepared.nodes {
        exec.add(node)?;
    }
    exec.add(Shared::boxed(&source))?;
    exec.add(Shared::boxed(&soak))?;
    eprintln!(
        "furuta bench realtime: {} episodes of {} s on the {:?} rig, loop {:?} (a line every 25 episodes)",
        args.episodes, configs.evaluator.episode_duration, args.rig, args.inner_loop
    );
    let started = Instant::now();
    let run = exec.run();
    if let Some(s) = supervisor {
        s.stop();
    }
    run?;
    let wall = started.elapsed().as_secs_f64();
    if let Some(reason) = furuta_qube::fatal_error() {
        anyhow::bail!("the bridge stopped the soak: {reason}");
    }

    let mut s = soak.borrow_mut();
    let pct = |v: &mut Vec<f64>| (percentile(v, 50.0), percentile(v, 99.0), percentile(v, 100.0));
    let (l50, l99, lmax) = pct(&mut s.latencies_us);
    let (j50, j99, jmax) = pct(&mut s.period_jitter_us);
    let samples = s.period_jitter_us.len();
    let lateness_known = !s.lateness_max_us.is_empty();
    let late50 = percentile(&mut s.lateness_p50_us, 50.0);
    let late99 = percentile(&mut s.lateness_p99_us, 100.0);
    let latemax = percentile(&mut s.lateness_max_us, 100.0);
    println!(
        "realtime loop, {:?} rig, loop {:?}: {} episodes in {:.1} min ({} faulted and re-run)",
        args.rig,
        args.inner_loop,
        s.results,
        wall / 60.0,
        s.faulted_results
    );
    // Both end an episode with STATUS_COMM_FAULT; the diagnostics say which.
    println!("  communication faults (stale commands): {}", s.comm_faults.saturating_sub(s.realtime_faults));
    println!("  realtime faults (samples lost or later than late_limit): {}", s.realtime_faults);
    println!("  missed samples (lost by the card's buffer): {}", s.missed_samples);
    println!("  period jitter over {samples} samples (|stamp_k - stamp_k-1 - Ts|): p50 {j50:.0} us, p99 {j99:.0} us, max {jmax:.0} us");
    if lateness_known {
        println!(
            "  sample lateness (handled after its time on the rig's clock): median episode p50 {late50:.0} us, worst episode p99 {late99:.0} us, max {latemax:.0} us"
        );
    } else {
        println!("  sample lateness: not measured by this plant (the loop over DDS ticks the simulated plant on its executor)");
    }
    println!("  state -> command latency over {} steps: p50 {l50:.0} us, p99 {l99:.0} us, max {lmax:.0} us", s.latencies_us.len());
    if let Some(e) = source.borrow().evaluations.first() {
        println!("  LQR performance: return {:.4} (normalised {:.4})", e.performance_raw, e.performance);
    }
    Ok(())
}
