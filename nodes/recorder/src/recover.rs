//! Turning the files of a killed recorder (or a damaged bag) into a new, valid bag; the damaged
//! files are only read (as `mcap recover -o` does).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};

use crate::TopicInfo;
use crate::error::{BagError, Result, io, mcap_err};
use crate::reader::{MAGIC, bag_files};
use crate::writer::{Compression, WriterOptions, mcap_options, metadata_text, write_metadata_yaml};
use crate::yaml::FileEntry;

/// What [`recover`] kept and dropped, per file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// The new bag (a directory for a bag directory, a file for a file).
    pub output: PathBuf,
    pub files: Vec<FileRecovery>,
    pub messages_kept: u64,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileRecovery {
    pub input: PathBuf,
    pub output: PathBuf,
    pub original_size: u64,
    pub messages_kept: u64,
    /// Whole chunks kept.
    pub chunks_kept: u64,
    /// Messages decoded from the front of a chunk cut off by the end of the file (a killed
    /// recorder's open chunk).
    pub salvaged: u64,
    /// Bytes after the last record whose content was kept.
    pub bytes_dropped: u64,
    /// The data section was whole (the file had been finished; only the summary was rebuilt).
    pub was_complete: bool,
    /// Why reading stopped before a Data End record, with the byte offset.
    pub stopped_at: Option<(u64, String)>,
}

/// The default output of [`recover`]: `<dir>-recovered` for a bag directory, `<stem>-recovered.mcap`
/// beside a file.
pub fn default_recovery_output(input: &Path) -> PathBuf {
    let name = input.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "bag".into());
    if input.is_dir() {
        input.with_file_name(format!("{name}-recovered"))
    } else {
        let stem = input.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or(name);
        input.with_file_name(format!("{stem}-recovered.mcap"))
    }
}

/// Reads a truncated or damaged bag (an MCAP file or a bag directory) and writes what it holds as a
/// new bag at `output` (a directory with metadata.yaml for a directory input, a file for a file):
/// every record up to the first damaged one, every whole chunk, and the complete messages at the
/// front of a final chunk cut off mid-write. The input is never written to. `output` must not exist.
pub fn recover(input: impl AsRef<Path>, output: impl AsRef<Path>) -> Result<RecoverReport> {
    let input = input.as_ref();
    let output = output.as_ref();
    if output.exists() {
        return Err(BagError::OutputExists { path: output.to_path_buf() });
    }
    let files = bag_files(input)?;
    let dir_mode = input.is_dir();
    if dir_mode {
        std::fs::create_dir_all(output).map_err(io(output, "create recovery directory"))?;
    }
    let mut report = RecoverReport { output: output.to_path_buf(), files: Vec::new(), messages_kept: 0 };
    let mut entries = Vec::new();
    let mut topics: Vec<TopicInfo> = Vec::new();
    for file in &files {
        let out = if dir_mode { output.join(file.file_name().expect("a file name")) } else { output.to_path_buf() };
        let (rec, entry, file_topics) = recover_file(file, &out)?;
        report.messages_kept += rec.messages_kept;
        tracing::info!(input = %file.display(), output = %out.display(), messages = rec.messages_kept, salvaged = rec.salvaged, "recovered");
        report.files.push(rec);
        entries.push(entry);
        for t in file_topics {
            match topics.iter_mut().find(|k| k.name == t.name) {
                Some(k) => k.message_count += t.message_count,
                None => topics.push(t),
            }
        }
    }
    if dir_mode {
        let topics: Vec<(TopicInfo, String)> = topics.into_iter().map(|t| (t, String::new())).collect();
        write_metadata_yaml(output, &metadata_text(&entries, &topics, true))?;
    }
    Ok(report)
}

/// What the scan found in the damaged file, in file order.
enum Item {
    Schema { id: u16, name: String, encoding: String, data: Vec<u8> },
    Channel { id: u16, schema_id: u16, topic: String, encoding: String, metadata: BTreeMap<String, String> },
    Message { header: MessageHeader, data: Vec<u8> },
    Metadata(mcap::records::Metadata),
}

