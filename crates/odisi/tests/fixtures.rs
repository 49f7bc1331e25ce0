//! Replays the captures in `tests/fixtures/omsp/` (made by `examples/omsp_fixtures.rs`, see
//! the README there) over a real loopback socket into the client.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::time::Duration;

use odisi::{
    Client, ClientConfig, ClientEvent, CrcMode, DecoderConfig, Defect, MessageKind, MismatchPolicy,
    Received, SystemStatus,
};
use tokio::io::AsyncWriteExt;
use tokio::net::TcpListener;

fn fixture(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/omsp")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

struct Replay {
    measurements: Vec<Received>,
    metadata: Vec<odisi::Metadata>,
    tares: Vec<odisi::Tare>,
    acks: usize,
    defects: Vec<Defect>,
    stats: odisi::ClientStats,
}

/// Serves `name` to one client over 127.0.0.1 (one write per frame, as the interrogator
/// does), then closes; collects what the client reports until the disconnect.
async fn replay_with(name: &str, decoder: DecoderConfig) -> Replay {
    let bytes = fixture(name);
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move {
        let (mut s, _) = listener.accept().await.unwrap();
        for piece in bytes.split_inclusive(|&b| b == 0) {
            s.write_all(piece).await.unwrap();
        }
        s.shutdown().await.unwrap();
    });
    let config = ClientConfig {
        decoder,
        lossless_capacity: Some(100_000),
        backoff_initial: Duration::from_secs(60),
        ..ClientConfig::default()
    };
    let mut client = Client::connect(&addr.to_string(), config);
    let mut rx = client.take_lossless().unwrap();
    let mut r = Replay {
        measurements: vec![],
        metadata: vec![],
        tares: vec![],
        acks: 0,
        defects: vec![],
        stats: Default::default(),
    };
    loop {
        let ev = tokio::time::timeout(Duration::from_secs(20), rx.recv())
            .await
            .expect("replay timed out")
            .unwrap();
        match ev {
            ClientEvent::Measurement(m) => r.measurements.push((*m).clone()),
            ClientEvent::Metadata { metadata, .. } => r.metadata.push((*metadata).clone()),
            ClientEvent::Tare { tare, .. } => r.tares.push(tare),
            ClientEvent::Acknowledged { .. } => r.acks += 1,
            ClientEvent::Defect { defect, .. } => r.defects.push(defect),
            ClientEvent::Disconnected { .. } => break,
            ClientEvent::Overflow { dropped } => panic!("dropped {dropped}"),
            ClientEvent::Connected { .. } | ClientEvent::ConnectFailed { .. } => {}
        }
    }
    server.await.unwrap();
    r.stats = client.stats();
    r
}

async fn replay(name: &str) -> Replay {
    replay_with(name, DecoderConfig::default()).await
}

fn seqs(r: &Replay) -> Vec<u32> {
    r.measurements
        .iter()
        .map(|m| m.measurement.sequence)
        .collect()
}

#[tokio::test]
async fn clean_capture() {
    let r = replay("sim_clean.omsp").await;
    assert_eq!(r.acks, 1);
    assert_eq!(r.metadata.len(), 1);
    assert!(r.defects.is_empty(), "{:?}", r.defects);
    assert_eq!(seqs(&r), (0..10).collect::<Vec<_>>());
    let md = &r.metadata[0];
    assert_eq!(md.status, Some(SystemStatus::Measuring));
    assert_eq!(md.measurement_rate_hz, Some(20.0));
    for m in &r.measurements {
        assert_eq!(m.measurement.data.len(), 263);
        assert_eq!(m.measurement.device_time.year, 2025);
        assert_eq!(m.gauge_positions_mm(md).unwrap().len(), 263);
        assert!(
            m.measurement
                .data
                .iter()
                .all(|v| v.is_finite() && v.abs() <= 862.5)
        );
    }
    // Fixed clock: 50 ms per measurement.
    let ms: Vec<u16> = r
        .measurements
        .iter()
        .map(|m| m.measurement.device_time.milliseconds)
        .collect();
    assert_eq!(ms[..3], [0, 50, 100]);
}

#[tokio::test]
async fn nan_gauges() {
    let r = replay("sim_nan_gauges.omsp").await;
    assert_eq!(r.measurements.len(), 5);
    assert!(r.defects.is_empty());
    for m in &r.measurements {
        let nan: Vec<usize> = (0..263)
            .filter(|&i| m.measurement.data[i].is_nan())
            .collect();
        assert_eq!(nan, vec![0, 131, 262]);
    }
}

