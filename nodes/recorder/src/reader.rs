//! Reading bags: a linear scan (for recovery and summary-less files), [`BagReader`] for replay,
//! and [`info`].

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{BagError, Result, io};
use crate::records::{self as rec, ChannelRec, ChunkIndexRec, Cur, SchemaRec, StatisticsRec, op};

/// Resolves a bag directory to its single MCAP file; a file path is returned as is.
pub fn resolve_bag_file(path: &Path) -> Result<PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io(path, "list bag directory"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    match files.len() {
        0 => Err(BagError::NoBagFile { path: path.to_path_buf() }),
        1 => Ok(files.remove(0)),
        _ => Err(BagError::SeveralBagFiles {
            path: path.to_path_buf(),
            files: files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect::<Vec<_>>().join(", "),
        }),
    }
}

// ------------------------------------------------------------------ linear scan

/// What the linear scan hands its visitor, in file order.
#[derive(Debug)]
pub(crate) enum Event<'a> {
    Schema(SchemaRec),
    Channel(ChannelRec),
    Message(rec::MessageRef<'a>),
    Metadata(String, BTreeMap<String, String>),
}

/// How far the scan got.
#[derive(Debug)]
pub(crate) struct ScanEnd {
    pub file_len: u64,
    /// End of the last record that was complete and valid.
    pub good_end: u64,
    /// A Data End record was reached: the data section is whole.
    pub complete: bool,
    /// Why the scan stopped early, with the byte offset.
    pub stop: Option<(u64, String)>,
    pub chunks: Vec<ChunkIndexRec>,
}

/// Reads the data section record by record, visiting every record of every chunk that is whole and
/// valid (decompresses, CRC and record framing check) and stopping at the first one that is not.
pub(crate) fn scan(path: &Path, mut visit: impl FnMut(Event<'_>) -> Result<()>) -> Result<ScanEnd> {
    let file = File::open(path).map_err(io(path, "open"))?;
    let file_len = file.metadata().map_err(io(path, "stat"))?.len();
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; 8];
    if file_len < 8 || r.read_exact(&mut magic).is_err() || &magic != rec::MAGIC {
        return Err(BagError::NotMcap { path: path.to_path_buf() });
    }
    let mut end = ScanEnd { file_len, good_end: 8, complete: false, stop: None, chunks: Vec::new() };
    let mut pos = 8u64;
    let mut content = Vec::new();
    let mut first = true;
    loop {
        if pos == file_len {
            if !end.complete {
                end.stop = Some((pos, "file ends without Data End record".into()));
            }
            break;
        }
        if file_len - pos < rec::RECORD_PREFIX as u64 {
            end.stop = Some((pos, format!("partial record header ({} bytes)", file_len - pos)));
            break;
        }
        let mut prefix = [0u8; rec::RECORD_PREFIX];
        r.read_exact(&mut prefix).map_err(io(path, "read"))?;
        let opcode = prefix[0];
        let len = u64::from_le_bytes(prefix[1..].try_into().unwrap());
        let avail = file_len - pos - rec::RECORD_PREFIX as u64;
        if len > avail {
            end.stop = Some((pos, format!("record 0x{opcode:02x} needs {len} bytes, file has {avail} left")));
            break;
        }
        content.clear();
        content.resize(len as usize, 0);
        r.read_exact(&mut content).map_err(io(path, "read"))?;
        let rec_end = pos + rec::RECORD_PREFIX as u64 + len;
        if first && opcode != op::HEADER {
            end.stop = Some((pos, format!("first record is 0x{opcode:02x}, not a Header")));
            break;
        }
        first = false;
        let bad = |what: String| Some((pos, what));
        match opcode {
            op::SCHEMA => match rec::decode_schema(&content) {
                Ok(s) => visit(Event::Schema(s))?,
                Err(e) => {
                    end.stop = bad(e);
                    break;
                }
            },
            op::CHANNEL => match rec::decode_channel(&content) {
                Ok(c) => visit(Event::Channel(c))?,
                Err(e) => {
                    end.stop = bad(e);
                    break;
                }
            },
            op::MESSAGE => match rec::decode_message(&content) {
                Ok(m) => visit(Event::Message(m))?,
                Err(e) => {
                    end.stop = bad(e);
                    break;
                }
            },
            op::METADATA => match rec::decode_metadata(&content) {
                Ok((n, m)) => visit(Event::Metadata(n, m))?,
                Err(e) => {
                    end.stop = bad(e);
                    break;
                }
            },
            op::CHUNK => {
                let parsed = rec::decode_chunk(&content).and_then(|c| {
                    let data = c.decompress()?;
                    Ok((c.message_start_time, c.message_end_time, c.compression, c.records.len(), data))
                });
                let (start, stop_t, compression, compressed_size, data) = match parsed {
                    Ok(p) => p,
                    Err(e) => {
                        end.stop = bad(e);
                        break;
                    }
                };
                // Check the whole chunk before visiting any of it: recovery keeps whole chunks only.
                let inner = match split_records(&data) {
                    Ok(v) => v,
                    Err((off, e)) => {
                        end.stop = bad(format!("chunk record at uncompressed offset {off}: {e}"));
                        break;
                    }
                };
                for ev in inner {
                    visit(ev)?;
                }
                end.chunks.push(ChunkIndexRec {
                    message_start_time: start,
                    message_end_time: stop_t,
                    chunk_start_offset: pos,
                    chunk_length: rec_end - pos,
                    message_index_offsets: BTreeMap::new(),
                    message_index_length: 0,
                    compression,
                    compressed_size: compressed_size as u64,
                    uncompressed_size: data.len() as u64,
                });
            }
            op::DATA_END => {
                end.complete = true;
                end.good_end = rec_end;
                break;
            }
            op::FOOTER | op::CHUNK_INDEX | op::STATISTICS | op::SUMMARY_OFFSET | op::METADATA_INDEX => {
                end.stop = bad(format!("summary record 0x{opcode:02x} before Data End"));
                break;
            }
            _ => {} // header, message indexes, attachments: nothing to keep
        }
        pos = rec_end;
        end.good_end = pos;
    }
    Ok(end)
}

