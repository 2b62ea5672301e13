//! Turning the file of a killed recorder back into a valid bag.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use crate::error::{BagError, Result, io};
use crate::reader::{Event, resolve_bag_file, scan};
use crate::records::{self as rec, op};
use crate::writer::{Compression, McapCore, WriterOptions, write_metadata_yaml};

/// What [`recover`] kept and dropped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// The rewritten MCAP file (same path as the input).
    pub path: PathBuf,
    pub original_size: u64,
    pub messages_kept: u64,
    pub chunks_kept: u64,
    /// Bytes after the last complete, valid record of the data section (the lost open chunk).
    pub bytes_dropped: u64,
    /// The data section was whole (the file had been finished; only the summary was rebuilt).
    pub was_complete: bool,
    /// Why reading stopped before a Data End record, with the byte offset.
    pub stopped_at: Option<(u64, String)>,
}

/// Rewrites a truncated or damaged MCAP file (or the one in a bag directory) in place: every whole
/// chunk and metadata record up to the first damaged record is kept, then summary, footer and
/// `metadata.yaml` (next to the file) are written anew. Goes through `<file>.recovering` and a
/// rename, so the original stays untouched until the new file is complete.
pub fn recover(path: impl AsRef<Path>) -> Result<RecoverReport> {
    let file = resolve_bag_file(path.as_ref())?;
    let tmp = PathBuf::from(format!("{}.recovering", file.display()));
    let _ = std::fs::remove_file(&tmp); // left over from an interrupted recovery
    let compression = match first_chunk_compression(&file)?.as_deref() {
        Some("") => Compression::None,
        _ => Compression::Lz4,
    };
    let mut core = McapCore::create(&tmp, WriterOptions { compression, ..Default::default() })?;
    let mut messages = 0u64;
    let end = scan(&file, |ev| {
        match ev {
            Event::Schema(s) => core.add_schema(s)?,
            Event::Channel(c) => core.add_channel(c)?,
            Event::Message(m) => {
                core.write(m.channel_id, Some(m.sequence), m.log_time, m.publish_time, m.data)?;
                messages += 1;
            }
            // rosbag2's own record describes the whole bag: it is rebuilt on finish.
            Event::Metadata(name, _) if name == "rosbag2" => {}
            Event::Metadata(name, map) => core.write_metadata(&name, &map)?,
        }
        Ok(())
    });
    let end = match end {
        Ok(e) => e,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    core.finish()?;
    let file_name = file.file_name().unwrap().to_string_lossy().into_owned();
    let yaml = core.metadata_yaml(&file_name, true);
    drop(core);
    std::fs::rename(&tmp, &file).map_err(io(&file, "rename recovered file into place"))?;
    if let Some(dir) = file.parent() {
        write_metadata_yaml(if dir.as_os_str().is_empty() { Path::new(".") } else { dir }, &yaml)?;
    }
    let report = RecoverReport {
        path: file,
        original_size: end.file_len,
        messages_kept: messages,
        chunks_kept: end.chunks.len() as u64,
        bytes_dropped: if end.complete { 0 } else { end.file_len - end.good_end },
        was_complete: end.complete,
        stopped_at: end.stop,
    };
    tracing::info!(
        path = %report.path.display(),
        messages = report.messages_kept,
        chunks = report.chunks_kept,
        dropped_bytes = report.bytes_dropped,
        "recovered bag"
    );
    Ok(report)
}

/// The compression of the first chunk, found by hopping over record contents.
fn first_chunk_compression(path: &Path) -> Result<Option<String>> {
    let f = File::open(path).map_err(io(path, "open"))?;
    let len = f.metadata().map_err(io(path, "stat"))?.len();
    let mut r = BufReader::new(f);
    let mut magic = [0u8; 8];
    if r.read_exact(&mut magic).is_err() || &magic != rec::MAGIC {
        return Err(BagError::NotMcap { path: path.to_path_buf() });
    }
    let mut pos = 8u64;
    let mut prefix = [0u8; rec::RECORD_PREFIX];
    while pos + rec::RECORD_PREFIX as u64 <= len && r.read_exact(&mut prefix).is_ok() {
        let n = u64::from_le_bytes(prefix[1..].try_into().unwrap());
        if prefix[0] == op::CHUNK {
            let mut head = [0u8; 32];
            if r.read_exact(&mut head).is_err() {
                return Ok(None);
            }
            let clen = u32::from_le_bytes(head[28..32].try_into().unwrap()).min(64) as usize;
            let mut name = vec![0; clen];
            return Ok(r.read_exact(&mut name).ok().map(|_| String::from_utf8_lossy(&name).into_owned()));
        }
        pos += rec::RECORD_PREFIX as u64 + n;
        if r.seek(SeekFrom::Start(pos)).is_err() {
            break;
        }
    }
    Ok(None)
}
