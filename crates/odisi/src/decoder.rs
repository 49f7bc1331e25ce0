//! The sans-IO OMSP decoder: bytes in, typed messages and defects out.
//!
//! ```
//! use odisi::{Decoder, DecoderConfig, Event, Message};
//! let mut dec = Decoder::new(DecoderConfig::default());
//! dec.push(b"garbage{\"message type\": \"metadata\", \"sensors\": []}\r\n0000\0", 1_000);
//! while let Some(ev) = dec.poll_event() {
//!     match ev {
//!         Event::Message(frame) => assert!(matches!(frame.message, Message::Ack(_))),
//!         Event::Defect(d) => println!("{d}"),
//!     }
//! }
//! assert_eq!(dec.stats().garbage_bytes, 7);
//! ```

use std::collections::VecDeque;

use crate::checksum::{CrcMode, MismatchPolicy, parse_hex4};
use crate::error::Defect;
use crate::message::{Message, parse_json};

/// Default maximum frame length (JSON + `\r\n` + 4 hex, without the NUL): 2 MiB. The largest
/// ODiSI configuration streams about 38,500 gauges per message; at up to ~54 bytes per gauge
/// for the `data` and `quality factor` entries together that is ~2.1 MB, so 2 MiB holds it
/// with the number formatting seen so far (about 20 bytes per gauge) with a wide margin.
pub const DEFAULT_MAX_MESSAGE_LEN: usize = 2 * 1024 * 1024;

/// Whether `sequence number` counts per channel or across all channels. The manual says it
/// "goes up by one per transmission" without saying which: with one channel both agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum SequenceScope {
    /// One counter per channel (default).
    #[default]
    PerChannel,
    /// One counter for all measurement messages of all channels.
    Global,
}

/// Decoder settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecoderConfig {
    /// Which CRC variant to check (default [`CrcMode::ArcWithCrlf`]).
    pub crc_mode: CrcMode,
    /// What to do with a checksum mismatch (default [`MismatchPolicy::Deliver`]: report and
    /// deliver, since the variant is unverified on hardware).
    pub on_mismatch: MismatchPolicy,
    /// Maximum frame length in bytes, NUL excluded (default [`DEFAULT_MAX_MESSAGE_LEN`]).
    /// The decoder never buffers more than this.
    pub max_message_len: usize,
    /// How sequence numbers are tracked.
    pub sequence_scope: SequenceScope,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            crc_mode: CrcMode::default(),
            on_mismatch: MismatchPolicy::default(),
            max_message_len: DEFAULT_MAX_MESSAGE_LEN,
            sequence_scope: SequenceScope::default(),
        }
    }
}

/// A delivered message with what the decoder knows about its frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The message.
    pub message: Message,
    /// Host time (ns since the Unix epoch) passed to the [`Decoder::push`] that completed
    /// the frame.
    pub host_time_ns: u64,
    /// The checksum field of the frame.
    pub checksum: u16,
    /// `Some(true)` if the checksum matched, `Some(false)` if it did not (delivered under
    /// [`MismatchPolicy::Deliver`]), `None` with [`CrcMode::Off`].
    pub checksum_ok: Option<bool>,
}

/// What the decoder produces.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // messages are the common case: boxing would cost an allocation each
pub enum Event {
    /// A message.
    Message(Frame),
    /// A defect in the input; see [`Defect`] for whether a frame was dropped.
    Defect(Defect),
}

