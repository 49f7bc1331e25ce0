//! Errors of the recording crate. Every error that concerns a file names it.

use std::path::PathBuf;

/// A CDR payload that does not decode as its message type.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum CdrError {
    #[error("payload of {len} bytes is shorter than the 4-byte CDR encapsulation header")]
    TooShort { len: usize },
    #[error("CDR encapsulation {header:02x?} is not little-endian plain CDR (00 01 00 00)")]
    UnsupportedEncapsulation { header: [u8; 4] },
    #[error("field `{field}` needs {needed} bytes at offset {offset} but the payload has {len}")]
    UnexpectedEnd {
        field: &'static str,
        offset: usize,
        needed: usize,
        len: usize,
    },
    #[error("field `{field}` claims {len} elements but only {remaining} bytes remain")]
    SequenceTooLong {
        field: &'static str,
        len: usize,
        remaining: usize,
    },
    #[error("field `{field}` is a bool with value {value} (must be 0 or 1)")]
    InvalidBool { field: &'static str, value: u8 },
    #[error("string field `{field}` does not end with NUL")]
    MissingNul { field: &'static str },
    #[error("string field `{field}` is not UTF-8")]
    InvalidUtf8 { field: &'static str },
    #[error("field `{field}` has {found} values, expected {expected}")]
    WrongLength {
        field: &'static str,
        expected: usize,
        found: usize,
    },
}

/// Errors from writing, reading, recovering and turning recordings into datasets.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: MCAP: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// The file ends (or turns unreadable) before its footer: everything before `offset` was read.
    #[error(
        "{path}: truncated or damaged at or before byte {offset} of {file_len} ({source}); \
         {messages_read} messages before it were read"
    )]
    Damaged {
        path: PathBuf,
        offset: u64,
        file_len: u64,
        messages_read: u64,
        #[source]
        source: mcap::McapError,
    },
    #[error("{path}: not an MCAP file (starts with {start:02x?})")]
    NotMcap { path: PathBuf, start: Vec<u8> },
    #[error(
        "{path}: topic {topic} has schema `{schema}` (encoding `{encoding}`), expected `{expected}`"
    )]
    UnknownSchema {
        path: PathBuf,
        topic: String,
        schema: String,
        encoding: String,
        expected: &'static str,
    },
    #[error("{path}: topic {topic} uses message encoding `{encoding}`, expected `cdr`")]
    UnsupportedEncoding {
        path: PathBuf,
        topic: String,
        encoding: String,
    },
    #[error("{path}: no messages on topic {topic}, which is needed for {needed_for}")]
    MissingTopic {
        path: PathBuf,
        topic: &'static str,
        needed_for: &'static str,
    },
    #[error(
        "{path}: strain frame {sequence} (t = {host_time_ns} ns) has {found} gauges, \
         {expected} were asked for (first gauge {first_gauge})"
    )]
    GaugeCountMismatch {
        path: PathBuf,
        sequence: u32,
        host_time_ns: u64,
        expected: usize,
        first_gauge: usize,
        found: usize,
    },
    #[error(
        "{path}: strain frame {sequence} has gauge pitch {found_mm} mm, the dataset has {expected_mm} mm"
    )]
    GaugePitchMismatch {
        path: PathBuf,
        sequence: u32,
        expected_mm: f32,
        found_mm: f32,
    },
    #[error("{path}: message {sequence} on {topic} at t = {log_time_ns} ns: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        sequence: u32,
        log_time_ns: u64,
        #[source]
        source: CdrError,
    },
    #[error(
        "{path}: message at t = {log_time_ns} ns is on channel {channel_id}, which was never declared"
    )]
    UnknownChannel {
        path: PathBuf,
        channel_id: u16,
        log_time_ns: u64,
    },
    #[error("{path}: nothing recoverable (no complete chunk or record after the header)")]
    NothingRecoverable { path: PathBuf },
    #[error("invalid option {option} = {value}: {reason}")]
    InvalidOption {
        option: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error("{path}: Parquet: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: parquet::errors::ParquetError,
    },
    #[error("dataset has {rows} rows but column {column} has {len} values")]
    RaggedDataset {
        column: &'static str,
        rows: usize,
        len: usize,
    },
}

impl RecordingError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        Self::Mcap {
            path: path.into(),
            source,
        }
    }
}

pub type Result<T, E = RecordingError> = std::result::Result<T, E>;
