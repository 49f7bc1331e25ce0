#![allow(clippy::unwrap_used, clippy::expect_used)]
//! kill -9 a process that is recording, recover the file, and show that at most the last
//! flush interval (1 s) is missing.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use recording::*;

/// `target/<profile>/examples/record_until_killed`, built if `cargo test` did not build it.
fn example_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/crash-<hash>
    let profile_dir = exe.parent().unwrap().parent().unwrap();
    let bin = profile_dir.join("examples").join("record_until_killed");
    if !bin.exists() {
        let status = Command::new(env!("CARGO"))
            .args([
                "build",
                "-q",
                "-p",
                "recording",
                "--example",
                "record_until_killed",
            ])
            .status()
            .unwrap();
        assert!(status.success());
    }
    bin
}

#[test]
fn kill_9_loses_at_most_the_last_second() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut child = Command::new(example_binary())
        .arg(&path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    // Let it record for a while: 2.5 s of stream time once it has started writing.
    let mut lines = BufReader::new(stdout).lines();
    let first: u64 = lines.next().unwrap().unwrap().parse().unwrap();
    let mut last = first;
    while last < first + 2_500_000_000 {
        last = lines.next().unwrap().unwrap().parse().unwrap();
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    // Anything printed before the kill was written before it.
    for line in lines {
        last = last.max(line.unwrap().parse().unwrap());
    }

    // The killed file has no summary or footer: reading it reports the damage, after
    // handing out everything complete.
    let mut reader = RecordingReader::open(&path).unwrap();
    let mut before = 0u64;
    let err = reader.for_each_message(|_| {
        before += 1;
        Ok(())
    });
    assert!(
        matches!(err, Err(RecordingError::Damaged { .. })),
        "{err:?}"
    );
    assert!(before > 0);

    let out = dir.path().join("killed.recovered.mcap");
    assert_eq!(recovered_path(&path), out);
    let report = recover(&path, &out).unwrap();
    assert!(!report.input_was_complete);
    assert!(report.damage.is_some());
    assert_eq!(report.messages, before);
    assert_eq!(report.metadata_records, 1);

    // The recovered file is complete and consistent.
    let mut reader = RecordingReader::open(&out).unwrap();
    let mut strain_seq = Vec::new();
    let mut last_log = 0u64;
    let end = reader
        .for_each_message(|m| {
            if m.channel.topic == Some(Topic::Strain) {
                strain_seq.push(m.sequence);
            }
            last_log = last_log.max(m.log_time_ns);
            Ok(())
        })
        .unwrap();
    assert!(end.complete);
    assert_eq!(end.statistics.unwrap().message_count, report.messages);
    assert_eq!(reader.info().unwrap().test_id, "cv1");
    // No frame inside the recovered span is missing.
    assert!(strain_seq.iter().enumerate().all(|(i, s)| *s as usize == i));
    let lost = Duration::from_nanos(last.saturating_sub(last_log));
    // 1 s flush interval, plus up to 100 frames (0.1 s) between progress lines.
    assert!(
        lost <= Duration::from_millis(1150),
        "lost {lost:?} of stream (last written {last}, last recovered {last_log})"
    );
    assert!(
        strain_seq.len() >= 1000,
        "{} frames recovered",
        strain_seq.len()
    );
    eprintln!(
        "kill -9: {} messages recovered, {} strain frames, last {:?} of stream lost",
        report.messages,
        strain_seq.len(),
        lost
    );
}

/// `first_log_time_ns` is the earliest log time, not the first message in file order (a
/// stream may be written late, e.g. truth samples drained after a strain frame).
#[test]
fn recover_reports_the_earliest_log_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingInfo::default(), WriterOptions::default())
        .unwrap();
    for t in [5_000u64, 3_000, 9_000, 4_000] {
        w.write(&Force {
            host_time_ns: t,
            force_n: 0.0,
            unit: "N".into(),
            raw: "0.000N".into(),
        })
        .unwrap();
    }
    w.finish().unwrap();
    let report = recover(&path, dir.path().join("out.mcap")).unwrap();
    assert_eq!(report.messages, 4);
    assert_eq!(report.first_log_time_ns, Some(3_000));
    assert_eq!(report.last_log_time_ns, Some(9_000));
}