/// Counters for everything the decoder has seen. All counts are since construction (a
/// [`Decoder::reset`] keeps them).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[allow(missing_docs)] // the names say it; see the matching `Defect` variants
pub struct DecoderStats {
    pub bytes: u64,
    /// NUL-terminated frames seen.
    pub frames: u64,
    pub acks: u64,
    pub metadata: u64,
    pub measurements: u64,
    pub tares: u64,
    pub garbage: u64,
    pub garbage_bytes: u64,
    pub truncated: u64,
    pub truncated_bytes: u64,
    pub too_long: u64,
    pub too_long_bytes: u64,
    pub bad_trailer: u64,
    pub no_message: u64,
    pub checksum_mismatch: u64,
    /// Frames dropped because of a checksum mismatch ([`MismatchPolicy::Drop`]).
    pub checksum_dropped: u64,
    pub invalid_json: u64,
    pub missing_message_type: u64,
    pub unknown_message_type: u64,
    pub missing_field: u64,
    pub unknown_version: u64,
    pub invalid_channel: u64,
    pub gauge_count_mismatch: u64,
    pub quality_count_mismatch: u64,
    pub empty_data: u64,
    pub sequence_gaps: u64,
    /// Sum of `missing` over all sequence gaps.
    pub sequence_missing: u64,
    pub sequence_backwards: u64,
    pub layout_mismatch: u64,
    /// Numbers that do not fit their field (including numbers beyond f64).
    pub out_of_range: u64,
    /// Metadata messages dropped for their sensor layout.
    pub invalid_metadata: u64,
}

/// One counter of [`DecoderStats`], named for people.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counter {
    /// What it counts, e.g. `"checksum mismatches"`.
    pub name: &'static str,
    /// The count.
    pub value: u64,
    /// Whether it counts defects (each defect event once), rather than traffic or the size of
    /// a defect (bytes, missing messages).
    pub defect: bool,
}

impl DecoderStats {
    /// Every counter, named, in a fixed order. The list is exhaustive by construction (a new
    /// field does not compile until it is listed here), so a summary built from it shows
    /// every kind of defect.
    pub fn counters(&self) -> Vec<Counter> {
        let DecoderStats {
            bytes,
            frames,
            acks,
            metadata,
            measurements,
            tares,
            garbage,
            garbage_bytes,
            truncated,
            truncated_bytes,
            too_long,
            too_long_bytes,
            bad_trailer,
            no_message,
            checksum_mismatch,
            checksum_dropped,
            invalid_json,
            missing_message_type,
            unknown_message_type,
            missing_field,
            unknown_version,
            invalid_channel,
            gauge_count_mismatch,
            quality_count_mismatch,
            empty_data,
            sequence_gaps,
            sequence_missing,
            sequence_backwards,
            layout_mismatch,
            out_of_range,
            invalid_metadata,
        } = *self;
        let c = |name, value, defect| Counter {
            name,
            value,
            defect,
        };
        vec![
            c("bytes", bytes, false),
            c("frames", frames, false),
            c("acknowledgements", acks, false),
            c("metadata messages", metadata, false),
            c("measurements", measurements, false),
            c("tare messages", tares, false),
            c("checksum mismatches", checksum_mismatch, true),
            c("frames dropped for their checksum", checksum_dropped, false),
            c("garbage runs", garbage, true),
            c("garbage bytes", garbage_bytes, false),
            c("truncated messages", truncated, true),
            c("truncated bytes", truncated_bytes, false),
            c("frames over the size limit", too_long, true),
            c("bytes of oversized frames", too_long_bytes, false),
            c("bad trailers", bad_trailer, true),
            c("frames without a message", no_message, true),
            c("invalid JSON", invalid_json, true),
            c("numbers out of range", out_of_range, true),
            c("missing message type", missing_message_type, true),
            c("unknown message type", unknown_message_type, true),
            c("missing fields", missing_field, true),
            c("unknown versions", unknown_version, true),
            c("invalid channels", invalid_channel, true),
            c("gauge-count mismatches", gauge_count_mismatch, true),
            c("quality-count mismatches", quality_count_mismatch, true),
            c("empty frames", empty_data, true),
            c("sequence gaps", sequence_gaps, true),
            c("messages missing in gaps", sequence_missing, false),
            c("sequence jumps back", sequence_backwards, true),
            c(
                "layout mismatches (metadata vs frames)",
                layout_mismatch,
                true,
            ),
            c("metadata dropped for its layout", invalid_metadata, true),
        ]
    }

    /// Total defects of any kind (each event counted once).
    pub fn defects(&self) -> u64 {
        self.counters()
            .iter()
            .filter(|c| c.defect)
            .map(|c| c.value)
            .sum()
    }

