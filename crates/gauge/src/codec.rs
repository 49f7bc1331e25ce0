//! Sans-IO GCL2 codec: commands, line framing, and reply parsing.
//!
//! Nothing here does I/O or reads a clock. The driver feeds received bytes into a
//! [`LineDecoder`] and parses the lines with [`parse_reading`] and friends; the simulator parses
//! commands with [`Command::parse`] and formats readings with [`format_reading`].

use std::collections::VecDeque;
use std::fmt;

use crate::error::{CommandError, FrameError, ReplyError};
use crate::units::{Decimal, Unit};

/// Default bound on a received line, in bytes without the terminator. The longest regular reply
/// is `LIST` (about 55 bytes in the manual's example); readings are about 10.
pub const DEFAULT_MAX_LINE: usize = 128;

/// Largest filter exponent: `FLTCn` / `FLTPn` average 2^n samples, n = 0..=10.
pub const MAX_FILTER: u8 = 10;

/// Largest auto-off time accepted by `AOFFn`, minutes.
pub const MAX_AUTO_OFF_MIN: u8 = 30;

/// What a reading command asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReadingKind {
    /// `?`: the displayed reading (depends on the mode).
    Displayed,
    /// `?C`: the current, real-time reading.
    Current,
    /// `?PT`: peak tension.
    PeakTension,
    /// `?PC`: peak compression.
    PeakCompression,
    /// `?ET`: the reading captured in external-trigger mode.
    ExternalTrigger,
    /// `?A`: the average-mode reading.
    Average,
}

/// Display mode (`CUR`, `PT`, `PC`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// `CUR`: real time.
    Current,
    /// `PT`: peak tension.
    PeakTension,
    /// `PC`: peak compression.
    PeakCompression,
}

impl Mode {
    /// The command / `LIST` token.
    pub fn token(self) -> &'static str {
        match self {
            Mode::Current => "CUR",
            Mode::PeakTension => "PT",
            Mode::PeakCompression => "PC",
        }
    }
}

/// Personality queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum IdentityField {
    /// `RN`: product name.
    Name,
    /// `RM`: model number.
    Model,
    /// `RV`: firmware version.
    Firmware,
    /// `RS`: serial number.
    Serial,
}

/// External trigger settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Trigger {
    /// `ETH`: high-level triggered.
    High,
    /// `ETL`: low-level triggered.
    Low,
    /// `ETHL`: capture on a high-to-low transition.
    HighToLow,
    /// `ETLH`: capture on a low-to-high transition.
    LowToHigh,
    /// `ETD`: disabled.
    Disabled,
}

/// A GCL2 command.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// `?`, `?C`, `?PT`, `?PC`, `?ET`, `?A`.
    Read(ReadingKind),
    /// `N`, `MN`, `KN`, `LB`, `OZ`, `KG`, `G`.
    SetUnit(Unit),
    /// `CUR`, `PT`, `PC`.
    SetMode(Mode),
    /// `CLR`: clear peaks.
    ClearPeaks,
    /// `Z`: zero (tare) and clear peaks.
    Zero,
    /// `FLTCn`: displayed-reading filter, 2^n samples.
    FilterDisplayed(u8),
    /// `FLTPn`: current-reading filter, 2^n samples.
    FilterCurrent(u8),
    /// `RN`, `RM`, `RV`, `RS`.
    Identity(IdentityField),
    /// `LIST`: settings and status.
    List,
    /// `SAVE`: store settings.
    Save,
    /// `MEM`: dump stored readings.
    Memory,
    /// `STA`: statistics.
    Statistics,
    /// `CLRMEM`: delete stored readings.
    ClearMemory,
    /// `SPHn`: upper set point (+ compression, − tension).
    SetPointHigh(Decimal),
    /// `SPLn`: lower set point.
    SetPointLow(Decimal),
    /// `SPHD`: disable the upper set point.
    SetPointHighOff,
    /// `SPLD`: disable the lower set point.
    SetPointLowOff,
    /// `ETH`, `ETL`, `ETHL`, `ETLH`, `ETD`.
    ExternalTrigger(Trigger),
    /// `Sn`: set output bit n (0..=2).
    SetBit(u8),
    /// `Cn`: clear output bit n (0..=2).
    ClearBit(u8),
    /// `Rn`: read bit n (0..=3).
    ReadBit(u8),
    /// `AOFFn`: auto-off after n minutes, 0 = never.
    AutoOff(u8),
}

