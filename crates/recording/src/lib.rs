//! MCAP recordings: ros2msg message types, CDR, writer, reader and dataset builder.
//!
//! - [`msg`]: one Rust type per topic, CDR-encoded to match `ros/clf_msgs/msg/*.msg` (embedded
//!   as the `ros2msg` schemas), [`Topic`] for names, types and schemas.
//! - [`writer`]: [`RecordingWriter`], profile `ros2`, zstd chunks closed at least once a second.
//! - [`reader`]: [`RecordingReader`], streaming, reads truncated files up to the damage.
//! - [`recover()`]: rewrites a truncated recording into a valid one.
//! - [`dataset`]: fixed-rate samples, contact labels, Gaussian force targets; [`export`]: CSV and
//!   Parquet.
//!
#![doc = include_str!("../README.md")]

pub mod cdr;
pub mod error;
pub mod msg;
pub mod scene;
pub use scene::{SCENE_FRAME, Scene, SceneGeometry, VizMarker};

pub use error::{CdrError, RecordingError, Result};
pub use msg::*;
pub mod reader;
pub mod recover;
pub mod writer;

pub use reader::{
    ChannelInfo, MessageRef, Partial, ReadEnd, ReadFilter, RecordingReader, TimedMessage,
    read_topic,
};
pub use recover::{RecoverReport, recover, recovered_path};
pub use writer::{RecordingInfo, RecordingWriter, WriteSummary, WriterOptions};
pub mod dataset;
pub mod synth;
pub use dataset::{
    Dataset, DatasetBuilder, DatasetOptions, LocationSource, RecordingReport, TruthLocation,
    build_dataset,
};
pub mod export;
pub use export::{TargetColumns, write_csv, write_parquet};
pub mod mocap_location;
pub use mocap_location::MocapLocation;

/// The pairing rule of every stream sampled at another's times (the dataset builder's ticks,
/// `replay`'s and `infer`'s frames): the index of the latest item at or before `t_ns` in
/// `items`, sorted by `time_ns`; `None` when every item is later. Nothing is interpolated.
pub fn latest_at_or_before<T>(
    items: &[T],
    t_ns: u64,
    time_ns: impl Fn(&T) -> u64,
) -> Option<usize> {
    items.partition_point(|x| time_ns(x) <= t_ns).checked_sub(1)
}