    /// The defect counters that are not zero, with the sizes that go with them (bytes,
    /// missing messages), as `name count` pairs: what a summary prints.
    pub fn nonzero_defects(&self) -> Vec<(&'static str, u64)> {
        self.counters()
            .into_iter()
            .filter(|c| c.value > 0 && (c.defect || !is_traffic(c.name)))
            .map(|c| (c.name, c.value))
            .collect()
    }
}

fn is_traffic(name: &str) -> bool {
    matches!(
        name,
        "bytes"
            | "frames"
            | "acknowledgements"
            | "metadata messages"
            | "measurements"
            | "tare messages"
    )
}

/// Channels are 1..=8; index 0 is the global sequence counter.
const SLOTS: usize = 9;

/// The sans-IO decoder. Feed it bytes with [`Decoder::push`], take events with
/// [`Decoder::poll_event`]. Never panics and never buffers more than
/// [`DecoderConfig::max_message_len`] bytes of an incomplete frame.
#[derive(Debug)]
pub struct Decoder {
    config: DecoderConfig,
    /// Bytes of the incomplete frame (after the last NUL).
    buf: Vec<u8>,
    /// `Some(n)`: skipping an oversized frame, `n` bytes skipped so far.
    skipping: Option<usize>,
    /// The next message is the first of a connection (an empty metadata message is the ack).
    first: bool,
    events: VecDeque<Event>,
    stats: DecoderStats,
    last_sequence: [Option<u32>; SLOTS],
    /// Gauge count per channel from the latest metadata.
    layout: [Option<usize>; SLOTS],
    /// Channels whose layout mismatch has been reported (reported once until it changes).
    layout_reported: [Option<usize>; SLOTS],
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder::new(DecoderConfig::default())
    }
}

impl Decoder {
    /// A decoder with `config`.
    pub fn new(config: DecoderConfig) -> Self {
        Decoder {
            config,
            buf: Vec::new(),
            skipping: None,
            first: true,
            events: VecDeque::new(),
            stats: DecoderStats::default(),
            last_sequence: [None; SLOTS],
            layout: [None; SLOTS],
            layout_reported: [None; SLOTS],
        }
    }

    /// The settings.
    pub fn config(&self) -> &DecoderConfig {
        &self.config
    }

    /// The counters.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes of an incomplete frame held (always ≤ `max_message_len`).
    pub fn buffered_len(&self) -> usize {
        self.buf.len()
    }

    /// Events waiting to be taken.
    pub fn pending_events(&self) -> usize {
        self.events.len()
    }

    /// Takes the next event.
    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// Feeds bytes received at host time `now_ns`. Complete frames are decoded at once; the
    /// rest is buffered.
    pub fn push(&mut self, mut input: &[u8], now_ns: u64) {
        self.stats.bytes += input.len() as u64;
        let max = self.config.max_message_len;
        while !input.is_empty() {
            let nul = memchr::memchr(0, input);
            if let Some(skipped) = self.skipping {
                match nul {
                    Some(i) => {
                        self.skipping = None;
                        self.report_too_long(skipped + i);
                        input = input.get(i + 1..).unwrap_or_default();
                    }
                    None => {
                        self.skipping = Some(skipped + input.len());
                        return;
                    }
                }
                continue;
            }
            match nul {
                Some(i) => {
                    let part = input.get(..i).unwrap_or_default();
                    input = input.get(i + 1..).unwrap_or_default();
                    let len = self.buf.len() + part.len();
                    if len > max {
                        self.buf.clear();
                        self.stats.too_long += 1;
                        self.report_too_long(len);
                    } else if self.buf.is_empty() {
                        self.frame(part, now_ns);
                    } else {
                        let mut frame = std::mem::take(&mut self.buf);
                        frame.extend_from_slice(part);
                        self.frame(&frame, now_ns);
                        frame.clear();
                        self.buf = frame;
                    }
                }
                None => {
                    let len = self.buf.len() + input.len();
                    if len > max {
                        // Counted now, so that a stream that never sends a NUL shows it;
                        // reported with its full length when the NUL comes.
                        self.buf.clear();
                        self.stats.too_long += 1;
                        self.skipping = Some(len);
                    } else {
                        self.buf.extend_from_slice(input);
                    }
                    return;
                }
            }
        }
    }

