//! Logs on `/rosout` (`rcl_interfaces/msg/Log`), so `ros2 topic echo /rosout` and rqt_console show
//! what our nodes log: a `tracing` layer that publishes each event of our own crates (INFO and up,
//! whatever `RUST_LOG` says for stderr) through the rosout writer of the node it names (a `node`
//! field), else of the first node of the process.
//!
//! Install [`layer`] next to the stderr layer; the DDS executor registers its nodes while it runs.

use std::cell::Cell;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use ros2_client::builtin_interfaces::Time;
use ros2_client::log::Log;
use ros2_client::ros2::LogLevel;
use ros2_client::rosout::{NodeLoggingHandle, RosoutRaw};
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::Context;

/// The rosout writers of the nodes running in this process, by node name, first registered first.
static NODES: Mutex<Vec<(String, NodeLoggingHandle)>> = Mutex::new(Vec::new());

/// This process's records, kept for a recorder in the same process: RustDDS does not hand a
/// participant's own rosout samples to its readers. Kept only while an executor asks
/// ([`Registration::keep_local`]) and drained by it ([`take_local`]); bounded all the same.
static LOCAL: Mutex<Vec<furuta_msgs::Log>> = Mutex::new(Vec::new());
static KEEP_LOCAL: AtomicBool = AtomicBool::new(false);
const MAX_LOCAL: usize = 10_000;

/// The records kept since the last call (see [`LOCAL`]).
pub(crate) fn take_local() -> Vec<furuta_msgs::Log> {
    LOCAL.lock().map(|mut l| std::mem::take(&mut *l)).unwrap_or_default()
}

thread_local! {
    /// Set while an event is being published, so the client library's own log of it is not sent again.
    static PUBLISHING: Cell<bool> = const { Cell::new(false) };
}

/// The layer to install (once per process), filtered to our crates' INFO, WARN and ERROR. The
/// filter is the layer's own: it neither hides events from the stderr layer nor enables the
/// libraries' debug and trace call sites (which stay free when stderr does not want them).
pub fn layer<S>() -> impl Layer<S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    RosoutLayer.with_filter(Targets::new().with_target("furuta", Level::INFO))
}

/// The stderr filter from `RUST_LOG`: comma-separated `target=level` directives and a bare default
/// level (`warn`, `furuta_dds=debug,info`), the directives ROS 2 users set; default warnings. (A
/// `tracing_subscriber::filter::Targets`, not `EnvFilter`: span and field filters are not taken,
/// and the regex DFA builder that `EnvFilter` brings is not built.) A value it cannot read is
/// named on stderr, then the default applies.
pub fn stderr_filter() -> Targets {
    let (filter, problem) = log_filter(std::env::var("RUST_LOG").ok().as_deref());
    if let Some(problem) = problem {
        eprintln!("warning: {problem}");
    }
    filter
}

/// The filter a `RUST_LOG` value gives, and what was wrong with it (the default then applies).
fn log_filter(value: Option<&str>) -> (Targets, Option<String>) {
    let default = Targets::new().with_default(Level::WARN);
    match value.map(str::trim) {
        Some(v) if !v.is_empty() => match v.parse() {
            Ok(filter) => (filter, None),
            Err(e) => (default, Some(format!("RUST_LOG={v:?} not read ({e}): logging warnings and errors"))),
        },
        _ => (default, None),
    }
}

/// Publishes our crates' events on `/rosout`; see the module docs.
#[derive(Debug, Clone, Copy)]
pub struct RosoutLayer;

/// The rosout severity of a `tracing` level (TRACE, which ROS 2 lacks, as DEBUG).
pub fn rosout_level(level: &Level) -> LogLevel {
    match *level {
        Level::ERROR => LogLevel::Error,
        Level::WARN => LogLevel::Warn,
        Level::INFO => LogLevel::Info,
        Level::DEBUG | Level::TRACE => LogLevel::Debug,
    }
}

/// The nodes an executor registered; they leave the log's routing when this drops (also on an
/// early error), so a later executor in the same process never logs through a closed node.
#[derive(Debug, Default)]
pub(crate) struct Registration(Vec<String>, bool);

impl Registration {
    /// Keep this process's records for a local recorder until the registration drops.
    pub(crate) fn keep_local(&mut self) {
        KEEP_LOCAL.store(true, Ordering::SeqCst);
        self.1 = true;
    }

    pub(crate) fn add(&mut self, node: &str, handle: NodeLoggingHandle) {
        if let Ok(mut nodes) = NODES.lock() {
            nodes.push((node.to_string(), handle));
            self.0.push(node.to_string());
        }
    }
}