impl Command {
    /// Append the command and a CR terminator to `out`. The gauge accepts CR or CRLF; CR is one
    /// byte shorter on the wire.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(self.to_string().as_bytes());
        out.push(b'\r');
    }

    /// The encoded bytes, CR-terminated.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(8);
        self.encode(&mut v);
        v
    }

    /// Whether the gauge answers this command with a data line (a reading, an identity string,
    /// `LIST`, a bit). Setting commands may or may not be acknowledged; see the driver.
    pub fn is_query(&self) -> bool {
        matches!(
            self,
            Command::Read(_)
                | Command::Identity(_)
                | Command::List
                | Command::Memory
                | Command::Statistics
                | Command::ReadBit(_)
        )
    }

    /// Parse a command line as the gauge would (the simulator's side). Case-insensitive;
    /// surrounding whitespace is ignored.
    pub fn parse(line: &str) -> Result<Command, CommandError> {
        let text = line.trim().to_ascii_uppercase();
        let illegal = || CommandError::Illegal {
            text: line.trim().to_owned(),
        };
        let exact = match text.as_str() {
            "?" => Some(Command::Read(ReadingKind::Displayed)),
            "?C" => Some(Command::Read(ReadingKind::Current)),
            "?PT" => Some(Command::Read(ReadingKind::PeakTension)),
            "?PC" => Some(Command::Read(ReadingKind::PeakCompression)),
            "?ET" => Some(Command::Read(ReadingKind::ExternalTrigger)),
            "?A" => Some(Command::Read(ReadingKind::Average)),
            "CUR" => Some(Command::SetMode(Mode::Current)),
            "PT" => Some(Command::SetMode(Mode::PeakTension)),
            "PC" => Some(Command::SetMode(Mode::PeakCompression)),
            "CLR" => Some(Command::ClearPeaks),
            "Z" => Some(Command::Zero),
            "RN" => Some(Command::Identity(IdentityField::Name)),
            "RM" => Some(Command::Identity(IdentityField::Model)),
            "RV" => Some(Command::Identity(IdentityField::Firmware)),
            "RS" => Some(Command::Identity(IdentityField::Serial)),
            "LIST" => Some(Command::List),
            "SAVE" => Some(Command::Save),
            "MEM" => Some(Command::Memory),
            "STA" => Some(Command::Statistics),
            "CLRMEM" => Some(Command::ClearMemory),
            "SPHD" => Some(Command::SetPointHighOff),
            "SPLD" => Some(Command::SetPointLowOff),
            "ETH" => Some(Command::ExternalTrigger(Trigger::High)),
            "ETL" => Some(Command::ExternalTrigger(Trigger::Low)),
            "ETHL" => Some(Command::ExternalTrigger(Trigger::HighToLow)),
            "ETLH" => Some(Command::ExternalTrigger(Trigger::LowToHigh)),
            "ETD" => Some(Command::ExternalTrigger(Trigger::Disabled)),
            _ => None,
        };
        if let Some(c) = exact {
            return Ok(c);
        }
        if let Some(u) = Unit::ALL.iter().find(|u| u.command() == text) {
            return Ok(Command::SetUnit(*u));
        }
        let number = |rest: &str, max: u64| -> Result<u8, CommandError> {
            if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_digit()) {
                return Err(CommandError::InvalidSpecifier { text: text.clone() });
            }
            let value = rest.parse::<u64>().unwrap_or(u64::MAX);
            if value > max {
                return Err(CommandError::ValueTooLarge {
                    text: text.clone(),
                    value,
                    max,
                });
            }
            // value <= max <= u8::MAX here.
            Ok(u8::try_from(value).unwrap_or(u8::MAX))
        };
        let set_point = |rest: &str| -> Result<Decimal, CommandError> {
            Decimal::parse(rest).map_err(|_| CommandError::InvalidSpecifier { text: text.clone() })
        };
        if let Some(rest) = text.strip_prefix("FLTC") {
            return number(rest, u64::from(MAX_FILTER)).map(Command::FilterDisplayed);
        }
        if let Some(rest) = text.strip_prefix("FLTP") {
            return number(rest, u64::from(MAX_FILTER)).map(Command::FilterCurrent);
        }
        if let Some(rest) = text.strip_prefix("AOFF") {
            return number(rest, u64::from(MAX_AUTO_OFF_MIN)).map(Command::AutoOff);
        }
        if let Some(rest) = text.strip_prefix("SPH") {
            return set_point(rest).map(Command::SetPointHigh);
        }
        if let Some(rest) = text.strip_prefix("SPL") {
            return set_point(rest).map(Command::SetPointLow);
        }
        let bit = |rest: &str, max: u64| -> Option<Result<u8, CommandError>> {
            (!rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit()))
                .then(|| number(rest, max))
        };
        if let Some(rest) = text.strip_prefix('S')
            && let Some(r) = bit(rest, 2)
        {
            return r.map(Command::SetBit);
        }
        if let Some(rest) = text.strip_prefix('C')
            && let Some(r) = bit(rest, 2)
        {
            return r.map(Command::ClearBit);
        }
        if let Some(rest) = text.strip_prefix('R')
            && let Some(r) = bit(rest, 3)
        {
            return r.map(Command::ReadBit);
        }
        Err(illegal())
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::Read(kind) => f.write_str(match kind {
                ReadingKind::Displayed => "?",
                ReadingKind::Current => "?C",
                ReadingKind::PeakTension => "?PT",
                ReadingKind::PeakCompression => "?PC",
                ReadingKind::ExternalTrigger => "?ET",
                ReadingKind::Average => "?A",
            }),
            Command::SetUnit(u) => f.write_str(u.command()),
            Command::SetMode(m) => f.write_str(m.token()),
            Command::ClearPeaks => f.write_str("CLR"),
            Command::Zero => f.write_str("Z"),
            Command::FilterDisplayed(n) => write!(f, "FLTC{n}"),
            Command::FilterCurrent(n) => write!(f, "FLTP{n}"),
            Command::Identity(field) => f.write_str(match field {
                IdentityField::Name => "RN",
                IdentityField::Model => "RM",
                IdentityField::Firmware => "RV",
                IdentityField::Serial => "RS",
            }),
            Command::List => f.write_str("LIST"),
            Command::Save => f.write_str("SAVE"),
            Command::Memory => f.write_str("MEM"),
            Command::Statistics => f.write_str("STA"),
            Command::ClearMemory => f.write_str("CLRMEM"),
            Command::SetPointHigh(d) => write!(f, "SPH{d}"),
            Command::SetPointLow(d) => write!(f, "SPL{d}"),
            Command::SetPointHighOff => f.write_str("SPHD"),
            Command::SetPointLowOff => f.write_str("SPLD"),
            Command::ExternalTrigger(t) => f.write_str(match t {
                Trigger::High => "ETH",
                Trigger::Low => "ETL",
                Trigger::HighToLow => "ETHL",
                Trigger::LowToHigh => "ETLH",
                Trigger::Disabled => "ETD",
            }),
            Command::SetBit(n) => write!(f, "S{n}"),
            Command::ClearBit(n) => write!(f, "C{n}"),
            Command::ReadBit(n) => write!(f, "R{n}"),
            Command::AutoOff(n) => write!(f, "AOFF{n}"),
        }
    }
}

