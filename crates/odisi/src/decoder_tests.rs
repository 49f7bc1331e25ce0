use super::*;
use crate::checksum::tests::VECTOR;
use crate::error::LayoutError;
use crate::message::{
    DeviceTime, Measurement, MessageKind, Metadata, Segment, Sensor, SystemStatus, encode_frame,
    measurement_json,
};

fn framed(json: &str, mode: CrcMode) -> Vec<u8> {
    let mut out = json.as_bytes().to_vec();
    crate::message::finish_frame(&mut out, 0, mode);
    out
}

fn events(dec: &mut Decoder) -> Vec<Event> {
    std::iter::from_fn(|| dec.poll_event()).collect()
}

fn messages(evs: &[Event]) -> Vec<&Message> {
    evs.iter()
        .filter_map(|e| match e {
            Event::Message(f) => Some(&f.message),
            Event::Defect(_) => None,
        })
        .collect()
}

fn defects(evs: &[Event]) -> Vec<&Defect> {
    evs.iter()
        .filter_map(|e| match e {
            Event::Defect(d) => Some(d),
            Event::Message(_) => None,
        })
        .collect()
}

fn meas(seq: u32, data: Vec<f32>) -> Measurement {
    let quality = vec![1.0; data.len()];
    Measurement {
        channel: 1,
        sequence: seq,
        device_time: DeviceTime {
            year: 2024,
            month: 1,
            day: 2,
            hours: 3,
            minutes: 4,
            seconds: 5,
            milliseconds: 6,
            time_zone: "UTC-0".into(),
        },
        serial: "SIM0001".into(),
        product: "ODiSI 6000".into(),
        version: 2,
        data,
        quality,
    }
}

fn meas_frame(seq: u32, data: Vec<f32>) -> Vec<u8> {
    let mut out = Vec::new();
    encode_frame(
        &Message::Measurement(meas(seq, data)),
        CrcMode::ArcWithCrlf,
        &mut out,
    );
    out
}

fn vector_measurement() -> Measurement {
    let mut m = meas(0, vec![12.5, -3.25, f32::NAN]);
    m.quality = vec![0.9, 0.8, 0.0];
    m
}

#[test]
fn decodes_the_test_vector() {
    let bytes = framed(VECTOR, CrcMode::ArcWithCrlf);
    assert!(bytes.ends_with(b"}\r\nB8C8\0"));
    let mut dec = Decoder::default();
    dec.push(&bytes, 42);
    let evs = events(&mut dec);
    assert_eq!(evs.len(), 1, "{evs:?}");
    let Event::Message(frame) = &evs[0] else {
        panic!("{evs:?}")
    };
    assert_eq!(frame.host_time_ns, 42);
    assert_eq!(frame.checksum, 0xB8C8);
    assert_eq!(frame.checksum_ok, Some(true));
    let Message::Measurement(m) = &frame.message else {
        panic!()
    };
    assert_eq!(m.channel, 1);
    assert_eq!(m.sequence, 0);
    assert_eq!(m.serial, "SIM0001");
    assert_eq!(m.product, "ODiSI 6000");
    assert_eq!(m.device_time.milliseconds, 6);
    assert_eq!(m.device_time.time_zone, "UTC-0");
    assert_eq!(&m.data[..2], &[12.5, -3.25]);
    assert!(m.data[2].is_nan(), "null becomes NaN");
    assert_eq!(m.quality, vec![0.9, 0.8, 0.0]);
    assert_eq!(dec.stats().measurements, 1);
    assert_eq!(dec.stats().defects(), 0);
}

#[test]
fn encoder_reproduces_the_test_vector_byte_for_byte() {
    let mut out = Vec::new();
    measurement_json(&vector_measurement(), &mut out);
    assert_eq!(String::from_utf8(out).unwrap(), VECTOR);
    let mut framed = Vec::new();
    let crc = encode_frame(
        &Message::Measurement(vector_measurement()),
        CrcMode::BuypassWithCrlf,
        &mut framed,
    );
    assert_eq!(crc, 0xBCAA);
}