    /// Ends the current connection: an incomplete frame is reported as truncated (or too
    /// long), and the next message is treated as the first of a new connection. Sequence
    /// tracking and metadata are kept, so a gap across a reconnect is reported.
    pub fn reset(&mut self) {
        if let Some(skipped) = self.skipping.take() {
            self.report_too_long(skipped);
        }
        if !self.buf.is_empty() {
            let bytes = self.buf.len();
            self.buf.clear();
            self.stats.truncated += 1;
            self.stats.truncated_bytes += bytes as u64;
            self.defect(Defect::TruncatedMessage { bytes });
        }
        self.first = true;
    }

    /// Reports an oversized frame (already counted in `too_long`) of `len` bytes.
    fn report_too_long(&mut self, len: usize) {
        self.stats.too_long_bytes += len as u64;
        let max = self.config.max_message_len;
        self.defect(Defect::FrameTooLong { len, max });
    }

    fn defect(&mut self, d: Defect) {
        self.events.push_back(Event::Defect(d));
    }

    /// One NUL-terminated frame (NUL excluded).
    fn frame(&mut self, frame: &[u8], now_ns: u64) {
        self.stats.frames += 1;
        let n = frame.len();
        // Trailer: `\r\n` + 4 hex digits.
        let checksum = match (
            n.checked_sub(6).and_then(|s| frame.get(s..n - 4)),
            n.checked_sub(4).and_then(|s| frame.get(s..)),
        ) {
            (Some(b"\r\n"), Some(hex)) => parse_hex4(hex),
            _ => None,
        };
        let (Some(checksum), Some(json)) = (checksum, frame.get(..n.saturating_sub(6))) else {
            if n == 0 {
                // A stray NUL.
                self.stats.garbage += 1;
                self.stats.garbage_bytes += 1;
                self.defect(Defect::Garbage { bytes: 1 });
            } else {
                self.stats.bad_trailer += 1;
                self.defect(Defect::BadTrailer { len: n });
            }
            return;
        };
        // The JSON text ends at its last `}` (whitespace before `\r\n` is tolerated).
        let Some(end) = json.iter().rposition(|b| !b.is_ascii_whitespace()) else {
            self.stats.no_message += 1;
            self.defect(Defect::NoMessage { len: n });
            return;
        };
        let Some(json) = json.get(..=end).filter(|j| j.last() == Some(&b'}')) else {
            self.stats.bad_trailer += 1;
            self.defect(Defect::BadTrailer { len: n });
            return;
        };

        // Fast path: the whole frame is one object.
        let mut parsed = None;
        let mut whole_err = None;
        if json.first() == Some(&b'{') {
            match parse_json(json, checksum, self.first) {
                Ok(p) => parsed = Some((p, json)),
                Err(e) => whole_err = Some(e),
            }
        }
        if parsed.is_none() {
            // Resynchronise: the last complete object that ends at the trailer.
            match find_object_ending_at_end(json) {
                Some(start) if start > 0 => {
                    let prefix = json.get(..start).unwrap_or_default();
                    if prefix.contains(&b'{') {
                        self.stats.truncated += 1;
                        self.stats.truncated_bytes += start as u64;
                        self.defect(Defect::TruncatedMessage { bytes: start });
                    } else {
                        self.stats.garbage += 1;
                        self.stats.garbage_bytes += start as u64;
                        self.defect(Defect::Garbage { bytes: start });
                    }
                    let candidate = json.get(start..).unwrap_or_default();
                    match parse_json(candidate, checksum, self.first) {
                        Ok(p) => parsed = Some((p, candidate)),
                        Err(e) => {
                            self.count_parse_error(&e);
                            self.defect(e);
                            return;
                        }
                    }
                }
                _ => {
                    match whole_err {
                        Some(e) => {
                            self.count_parse_error(&e);
                            self.defect(e);
                        }
                        None => {
                            self.stats.no_message += 1;
                            self.defect(Defect::NoMessage { len: n });
                        }
                    }
                    return;
                }
            }
        }
        let Some((parsed, region)) = parsed else {
            return;
        };

        // Checksum.
        let computed = self.config.crc_mode.compute(region);
        let checksum_ok = computed.map(|c| c == checksum);
        if let (Some(computed), Some(false)) = (computed, checksum_ok) {
            self.stats.checksum_mismatch += 1;
            let delivered = self.config.on_mismatch == MismatchPolicy::Deliver;
            self.defect(Defect::ChecksumMismatch {
                expected: checksum,
                computed,
                mode: self.config.crc_mode,
                delivered,
            });
            if !delivered {
                self.stats.checksum_dropped += 1;
                return;
            }
        }

        if let Some(message) = self.check(parsed) {
            self.first = false;
            match &message {
                Message::Ack(_) => self.stats.acks += 1,
                Message::Metadata(_) => self.stats.metadata += 1,
                Message::Measurement(_) => self.stats.measurements += 1,
                Message::Tare(_) => self.stats.tares += 1,
            }
            self.events.push_back(Event::Message(Frame {
                message,
                host_time_ns: now_ns,
                checksum,
                checksum_ok,
            }));
        }
    }