/// Parses a chunk's uncompressed records into events, or names the first bad one.
fn split_records(data: &[u8]) -> std::result::Result<Vec<Event<'_>>, (usize, String)> {
    let mut c = Cur::new(data);
    let mut out = Vec::new();
    while !c.is_empty() {
        let off = data.len() - c.remaining();
        let (opcode, content) = c.record().map_err(|e| (off, e))?;
        let ev = match opcode {
            op::SCHEMA => Event::Schema(rec::decode_schema(content).map_err(|e| (off, e))?),
            op::CHANNEL => Event::Channel(rec::decode_channel(content).map_err(|e| (off, e))?),
            op::MESSAGE => Event::Message(rec::decode_message(content).map_err(|e| (off, e))?),
            other => {
                return Err((off, format!("record 0x{other:02x} is not allowed in a chunk")));
            }
        };
        out.push(ev);
    }
    Ok(out)
}

// ------------------------------------------------------------------ indexed reader

/// A topic as recorded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// `pkg/msg/Type` (the schema name).
    pub type_name: String,
    /// The `.msg` text with nested definitions.
    pub schema_text: String,
    /// `cdr` for rosbag2.
    pub message_encoding: String,
    /// The `offered_qos_profiles` YAML, empty if absent.
    pub offered_qos_profiles: String,
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    pub channel: Arc<ChannelInfo>,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    /// CDR bytes, starting with the encapsulation header.
    pub data: Vec<u8>,
}

/// Reads a finished MCAP file (or bag directory) through its summary.
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    file_len: u64,
    library: String,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    chunks: Vec<ChunkIndexRec>,
    stats: Option<StatisticsRec>,
    metadata_index: Vec<(u64, u64, String)>,
}

impl BagReader {
    /// Opens a finished bag. A file without a footer (a killed recorder) is refused with
    /// [`BagError::Truncated`]: run [`crate::recover`] first.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = resolve_bag_file(path.as_ref())?;
        let mut f = File::open(&path).map_err(io(&path, "open"))?;
        let file_len = f.metadata().map_err(io(&path, "stat"))?.len();
        let min = (8 + rec::FOOTER_LEN + 8) as u64;
        let mut head = [0u8; 8];
        if file_len < 8 || f.read_exact(&mut head).is_err() || &head != rec::MAGIC {
            return Err(BagError::NotMcap { path });
        }
        let truncated = |what: &str| BagError::Truncated { path: path.clone(), offset: file_len, len: file_len, what: what.into() };
        if file_len < min {
            return Err(truncated("file ends before a footer"));
        }
        let footer_at = file_len - 8 - rec::FOOTER_LEN as u64;
        let tail = read_at(&mut f, &path, footer_at, rec::FOOTER_LEN + 8)?;
        if &tail[rec::FOOTER_LEN..] != rec::MAGIC || tail[0] != op::FOOTER {
            return Err(truncated("no footer and closing magic at the end"));
        }
        let mut c = Cur::new(&tail[rec::RECORD_PREFIX..rec::FOOTER_LEN]);
        let summary_start = c.u64("summary_start").unwrap();
        let _summary_offset_start = c.u64("summary_offset_start").unwrap();
        let summary_crc = c.u32("summary_crc").unwrap();
        let corrupt = |offset: u64, what: String| BagError::Corrupt { path: path.clone(), offset, what };