fn recover_file(input: &Path, output: &Path) -> Result<(FileRecovery, FileEntry, Vec<TopicInfo>)> {
    let f = File::open(input).map_err(io(input, "open"))?;
    let len = f.metadata().map_err(io(input, "stat"))?.len();
    let mut r = BufReader::with_capacity(1 << 20, f);
    let mut magic = [0u8; 8];
    if len < 8 || r.read_exact(&mut magic).is_err() || &magic != MAGIC {
        return Err(BagError::NotMcap { path: input.to_path_buf() });
    }
    let mut rec = FileRecovery {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        original_size: len,
        messages_kept: 0,
        chunks_kept: 0,
        salvaged: 0,
        bytes_dropped: 0,
        was_complete: false,
        stopped_at: None,
    };
    let mut compression: Option<String> = None;
    let mut writer: Option<Out> = None;
    let mut pos = 8u64;
    let mut good_end = 8u64;
    let mut body = Vec::new();
    loop {
        if pos == len {
            rec.stopped_at = Some((pos, "file ends without a Data End record".into()));
            break;
        }
        if len - pos < 9 {
            rec.stopped_at = Some((pos, format!("partial record header ({} bytes)", len - pos)));
            break;
        }
        let mut prefix = [0u8; 9];
        r.read_exact(&mut prefix).map_err(io(input, "read"))?;
        let opcode = prefix[0];
        let n = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
        let avail = len - pos - 9;
        if n > avail {
            // A record cut off by the end of the file: a chunk being written when the recorder died.
            if opcode == mcap::records::op::CHUNK {
                let mut rest = Vec::with_capacity(avail as usize);
                (&mut r).take(avail).read_to_end(&mut rest).map_err(io(input, "read"))?;
                let items = salvage_chunk(&rest);
                if !items.is_empty() {
                    let kept = items.iter().filter(|i| matches!(i, Item::Message { .. })).count() as u64;
                    let w = writer_for(&mut writer, output, compression.as_deref().or(chunk_compression(&rest)))?;
                    for item in items {
                        w.put(item)?;
                    }
                    rec.salvaged = kept;
                    rec.messages_kept += kept;
                }
            }
            rec.stopped_at = Some((pos, format!("record 0x{opcode:02x} needs {n} bytes, the file has {avail} left")));
            break;
        }
        body.clear();
        body.resize(n as usize, 0);
        r.read_exact(&mut body).map_err(io(input, "read"))?;
        let end = pos + 9 + n;
        let bad = |what: String| Some((pos, what));
        let record = match mcap::read::parse_record(opcode, &body) {
            Ok(rec) => rec,
            Err(e) => {
                rec.stopped_at = bad(format!("record 0x{opcode:02x}: {e}"));
                break;
            }
        };
        let mut items = Vec::new();
        match record {
            Record::Header(_) | Record::MessageIndex(_) | Record::Attachment { .. } => {}
            Record::Schema { header, data } => {
                items.push(Item::Schema { id: header.id, name: header.name, encoding: header.encoding, data: data.into_owned() })
            }
            Record::Channel(c) => items.push(Item::Channel {
                id: c.id,
                schema_id: c.schema_id,
                topic: c.topic,
                encoding: c.message_encoding,
                metadata: c.metadata,
            }),
            Record::Message { header, data } => items.push(Item::Message { header, data: data.into_owned() }),
            // rosbag2's own record describes the whole file: it is rebuilt.
            Record::Metadata(m) if m.name == "rosbag2" => {}
            Record::Metadata(m) => items.push(Item::Metadata(m)),
            Record::Chunk { header, data } => {
                let name = header.compression.clone();
                // Check the whole chunk (decompression, CRC, framing) before keeping any of it.
                let inner: std::result::Result<Vec<Item>, String> = mcap::read::ChunkReader::new(header, &data)
                    .map_err(|e| e.to_string())
                    .and_then(|reader| reader.map(|r| r.map_err(|e| e.to_string()).and_then(chunk_item)).collect());
                match inner {
                    Ok(v) => {
                        items = v;
                        rec.chunks_kept += 1;
                        compression.get_or_insert(name);
                    }
                    Err(e) => {
                        rec.stopped_at = bad(format!("chunk: {e}"));
                        break;
                    }
                }
            }
            Record::DataEnd(_) => {
                rec.was_complete = true;
                good_end = end;
                break;
            }
            Record::Footer(_)
            | Record::ChunkIndex(_)
            | Record::Statistics(_)
            | Record::SummaryOffset(_)
            | Record::MetadataIndex(_)
            | Record::AttachmentIndex(_) => {
                rec.stopped_at = bad(format!("summary record 0x{opcode:02x} before Data End"));
                break;
            }
            Record::Unknown { .. } => {}
        }
        if !items.is_empty() {
            let w = writer_for(&mut writer, output, compression.as_deref())?;
            for item in items {
                if matches!(item, Item::Message { .. }) {
                    rec.messages_kept += 1;
                }
                w.put(item)?;
            }
        }
        pos = end;
        good_end = end;
    }
    rec.bytes_dropped = if rec.was_complete { 0 } else { len - good_end };
    let w = writer_for(&mut writer, output, compression.as_deref())?;
    let (entry, topics) = w.finish()?;
    Ok((rec, entry, topics))
}

