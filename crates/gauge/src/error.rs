//! Error types of the gauge crate.

use std::time::Duration;

use crate::codec::GaugeErrorCode;

/// A line from the gauge that is not a valid reply to what was asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplyError {
    /// The gauge answered with a GCL2 error code (`*10`, `*11`, `*12`, `*22`, or another `*NN`).
    #[error("gauge replied with error {code}")]
    Gauge {
        /// The code the gauge sent.
        code: GaugeErrorCode,
    },
    /// The number part is not `[+-]digits[.digits]`.
    #[error("reply value {text:?} is not a decimal number")]
    BadNumber {
        /// The offending text.
        text: String,
    },
    /// The number has more digits than any gauge prints.
    #[error("reply value has {digits} digits, at most {max} are accepted")]
    NumberTooLong {
        /// Digits seen so far.
        digits: usize,
        /// The limit.
        max: usize,
    },
    /// The text after the value is not a known force unit.
    #[error("unknown unit {unit:?} in reply {line:?}")]
    UnknownUnit {
        /// The unit token.
        unit: String,
        /// The whole line.
        line: String,
    },
    /// An empty line where a value was expected.
    #[error("empty line where a reading was expected")]
    Empty,
    /// More than a value and a unit.
    #[error("reply {line:?} has {tokens} tokens, expected a value and an optional unit")]
    TooManyTokens {
        /// The line.
        line: String,
        /// How many whitespace-separated tokens it has.
        tokens: usize,
    },
    /// A reading beyond the configured plausible range (a misread unit or a corrupt line).
    #[error("reading {force_n} N is beyond the plausible range of ±{limit_n} N")]
    OutOfRange {
        /// The reading, converted to newtons.
        force_n: f64,
        /// The limit from the configuration (capacity × overload factor).
        limit_n: f64,
    },
    /// The reply carries a unit, but not the one the driver selected.
    #[error("reply is in {got}, the gauge was set to {expected}")]
    UnexpectedUnit {
        /// The unit the driver selected.
        expected: crate::Unit,
        /// The unit in the reply.
        got: crate::Unit,
    },
}

/// A framing problem on the byte stream from the gauge.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// No line terminator within the length limit; the bytes up to the next terminator are dropped.
    #[error("line of at least {len} bytes without terminator, limit {max}")]
    LineTooLong {
        /// Bytes accumulated when the limit was hit.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A line with bytes that are not printable ASCII (line noise, wrong baud rate).
    #[error("line contains {count} non-ASCII or control bytes (first 0x{first:02x})")]
    NotAscii {
        /// How many bad bytes.
        count: usize,
        /// The first bad byte.
        first: u8,
    },
}

/// A command the codec cannot encode or the simulator cannot parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// Not a GCL2 command (the gauge answers `*10`).
    #[error("illegal command {text:?}")]
    Illegal {
        /// The command text.
        text: String,
    },
    /// A known command with a specifier that is not a number (the gauge answers `*12`).
    #[error("invalid specifier in {text:?}")]
    InvalidSpecifier {
        /// The command text.
        text: String,
    },
    /// A known command with a number beyond its range (the gauge answers `*22`).
    #[error("value {value} too large in {text:?}, at most {max}")]
    ValueTooLarge {
        /// The command text.
        text: String,
        /// The number given.
        value: u64,
        /// The largest accepted.
        max: u64,
    },
}

/// Errors of the async driver.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The port failed.
    #[error("gauge port I/O failed: {0}")]
    Io(#[from] std::io::Error),
    /// Opening the serial port failed.
    #[error("cannot open gauge port {path}: {source}")]
    Open {
        /// What went wrong.
        source: tokio_serial::Error,
        /// The device path.
        path: String,
    },
    /// The port reached end of file (device unplugged, pty closed).
    #[error("gauge port closed")]
    Closed,
    /// No reply to a command during connect.
    #[error("no reply to {command:?} within {timeout:?}")]
    NoReply {
        /// The command sent.
        command: String,
        /// The wait.
        timeout: Duration,
    },
    /// A reply that could not be used during connect.
    #[error("reply to {command:?} unusable: {source}")]
    BadReply {
        /// The command sent.
        command: String,
        /// Why.
        source: ReplyError,
    },
    /// A framing problem during connect.
    #[error("bad line in reply to {command:?}: {source}")]
    Frame {
        /// The command sent.
        command: String,
        /// Why.
        source: FrameError,
    },
    /// The gauge identifies as something other than what the configuration expects.
    #[error("gauge model {got:?} does not match the expected {expected:?}")]
    WrongModel {
        /// The expected model (prefix).
        expected: String,
        /// What `RM` returned.
        got: String,
    },
    /// A setting the driver applied on connect did not take effect (read back with `LIST` or from
    /// the reply unit).
    #[error("gauge setting {setting} is {got:?} after setting it to {wanted:?}")]
    SettingNotApplied {
        /// Which setting (`unit`, `current filter`, ...).
        setting: &'static str,
        /// What the driver asked for.
        wanted: String,
        /// What the gauge reports.
        got: String,
    },
    /// The gauge rejected a setting command.
    #[error("gauge rejected {command:?} with {code}")]
    Rejected {
        /// The command.
        command: String,
        /// The error code.
        code: GaugeErrorCode,
    },
    /// Input never went quiet before connect: the gauge sends data unasked (automatic or
    /// continuous output enabled in its menu, or another program polling the same port).
    #[error(
        "gauge sent {lines} unsolicited lines and was not quiet within {waited:?}; turn off automatic output"
    )]
    Unsolicited {
        /// Lines discarded.
        lines: usize,
        /// How long the driver waited for quiet.
        waited: Duration,
    },
    /// The configuration is inconsistent.
    #[error("invalid gauge configuration: {0}")]
    Config(String),
    /// The driver task has stopped.
    #[error("gauge driver has stopped")]
    Stopped,
}