        let mut me = Self {
            path: path.clone(),
            file_len,
            library: String::new(),
            channels: BTreeMap::new(),
            chunks: Vec::new(),
            stats: None,
            metadata_index: Vec::new(),
        };
        // Header: the library that wrote it.
        let h = read_at(&mut f, &path, 8, rec::RECORD_PREFIX)?;
        if h[0] == op::HEADER {
            let n = u64::from_le_bytes(h[1..9].try_into().unwrap()).min(1 << 16) as usize;
            let body = read_at(&mut f, &path, 17, n)?;
            let mut c = Cur::new(&body);
            let _profile = c.string("profile");
            me.library = c.string("library").unwrap_or_default();
        }

        let mut schemas = BTreeMap::new();
        let mut channel_recs = Vec::new();
        if summary_start == 0 {
            // No summary (other writers may omit it): build the index by scanning.
            let end = scan(&path, |ev| {
                match ev {
                    Event::Schema(s) => {
                        schemas.insert(s.id, s);
                    }
                    Event::Channel(c) => channel_recs.push(c),
                    _ => {}
                }
                Ok(())
            })?;
            if let Some((offset, what)) = end.stop.filter(|_| !end.complete) {
                return Err(corrupt(offset, what));
            }
            me.chunks = end.chunks;
        } else {
            if summary_start < 8 || summary_start > footer_at {
                return Err(corrupt(footer_at, format!("footer summary_start {summary_start} outside the file")));
            }
            let summary = read_at(&mut f, &path, summary_start, (footer_at - summary_start) as usize)?;
            if summary_crc != 0 {
                let mut h = crc32fast::Hasher::new();
                h.update(&summary);
                h.update(&tail[..rec::FOOTER_LEN - 4]);
                if h.finalize() != summary_crc {
                    return Err(corrupt(summary_start, "summary CRC mismatch".into()));
                }
            }
            let mut c = Cur::new(&summary);
            while !c.is_empty() {
                let at = summary_start + (summary.len() - c.remaining()) as u64;
                let (opcode, content) = c.record().map_err(|e| corrupt(at, e))?;
                let r: std::result::Result<(), String> = (|| {
                    match opcode {
                        op::SCHEMA => {
                            let s = rec::decode_schema(content)?;
                            schemas.insert(s.id, s);
                        }
                        op::CHANNEL => channel_recs.push(rec::decode_channel(content)?),
                        op::CHUNK_INDEX => me.chunks.push(rec::decode_chunk_index(content)?),
                        op::STATISTICS => me.stats = Some(rec::decode_statistics(content)?),
                        op::METADATA_INDEX => me.metadata_index.push(rec::decode_metadata_index(content)?),
                        _ => {}
                    }
                    Ok(())
                })();
                r.map_err(|e| corrupt(at, e))?;
            }
        }
        for c in channel_recs {
            let schema = schemas.get(&c.schema_id);
            let info = ChannelInfo {
                id: c.id,
                type_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                schema_text: schema.map(|s| String::from_utf8_lossy(&s.data).into_owned()).unwrap_or_default(),
                offered_qos_profiles: c.metadata.get("offered_qos_profiles").cloned().unwrap_or_default(),
                topic: c.topic,
                message_encoding: c.message_encoding,
            };
            me.channels.insert(c.id, Arc::new(info));
        }
        me.chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        Ok(me)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.values()
    }

    /// The MCAP Metadata records (name, map), in file order; includes rosbag2's `rosbag2` record.
    pub fn metadata(&self) -> Result<Vec<(String, BTreeMap<String, String>)>> {
        let mut f = File::open(&self.path).map_err(io(&self.path, "open"))?;
        let mut out = Vec::new();
        for (offset, len, _) in &self.metadata_index {
            let b = read_at(&mut f, &self.path, *offset, *len as usize)?;
            let mut c = Cur::new(&b);
            let corrupt = |what: String| BagError::Corrupt { path: self.path.clone(), offset: *offset, what };
            let (opcode, content) = c.record().map_err(corrupt)?;
            if opcode != op::METADATA {
                return Err(corrupt(format!("metadata index points at record 0x{opcode:02x}")));
            }
            out.push(rec::decode_metadata(content).map_err(corrupt)?);
        }
        Ok(out)
    }

    /// All messages in log-time order (ties in file order). Chunks are loaded lazily, one or a few
    /// at a time, so memory stays at about one chunk unless chunks overlap in time.
    pub fn messages(&self) -> Result<Messages<'_>> {
        let file = File::open(&self.path).map_err(io(&self.path, "open"))?;
        Ok(Messages { reader: self, file, next_chunk: 0, heap: BinaryHeap::new(), failed: false })
    }

    fn load_chunk(&self, f: &mut File, i: usize, heap: &mut BinaryHeap<Reverse<Pending>>) -> Result<()> {
        let ci = &self.chunks[i];
        let at = ci.chunk_start_offset;
        let corrupt = |what: String| BagError::Corrupt { path: self.path.clone(), offset: at, what };
        if at.checked_add(ci.chunk_length).is_none_or(|e| e > self.file_len) {
            return Err(corrupt(format!("chunk index points past the end of the file ({} bytes)", self.file_len)));
        }
        let b = read_at(f, &self.path, at, ci.chunk_length as usize)?;
        let mut c = Cur::new(&b);
        let (opcode, content) = c.record().map_err(corrupt)?;
        if opcode != op::CHUNK {
            return Err(corrupt(format!("chunk index points at record 0x{opcode:02x}")));
        }
        let data = rec::decode_chunk(content).and_then(|c| c.decompress()).map_err(corrupt)?;
        let mut c = Cur::new(&data);
        let mut k = 0usize;
        while !c.is_empty() {
            let off = data.len() - c.remaining();
            let (opcode, content) = c.record().map_err(|e| corrupt(format!("at uncompressed offset {off}: {e}")))?;
            if opcode != op::MESSAGE {
                continue;
            }
            let m = rec::decode_message(content).map_err(|e| corrupt(format!("at uncompressed offset {off}: {e}")))?;
            let channel = self
                .channels
                .get(&m.channel_id)
                .cloned()
                .ok_or_else(|| corrupt(format!("message at uncompressed offset {off} is on unknown channel {}", m.channel_id)))?;
            heap.push(Reverse(Pending {
                key: (m.log_time, i, k),
                msg: Message { channel, sequence: m.sequence, log_time: m.log_time, publish_time: m.publish_time, data: m.data.to_vec() },
            }));
            k += 1;
        }
        Ok(())
    }
}

