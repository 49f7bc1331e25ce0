//! OMSP (ODiSI Measurement Streaming Protocol): sans-IO codec, async client and simulated
//! interrogator. See `README.md` in this crate for connecting to a real ODiSI.
#![doc = include_str!("../README.md")]

pub mod checksum;
pub mod decoder;
pub mod error;
mod fast;
pub mod message;

pub use checksum::{CrcMode, MismatchPolicy, UnknownCrcMode};
pub use decoder::{
    Counter, DEFAULT_MAX_MESSAGE_LEN, Decoder, DecoderConfig, DecoderStats, Event, Frame,
    SequenceScope,
};
pub use error::{Defect, Error, LayoutError};
pub use message::{
    DeviceTime, GaugeInfo, MAX_GAUGES_PER_CHANNEL, Measurement, Message, MessageKind, Metadata,
    Segment, Sensor, SystemStatus, Tare, encode_frame,
};
pub mod client;
pub mod sim;

pub use client::{
    Client, ClientConfig, ClientEvent, ClientStats, Connector, DEFAULT_PORT, Received, TcpConnector,
};
pub use sim::{
    Profile, ProfileSource, SensorLayout, SensorSpec, SimConfig, SimHandle, SimServer, SimStats,
    StrainSource,
};

/// Host time now: ns since the Unix epoch (0 if the clock is before 1970).
pub fn system_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Runs only the measurement fast path (for benches and the fuzz target); `true` if it
/// accepted the input.
#[doc(hidden)]
pub fn __fast_measurement_accepts(json: &[u8]) -> bool {
    fast::measurement(json).is_some()
}

/// The measurement fast path with its number arrays read element by element (the path
/// before their separators were found a block at a time), for the bench's comparison; `true`
/// if it accepted the input.
#[doc(hidden)]
pub fn __fast_measurement_accepts_element_by_element(json: &[u8]) -> bool {
    fast::measurement_with(json, false).is_some()
}

/// Checks that the measurement fast path and the serde path agree on `json` (for tests and
/// the fuzz target). Panics on a disagreement; returns whether the fast path accepted.
#[doc(hidden)]
#[allow(clippy::panic)]
pub fn __check_fast_path(json: &[u8]) -> bool {
    fast::agree(json)
}

/// Decodes `bytes` as one OMSP frame and, for any metadata message that comes out, builds every
/// sensor's gauge positions (for the metadata fuzz target and its stable smoke test). Panics
/// if a delivered layout is invalid or larger than [`MAX_GAUGES_PER_CHANNEL`]; returns the
/// number of metadata messages delivered.
#[doc(hidden)]
#[allow(clippy::panic)]
pub fn __fuzz_metadata(json: &[u8]) -> usize {
    let mut frame = json.to_vec();
    message::finish_frame(&mut frame, 0, CrcMode::Off);
    let mut dec = Decoder::new(DecoderConfig {
        crc_mode: CrcMode::Off,
        ..DecoderConfig::default()
    });
    // Twice: the first frame of a connection may be taken as the acknowledgement.
    dec.push(&frame, 0);
    dec.push(&frame, 1);
    let mut delivered = 0;
    while let Some(ev) = dec.poll_event() {
        let Event::Message(f) = ev else { continue };
        let (Message::Metadata(md) | Message::Ack(md)) = f.message else {
            continue;
        };
        delivered += 1;
        if let Err(e) = md.validate() {
            panic!("delivered metadata fails its own check: {e}");
        }
        for s in &md.sensors {
            match s.gauge_positions_mm() {
                Ok(Some(p)) => assert!(p.len() <= MAX_GAUGES_PER_CHANNEL),
                Ok(None) => {}
                Err(e) => panic!("delivered layout refused: {e}"),
            }
            let _ = s.first_gauge_and_pitch_mm();
        }
    }
    delivered
}