#[test]
fn every_crc_mode_checks_its_own_frames_and_reports_others() {
    for enc in CrcMode::ALL {
        let mut bytes = Vec::new();
        encode_frame(&Message::Measurement(vector_measurement()), enc, &mut bytes);
        for dec_mode in CrcMode::ALL {
            let mut dec = Decoder::new(DecoderConfig {
                crc_mode: dec_mode,
                ..DecoderConfig::default()
            });
            dec.push(&bytes, 0);
            let evs = events(&mut dec);
            assert_eq!(
                messages(&evs).len(),
                1,
                "delivered by default ({enc} → {dec_mode})"
            );
            let same = dec_mode == enc || (enc == CrcMode::Off && dec_mode == CrcMode::ArcWithCrlf);
            if dec_mode == CrcMode::Off || same {
                assert!(defects(&evs).is_empty(), "{enc} → {dec_mode}: {evs:?}");
            } else {
                let [
                    Defect::ChecksumMismatch {
                        expected,
                        computed,
                        mode,
                        delivered,
                    },
                ] = defects(&evs)[..]
                else {
                    panic!("{enc} → {dec_mode}: {evs:?}")
                };
                assert_eq!(*mode, dec_mode);
                assert!(*delivered);
                assert_ne!(expected, computed);
                assert_eq!(Some(*computed), dec_mode.compute(VECTOR.as_bytes()));
                assert_eq!(dec.stats().checksum_mismatch, 1);
            }
        }
    }
}

#[test]
fn drop_policy_drops_mismatching_frames_and_says_so() {
    let mut bytes = framed(VECTOR, CrcMode::BuypassWithCrlf);
    bytes.extend(framed(VECTOR, CrcMode::ArcWithCrlf));
    let mut dec = Decoder::new(DecoderConfig {
        on_mismatch: MismatchPolicy::Drop,
        ..DecoderConfig::default()
    });
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(messages(&evs).len(), 1);
    assert!(matches!(
        defects(&evs)[..],
        [Defect::ChecksumMismatch {
            expected: 0xBCAA,
            computed: 0xB8C8,
            delivered: false,
            ..
        }]
    ));
    assert_eq!(dec.stats().checksum_dropped, 1);
    let text = defects(&evs)[0].to_string();
    assert!(
        text.contains("BCAA") && text.contains("B8C8") && text.contains("dropped"),
        "{text}"
    );
}

#[test]
fn lowercase_checksum_is_accepted() {
    let mut bytes = framed(VECTOR, CrcMode::ArcWithCrlf);
    let n = bytes.len();
    bytes[n - 5..n - 1].make_ascii_lowercase();
    let mut dec = Decoder::default();
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(messages(&evs).len(), 1);
    assert!(defects(&evs).is_empty());
}

#[test]
fn byte_by_byte_equals_all_at_once() {
    let mut bytes = Vec::new();
    for s in 0..5 {
        bytes.extend(meas_frame(s, vec![s as f32; 10]));
    }
    bytes.extend(b"junk");
    bytes.extend(meas_frame(5, vec![1.0; 10]));
    let mut a = Decoder::default();
    a.push(&bytes, 7);
    let mut b = Decoder::default();
    for byte in &bytes {
        b.push(std::slice::from_ref(byte), 7);
    }
    let (ea, eb) = (events(&mut a), events(&mut b));
    assert_eq!(ea, eb);
    assert_eq!(messages(&ea).len(), 6);
    assert_eq!(a.stats(), b.stats());
}

#[test]
fn garbage_before_a_message_is_counted_and_skipped() {
    let mut bytes = b"\x01\x02garbage".to_vec();
    bytes.extend(meas_frame(0, vec![1.0, 2.0]));
    let mut dec = Decoder::default();
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(defects(&evs), vec![&Defect::Garbage { bytes: 9 }]);
    assert_eq!(messages(&evs).len(), 1);
    assert_eq!(dec.stats().garbage_bytes, 9);
}

#[test]
fn stray_nuls_and_garbage_frames() {
    let mut dec = Decoder::default();
    dec.push(b"\0\0", 0);
    dec.push(b"no braces here\0", 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![
            &Defect::Garbage { bytes: 1 },
            &Defect::Garbage { bytes: 1 },
            &Defect::BadTrailer { len: 14 }
        ]
    );
}

#[test]
fn truncated_message_followed_by_a_good_one_resynchronises() {
    let good = meas_frame(1, vec![1.0, 2.0, 3.0]);
    let first = meas_frame(0, vec![9.0; 40]);
    let mut bytes = first[..first.len() / 2].to_vec();
    let cut = bytes.len();
    bytes.extend(&good);
    let mut dec = Decoder::default();
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::TruncatedMessage { bytes: cut }]
    );
    let [Message::Measurement(m)] = messages(&evs)[..] else {
        panic!("{evs:?}")
    };
    assert_eq!(m.sequence, 1);
    assert_eq!(dec.stats().truncated, 1);
}

