//! Typed OMSP messages, their JSON decoding (typed serde with borrowed strings) and encoding.
//!
//! Field names follow the ODiSI 6 User's Guide, Tables 8-4 to 8-6 (see `docs/protocols.md`
//! section 1). The metadata keys below the top level (`sensors[]`, `gages[]`, `segments[]`)
//! are partly unverified: aliases are accepted where the spelling is uncertain, and unknown
//! keys are ignored everywhere.

use std::borrow::Cow;
use std::fmt;
use std::io::Write as _;

use serde::Deserialize;
use serde::de::{Deserializer, SeqAccess, Visitor};

use crate::checksum::{CrcMode, push_hex4};
use crate::error::{Defect, LayoutError};

/// Most gauges one channel's metadata may describe (named gauges plus segment sizes). The
/// largest ODiSI configuration streams about 38 500 gauges per channel; a layout beyond this
/// bound is refused before anything is allocated from it.
pub const MAX_GAUGES_PER_CHANNEL: usize = 100_000;

/// Device timestamp of a measurement, as sent (the ODiSI is documented to use UTC, but the
/// manual's example says `"EST UTC-5"`: the zone string is kept verbatim).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DeviceTime {
    /// Calendar year.
    pub year: i32,
    /// Month 1..=12.
    pub month: u8,
    /// Day of month.
    pub day: u8,
    /// Hours 0..=23.
    pub hours: u8,
    /// Minutes.
    pub minutes: u8,
    /// Seconds.
    pub seconds: u8,
    /// Milliseconds (the manual's table says 0-9999; kept as sent).
    pub milliseconds: u16,
    /// Time zone string, e.g. `"UTC-0"`.
    pub time_zone: String,
}

/// One measurement message: one channel, one scan.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Measurement {
    /// Channel 1..=8.
    pub channel: u8,
    /// `sequence number`: +1 per transmission, wraps at `u32::MAX`.
    pub sequence: u32,
    /// Device timestamp.
    pub device_time: DeviceTime,
    /// `system serial number`.
    pub serial: String,
    /// `product`, e.g. `"ODiSI 6000"`.
    pub product: String,
    /// `message version` (1 or 2 known).
    pub version: u32,
    /// Strain per gauge in µε; NaN where the interrogator sent `null`.
    pub data: Vec<f32>,
    /// `quality factor` per gauge (meaning undocumented); empty if the key was absent.
    pub quality: Vec<f32>,
}

/// A tare message: the tare value per gauge for one channel (informational: streamed data
/// already has it applied).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Tare {
    /// Channel 1..=8.
    pub channel: u8,
    /// `system serial number`.
    pub serial: String,
    /// `product`.
    pub product: String,
    /// `message version`.
    pub version: u32,
    /// Tare per gauge (µε), NaN for `null`.
    pub data: Vec<f32>,
}

/// `system status` of a metadata message.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum SystemStatus {
    /// Measuring: metadata and measurements are sent; the configuration does not change.
    Measuring,
    /// Stopped: only metadata is sent.
    #[default]
    Stopped,
    /// Any other value, kept verbatim.
    Other(String),
}

impl SystemStatus {
    /// The wire string.
    pub fn as_str(&self) -> &str {
        match self {
            SystemStatus::Measuring => "measuring",
            SystemStatus::Stopped => "stopped",
            SystemStatus::Other(s) => s,
        }
    }

    fn from_wire(s: &str) -> Self {
        match s {
            "measuring" => SystemStatus::Measuring,
            "stopped" => SystemStatus::Stopped,
            other => SystemStatus::Other(other.to_owned()),
        }
    }
}

impl fmt::Display for SystemStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A named single gauge (`gages[]` entry; keys unverified, see the crate docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GaugeInfo {
    /// Gauge name.
    pub name: String,
    /// Location along the sensor, mm.
    pub location_mm: f64,
}

/// A segment vector (`segments[]` entry, Table 8-4): `size` gauges from `location_mm` at the
/// sensor's gauge pitch.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Segment {
    /// `segment name`.
    pub name: String,
    /// `location (mm)` of the first gauge.
    pub location_mm: f64,
    /// `size`: number of gauges.
    pub size: usize,
}