#[derive(Debug)]
struct Pending {
    key: (u64, usize, usize),
    msg: Message,
}
impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.key == o.key
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.key.cmp(&o.key)
    }
}

/// Iterator over a bag's messages in log-time order; see [`BagReader::messages`].
#[derive(Debug)]
pub struct Messages<'a> {
    reader: &'a BagReader,
    file: File,
    next_chunk: usize,
    heap: BinaryHeap<Reverse<Pending>>,
    failed: bool,
}

impl Iterator for Messages<'_> {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let chunks = &self.reader.chunks;
        // Load every chunk that may hold a message earlier than the earliest one pending.
        while self.next_chunk < chunks.len()
            && self.heap.peek().is_none_or(|Reverse(p)| chunks[self.next_chunk].message_start_time <= p.key.0)
        {
            let i = self.next_chunk;
            self.next_chunk += 1;
            if let Err(e) = self.reader.load_chunk(&mut self.file, i, &mut self.heap) {
                self.failed = true;
                return Some(Err(e));
            }
        }
        self.heap.pop().map(|Reverse(p)| Ok(p.msg))
    }
}

fn read_at(f: &mut File, path: &Path, offset: u64, len: usize) -> Result<Vec<u8>> {
    f.seek(SeekFrom::Start(offset)).map_err(io(path, "seek"))?;
    let mut b = vec![0; len];
    f.read_exact(&mut b).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            BagError::Corrupt { path: path.to_path_buf(), offset, what: format!("{len} bytes to read, the file ends first") }
        } else {
            BagError::Io { path: path.to_path_buf(), what: "read", source: e }
        }
    })?;
    Ok(b)
}

// ------------------------------------------------------------------ info

/// One topic of [`BagInfo`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    pub name: String,
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: String,
    pub message_count: u64,
}

