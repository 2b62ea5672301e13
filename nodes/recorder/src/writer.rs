//! Writing a bag: [`BagWriter`] (rosbag2 bag directory) over [`McapCore`] (one MCAP file).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{BagError, Result, io};
use crate::records::{self as rec, ChannelRec, ChunkIndexRec, SchemaRec, StatisticsRec, op};
use crate::yaml::{BagMetadata, Qos, TopicEntry};
use crate::{BagInfo, TopicInfo};

/// The MCAP Header's library field.
pub const LIBRARY: &str = concat!("furuta-recorder ", env!("CARGO_PKG_VERSION"));

/// Chunk compression. rosbag2's own default is none; lz4 shrinks our float-heavy topics ~2–3×
/// at a few hundred MB/s. No zstd: see DESIGN §6 (readers want a content size we'd have to add).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    #[default]
    Lz4,
    None,
}

impl Compression {
    pub(crate) fn mcap_name(self) -> &'static str {
        match self {
            Compression::Lz4 => "lz4",
            Compression::None => "",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    pub compression: Compression,
    /// Close a chunk once its uncompressed records reach this many bytes.
    pub chunk_size: usize,
    /// …or once it spans this much log time, so a crash loses at most this much of the run.
    pub max_chunk_duration_ns: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self { compression: Compression::Lz4, chunk_size: 1 << 20, max_chunk_duration_ns: 1_000_000_000 }
    }
}

/// A channel's id in the bag, as returned by [`BagWriter::add_channel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ChannelId(pub u16);

/// The file sink: counts bytes and keeps the running CRC the data section and summary need.
#[derive(Debug)]
struct Out {
    w: BufWriter<File>,
    pos: u64,
    crc: crc32fast::Hasher,
}

impl Out {
    fn write(&mut self, b: &[u8]) -> std::io::Result<()> {
        self.w.write_all(b)?;
        self.crc.update(b);
        self.pos += b.len() as u64;
        Ok(())
    }
    fn take_crc(&mut self) -> u32 {
        std::mem::take(&mut self.crc).finalize()
    }
}

#[derive(Debug)]
struct ChannelState {
    rec: ChannelRec,
    count: u64,
    next_seq: u32,
    /// (log_time, offset in the open chunk's records) of this channel's messages in the open chunk.
    index: Vec<(u64, u64)>,
    index_sorted: bool,
    in_file: bool,
}

/// One MCAP file written the way rosbag2's MCAP storage (the C++ McapWriter) writes it: schemas and
/// channels inside the chunk before their first message, message indexes after each chunk, and a
/// summary of schemas, channels, statistics, chunk and metadata indexes with summary offsets.
#[derive(Debug)]
pub(crate) struct McapCore {
    path: PathBuf,
    out: Out,
    opts: WriterOptions,
    schemas: Vec<SchemaRec>,
    schema_in_file: Vec<bool>,
    /// Indexed by channel id.
    channels: Vec<Option<ChannelState>>,
    chunk: Vec<u8>,
    chunk_start: u64,
    chunk_end: u64,
    chunk_msgs: u64,
    compressed: Vec<u8>,
    stats: StatisticsRec,
    chunk_indexes: Vec<ChunkIndexRec>,
    metadata_indexes: Vec<(u64, u64, String)>,
    finished: bool,
}

