//! Reading bags through the `mcap` crate: summaries, indexed reads (by topic and log time, in
//! log-time order) over every file of a bag directory, metadata records, and [`info`].

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};

use crate::error::{BagError, Result, io, mcap_err};

pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The MCAP files of a bag: a file path as is; a directory's files as its metadata.yaml lists them
/// (`relative_file_paths`), else its `*.mcap` files in split order (`bag_2` before `bag_10`).
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        if !path.exists() {
            return Err(BagError::Io {
                path: path.to_path_buf(),
                what: "open",
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        return Ok(vec![path.to_path_buf()]);
    }
    if let Ok(yaml) = std::fs::read_to_string(path.join("metadata.yaml")) {
        let listed = listed_files(&yaml);
        if !listed.is_empty() && listed.iter().all(|f| path.join(f).is_file()) {
            return Ok(listed.iter().map(|f| path.join(f)).collect());
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io(path, "list bag directory"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort_by_key(|p| {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let n = stem.rsplit('_').next().and_then(|n| n.parse::<u64>().ok()).unwrap_or(u64::MAX);
        (stem.rsplit_once('_').map(|(a, _)| a.to_string()).unwrap_or(stem.clone()), n, stem)
    });
    if files.is_empty() {
        return Err(BagError::NoBagFile { path: path.to_path_buf() });
    }
    Ok(files)
}

/// `relative_file_paths` of a metadata.yaml.
fn listed_files(yaml: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside = false;
    for line in yaml.lines() {
        let t = line.trim();
        if t == "relative_file_paths:" {
            inside = true;
            continue;
        }
        if inside {
            match t.strip_prefix("- ") {
                Some(v) => out.push(v.trim().trim_matches('"').to_string()),
                None => break,
            }
        }
    }
    out
}

/// A topic as recorded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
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

/// Which messages to read: topics (None: all) and a log-time range [start, end).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadFilter {
    pub topics: Option<Vec<String>>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
}

impl ReadFilter {
    pub fn topics<S: Into<String>>(topics: impl IntoIterator<Item = S>) -> Self {
        Self { topics: Some(topics.into_iter().map(Into::into).collect()), ..Self::default() }
    }
}

/// One file of a bag, through its summary.
struct FileIndex {
    path: PathBuf,
    len: u64,
    library: String,
    summary: mcap::Summary,
    /// This file's channel id → the bag's channel.
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
}

/// Reads a finished bag (an MCAP file, or a bag directory of one or more split files) through the
/// files' summaries.
pub struct BagReader {
    path: PathBuf,
    files: Vec<FileIndex>,
    /// Every topic, in the order first seen.
    channels: Vec<Arc<ChannelInfo>>,
}

impl fmt::Debug for BagReader {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BagReader").field("path", &self.path).field("files", &self.files.len()).finish()
    }
}

/// The summary of one MCAP file; a file without footer and summary (a killed recorder) is refused
/// with [`BagError::Truncated`].
pub(crate) fn read_summary(path: &Path) -> Result<(mcap::Summary, u64, String)> {
    let mut f = File::open(path).map_err(io(path, "open"))?;
    let len = f.metadata().map_err(io(path, "stat"))?.len();
    let mut head = [0u8; 8];
    if len < 8 || f.read_exact(&mut head).is_err() || &head != MAGIC {
        return Err(BagError::NotMcap { path: path.to_path_buf() });
    }
    let mut tail = [0u8; 8];
    f.seek(SeekFrom::Start(len.saturating_sub(8))).map_err(io(path, "seek"))?;
    if len < 8 + 37 || f.read_exact(&mut tail).is_err() || &tail != MAGIC {
        return Err(BagError::Truncated {
            path: path.to_path_buf(),
            offset: len,
            len,
            what: "no footer and closing magic at the end".into(),
        });
    }
    let library = header_library(&mut f, path).unwrap_or_default();
    f.seek(SeekFrom::Start(0)).map_err(io(path, "seek"))?;
    let mut reader = SummaryReader::new_with_options(mcap::sans_io::summary_reader::SummaryReaderOptions::default().with_file_size(len));
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| BagError::Corrupt { path: path.to_path_buf(), offset: 0, what: format!("summary: {e}") })? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = f.read(reader.insert(need)).map_err(io(path, "read"))?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(f.seek(to).map_err(io(path, "seek"))?),
        }
    }
    let summary =
        reader.finish().ok_or_else(|| BagError::Corrupt { path: path.to_path_buf(), offset: 0, what: "no summary section".into() })?;
    Ok((summary, len, library))
}

