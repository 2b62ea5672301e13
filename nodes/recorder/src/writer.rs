//! Writing a bag: [`BagWriter`] (a rosbag2 bag directory, split into `<bag>_0.mcap`, `<bag>_1.mcap`,
//! … when asked) over the `mcap` crate's [`mcap::Writer`], one per file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use furuta_runtime::Qos;
use mcap::records::{MessageHeader, Metadata};

use crate::error::{BagError, Result, io, mcap_err};
use crate::yaml::{BagMetadata, FileEntry, TopicEntry, qos_to_yaml};
use crate::{BagInfo, TopicInfo};

/// The MCAP Header's library field.
pub const LIBRARY: &str = concat!("furuta-recorder ", env!("CARGO_PKG_VERSION"));

/// Chunk compression. zstd by default: measured on a training's stream it gives the smallest
/// bags at the recorder's required rate, and every reader we test decodes it (README, "Bags").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    #[default]
    Zstd,
    Lz4,
    None,
}

impl Compression {
    pub fn name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "",
        }
    }

    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        }
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "zstd" => Ok(Self::Zstd),
            "lz4" => Ok(Self::Lz4),
            "none" => Ok(Self::None),
            other => Err(format!("unknown compression `{other}`; known: zstd, lz4, none")),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    pub compression: Compression,
    /// Compressor level (0: the library's default; zstd 1 … 19, lz4 0 … 12).
    pub compression_level: u32,
    /// Close a chunk once its uncompressed records reach this many bytes.
    pub chunk_size: u64,
    /// …or once it spans this much log time, so a crash loses at most this much of the run.
    pub max_chunk_duration_ns: u64,
    /// Write a Message Index record per channel after each chunk: 16 bytes a message, more than a
    /// zstd chunk's own bytes a message here, and optional in MCAP, but rosbags and @mcap/core's
    /// indexed reader (Foxglove's) read no message from a bag without them (measured), so on by default.
    pub message_indexes: bool,
    /// Start a new file (`<bag>_N+1.mcap`) once the current one has this many bytes (0: never).
    pub max_file_size: u64,
    /// …or spans this much log time (0: never).
    pub max_file_duration_ns: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            // Measured on a training's stream: zstd 1 faster and no larger than zstd 3.
            compression_level: 1,
            chunk_size: 1 << 20,
            max_chunk_duration_ns: 1_000_000_000,
            message_indexes: true,
            max_file_size: 0,
            max_file_duration_ns: 0,
        }
    }
}

/// A channel's id in the bag, as returned by [`BagWriter::add_channel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(pub u16);

/// The file under the mcap writer, counting its position so the writer can split by size.
#[derive(Debug)]
struct Sink {
    w: BufWriter<File>,
    pos: Arc<AtomicU64>,
}

impl Write for Sink {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let n = self.w.write(b)?;
        self.pos.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

impl Seek for Sink {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let p = self.w.seek(to)?;
        self.pos.store(p, Ordering::Relaxed);
        Ok(p)
    }
}

/// A topic declared on the bag.
#[derive(Debug)]
struct Decl {
    topic: String,
    type_name: String,
    schema_text: String,
    qos_yaml: String,
    count: u64,
    next_seq: u32,
}

/// One MCAP file of the bag being written.
struct FileWriter {
    path: PathBuf,
    w: mcap::Writer<Sink>,
    pos: Arc<AtomicU64>,
    /// Declared channel index → this file's channel id (added on its first message in the file).
    channel_ids: Vec<Option<u16>>,
    schema_ids: HashMap<String, u16>,
    counts: Vec<u64>,
    start: u64,
    end: u64,
    messages: u64,
    /// Log time of the open chunk's first message.
    chunk_start: Option<u64>,
}

impl std::fmt::Debug for FileWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FileWriter").field("path", &self.path).field("messages", &self.messages).finish()
    }
}

/// The mcap writer's options for our bags: rosbag2's profile, CRCs on, zstd single-threaded (the
/// recorder shares the machine with the 500 Hz loop).
pub(crate) fn mcap_options(opts: &WriterOptions) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile("ros2")
        .library(LIBRARY)
        .compression(opts.compression.mcap())
        .compression_level(opts.compression_level)
        .compression_threads(0)
        .chunk_size(Some(opts.chunk_size))
        .emit_message_indexes(opts.message_indexes)
}

