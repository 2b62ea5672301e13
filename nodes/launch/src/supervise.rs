//! Starting the node processes and watching them: output prefixed with the node's name,
//! SIGINT/SIGTERM forwarded, everything torn down when a node with `on_exit="shutdown"` ends (as
//! ROS 2's launch does: another node's end, even a failure, is reported and the rest go on), and an
//! exit code that says how it went.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

use crate::{LaunchError, LaunchPlan};

/// How long nodes get to finish after SIGINT before they are killed.
const GRACE: Duration = Duration::from_secs(5);

/// The running launch.
#[derive(Debug)]
pub struct Supervisor {
    children: Vec<(String, Child, bool)>,
    printers: Vec<std::thread::JoinHandle<()>>,
    /// Which children [`Supervisor::newly_ended`] has reported.
    reported: Vec<bool>,
}

fn prefix_lines(name: String, stream: impl Read + Send + 'static, to_stderr: bool) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if to_stderr {
                eprintln!("[{name}] {line}");
            } else {
                println!("[{name}] {line}");
            }
        }
    })
}

impl Supervisor {
    /// Start every node of `plan`; `resolve(exec)` gives the program for an `exec` attribute.
    pub fn start(plan: &LaunchPlan, resolve: impl Fn(&str) -> PathBuf) -> Result<Self, LaunchError> {
        let mut supervisor = Supervisor { children: Vec::new(), printers: Vec::new(), reported: Vec::new() };
        for node in &plan.nodes {
            let program = resolve(&node.exec);
            let spawned = Command::new(&program)
                .args(&node.args)
                .args(&node.ros_args)
                .envs(plan.env.iter().cloned())
                // A `furuta node` stops with SIGTERM if the launcher dies (`furuta_dds::launch`).
                .env("FURUTA_STOP_WITH_PARENT", "1")
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                // Its own process group: the launcher forwards signals to the whole group (the node
                // and anything it started), and a Ctrl-C on the terminal reaches only the launcher.
                .process_group(0)
                .spawn();
            let mut child = match spawned {
                Ok(child) => child,
                Err(source) => {
                    supervisor.stop_all();
                    return Err(LaunchError::Spawn { node: node.name.clone(), program: program.display().to_string(), source });
                }
            };
            if let Some(out) = child.stdout.take() {
                supervisor.printers.push(prefix_lines(node.name.clone(), out, false));
            }
            if let Some(err) = child.stderr.take() {
                supervisor.printers.push(prefix_lines(node.name.clone(), err, true));
            }
            supervisor.children.push((node.name.clone(), child, node.shutdown_on_exit));
            supervisor.reported.push(false);
        }
        Ok(supervisor)
    }

    /// The nodes that ended since the last call, however they ended, each once, as (name, how it
    /// ended), without waiting. A training needs every node to its end (even after a clean exit:
    /// an operator's Ctrl-C to the Qube bridge), except that with several rigs it goes on without
    /// a rig whose process ended.
    pub fn newly_ended(&mut self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for ((name, child, _), reported) in self.children.iter_mut().zip(&mut self.reported) {
            if !*reported && let Ok(Some(status)) = child.try_wait() {
                *reported = true;
                out.push((name.clone(), format!("{name} exited ({status})")));
            }
        }
        out
    }

    /// Stop every node (SIGINT, then SIGKILL after the grace period) and return the launch's exit
    /// code: 0 when every node ended cleanly.
    pub fn stop(mut self) -> i32 {
        self.stop_all();
        let code = self
            .children
            .iter_mut()
            .filter_map(|(_, child, _)| child.wait().ok())
            .find(|status| !status.success())
            .map_or(0, |status| status.code().unwrap_or(1));
        self.join_printers();
        code
    }

    /// SIGINT to every node still running, then SIGKILL after the grace period.
    fn stop_all(&mut self) {
        for (_, child, _) in &mut self.children {
            if child.try_wait().ok().flatten().is_none() {
                let _ = killpg(Pid::from_raw(child.id() as i32), Signal::SIGINT);
            }
        }
        let deadline = Instant::now() + GRACE;
        for (name, child, _) in &mut self.children {
            while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if child.try_wait().ok().flatten().is_none() {
                eprintln!("[launch] {name} did not stop within {GRACE:?}: killed");
                let _ = killpg(Pid::from_raw(child.id() as i32), Signal::SIGKILL);
                let _ = child.wait();
            }
        }
    }