fn header_library(f: &mut File, path: &Path) -> Result<String> {
    f.seek(SeekFrom::Start(8)).map_err(io(path, "seek"))?;
    let mut prefix = [0u8; 9];
    f.read_exact(&mut prefix).map_err(io(path, "read header"))?;
    let n = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes")).min(1 << 16) as usize;
    let mut body = vec![0; n];
    f.read_exact(&mut body).map_err(io(path, "read header"))?;
    match mcap::read::parse_record(prefix[0], &body) {
        Ok(mcap::records::Record::Header(h)) => Ok(h.library),
        _ => Ok(String::new()),
    }
}

impl BagReader {
    /// Opens a finished bag: a file, or a bag directory (all of its files).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let mut files = Vec::new();
        let mut channels: Vec<Arc<ChannelInfo>> = Vec::new();
        for file in bag_files(&path)? {
            let (summary, len, library) = read_summary(&file)?;
            let mut ids: Vec<u16> = summary.channels.keys().copied().collect();
            ids.sort();
            let mut map = BTreeMap::new();
            for id in ids {
                let c = &summary.channels[&id];
                let info = ChannelInfo {
                    topic: c.topic.clone(),
                    type_name: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    schema_text: c.schema.as_ref().map(|s| String::from_utf8_lossy(&s.data).into_owned()).unwrap_or_default(),
                    message_encoding: c.message_encoding.clone(),
                    offered_qos_profiles: c.metadata.get("offered_qos_profiles").cloned().unwrap_or_default(),
                };
                let shared = match channels.iter().find(|k| k.topic == info.topic) {
                    Some(k) if **k == info => k.clone(),
                    Some(_) => {
                        return Err(BagError::Corrupt {
                            path: file.clone(),
                            offset: 0,
                            what: format!("topic {} has another type, schema or QoS than in the bag's earlier files", info.topic),
                        });
                    }
                    None => {
                        let k = Arc::new(info);
                        channels.push(k.clone());
                        k
                    }
                };
                map.insert(id, shared);
            }
            files.push(FileIndex { path: file, len, library, summary, channels: map });
        }
        Ok(Self { path, files, channels })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The bag's MCAP files, in order.
    pub fn files(&self) -> Vec<&Path> {
        self.files.iter().map(|f| f.path.as_path()).collect()
    }

    pub fn channels(&self) -> impl Iterator<Item = &Arc<ChannelInfo>> {
        self.channels.iter()
    }

    /// The MCAP Metadata records (name, map) of the first file, in file order; includes rosbag2's
    /// `rosbag2` record. (Every split file repeats the run's records.)
    pub fn metadata(&self) -> Result<Vec<(String, BTreeMap<String, String>)>> {
        let Some(first) = self.files.first() else { return Ok(Vec::new()) };
        let path = &first.path;
        let mut f = File::open(path).map_err(io(path, "open"))?;
        let mut out = Vec::new();
        let mut indexes = first.summary.metadata_indexes.clone();
        indexes.sort_by_key(|m| m.offset);
        for m in &indexes {
            let corrupt = |what: String| BagError::Corrupt { path: path.clone(), offset: m.offset, what };
            if m.offset.checked_add(m.length).is_none_or(|e| e > first.len) || m.length < 9 {
                return Err(corrupt("metadata index points past the end of the file".into()));
            }
            f.seek(SeekFrom::Start(m.offset)).map_err(io(path, "seek"))?;
            let mut b = vec![0; m.length as usize];
            f.read_exact(&mut b).map_err(io(path, "read"))?;
            match mcap::read::parse_record(b[0], &b[9..]) {
                Ok(mcap::records::Record::Metadata(md)) => out.push((md.name, md.metadata)),
                Ok(_) => return Err(corrupt("metadata index points at another record".into())),
                Err(e) => return Err(corrupt(e.to_string())),
            }
        }
        Ok(out)
    }