fn chunk_item(r: Record<'_>) -> std::result::Result<Item, String> {
    match r {
        Record::Schema { header, data } => {
            Ok(Item::Schema { id: header.id, name: header.name, encoding: header.encoding, data: data.into_owned() })
        }
        Record::Channel(c) => {
            Ok(Item::Channel { id: c.id, schema_id: c.schema_id, topic: c.topic, encoding: c.message_encoding, metadata: c.metadata })
        }
        Record::Message { header, data } => Ok(Item::Message { header, data: data.into_owned() }),
        other => Err(format!("record 0x{:02x} is not allowed in a chunk", other.opcode())),
    }
}

/// The compression named in a (partial) chunk record's header.
fn chunk_compression(chunk: &[u8]) -> Option<&str> {
    // start, end, uncompressed size (u64 ×3), crc (u32), compression (u32 length + text).
    let n = u32::from_le_bytes(chunk.get(28..32)?.try_into().ok()?) as usize;
    std::str::from_utf8(chunk.get(32..32 + n)?).ok()
}

/// The complete records at the front of a chunk cut off by the end of the file: zstd and
/// uncompressed chunks decode as far as their bytes go (lz4 frames are not salvaged).
fn salvage_chunk(chunk: &[u8]) -> Vec<Item> {
    let Some(compression) = chunk_compression(chunk) else { return Vec::new() };
    let start = 32 + compression.len() + 8; // + compressed size (u64)
    let Some(payload) = chunk.get(start..) else { return Vec::new() };
    let data = match compression {
        "" => payload.to_vec(),
        "zstd" => {
            let mut out = Vec::new();
            if let Ok(mut d) = zstd::stream::read::Decoder::new(payload) {
                // Read until the decoder runs out of input: everything before the cut.
                let mut buf = [0u8; 64 << 10];
                loop {
                    match d.read(&mut buf) {
                        Ok(0) | Err(_) => break,
                        Ok(k) => out.extend_from_slice(&buf[..k]),
                    }
                }
            }
            out
        }
        _ => return Vec::new(),
    };
    let mut items = Vec::new();
    let mut p = 0usize;
    while p + 9 <= data.len() {
        let opcode = data[p];
        let n = u64::from_le_bytes(data[p + 1..p + 9].try_into().expect("8 bytes")) as usize;
        let Some(body) = data.get(p + 9..p + 9 + n) else { break };
        match mcap::read::parse_record(opcode, body).map_err(|e| e.to_string()).and_then(chunk_item) {
            Ok(item) => items.push(item),
            Err(_) => break,
        }
        p += 9 + n;
    }
    items
}

