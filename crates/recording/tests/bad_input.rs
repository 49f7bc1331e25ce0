#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Truncated, corrupt and foreign files: typed errors naming the file, and everything before
//! the damage still returned.

use std::collections::BTreeMap;
use std::path::Path;

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn write_synth(path: &Path, seconds: f64) -> Vec<AnyMessage> {
    let mut w =
        RecordingWriter::create(path, &RecordingInfo::default(), WriterOptions::default()).unwrap();
    let msgs: Vec<AnyMessage> = SynthRig::new(SynthConfig {
        duration_s: seconds,
        strain_hz: 500.0,
        ..Default::default()
    })
    .collect();
    for m in &msgs {
        write_any(&mut w, m).unwrap();
    }
    w.finish().unwrap();
    msgs
}

fn same(a: &AnyMessage, b: &AnyMessage) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

#[test]
fn truncated_files_read_to_the_last_complete_chunk_and_recover() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    let written = write_synth(&full, 4.0);
    let bytes = std::fs::read(&full).unwrap();
    let mut recovered_counts = Vec::new();
    for percent in [1, 13, 27, 41, 55, 69, 83, 97, 99] {
        let cut = bytes.len() * percent / 100;
        let path = dir.path().join(format!("cut{percent}.mcap"));
        std::fs::write(&path, &bytes[..cut]).unwrap();

        let read = RecordingReader::open(&path)
            .unwrap()
            .read_messages(&ReadFilter::default());
        let damage = read.damage.expect("a cut file is damaged");
        assert!(
            matches!(&damage, RecordingError::Damaged { path: p, file_len, .. }
                if p == &path && *file_len == cut as u64),
            "{damage}"
        );
        assert!(damage.to_string().contains(&format!("cut{percent}.mcap")));
        // What was read is exactly a prefix of what was written.
        assert!(read.value.len() <= written.len());
        assert!(
            written
                .iter()
                .zip(&read.value)
                .all(|(a, b)| same(a, &b.message))
        );

        let out = dir.path().join(format!("cut{percent}.fixed.mcap"));
        match recover(&path, &out) {
            Ok(report) => {
                assert_eq!(report.messages as usize, read.value.len());
                let again = RecordingReader::open(&out)
                    .unwrap()
                    .read_messages(&ReadFilter::default());
                assert!(again.damage.is_none(), "{:?}", again.damage);
                assert_eq!(again.value.len(), read.value.len());
                assert!(
                    again
                        .value
                        .iter()
                        .zip(&read.value)
                        .all(
                            |(a, b)| a.log_time_ns == b.log_time_ns && same(&a.message, &b.message)
                        )
                );
                recovered_counts.push(report.messages);
            }
            Err(RecordingError::NothingRecoverable { path: p }) => {
                assert_eq!(p, path);
                assert!(read.value.is_empty());
                recovered_counts.push(0);
            }
            Err(e) => panic!("{e}"),
        }
    }
    // More of the file, more recovered; almost all of it at 97 %.
    assert!(
        recovered_counts.windows(2).all(|w| w[0] <= w[1]),
        "{recovered_counts:?}"
    );
    let at_97 = recovered_counts[7] as f64;
    assert!(at_97 > 0.7 * written.len() as f64, "{recovered_counts:?}");
    // At 99 % only the summary is cut: every message survives.
    assert_eq!(recovered_counts[8] as usize, written.len());
}

#[test]
fn a_corrupt_chunk_stops_the_read_after_the_chunks_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrupt.mcap");
    let written = write_synth(&path, 4.0);
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x5A;
    }
    std::fs::write(&path, &bytes).unwrap();
    let read = RecordingReader::open(&path)
        .unwrap()
        .read_messages(&ReadFilter::default());
    let damage = read.damage.expect("corruption is reported");
    assert!(matches!(damage, RecordingError::Damaged { .. }), "{damage}");
    assert!(!read.value.is_empty() && read.value.len() < written.len());
    assert!(
        written
            .iter()
            .zip(&read.value)
            .all(|(a, b)| same(a, &b.message))
    );
    let report = recover(&path, dir.path().join("fixed.mcap")).unwrap();
    assert_eq!(report.messages as usize, read.value.len());
}

