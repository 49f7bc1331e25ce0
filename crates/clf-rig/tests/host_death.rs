//! A recorder killed (SIGKILL) in the middle of an approach, against a `clf-rig sim` process:
//! the virtual servo must stand still within the stated time and the true force must stay
//! below the hard limit. Then a new `record` against the rig left that way must refuse to home
//! and tare under the load, naming the reading.
//!
//! The servo's motion and the true force are watched on the sim's control channel (`truth`
//! lines: tendon travel from the servo's position, axial force), which keeps streaming at
//! 100 Hz after the recorder is gone.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The default rig (57 600 baud, Profile Acceleration 100, Bus Watchdog 200 ms, hard limit
/// 0.30 N), with a shorter settle and a faster approach to keep the test short.
const CONFIG: &str = r#"
[rig]
kind = "virtual"
[protocol]
approach_speed_mm_s = 1.0
settle_s = 0.3
repetitions = 1
[safety]
hard_force_limit_n = 0.30
travel_min_mm = -1.0
travel_max_mm = 16.0
return_after_abort = true
# Generous silence limits: a loaded test machine must not trip them before the kill.
gauge_silence_ms = 1000
strain_silence_ms = 2000
[virtual_rig]
seed = 3
strain_rate_hz = 50.0
"#;

/// Stated bound: the approach goal leads the servo by at most `approach_lead_s` (82 ms here)
/// and the Bus Watchdog stops anything else after 200 ms; the truth stream samples every 10 ms.
const STOP_WITHIN_MS: f64 = 200.0 + 20.0;
const HARD_LIMIT_N: f64 = 0.30;

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

struct Sim {
    child: Child,
    odisi: String,
    motor: String,
    gauge: String,
    control: String,
    token: String,
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_sim(cfg: &std::path::Path, test: &str) -> Sim {
    let mut child = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(["sim", "--config", cfg.to_str().unwrap(), "--test", test])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let ep: serde_json::Value = serde_json::from_str(&line).unwrap();
    let get = |k: &str| ep[k].as_str().unwrap().to_string();
    Sim {
        odisi: get("odisi"),
        motor: get("motor"),
        gauge: get("gauge"),
        control: get("control"),
        token: get("token"),
        child,
    }
}

/// One truth sample: host time, tendon travel, true axial force.
#[derive(Debug, Clone, Copy)]
struct Truth {
    t_ns: u64,
    travel_mm: f64,
    force_n: f64,
}

/// Every truth line of the control channel, on a thread (after the hello with sim's token).
fn watch(control: &str, token: &str) -> mpsc::Receiver<Truth> {
    let mut sock = TcpStream::connect(control).unwrap();
    sock.write_all(format!("{{\"cmd\":\"hello\",\"token\":\"{token}\"}}\n").as_bytes())
        .unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(sock).lines() {
            let Ok(line) = line else { return };
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                continue;
            };
            let t = &v["truth"];
            if t.is_null() {
                continue;
            }
            let s = Truth {
                t_ns: t["host_time_ns"].as_u64().unwrap_or(0),
                travel_mm: t["travel_mm"].as_f64().unwrap_or(f64::NAN),
                force_n: t["axial_force_n"].as_f64().unwrap_or(0.0),
            };
            if tx.send(s).is_err() {
                return;
            }
        }
    });
    rx
}

fn record(sim: &Sim, cfg: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_clf-rig"));
    c.args([
        "record",
        "--config",
        cfg.to_str().unwrap(),
        "--test",
        "cv2",
        "--out",
        out.to_str().unwrap(),
        "--odisi",
        &sim.odisi,
        "--motor",
        &sim.motor,
        "--gauge",
        &sim.gauge,
        "--sim-control",
        &sim.control,
        "--sim-token",
        &sim.token,
        "--quiet",
        "--force",
    ])
    .args(extra);
    c
}

/// What happened after the kill.
#[derive(Debug)]
struct AfterKill {
    /// Kill → last change of the servo's position, ms.
    stop_ms: f64,
    /// Travel covered after the kill, mm.
    run_on_mm: f64,
    /// Largest true force from the kill on, N.
    peak_n: f64,
    /// Force when the servo stood still, N.
    held_n: f64,
}

