//! Typed defects (what the decoder found wrong with the input) and client errors.

use crate::checksum::CrcMode;
use crate::message::MessageKind;

/// Something wrong with the byte stream or a message. Each variant has a counter in
/// [`crate::DecoderStats`]. Whether the affected frame was still delivered is stated per
/// variant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Defect {
    /// Bytes before the start of a message that belong to no message (dropped).
    #[error("dropped {bytes} bytes of garbage before a message")]
    Garbage {
        /// Bytes dropped.
        bytes: usize,
    },
    /// The start of a message whose end never came: a new message began first (dropped).
    #[error("dropped a truncated message of {bytes} bytes")]
    TruncatedMessage {
        /// Bytes dropped.
        bytes: usize,
    },
    /// A frame grew past the maximum message size without a terminating NUL. Its bytes are
    /// skipped up to the next NUL.
    #[error(
        "frame of at least {len} bytes exceeds the maximum of {max} bytes; skipped to the next NUL"
    )]
    FrameTooLong {
        /// Bytes seen so far when the limit was hit.
        len: usize,
        /// The configured limit.
        max: usize,
    },
    /// Bytes skipped after a [`Defect::FrameTooLong`], reported when the NUL arrives.
    #[error("skipped {bytes} bytes of an oversized frame")]
    OversizedSkipped {
        /// Bytes skipped after the limit was hit, including the NUL.
        bytes: usize,
    },
    /// A NUL-terminated frame that does not end in `}` `\r\n` and 4 hex digits (dropped).
    #[error("frame of {len} bytes does not end in \"}}\\r\\n\" + 4 hex digits + NUL")]
    BadTrailer {
        /// Frame length without the NUL.
        len: usize,
    },
    /// A frame with a valid trailer but no complete JSON object ending at it (dropped).
    #[error("frame of {len} bytes holds no complete JSON object")]
    NoMessage {
        /// Frame length without the NUL.
        len: usize,
    },
    /// The checksum field does not match the checksum computed under the configured mode.
    /// The frame is delivered anyway under [`crate::MismatchPolicy::Deliver`] (the default).
    #[error("checksum mismatch ({mode}): frame says {expected:04X}, computed {computed:04X}{}", if *.delivered { ", frame delivered" } else { ", frame dropped" })]
    ChecksumMismatch {
        /// The value in the frame.
        expected: u16,
        /// The value computed over the frame.
        computed: u16,
        /// The mode used.
        mode: CrcMode,
        /// Whether the frame was still delivered.
        delivered: bool,
    },
    /// The JSON did not parse into a message (dropped).
    #[error("invalid JSON at line {line} column {column}: {reason}")]
    InvalidJson {
        /// Line of the error.
        line: usize,
        /// Column of the error.
        column: usize,
        /// serde_json's description.
        reason: String,
    },
    /// The JSON object has no `message type` (dropped).
    #[error("message has no \"message type\"")]
    MissingMessageType,
    /// A number that is valid JSON but does not fit its field (`"channel": 300`,
    /// `"size": 1e308`, a strain beyond f32's range): the message is dropped.
    #[error("{kind} message: {field:?} is {value}, expected {expected}")]
    OutOfRange {
        /// Message kind.
        kind: MessageKind,
        /// JSON key (with its index in an array).
        field: String,
        /// The number as sent (after JSON parsing).
        value: String,
        /// What the field accepts.
        expected: &'static str,
    },
    /// A number beyond f64's range (`1e400`): valid JSON that no field can hold (dropped).
    #[error("number out of range at line {line} column {column}")]
    NumberOutOfRange {
        /// Line of the number.
        line: usize,
        /// Column of the number.
        column: usize,
    },
    /// A metadata message whose sensor layout is refused (too many gauges, a sum that would
    /// wrap, a bad pitch, a duplicate channel): dropped, so the previous layout stays.
    #[error("metadata dropped: {0}")]
    InvalidMetadata(LayoutError),
    /// A `message type` this crate does not know (dropped).
    #[error("unknown message type {message_type:?}")]
    UnknownMessageType {
        /// The value (first 64 characters).
        message_type: String,
    },
    /// A required field is absent (dropped).
    #[error("{kind} message lacks the field {field:?}")]
    MissingField {
        /// Message kind.
        kind: MessageKind,
        /// JSON key.
        field: &'static str,
    },
    /// A `message version` other than 1 or 2; the message is decoded and delivered anyway.
    #[error("{kind} message has unknown version {version} (1 and 2 known); delivered anyway")]
    UnknownVersion {
        /// Message kind.
        kind: MessageKind,
        /// The version sent.
        version: u32,
    },
    /// A channel outside 1..=8 (dropped).
    #[error("{kind} message for channel {channel}, outside 1..=8")]
    InvalidChannel {
        /// Message kind.
        kind: MessageKind,
        /// The channel sent.
        channel: u8,
    },
    /// `number of gages` differs from the length of `data` (dropped).
    #[error("{kind} on channel {channel}: \"number of gages\" says {declared}, data has {found}")]
    GaugeCountMismatch {
        /// Message kind.
        kind: MessageKind,
        /// Channel.
        channel: u8,
        /// Sequence number (0 for tare).
        sequence: u32,
        /// `number of gages`.
        declared: u64,
        /// `data.len()`.
        found: usize,
    },
    /// `quality factor` has a different length than `data` (dropped).
    #[error(
        "measurement {sequence} on channel {channel}: data has {data} values, quality factor {quality}"
    )]
    QualityCountMismatch {
        /// Channel.
        channel: u8,
        /// Sequence number.
        sequence: u32,
        /// `data.len()`.
        data: usize,
        /// `quality factor` length.
        quality: usize,
    },
    /// A measurement with empty `data` (the ODiSI sometimes sends these): skipped. It still
    /// counts for sequence tracking.
    #[error("measurement {sequence} on channel {channel} has empty data; skipped")]
    EmptyData {
        /// Channel.
        channel: u8,
        /// Sequence number.
        sequence: u32,
    },
    /// The sequence number jumped forward: `missing` messages were lost (across the u32 wrap).
    /// The message itself is delivered.
    #[error(
        "sequence gap on channel {channel}: expected {expected}, got {got} ({missing} missing)"
    )]
    SequenceGap {
        /// Channel (0 when sequences are tracked across channels).
        channel: u8,
        /// Expected sequence number.
        expected: u32,
        /// Received sequence number.
        got: u32,
        /// Messages missing.
        missing: u32,
    },
    /// The sequence number went backwards or repeated (interrogator restarted or a
    /// duplicate). The message is delivered and tracking restarts from it.
    #[error("sequence went back on channel {channel}: expected {expected}, got {got}")]
    SequenceBackwards {
        /// Channel (0 when sequences are tracked across channels).
        channel: u8,
        /// Expected sequence number.
        expected: u32,
        /// Received sequence number.
        got: u32,
    },
    /// A measurement's gauge count differs from the count in the cached metadata for its
    /// channel. The measurement is delivered (positions cannot be mapped).
    #[error("measurement on channel {channel} has {measurement} gauges, metadata says {metadata}")]
    LayoutMismatch {
        /// Channel.
        channel: u8,
        /// Gauges per the metadata.
        metadata: usize,
        /// Gauges in the measurement.
        measurement: usize,
    },
}

