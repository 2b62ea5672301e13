//! The recorder node: every topic of the graph into one rosbag2-style MCAP bag. Channels are made
//! on the first message of each topic, with the QoS the graph declared for it; times are the
//! graph's clock (sim time under lockstep, so a composed run records the same bytes every time).
//! The bag is written by a [`BackgroundWriter`] thread; the node asks it to close the open chunk
//! at the end of every episode and evaluation, so a crash loses at most the episode in progress and
//! the batches still queued to that thread (a few MiB).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use furuta_msgs::{Message, definition};
use furuta_runtime::{ALL_TOPICS, Context, Interface, Node, NodeError, Qos, TopicSpec, topics};
use tracing::error;

use crate::{BackgroundWriter, BagInfo, ChannelId, TopicFilter, WriterOptions};

pub struct RecorderNode {
    name: String,
    writer: Option<BackgroundWriter>,
    /// Each topic seen, with its channel (None: not selected). A short list searched in order
    /// beats hashing the topic name for every message of a 500 Hz stream.
    channels: Vec<(String, Option<ChannelId>)>,
    qos: HashMap<String, Qos>,
    filter: TopicFilter,
    written: u64,
    info: Option<BagInfo>,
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
        let mut writer = BackgroundWriter::create(dir, bag_name, options)?;
        for (record, map) in metadata {
            writer.write_metadata(record, map)?;
        }
        let qos = topics.iter().map(|t| (t.name.clone(), t.qos)).collect();
        Ok(Self {
            name: name.to_string(),
            writer: Some(writer),
            channels: Vec::new(),
            qos,
            filter: TopicFilter::all(),
            written: 0,
            info: None,
        })
    }

    /// Record only the topics the filter accepts.
    pub fn with_filter(mut self, filter: TopicFilter) -> Self {
        self.filter = filter;
        self
    }

    /// Leave these topics out of the bag (on top of the filter).
    pub fn excluding(mut self, topics: &[&str]) -> Self {
        self.filter.exclude_also(topics);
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
        let channel = match self.channels.iter().find(|(t, _)| t == topic) {
            Some(&(_, Some(channel))) => channel,
            Some((_, None)) => return Ok(()), // not selected
            None if !self.filter.accepts(topic) => {
                self.channels.push((topic.to_string(), None));
                return Ok(());
            }
            None => {
                let type_name = message.type_name();
                let schema = definition::schema_text(type_name)?;
                let qos = self.qos.get(topic).copied().unwrap_or(topics::DEFAULT);
                let channel = writer.add_channel(topic, type_name, &schema, &qos).map_err(|e| e.to_string())?;
                self.channels.push((topic.to_string(), Some(channel)));
                channel
            }
        };
        writer
            .write_with(channel, time_ns, time_ns, |out| message.append_cdr(out))
            .map_err(|e| e.to_string())?
            .map_err(|e| e.to_string())?;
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
