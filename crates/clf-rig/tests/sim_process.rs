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
    let (odisi, motor, gauge, control, token) = (
        get("odisi"),
        get("motor"),
        get("gauge"),
        get("control"),
        get("token"),
    );
    assert_eq!(token.len(), 32, "{line}");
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
            "--sim-token",
            &token,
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

/// One request line on a fresh connection to the control port; the first reply line.
fn request(control: &str, lines: &[&str]) -> Vec<String> {
    use std::io::Write as _;
    let s = std::net::TcpStream::connect(control).unwrap();
    s.set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .unwrap();
    let mut w = s.try_clone().unwrap();
    let mut r = BufReader::new(s);
    let mut replies = Vec::new();
    for l in lines {
        // The server may close first (a refused line): write errors are fine.
        let _ = w.write_all(l.as_bytes()).and_then(|()| w.write_all(b"\n"));
        // Skip streamed truth and marker lines.
        loop {
            let mut reply = String::new();
            if r.read_line(&mut reply).unwrap_or(0) == 0 {
                replies.push("<closed>".into());
                return replies;
            }
            if reply.starts_with("{\"ok\"") || reply.starts_with("{\"error\"") {
                replies.push(reply.trim().to_string());
                break;
            }
        }
    }
    replies
}

/// A foreign control client cannot move the obstacle under a recording: without the token it
/// gets nothing, with it the rig is held by record; repetition 0 is refused; a line without an
/// end is cut off; the console survives a line that is not UTF-8.
#[test]
fn the_control_channel_refuses_foreign_clients() {
    use std::io::Write as _;
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let sim_log = dir.path().join("sim.log");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(["sim", "--config", cfg.to_str().unwrap(), "--test", "cv1"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&sim_log).unwrap())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let ep: serde_json::Value = serde_json::from_str(&line).unwrap();
    let get = |k: &str| ep[k].as_str().unwrap().to_string();
    let (control, token) = (get("control"), get("token"));
    let hello = format!(r#"{{"cmd":"hello","token":"{token}"}}"#);

    // The console: a line that is not UTF-8, then a command that must still be served.
    let mut stdin = sim.stdin.take().unwrap();
    stdin.write_all(b"\xff\xfe test cv2\n").unwrap();
    stdin.write_all(b"test cc4 1\n").unwrap();
    stdin.flush().unwrap();

    // Before any recording: no token, wrong token, repetition 0, an endless line.
    let r = request(&control, &[r#"{"cmd":"remove_obstacle"}"#]);
    assert!(
        r[0].contains("hello") && r[0].starts_with("{\"error\""),
        "{r:?}"
    );
    let r = request(
        &control,
        &[r#"{"cmd":"hello","token":"guess"}"#, r#"{"cmd":"ping"}"#],
    );
    assert_eq!(r, ["{\"error\":\"wrong token\"}", "<closed>"]);
    let r = request(
        &control,
        &[&hello, r#"{"cmd":"set_test","test":"cv3","repetition":0}"#],
    );
    assert!(r[1].contains("repetition must be 1 or more"), "{r:?}");
    let long = "x".repeat(100_000);
    let r = request(&control, &[&hello, &long]);
    assert!(r[1].contains("longer than 4096"), "{r:?}");

    let record = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args([
            "record",
            "--config",
            cfg.to_str().unwrap(),
            "--test",
            "cc6",
            "--out",
            dir.path().to_str().unwrap(),
            "--odisi",
            &get("odisi"),
            "--motor",
            &get("motor"),
            "--gauge",
            &get("gauge"),
            "--sim-control",
            &control,
            "--quiet",
        ])
        .env("CLF_RIG_SIM_TOKEN", &token)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Mid-recording, a client with the token but not the hold tries to clear the rig.
    let mut refused = None;
    for _ in 0..100 {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let r = request(&control, &[&hello, r#"{"cmd":"remove_obstacle"}"#]);
        if r[1].contains("holds the rig") {
            refused = Some(r);
            break;
        }
        assert!(r[1].contains("\"ok\""), "{r:?}");
    }
    assert!(refused.is_some(), "record never held the rig");
    let out = record.wait_with_output().unwrap();
    let _ = Command::new("kill").arg(sim.id().to_string()).status();
    let _ = sim.wait();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["outcome"], "completed", "{report}");
    let peak = report["peak_force_n"][0].as_f64().unwrap();
    assert!(peak >= 0.09, "the obstacle stayed in place: {report}");
    let log = std::fs::read_to_string(&sim_log).unwrap();
    assert!(log.contains("not UTF-8"), "{log}");
    assert!(
        log.contains("obstacle at cc4"),
        "the console went on: {log}"
    );
}