/// One active sensor (channel) of a metadata message.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sensor {
    /// Channel 1..=8.
    pub channel: u8,
    /// `sensor name`.
    pub name: String,
    /// `sensor type`, e.g. `"strain"`.
    pub sensor_type: String,
    /// `gage pitch (mm)`.
    pub gauge_pitch_mm: Option<f64>,
    /// `length (m)`.
    pub length_m: Option<f64>,
    /// `units`, e.g. `"microstrain"`.
    pub units: String,
    /// Named gauges, streamed first.
    pub gauges: Vec<GaugeInfo>,
    /// Segment vectors, streamed after the named gauges.
    pub segments: Vec<Segment>,
}

impl Sensor {
    /// Gauges streamed per measurement according to this metadata (named gauges plus all
    /// segment sizes), or `None` for a full-fiber layout (no gauges and no segments).
    ///
    /// The count is checked: a sum above [`MAX_GAUGES_PER_CHANNEL`] (or one that would wrap)
    /// is a [`LayoutError`] naming the field, never a panic or a wrapped number.
    pub fn gauge_count(&self) -> Result<Option<usize>, LayoutError> {
        if self.gauges.is_empty() && self.segments.is_empty() {
            return Ok(None);
        }
        let channel = self.channel;
        let too_many = |field: String, count: u128| LayoutError::TooManyGauges {
            channel,
            field,
            count,
            max: MAX_GAUGES_PER_CHANNEL,
        };
        let mut total = self.gauges.len();
        if total > MAX_GAUGES_PER_CHANNEL {
            return Err(too_many("gages".into(), total as u128));
        }
        for (i, seg) in self.segments.iter().enumerate() {
            if seg.size > MAX_GAUGES_PER_CHANNEL {
                return Err(too_many(format!("segments[{i}].size"), seg.size as u128));
            }
            // Both terms are at most the limit: no overflow.
            total += seg.size;
            if total > MAX_GAUGES_PER_CHANNEL {
                return Err(too_many(
                    format!("named gauges + segments[..={i}].size"),
                    total as u128,
                ));
            }
        }
        Ok(Some(total))
    }

    /// Checks the layout: the gauge count within [`MAX_GAUGES_PER_CHANNEL`], a gauge pitch
    /// that is finite and > 0 where there are segments, and every position finite. The decoder
    /// drops a metadata message that fails it ([`crate::Defect::InvalidMetadata`]), so a
    /// delivered [`Metadata`] always passes.
    pub fn validate(&self) -> Result<(), LayoutError> {
        self.gauge_count()?;
        let channel = self.channel;
        if !self.segments.is_empty()
            && let Some(p) = self.gauge_pitch_mm
            && !(p.is_finite() && p > 0.0)
        {
            return Err(LayoutError::Pitch { channel, value: p });
        }
        let non_finite = |field: String, value: f64| LayoutError::NonFinitePosition {
            channel,
            field,
            value,
        };
        for (i, g) in self.gauges.iter().enumerate() {
            // A missing location is NaN (unknown) by design; only an infinite one is refused.
            if g.location_mm.is_infinite() {
                return Err(non_finite(
                    format!("gages[{i}].location (mm)"),
                    g.location_mm,
                ));
            }
        }
        if let Some(pitch) = self.gauge_pitch_mm {
            for (i, seg) in self.segments.iter().enumerate() {
                let last = seg.location_mm + seg.size.saturating_sub(1) as f64 * pitch;
                if seg.location_mm.is_infinite() || last.is_infinite() {
                    return Err(non_finite(format!("segments[{i}] last gauge (mm)"), last));
                }
            }
        }
        Ok(())
    }

    /// Location in mm of each streamed value, in stream order: named gauges first, then each
    /// segment's gauges at `location + k * pitch`. `Ok(None)` for a full-fiber layout, or if
    /// the layout has segments but no gauge pitch; an invalid layout is an error (checked
    /// before anything is allocated).
    pub fn gauge_positions_mm(&self) -> Result<Option<Vec<f64>>, LayoutError> {
        self.validate()?;
        let Some(count) = self.gauge_count()? else {
            return Ok(None);
        };
        let pitch = match (self.segments.is_empty(), self.gauge_pitch_mm) {
            (true, _) => 0.0,
            (false, Some(p)) => p,
            (false, None) => return Ok(None),
        };
        let mut out: Vec<f64> = Vec::with_capacity(count);
        out.extend(self.gauges.iter().map(|g| g.location_mm));
        for seg in &self.segments {
            out.extend((0..seg.size).map(|k| seg.location_mm + k as f64 * pitch));
        }
        Ok(Some(out))
    }