    /// Wait until the launch is over (a signal, the end of an `on_exit="shutdown"` node, or of
    /// every node); returns the exit code of the launch: 0 when every node ended with 0 (or was
    /// stopped by a signal the launcher forwarded), else the first failure's.
    pub fn wait(mut self, interrupted: &AtomicBool) -> i32 {
        let mut code = 0;
        let mut running: Vec<bool> = vec![true; self.children.len()];
        loop {
            if interrupted.load(Ordering::Relaxed) {
                eprintln!("[launch] signal received: stopping all nodes");
                self.stop_all();
                break;
            }
            let mut end = false;
            for (i, (name, child, shutdown_on_exit)) in self.children.iter_mut().enumerate() {
                if !running[i] {
                    continue;
                }
                if let Ok(Some(status)) = child.try_wait() {
                    running[i] = false;
                    let failed = !status.success();
                    eprintln!("[launch] {name} exited with {status}");
                    if failed && code == 0 {
                        code = status.code().unwrap_or(1);
                    }
                    // The end of a node the launch depends on ends it all. Another node's end does
                    // not: a lab's second rig goes on without the first (the optimizer hands the
                    // lost rig's candidate on), as under ROS 2's launch.
                    end |= *shutdown_on_exit;
                }
            }
            if end || running.iter().all(|r| !r) {
                self.stop_all();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.join_printers();
        code
    }

    /// Print what the nodes said last; a stray grandchild holding a pipe must not hang the launch.
    fn join_printers(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(1);
        for printer in self.printers.drain(..) {
            while !printer.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if printer.is_finished() {
                let _ = printer.join();
            }
        }
    }
}

/// Start `plan` and supervise it until it ends; SIGINT/SIGTERM to the launcher stop every node.
pub fn supervise(plan: &LaunchPlan, resolve: impl Fn(&str) -> PathBuf) -> Result<i32, LaunchError> {
    let interrupted = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, interrupted.clone())?;
    }
    let supervisor = Supervisor::start(plan, resolve)?;
    Ok(supervisor.wait(&interrupted))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NodeProcess;

    fn plan(nodes: Vec<(&str, &str, bool)>) -> LaunchPlan {
        LaunchPlan {
            file: "t.launch.xml".into(),
            args: Default::default(),
            env: vec![("FURUTA_TEST_ENV".into(), "7".into())],
            nodes: nodes
                .into_iter()
                .map(|(name, script, shutdown)| NodeProcess {
                    name: name.into(),
                    pkg: "t".into(),
                    exec: "sh".into(),
                    args: vec!["-c".into(), script.into(), "sh".into()],
                    ros_args: vec![],
                    shutdown_on_exit: shutdown,
                })
                .collect(),
        }
    }

    /// A node script that stops cleanly (exit 0) on SIGINT once it says so: it touches `ready`
    /// after its trap is set, so no test signals a shell that has not installed it yet (the
    /// default SIGINT would end it with a signal, on a loaded machine).
    fn sleeper(ready: &std::path::Path) -> String {
        // The trap ends the background sleep too: a shell's background job ignores SIGINT (POSIX),
        // and would outlive the test.
        format!("trap 'kill $! 2>/dev/null; exit 0' INT; touch '{}'; sleep 600 & wait", ready.display())
    }

    /// A script line that waits for `ready` (no timing: it waits as long as the sleeper needs).
    fn after(ready: &std::path::Path) -> String {
        format!("while [ ! -e '{}' ]; do sleep 0.05; done", ready.display())
    }