#[tokio::test]
async fn empty_frames() {
    let r = replay("sim_empty_frames.omsp").await;
    assert_eq!(
        r.defects,
        vec![
            Defect::EmptyData {
                channel: 1,
                sequence: 0
            },
            Defect::EmptyData {
                channel: 1,
                sequence: 1
            }
        ]
    );
    assert_eq!(seqs(&r), vec![2, 3, 4, 5]);
    assert_eq!(r.stats.decoder.empty_data, 2);
}

#[tokio::test]
async fn sequence_skip() {
    let r = replay("sim_sequence_skip.omsp").await;
    assert_eq!(seqs(&r), vec![0, 1, 2, 8, 9, 10]);
    assert_eq!(
        r.defects,
        vec![Defect::SequenceGap {
            channel: 1,
            expected: 3,
            got: 8,
            missing: 5
        }]
    );
}

#[tokio::test]
async fn sequence_wrap_is_not_a_gap() {
    let r = replay("sim_sequence_wrap.omsp").await;
    assert_eq!(seqs(&r), vec![u32::MAX - 2, u32::MAX - 1, u32::MAX, 0, 1]);
    assert!(r.defects.is_empty());
}

#[tokio::test]
async fn bad_checksum_delivered_by_default_dropped_on_request() {
    let r = replay("sim_bad_checksum.omsp").await;
    assert_eq!(seqs(&r), vec![0, 1, 2, 3, 4]);
    let [
        Defect::ChecksumMismatch {
            expected,
            computed,
            delivered: true,
            mode: CrcMode::ArcWithCrlf,
        },
    ] = r.defects[..]
    else {
        panic!("{:?}", r.defects)
    };
    assert_eq!(expected ^ computed, 0x5A5A);
    assert_eq!(r.measurements[2].checksum_ok, Some(false));
    assert_eq!(r.measurements[1].checksum_ok, Some(true));

    let r = replay_with(
        "sim_bad_checksum.omsp",
        DecoderConfig {
            on_mismatch: MismatchPolicy::Drop,
            ..DecoderConfig::default()
        },
    )
    .await;
    assert_eq!(seqs(&r), vec![0, 1, 3, 4]);
    assert_eq!(r.stats.decoder.checksum_dropped, 1);
    assert!(matches!(
        r.defects[1],
        Defect::SequenceGap { missing: 1, .. }
    ));
}

#[tokio::test]
async fn truncated_message() {
    let r = replay("sim_truncated.omsp").await;
    assert_eq!(seqs(&r), vec![0, 1, 3, 4, 5]);
    assert!(matches!(r.defects[0], Defect::TruncatedMessage { bytes } if bytes > 1000));
    assert_eq!(
        r.defects[1],
        Defect::SequenceGap {
            channel: 1,
            expected: 2,
            got: 3,
            missing: 1
        }
    );
    assert_eq!(r.defects.len(), 2);
}

#[tokio::test]
async fn tare_and_status_change() {
    let r = replay("sim_tare.omsp").await;
    assert_eq!(r.tares.len(), 1);
    assert_eq!(r.tares[0].data.len(), 263);
    assert_eq!(seqs(&r), vec![0, 1, 2]);
    assert!(r.defects.is_empty());

    let r = replay("sim_stopped.omsp").await;
    let statuses: Vec<_> = r.metadata.iter().map(|m| m.status.clone()).collect();
    assert_eq!(
        statuses,
        vec![Some(SystemStatus::Measuring), Some(SystemStatus::Stopped)]
    );
    assert_eq!(seqs(&r), vec![0, 1]);
    assert_ne!(r.metadata[0].checksum, r.metadata[1].checksum);
}

#[tokio::test]
async fn crc_variant_is_a_setting() {
    let r = replay("sim_buypass_crlf.omsp").await;
    assert_eq!(
        r.measurements.len(),
        3,
        "mismatching frames still delivered"
    );
    assert_eq!(
        r.defects.len(),
        5,
        "ack, metadata and 3 measurements: {:?}",
        r.defects
    );
    assert!(r.defects.iter().all(|d| matches!(
        d,
        Defect::ChecksumMismatch {
            delivered: true,
            ..
        }
    )));
    let r = replay_with(
        "sim_buypass_crlf.omsp",
        DecoderConfig {
            crc_mode: CrcMode::BuypassWithCrlf,
            ..DecoderConfig::default()
        },
    )
    .await;
    assert!(r.defects.is_empty());
    assert_eq!(r.measurements.len(), 3);
}

#[tokio::test]
async fn two_channels() {
    let r = replay("sim_two_channels.omsp").await;
    assert!(r.defects.is_empty());
    let md = &r.metadata[0];
    assert_eq!(md.sensors.len(), 2);
    let per: Vec<(u8, u32)> = r
        .measurements
        .iter()
        .map(|m| (m.measurement.channel, m.measurement.sequence))
        .collect();
    assert_eq!(per, vec![(1, 0), (2, 0), (1, 1), (2, 1), (1, 2), (2, 2)]);
    for m in &r.measurements {
        let pos = m.gauge_positions_mm(md).unwrap();
        assert!((pos[99] - 99.0 * 1.3).abs() < 1e-9);
    }
}