/// A GCL2 error reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GaugeErrorCode {
    /// `*10`: illegal command.
    IllegalCommand,
    /// `*11`: not applicable.
    NotApplicable,
    /// `*12`: invalid specifier.
    InvalidSpecifier,
    /// `*22`: value too large.
    ValueTooLarge,
    /// Another `*NN` code (not in the manual).
    Other(u16),
}

impl GaugeErrorCode {
    /// The numeric code.
    pub fn code(self) -> u16 {
        match self {
            GaugeErrorCode::IllegalCommand => 10,
            GaugeErrorCode::NotApplicable => 11,
            GaugeErrorCode::InvalidSpecifier => 12,
            GaugeErrorCode::ValueTooLarge => 22,
            GaugeErrorCode::Other(n) => n,
        }
    }

    /// Parse `*NN` (whitespace around it allowed). `None` if the line is not an error reply.
    pub fn parse(line: &str) -> Option<GaugeErrorCode> {
        let rest = line.trim().strip_prefix('*')?;
        if rest.is_empty() || rest.len() > 4 || !rest.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let n = rest.parse::<u16>().ok()?;
        Some(match n {
            10 => GaugeErrorCode::IllegalCommand,
            11 => GaugeErrorCode::NotApplicable,
            12 => GaugeErrorCode::InvalidSpecifier,
            22 => GaugeErrorCode::ValueTooLarge,
            n => GaugeErrorCode::Other(n),
        })
    }

