//! Shared by the integration tests: node processes, the fast config, small test nodes.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use furuta_graph::Configs;
use furuta_msgs::{Evaluation, Message, QubeState, RosMessage};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};

/// The LQR gains of the nominal model (u = θ·x).
pub const LQR: [f64; 4] = [0.3458, -19.6811, 0.7866, -1.2414];

/// Few, short episodes and a coarse gain grid: a whole evaluation in a few thousand steps.
pub const FAST_YAML: &str = "evaluator:
  ros__parameters:
    episode_duration: 2.0
    performance_episodes: 2
    runs_per_level: 1
    lower_gain_grid: {start: 0.1, stop: 1.0, step: 0.1}
    recheck: {enabled: false}
";

pub fn init_logs() {
    use tracing_subscriber::prelude::*;
    let _ = tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_test_writer().with_filter(furuta_dds::rosout::stderr_filter()))
        .try_init();
}

thread_local! {
    /// This test's scratch root (libtest runs each test on its own thread): removed with the thread,
    /// pass or fail, so the tests leave nothing in the temp directory.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

/// A scratch directory for one test.
pub fn scratch(test: &str) -> PathBuf {
    let dir = ROOT.with(|r| r.path().join(test));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The fast parameter file, written into `dir`.
pub fn fast_params(dir: &Path) -> PathBuf {
    let file = dir.join("fast.yaml");
    std::fs::write(&file, FAST_YAML).unwrap();
    file
}

pub fn fast_configs(file: &Path) -> Configs {
    Configs::load(&[file]).unwrap()
}

pub fn node_bin() -> &'static str {
    env!("CARGO_BIN_EXE_furuta-dds-node")
}

/// A node process on `domain`, loopback only; stderr goes to `<dir>/<name>.log`.
pub struct NodeProcess {
    pub child: Option<Child>,
    pub log: PathBuf,
}

impl NodeProcess {
    pub fn start(dir: &Path, spec: &str, args: &[&str], domain: u16) -> Self {
        Self::start_with_env(dir, spec, args, domain, &[])
    }

    /// [`Self::start`] with extra environment variables.
    pub fn start_with_env(dir: &Path, spec: &str, args: &[&str], domain: u16, env: &[(&str, &str)]) -> Self {
        let log = dir.join(format!("{}.log", spec.replace('+', "_")));
        let child = Command::new(node_bin())
            .arg(spec)
            .args(args)
            .envs(env.iter().copied())
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("start furuta-dds-node");
        Self { child: Some(child), log }
    }

    /// SIGTERM, then the exit status (killed after 10 s).
    pub fn terminate(&mut self) -> Option<ExitStatus> {
        let mut child = self.child.take()?;
        Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                return Some(status);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

pub use furuta_graph::Shared;

/// Records the states and evaluations it hears; stops the run after `stop_after` evaluations.
#[derive(Debug, Default)]
pub struct Tap {
    pub states: Vec<QubeState>,
    pub commands: Vec<furuta_msgs::QubeCommand>,
    pub evaluations: Vec<Evaluation>,
    pub stop_after: usize,
}

impl Node for Tap {
    fn name(&self) -> &str {
        "tap"
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![],
            subscribes: vec![
                TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::COMMAND, furuta_msgs::QubeCommand::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::EVALUATION, Evaluation::TYPE_NAME, topics::OPTIMIZATION),
            ],
        }
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::QubeState(s) => self.states.push(*s),
            Message::QubeCommand(c) => self.commands.push(*c),
            Message::Evaluation(e) => {
                self.evaluations.push(e.clone());
                if self.stop_after > 0 && self.evaluations.len() >= self.stop_after {
                    ctx.request_shutdown();
                }
            }
            _ => {}
        }
        Ok(())
    }
}