impl FileWriter {
    fn create(path: &Path, opts: &WriterOptions) -> Result<Self> {
        let file = File::options().write(true).create_new(true).open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                BagError::AlreadyExists { path: path.to_path_buf() }
            } else {
                BagError::Io { path: path.to_path_buf(), what: "create", source: e }
            }
        })?;
        let pos = Arc::new(AtomicU64::new(0));
        let sink = Sink { w: BufWriter::with_capacity(256 << 10, file), pos: pos.clone() };
        let mut w = mcap_options(opts).create(sink).map_err(mcap_err(path))?;
        // The header reaches the OS at once, so even a recorder killed at once leaves an MCAP file.
        w.flush().map_err(mcap_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            w,
            pos,
            channel_ids: Vec::new(),
            schema_ids: HashMap::new(),
            counts: Vec::new(),
            start: u64::MAX,
            end: 0,
            messages: 0,
            chunk_start: None,
        })
    }

    fn channel(&mut self, index: usize, decl: &Decl) -> Result<u16> {
        if index >= self.channel_ids.len() {
            self.channel_ids.resize(index + 1, None);
            self.counts.resize(index + 1, 0);
        }
        if let Some(id) = self.channel_ids[index] {
            return Ok(id);
        }
        let schema_id = match self.schema_ids.get(&decl.type_name) {
            Some(&id) => id,
            None => {
                let id = self.w.add_schema(&decl.type_name, "ros2msg", decl.schema_text.as_bytes()).map_err(mcap_err(&self.path))?;
                self.schema_ids.insert(decl.type_name.clone(), id);
                id
            }
        };
        let metadata =
            BTreeMap::from([("offered_qos_profiles".to_string(), decl.qos_yaml.clone()), ("topic_type_hash".to_string(), String::new())]);
        let id = self.w.add_channel(schema_id, &decl.topic, "cdr", &metadata).map_err(mcap_err(&self.path))?;
        self.channel_ids[index] = Some(id);
        Ok(id)
    }

    fn entry(&self) -> FileEntry {
        let (start, end) = if self.messages == 0 { (0, 0) } else { (self.start, self.end) };
        FileEntry {
            name: self.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
            starting_time_ns: start,
            duration_ns: end - start,
            message_count: self.messages,
        }
    }
}

/// Records one run into a rosbag2 bag directory: `<dir>/<bag_name>_0.mcap` (then `_1`, `_2` … when
/// splitting by size or duration) and, on [`finish`](Self::finish), `<dir>/metadata.yaml` naming
/// every file. The run's metadata records ([`write_metadata`](Self::write_metadata)) are repeated in
/// every file, so each file stands alone.
///
/// Crash safety: every closed chunk is written to the OS at once; chunks close after `chunk_size`
/// bytes or `max_chunk_duration_ns` of log time, so a SIGKILL loses at most the open chunk, and
/// [`crate::recover`] turns the rest into a valid bag. Call [`flush`](Self::flush) when messages
/// pause (e.g. between episodes): the time bound only acts when a message arrives.
#[derive(Debug)]
pub struct BagWriter {
    dir: PathBuf,
    bag_name: String,
    opts: WriterOptions,
    file: Option<FileWriter>,
    done_files: Vec<FileEntry>,
    decls: Vec<Decl>,
    topics: HashMap<String, u16>,
    metadata: Vec<Metadata>,
    done: bool,
}