impl Drop for Registration {
    fn drop(&mut self) {
        if self.1 {
            KEEP_LOCAL.store(false, Ordering::SeqCst);
            take_local();
        }
        if let Ok(mut nodes) = NODES.lock() {
            for node in &self.0 {
                if let Some(i) = nodes.iter().position(|(name, _)| name == node) {
                    nodes.remove(i);
                }
            }
        }
    }
}

/// The event's message and its other fields (`k=v`, as the stderr log shows them), and its `node`.
#[derive(Default)]
struct Fields {
    message: String,
    rest: String,
    node: Option<String>,
}

impl Visit for Fields {
    fn record_str(&mut self, field: &Field, value: &str) {
        match field.name() {
            "message" => self.message.push_str(value),
            "node" => self.node = Some(value.to_string()),
            name => {
                let _ = write!(self.rest, " {name}={value}");
            }
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        match field.name() {
            "message" => {
                let _ = write!(self.message, "{value:?}");
            }
            "node" => self.node = Some(format!("{value:?}").trim_matches('"').to_string()),
            name => {
                let _ = write!(self.rest, " {name}={value:?}");
            }
        }
    }
}

impl<S: Subscriber> Layer<S> for RosoutLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        if PUBLISHING.with(Cell::get) {
            return;
        }
        let Ok(nodes) = NODES.lock() else { return };
        if nodes.is_empty() {
            return;
        }
        let mut fields = Fields::default();
        event.record(&mut fields);
        let (name, handle) = fields.node.as_deref().and_then(|n| nodes.iter().find(|(name, _)| name == n)).unwrap_or(&nodes[0]);
        let stamp = Time::now();
        let Some(writer) = &*handle.rosout_writer() else { return };
        let log = Log {
            stamp,
            level: rosout_level(meta.level()) as u8,
            name: name.clone(),
            msg: format!("{}{}", fields.message, fields.rest),
            file: meta.file().unwrap_or("").to_string(),
            function: meta.target().to_string(),
            line: meta.line().unwrap_or(0),
        };
        if KEEP_LOCAL.load(Ordering::Relaxed)
            && let Ok(mut local) = LOCAL.lock()
            && local.len() < MAX_LOCAL
        {
            local.push(furuta_msgs::Log {
                stamp: furuta_msgs::Time::from_nanos(log.stamp.to_nanos().max(0) as u64),
                level: log.level,
                name: log.name.clone(),
                msg: log.msg.clone(),
                file: log.file.clone(),
                function: log.function.clone(),
                line: log.line,
            });
        }
        // Written directly (not through `rosout_raw`, which logs each record again to stderr).
        PUBLISHING.with(|p| p.set(true));
        let _ = writer.publish(log);
        PUBLISHING.with(|p| p.set(false));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// tracing's levels onto rcl_interfaces/msg/Log's (DEBUG 10, INFO 20, WARN 30, ERROR 40).
    #[test]
    fn levels_map_onto_the_ros_2_severities() {
        assert_eq!(rosout_level(&Level::ERROR) as u8, 40);
        assert_eq!(rosout_level(&Level::WARN) as u8, 30);
        assert_eq!(rosout_level(&Level::INFO) as u8, 20);
        assert_eq!(rosout_level(&Level::DEBUG) as u8, 10);
        assert_eq!(rosout_level(&Level::TRACE) as u8, 10);
    }

    /// RUST_LOG as users write it: a bare level, per-target levels with a default, nothing; and a
    /// value it cannot read named, with warnings kept.
    #[test]
    fn rust_log_sets_the_stderr_levels_and_a_bad_value_is_named() {
        let enabled = |value: Option<&str>, target: &str, level: Level| log_filter(value).0.would_enable(target, &level);
        assert!(enabled(None, "furuta_dds::executor", Level::WARN) && !enabled(None, "furuta_dds", Level::INFO));
        assert!(enabled(Some(" "), "rustdds", Level::WARN) && !enabled(Some(""), "rustdds", Level::INFO));
        assert!(enabled(Some("info"), "rustdds::discovery", Level::INFO) && !enabled(Some("info"), "rustdds", Level::DEBUG));
        let per_target = Some("furuta_dds=debug,error");
        assert!(enabled(per_target, "furuta_dds::executor", Level::DEBUG), "a target's directive covers its modules");
        assert!(!enabled(per_target, "furuta_graph", Level::WARN) && enabled(per_target, "furuta_graph", Level::ERROR));
        assert!(!enabled(Some("furuta_dds=debug"), "rustdds", Level::ERROR), "no default given: other targets are off");
        let (filter, problem) = log_filter(Some("furuta_dds=loud"));
        assert!(problem.as_deref().is_some_and(|p| p.contains("RUST_LOG=\"furuta_dds=loud\" not read")), "{problem:?}");
        assert!(filter.would_enable("x", &Level::WARN) && !filter.would_enable("x", &Level::INFO));
        assert_eq!(log_filter(Some("warn")).1, None);
    }
}