    /// Location (mm) of the first streamed value and the pitch (mm) between values, without
    /// building the position list: what a strain frame records. `None` where
    /// [`Sensor::gauge_positions_mm`] has no positions or the layout is invalid.
    pub fn first_gauge_and_pitch_mm(&self) -> Option<(f64, Option<f64>)> {
        self.validate().ok()?;
        self.gauge_count().ok()??;
        let first = match (self.gauges.first(), self.segments.first()) {
            (Some(g), _) => g.location_mm,
            (None, Some(s)) => s.location_mm,
            (None, None) => return None,
        };
        Some((first, self.gauge_pitch_mm))
    }
}

/// A metadata message (or the connect acknowledgement, which is a metadata message with no
/// sensors).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Metadata {
    /// `message version`, 0 if absent.
    pub version: u32,
    /// `product`.
    pub product: String,
    /// `system serial number`.
    pub serial: String,
    /// `system status`; `None` if absent (as in the acknowledgement).
    pub status: Option<SystemStatus>,
    /// `test name`.
    pub test_name: String,
    /// `notes`.
    pub notes: String,
    /// `software version`.
    pub software_version: String,
    /// `hardware version`.
    pub hardware_version: String,
    /// `firmware version` (also read from the misspelt `frmware version`).
    pub firmware_version: String,
    /// `measurement rate` in Hz.
    pub measurement_rate_hz: Option<f64>,
    /// Active sensors.
    pub sensors: Vec<Sensor>,
    /// The checksum field of the frame it came in: unchanged content gives an unchanged
    /// checksum, so it identifies a configuration.
    pub checksum: u16,
    /// The JSON text as received (for recording).
    pub raw_json: String,
}

impl Metadata {
    /// The sensor of `channel`, if active.
    pub fn sensor(&self, channel: u8) -> Option<&Sensor> {
        self.sensors.iter().find(|s| s.channel == channel)
    }

    /// Positions (mm) of the streamed values of `channel`; see [`Sensor::gauge_positions_mm`].
    /// `Ok(None)` when the channel is not active.
    pub fn gauge_positions_mm(&self, channel: u8) -> Result<Option<Vec<f64>>, LayoutError> {
        match self.sensor(channel) {
            Some(s) => s.gauge_positions_mm(),
            None => Ok(None),
        }
    }

    /// Checks every sensor's layout ([`Sensor::validate`]) and that no channel is listed twice.
    pub fn validate(&self) -> Result<(), LayoutError> {
        for (i, s) in self.sensors.iter().enumerate() {
            if self.sensors.iter().take(i).any(|o| o.channel == s.channel) {
                return Err(LayoutError::DuplicateChannel { channel: s.channel });
            }
            s.validate()?;
        }
        Ok(())
    }
}

/// A decoded OMSP message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// The acknowledgement sent once on connect: the first message of a connection when it is
    /// a metadata message without sensors.
    Ack(Metadata),
    /// Metadata.
    Metadata(Metadata),
    /// One channel's measurement.
    Measurement(Measurement),
    /// One channel's tare values.
    Tare(Tare),
}

impl Message {
    /// Short name of the kind, for errors and logs.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Ack(_) => MessageKind::Ack,
            Message::Metadata(_) => MessageKind::Metadata,
            Message::Measurement(_) => MessageKind::Measurement,
            Message::Tare(_) => MessageKind::Tare,
        }
    }
}

/// The kind of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// Connect acknowledgement.
    Ack,
    /// Metadata.
    Metadata,
    /// Measurement.
    Measurement,
    /// Tare.
    Tare,
}

impl fmt::Display for MessageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MessageKind::Ack => "acknowledgement",
            MessageKind::Metadata => "metadata",
            MessageKind::Measurement => "measurement",
            MessageKind::Tare => "tare",
        })
    }
}

// ----------------------------------------------------------------------------------------
// Decoding
// ----------------------------------------------------------------------------------------

/// An array of numbers where `null` stands for NaN. A finite number beyond f32's range is
/// kept as its index and value in `overflow` (the message is then refused as out of range),
/// not turned into an infinity.
#[derive(Debug, Default)]
struct NullableF32s {
    values: Vec<f32>,
    overflow: Option<(usize, f64)>,
}