#[tokio::test]
async fn garbage_is_skipped() {
    let r = replay("bad_garbage.omsp").await;
    assert_eq!(
        r.defects,
        vec![
            Defect::Garbage { bytes: 9 },
            Defect::Garbage { bytes: 1 },
            Defect::Garbage { bytes: 1 },
            Defect::Garbage { bytes: 22 },
        ]
    );
    assert_eq!((r.acks, r.metadata.len()), (1, 1));
    assert_eq!(seqs(&r), vec![0, 1]);
}

#[tokio::test]
async fn truncated_messages_resynchronise() {
    let r = replay("bad_truncated.omsp").await;
    assert_eq!(seqs(&r), vec![0, 2, 3]);
    assert!(matches!(r.defects[0], Defect::TruncatedMessage { .. }));
    assert!(matches!(
        r.defects[1],
        Defect::SequenceGap { missing: 1, .. }
    ));
    assert!(matches!(r.defects[2], Defect::TruncatedMessage { .. }));
    assert_eq!(r.defects.len(), 3);
}

#[tokio::test]
async fn oversized_frame() {
    let r = replay_with(
        "bad_oversized.omsp",
        DecoderConfig {
            max_message_len: 64 * 1024,
            ..DecoderConfig::default()
        },
    )
    .await;
    assert_eq!(seqs(&r), vec![0, 1]);
    let [Defect::FrameTooLong { len, max: 65536 }] = r.defects[..] else {
        panic!("{:?}", r.defects)
    };
    assert!(len > 65536);
    // Within the default bound it is a frame lacking fields.
    let r = replay("bad_oversized.omsp").await;
    assert_eq!(seqs(&r), vec![0, 1]);
    assert!(matches!(
        r.defects[..],
        [Defect::MissingField {
            kind: MessageKind::Measurement,
            ..
        }]
    ));
}

#[tokio::test]
async fn bad_trailers() {
    let r = replay("bad_trailers.omsp").await;
    assert!(matches!(r.defects[0], Defect::BadTrailer { .. }));
    assert!(matches!(r.defects[1], Defect::BadTrailer { .. }));
    // Whitespace before the CRLF is tolerated: a parseable frame whose checksum is wrong.
    assert!(matches!(
        r.defects[2],
        Defect::ChecksumMismatch {
            expected: 0xAF37,
            ..
        }
    ));
    assert_eq!(r.defects.len(), 3);
    assert_eq!(seqs(&r), vec![0, 1]);
}

#[tokio::test]
async fn bad_json() {
    let r = replay("bad_json.omsp").await;
    let kinds: Vec<String> = r
        .defects
        .iter()
        .map(|d| {
            format!("{d:?}")
                .split([' ', '{'])
                .next()
                .unwrap()
                .to_owned()
        })
        .collect();
    assert_eq!(
        kinds,
        vec![
            "InvalidJson",
            "UnknownMessageType",
            "MissingField",
            "GaugeCountMismatch",
            "InvalidChannel",
            "SequenceBackwards",
            "InvalidJson",
        ]
    );
    assert_eq!(
        r.defects[2],
        Defect::MissingField {
            kind: MessageKind::Measurement,
            field: "sequence number"
        }
    );
    assert!(matches!(
        r.defects[3],
        Defect::GaugeCountMismatch {
            declared: 262,
            found: 263,
            ..
        }
    ));
    // The frame with a non-ASCII serial is valid and delivered.
    assert_eq!(seqs(&r), vec![1, 2]);
    assert_eq!(r.measurements[0].measurement.serial, "SIM\u{FFFD}0001");
}

#[tokio::test]
async fn manual_examples() {
    let r = replay("manual_examples.omsp").await;
    let m = &r.measurements[0].measurement;
    assert_eq!((m.sequence, m.version, m.data.len()), (125, 1, 4));
    assert!(m.data[2].is_nan());
    assert_eq!(m.device_time.time_zone, "EST UTC-5");
    assert_eq!(r.tares.len(), 1);
    assert!(r.tares[0].data[2].is_nan());
    // Their printed checksums match no variant: reported, delivered.
    assert!(matches!(
        r.defects[..],
        [
            Defect::ChecksumMismatch {
                expected: 0xAF37,
                delivered: true,
                ..
            },
            Defect::ChecksumMismatch {
                expected: 0xB3F4,
                delivered: true,
                ..
            }
        ]
    ));
}
