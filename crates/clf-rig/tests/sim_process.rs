//! `clf-rig sim` started as a process, and `clf-rig record` driving it through the endpoints and
//! the control port it prints, as a user would with two terminals.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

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
gauge_silence_ms = 250
strain_silence_ms = 500
travel_min_mm = -1.0
travel_max_mm = 12.5
return_after_abort = true
[virtual_rig]
seed = 5
"#;

#[test]
fn record_drives_a_sim_started_by_hand() {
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
    let get = |k: &str| {
        ep[k]
            .as_str()
            .unwrap_or_else(|| panic!("{k} in {line}"))
            .to_string()
    };
    let (odisi, motor, gauge, control) = (get("odisi"), get("motor"), get("gauge"), get("control"));
    assert!(odisi.starts_with("127.0.0.1:"));
    assert!(motor.starts_with("/dev/"));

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
            &motor,
            "--gauge",
            &gauge,
            "--sim-control",
            &control,
            "--quiet",
        ])
        .output()
        .unwrap();
    let _ = Command::new("kill").arg(sim.id().to_string()).status();
    let status = sim.wait().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("not understood"), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["outcome"], "completed", "{report}");
    let peak = report["peak_force_n"][0].as_f64().unwrap();
    assert!((0.10..=0.12).contains(&peak), "{report}");
    let path = dir.path().join("cc6.mcap");
    let truth = recording::read_topic::<recording::ContactTruth>(&path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert!(
        truth.iter().any(|t| t.contact),
        "truth over the control channel"
    );
    let markers = recording::read_topic::<recording::Markers>(&path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert!(markers.len() > 50);
    // SIGTERM ends the simulator cleanly.
    assert_eq!(status.code(), Some(0), "{status:?}");
}