impl BagWriter {
    /// Creates `dir` if needed and `<dir>/<bag_name>_0.mcap`; fails if that file exists.
    pub fn create(dir: impl AsRef<Path>, bag_name: &str, options: WriterOptions) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(io(&dir, "create bag directory"))?;
        let file = FileWriter::create(&dir.join(format!("{bag_name}_0.mcap")), &options)?;
        Ok(Self {
            dir,
            bag_name: bag_name.to_string(),
            opts: options,
            file: Some(file),
            done_files: Vec::new(),
            decls: Vec::new(),
            topics: HashMap::new(),
            metadata: Vec::new(),
            done: false,
        })
    }

    /// The MCAP file being written.
    pub fn mcap_path(&self) -> &Path {
        &self.file.as_ref().expect("open until finish").path
    }

    /// The bag directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Declares a topic. `type_name` is `pkg/msg/Type`, `schema_text` its `.msg` text with nested
    /// definitions appended rosbag2-style; one schema per type, shared by its topics.
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema_text: &str, qos: &Qos) -> Result<ChannelId> {
        if let Some(&id) = self.topics.get(topic) {
            return Err(BagError::DuplicateTopic { topic: topic.to_string(), id });
        }
        if let Some(d) = self.decls.iter().find(|d| d.type_name == type_name)
            && d.schema_text != schema_text
        {
            return Err(BagError::SchemaMismatch { type_name: type_name.to_string() });
        }
        let id = u16::try_from(self.decls.len()).map_err(|_| BagError::TooManyChannels)?;
        self.decls.push(Decl {
            topic: topic.to_string(),
            type_name: type_name.to_string(),
            schema_text: schema_text.to_string(),
            qos_yaml: qos_to_yaml(qos),
            count: 0,
            next_seq: 1,
        });
        self.topics.insert(topic.to_string(), id);
        Ok(ChannelId(id))
    }

    /// Records one CDR message (with its 4-byte encapsulation header). `log_time_ns` is when the
    /// recorder received it, `publish_time_ns` when it was sent (rosbag2's recv/send stamps).
    /// Messages of a channel are numbered 1, 2, 3 … (rosbag2 writes 0 on all).
    #[inline]
    pub fn write(&mut self, channel: ChannelId, log_time_ns: u64, publish_time_ns: u64, cdr: &[u8]) -> Result<()> {
        let index = channel.0 as usize;
        if index >= self.decls.len() {
            return Err(BagError::UnknownChannel { id: channel.0 });
        }
        self.split_if_due(log_time_ns)?;
        let file = self.file.as_mut().expect("open until finish");
        if let Some(first) = file.chunk_start {
            if log_time_ns.saturating_sub(first) >= self.opts.max_chunk_duration_ns {
                file.w.flush().map_err(mcap_err(&file.path))?;
                file.chunk_start = Some(log_time_ns);
            }
        } else {
            file.chunk_start = Some(log_time_ns);
        }
        let decl = &mut self.decls[index];
        let channel_id = file.channel(index, decl)?;
        let header = MessageHeader { channel_id, sequence: decl.next_seq, log_time: log_time_ns, publish_time: publish_time_ns };
        file.w.write_to_known_channel(&header, cdr).map_err(mcap_err(&file.path))?;
        decl.next_seq = decl.next_seq.wrapping_add(1);
        decl.count += 1;
        file.counts[index] += 1;
        file.messages += 1;
        file.start = file.start.min(log_time_ns);
        file.end = file.end.max(log_time_ns);
        Ok(())
    }

    fn split_if_due(&mut self, log_time_ns: u64) -> Result<()> {
        let file = self.file.as_ref().expect("open until finish");
        if file.messages == 0 {
            return Ok(());
        }
        let by_size = self.opts.max_file_size > 0 && file.pos.load(Ordering::Relaxed) >= self.opts.max_file_size;
        let by_time = self.opts.max_file_duration_ns > 0 && log_time_ns.saturating_sub(file.start) >= self.opts.max_file_duration_ns;
        if !(by_size || by_time) {
            return Ok(());
        }
        let n = self.done_files.len() + 1;
        let next = FileWriter::create(&self.dir.join(format!("{}_{n}.mcap", self.bag_name)), &self.opts)?;
        let old = self.file.replace(next).expect("open until finish");
        self.finish_file(old)?;
        let records = self.metadata.clone();
        let file = self.file.as_mut().expect("just opened");
        for m in &records {
            file.w.write_metadata(m).map_err(mcap_err(&file.path))?;
        }
        file.w.flush().map_err(mcap_err(&file.path))?;
        Ok(())
    }

    /// An MCAP Metadata record (the run's config, seed, versions …), written and flushed at once,
    /// and repeated at the start of every later file of the bag.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        let m = Metadata { name: name.to_string(), metadata: map.clone() };
        let file = self.file.as_mut().expect("open until finish");
        file.w.write_metadata(&m).map_err(mcap_err(&file.path))?;
        file.w.flush().map_err(mcap_err(&file.path))?;
        self.metadata.push(m);
        Ok(())
    }

    /// Closes the open chunk and hands it to the OS.
    pub fn flush(&mut self) -> Result<()> {
        let file = self.file.as_mut().expect("open until finish");
        file.chunk_start = None;
        file.w.flush().map_err(mcap_err(&file.path))
    }

    /// rosbag2's `serialized_metadata` of one file, then the summary and footer.
    fn finish_file(&mut self, mut file: FileWriter) -> Result<()> {
        // Topics declared but silent in this file still get their schema and channel, so readers
        // that go by metadata.yaml (rosbags) find every topic's type.
        for (i, d) in self.decls.iter().enumerate() {
            file.channel(i, d)?;
        }
        let entry = file.entry();
        let topics: Vec<(TopicInfo, String)> = self
            .decls
            .iter()
            .enumerate()
            .filter(|(i, _)| file.channel_ids.get(*i).copied().flatten().is_some())
            .map(|(i, d)| (topic_info(d, file.counts[i]), String::new()))
            .collect();
        let serialized = metadata_text(std::slice::from_ref(&entry), &topics, false);
        let record = Metadata { name: "rosbag2".into(), metadata: BTreeMap::from([("serialized_metadata".to_string(), serialized)]) };
        file.w.write_metadata(&record).map_err(mcap_err(&file.path))?;
        // finish() writes the summary and footer and flushes the file.
        file.w.finish().map_err(mcap_err(&file.path))?;
        self.done_files.push(entry);
        Ok(())
    }

    /// Writes the last file's summary and footer and metadata.yaml; returns what `info` would report.
    pub fn finish(mut self) -> Result<BagInfo> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagInfo> {
        self.done = true;
        let file = self.file.take().expect("finished once");
        self.finish_file(file)?;
        let topics: Vec<(TopicInfo, String)> = self.decls.iter().map(|d| (topic_info(d, d.count), String::new())).collect();
        write_metadata_yaml(&self.dir, &metadata_text(&self.done_files, &topics, true))?;
        // What a reader sees, from the files' summaries.
        crate::info(&self.dir)
    }
}

