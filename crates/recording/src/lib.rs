//! MCAP recordings: ros2msg message types, CDR, writer, reader and dataset builder.

pub mod cdr;
pub mod error;
pub mod msg;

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
    Dataset, DatasetBuilder, DatasetOptions, LocationSource, RecordingReport, Regions,
    TruthLocation, build_dataset, gaussian_targets,
};
pub mod export;
pub use export::{TargetColumns, write_csv, write_parquet};