impl<'de> Deserialize<'de> for NullableF32s {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = NullableF32s;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an array of numbers or nulls")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(65_536));
                let mut overflow = None;
                while let Some(v) = seq.next_element::<Option<f64>>()? {
                    #[allow(clippy::cast_possible_truncation)] // overflow is caught below
                    let x = match v {
                        None => f32::NAN,
                        Some(x) => {
                            let y = x as f32;
                            if y.is_infinite() {
                                overflow.get_or_insert((out.len(), x));
                            }
                            y
                        }
                    };
                    out.push(x);
                }
                Ok(NullableF32s {
                    values: out,
                    overflow,
                })
            }
        }
        d.deserialize_seq(V)
    }
}

/// Any JSON number as sent, converted to a field's type afterwards so that a number that
/// does not fit (`"channel": 300`, `"size": 1e308`) is a [`Defect::OutOfRange`] naming the
/// field rather than invalid JSON.
#[derive(Debug, Clone, Copy)]
enum Num {
    U(u64),
    I(i64),
    F(f64),
}

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Num::U(v) => write!(f, "{v}"),
            Num::I(v) => write!(f, "{v}"),
            Num::F(v) => write!(f, "{v:e}"),
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number")
            }
            fn visit_u64<E>(self, v: u64) -> Result<Num, E> {
                Ok(Num::U(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Num, E> {
                Ok(Num::I(v))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Num, E> {
                Ok(Num::F(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// The integer of field `field`, if present; a number that is not an integer of `T`'s range
/// is [`Defect::OutOfRange`].
fn int<T>(v: Option<Num>, kind: MessageKind, field: &str) -> Result<Option<T>, Defect>
where
    T: TryFrom<u64> + TryFrom<i64> + Bounded,
{
    let Some(n) = v else { return Ok(None) };
    let ok = match n {
        Num::U(u) => T::try_from(u).ok(),
        Num::I(i) => T::try_from(i).ok(),
        Num::F(_) => None,
    };
    ok.map(Some).ok_or_else(|| Defect::OutOfRange {
        kind,
        field: field.to_owned(),
        value: n.to_string(),
        expected: T::RANGE,
    })
}

/// The range of an integer field, for the error text.
trait Bounded {
    const RANGE: &'static str;
}
impl Bounded for u8 {
    const RANGE: &'static str = "an integer in 0..=255";
}
impl Bounded for u16 {
    const RANGE: &'static str = "an integer in 0..=65535";
}
impl Bounded for u32 {
    const RANGE: &'static str = "an integer in 0..=4294967295";
}
impl Bounded for i32 {
    const RANGE: &'static str = "an integer in -2147483648..=2147483647";
}
impl Bounded for u64 {
    const RANGE: &'static str = "an integer in 0..=18446744073709551615";
}
impl Bounded for usize {
    const RANGE: &'static str = "a non-negative integer";
}

/// The number of field `field` as f64, if present.
fn float(v: Option<Num>) -> Option<f64> {
    #[allow(clippy::cast_precision_loss)] // JSON numbers are f64 to serde_json as well
    v.map(|n| match n {
        Num::U(u) => u as f64,
        Num::I(i) => i as f64,
        Num::F(f) => f,
    })
}

#[derive(Deserialize)]
struct RawGauge<'a> {
    #[serde(borrow, rename = "gage name", alias = "gauge name", alias = "name")]
    name: Option<Cow<'a, str>>,
    #[serde(rename = "location (mm)", alias = "location")]
    location_mm: Option<Num>,
    channel: Option<Num>,
}

#[derive(Deserialize)]
struct RawSegment<'a> {
    #[serde(borrow, rename = "segment name", alias = "name")]
    name: Option<Cow<'a, str>>,
    #[serde(rename = "location (mm)", alias = "location")]
    location_mm: Option<Num>,
    size: Option<Num>,
    channel: Option<Num>,
}

#[derive(Deserialize)]
struct RawSensor<'a> {
    channel: Option<Num>,
    #[serde(borrow, rename = "sensor name")]
    name: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "sensor type")]
    sensor_type: Option<Cow<'a, str>>,
    #[serde(rename = "gage pitch (mm)", alias = "gauge pitch (mm)")]
    pitch_mm: Option<Num>,
    #[serde(rename = "length (m)")]
    length_m: Option<Num>,
    #[serde(borrow)]
    units: Option<Cow<'a, str>>,
    #[serde(borrow, alias = "gauges")]
    gages: Option<Vec<RawGauge<'a>>>,
    #[serde(borrow)]
    segments: Option<Vec<RawSegment<'a>>>,
}

/// Every key any message type has; unknown keys are skipped by serde.
#[derive(Deserialize)]
struct RawMessage<'a> {
    #[serde(borrow, rename = "message type")]
    message_type: Option<Cow<'a, str>>,
    #[serde(rename = "message version")]
    version: Option<Num>,
    #[serde(borrow)]
    product: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "system serial number")]
    serial: Option<Cow<'a, str>>,
    #[serde(rename = "sequence number")]
    sequence: Option<Num>,
    year: Option<Num>,
    month: Option<Num>,
    day: Option<Num>,
    hours: Option<Num>,
    minutes: Option<Num>,
    seconds: Option<Num>,
    milliseconds: Option<Num>,
    #[serde(borrow, rename = "time zone")]
    time_zone: Option<Cow<'a, str>>,
    channel: Option<Num>,
    #[serde(rename = "number of gages", alias = "number of gauges")]
    gauge_count: Option<Num>,
    data: Option<NullableF32s>,
    #[serde(rename = "quality factor")]
    quality: Option<NullableF32s>,
    #[serde(borrow, rename = "system status")]
    status: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "test name")]
    test_name: Option<Cow<'a, str>>,
    #[serde(borrow)]
    notes: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "software version")]
    software_version: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "hardware version")]
    hardware_version: Option<Cow<'a, str>>,
    #[serde(borrow, rename = "firmware version", alias = "frmware version")]
    firmware_version: Option<Cow<'a, str>>,
    #[serde(rename = "measurement rate")]
    measurement_rate: Option<Num>,
    #[serde(borrow)]
    sensors: Option<Vec<RawSensor<'a>>>,
    #[serde(borrow, alias = "gauges")]
    gages: Option<Vec<RawGauge<'a>>>,
    #[serde(borrow)]
    segments: Option<Vec<RawSegment<'a>>>,
}

