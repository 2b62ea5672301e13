//! The recorder node: every topic of the graph into one rosbag2-style MCAP bag. Channels are made
//! on the first message of each topic, with the QoS the graph declared for it; times are the
//! graph's clock (sim time under lockstep, so a composed run records the same bytes every time).
//! The open chunk is flushed at the end of every episode and evaluation, so a crash loses at most
//! the episode in progress.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use furuta_msgs::{Message, definition};
use furuta_runtime::{ALL_TOPICS, Context, Interface, Node, NodeError, TopicSpec, topics};
use tracing::error;

use crate::{BagInfo, BagWriter, ChannelId, Durability, History, Qos, Reliability, WriterOptions};

/// The bag's QoS form of a graph QoS.
pub fn bag_qos(qos: &furuta_runtime::Qos) -> Qos {
    Qos {
        reliability: match qos.reliability {
            furuta_runtime::Reliability::Reliable => Reliability::Reliable,
            furuta_runtime::Reliability::BestEffort => Reliability::BestEffort,
        },
        durability: match qos.durability {
            furuta_runtime::Durability::Volatile => Durability::Volatile,
            furuta_runtime::Durability::TransientLocal => Durability::TransientLocal,
        },
        history: History::KeepLast(qos.depth as u32),
    }
}

pub struct RecorderNode {
    name: String,
    writer: Option<BagWriter>,
    channels: HashMap<String, ChannelId>,
    qos: HashMap<String, Qos>,
    written: u64,
    info: Option<BagInfo>,
    /// Topics not recorded (e.g. the 500 Hz streams of a simulated run).
    excluded: Vec<String>,
}

impl std::fmt::Debug for RecorderNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecorderNode").field("name", &self.name).field("written", &self.written).finish()
    }
}

impl RecorderNode {
    /// A bag `<dir>/<bag_name>_0.mcap` (+ metadata.yaml); `topics` gives the QoS of known topics
    /// (others are recorded as reliable, depth 10); `metadata` becomes MCAP Metadata records.
    pub fn create(
        name: &str,
        dir: &Path,
        bag_name: &str,
        options: WriterOptions,
        topics: &[TopicSpec],
        metadata: &[(String, BTreeMap<String, String>)],
    ) -> crate::Result<Self> {
        let mut writer = BagWriter::create(dir, bag_name, options)?;
        for (record, map) in metadata {
            writer.write_metadata(record, map)?;
        }
        let qos = topics.iter().map(|t| (t.name.clone(), bag_qos(&t.qos))).collect();
        Ok(Self {
            name: name.to_string(),
            writer: Some(writer),
            channels: HashMap::new(),
            qos,
            written: 0,
            info: None,
            excluded: Vec::new(),
        })
    }

    /// Leave these topics out of the bag.
    pub fn excluding(mut self, topics: &[&str]) -> Self {
        self.excluded = topics.iter().map(|t| t.to_string()).collect();
        self
    }

    /// Messages written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Close the bag (summary, footer, metadata.yaml); idempotent.
    pub fn finish(&mut self) -> crate::Result<Option<BagInfo>> {
        if let Some(writer) = self.writer.take() {
            self.info = Some(writer.finish()?);
        }
        Ok(self.info.clone())
    }

    fn record(&mut self, topic: &str, message: &Message, time_ns: u64) -> Result<(), String> {
        let Some(writer) = self.writer.as_mut() else { return Err("bag already closed".into()) };
        if self.excluded.iter().any(|t| t == topic) {
            return Ok(());
        }
        let channel = match self.channels.get(topic) {
            Some(&channel) => channel,
            None => {
                let type_name = message.type_name();
                let schema = definition::schema_text(type_name)?;
                let qos = self.qos.get(topic).copied().unwrap_or(Qos::reliable(10));
                let channel = writer.add_channel(topic, type_name, &schema, &qos).map_err(|e| e.to_string())?;
                self.channels.insert(topic.to_string(), channel);
                channel
            }
        };
        let bytes = message.to_cdr().map_err(|e| e.to_string())?;
        writer.write(channel, time_ns, time_ns, &bytes).map_err(|e| e.to_string())?;
        self.written += 1;
        if matches!(message, Message::EpisodeResult(_) | Message::Evaluation(_)) {
            writer.flush().map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

impl Node for RecorderNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface { publishes: vec![], subscribes: vec![TopicSpec::new(ALL_TOPICS, "*", topics::DEFAULT)] }
    }

    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.record(topic, message, ctx.now_ns()).map_err(|e| NodeError::new(&self.name, format!("{topic}: {e}")))
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        if let Err(e) = self.finish() {
            error!(node = %self.name, "cannot finish the bag: {e}");
        }
    }
}