#[test]
fn truncated_metadata_with_nested_objects_resynchronises() {
    let mut md = Vec::new();
    encode_frame(
        &Message::Metadata(robot_metadata(263)),
        CrcMode::ArcWithCrlf,
        &mut md,
    );
    // Cut inside the sensors array, after a nested object opened, and inside a string.
    let cut = md.windows(13).position(|w| w == b"segment name\"").unwrap() + 3;
    let mut bytes = md[..cut].to_vec();
    bytes.extend(meas_frame(3, vec![1.0; 4]));
    let mut dec = Decoder::default();
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::TruncatedMessage { bytes: cut }]
    );
    assert_eq!(messages(&evs).len(), 1);
}

#[test]
fn connection_end_reports_the_partial_frame() {
    let good = meas_frame(0, vec![1.0]);
    let mut dec = Decoder::default();
    dec.push(&good, 0);
    dec.push(&good[..20], 0);
    dec.reset();
    let evs = events(&mut dec);
    assert_eq!(messages(&evs).len(), 1, "the delivered frame is kept");
    assert_eq!(defects(&evs), vec![&Defect::TruncatedMessage { bytes: 20 }]);
    assert_eq!(dec.buffered_len(), 0);
}

#[test]
fn oversized_frames_are_bounded_and_skipped() {
    let max = 400;
    let mut dec = Decoder::new(DecoderConfig {
        max_message_len: max,
        ..DecoderConfig::default()
    });
    let big = meas_frame(0, vec![1.5; 200]);
    assert!(big.len() > max);
    let small = meas_frame(1, vec![1.5; 2]);
    // In pieces, so the limit is hit before the NUL arrives.
    for chunk in big.chunks(64) {
        dec.push(chunk, 0);
        assert!(dec.buffered_len() <= max);
    }
    dec.push(&small, 0);
    // And in one piece.
    dec.push(&big, 0);
    let evs = events(&mut dec);
    let too_long = Defect::FrameTooLong {
        len: big.len() - 1,
        max,
    };
    assert_eq!(defects(&evs), vec![&too_long, &too_long]);
    assert_eq!(messages(&evs).len(), 1);
    assert_eq!(dec.stats().too_long, 2);
}

#[test]
fn bad_trailers() {
    let mut dec = Decoder::default();
    dec.push(b"{\"message type\": \"tare\"}AF37\0", 0); // manual's example form, no CRLF
    dec.push(b"{\"message type\": \"tare\"}\r\nAF3Z\0", 0);
    dec.push(b"{\"message type\": \"tare\"}  x\r\nAF37\0", 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![
            &Defect::BadTrailer { len: 28 },
            &Defect::BadTrailer { len: 30 },
            &Defect::BadTrailer { len: 33 }
        ]
    );
    assert_eq!(dec.stats().bad_trailer, 3);
}

#[test]
fn json_defects_are_typed() {
    let mut dec = Decoder::new(DecoderConfig {
        crc_mode: CrcMode::Off,
        ..DecoderConfig::default()
    });
    for json in [
        r#"{"message type": "measurement", "channel": }"#,
        r#"{"channel": 1}"#,
        r#"{"message type": "calibration"}"#,
        r#"{"message type": "measurement", "channel": 1}"#,
        r#"{"message type": "measurement", "channel": "one"}"#,
    ] {
        dec.push(&framed(json, CrcMode::Off), 0);
    }
    let evs = events(&mut dec);
    let d = defects(&evs);
    assert!(matches!(d[0], Defect::InvalidJson { line: 1, .. }), "{d:?}");
    assert_eq!(d[1], &Defect::MissingMessageType);
    assert_eq!(
        d[2],
        &Defect::UnknownMessageType {
            message_type: "calibration".into()
        }
    );
    assert_eq!(
        d[3],
        &Defect::MissingField {
            kind: MessageKind::Measurement,
            field: "sequence number"
        }
    );
    assert!(matches!(d[4], Defect::InvalidJson { .. }));
    assert_eq!(d.len(), 5);
    assert!(messages(&evs).is_empty());
    let s = dec.stats();
    assert_eq!(
        (
            s.invalid_json,
            s.missing_message_type,
            s.unknown_message_type,
            s.missing_field
        ),
        (2, 1, 1, 1)
    );
}

