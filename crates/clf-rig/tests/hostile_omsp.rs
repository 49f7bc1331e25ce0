//! `clf-rig infer` against an OMSP server that lies: metadata whose segment sizes overflow,
//! layouts that disagree with the frames, frames on another channel, quality counts that do
//! not match, unknown and missing message types, unknown versions, missing fields, numbers out
//! of range, a dropped connection and an oversized frame without a NUL. The command must not
//! crash, must keep estimating from the good frames, and its summary must name every defect.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use odisi::{CrcMode, DeviceTime, Measurement, Message, Metadata, Segment, Sensor, encode_frame};

fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../clf-infer/tests/fixtures/bundle")
}

fn frame_json(json: &str) -> Vec<u8> {
    let mut out = json.as_bytes().to_vec();
    odisi::message::finish_frame(&mut out, 0, CrcMode::ArcWithCrlf);
    out
}

fn metadata(gauges: usize) -> Vec<u8> {
    let md = Metadata {
        version: 2,
        status: Some(odisi::SystemStatus::Measuring),
        sensors: vec![Sensor {
            channel: 1,
            gauge_pitch_mm: Some(0.65),
            segments: vec![Segment {
                size: gauges,
                ..Segment::default()
            }],
            ..Sensor::default()
        }],
        ..Metadata::default()
    };
    let mut out = Vec::new();
    encode_frame(&Message::Metadata(md), CrcMode::ArcWithCrlf, &mut out);
    out
}

fn measurement(channel: u8, sequence: u32, version: u32, quality: usize) -> Vec<u8> {
    let m = Measurement {
        channel,
        sequence,
        version,
        device_time: DeviceTime {
            year: 2026,
            month: 12,
            day: 16,
            time_zone: "UTC-0".into(),
            ..DeviceTime::default()
        },
        data: (0..263).map(|i| (i as f32 * 0.1).sin() * 50.0).collect(),
        quality: vec![1.0; quality],
        ..Measurement::default()
    };
    let mut out = Vec::new();
    encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
    out
}

/// Serves two connections: the first carries every lie once among good frames and then
/// closes; the second carries good frames, then 3 MiB without a NUL, and stays open.
fn liar() -> (String, std::thread::JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let t = std::thread::spawn(move || {
        let ack = {
            let mut out = Vec::new();
            encode_frame(
                &Message::Metadata(Metadata::default()),
                CrcMode::ArcWithCrlf,
                &mut out,
            );
            out
        };
        let mut seq = 0u32;
        for conn in 0..2 {
            let Ok((mut s, _)) = listener.accept() else {
                return;
            };
            let mut send = |b: &[u8]| s.write_all(b).is_ok();
            send(&ack);
            send(&metadata(263));
            if conn == 0 {
                let wrap = r#"{"message type": "metadata", "message version": 2, "sensors": [{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{"size": 9223372036854775808}, {"size": 9223372036854776071}]}]}"#;
                let huge = r#"{"message type": "metadata", "message version": 2, "sensors": [{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{"size": 18446744073709551615}]}]}"#;
                let good = String::from_utf8(measurement(1, 0, 2, 263)).unwrap();
                let good_json = &good[..good.len() - 7];
                for lie in [
                    frame_json(wrap),
                    frame_json(huge),
                    frame_json(r#"{"message type": "calibration"}"#),
                    frame_json(r#"{"channel": 1}"#),
                    frame_json(&good_json.replace("\"sequence number\": 0, ", "")),
                    frame_json(&good_json.replace("\"channel\": 1", "\"channel\": 1e308")),
                    measurement(2, 0, 2, 263),
                    measurement(1, 0, 2, 100),
                    measurement(1, 0, 7, 263),
                ] {
                    send(&lie);
                }
            }
            let start = Instant::now();
            while start.elapsed() < Duration::from_millis(1200) {
                if !send(&measurement(1, seq, 2, 263)) {
                    return;
                }
                seq += 1;
                if seq == 40 && conn == 0 {
                    // The metadata now says 300 gauges while the frames keep 263.
                    send(&metadata(300));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            if conn == 1 {
                let junk = vec![b'x'; 3 * 1024 * 1024];
                send(&junk);
                std::thread::sleep(Duration::from_secs(5));
            }
        }
    });
    (addr, t)
}

#[test]
fn infer_survives_a_lying_server_and_names_every_defect() {
    let (addr, _server) = liar();
    let out = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args([
            "infer",
            "--model",
            bundle_dir().to_str().unwrap(),
            "--odisi",
            &addr,
            "--motor-mm",
            "3.0",
            "--duration",
            "3.5",
        ])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let estimates = String::from_utf8_lossy(&out.stdout).lines().count();
    assert!(estimates > 100, "{estimates} estimates\n{stderr}");
    for want in [
        "metadata dropped for its layout 2",
        "unknown message type 1",
        "missing message type 1",
        "missing fields 1",
        "numbers out of range 1",
        "quality-count mismatches 1",
        "unknown versions 1",
        "layout mismatches (metadata vs frames)",
        "frames on channel 2 (not read) 1",
        "frames over the size limit 1",
        "OMSP stream ended by the interrogator",
        "OMSP stream reconnected after",
    ] {
        assert!(stderr.contains(want), "{want:?} missing from\n{stderr}");
    }
    assert!(!stderr.contains("defects: none"), "{stderr}");
}

/// Serves good frames for 0.6 s on the first connection, then falls silent with it open for
/// 1.5 s; every later connection gets good frames at once, for 5 s.
fn staller() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for conn in 0..4 {
            let Ok((mut s, _)) = listener.accept() else {
                return;
            };
            std::thread::spawn(move || {
                let mut send = |b: &[u8]| s.write_all(b).is_ok();
                send(&metadata(263));
                let serve = if conn == 0 { 600 } else { 5000 };
                let start = Instant::now();
                let mut seq = conn * 1000;
                while start.elapsed() < Duration::from_millis(serve) {
                    if !send(&measurement(1, seq, 2, 263)) {
                        return;
                    }
                    seq += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
                std::thread::sleep(Duration::from_millis(1500));
            });
        }
    });
    addr
}

#[test]
fn a_stall_and_its_reconnect_are_logged_with_their_durations() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/virtual-rig.toml"),
    )
    .unwrap();
    let edited = shipped.replace(
        "crc = \"arc_with_crlf\"",
        "crc = \"arc_with_crlf\"\nstall_timeout_s = 0.5",
    );
    assert_ne!(edited, shipped);
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, edited).unwrap();
    let addr = staller();
    let out = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args([
            "infer",
            "--config",
            cfg.to_str().unwrap(),
            "--model",
            bundle_dir().to_str().unwrap(),
            "--odisi",
            &addr,
            "--motor-mm",
            "3.0",
            "--duration",
            "3.0",
        ])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("OMSP stream stalled: no data for 0.5 s (stall timeout); reconnecting"),
        "{stderr}"
    );
    // Down from the stall's close to the next connection: a positive, stated duration.
    let reconnect = stderr
        .lines()
        .find_map(|l| l.split("OMSP stream reconnected after ").nth(1))
        .unwrap_or_else(|| panic!("no reconnect warning in\n{stderr}"));
    let secs: f64 = reconnect.split(" s ").next().unwrap().parse().unwrap();
    assert!((0.0..2.0).contains(&secs), "{reconnect}");
    assert!(stderr.contains("stalls 1"), "{stderr}");
}
