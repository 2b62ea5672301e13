use std::path::PathBuf;

/// Everything the recorder library can fail with; each names the file and, for bad data, the byte.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{}: {what}: {source}", path.display())]
    Io { path: PathBuf, what: &'static str, source: std::io::Error },

    #[error("{}: corrupt MCAP at byte {offset}: {what}", path.display())]
    Corrupt { path: PathBuf, offset: u64, what: String },

    #[error(
        "{}: truncated MCAP, {what} at byte {offset} (file is {len} bytes; was the recorder killed? \
         `furuta bag recover` keeps every complete chunk)",
        path.display()
    )]
    Truncated { path: PathBuf, offset: u64, len: u64, what: String },

    #[error("{}: not an MCAP file (no MCAP magic at byte 0)", path.display())]
    NotMcap { path: PathBuf },

    #[error("{}: bag file already exists; pick a new bag name or directory", path.display())]
    AlreadyExists { path: PathBuf },

    #[error("{}: no MCAP file in bag directory", path.display())]
    NoBagFile { path: PathBuf },

    #[error("topic {topic:?} is already recorded (channel {id})")]
    DuplicateTopic { topic: String, id: u16 },

    #[error("type {type_name}: schema text differs from the one already recorded for it")]
    SchemaMismatch { type_name: String },

    #[error("no channel {id} in this bag (add_channel returns the ids)")]
    UnknownChannel { id: u16 },

    #[error("more than 65535 channels or schemas")]
    TooManyChannels,

    #[error("{}: MCAP: {source}", path.display())]
    Mcap { path: PathBuf, source: mcap::McapError },

    #[error("{}: already exists; recovery writes a new bag and keeps the damaged one, so name a new output", path.display())]
    OutputExists { path: PathBuf },

    #[error("{}: the bag writer thread stopped: {reason}", dir.display())]
    WriterStopped { dir: PathBuf, reason: String },

    #[error("topic pattern {pattern:?}: {reason}")]
    BadPattern { pattern: String, reason: String },
}

pub type Result<T, E = BagError> = std::result::Result<T, E>;

pub(crate) fn io<'a>(path: &'a std::path::Path, what: &'static str) -> impl FnOnce(std::io::Error) -> BagError + 'a {
    move |source| BagError::Io { path: path.to_path_buf(), what, source }
}

pub(crate) fn mcap_err(path: &std::path::Path) -> impl FnOnce(mcap::McapError) -> BagError + '_ {
    move |source| BagError::Mcap { path: path.to_path_buf(), source }
}