fn s(v: Option<Cow<'_, str>>) -> String {
    v.map(Cow::into_owned).unwrap_or_default()
}

fn req<T>(v: Option<T>, kind: MessageKind, field: &'static str) -> Result<T, Defect> {
    v.ok_or(Defect::MissingField { kind, field })
}

/// A message parsed from JSON, before the checks that need the frame or decoder state.
pub(crate) struct Parsed {
    pub message: Message,
    /// `number of gages` as declared (measurement and tare).
    pub declared_gauges: Option<u64>,
}

/// Parses the JSON text of one message. `checksum` is the frame's checksum field (kept in
/// metadata to detect configuration changes).
pub(crate) fn parse_json(json: &[u8], checksum: u16, first: bool) -> Result<Parsed, Defect> {
    if let Some(p) = crate::fast::measurement(json) {
        return Ok(p);
    }
    parse_json_serde(json, checksum, first)
}

/// The serde path alone (every message type; the reference for the fast path).
pub(crate) fn parse_json_serde(json: &[u8], checksum: u16, first: bool) -> Result<Parsed, Defect> {
    let raw: RawMessage<'_> = serde_json::from_slice(json).map_err(|e| {
        // serde_json refuses a number beyond f64 (`1e400`) as a syntax error: it is valid
        // JSON, so it is counted as what it is.
        if e.to_string().starts_with("number out of range") {
            Defect::NumberOutOfRange {
                line: e.line(),
                column: e.column(),
            }
        } else {
            Defect::InvalidJson {
                line: e.line(),
                column: e.column(),
                reason: e.to_string(),
            }
        }
    })?;
    let Some(message_type) = raw.message_type.as_deref() else {
        return Err(Defect::MissingMessageType);
    };
    match message_type {
        "measurement" => {
            let k = MessageKind::Measurement;
            let m = Measurement {
                channel: req(int(raw.channel, k, "channel")?, k, "channel")?,
                sequence: req(
                    int(raw.sequence, k, "sequence number")?,
                    k,
                    "sequence number",
                )?,
                device_time: DeviceTime {
                    year: req(int(raw.year, k, "year")?, k, "year")?,
                    month: req(int(raw.month, k, "month")?, k, "month")?,
                    day: req(int(raw.day, k, "day")?, k, "day")?,
                    hours: req(int(raw.hours, k, "hours")?, k, "hours")?,
                    minutes: req(int(raw.minutes, k, "minutes")?, k, "minutes")?,
                    seconds: req(int(raw.seconds, k, "seconds")?, k, "seconds")?,
                    milliseconds: req(
                        int(raw.milliseconds, k, "milliseconds")?,
                        k,
                        "milliseconds",
                    )?,
                    time_zone: s(raw.time_zone),
                },
                serial: s(raw.serial),
                product: s(raw.product),
                version: req(
                    int(raw.version, k, "message version")?,
                    k,
                    "message version",
                )?,
                data: finite_f32s(req(raw.data, k, "data")?, k, "data")?,
                quality: finite_f32s(raw.quality.unwrap_or_default(), k, "quality factor")?,
            };
            let declared = req(
                int(raw.gauge_count, k, "number of gages")?,
                k,
                "number of gages",
            )?;
            Ok(Parsed {
                message: Message::Measurement(m),
                declared_gauges: Some(declared),
            })
        }
        "tare" => {
            let k = MessageKind::Tare;
            let t = Tare {
                channel: req(int(raw.channel, k, "channel")?, k, "channel")?,
                serial: s(raw.serial),
                product: s(raw.product),
                version: req(
                    int(raw.version, k, "message version")?,
                    k,
                    "message version",
                )?,
                data: finite_f32s(req(raw.data, k, "data")?, k, "data")?,
            };
            Ok(Parsed {
                message: Message::Tare(t),
                declared_gauges: int(raw.gauge_count, k, "number of gages")?,
            })
        }
        "metadata" => {
            let k = MessageKind::Metadata;
            let mut sensors: Vec<Sensor> = Vec::new();
            for (i, rs) in raw.sensors.unwrap_or_default().into_iter().enumerate() {
                let field = |name: &str| format!("sensors[{i}].{name}");
                let mut gauges = Vec::new();
                for g in rs.gages.unwrap_or_default() {
                    gauges.push(gauge(g));
                }
                let mut segments = Vec::new();
                for (j, sg) in rs.segments.unwrap_or_default().into_iter().enumerate() {
                    segments.push(segment(sg, &format!("sensors[{i}].segments[{j}]"))?);
                }
                sensors.push(Sensor {
                    channel: req(
                        int(rs.channel, k, &field("channel"))?,
                        k,
                        "sensors[].channel",
                    )?,
                    name: s(rs.name),
                    sensor_type: s(rs.sensor_type),
                    gauge_pitch_mm: float(rs.pitch_mm),
                    length_m: float(rs.length_m),
                    units: s(rs.units),
                    gauges,
                    segments,
                });
            }
            // Top-level gauges and segments (layout unverified): assign each to the sensor of
            // its `channel` key, or to the only sensor when there is one.
            let only = (sensors.len() == 1).then_some(0);
            for (j, g) in raw.gages.unwrap_or_default().into_iter().enumerate() {
                let name = format!("gages[{j}]");
                let channel: Option<u8> = int(g.channel, k, &format!("{name}.channel"))?;
                let idx = channel
                    .and_then(|c| sensors.iter().position(|s| s.channel == c))
                    .or(only);
                let g = gauge(g);
                if let Some(sensor) = idx.and_then(|i| sensors.get_mut(i)) {
                    sensor.gauges.push(g);
                }
            }
            for (j, sg) in raw.segments.unwrap_or_default().into_iter().enumerate() {
                let name = format!("segments[{j}]");
                let channel: Option<u8> = int(sg.channel, k, &format!("{name}.channel"))?;
                let idx = channel
                    .and_then(|c| sensors.iter().position(|s| s.channel == c))
                    .or(only);
                let sg = segment(sg, &name)?;
                if let Some(sensor) = idx.and_then(|i| sensors.get_mut(i)) {
                    sensor.segments.push(sg);
                }
            }
            let md = Metadata {
                version: int(raw.version, k, "message version")?.unwrap_or(0),
                product: s(raw.product),
                serial: s(raw.serial),
                status: raw.status.as_deref().map(SystemStatus::from_wire),
                test_name: s(raw.test_name),
                notes: s(raw.notes),
                software_version: s(raw.software_version),
                hardware_version: s(raw.hardware_version),
                firmware_version: s(raw.firmware_version),
                measurement_rate_hz: float(raw.measurement_rate),
                sensors,
                checksum,
                raw_json: String::from_utf8_lossy(json).into_owned(),
            };
            md.validate().map_err(Defect::InvalidMetadata)?;
            let message = if first && md.sensors.is_empty() {
                Message::Ack(md)
            } else {
                Message::Metadata(md)
            };
            Ok(Parsed {
                message,
                declared_gauges: None,
            })
        }
        other => Err(Defect::UnknownMessageType {
            message_type: other.chars().take(64).collect(),
        }),
    }
}