#[test]
fn unknown_keys_versions_and_the_manual_example() {
    // The manual's example (p.89) with the missing comma restored, version 1, odd zone.
    let manual = r#"{"message type": "measurement", "message version": 1, "product": "ODiSI 6", "system serial number": "2017ODB10032", "sequence number": 125, "year": 2017, "month": 1, "day": 13, "hours": 13, "minutes": 23, "seconds": 14, "milliseconds": 56, "time zone": "EST UTC-5", "channel": 1, "number of gages": 4, "data": [ 805, -754.5, null, 901 ], "quality factor": [ 0.3544, 0.384, 0.367, 0.391 ], "new key": {"nested": [1, {"x": null}]} }"#;
    let v3 = VECTOR.replace("\"message version\": 2", "\"message version\": 3");
    let mut dec = Decoder::default();
    dec.push(&framed(manual, CrcMode::ArcWithCrlf), 0);
    dec.push(&framed(&v3, CrcMode::ArcWithCrlf), 0);
    let evs = events(&mut dec);
    let msgs = messages(&evs);
    assert_eq!(msgs.len(), 2, "{evs:?}");
    let Message::Measurement(m) = msgs[0] else {
        panic!()
    };
    assert_eq!(m.version, 1);
    assert_eq!(m.sequence, 125);
    assert_eq!(m.device_time.time_zone, "EST UTC-5");
    assert_eq!(&m.data[..2], &[805.0, -754.5]);
    assert!(m.data[2].is_nan());
    assert_eq!(
        defects(&evs),
        vec![
            &Defect::UnknownVersion {
                kind: MessageKind::Measurement,
                version: 3
            },
            &Defect::SequenceBackwards {
                channel: 1,
                expected: 126,
                got: 0
            },
        ]
    );
}

#[test]
fn gauge_and_quality_counts_are_checked() {
    let wrong_count = VECTOR.replace("\"number of gages\": 3", "\"number of gages\": 4");
    let wrong_quality = VECTOR
        .replace("[0.9, 0.8, 0.0]", "[0.9, 0.8]")
        .replace("\"sequence number\": 0", "\"sequence number\": 1");
    let no_quality = VECTOR
        .replace(", \"quality factor\": [0.9, 0.8, 0.0]", "")
        .replace("\"sequence number\": 0", "\"sequence number\": 2");
    let mut dec = Decoder::new(DecoderConfig {
        crc_mode: CrcMode::Off,
        ..DecoderConfig::default()
    });
    for j in [&wrong_count, &wrong_quality, &no_quality] {
        dec.push(&framed(j, CrcMode::Off), 0);
    }
    let evs = events(&mut dec);
    let d = defects(&evs);
    assert_eq!(
        d[0],
        &Defect::GaugeCountMismatch {
            kind: MessageKind::Measurement,
            channel: 1,
            sequence: 0,
            declared: 4,
            found: 3
        }
    );
    assert_eq!(
        d[1],
        &Defect::QualityCountMismatch {
            channel: 1,
            sequence: 1,
            data: 3,
            quality: 2
        }
    );
    assert_eq!(d.len(), 2, "{d:?}");
    assert!(d[0].to_string().contains("says 4, data has 3"));
    // The third (same sequence again) is delivered with empty quality.
    let [Message::Measurement(m)] = messages(&evs)[..] else {
        panic!("{evs:?}")
    };
    assert!(m.quality.is_empty());
}

#[test]
fn empty_data_is_skipped_without_a_sequence_gap() {
    let mut dec = Decoder::default();
    dec.push(&meas_frame(10, vec![1.0]), 0);
    dec.push(&meas_frame(11, vec![]), 0);
    dec.push(&meas_frame(12, vec![2.0]), 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::EmptyData {
            channel: 1,
            sequence: 11
        }]
    );
    assert_eq!(messages(&evs).len(), 2);
    assert_eq!(dec.stats().empty_data, 1);
}