    /// One metadata record by name (the first file's).
    pub fn metadata_record(&self, name: &str) -> Result<Option<BTreeMap<String, String>>> {
        Ok(self.metadata()?.into_iter().find(|(n, _)| n == name).map(|(_, m)| m))
    }

    /// All messages in log-time order (ties in file order).
    pub fn messages(&self) -> Result<Messages<'_>> {
        self.read(&ReadFilter::default())
    }

    /// The messages the filter selects, in log-time order, through the chunk and message indexes
    /// (chunks without a selected topic or outside the time range are not read).
    pub fn read(&self, filter: &ReadFilter) -> Result<Messages<'_>> {
        Ok(Messages { reader: self, filter: filter.clone(), file: 0, current: None, failed: false })
    }

    fn open_file(&self, i: usize, filter: &ReadFilter) -> Result<FileMessages> {
        let fi = &self.files[i];
        let mut options = IndexedReaderOptions::new();
        if let Some(topics) = &filter.topics {
            let present: HashSet<&str> = fi.channels.values().map(|c| c.topic.as_str()).collect();
            options = options.include_topics(topics.iter().filter(|t| present.contains(t.as_str())).cloned());
        }
        if let Some(start) = filter.start_ns {
            options = options.starting_at(start);
        }
        if let Some(end) = filter.end_ns {
            options = options.ending_before(end);
        }
        let reader = IndexedReader::new_with_options(&fi.summary, options).map_err(mcap_err(&fi.path))?;
        let file = File::open(&fi.path).map_err(io(&fi.path, "open"))?;
        Ok(FileMessages { reader, file, buffer: Vec::new() })
    }
}

struct FileMessages {
    reader: IndexedReader,
    file: File,
    buffer: Vec<u8>,
}

/// Iterator over a bag's messages; see [`BagReader::read`].
pub struct Messages<'a> {
    reader: &'a BagReader,
    filter: ReadFilter,
    file: usize,
    current: Option<FileMessages>,
    failed: bool,
}

impl fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Messages").field("file", &self.file).finish()
    }
}