    fn count_parse_error(&mut self, e: &Defect) {
        match e {
            Defect::InvalidJson { .. } => self.stats.invalid_json += 1,
            Defect::MissingMessageType => self.stats.missing_message_type += 1,
            Defect::UnknownMessageType { .. } => self.stats.unknown_message_type += 1,
            Defect::MissingField { .. } => self.stats.missing_field += 1,
            Defect::OutOfRange { .. } | Defect::NumberOutOfRange { .. } => {
                self.stats.out_of_range += 1;
            }
            Defect::InvalidMetadata(_) => self.stats.invalid_metadata += 1,
            _ => {}
        }
    }

    /// Checks that need decoder state; returns the message if it is to be delivered.
    fn check(&mut self, parsed: crate::message::Parsed) -> Option<Message> {
        let message = parsed.message;
        let kind = message.kind();
        let version = match &message {
            Message::Measurement(m) => Some(m.version),
            Message::Tare(t) => Some(t.version),
            Message::Ack(md) | Message::Metadata(md) => (md.version != 0).then_some(md.version),
        };
        if let Some(version) = version.filter(|v| !matches!(v, 1 | 2)) {
            self.stats.unknown_version += 1;
            self.defect(Defect::UnknownVersion { kind, version });
        }
        match message {
            Message::Measurement(m) => {
                if !(1..=8).contains(&m.channel) {
                    self.stats.invalid_channel += 1;
                    self.defect(Defect::InvalidChannel {
                        kind,
                        channel: m.channel,
                    });
                    return None;
                }
                self.track_sequence(m.channel, m.sequence);
                if m.data.is_empty() {
                    self.stats.empty_data += 1;
                    self.defect(Defect::EmptyData {
                        channel: m.channel,
                        sequence: m.sequence,
                    });
                    return None;
                }
                let declared = parsed.declared_gauges.unwrap_or(0);
                if declared != m.data.len() as u64 {
                    self.stats.gauge_count_mismatch += 1;
                    self.defect(Defect::GaugeCountMismatch {
                        kind,
                        channel: m.channel,
                        sequence: m.sequence,
                        declared,
                        found: m.data.len(),
                    });
                    return None;
                }
                if !m.quality.is_empty() && m.quality.len() != m.data.len() {
                    self.stats.quality_count_mismatch += 1;
                    self.defect(Defect::QualityCountMismatch {
                        channel: m.channel,
                        sequence: m.sequence,
                        data: m.data.len(),
                        quality: m.quality.len(),
                    });
                    return None;
                }
                let slot = usize::from(m.channel);
                let expected = self.layout.get(slot).copied().flatten();
                if let Some(expected) = expected.filter(|&e| e != m.data.len()) {
                    self.stats.layout_mismatch += 1;
                    if let Some(r) = self.layout_reported.get_mut(slot)
                        && *r != Some(m.data.len())
                    {
                        *r = Some(m.data.len());
                        self.defect(Defect::LayoutMismatch {
                            channel: m.channel,
                            metadata: expected,
                            measurement: m.data.len(),
                        });
                    }
                }
                Some(Message::Measurement(m))
            }
            Message::Tare(t) => {
                if !(1..=8).contains(&t.channel) {
                    self.stats.invalid_channel += 1;
                    self.defect(Defect::InvalidChannel {
                        kind,
                        channel: t.channel,
                    });
                    return None;
                }
                if let Some(declared) = parsed.declared_gauges
                    && declared != t.data.len() as u64
                {
                    self.stats.gauge_count_mismatch += 1;
                    self.defect(Defect::GaugeCountMismatch {
                        kind,
                        channel: t.channel,
                        sequence: 0,
                        declared,
                        found: t.data.len(),
                    });
                    return None;
                }
                Some(Message::Tare(t))
            }
            Message::Metadata(md) => {
                self.layout = [None; SLOTS];
                self.layout_reported = [None; SLOTS];
                for s in &md.sensors {
                    if let Some(slot) = self.layout.get_mut(usize::from(s.channel)) {
                        *slot = s.gauge_count().ok().flatten();
                    }
                }
                Some(Message::Metadata(md))
            }
            ack @ Message::Ack(_) => Some(ack),
        }
    }