/// The values, or [`Defect::OutOfRange`] for the first finite number beyond f32's range.
fn finite_f32s(v: NullableF32s, kind: MessageKind, name: &str) -> Result<Vec<f32>, Defect> {
    match v.overflow {
        None => Ok(v.values),
        Some((index, value)) => Err(Defect::OutOfRange {
            kind,
            field: format!("{name}[{index}]"),
            value: format!("{value:e}"),
            expected: "a number within f32's range (|x| <= 3.4e38) or null",
        }),
    }
}

fn gauge(g: RawGauge<'_>) -> GaugeInfo {
    GaugeInfo {
        name: s(g.name),
        location_mm: float(g.location_mm).unwrap_or(f64::NAN),
    }
}

fn segment(sg: RawSegment<'_>, field: &str) -> Result<Segment, Defect> {
    let k = MessageKind::Metadata;
    Ok(Segment {
        name: s(sg.name),
        location_mm: float(sg.location_mm).unwrap_or(f64::NAN),
        size: int(sg.size, k, &format!("{field}.size"))?.unwrap_or(0),
    })
}

// ----------------------------------------------------------------------------------------
// Encoding (used by the simulator; formats like the manual: `", "` and `": "` separators)
// ----------------------------------------------------------------------------------------

struct JsonWriter<'o> {
    out: &'o mut Vec<u8>,
    first: bool,
}

