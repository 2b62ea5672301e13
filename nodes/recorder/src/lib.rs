//! furuta-recorder: every topic of a run into a rosbag2 bag of MCAP files, on the `mcap` crate,
//! written as rosbag2's MCAP storage writes them, so `ros2 bag info/play`, Foxglove, PlotJuggler,
//! rosbags and our replay tools read them. What is ours is only what rosbag2 adds to MCAP:
//! metadata.yaml, the QoS YAML of each channel, the `.msg` schema texts (given by the caller) and
//! the `rosbag2` / `serialized_metadata` record.
//!
//! - [`BagWriter`]: `<dir>/<bag>_0.mcap` (split into `_1`, `_2` … by size or duration) +
//!   `<dir>/metadata.yaml`; chunked (zstd, lz4 or none), each closed chunk handed to the OS at
//!   once, so a SIGKILL loses at most the open chunk.
//! - [`BackgroundWriter`]: the same on a thread of its own, which the recorder node uses, so the
//!   graph's thread only copies each message into a batch.
//! - [`recover`]: a new bag from a killed recorder's or a damaged bag, keeping every complete
//!   chunk and the complete messages of a cut-off zstd chunk; the input is only read.
//! - [`info`] / [`BagInfo`]: what `ros2 bag info` shows.
//! - [`BagReader`]: messages in log-time order through the indexes, by topic and time.
//! - [`TopicFilter`]: include/exclude by name and regex, as `ros2 bag record`.
//!
//! Payloads must already start with the CDR encapsulation header `00 01 00 00`.

mod background;
mod error;
mod filter;
pub mod node;
mod reader;
mod recover;
mod writer;
mod yaml;

pub use background::BackgroundWriter;
pub use error::{BagError, Result};
pub use filter::TopicFilter;
pub use reader::{BagInfo, BagReader, ChannelInfo, Message, Messages, ReadFilter, TopicInfo, bag_files, info};
pub use recover::{FileRecovery, RecoverReport, default_recovery_output, recover};
pub use writer::{BagWriter, ChannelId, Compression, LIBRARY, WriterOptions};
pub use yaml::{qos_from_yaml, qos_to_yaml};