    fn track_sequence(&mut self, channel: u8, got: u32) {
        let (slot, channel) = match self.config.sequence_scope {
            SequenceScope::PerChannel => (usize::from(channel), channel),
            SequenceScope::Global => (0, 0),
        };
        let Some(last) = self.last_sequence.get_mut(slot) else {
            return;
        };
        let prev = last.replace(got);
        let Some(prev) = prev else { return };
        let expected = prev.wrapping_add(1);
        if got == expected {
            return;
        }
        let ahead = got.wrapping_sub(expected);
        if ahead < 1 << 31 {
            self.stats.sequence_gaps += 1;
            self.stats.sequence_missing += u64::from(ahead);
            self.defect(Defect::SequenceGap {
                channel,
                expected,
                got,
                missing: ahead,
            });
        } else {
            self.stats.sequence_backwards += 1;
            self.defect(Defect::SequenceBackwards {
                channel,
                expected,
                got,
            });
        }
    }

    /// Forgets sequence history (e.g. when the user knows the interrogator restarted).
    pub fn forget_sequences(&mut self) {
        self.last_sequence = [None; SLOTS];
    }
}

/// Start of the JSON object that ends exactly at the last byte of `json` (which is `}`),
/// scanning candidate `{` positions from the left, skipping position 0's failed attempt.
/// The total work is bounded by a few passes over `json`.
fn find_object_ending_at_end(json: &[u8]) -> Option<usize> {
    let end = json.len().checked_sub(1)?;
    let mut budget = json.len().saturating_mul(8).saturating_add(1024);
    for start in memchr::memchr_iter(b'{', json) {
        match object_end(json, start, &mut budget) {
            Scan::Closed(e) if e == end => return Some(start),
            Scan::OutOfBudget => return None,
            _ => {}
        }
    }
    None
}

enum Scan {
    Closed(usize),
    Open,
    OutOfBudget,
}

/// Index of the `}` matching the `{` at `start`, aware of JSON strings and escapes.
fn object_end(json: &[u8], start: usize, budget: &mut usize) -> Scan {
    let mut depth: usize = 0;
    let mut in_string = false;
    let mut escape = false;
    for (i, &b) in json.iter().enumerate().skip(start) {
        if *budget == 0 {
            return Scan::OutOfBudget;
        }
        *budget -= 1;
        if in_string {
            if escape {
                escape = false;
            } else if b == b'\\' {
                escape = true;
            } else if b == b'"' {
                in_string = false;
            }
            continue;
        }
        match b {
            b'"' => in_string = true,
            b'{' | b'[' => depth += 1,
            b'}' | b']' => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    return if b == b'}' {
                        Scan::Closed(i)
                    } else {
                        Scan::Open
                    };
                }
            }
            _ => {}
        }
    }
    Scan::Open
}

#[cfg(test)]
#[path = "decoder_tests.rs"]
mod tests;
