//! A bounded, seeded run of the metadata fuzz target (`crates/odisi/fuzz`, `cargo fuzz run
//! metadata` on nightly) on stable, so CI exercises it on every `make test`: seed metadata
//! messages mutated with hostile numbers, cut, duplicated and bit-flipped. Each input must go
//! through the decoder without a panic, and every layout delivered must pass its check. The
//! measurement half does the same for the measurement fast path (`measurement_fast_path_fuzz_smoke`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use odisi::{CrcMode, Message, Metadata, Segment, Sensor, encode_frame};

/// xorshift64*: a fixed seed gives the same inputs on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const NUMBERS: &[&str] = &[
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775808",
    "100000",
    "100001",
    "200000000",
    "-1",
    "0",
    "1e308",
    "1e400",
    "-1e308",
    "0.5",
    "null",
    "\"12\"",
    "[]",
    "{}",
];

fn seeds() -> Vec<Vec<u8>> {
    let robot = Metadata {
        version: 2,
        status: Some(odisi::SystemStatus::Measuring),
        sensors: vec![Sensor {
            channel: 1,
            name: "robot".into(),
            gauge_pitch_mm: Some(0.65),
            length_m: Some(0.2),
            gauges: vec![odisi::GaugeInfo {
                name: "base".into(),
                location_mm: 10.0,
            }],
            segments: vec![
                Segment {
                    name: "a".into(),
                    location_mm: 10.0,
                    size: 131,
                },
                Segment {
                    name: "b".into(),
                    location_mm: 100.0,
                    size: 131,
                },
            ],
            ..Sensor::default()
        }],
        ..Metadata::default()
    };
    let mut encoded = Vec::new();
    encode_frame(&Message::Metadata(robot), CrcMode::Off, &mut encoded);
    // Without the trailer (the target adds one).
    let json = encoded[..encoded.len() - 7].to_vec();
    vec![
        json,
        br#"{"message type": "metadata", "sensors": [{"channel": 1, "gauge pitch (mm)": 1.3}], "gages": [{"name": "a", "location": 5.0}], "segments": [{"segment name": "s", "location (mm)": 5.0, "size": 3, "channel": 1}]}"#.to_vec(),
        br#"{"message type": "metadata", "message version": 2, "sensors": [{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{"size": 9223372036854775808}, {"size": 9223372036854776071}]}, {"channel": 2, "segments": [{"size": 5}]}]}"#.to_vec(),
    ]
}

fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(5) {
            0 if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 => {
                // Replace the number at a random digit with a hostile one.
                let digits: Vec<usize> = (0..v.len()).filter(|&i| v[i].is_ascii_digit()).collect();
                if let Some(&at) = digits.get(rng.below(digits.len())) {
                    let start = (0..=at)
                        .rev()
                        .take_while(|&i| v[i].is_ascii_digit() || v[i] == b'.' || v[i] == b'-')
                        .last()
                        .unwrap_or(at);
                    let end = (at..v.len())
                        .take_while(|&i| v[i].is_ascii_digit() || v[i] == b'.' || v[i] == b'e')
                        .last()
                        .map_or(at + 1, |e| e + 1);
                    let n = NUMBERS[rng.below(NUMBERS.len())].as_bytes();
                    v.splice(start..end, n.iter().copied());
                }
            }
            2 if !v.is_empty() => {
                let a = rng.below(v.len());
                let b = (a + 1 + rng.below(64)).min(v.len());
                v.drain(a..b);
            }
            3 if !v.is_empty() => {
                let a = rng.below(v.len());
                let b = (a + 1 + rng.below(128)).min(v.len());
                let piece = v[a..b].to_vec();
                let at = rng.below(v.len());
                v.splice(at..at, piece);
            }
            _ => {
                // Another segment, of a hostile size.
                if let Some(at) = v.windows(13).position(|w| w == b"\"segments\": [") {
                    let n = NUMBERS[rng.below(NUMBERS.len())];
                    let seg = format!(r#"{{"size": {n}}}, "#);
                    v.splice(at + 13..at + 13, seg.bytes());
                }
            }
        }
    }
    v
}