    /// The reply text (`*10`).
    pub fn reply(self) -> String {
        format!("*{}", self.code())
    }
}

impl From<&CommandError> for GaugeErrorCode {
    fn from(e: &CommandError) -> Self {
        match e {
            CommandError::Illegal { .. } => GaugeErrorCode::IllegalCommand,
            CommandError::InvalidSpecifier { .. } => GaugeErrorCode::InvalidSpecifier,
            CommandError::ValueTooLarge { .. } => GaugeErrorCode::ValueTooLarge,
        }
    }
}

impl fmt::Display for GaugeErrorCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self {
            GaugeErrorCode::IllegalCommand => "illegal command",
            GaugeErrorCode::NotApplicable => "not applicable",
            GaugeErrorCode::InvalidSpecifier => "invalid specifier",
            GaugeErrorCode::ValueTooLarge => "value too large",
            GaugeErrorCode::Other(_) => "unknown error code",
        };
        write!(f, "*{} ({what})", self.code())
    }
}

/// Splits a byte stream into lines. CR, LF and CRLF all end a line (a CRLF pair ends one line, so
/// `\r\n` is one empty line). Lines longer than the bound and lines with non-printable bytes come
/// out as typed errors; the decoder then carries on with the next line.
#[derive(Debug, Clone)]
pub struct LineDecoder {
    current: Vec<u8>,
    max: usize,
    overflowed: Option<usize>,
    last_was_cr: bool,
    ready: VecDeque<Result<String, FrameError>>,
}

impl Default for LineDecoder {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_LINE)
    }
}

impl LineDecoder {
    /// A decoder whose lines are at most `max_line` bytes without the terminator.
    pub fn new(max_line: usize) -> Self {
        Self {
            current: Vec::with_capacity(max_line.min(256)),
            max: max_line.max(1),
            overflowed: None,
            last_was_cr: false,
            ready: VecDeque::new(),
        }
    }

    /// Feed received bytes. Complete lines become available from [`LineDecoder::next_line`].
    pub fn feed(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match b {
                b'\n' if self.last_was_cr => {
                    self.last_was_cr = false;
                }
                b'\r' | b'\n' => {
                    self.last_was_cr = b == b'\r';
                    self.finish_line();
                }
                _ => {
                    self.last_was_cr = false;
                    if let Some(len) = self.overflowed.as_mut() {
                        *len += 1;
                    } else if self.current.len() >= self.max {
                        self.overflowed = Some(self.current.len() + 1);
                        self.current.clear();
                    } else {
                        self.current.push(b);
                    }
                }
            }
        }
    }

    fn finish_line(&mut self) {
        if let Some(len) = self.overflowed.take() {
            self.ready
                .push_back(Err(FrameError::LineTooLong { len, max: self.max }));
            return;
        }
        let line = std::mem::take(&mut self.current);
        let mut bad = line
            .iter()
            .filter(|&&b| !(b == b'\t' || (0x20..0x7f).contains(&b)));
        let result = match bad.next() {
            Some(&first) => Err(FrameError::NotAscii {
                count: 1 + bad.count(),
                first,
            }),
            // All bytes are printable ASCII, so this is valid UTF-8.
            None => Ok(String::from_utf8_lossy(&line).into_owned()),
        };
        self.ready.push_back(result);
    }

    /// The next complete line (without terminator) or framing error.
    pub fn next_line(&mut self) -> Option<Result<String, FrameError>> {
        self.ready.pop_front()
    }

    /// Bytes of an unterminated line held so far.
    pub fn pending_len(&self) -> usize {
        self.overflowed.unwrap_or(self.current.len())
    }

    /// Drop everything: complete lines not yet taken and the partial line. Returns
    /// `(complete lines dropped, bytes of the partial line dropped)`.
    pub fn clear(&mut self) -> (usize, usize) {
        let lines = self.ready.len();
        let partial = self.pending_len();
        self.ready.clear();
        self.current.clear();
        self.overflowed = None;
        self.last_was_cr = false;
        (lines, partial)
    }
}

/// How the gauge's sign relates to the direction of load. In a configuration file:
/// `"compression_positive"`, `"tension_positive"` or `"omitted"`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum GaugeSign {
    /// Factory default: compression positive, tension negative.
    #[default]
    CompressionPositive,
    /// The polarity menu is inverted: tension positive.
    TensionPositive,
    /// The polarity menu omits the sign: magnitudes only. The direction is then unknown and the
    /// driver takes every reading as the push direction (see the crate docs).
    Omitted,
}