impl McapCore {
    pub fn create(path: &Path, opts: WriterOptions) -> Result<Self> {
        let file = File::options().write(true).create_new(true).open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                BagError::AlreadyExists { path: path.to_path_buf() }
            } else {
                BagError::Io { path: path.to_path_buf(), what: "create", source: e }
            }
        })?;
        let mut core = Self {
            path: path.to_path_buf(),
            out: Out { w: BufWriter::with_capacity(256 << 10, file), pos: 0, crc: Default::default() },
            opts,
            schemas: Vec::new(),
            schema_in_file: Vec::new(),
            channels: Vec::new(),
            chunk: Vec::with_capacity(opts.chunk_size + (64 << 10)),
            chunk_start: u64::MAX,
            chunk_end: 0,
            chunk_msgs: 0,
            compressed: Vec::new(),
            stats: StatisticsRec { message_start_time: u64::MAX, ..Default::default() },
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            finished: false,
        };
        let mut b = rec::MAGIC.to_vec();
        rec::record(&mut b, op::HEADER, |b| {
            rec::put_str(b, "ros2");
            rec::put_str(b, LIBRARY);
        });
        core.emit(&b, "write header")?;
        core.flush_os()?;
        Ok(core)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn emit(&mut self, b: &[u8], what: &'static str) -> Result<()> {
        self.out.write(b).map_err(io(&self.path, what))
    }

    fn flush_os(&mut self) -> Result<()> {
        self.out.w.flush().map_err(io(&self.path, "flush"))
    }

    /// Registers a schema under a given id (ids start at 1; 0 means "no schema" in MCAP).
    pub fn add_schema(&mut self, s: SchemaRec) -> Result<()> {
        let i = s.id as usize;
        if self.schemas.iter().any(|x| x.id == s.id) {
            return Ok(());
        }
        if i >= self.schema_in_file.len() {
            self.schema_in_file.resize(i + 1, false);
        }
        self.schemas.push(s);
        Ok(())
    }

    pub fn add_channel(&mut self, c: ChannelRec) -> Result<()> {
        let i = c.id as usize;
        if i >= self.channels.len() {
            self.channels.resize_with(i + 1, || None);
        }
        self.channels[i] = Some(ChannelState { rec: c, count: 0, next_seq: 1, index: Vec::new(), index_sorted: true, in_file: false });
        Ok(())
    }

    pub fn schemas(&self) -> &[SchemaRec] {
        &self.schemas
    }

    /// Appends one message; `sequence` None numbers the channel's messages 1, 2, 3 …
    #[inline]
    pub fn write(&mut self, channel: u16, sequence: Option<u32>, log_time: u64, publish_time: u64, data: &[u8]) -> Result<()> {
        // Time bound first, so a chunk never spans more than the configured log time.
        if self.chunk_msgs > 0 && log_time.saturating_sub(self.chunk_start) >= self.opts.max_chunk_duration_ns {
            self.close_chunk()?;
        }
        let Some(Some(ch)) = self.channels.get_mut(channel as usize) else {
            return Err(BagError::UnknownChannel { id: channel });
        };
        if !ch.in_file {
            ch.in_file = true;
            let sid = ch.rec.schema_id as usize;
            if self.schema_in_file.get(sid) == Some(&false) {
                self.schema_in_file[sid] = true;
                if let Some(s) = self.schemas.iter().find(|s| s.id as usize == sid) {
                    s.encode(&mut self.chunk);
                }
            }
            ch.rec.encode(&mut self.chunk);
        }
        let seq = sequence.unwrap_or(ch.next_seq);
        ch.next_seq = seq.wrapping_add(1);
        ch.count += 1;
        if let Some(&(last, _)) = ch.index.last() {
            ch.index_sorted &= last <= log_time;
        }
        ch.index.push((log_time, self.chunk.len() as u64));
        rec::encode_message(&mut self.chunk, channel, seq, log_time, publish_time, data);
        self.chunk_msgs += 1;
        self.chunk_start = self.chunk_start.min(log_time);
        self.chunk_end = self.chunk_end.max(log_time);
        let s = &mut self.stats;
        s.message_count += 1;
        s.message_start_time = s.message_start_time.min(log_time);
        s.message_end_time = s.message_end_time.max(log_time);
        if self.chunk.len() >= self.opts.chunk_size {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Writes a Metadata record straight into the data section (never inside a chunk) and flushes it.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        let mut b = Vec::new();
        rec::encode_metadata(&mut b, name, map);
        let offset = self.out.pos;
        self.emit(&b, "write metadata")?;
        self.metadata_indexes.push((offset, b.len() as u64, name.to_string()));
        self.stats.metadata_count += 1;
        self.flush_os()
    }

    /// Closes the open chunk, writes it and its message indexes, and hands them to the OS
    /// (write(2)), so a SIGKILL after this returns loses none of it.
    pub fn close_chunk(&mut self) -> Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let mut compression = self.opts.compression;
        if compression == Compression::Lz4 {
            self.compressed.clear();
            let info = lz4_flex::frame::FrameInfo::new().content_size(Some(self.chunk.len() as u64));
            let mut enc = lz4_flex::frame::FrameEncoder::with_frame_info(info, &mut self.compressed);
            enc.write_all(&self.chunk).map_err(io(&self.path, "lz4-compress chunk"))?;
            enc.finish().map_err(|e| BagError::Io {
                path: self.path.clone(),
                what: "lz4-compress chunk",
                source: std::io::Error::other(e),
            })?;
            // A small chunk (flushed at an episode's end) may not shrink: store it as it is, as
            // readers and `mcap doctor` expect.
            if self.compressed.len() >= self.chunk.len() {
                compression = Compression::None;
            }
        }
        let records: &[u8] = match compression {
            Compression::None => &self.chunk,
            Compression::Lz4 => &self.compressed,
        };
        let (start, end) = if self.chunk_msgs == 0 { (0, 0) } else { (self.chunk_start, self.chunk_end) };
        let name = compression.mcap_name();
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        rec::put_u64(&mut head, (8 + 8 + 8 + 4 + 4 + name.len() + 8 + records.len()) as u64);
        rec::put_u64(&mut head, start);
        rec::put_u64(&mut head, end);
        rec::put_u64(&mut head, self.chunk.len() as u64);
        rec::put_u32(&mut head, crc32fast::hash(&self.chunk));
        rec::put_str(&mut head, name);
        rec::put_u64(&mut head, records.len() as u64);
        let compressed_size = records.len() as u64;
        let chunk_start_offset = self.out.pos;
        self.out.write(&head).map_err(io(&self.path, "write chunk"))?;
        let records: &[u8] = match compression {
            Compression::None => &self.chunk,
            Compression::Lz4 => &self.compressed,
        };
        self.out.write(records).map_err(io(&self.path, "write chunk"))?;
        let chunk_length = self.out.pos - chunk_start_offset;

        let mut idx = Vec::new();
        let mut message_index_offsets = BTreeMap::new();
        for ch in self.channels.iter_mut().flatten() {
            if ch.index.is_empty() {
                continue;
            }
            if !ch.index_sorted {
                ch.index.sort_by_key(|&(t, _)| t); // stable: equal times keep file order
            }
            message_index_offsets.insert(ch.rec.id, self.out.pos + idx.len() as u64);
            rec::record(&mut idx, op::MESSAGE_INDEX, |b| {
                rec::put_u16(b, ch.rec.id);
                rec::put_u32(b, (ch.index.len() * 16) as u32);
                for &(t, o) in &ch.index {
                    rec::put_u64(b, t);
                    rec::put_u64(b, o);
                }
            });
            ch.index.clear();
            ch.index_sorted = true;
        }
        self.out.write(&idx).map_err(io(&self.path, "write message index"))?;
        self.chunk_indexes.push(ChunkIndexRec {
            message_start_time: start,
            message_end_time: end,
            chunk_start_offset,
            chunk_length,
            message_index_offsets,
            message_index_length: idx.len() as u64,
            compression: name.to_string(),
            compressed_size,
            uncompressed_size: self.chunk.len() as u64,
        });
        self.stats.chunk_count += 1;
        self.chunk.clear();
        self.chunk_msgs = 0;
        self.chunk_start = u64::MAX;
        self.chunk_end = 0;
        self.flush_os()
    }

    /// Statistics as they stand (for the bag metadata and [`BagInfo`]).
    fn statistics(&self) -> StatisticsRec {
        let mut s = self.stats.clone();
        if s.message_count == 0 {
            s.message_start_time = 0;
            s.message_end_time = 0;
        }
        s.schema_count = self.schemas.len() as u16;
        s.channel_count = self.channels.iter().flatten().count() as u32;
        // Only channels that have messages, as the C++ and Go writers do (doctor rejects others).
        s.channel_message_counts = self.channels.iter().flatten().filter(|c| c.count > 0).map(|c| (c.rec.id, c.count)).collect();
        s
    }

    /// rosbag2's view of the topics: one per channel, the type being the schema name; with each
    /// its `topic_type_hash`.
    fn topics(&self) -> Vec<(TopicInfo, String)> {
        self.channels
            .iter()
            .flatten()
            .map(|c| {
                let md = |k: &str| c.rec.metadata.get(k).cloned().unwrap_or_default();
                let info = TopicInfo {
                    name: c.rec.topic.clone(),
                    type_name: self.schemas.iter().find(|s| s.id == c.rec.schema_id).map(|s| s.name.clone()).unwrap_or_default(),
                    serialization_format: c.rec.message_encoding.clone(),
                    offered_qos_profiles: md("offered_qos_profiles"),
                    message_count: c.count,
                };
                (info, md("topic_type_hash"))
            })
            .collect()
    }

    /// Closes the last chunk, writes the `rosbag2` metadata record, the data end, summary and
    /// footer; returns what metadata.yaml needs.
    pub fn finish(&mut self) -> Result<BagInfo> {
        if self.finished {
            return Err(BagError::Io { path: self.path.clone(), what: "finish", source: std::io::Error::other("bag already finished") });
        }
        self.finished = true;
        self.close_chunk()?;
        // Schemas and channels that never got a message still need a data-section record (readers
        // and `mcap doctor` match summary records against it); outside any chunk, as no message
        // follows them.
        let mut b = Vec::new();
        for s in &self.schemas {
            if !self.schema_in_file[s.id as usize] {
                s.encode(&mut b);
            }
        }
        for c in self.channels.iter().flatten().filter(|c| !c.in_file) {
            c.rec.encode(&mut b);
        }
        self.emit(&b, "write schemas and channels")?;
        let file_name = self.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let serialized = self.metadata_yaml(&file_name, false);
        self.write_metadata("rosbag2", &BTreeMap::from([("serialized_metadata".to_string(), serialized)]))?;

        let data_crc = self.out.take_crc();
        let mut b = Vec::new();
        rec::record(&mut b, op::DATA_END, |b| rec::put_u32(b, data_crc));
        self.emit(&b, "write data end")?;

        let summary_start = self.out.pos;
        let stats = self.statistics();
        let mut summary = Vec::new();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |summary: &mut Vec<u8>, opcode: u8, f: &mut dyn FnMut(&mut Vec<u8>)| {
            let at = summary.len();
            f(summary);
            if summary.len() > at {
                groups.push((opcode, summary_start + at as u64, (summary.len() - at) as u64));
            }
        };
        group(&mut summary, op::SCHEMA, &mut |b| self.schemas.iter().for_each(|s| s.encode(b)));
        group(&mut summary, op::CHANNEL, &mut |b| self.channels.iter().flatten().for_each(|c| c.rec.encode(b)));
        group(&mut summary, op::STATISTICS, &mut |b| stats.encode(b));
        group(&mut summary, op::CHUNK_INDEX, &mut |b| self.chunk_indexes.iter().for_each(|c| c.encode(b)));
        group(&mut summary, op::METADATA_INDEX, &mut |b| {
            for (o, l, n) in &self.metadata_indexes {
                rec::record(b, op::METADATA_INDEX, |b| {
                    rec::put_u64(b, *o);
                    rec::put_u64(b, *l);
                    rec::put_str(b, n);
                });
            }
        });
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, start, len) in groups {
            rec::record(&mut summary, op::SUMMARY_OFFSET, |b| {
                b.push(opcode);
                rec::put_u64(b, start);
                rec::put_u64(b, len);
            });
        }
        // The footer CRC covers the summary and the footer up to (excluding) the CRC itself.
        summary.push(op::FOOTER);
        rec::put_u64(&mut summary, 20);
        rec::put_u64(&mut summary, summary_start);
        rec::put_u64(&mut summary, summary_offset_start);
        let crc = crc32fast::hash(&summary);
        rec::put_u32(&mut summary, crc);
        summary.extend_from_slice(rec::MAGIC);
        self.emit(&summary, "write summary")?;
        self.flush_os()?;
        let size = self.out.pos;
        let stats = self.statistics();
        Ok(BagInfo {
            path: self.path.clone(),
            size_bytes: size,
            message_count: stats.message_count,
            start_ns: stats.message_start_time,
            end_ns: stats.message_end_time,
            compression: if stats.chunk_count == 0 { "" } else { self.opts.compression.mcap_name() }.to_string(),
            chunk_count: stats.chunk_count as u64,
            library: LIBRARY.to_string(),
            topics: self.topics().into_iter().map(|(t, _)| t).collect(),
        })
    }

    /// metadata.yaml (`file` true) or the `serialized_metadata` text of the `rosbag2` record.
    pub fn metadata_yaml(&self, file_name: &str, file: bool) -> String {
        let stats = self.statistics();
        let topics = self.topics();
        let md = BagMetadata {
            file_name,
            starting_time_ns: stats.message_start_time,
            duration_ns: stats.message_end_time - stats.message_start_time,
            message_count: stats.message_count,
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
}

/// Writes `metadata.yaml` into `dir` via a temporary file and rename, so a reader never sees half.
pub(crate) fn write_metadata_yaml(dir: &Path, text: &str) -> Result<()> {
    let tmp = dir.join("metadata.yaml.tmp");
    let path = dir.join("metadata.yaml");
    std::fs::write(&tmp, text).map_err(io(&tmp, "write metadata.yaml"))?;
    std::fs::rename(&tmp, &path).map_err(io(&path, "rename metadata.yaml into place"))
}

/// Records one run into a rosbag2 bag directory: `<dir>/<bag_name>_0.mcap` and, on
/// [`finish`](Self::finish), `<dir>/metadata.yaml`.
///
/// Crash safety: every closed chunk is written to the OS at once; chunks close after
/// `chunk_size` bytes or `max_chunk_duration_ns` of log time, so a SIGKILL loses at most the open
/// chunk, and [`crate::recover`] turns the rest into a valid bag. Call [`flush`](Self::flush) when
/// messages pause (e.g. between episodes): the time bound only acts when a message arrives.
#[derive(Debug)]
pub struct BagWriter {
    dir: PathBuf,
    core: McapCore,
    schema_ids: HashMap<String, u16>,
    topics: HashMap<String, u16>,
    done: bool,
}

impl BagWriter {
    /// Creates `dir` if needed and `<dir>/<bag_name>_0.mcap`; fails if that file exists.
    pub fn create(dir: impl AsRef<Path>, bag_name: &str, options: WriterOptions) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(io(&dir, "create bag directory"))?;
        let core = McapCore::create(&dir.join(format!("{bag_name}_0.mcap")), options)?;
        Ok(Self { dir, core, schema_ids: HashMap::new(), topics: HashMap::new(), done: false })
    }

    /// The MCAP file being written.
    pub fn mcap_path(&self) -> &Path {
        self.core.path()
    }

    /// Declares a topic. `type_name` is `pkg/msg/Type`, `schema_text` its `.msg` text with nested
    /// definitions appended rosbag2-style; one schema per type, shared by its topics.
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema_text: &str, qos: &Qos) -> Result<ChannelId> {
        if let Some(&id) = self.topics.get(topic) {
            return Err(BagError::DuplicateTopic { topic: topic.to_string(), id });
        }
        let schema_id = match self.schema_ids.get(type_name) {
            Some(&id) => {
                let s = self.core.schemas().iter().find(|s| s.id == id).expect("registered schema");
                if s.data != schema_text.as_bytes() {
                    return Err(BagError::SchemaMismatch { type_name: type_name.to_string() });
                }
                id
            }
            None => {
                let id = u16::try_from(self.schema_ids.len() + 1).map_err(|_| BagError::TooManyChannels)?;
                self.core.add_schema(SchemaRec {
                    id,
                    name: type_name.to_string(),
                    encoding: "ros2msg".into(),
                    data: schema_text.as_bytes().to_vec(),
                })?;
                self.schema_ids.insert(type_name.to_string(), id);
                id
            }
        };
        let id = u16::try_from(self.topics.len() + 1).map_err(|_| BagError::TooManyChannels)?;
        self.core.add_channel(ChannelRec {
            id,
            schema_id,
            topic: topic.to_string(),
            message_encoding: "cdr".into(),
            metadata: BTreeMap::from([
                ("offered_qos_profiles".to_string(), qos.to_rosbag2_yaml()),
                ("topic_type_hash".to_string(), String::new()),
            ]),
        })?;
        self.topics.insert(topic.to_string(), id);
        Ok(ChannelId(id))
    }

    /// Records one CDR message (with its 4-byte encapsulation header). `log_time_ns` is when the
    /// recorder received it, `publish_time_ns` when it was sent (rosbag2's recv/send stamps).
    #[inline]
    pub fn write(&mut self, channel: ChannelId, log_time_ns: u64, publish_time_ns: u64, cdr: &[u8]) -> Result<()> {
        self.core.write(channel.0, None, log_time_ns, publish_time_ns, cdr)
    }

    /// An MCAP Metadata record (the run's config, seed, versions …), written and flushed at once.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        self.core.write_metadata(name, map)
    }

    /// Closes the open chunk and hands it to the OS.
    pub fn flush(&mut self) -> Result<()> {
        self.core.close_chunk()
    }

    /// Writes the summary, footer and metadata.yaml; returns what `info` would report.
    pub fn finish(mut self) -> Result<BagInfo> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagInfo> {
        self.done = true;
        let info = self.core.finish()?;
        let file_name = self.core.path().file_name().unwrap().to_string_lossy().into_owned();
        write_metadata_yaml(&self.dir, &self.core.metadata_yaml(&file_name, true))?;
        Ok(info)
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if !self.done {
            match self.finish_inner() {
                Ok(_) => {
                    tracing::warn!(path = %self.core.path().display(), "bag dropped without finish(); finished it")
                }
                Err(e) => tracing::error!("bag dropped without finish() and finishing failed: {e}"),
            }
        }
    }
}
