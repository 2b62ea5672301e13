//! [`BagWriter`] on its own thread. The caller only appends each message to a batch; framing and
//! compression run on another core, so a recorded training is barely slower than an unrecorded
//! one. Order is kept (one queue for messages, channels, metadata and flushes), and the queue is
//! bounded, so a slow disk holds the caller back rather than dropping anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use furuta_runtime::Qos;

use crate::{BagError, BagInfo, BagWriter, ChannelId, Result, WriterOptions};

/// Hand a batch to the writer thread once it holds this many bytes of payload…
const BATCH_BYTES: usize = 256 << 10;
/// …or this many messages.
const BATCH_MESSAGES: usize = 8192;
/// Batches queued to the writer thread before the caller waits (a SIGKILL loses at most these,
/// about 2 MiB of messages, plus the open chunk).
const QUEUED_BATCHES: usize = 8;

#[derive(Debug, Default)]
struct Batch {
    payloads: Vec<u8>,
    /// (channel, log time, publish time, end of the payload in `payloads`)
    entries: Vec<(ChannelId, u64, u64, usize)>,
}

impl Batch {
    fn with_capacity() -> Self {
        Self { payloads: Vec::with_capacity(BATCH_BYTES + 4096), entries: Vec::with_capacity(BATCH_MESSAGES) }
    }
}

enum Command {
    Channel { topic: String, type_name: String, schema_text: String, qos: Qos, reply: SyncSender<Result<ChannelId>> },
    Messages(Batch),
    Metadata { name: String, map: BTreeMap<String, String> },
    Flush,
}

/// A [`BagWriter`] run by a thread of its own; same operations, same bag.
#[derive(Debug)]
pub struct BackgroundWriter {
    dir: PathBuf,
    queue: Option<SyncSender<Command>>,
    thread: Option<JoinHandle<Result<BagInfo>>>,
    batch: Batch,
}

impl BackgroundWriter {
    /// Creates the bag (as [`BagWriter::create`]) and starts its writer thread.
    pub fn create(dir: impl AsRef<Path>, bag_name: &str, options: WriterOptions) -> Result<Self> {
        let writer = BagWriter::create(dir.as_ref(), bag_name, options)?;
        let (queue, commands) = sync_channel(QUEUED_BATCHES);
        let thread = std::thread::Builder::new()
            .name("bag-writer".into())
            .spawn(move || write_all(writer, commands))
            .map_err(|e| BagError::Io { path: dir.as_ref().to_path_buf(), what: "start the bag writer thread", source: e })?;
        Ok(Self { dir: dir.as_ref().to_path_buf(), queue: Some(queue), thread: Some(thread), batch: Batch::with_capacity() })
    }

    /// Declares a topic (as [`BagWriter::add_channel`]); waits for the writer's answer.
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema_text: &str, qos: &Qos) -> Result<ChannelId> {
        self.send_batch()?;
        let (reply, answer) = sync_channel(1);
        self.send(Command::Channel {
            topic: topic.into(),
            type_name: type_name.into(),
            schema_text: schema_text.into(),
            qos: *qos,
            reply,
        })?;
        match answer.recv() {
            Ok(result) => result,
            Err(_) => Err(self.writer_error()),
        }
    }

    /// Records one message; `append` writes its CDR payload (encapsulation header first) onto the
    /// end of the vector it is given, so the payload is serialised straight into the batch.
    #[inline]
    pub fn write_with<E>(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        append: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<Result<(), E>> {
        let start = self.batch.payloads.len();
        if let Err(e) = append(&mut self.batch.payloads) {
            self.batch.payloads.truncate(start);
            return Ok(Err(e));
        }
        self.batch.entries.push((channel, log_time_ns, publish_time_ns, self.batch.payloads.len()));
        if self.batch.payloads.len() >= BATCH_BYTES || self.batch.entries.len() >= BATCH_MESSAGES {
            self.send_batch()?;
        }
        Ok(Ok(()))
    }

    /// Records one CDR payload (as [`BagWriter::write`]).
    pub fn write(&mut self, channel: ChannelId, log_time_ns: u64, publish_time_ns: u64, cdr: &[u8]) -> Result<()> {
        self.write_with(channel, log_time_ns, publish_time_ns, |out| {
            out.extend_from_slice(cdr);
            Ok::<(), std::convert::Infallible>(())
        })
        .map(|r| r.unwrap_or_else(|never| match never {}))
    }

    /// A metadata record (as [`BagWriter::write_metadata`]), after every message before it.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        self.send_batch()?;
        self.send(Command::Metadata { name: name.into(), map: map.clone() })
    }

    /// Closes the open chunk once the messages before it are written (does not wait for that).
    pub fn flush(&mut self) -> Result<()> {
        self.send_batch()?;
        self.send(Command::Flush)
    }

    /// Writes what is queued, closes the bag (as [`BagWriter::finish`]) and stops the thread.
    pub fn finish(mut self) -> Result<BagInfo> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagInfo> {
        let sent = self.send_batch();
        self.queue = None; // the thread finishes the bag when the queue closes
        let joined = self.join();
        sent.and(joined)
    }

    fn join(&mut self) -> Result<BagInfo> {
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(BagError::WriterStopped { dir: self.dir.clone(), reason: "the writer thread panicked".into() }),
            None => Err(BagError::WriterStopped { dir: self.dir.clone(), reason: "already finished".into() }),
        }
    }

    fn send_batch(&mut self) -> Result<()> {
        if self.batch.entries.is_empty() {
            return Ok(());
        }
        let batch = std::mem::replace(&mut self.batch, Batch::with_capacity());
        self.send(Command::Messages(batch))
    }

    fn send(&mut self, command: Command) -> Result<()> {
        let Some(queue) = &self.queue else {
            return Err(BagError::WriterStopped { dir: self.dir.clone(), reason: "already finished".into() });
        };
        if queue.send(command).is_ok() {
            return Ok(());
        }
        Err(self.writer_error())
    }

    /// The writer thread stopped early: its error.
    fn writer_error(&mut self) -> BagError {
        self.queue = None;
        match self.join() {
            Err(e) => e,
            Ok(_) => BagError::WriterStopped { dir: self.dir.clone(), reason: "the writer thread ended early".into() },
        }
    }
}