#[test]
fn sequence_gaps_across_the_wrap() {
    let mut dec = Decoder::default();
    for s in [u32::MAX - 1, u32::MAX, 0, 1, 4, u32::MAX - 2, 2] {
        dec.push(&meas_frame(s, vec![1.0]), 0);
    }
    let evs = events(&mut dec);
    assert_eq!(messages(&evs).len(), 7, "gaps do not drop messages");
    assert_eq!(
        defects(&evs),
        vec![
            &Defect::SequenceGap {
                channel: 1,
                expected: 2,
                got: 4,
                missing: 2
            },
            &Defect::SequenceBackwards {
                channel: 1,
                expected: 5,
                got: u32::MAX - 2
            },
            &Defect::SequenceGap {
                channel: 1,
                expected: u32::MAX - 1,
                got: 2,
                missing: 4
            },
        ]
    );
    assert_eq!(dec.stats().sequence_missing, 6);
}

#[test]
fn sequence_scope_per_channel_and_global() {
    let frame = |ch: u8, seq: u32| {
        let mut m = meas(seq, vec![1.0]);
        m.channel = ch;
        let mut out = Vec::new();
        encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
        out
    };
    // Per-channel counters: 0,0,1,1 is clean per channel.
    let per: Vec<u8> = [(1, 0), (2, 0), (1, 1), (2, 1)]
        .iter()
        .flat_map(|&(c, s)| frame(c, s))
        .collect();
    // A global counter: 0,1,2,3 alternating channels.
    let global: Vec<u8> = [(1, 0), (2, 1), (1, 2), (2, 3)]
        .iter()
        .flat_map(|&(c, s)| frame(c, s))
        .collect();
    let mut d = Decoder::default();
    d.push(&per, 0);
    assert_eq!(d.stats().sequence_gaps + d.stats().sequence_backwards, 0);
    let mut d = Decoder::new(DecoderConfig {
        sequence_scope: SequenceScope::Global,
        ..DecoderConfig::default()
    });
    d.push(&global, 0);
    assert_eq!(d.stats().sequence_gaps + d.stats().sequence_backwards, 0);
    // The wrong scope shows up as gaps.
    let mut d = Decoder::default();
    d.push(&global, 0);
    assert_eq!(d.stats().sequence_gaps, 2);
}

#[test]
fn invalid_channel_is_dropped() {
    let mut dec = Decoder::default();
    let mut m = meas(0, vec![1.0]);
    m.channel = 9;
    let mut out = Vec::new();
    encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
    dec.push(&out, 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::InvalidChannel {
            kind: MessageKind::Measurement,
            channel: 9
        }]
    );
    assert!(messages(&evs).is_empty());
}

fn robot_metadata(n: usize) -> Metadata {
    Metadata {
        version: 2,
        product: "ODiSI 6000".into(),
        serial: "SIM0001".into(),
        status: Some(SystemStatus::Measuring),
        measurement_rate_hz: Some(100.0),
        sensors: vec![Sensor {
            channel: 1,
            name: "robot".into(),
            sensor_type: "strain".into(),
            gauge_pitch_mm: Some(0.65),
            length_m: Some(0.2),
            units: "microstrain".into(),
            gauges: vec![crate::message::GaugeInfo {
                name: "base".into(),
                location_mm: 10.0,
            }],
            segments: vec![Segment {
                name: "robot".into(),
                location_mm: 10.0,
                size: n - 1,
            }],
        }],
        ..Metadata::default()
    }
}

#[test]
fn ack_then_metadata_with_positions() {
    let mut dec = Decoder::default();
    let mut bytes = Vec::new();
    encode_frame(
        &Message::Metadata(Metadata::default()),
        CrcMode::ArcWithCrlf,
        &mut bytes,
    );
    let md_crc = encode_frame(
        &Message::Metadata(robot_metadata(263)),
        CrcMode::ArcWithCrlf,
        &mut bytes,
    );
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    let msgs = messages(&evs);
    assert!(matches!(msgs[0], Message::Ack(_)), "{msgs:?}");
    let Message::Metadata(md) = msgs[1] else {
        panic!()
    };
    assert_eq!(md.checksum, md_crc);
    assert_eq!(md.status, Some(SystemStatus::Measuring));
    assert!(md.raw_json.starts_with("{\"message type\": \"metadata\""));
    let s = md.sensor(1).unwrap();
    assert_eq!(s.gauge_count(), Ok(Some(263)));
    let pos = md.gauge_positions_mm(1).unwrap().unwrap();
    assert_eq!(pos.len(), 263);
    assert_eq!(pos[0], 10.0, "named gauge first");
    assert_eq!(pos[1], 10.0, "segment starts at the named gauge");
    assert!((pos[262] - (10.0 + 261.0 * 0.65)).abs() < 1e-9);
    assert_eq!(md.gauge_positions_mm(2), Ok(None));
    // After a reset, an empty metadata message is the ack again.
    dec.reset();
    dec.push(&bytes, 0);
    assert!(matches!(messages(&events(&mut dec))[0], Message::Ack(_)));
}