/// The recovered file being written, with the original schema and channel ids.
struct Out {
    path: PathBuf,
    w: mcap::Writer<std::io::BufWriter<File>>,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, (String, String, String)>,
    counts: BTreeMap<u16, u64>,
    start: u64,
    end: u64,
    messages: u64,
}

fn writer_for<'a>(slot: &'a mut Option<Out>, path: &Path, compression: Option<&str>) -> Result<&'a mut Out> {
    if slot.is_none() {
        let compression = match compression {
            Some("lz4") => Compression::Lz4,
            Some("") => Compression::None,
            _ => Compression::Zstd,
        };
        let file = File::options().write(true).create_new(true).open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                BagError::OutputExists { path: path.to_path_buf() }
            } else {
                BagError::Io { path: path.to_path_buf(), what: "create", source: e }
            }
        })?;
        let opts = WriterOptions { compression, ..WriterOptions::default() };
        let w = mcap_options(&opts).create(std::io::BufWriter::with_capacity(256 << 10, file)).map_err(mcap_err(path))?;
        *slot = Some(Out {
            path: path.to_path_buf(),
            w,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: BTreeMap::new(),
            start: u64::MAX,
            end: 0,
            messages: 0,
        });
    }
    Ok(slot.as_mut().expect("set above"))
}

impl Out {
    fn put(&mut self, item: Item) -> Result<()> {
        let path = &self.path;
        match item {
            Item::Schema { id, name, encoding, data } => {
                if !self.schemas.contains_key(&id) {
                    self.w.add_schema_with_id(id, &name, &encoding, &data).map_err(mcap_err(path))?;
                    self.schemas.insert(id, name);
                }
            }
            Item::Channel { id, schema_id, topic, encoding, metadata } => {
                if !self.channels.contains_key(&id) {
                    self.w.add_channel_with_id(id, schema_id, &topic, &encoding, &metadata).map_err(mcap_err(path))?;
                    let type_name = self.schemas.get(&schema_id).cloned().unwrap_or_default();
                    let qos = metadata.get("offered_qos_profiles").cloned().unwrap_or_default();
                    self.channels.insert(id, (topic, type_name, qos));
                }
            }
            Item::Message { header, data } => {
                if !self.channels.contains_key(&header.channel_id) {
                    // A message whose channel record was lost cannot be described; skip it.
                    return Ok(());
                }
                self.w.write_to_known_channel(&header, &data).map_err(mcap_err(path))?;
                *self.counts.entry(header.channel_id).or_default() += 1;
                self.start = self.start.min(header.log_time);
                self.end = self.end.max(header.log_time);
                self.messages += 1;
            }
            Item::Metadata(m) => self.w.write_metadata(&m).map_err(mcap_err(path))?,
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(FileEntry, Vec<TopicInfo>)> {
        let (start, end) = if self.messages == 0 { (0, 0) } else { (self.start, self.end) };
        let entry = FileEntry {
            name: self.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
            starting_time_ns: start,
            duration_ns: end - start,
            message_count: self.messages,
        };
        let mut ids: Vec<&u16> = self.channels.keys().collect();
        ids.sort();
        let topics: Vec<TopicInfo> = ids
            .into_iter()
            .map(|id| {
                let (topic, type_name, qos) = &self.channels[id];
                TopicInfo {
                    name: topic.clone(),
                    type_name: type_name.clone(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: qos.clone(),
                    message_count: self.counts.get(id).copied().unwrap_or(0),
                }
            })
            .collect();
        let with_hash: Vec<(TopicInfo, String)> = topics.iter().cloned().map(|t| (t, String::new())).collect();
        let serialized = metadata_text(std::slice::from_ref(&entry), &with_hash, false);
        let record =
            mcap::records::Metadata { name: "rosbag2".into(), metadata: BTreeMap::from([("serialized_metadata".to_string(), serialized)]) };
        self.w.write_metadata(&record).map_err(mcap_err(&self.path))?;
        self.w.finish().map_err(mcap_err(&self.path))?;
        Ok((entry, topics))
    }
}