#[test]
fn not_an_mcap_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, b"hello, world").unwrap();
    let Err(err) = RecordingReader::open(&path) else {
        panic!("accepted a text file")
    };
    assert!(matches!(&err, RecordingError::NotMcap { start, .. } if start == b"hello, w"));
    assert!(err.to_string().contains("notes.txt"), "{err}");
    let missing = dir.path().join("missing.mcap");
    let Err(err) = RecordingReader::open(&missing) else {
        panic!("opened a missing file")
    };
    assert!(matches!(err, RecordingError::Io { .. }) && err.to_string().contains("missing.mcap"));
}

/// A file written with the `mcap` crate directly: a known topic with a foreign schema, an
/// unknown topic, and a known topic whose payload does not decode.
fn write_foreign(path: &Path, force_schema: &str, payload: &[u8]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let s = w
        .add_schema(force_schema, "ros2msg", b"float64 x\n")
        .unwrap();
    let c = w
        .add_channel(s, "/gauge/force", "cdr", &BTreeMap::new())
        .unwrap();
    let other_s = w
        .add_schema("std_msgs/msg/Float32", "ros2msg", b"float32 data\n")
        .unwrap();
    let other = w
        .add_channel(other_s, "/other", "cdr", &BTreeMap::new())
        .unwrap();
    for (i, ch) in [(0u32, other), (1, c), (2, other)] {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i,
                log_time: u64::from(i),
                publish_time: u64::from(i),
            },
            if ch == c {
                payload
            } else {
                &[0, 1, 0, 0, 0, 0, 0xC0, 0x3F]
            },
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn unknown_schema_on_a_known_topic_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("foreign.mcap");
    write_foreign(&path, "other_msgs/msg/Force", &[0, 1, 0, 0]);
    let got = read_topic::<Force>(&path, false).unwrap();
    let err = got.damage.expect("schema mismatch is an error");
    match &err {
        RecordingError::UnknownSchema {
            path: p,
            topic,
            schema,
            expected,
            ..
        } => {
            assert_eq!(p, &path);
            assert_eq!(topic, "/gauge/force");
            assert_eq!(schema, "other_msgs/msg/Force");
            assert_eq!(*expected, "clf_msgs/msg/Force");
        }
        e => panic!("{e}"),
    }
    assert!(got.value.is_empty());
    // The unknown topic alone reads fine (it is skipped by the typed reader).
    let read = RecordingReader::open(&path)
        .unwrap()
        .read_messages(&ReadFilter::topics(&[Topic::Strain]));
    assert!(
        read.damage.is_some(),
        "a known topic with a wrong schema is reported"
    );
}

#[test]
fn undecodable_payload_is_named_with_topic_and_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("garbage.mcap");
    write_foreign(&path, "clf_msgs/msg/Force", &[0, 1, 0, 0, 1, 2, 3]);
    let got = read_topic::<Force>(&path, false).unwrap();
    let err = got.damage.unwrap();
    assert!(
        matches!(&err, RecordingError::Decode { topic, sequence: 1, source: CdrError::UnexpectedEnd { field: "host_time_ns", .. }, .. } if topic == "/gauge/force"),
        "{err}"
    );
    assert!(err.to_string().contains("garbage.mcap"));
}

#[test]
fn recovering_a_complete_file_copies_everything() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ok.mcap");
    let written = write_synth(&path, 2.0);
    let report = recover(&path, dir.path().join("ok.recovered.mcap")).unwrap();
    assert!(report.input_was_complete);
    assert!(report.damage.is_none());
    assert_eq!(report.messages as usize, written.len());
    assert_eq!(report.per_topic.get("/odisi/strain").copied(), Some(1000));
    let read = RecordingReader::open(&report.output)
        .unwrap()
        .read_messages(&ReadFilter::default());
    assert!(read.damage.is_none());
    assert!(
        written
            .iter()
            .zip(&read.value)
            .all(|(a, b)| same(a, &b.message))
    );
}