#[test]
fn top_level_gauges_and_alias_keys() {
    let json = r#"{"message type": "metadata", "message version": 1, "system status": "stopped", "frmware version": "1.2", "sensors": [{"channel": 1, "gauge pitch (mm)": 1.3}], "gages": [{"name": "a", "location": 5.0}], "segments": [{"segment name": "s", "location (mm)": 5.0, "size": 3}]}"#;
    let mut dec = Decoder::default();
    dec.push(&framed(json, CrcMode::ArcWithCrlf), 0);
    let evs = events(&mut dec);
    let [Message::Metadata(md)] = messages(&evs)[..] else {
        panic!("{evs:?}")
    };
    assert_eq!(md.firmware_version, "1.2");
    assert_eq!(md.status, Some(SystemStatus::Stopped));
    assert_eq!(md.gauge_positions_mm(1), Ok(Some(vec![5.0, 5.0, 6.3, 7.6])));
}

#[test]
fn layout_mismatch_against_metadata_is_reported_once() {
    let mut dec = Decoder::default();
    let mut bytes = Vec::new();
    encode_frame(
        &Message::Metadata(robot_metadata(5)),
        CrcMode::ArcWithCrlf,
        &mut bytes,
    );
    for s in 0..3 {
        bytes.extend(meas_frame(s, vec![1.0; 4]));
    }
    bytes.extend(meas_frame(3, vec![1.0; 5]));
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::LayoutMismatch {
            channel: 1,
            metadata: 5,
            measurement: 4
        }]
    );
    assert_eq!(dec.stats().layout_mismatch, 3);
    assert_eq!(
        messages(&evs).len(),
        5,
        "mismatching measurements are still delivered"
    );
}

#[test]
fn tare_messages() {
    let tare = r#"{"message type": "tare", "message version": 2, "product": "ODiSI 6000", "system serial number": "SIM0001", "channel": 1, "number of gages": 4, "data": [103, -57.5, null, 91]}"#;
    let bad = tare.replace("\"number of gages\": 4", "\"number of gages\": 2");
    let mut dec = Decoder::default();
    dec.push(&framed(tare, CrcMode::ArcWithCrlf), 0);
    dec.push(&framed(&bad, CrcMode::ArcWithCrlf), 0);
    let evs = events(&mut dec);
    let [Message::Tare(t)] = messages(&evs)[..] else {
        panic!("{evs:?}")
    };
    assert_eq!(t.data.len(), 4);
    assert!(t.data[2].is_nan());
    assert!(matches!(
        defects(&evs)[..],
        [Defect::GaugeCountMismatch {
            kind: MessageKind::Tare,
            declared: 2,
            found: 4,
            ..
        }]
    ));
}

#[test]
fn a_bad_frame_never_costs_a_delivered_one() {
    let mut bytes = meas_frame(0, vec![1.0]);
    bytes.extend(b"{\"message type\": \"measurement\", \"data\": [1, 2\r\nZZZZ\0");
    bytes.extend(b"\xff\xfe{{{{{{{{\0");
    bytes.extend(meas_frame(1, vec![2.0]));
    let mut dec = Decoder::default();
    dec.push(&bytes, 0);
    let evs = events(&mut dec);
    assert_eq!(messages(&evs).len(), 2);
    assert_eq!(defects(&evs).len(), 2, "{evs:?}");
}

#[test]
fn non_utf8_and_escaped_strings() {
    let escaped = VECTOR.replace("SIM0001", "SIM\\u00e9\\\"1");
    let mut dec = Decoder::default();
    dec.push(&framed(&escaped, CrcMode::ArcWithCrlf), 0);
    let mut bad_utf8 = VECTOR.as_bytes().to_vec();
    let at = VECTOR.find("SIM0001").unwrap();
    bad_utf8[at] = 0xFF;
    let mut f = bad_utf8.clone();
    crate::message::finish_frame(&mut f, 0, CrcMode::ArcWithCrlf);
    dec.push(&f, 0);
    let evs = events(&mut dec);
    let [Message::Measurement(m)] = messages(&evs)[..] else {
        panic!("{evs:?}")
    };
    assert_eq!(m.serial, "SIMé\"1");
    assert!(matches!(defects(&evs)[..], [Defect::InvalidJson { .. }]));
}