    fn wait_ready(ready: &std::path::Path) {
        let t = Instant::now();
        while !ready.exists() {
            assert!(t.elapsed() < Duration::from_secs(120), "the node never set its trap");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    #[test]
    fn a_failing_shutdown_node_tears_the_rest_down_and_sets_the_code() {
        let dir = tempfile::tempdir().unwrap();
        let ready = dir.path().join("ready");
        let started = Instant::now();
        let failer = format!("{}; exit 3", after(&ready));
        let plan = plan(vec![("sleeper", &sleeper(&ready), false), ("failer", &failer, true)]);
        let code = Supervisor::start(&plan, |_| "sh".into()).unwrap().wait(&AtomicBool::new(false));
        assert_eq!(code, 3);
        // The sleeper sleeps 600 s: a stop within the 120 s guard can only be the teardown.
        assert!(started.elapsed() < Duration::from_secs(120), "the sleeper was not stopped");
    }

    /// A node without `on_exit="shutdown"` that fails leaves the others running (ROS 2's launch):
    /// the launch ends when a shutdown node does, with the failure's code.
    #[test]
    fn a_failing_node_without_shutdown_leaves_the_rest_running() {
        let dir = tempfile::tempdir().unwrap();
        let file = |name: &str| dir.path().join(name).display().to_string();
        let (ready, failer_pid, sleeper_pid, verdict) =
            (dir.path().join("ready"), file("failer.pid"), file("sleeper.pid"), file("verdict"));
        let sleeper = format!("echo $$ > '{sleeper_pid}'; {}", sleeper(&ready));
        let failer = format!("{}; echo $$ > '{failer_pid}.new'; mv '{failer_pid}.new' '{failer_pid}'; exit 3", after(&ready));
        // The finisher, a shutdown node, waits until the launcher has reaped the failer (its pid
        // is gone only then), gives a teardown time to act, and says whether the sleeper lives.
        let finisher = format!(
            "while [ ! -e '{failer_pid}' ]; do sleep 0.05; done; while kill -0 \"$(cat '{failer_pid}')\" 2>/dev/null; do sleep 0.05; done; \
             sleep 1; if kill -0 \"$(cat '{sleeper_pid}')\"; then echo alive > '{verdict}'; else echo stopped > '{verdict}'; fi"
        );
        let plan = plan(vec![("sleeper", &sleeper, false), ("failer", &failer, false), ("finisher", &finisher, true)]);
        let code = Supervisor::start(&plan, |_| "sh".into()).unwrap().wait(&AtomicBool::new(false));
        assert_eq!(std::fs::read_to_string(&verdict).unwrap().trim(), "alive", "the failer's end stopped the sleeper");
        assert_eq!(code, 3, "the failure's code");
    }

    #[test]
    fn all_clean_exits_give_zero_and_a_shutdown_node_ends_the_launch() {
        let plan1 = plan(vec![("a", "exit 0", false), ("b", "sleep 0.1", false)]);
        assert_eq!(Supervisor::start(&plan1, |_| "sh".into()).unwrap().wait(&AtomicBool::new(false)), 0);
        let dir = tempfile::tempdir().unwrap();
        let ready = dir.path().join("ready");
        let started = Instant::now();
        let plan2 = plan(vec![("server", &sleeper(&ready), false), ("client", &after(&ready), true)]);
        assert_eq!(Supervisor::start(&plan2, |_| "sh".into()).unwrap().wait(&AtomicBool::new(false)), 0);
        assert!(started.elapsed() < Duration::from_secs(120), "the server (600 s) was not stopped");
    }

    #[test]
    fn a_signal_is_forwarded() {
        let dir = tempfile::tempdir().unwrap();
        let ready = dir.path().join("ready");
        let plan = plan(vec![("a", &sleeper(&ready), false)]);
        let supervisor = Supervisor::start(&plan, |_| "sh".into()).unwrap();
        wait_ready(&ready);
        let flag = AtomicBool::new(true);
        let started = Instant::now();
        assert_eq!(supervisor.wait(&flag), 0);
        assert!(started.elapsed() < Duration::from_secs(120), "SIGINT was not forwarded (the node sleeps 600 s)");
    }

    #[test]
    fn the_environment_reaches_the_nodes_and_stop_ends_them() {
        let dir = tempfile::tempdir().unwrap();
        let ready = dir.path().join("ready");
        let script = format!("test \"$FURUTA_TEST_ENV\" = 7 || exit 9; {}", sleeper(&ready));
        let plan = plan(vec![("env", &script, false)]);
        let mut supervisor = Supervisor::start(&plan, |_| "sh".into()).unwrap();
        wait_ready(&ready); // past the test of the variable
        assert_eq!(supervisor.newly_ended(), [], "the variable was not set");
        // stop() ends the node either way: on SIGINT its trap exits 0; but a shell that inherited
        // SIGINT as ignored (a test command started in the background of a script, as `cmd &`
        // does) cannot trap it (POSIX), and is killed after the grace period (code 1). The furuta
        // nodes install their own handler, so they stop cleanly in both cases. Never 9.
        let code = supervisor.stop();
        assert!(code == 0 || code == 1, "{code}");
    }

    #[test]
    fn an_unknown_program_is_named() {
        let plan = plan(vec![("ghost", "", false)]);
        let err = Supervisor::start(&plan, |_| "/nonexistent/furuta".into()).unwrap_err().to_string();
        assert!(err.contains("cannot start node `ghost` (/nonexistent/furuta)"), "{err}");
    }
}