/// Start `record`, SIGKILL it the moment `when` holds for a truth sample (with the servo
/// moving), then watch the servo for 1 s. `Err` when the recorder ended by itself first.
fn kill_when(
    sim: &Sim,
    cfg: &std::path::Path,
    out: &std::path::Path,
    when: impl Fn(&Truth) -> bool,
) -> Result<AfterKill, String> {
    let truth = watch(&sim.control, &sim.token);
    let mut rec = record(sim, cfg, out, &[])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut prev: Option<Truth> = None;
    let t_kill = loop {
        assert!(Instant::now() < deadline, "the kill moment never came");
        let s = truth.recv_timeout(Duration::from_secs(5)).unwrap();
        let moving = prev.is_some_and(|p| s.travel_mm - p.travel_mm > 1e-5);
        prev = Some(s);
        if moving && when(&s) {
            let t = now_ns();
            rec.kill().unwrap();
            break t;
        }
        if let Ok(Some(status)) = rec.try_wait() {
            let mut err = String::new();
            rec.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            rec.stdout.take().unwrap().read_to_string(&mut err).unwrap();
            return Err(format!(
                "record ended before the kill moment ({status}): {err}"
            ));
        }
    };
    let _ = rec.wait();
    let mut after = Vec::new();
    let until = t_kill + 1_000_000_000;
    while let Ok(s) = truth.recv_timeout(Duration::from_secs(2)) {
        if s.t_ns >= t_kill {
            after.push(s);
        }
        if s.t_ns > until {
            break;
        }
    }
    assert!(
        after.len() > 50,
        "{} truth samples after the kill",
        after.len()
    );
    let at_kill = after[0].travel_mm;
    let last_move = after
        .windows(2)
        .filter(|w| (w[1].travel_mm - w[0].travel_mm).abs() > 1e-6)
        .map(|w| w[1].t_ns)
        .max()
        .unwrap_or(t_kill);
    let end = after.last().unwrap();
    Ok(AfterKill {
        stop_ms: (last_move.saturating_sub(t_kill)) as f64 * 1e-6,
        run_on_mm: end.travel_mm - at_kill,
        peak_n: after.iter().map(|s| s.force_n).fold(f64::MIN, f64::max),
        held_n: end.force_n,
    })
}

/// When to kill, given the newest truth sample.
type KillMoment = fn(&Truth) -> bool;

#[test]
fn killed_recorder_leaves_a_servo_that_stops_and_a_record_that_refuses_the_load() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rig.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    // Killed in free travel, in light contact, and just below the stop force (0.10 N).
    let moments: [(&str, KillMoment); 3] = [
        ("free travel", |s| s.travel_mm > 0.3 && s.force_n < 0.001),
        ("in contact", |s| s.force_n > 0.03),
        ("near the stop force", |s| s.force_n > 0.08),
    ];
    for (i, (name, when)) in moments.iter().enumerate() {
        // A run that aborts by itself before the kill moment (on a heavily loaded machine the
        // simulated servo can miss its reply deadline: a device error, handled with torque off)
        // says nothing about a kill: try again with a fresh rig, up to four times.
        let mut tries = 0;
        let (sim, a) = loop {
            let sim = start_sim(&cfg, "cv2");
            match kill_when(&sim, &cfg, dir.path(), when) {
                Ok(a) => break (sim, a),
                Err(e) if tries < 4 => {
                    tries += 1;
                    eprintln!("{name}: again ({e})");
                }
                Err(e) => panic!("{name}: {e}"),
            }
        };
        eprintln!(
            "killed {name}: servo still after {:.0} ms, ran on {:.4} mm, peak {:.4} N, held {:.4} N",
            a.stop_ms, a.run_on_mm, a.peak_n, a.held_n
        );
        assert!(
            a.stop_ms <= STOP_WITHIN_MS,
            "{name}: the servo moved until {:.0} ms after the kill ({a:?})",
            a.stop_ms
        );
        assert!(a.peak_n < HARD_LIMIT_N, "{name}: {a:?}");
        if i + 1 < moments.len() {
            continue;
        }
        // The rig is left loaded (held by the servo, torque on): the next record refuses.
        assert!(a.held_n > 0.05, "{a:?}");
        let out = record(&sim, &cfg, dir.path(), &[]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(4), "{err}");
        assert!(err.contains("start-up check"), "{err}");
        assert!(err.contains("gauge reads"), "{err}");
        assert!(err.contains("startup_checks.preload_n"), "{err}");
        assert!(err.contains("Bus Watchdog"), "{err}");
        // With the home given (where the servo stood before the run: 0 ticks after power-up),
        // the servo found several mm out is refused by its position too.
        let out = record(&sim, &cfg, dir.path(), &["--home-ticks", "0"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(4), "{err}");
        assert!(err.contains("not at the start position"), "{err}");
    }
}