#[test]
fn defect_messages_carry_the_numbers() {
    let cases = [
        (
            Defect::ChecksumMismatch {
                expected: 0xAF37,
                computed: 0x1234,
                mode: CrcMode::ArcWithCrlf,
                delivered: true,
            },
            "checksum mismatch (arc_with_crlf): frame says AF37, computed 1234, frame delivered",
        ),
        (
            Defect::FrameTooLong {
                len: 5000,
                max: 4096,
            },
            "frame of at least 5000 bytes exceeds the maximum of 4096 bytes; skipped to the next NUL",
        ),
        (
            Defect::SequenceGap {
                channel: 2,
                expected: 10,
                got: 13,
                missing: 3,
            },
            "sequence gap on channel 2: expected 10, got 13 (3 missing)",
        ),
        (
            Defect::GaugeCountMismatch {
                kind: MessageKind::Measurement,
                channel: 1,
                sequence: 5,
                declared: 263,
                found: 262,
            },
            "measurement on channel 1: \"number of gages\" says 263, data has 262",
        ),
        (
            Defect::MissingField {
                kind: MessageKind::Tare,
                field: "data",
            },
            "tare message lacks the field \"data\"",
        ),
        (
            Defect::BadTrailer { len: 12 },
            "frame of 12 bytes does not end in \"}\\r\\n\" + 4 hex digits + NUL",
        ),
    ];
    for (d, text) in cases {
        assert_eq!(d.to_string(), text);
    }
}

fn metadata_with_sizes(sizes: &str) -> String {
    format!(
        r#"{{"message type": "metadata", "message version": 2, "sensors": [{{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{sizes}]}}]}}"#
    )
}

