//! furuta-recorder: every topic of a run into one MCAP file, written as rosbag2's MCAP storage
//! writes it, so `ros2 bag info/play`, Foxglove, PlotJuggler, rosbags and our replay tools read it.
//!
//! - [`BagWriter`]: `<dir>/<bag>_0.mcap` + `<dir>/metadata.yaml`; chunked (lz4 or none), each
//!   closed chunk handed to the OS at once, so a SIGKILL loses at most the open chunk.
//! - [`recover`]: rewrites a killed recorder's file, keeping every complete chunk.
//! - [`info`] / [`BagInfo`]: what `ros2 bag info` shows.
//! - [`BagReader`]: messages in log-time order, for replay.
//!
//! The writer takes schema text and CDR bytes as given (no dependency on the message crate):
//! payloads must already start with the CDR encapsulation header `00 01 00 00`.

mod error;
pub mod node;
mod reader;
mod records;
mod recover;
mod writer;
mod yaml;

pub use error::{BagError, Result};
pub use reader::{BagInfo, BagReader, ChannelInfo, Message, Messages, TopicInfo, info, resolve_bag_file};
pub use recover::{RecoverReport, recover};
pub use writer::{BagWriter, ChannelId, Compression, LIBRARY, WriterOptions};
pub use yaml::{Durability, History, Qos, Reliability};