#[test]
fn metadata_fuzz_smoke() {
    let seeds = seeds();
    // The well-formed seeds are delivered (twice: acknowledgement, then metadata); the hostile
    // one (sizes whose sum wraps to 263) is refused whole, without a panic.
    let (hostile, valid) = seeds.split_last().expect("seeds");
    for s in valid {
        assert_eq!(
            odisi::__fuzz_metadata(s),
            2,
            "{}",
            String::from_utf8_lossy(s)
        );
    }
    assert_eq!(
        odisi::__fuzz_metadata(hostile),
        0,
        "{}",
        String::from_utf8_lossy(hostile)
    );
    let mut rng = Rng(0x5EED_0D15_1000_0001);
    let mut delivered = 0;
    let iterations = 4000;
    for _ in 0..iterations {
        let base = &seeds[rng.below(seeds.len())];
        let input = mutate(&mut rng, base);
        delivered += odisi::__fuzz_metadata(&input);
    }
    // The mutations must leave a share of valid messages, or the run tests only the parser's
    // first error.
    assert!(
        delivered > iterations / 10,
        "only {delivered} metadata delivered"
    );
}

/// An encoded measurement of `gauges` gauges, values of 1 to 9 significant digits.
fn measurement_json(gauges: usize) -> Vec<u8> {
    let data: Vec<f32> = (0..gauges)
        .map(|k| {
            let k = k as f32;
            if k as usize % 37 == 5 {
                f32::NAN
            } else {
                1234.5 * (k * 0.1).sin() - 17.25
            }
        })
        .collect();
    let m = odisi::Measurement {
        channel: 1,
        sequence: 7,
        device_time: odisi::DeviceTime::default(),
        serial: "SIM0001".into(),
        product: "ODiSI 6000".into(),
        version: 2,
        quality: (0..gauges).map(|k| (k % 100) as f32 / 100.0).collect(),
        data,
    };
    let mut frame = Vec::new();
    encode_frame(&Message::Measurement(m), CrcMode::Off, &mut frame);
    // Without the trailer: `\r\n` + 4 hex + NUL.
    frame.truncate(frame.len() - 7);
    frame
}

/// The measurement half of the decoder fuzz target (`cargo fuzz run decoder`) on stable:
/// measurement messages long enough for the fast path's separator blocks, mutated where the
/// number arrays are (bytes of the number alphabet, separators and whitespace put in, taken
/// out or flipped), must give the same acceptance and bits by separators as element by
/// element, and the serde path's result wherever the fast path accepts
/// (`__check_fast_path` panics otherwise).
#[test]
fn measurement_fast_path_fuzz_smoke() {
    const ALPHABET: &[u8] = b"0123456789.-+eE, \n]null[\"";
    let seeds = [measurement_json(263), measurement_json(90)];
    for s in &seeds {
        assert!(odisi::__check_fast_path(s));
    }
    let mut rng = Rng(0x5EED_0D15_1000_0002);
    let mut accepted = 0;
    let iterations = 1500;
    for _ in 0..iterations {
        let mut v = seeds[rng.below(seeds.len())].clone();
        let data = v.windows(9).position(|w| w == b"\"data\": [").unwrap() + 9;
        for _ in 0..1 + rng.below(3) {
            let at = data + rng.below(v.len() - data - 1);
            match rng.below(4) {
                0 => v[at] = ALPHABET[rng.below(ALPHABET.len())],
                1 => v.insert(at, ALPHABET[rng.below(ALPHABET.len())]),
                2 => {
                    v.remove(at);
                }
                _ => v[at] ^= 1 << rng.below(8),
            }
        }
        accepted += usize::from(odisi::__check_fast_path(&v));
        // And through the decoder, which must not panic.
        let mut frame = v.clone();
        frame.extend_from_slice(b"\r\n0000\0");
        let mut dec = odisi::Decoder::new(odisi::DecoderConfig {
            crc_mode: CrcMode::Off,
            ..odisi::DecoderConfig::default()
        });
        dec.push(&frame, 0);
        while dec.poll_event().is_some() {}
    }
    // Many mutations keep the message valid (a digit for a digit): both outcomes are tested.
    assert!(
        accepted > iterations / 10 && accepted < iterations * 9 / 10,
        "fast path accepted {accepted} of {iterations}"
    );
}