/// Sizes that used to panic (`capacity overflow`) or cost gigabytes are refused by name, the
/// message is dropped and the layout of the previous metadata stays.
#[test]
fn hostile_segment_sizes_are_refused_before_any_allocation() {
    let mut dec = Decoder::default();
    dec.push(
        &framed(&metadata_with_sizes(r#"{"size": 263}"#), CrcMode::Off),
        0,
    );
    assert_eq!(messages(&events(&mut dec)).len(), 1);
    let max = crate::message::MAX_GAUGES_PER_CHANNEL;
    for (sizes, field) in [
        (
            r#"{"size": 18446744073709551615}"#.to_owned(),
            "segments[0].size",
        ),
        // Wraps to 263 in u64 arithmetic.
        (
            r#"{"size": 9223372036854775808}, {"size": 9223372036854776071}"#.to_owned(),
            "segments[0].size",
        ),
        (r#"{"size": 200000000}"#.to_owned(), "segments[0].size"),
        (
            format!(r#"{{"size": {max}}}, {{"size": 1}}"#),
            "named gauges + segments[..=1].size",
        ),
    ] {
        dec.push(&framed(&metadata_with_sizes(&sizes), CrcMode::Off), 0);
        let evs = events(&mut dec);
        let d = defects(&evs);
        let [
            Defect::InvalidMetadata(LayoutError::TooManyGauges {
                field: f,
                channel: 1,
                ..
            }),
        ] = d[..]
        else {
            panic!("{sizes}: {evs:?}")
        };
        assert_eq!(f, field);
        assert!(
            messages(&evs)
                .iter()
                .all(|m| !matches!(m, Message::Metadata(_)))
        );
    }
    assert_eq!(dec.stats().invalid_metadata, 4);
    // The layout of the last good metadata still applies.
    dec.push(&meas_frame(0, vec![1.0; 262]), 0);
    assert!(events(&mut dec).iter().any(|e| matches!(
        e,
        Event::Defect(Defect::LayoutMismatch { metadata: 263, .. })
    )));
    // Pitch and positions.
    for (json, want) in [
        (
            r#"{"message type": "metadata", "sensors": [{"channel": 1, "gage pitch (mm)": -1.0, "segments": [{"size": 3}]}]}"#,
            "\"gage pitch (mm)\" is -1",
        ),
        (
            r#"{"message type": "metadata", "sensors": [{"channel": 1, "gage pitch (mm)": 1e308, "segments": [{"location (mm)": 1.0, "size": 3}]}]}"#,
            "not a finite position",
        ),
        (
            r#"{"message type": "metadata", "sensors": [{"channel": 2}, {"channel": 2}]}"#,
            "listed twice",
        ),
    ] {
        dec.push(&framed(json, CrcMode::Off), 0);
        let evs = events(&mut dec);
        let d = defects(&evs);
        assert!(
            matches!(d[..], [Defect::InvalidMetadata(_)]) && d[0].to_string().contains(want),
            "{json}: {d:?}"
        );
    }
}

#[test]
fn sensors_built_by_hand_cannot_panic_either() {
    let s = Sensor {
        channel: 3,
        gauge_pitch_mm: Some(0.65),
        segments: vec![
            Segment {
                size: usize::MAX,
                ..Segment::default()
            },
            Segment {
                size: 264,
                ..Segment::default()
            },
        ],
        ..Sensor::default()
    };
    assert!(matches!(
        s.gauge_positions_mm(),
        Err(LayoutError::TooManyGauges { channel: 3, .. })
    ));
    assert!(s.gauge_count().is_err());
    assert_eq!(s.first_gauge_and_pitch_mm(), None);
}

/// Numbers that are valid JSON but do not fit their field are counted as out of range, with
/// the field named, not as invalid JSON.
#[test]
fn numbers_out_of_range_are_not_invalid_json() {
    let mut dec = Decoder::default();
    let good = String::from_utf8(meas_frame(0, vec![1.0, 2.0])).unwrap();
    let json = &good[..good.len() - 7];
    for (edit, field) in [
        (
            json.replace("\"channel\": 1", "\"channel\": 300"),
            "channel",
        ),
        (
            json.replace("\"channel\": 1", "\"channel\": 1e308"),
            "channel",
        ),
        (
            json.replace("\"sequence number\": 0", "\"sequence number\": -1"),
            "sequence number",
        ),
        (json.replace("[1.0, 2.0]", "[1.0, 1e39]"), "data[1]"),
        (
            metadata_with_sizes(r#"{"size": 1e308}"#),
            "sensors[0].segments[0].size",
        ),
    ] {
        dec.push(&framed(&edit, CrcMode::Off), 0);
        let evs = events(&mut dec);
        let d = defects(&evs);
        let [Defect::OutOfRange { field: f, .. }] = d[..] else {
            panic!("{edit}: {d:?}")
        };
        assert_eq!(f, field, "{edit}");
        assert!(messages(&evs).is_empty());
    }
    dec.push(
        &framed(
            &json.replace("\"channel\": 1", "\"channel\": 1e400"),
            CrcMode::Off,
        ),
        0,
    );
    let evs = events(&mut dec);
    assert!(
        matches!(
            defects(&evs)[..],
            [Defect::NumberOutOfRange { line: 1, .. }]
        ),
        "{evs:?}"
    );
    let s = dec.stats();
    assert_eq!((s.out_of_range, s.invalid_json), (6, 0));
    assert!(s.nonzero_defects().contains(&("numbers out of range", 6)));
}

/// An oversized frame whose NUL never comes is counted at once (a summary taken while it is
/// being skipped shows it).
#[test]
fn oversize_without_nul_is_counted_while_skipping() {
    let mut dec = Decoder::new(DecoderConfig {
        max_message_len: 1024,
        ..DecoderConfig::default()
    });
    dec.push(&[b'x'; 4096], 0);
    assert_eq!(dec.stats().too_long, 1);
    assert!(
        dec.stats()
            .nonzero_defects()
            .contains(&("frames over the size limit", 1))
    );
    dec.push(b"\0", 0);
    let evs = events(&mut dec);
    assert_eq!(
        defects(&evs),
        vec![&Defect::FrameTooLong {
            len: 4096,
            max: 1024
        }]
    );
    assert_eq!(dec.stats().too_long, 1, "counted once");
}

#[test]
fn every_counter_is_named_once() {
    let s = DecoderStats::default();
    let names: Vec<&str> = s.counters().iter().map(|c| c.name).collect();
    let mut unique = names.clone();
    unique.sort_unstable();
    unique.dedup();
    assert_eq!(unique.len(), names.len(), "{names:?}");
    assert!(s.nonzero_defects().is_empty());
}