impl Drop for BackgroundWriter {
    fn drop(&mut self) {
        if self.thread.is_some()
            && let Err(e) = self.finish_inner()
        {
            tracing::error!(dir = %self.dir.display(), "bag dropped without finish() and finishing failed: {e}");
        }
    }
}

/// The writer thread: every command in order, then the bag closed when the queue closes. On an
/// error it stops reading (so the caller's next send fails and fetches the error) but still closes
/// the bag, so what was written stays readable.
fn write_all(mut writer: BagWriter, commands: Receiver<Command>) -> Result<BagInfo> {
    let mut failed = None;
    for command in commands.iter() {
        let result = match command {
            Command::Channel { topic, type_name, schema_text, qos, reply } => {
                let result = writer.add_channel(&topic, &type_name, &schema_text, &qos);
                let ok = result.is_ok();
                let _ = reply.send(result);
                // A refused channel is the caller's error, answered; the bag goes on.
                if !ok {
                    continue;
                }
                Ok(())
            }
            Command::Messages(batch) => {
                let mut start = 0;
                let mut result = Ok(());
                for &(channel, log, publish, end) in &batch.entries {
                    result = writer.write(channel, log, publish, &batch.payloads[start..end]);
                    if result.is_err() {
                        break;
                    }
                    start = end;
                }
                result
            }
            Command::Metadata { name, map } => writer.write_metadata(&name, &map),
            Command::Flush => writer.flush(),
        };
        if let Err(e) = result {
            failed = Some(e);
            break;
        }
    }
    drop(commands);
    let finished = writer.finish();
    match failed {
        Some(e) => Err(e),
        None => finished,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BagReader, Compression};

    fn qos() -> Qos {
        furuta_runtime::topics::DEFAULT
    }

    /// What the background writer records equals, message for message, what went in — across
    /// batches, flushes and a metadata record in the middle.
    #[test]
    fn every_message_in_order_across_batches() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bag");
        let mut w = BackgroundWriter::create(&dir, "bag", WriterOptions { compression: Compression::Zstd, ..Default::default() }).unwrap();
        let a = w.add_channel("/a", "std_msgs/msg/String", "string data\n", &qos()).unwrap();
        let b = w.add_channel("/b", "std_msgs/msg/String", "string data\n", &qos()).unwrap();
        let n = 3 * BATCH_MESSAGES as u64 + 17;
        for i in 0..n {
            let payload = [0u8, 1, 0, 0, (i % 251) as u8, (i >> 8) as u8];
            w.write(if i.is_multiple_of(3) { a } else { b }, 1_000 + i, 1_000 + i, &payload).unwrap();
            if i == 5000 {
                w.flush().unwrap();
                w.write_metadata("run", &BTreeMap::from([("seed".into(), "7".into())])).unwrap();
            }
        }
        let info = w.finish().unwrap();
        assert_eq!(info.message_count, n);
        let reader = BagReader::open(&dir).unwrap();
        assert_eq!(reader.metadata_record("run").unwrap().unwrap()["seed"], "7");
        for (i, m) in reader.messages().unwrap().enumerate() {
            let m = m.unwrap();
            let i = i as u64;
            assert_eq!(m.log_time, 1_000 + i);
            assert_eq!(m.channel.topic, if i.is_multiple_of(3) { "/a" } else { "/b" });
            assert_eq!(m.data, vec![0u8, 1, 0, 0, (i % 251) as u8, (i >> 8) as u8]);
        }
    }

    /// A refused channel (a topic declared twice) is answered with the writer's error; the bag goes on.
    #[test]
    fn a_refused_channel_is_answered_and_the_bag_goes_on() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bag");
        let mut w = BackgroundWriter::create(&dir, "bag", WriterOptions::default()).unwrap();
        let a = w.add_channel("/a", "std_msgs/msg/String", "string data\n", &qos()).unwrap();
        let err = w.add_channel("/a", "std_msgs/msg/String", "string data\n", &qos()).unwrap_err();
        assert!(matches!(err, BagError::DuplicateTopic { .. }), "{err}");
        w.write(a, 1, 1, &[0, 1, 0, 0, 9]).unwrap();
        assert_eq!(w.finish().unwrap().message_count, 1);
    }

    /// A write the thread fails on (an unknown channel id) comes back to the caller naming the
    /// problem, and the messages before it are still in the closed bag.
    #[test]
    fn a_failed_write_reaches_the_caller_and_keeps_what_came_before() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bag");
        let mut w = BackgroundWriter::create(&dir, "bag", WriterOptions::default()).unwrap();
        let a = w.add_channel("/a", "std_msgs/msg/String", "string data\n", &qos()).unwrap();
        w.write(a, 1, 1, &[0, 1, 0, 0, 9]).unwrap();
        w.write(ChannelId(42), 2, 2, &[0, 1, 0, 0, 9]).unwrap(); // queued, fails on the thread
        let err = w.finish().unwrap_err();
        assert!(matches!(err, BagError::UnknownChannel { id: 42 }), "{err}");
        let reader = BagReader::open(&dir).unwrap();
        assert_eq!(reader.messages().unwrap().count(), 1);
    }
}