/// Which load on the gauge a push of the manipulator on the probe produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum PushLoads {
    /// The probe is pushed into the gauge (the usual mounting).
    #[default]
    Compression,
    /// The probe is pulled away from the gauge body when the manipulator pushes (e.g. a hook or a
    /// lever that reverses the load).
    Tension,
}

/// The sign convention: turns the number the gauge prints into `force_n`, positive when the
/// manipulator pushes on the probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Polarity {
    /// How the gauge is set to print signs.
    pub gauge: GaugeSign,
    /// How the gauge is mounted.
    pub push: PushLoads,
}

impl Polarity {
    /// Compression (in newtons, compression positive) from the printed value in newtons.
    pub fn compression_n(&self, printed_n: f64) -> f64 {
        match self.gauge {
            GaugeSign::CompressionPositive => printed_n,
            GaugeSign::TensionPositive => -printed_n,
            GaugeSign::Omitted => match self.push {
                PushLoads::Compression => printed_n.abs(),
                PushLoads::Tension => -printed_n.abs(),
            },
        }
    }

    /// `force_n` (positive = the manipulator pushes the probe) from the printed value in newtons.
    pub fn force_n(&self, printed_n: f64) -> f64 {
        let c = self.compression_n(printed_n);
        match self.push {
            PushLoads::Compression => c,
            PushLoads::Tension => -c,
        }
    }
}

/// What the driver knows about the reply format when parsing a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadingFormat {
    /// The unit of numeric-only replies (the unit the driver selected).
    pub unit: Unit,
    /// If true, a reply whose unit differs from `unit` is an error; otherwise it is converted.
    pub strict_unit: bool,
    /// The sign convention.
    pub polarity: Polarity,
    /// Readings with |force| above this many newtons are rejected as implausible.
    pub limit_n: f64,
}

impl Default for ReadingFormat {
    fn default() -> Self {
        Self {
            unit: Unit::Newton,
            strict_unit: false,
            polarity: Polarity::default(),
            limit_n: 15.0,
        }
    }
}

/// A parsed reading reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParsedReading {
    /// The number as printed.
    pub value: Decimal,
    /// Its unit (from the reply, or the configured unit for numeric-only replies).
    pub unit: Unit,
    /// Whether the reply carried the unit.
    pub unit_in_reply: bool,
    /// The printed value in newtons, sign as printed.
    pub printed_n: f64,
    /// The force in newtons with the sign convention applied: positive = the manipulator pushes
    /// the probe.
    pub force_n: f64,
}

/// Parse a reading reply `<value>[ <unit>]` (the unit may also follow the number without a space).
/// `*NN` becomes [`ReplyError::Gauge`].
pub fn parse_reading(line: &str, format: &ReadingFormat) -> Result<ParsedReading, ReplyError> {
    let text = line.trim();
    if text.is_empty() {
        return Err(ReplyError::Empty);
    }
    if let Some(code) = GaugeErrorCode::parse(text) {
        return Err(ReplyError::Gauge { code });
    }
    let mut tokens = text.split_ascii_whitespace();
    let first = tokens.next().unwrap_or_default();
    let second = tokens.next();
    let extra = tokens.count();
    if extra > 0 {
        return Err(ReplyError::TooManyTokens {
            line: text.to_owned(),
            tokens: 2 + extra,
        });
    }
    let (number, unit_text) = match second {
        Some(u) => (first, Some(u)),
        None => match first.find(|c: char| c.is_ascii_alphabetic()) {
            Some(i) if i > 0 => (first.get(..i).unwrap_or(first), first.get(i..)),
            _ => (first, None),
        },
    };
    let value = Decimal::parse(number)?;
    let unit = match unit_text {
        Some(u) => Unit::from_token(u).ok_or_else(|| ReplyError::UnknownUnit {
            unit: u.to_owned(),
            line: text.to_owned(),
        })?,
        None => format.unit,
    };
    if format.strict_unit && unit != format.unit {
        return Err(ReplyError::UnexpectedUnit {
            expected: format.unit,
            got: unit,
        });
    }
    let printed_n = value.to_newtons(unit);
    let force_n = format.polarity.force_n(printed_n);
    if force_n.abs() > format.limit_n {
        return Err(ReplyError::OutOfRange {
            force_n,
            limit_n: format.limit_n,
        });
    }
    Ok(ParsedReading {
        value,
        unit,
        unit_in_reply: unit_text.is_some(),
        printed_n,
        force_n,
    })
}