/// What `ros2 bag info` tells about a bag; `Display` prints it in that layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagInfo {
    pub path: PathBuf,
    pub size_bytes: u64,
    pub message_count: u64,
    /// Log time of the first and last message (ns); both 0 for an empty bag.
    pub start_ns: u64,
    pub end_ns: u64,
    /// Chunk compression: `lz4` or `` (none). Chunks that lz4 would not shrink are stored raw in an
    /// lz4 bag, so a bag with any lz4 chunk says `lz4`.
    pub compression: String,
    pub chunk_count: u64,
    pub library: String,
    pub topics: Vec<TopicInfo>,
}

impl BagInfo {
    pub fn duration_ns(&self) -> u64 {
        self.end_ns - self.start_ns
    }
}

/// Describes a finished bag (file or directory) from its summary.
pub fn info(path: impl AsRef<Path>) -> Result<BagInfo> {
    let r = BagReader::open(path)?;
    let stats = match &r.stats {
        Some(s) => s.clone(),
        None => {
            // No Statistics record: count by reading.
            let mut s = StatisticsRec { message_start_time: u64::MAX, ..Default::default() };
            for m in r.messages()? {
                let m = m?;
                s.message_count += 1;
                s.message_start_time = s.message_start_time.min(m.log_time);
                s.message_end_time = s.message_end_time.max(m.log_time);
                *s.channel_message_counts.entry(m.channel.id).or_default() += 1;
            }
            if s.message_count == 0 {
                s.message_start_time = 0;
            }
            s
        }
    };
    let mut compression: Vec<&str> = r.chunks.iter().map(|c| c.compression.as_str()).filter(|c| !c.is_empty()).collect();
    compression.sort();
    compression.dedup();
    Ok(BagInfo {
        path: r.path.clone(),
        size_bytes: r.file_len,
        message_count: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
        compression: compression.join(","),
        chunk_count: r.chunks.len() as u64,
        library: r.library.clone(),
        topics: r
            .channels
            .values()
            .map(|c| TopicInfo {
                name: c.topic.clone(),
                type_name: c.type_name.clone(),
                serialization_format: c.message_encoding.clone(),
                offered_qos_profiles: c.offered_qos_profiles.clone(),
                message_count: stats.channel_message_counts.get(&c.id).copied().unwrap_or(0),
            })
            .collect(),
    })
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let file = self.path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default();
        let compression = if self.compression.is_empty() { "none" } else { &self.compression };
        writeln!(f)?;
        writeln!(f, "Files:             {file}")?;
        writeln!(f, "Bag size:          {}", human_size(self.size_bytes))?;
        writeln!(f, "Storage id:        mcap")?;
        writeln!(f, "Duration:          {}s", secs(self.duration_ns()))?;
        writeln!(f, "Start:             {} ({})", utc_date(self.start_ns), secs(self.start_ns))?;
        writeln!(f, "End:               {} ({})", utc_date(self.end_ns), secs(self.end_ns))?;
        writeln!(f, "Messages:          {}", self.message_count)?;
        writeln!(f, "Compression:       {compression} ({} chunks)", self.chunk_count)?;
        for (i, t) in self.topics.iter().enumerate() {
            let lead = if i == 0 { "Topic information: " } else { "                   " };
            writeln!(
                f,
                "{lead}Topic: {} | Type: {} | Count: {} | Serialization Format: {}",
                t.name, t.type_name, t.message_count, t.serialization_format
            )?;
        }
        if self.topics.is_empty() {
            writeln!(f, "Topic information: ")?;
        }
        Ok(())
    }
}

fn secs(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn human_size(b: u64) -> String {
    const U: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut i = 0;
    while v >= 1024.0 && i + 1 < U.len() {
        v /= 1024.0;
        i += 1;
    }
    if i == 0 { format!("{b} B") } else { format!("{v:.1} {}", U[i]) }
}

/// `Mon dd yyyy hh:mm:ss.nnnnnnnnn` in UTC, as `ros2 bag info` prints (it uses local time).
fn utc_date(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    const MON: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
    format!("{} {d:>2} {y} {:02}:{:02}:{:02}.{:09}", MON[(m - 1) as usize], rem / 3600, rem % 3600 / 60, rem % 60, ns % 1_000_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(utc_date(0), "Jan  1 1970 00:00:00.000000000");
        assert_eq!(utc_date(1_698_325_236_557_000_000), "Oct 26 2023 13:00:36.557000000");
        assert_eq!(human_size(1536), "1.5 KiB");
    }
}