impl<'o> JsonWriter<'o> {
    fn object(out: &'o mut Vec<u8>) -> Self {
        out.push(b'{');
        JsonWriter { out, first: true }
    }
    fn key(&mut self, k: &str) {
        if !self.first {
            self.out.extend_from_slice(b", ");
        }
        self.first = false;
        push_str(self.out, k);
        self.out.extend_from_slice(b": ");
    }
    fn str(&mut self, k: &str, v: &str) {
        self.key(k);
        push_str(self.out, v);
    }
    fn int(&mut self, k: &str, v: impl fmt::Display) {
        self.key(k);
        // Writing to a Vec cannot fail.
        let _ = write!(self.out, "{v}");
    }
    fn f64(&mut self, k: &str, v: f64) {
        self.key(k);
        push_f64(self.out, v);
    }
    fn f32s(&mut self, k: &str, v: &[f32]) {
        self.key(k);
        push_f32s(self.out, v);
    }
    fn end(self) {
        self.out.push(b'}');
    }
}

fn push_str(out: &mut Vec<u8>, v: &str) {
    // serde_json escapes correctly; writing a &str to a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *out, v);
}

/// Writes a number the way Python's `json.dumps` does for floats (`0.0`, `12.5`), `null` for
/// NaN and the infinities (JSON has no representation for them).
fn push_f64(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        out.extend_from_slice(b"null");
        return;
    }
    let start = out.len();
    let _ = write!(out, "{v}");
    if !out.get(start..).is_some_and(|s| s.contains(&b'.')) {
        out.extend_from_slice(b".0");
    }
}

fn push_f32(out: &mut Vec<u8>, v: f32) {
    if !v.is_finite() {
        out.extend_from_slice(b"null");
        return;
    }
    let start = out.len();
    let _ = write!(out, "{v}");
    if !out.get(start..).is_some_and(|s| s.contains(&b'.')) {
        out.extend_from_slice(b".0");
    }
}

fn push_f32s(out: &mut Vec<u8>, v: &[f32]) {
    out.push(b'[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            out.extend_from_slice(b", ");
        }
        push_f32(out, *x);
    }
    out.push(b']');
}

/// Appends the JSON text of a measurement (no framing). `number of gages` is `data.len()`.
pub fn measurement_json(m: &Measurement, out: &mut Vec<u8>) {
    let mut w = JsonWriter::object(out);
    w.str("message type", "measurement");
    w.int("message version", m.version);
    w.str("product", &m.product);
    w.str("system serial number", &m.serial);
    w.int("sequence number", m.sequence);
    let t = &m.device_time;
    w.int("year", t.year);
    w.int("month", t.month);
    w.int("day", t.day);
    w.int("hours", t.hours);
    w.int("minutes", t.minutes);
    w.int("seconds", t.seconds);
    w.int("milliseconds", t.milliseconds);
    w.str("time zone", &t.time_zone);
    w.int("channel", m.channel);
    w.int("number of gages", m.data.len());
    w.f32s("data", &m.data);
    w.f32s("quality factor", &m.quality);
    w.end();
}