impl Messages<'_> {
    fn next_inner(&mut self) -> Result<Option<Message>> {
        loop {
            if self.current.is_none() {
                if self.file >= self.reader.files.len() {
                    return Ok(None);
                }
                // A filter of topics this file lacks reads nothing: skip it.
                let fi = &self.reader.files[self.file];
                let wanted = self.filter.topics.as_ref().is_none_or(|t| fi.channels.values().any(|c| t.contains(&c.topic)));
                if !wanted {
                    self.file += 1;
                    continue;
                }
                self.current = Some(self.reader.open_file(self.file, &self.filter)?);
            }
            let fi = &self.reader.files[self.file];
            let cur = self.current.as_mut().expect("opened above");
            let event = cur.reader.next_event();
            let Some(event) = event else {
                self.current = None;
                self.file += 1;
                continue;
            };
            let corrupt = |what: String| BagError::Corrupt { path: fi.path.clone(), offset: 0, what };
            match event.map_err(|e| corrupt(e.to_string()))? {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    if offset.checked_add(length as u64).is_none_or(|e| e > fi.len) {
                        return Err(BagError::Corrupt {
                            path: fi.path.clone(),
                            offset,
                            what: format!("chunk index points past the end of the file ({} bytes)", fi.len),
                        });
                    }
                    cur.file.seek(SeekFrom::Start(offset)).map_err(io(&fi.path, "seek"))?;
                    cur.buffer.resize(length, 0);
                    cur.file.read_exact(&mut cur.buffer).map_err(io(&fi.path, "read"))?;
                    cur.reader.insert_chunk_record_data(offset, &cur.buffer).map_err(|e| BagError::Corrupt {
                        path: fi.path.clone(),
                        offset,
                        what: format!("chunk: {e}"),
                    })?;
                }
                IndexedReadEvent::Message { header, data } => {
                    let channel = fi
                        .channels
                        .get(&header.channel_id)
                        .cloned()
                        .ok_or_else(|| corrupt(format!("message on unknown channel {}", header.channel_id)))?;
                    return Ok(Some(Message {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.to_vec(),
                    }));
                }
            }
        }
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<Message>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.next_inner() {
            Ok(Some(m)) => Some(Ok(m)),
            Ok(None) => None,
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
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
    /// The bag (directory or file) as named.
    pub path: PathBuf,
    pub files: Vec<PathBuf>,
    pub size_bytes: u64,
    pub message_count: u64,
    /// Log time of the first and last message (ns); both 0 for an empty bag.
    pub start_ns: u64,
    pub end_ns: u64,
    /// Chunk compressions in use, e.g. `zstd`, `lz4`, `` (none); comma-separated if mixed.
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

/// Describes a finished bag (file or directory) from its summaries.
pub fn info(path: impl AsRef<Path>) -> Result<BagInfo> {
    let r = BagReader::open(path)?;
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let (mut messages, mut start, mut end, mut chunks) = (0u64, u64::MAX, 0u64, 0u64);
    let mut compression: Vec<String> = Vec::new();
    for f in &r.files {
        let stats = match &f.summary.stats {
            Some(s) => s.clone(),
            None => {
                return Err(BagError::Corrupt { path: f.path.clone(), offset: 0, what: "summary has no statistics record".into() });
            }
        };
        messages += stats.message_count;
        if stats.message_count > 0 {
            start = start.min(stats.message_start_time);
            end = end.max(stats.message_end_time);
        }
        for (id, n) in &stats.channel_message_counts {
            if let Some(c) = f.channels.get(id) {
                *counts.entry(c.topic.clone()).or_default() += n;
            }
        }
        chunks += f.summary.chunk_indexes.len() as u64;
        compression.extend(f.summary.chunk_indexes.iter().map(|c| c.compression.clone()).filter(|c| !c.is_empty()));
    }
    compression.sort();
    compression.dedup();
    if messages == 0 {
        start = 0;
    }
    Ok(BagInfo {
        path: r.path.clone(),
        files: r.files.iter().map(|f| f.path.clone()).collect(),
        size_bytes: r.files.iter().map(|f| f.len).sum(),
        message_count: messages,
        start_ns: start,
        end_ns: end,
        compression: compression.join(","),
        chunk_count: chunks,
        library: r.files.first().map(|f| f.library.clone()).unwrap_or_default(),
        topics: r
            .channels
            .iter()
            .map(|c| TopicInfo {
                name: c.topic.clone(),
                type_name: c.type_name.clone(),
                serialization_format: c.message_encoding.clone(),
                offered_qos_profiles: c.offered_qos_profiles.clone(),
                message_count: counts.get(&c.topic).copied().unwrap_or(0),
            })
            .collect(),
    })
}

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let compression = if self.compression.is_empty() { "none" } else { &self.compression };
        writeln!(f)?;
        for (i, file) in self.files.iter().enumerate() {
            let name = file.file_name().map(|n| n.to_string_lossy()).unwrap_or_default();
            writeln!(f, "{}{name}", if i == 0 { "Files:             " } else { "                   " })?;
        }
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
    let (y, m, d, hour, minute, second) = furuta_msgs::Time::utc_civil(ns / 1_000_000_000);
    const MON: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
    format!("{} {d:>2} {y} {hour:02}:{minute:02}:{second:02}.{:09}", MON[(m - 1) as usize], ns % 1_000_000_000)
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

    #[test]
    fn listed_files_of_metadata_yaml() {
        let y = "rosbag2_bagfile_information:\n  relative_file_paths:\n    - \"bag_0.mcap\"\n    - \"bag_1.mcap\"\n  files:\n";
        assert_eq!(listed_files(y), vec!["bag_0.mcap", "bag_1.mcap"]);
    }
}