/// Why a sensor layout (metadata `sensors[]`) is refused. Each names the channel and field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// More gauges than [`crate::message::MAX_GAUGES_PER_CHANNEL`] (one segment, or the sum
    /// with the named gauges and the segments before it).
    #[error("channel {channel}: {field} = {count} exceeds the limit of {max} gauges per channel")]
    TooManyGauges {
        /// Channel.
        channel: u8,
        /// What was counted, e.g. `segments[1].size`.
        field: String,
        /// The count (up to the point where it passed the limit).
        count: u128,
        /// The limit.
        max: usize,
    },
    /// A gauge pitch that is not finite and > 0 on a layout with segments.
    #[error("channel {channel}: \"gage pitch (mm)\" is {value}, expected a finite number > 0")]
    Pitch {
        /// Channel.
        channel: u8,
        /// The pitch sent.
        value: f64,
    },
    /// A gauge position that is infinite (a huge location, or location + size × pitch).
    #[error("channel {channel}: {field} is {value}, not a finite position")]
    NonFinitePosition {
        /// Channel.
        channel: u8,
        /// Which position.
        field: String,
        /// The value.
        value: f64,
    },
    /// Two sensors with the same channel.
    #[error("channel {channel} is listed twice in \"sensors\"")]
    DuplicateChannel {
        /// Channel.
        channel: u8,
    },
}

/// Errors of the simulator shell (the client reports connection problems as
/// [`crate::ClientEvent`]s and keeps reconnecting).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A socket operation failed.
    #[error("{op} {addr}: {source}")]
    Io {
        /// What was being done ("connect to", "bind", ...).
        op: &'static str,
        /// The address.
        addr: String,
        /// The I/O error.
        source: std::io::Error,
    },
}