/// Appends the JSON text of a tare message.
pub fn tare_json(t: &Tare, out: &mut Vec<u8>) {
    let mut w = JsonWriter::object(out);
    w.str("message type", "tare");
    w.int("message version", t.version);
    w.str("product", &t.product);
    w.str("system serial number", &t.serial);
    w.int("channel", t.channel);
    w.int("number of gages", t.data.len());
    w.f32s("data", &t.data);
    w.end();
}

/// Appends the JSON text of a metadata message (the `checksum` and `raw_json` fields are
/// ignored). Gauges and segments are written inside each sensor entry.
pub fn metadata_json(md: &Metadata, out: &mut Vec<u8>) {
    let mut w = JsonWriter::object(out);
    w.str("message type", "metadata");
    w.int("message version", md.version);
    w.str("product", &md.product);
    w.str("system serial number", &md.serial);
    if let Some(st) = &md.status {
        w.str("system status", st.as_str());
    }
    w.str("test name", &md.test_name);
    w.str("notes", &md.notes);
    w.str("software version", &md.software_version);
    w.str("hardware version", &md.hardware_version);
    w.str("firmware version", &md.firmware_version);
    if let Some(rate) = md.measurement_rate_hz {
        w.f64("measurement rate", rate);
    }
    w.key("sensors");
    w.out.push(b'[');
    for (i, sensor) in md.sensors.iter().enumerate() {
        if i > 0 {
            w.out.extend_from_slice(b", ");
        }
        let mut sw = JsonWriter::object(w.out);
        sw.int("channel", sensor.channel);
        sw.str("sensor name", &sensor.name);
        sw.str("sensor type", &sensor.sensor_type);
        if let Some(p) = sensor.gauge_pitch_mm {
            sw.f64("gage pitch (mm)", p);
        }
        if let Some(l) = sensor.length_m {
            sw.f64("length (m)", l);
        }
        sw.str("units", &sensor.units);
        sw.key("gages");
        sw.out.push(b'[');
        for (j, g) in sensor.gauges.iter().enumerate() {
            if j > 0 {
                sw.out.extend_from_slice(b", ");
            }
            let mut gw = JsonWriter::object(sw.out);
            gw.str("gage name", &g.name);
            gw.f64("location (mm)", g.location_mm);
            gw.end();
        }
        sw.out.push(b']');
        sw.key("segments");
        sw.out.push(b'[');
        for (j, seg) in sensor.segments.iter().enumerate() {
            if j > 0 {
                sw.out.extend_from_slice(b", ");
            }
            let mut gw = JsonWriter::object(sw.out);
            gw.str("segment name", &seg.name);
            gw.f64("location (mm)", seg.location_mm);
            gw.int("size", seg.size);
            gw.end();
        }
        sw.out.push(b']');
        sw.end();
    }
    w.out.push(b']');
    w.end();
}

/// Appends the JSON text of any message.
pub fn message_json(msg: &Message, out: &mut Vec<u8>) {
    match msg {
        Message::Ack(md) | Message::Metadata(md) => metadata_json(md, out),
        Message::Measurement(m) => measurement_json(m, out),
        Message::Tare(t) => tare_json(t, out),
    }
}

/// Frames JSON text already at `out[start..]`: appends `\r\n`, the checksum under `mode` as
/// `%04X` (CRC-16/ARC with CRLF when `mode` is [`CrcMode::Off`]) and the terminating NUL.
/// Returns the checksum written.
pub fn finish_frame(out: &mut Vec<u8>, start: usize, mode: CrcMode) -> u16 {
    let json = out.get(start..).unwrap_or_default();
    let crc = match mode {
        CrcMode::Off => CrcMode::ArcWithCrlf.compute(json),
        m => m.compute(json),
    }
    .unwrap_or(0);
    out.extend_from_slice(b"\r\n");
    push_hex4(out, crc);
    out.push(0);
    crc
}

/// Appends one complete OMSP frame (JSON, `\r\n`, 4 hex CRC, NUL) for `msg`.
pub fn encode_frame(msg: &Message, mode: CrcMode, out: &mut Vec<u8>) -> u16 {
    let start = out.len();
    message_json(msg, out);
    finish_frame(out, start, mode)
}