fn topic_info(d: &Decl, count: u64) -> TopicInfo {
    TopicInfo {
        name: d.topic.clone(),
        type_name: d.type_name.clone(),
        serialization_format: "cdr".into(),
        offered_qos_profiles: d.qos_yaml.clone(),
        message_count: count,
    }
}

/// metadata.yaml (`file` true) or the `serialized_metadata` text of the `rosbag2` record.
pub(crate) fn metadata_text(files: &[FileEntry], topics: &[(TopicInfo, String)], file: bool) -> String {
    let with_messages: Vec<&FileEntry> = files.iter().filter(|f| f.message_count > 0).collect();
    let start = with_messages.iter().map(|f| f.starting_time_ns).min().unwrap_or(0);
    let end = with_messages.iter().map(|f| f.starting_time_ns + f.duration_ns).max().unwrap_or(0);
    let md = BagMetadata {
        files,
        starting_time_ns: start,
        duration_ns: end - start,
        message_count: files.iter().map(|f| f.message_count).sum(),
        topics: topics
            .iter()
            .map(|(t, hash)| TopicEntry {
                name: &t.name,
                type_name: &t.type_name,
                serialization_format: &t.serialization_format,
                offered_qos_profiles: &t.offered_qos_profiles,
                type_description_hash: hash,
                message_count: t.message_count,
            })
            .collect(),
    };
    if file { md.to_file_yaml() } else { md.to_serialized() }
}

/// Writes `metadata.yaml` into `dir` via a temporary file and rename, so a reader never sees half.
pub(crate) fn write_metadata_yaml(dir: &Path, text: &str) -> Result<()> {
    let tmp = dir.join("metadata.yaml.tmp");
    let path = dir.join("metadata.yaml");
    std::fs::write(&tmp, text).map_err(io(&tmp, "write metadata.yaml"))?;
    std::fs::rename(&tmp, &path).map_err(io(&path, "rename metadata.yaml into place"))
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if !self.done {
            match self.finish_inner() {
                Ok(_) => tracing::warn!(dir = %self.dir.display(), "bag dropped without finish(); finished it"),
                Err(e) => tracing::error!("bag dropped without finish() and finishing failed: {e}"),
            }
        }
    }
}