/// A text reply (identity strings). `*NN` becomes [`ReplyError::Gauge`]; an empty line is
/// [`ReplyError::Empty`].
pub fn parse_text(line: &str) -> Result<String, ReplyError> {
    let text = line.trim();
    if text.is_empty() {
        return Err(ReplyError::Empty);
    }
    if let Some(code) = GaugeErrorCode::parse(text) {
        return Err(ReplyError::Gauge { code });
    }
    Ok(text.to_owned())
}

/// The fields of a `LIST` reply, e.g. `V1.00;LBF;CUR;FLTC8;FLTP1;AOUT00;AOFF5;FULL;MIT;POL;B0`.
/// Only the firmware (first field) and battery (last field) positions are documented; the other
/// fields are recognised by their tokens and anything unknown is kept in `other`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ListSettings {
    /// First field, e.g. `V1.00`.
    pub firmware: Option<String>,
    /// Selected unit.
    pub unit: Option<Unit>,
    /// Display mode.
    pub mode: Option<Mode>,
    /// `FLTCn`.
    pub filter_displayed: Option<u8>,
    /// `FLTPn`.
    pub filter_current: Option<u8>,
    /// `AOFFn`, minutes.
    pub auto_off_min: Option<u8>,
    /// `Bn` (0 = full, 3 = minimum).
    pub battery: Option<u8>,
    /// Fields not recognised (`AOUT00`, `FULL`, `MIT`, `POL`, ...).
    pub other: Vec<String>,
    /// The whole reply.
    pub raw: String,
}

impl ListSettings {
    /// Parse a `LIST` reply. `*NN` becomes [`ReplyError::Gauge`].
    pub fn parse(line: &str) -> Result<ListSettings, ReplyError> {
        let text = parse_text(line)?;
        let mut s = ListSettings {
            raw: text.clone(),
            ..ListSettings::default()
        };
        let fields: Vec<&str> = text.split(';').map(str::trim).collect();
        let last = fields.len().saturating_sub(1);
        for (i, field) in fields.iter().enumerate() {
            let upper = field.to_ascii_uppercase();
            let digits = |p: &str| -> Option<u8> {
                let rest = upper.strip_prefix(p)?;
                (!rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit()))
                    .then(|| rest.parse().ok())
                    .flatten()
            };
            if i == 0 && upper.starts_with('V') {
                s.firmware = Some((*field).to_owned());
            } else if let Some(n) = digits("FLTC") {
                s.filter_displayed = Some(n);
            } else if let Some(n) = digits("FLTP") {
                s.filter_current = Some(n);
            } else if let Some(n) = digits("AOFF") {
                s.auto_off_min = Some(n);
            } else if i == last
                && let Some(n) = digits("B")
            {
                s.battery = Some(n);
            } else if let Some(m) = [Mode::Current, Mode::PeakTension, Mode::PeakCompression]
                .into_iter()
                .find(|m| m.token() == upper)
            {
                s.mode = Some(m);
            } else if s.unit.is_none()
                && let Some(u) = Unit::from_token(&upper)
            {
                s.unit = Some(u);
            } else {
                s.other.push((*field).to_owned());
            }
        }
        Ok(s)
    }
}

/// The `LIST` token for a unit (`N`, `MN`, `KN`, `LBF`, `OZF`, `KGF`, `GF`).
pub fn list_unit_token(unit: Unit) -> String {
    unit.token().to_ascii_uppercase()
}

/// How the simulator (or a test) prints a reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PrintFormat {
    /// Print the unit after the value (the "Data Format" menu); false = numeric only.
    pub with_unit: bool,
    /// How signs are printed.
    pub sign: GaugeSign,
}

