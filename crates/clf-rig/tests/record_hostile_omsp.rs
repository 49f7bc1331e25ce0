//! `clf-rig record` against a `clf-rig sim` whose OMSP stream passes through a relay that lies
//! mid-approach: once the servo has started to move, it slips in a metadata message with a
//! segment `size` of 2^64−1 and one whose two sizes wrap to 263 when summed. The recorder must
//! not panic, must finish the test with a valid file and the motor at rest, and must name the
//! dropped metadata in its report and in the file's outcome record.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use odisi::CrcMode;

const CONFIG: &str = r#"
[rig]
kind = "virtual"
[motor]
baud = 1000000
profile_acceleration = 1000
[protocol]
approach_speed_mm_s = 2.0
return_speed_mm_s = 8.0
repetitions = 1
settle_s = 0.2
max_approach_mm = 12.0
[safety]
hard_force_limit_n = 0.30
gauge_silence_ms = 1000
strain_silence_ms = 2000
travel_min_mm = -1.0
travel_max_mm = 12.5
return_after_abort = true
[virtual_rig]
seed = 7
"#;

fn frame_json(json: &str) -> Vec<u8> {
    let mut out = json.as_bytes().to_vec();
    odisi::message::finish_frame(&mut out, 0, CrcMode::ArcWithCrlf);
    out
}

/// The two lies, each a well-formed OMSP frame with a valid CRC.
fn lies() -> Vec<u8> {
    let huge = r#"{"message type": "metadata", "message version": 2, "sensors": [{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{"size": 18446744073709551615}]}]}"#;
    let wrap = r#"{"message type": "metadata", "message version": 2, "sensors": [{"channel": 1, "gage pitch (mm)": 0.65, "segments": [{"size": 9223372036854775808}, {"size": 9223372036854776071}]}]}"#;
    let mut out = frame_json(huge);
    out.extend(frame_json(wrap));
    out
}

/// Accepts the recorder's connections, forwards `upstream`'s stream to each, and once `go` is
/// set writes the lies at the next frame boundary (after a NUL), once. `injected` counts the
/// injections.
fn relay(upstream: String, go: Arc<AtomicBool>, injected: Arc<AtomicU32>) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for conn in listener.incoming() {
            let Ok(mut down) = conn else { return };
            let Ok(mut up) = TcpStream::connect(&upstream) else {
                return;
            };
            let (go, injected) = (go.clone(), injected.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 64 * 1024];
                loop {
                    let n = match up.read(&mut buf) {
                        Ok(0) | Err(_) => return,
                        Ok(n) => n,
                    };
                    let chunk = &buf[..n];
                    let boundary = chunk.iter().rposition(|&b| b == 0);
                    let ok = match boundary {
                        Some(i)
                            if go.load(Ordering::SeqCst)
                                && injected.load(Ordering::SeqCst) == 0 =>
                        {
                            injected.fetch_add(1, Ordering::SeqCst);
                            down.write_all(&chunk[..=i])
                                .and_then(|()| down.write_all(&lies()))
                                .and_then(|()| down.write_all(&chunk[i + 1..]))
                        }
                        _ => down.write_all(chunk),
                    };
                    if ok.is_err() {
                        return;
                    }
                }
            });
        }
    });
    addr
}

#[test]
fn record_survives_hostile_metadata_mid_approach() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let mut sim = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(["sim", "--config", cfg.to_str().unwrap(), "--test", "cv1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let ep: serde_json::Value = serde_json::from_str(&line).unwrap();
    let get = |k: &str| ep[k].as_str().unwrap().to_string();
    let (control, token) = (get("control"), get("token"));

    let go = Arc::new(AtomicBool::new(false));
    let injected = Arc::new(AtomicU32::new(0));
    let odisi = relay(get("odisi"), go.clone(), injected.clone());

    // The servo's travel from the sim's truth stream: the lies go out once it has moved 0.5 mm.
    {
        let sock = TcpStream::connect(&control).unwrap();
        let mut w = sock.try_clone().unwrap();
        w.write_all(format!("{{\"cmd\":\"hello\",\"token\":\"{token}\"}}\n").as_bytes())
            .unwrap();
        let go = go.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(sock).lines() {
                let Ok(line) = line else { return };
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                    continue;
                };
                if v["truth"]["travel_mm"].as_f64().is_some_and(|t| t > 0.5) {
                    go.store(true, Ordering::SeqCst);
                    return;
                }
            }
        });
    }

    let out = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args([
            "record",
            "--config",
            cfg.to_str().unwrap(),
            "--test",
            "cc6",
            "--out",
            dir.path().to_str().unwrap(),
            "--odisi",
            &odisi,
            "--motor",
            &get("motor"),
            "--gauge",
            &get("gauge"),
            "--sim-control",
            &control,
            "--sim-token",
            &token,
            "--quiet",
        ])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let _ = Command::new("kill").arg(sim.id().to_string()).status();
    let _ = sim.wait();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(101), "record panicked: {stderr}");
    assert_eq!(
        injected.load(Ordering::SeqCst),
        1,
        "the lies never went out: {stderr}"
    );
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["outcome"], "completed", "{report}");
    assert_eq!(
        report["interrogator_defects"]["metadata dropped for its layout"], 2,
        "{report}"
    );
    assert!(
        stderr.contains("metadata dropped for its layout 2"),
        "{stderr}"
    );

    // The file reads whole, its strain kept the 263-gauge layout, and the motor ended at rest.
    let path = dir.path().join("cc6.mcap");
    let strain = recording::read_topic::<recording::StrainFrame>(&path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert!(strain.len() > 50, "{} strain frames", strain.len());
    assert!(strain.iter().all(|f| f.strain.len() == 263));
    let states = recording::read_topic::<recording::ActuatorState>(&path, false)
        .unwrap()
        .into_result()
        .unwrap();
    let last = states.last().expect("actuator states");
    assert!(!last.moving, "{last:?}");
    assert!(last.velocity_mm_s.abs() < 1e-6, "{last:?}");
    let mut reader = recording::RecordingReader::open(&path).unwrap();
    let mut messages = 0u64;
    reader
        .for_each_message(|_| {
            messages += 1;
            Ok(())
        })
        .unwrap();
    assert!(messages > 100, "{messages} messages");
    let outcome = reader
        .metadata()
        .iter()
        .find(|m| m.name == "clf_rig_outcome")
        .expect("clf_rig_outcome");
    assert_eq!(outcome.metadata["outcome"], "completed");
    assert!(
        outcome.metadata["interrogator_defects"].contains("\"metadata dropped for its layout\":2"),
        "{:?}",
        outcome.metadata
    );
}