/// Format a reading as the gauge prints it, without the terminator: `value` in `unit`,
/// compression positive, with `decimals` digits after the point.
pub fn format_reading(compression: f64, unit: Unit, decimals: usize, fmt: PrintFormat) -> String {
    let shown = match fmt.sign {
        GaugeSign::CompressionPositive => compression,
        GaugeSign::TensionPositive => -compression,
        GaugeSign::Omitted => compression.abs(),
    };
    let mut text = format!("{shown:.decimals$}");
    // The gauge never prints "-0.000".
    if text.starts_with('-') && text.bytes().skip(1).all(|b| b == b'0' || b == b'.') {
        text.remove(0);
    }
    if fmt.with_unit {
        text.push(' ');
        text.push_str(unit.token());
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_round_trips() {
        let d = Decimal::parse("-2.5").unwrap();
        let mut all = vec![
            Command::ClearPeaks,
            Command::Zero,
            Command::List,
            Command::Save,
            Command::Memory,
            Command::Statistics,
            Command::ClearMemory,
            Command::SetPointHigh(d),
            Command::SetPointLow(Decimal::parse("3").unwrap()),
            Command::SetPointHighOff,
            Command::SetPointLowOff,
            Command::AutoOff(30),
            Command::FilterDisplayed(10),
            Command::FilterCurrent(0),
        ];
        for k in [
            ReadingKind::Displayed,
            ReadingKind::Current,
            ReadingKind::PeakTension,
            ReadingKind::PeakCompression,
            ReadingKind::ExternalTrigger,
            ReadingKind::Average,
        ] {
            all.push(Command::Read(k));
        }
        for u in Unit::ALL {
            all.push(Command::SetUnit(u));
        }
        for m in [Mode::Current, Mode::PeakTension, Mode::PeakCompression] {
            all.push(Command::SetMode(m));
        }
        for f in [
            IdentityField::Name,
            IdentityField::Model,
            IdentityField::Firmware,
            IdentityField::Serial,
        ] {
            all.push(Command::Identity(f));
        }
        for t in [
            Trigger::High,
            Trigger::Low,
            Trigger::HighToLow,
            Trigger::LowToHigh,
            Trigger::Disabled,
        ] {
            all.push(Command::ExternalTrigger(t));
        }
        for n in 0..=2 {
            all.push(Command::SetBit(n));
            all.push(Command::ClearBit(n));
        }
        for n in 0..=3 {
            all.push(Command::ReadBit(n));
        }
        for c in all {
            let bytes = c.to_bytes();
            assert_eq!(bytes.last(), Some(&b'\r'));
            let text = std::str::from_utf8(&bytes).unwrap();
            assert_eq!(Command::parse(text).unwrap(), c, "{text:?}");
            assert_eq!(
                Command::parse(&text.to_ascii_lowercase()).unwrap(),
                c,
                "{text:?}"
            );
        }
    }

    #[test]
    fn command_errors_map_to_gauge_codes() {
        let code = |t: &str| GaugeErrorCode::from(&Command::parse(t).unwrap_err());
        assert_eq!(code("HELLO"), GaugeErrorCode::IllegalCommand);
        assert_eq!(code(""), GaugeErrorCode::IllegalCommand);
        assert_eq!(code("FLTC"), GaugeErrorCode::InvalidSpecifier);
        assert_eq!(code("FLTPx"), GaugeErrorCode::InvalidSpecifier);
        assert_eq!(code("FLTC11"), GaugeErrorCode::ValueTooLarge);
        assert_eq!(
            code("AOFF99999999999999999999"),
            GaugeErrorCode::ValueTooLarge
        );
        assert_eq!(code("SPHabc"), GaugeErrorCode::InvalidSpecifier);
        assert_eq!(code("S3"), GaugeErrorCode::ValueTooLarge);
        assert_eq!(code("R4"), GaugeErrorCode::ValueTooLarge);
    }

    #[test]
    fn error_codes_parse() {
        assert_eq!(
            GaugeErrorCode::parse("*10"),
            Some(GaugeErrorCode::IllegalCommand)
        );
        assert_eq!(
            GaugeErrorCode::parse(" *11 "),
            Some(GaugeErrorCode::NotApplicable)
        );
        assert_eq!(
            GaugeErrorCode::parse("*12"),
            Some(GaugeErrorCode::InvalidSpecifier)
        );
        assert_eq!(
            GaugeErrorCode::parse("*22"),
            Some(GaugeErrorCode::ValueTooLarge)
        );
        assert_eq!(GaugeErrorCode::parse("*7"), Some(GaugeErrorCode::Other(7)));
        for bad in ["*", "*1a", "10", "*123456", "**10"] {
            assert_eq!(GaugeErrorCode::parse(bad), None, "{bad}");
        }
    }
}
