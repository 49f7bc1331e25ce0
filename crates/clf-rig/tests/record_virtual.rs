//! `clf-rig record` against the in-process virtual rig: full protocol runs and every interlock
//! triggered by a simulator fault. Runs one at a time (the virtual rig runs in real time).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::{Arc, Mutex};

use clf_rig::commands::record::{RecordOptions, TestReport, record};
use clf_rig::config::Config;
use experiment::{Phase, ProtocolEvent, StopReason};
use recording::{ActuatorCommand, ActuatorState, CommandKind, EventKind, StrainFrame, read_topic};
use rig_sim::devices::VirtualRig;

static SERIAL: Mutex<()> = Mutex::new(());

/// The paper's protocol, sped up for tests: short settle, faster approach and return, a stiffer
/// acceleration so that the faster approach still stops within the force window.
/// The interlock tests inject their fault at the first approach.
fn config(repetitions: u32) -> Config {
    Config::parse(&format!(
        r#"
[rig]
kind = "virtual"
[motor]
baud = 1000000
profile_acceleration = 1000
# The in-process rig shares the test's runtime: a loaded machine must not starve the watchdog.
bus_watchdog_ms = 1000
[protocol]
approach_speed_mm_s = 2.0
return_speed_mm_s = 8.0
repetitions = {repetitions}
settle_s = 0.2
max_approach_mm = 12.0
[safety]
hard_force_limit_n = 0.30
travel_min_mm = -1.0
travel_max_mm = 12.5
# Generous silence limits: a loaded test machine must not trip them by itself.
gauge_silence_ms = 1000
strain_silence_ms = 1500
return_after_abort = true
[virtual_rig]
seed = 7
strain_rate_hz = 100.0
"#
    ))
    .unwrap()
}

type Hook = Box<dyn FnMut(&ProtocolEvent, Option<&VirtualRig>) -> bool + Send>;

struct Captured {
    /// Servo state when the run finished.
    at_finish: Option<actuator::sim::SimSnapshot>,
}

async fn run_with(
    test: &str,
    repetitions: u32,
    dir: &Path,
    hook: Option<Hook>,
    infer: bool,
) -> (TestReport, Arc<Mutex<Captured>>) {
    let captured = Arc::new(Mutex::new(Captured { at_finish: None }));
    let cap = captured.clone();
    let mut inner = hook;
    let hook: Hook = Box::new(move |e, vr| {
        if matches!(e.kind, experiment::EventKind::Finished(_))
            && let Some(v) = vr
        {
            cap.lock().unwrap().at_finish = Some(v.servo_handle().unwrap().snapshot());
        }
        inner.as_mut().is_some_and(|h| h(e, vr))
    });
    let mut virtual_rig = clf_rig::rig::virtual_rig_config(&config(repetitions)).unwrap();
    // Line timing to the timer's resolution: no spinning on a shared test machine.
    virtual_rig.gauge.precise_timing = false;
    assert_eq!(virtual_rig.seed, 7);
    assert_eq!(virtual_rig.strain_rate_hz, 100.0);
    assert_eq!(virtual_rig.params.tendon.screw_lead_mm_per_rev, 2.0);
    assert_eq!(virtual_rig.motor.baud_code, 3, "1 Mbaud");
    let opts = RecordOptions {
        config: config(repetitions),
        config_path: None,
        tests: vec![test.parse().unwrap()],
        out_dir: dir.to_path_buf(),
        odisi: None,
        motor: None,
        gauge: None,
        sim_control: None,
        sim_token: None,
        quiet: true,
        overwrite: true,
        infer: infer.then(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default")),
        estimates: infer.then(|| dir.join("estimates.jsonl")),
        warm_up: infer.then_some(clf_rig::estimate::WarmUp {
            lead: std::time::Duration::from_micros(1500),
        }),
        ros2: Default::default(),
        on_event: Some(hook),
        virtual_rig: Some(virtual_rig),
        override_startup_checks: false,
        home_ticks: None,
        live: None,
    };
    let mut reports = record(opts).await.unwrap();
    assert_eq!(reports.len(), 1);
    (reports.remove(0), captured)
}

async fn run(
    test: &str,
    repetitions: u32,
    dir: &Path,
    hook: Option<Hook>,
) -> (TestReport, Arc<Mutex<Captured>>) {
    run_with(test, repetitions, dir, hook, false).await
}

/// `record --infer`: estimates from the same client go into the recording as /clf/estimate
/// (as many as the report counts, each after its frame and with a frame that is in the file)
/// and to the JSON-lines sink, while the protocol runs as without them.
#[test]
fn record_with_live_estimates() {
    let _g = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (report, _) = rt.block_on(run_with("cv3", 1, dir.path(), None, true));
    assert!(report.completed, "{report:?}");
    let logged = report.estimates.expect("estimates counted");
    let est = read_topic::<recording::ContactEstimate>(&report.path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert_eq!(est.len() as u64, logged);
    assert!(logged > 50, "{logged} estimates");
    let frames: std::collections::HashSet<u64> = read_topic::<StrainFrame>(&report.path, false)
        .unwrap()
        .into_result()
        .unwrap()
        .iter()
        .map(|f| f.host_time_ns)
        .collect();
    let last = frames.iter().copied().max().unwrap();
    for e in &est {
        assert!(e.host_time_ns >= e.frame_host_time_ns);
        // Each is of a frame in the file, or of one that arrived as the run ended.
        assert!(
            frames.contains(&e.frame_host_time_ns) || e.frame_host_time_ns > last,
            "estimate of a frame not recorded"
        );
        assert!((0.0..=1.0).contains(&e.contact_probability));
    }
    // The approach pushes to 0.1 N: some estimates say contact, with a force.
    assert!(
        est.iter().any(|e| e.contact && e.force_n.is_finite()),
        "no contact estimate"
    );
    let lines = std::fs::read_to_string(dir.path().join("estimates.jsonl")).unwrap();
    let n = lines.lines().count() as u64;
    assert!(n >= logged, "{n} lines, {logged} logged");
    for l in lines.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(v["contact_probability"].is_f64());
    }
}

/// Strain sequence numbers in the file are contiguous.
fn assert_contiguous_strain(path: &Path) -> usize {
    let frames = read_topic::<StrainFrame>(path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert!(frames.len() > 100, "{} strain frames", frames.len());
    for w in frames.windows(2) {
        assert_eq!(
            w[1].sequence,
            w[0].sequence.wrapping_add(1),
            "gap in strain sequence"
        );
    }
    assert!(frames.iter().all(|f| f.strain.len() == 263));
    frames.len()
}

fn events(path: &Path) -> Vec<recording::ProtocolEvent> {
    read_topic::<recording::ProtocolEvent>(path, false)
        .unwrap()
        .into_result()
        .unwrap()
}

fn full_run(test: &str) {
    let _g = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (report, _) = rt.block_on(run(test, 3, dir.path(), None));
    eprintln!("{test}: {}", serde_json::to_string(&report).unwrap());
    assert!(report.completed, "{report:?}");
    assert_eq!(report.repetitions, 3);
    for p in &report.peak_force_n {
        assert!((0.10..=0.12).contains(p), "peak {p} N");
    }
    let path = &report.path;
    assert_contiguous_strain(path);
    assert_eq!(report.strain_sequence_gaps, 0);
    assert_eq!(report.dropped, 0);
    // Peak force per repetition from the file, between each TEST_START and TEST_END.
    let ev = events(path);
    let starts: Vec<_> = ev
        .iter()
        .filter(|e| e.kind == EventKind::TestStart)
        .collect();
    assert_eq!(starts.len(), 3);
    let forces = read_topic::<recording::Force>(path, false)
        .unwrap()
        .into_result()
        .unwrap();
    for (i, s) in starts.iter().enumerate() {
        let end = starts.get(i + 1).map_or(u64::MAX, |n| n.host_time_ns);
        let peak = forces
            .iter()
            .filter(|f| f.host_time_ns >= s.host_time_ns && f.host_time_ns < end)
            .map(|f| f.force_n)
            .fold(f64::MIN, f64::max);
        assert!(
            (0.10..=0.12).contains(&peak),
            "repetition {}: peak {peak} N in the file",
            i + 1
        );
    }
    // Motor back at the start position.
    let states = read_topic::<ActuatorState>(path, false)
        .unwrap()
        .into_result()
        .unwrap();
    let last = states.last().unwrap();
    assert!(
        last.position_mm.abs() <= 0.05,
        "motor at {} mm",
        last.position_mm
    );
    assert!(!last.moving);
    // Actuator state at >= 50 Hz.
    let span_s = (last.host_time_ns - states[0].host_time_ns) as f64 * 1e-9;
    assert!(
        states.len() as f64 / span_s >= 50.0,
        "{} states in {span_s} s",
        states.len()
    );
    // Truth recorded.
    let truth = read_topic::<recording::ContactTruth>(path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert!(truth.iter().any(|t| t.contact));
    // Every stop measured.
    assert_eq!(report.stop_latency.len(), 3);
    assert!(ev.last().unwrap().kind == EventKind::TestEnd);
}

#[test]
fn full_run_cv3() {
    full_run("cv3");
}

#[test]
fn full_run_cc5() {
    full_run("cc5");
}

/// Run `test` with a fault injected when the first approach starts; check that the motor was
/// stopped (a Stop command right at the interlock) and the file names the cause.
fn interlock(kind: &str, mut inject: impl FnMut(&VirtualRig) + Send + 'static, torque_off: bool) {
    let _g = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let mut injected = false;
    let hook: Hook = Box::new(move |e, vr| {
        if !injected && e.kind == experiment::EventKind::Phase(Phase::Approach) {
            injected = true;
            if let Some(v) = vr {
                inject(v);
            }
        }
        false
    });
    let (report, cap) = rt.block_on(run("cv4", 1, dir.path(), Some(hook)));
    eprintln!("{kind}: {}", serde_json::to_string(&report).unwrap());
    assert!(!report.completed);
    assert_eq!(report.outcome, kind, "{report:?}");
    let path = &report.path;
    // The file is valid (has its summary) and readable.
    let mut reader = recording::RecordingReader::open(path).unwrap();
    let end = reader.for_each_message(|_| Ok(())).unwrap();
    assert!(end.complete, "{end:?}");
    let ev = events(path);
    let abort = ev
        .iter()
        .find(|e| e.kind == EventKind::Abort && e.event == kind)
        .unwrap_or_else(|| panic!("no abort event naming {kind} in {ev:#?}"));
    let last = ev.last().unwrap();
    assert_eq!(last.kind, EventKind::Abort);
    assert!(last.reason.contains("aborted"), "{}", last.reason);
    // The motor was told to stop at the interlock, before anything else. The event carries the
    // time of the input that tripped it, so approach steps issued before the trip was seen may
    // carry later times; none may follow the stop.
    let cmds = read_topic::<ActuatorCommand>(path, false)
        .unwrap()
        .into_result()
        .unwrap();
    let after: Vec<_> = cmds
        .iter()
        .filter(|c| c.host_time_ns >= abort.host_time_ns)
        .collect();
    let first_after = after
        .iter()
        .find(|c| c.reason != "approach")
        .expect("a command after the interlock");
    assert_eq!(first_after.kind, CommandKind::Stop, "{first_after:?}");
    assert!(
        !after
            .iter()
            .any(|c| c.reason == "approach" && c.host_time_ns > first_after.host_time_ns),
        "an approach step after the stop: {after:#?}"
    );
    let snap = cap
        .lock()
        .unwrap()
        .at_finish
        .expect("servo state at the end");
    assert!(!snap.moving, "servo still moving: {snap:?}");
    if torque_off {
        assert!(!snap.torque_enabled);
    } else {
        // Returned to the start position.
        assert!(
            report.final_position_mm.unwrap().abs() <= 0.05,
            "{report:?}"
        );
    }
    let outcome = reader
        .metadata()
        .iter()
        .find(|m| m.name == "clf_rig_outcome")
        .expect("outcome metadata");
    assert_eq!(
        outcome.metadata.get("outcome").map(String::as_str),
        Some(kind)
    );
}

#[test]
fn gauge_silent_stops_and_returns() {
    interlock(
        "gauge-silent",
        |v| v.gauge_handle().set_fault(gauge::sim::Fault::Silent),
        false,
    );
}

#[test]
fn strain_stall_stops_and_returns() {
    interlock(
        "strain-lost",
        |v| {
            v.odisi_handle()
                .stall_for(std::time::Duration::from_secs(3))
        },
        false,
    );
}

#[test]
fn servo_overload_stops_and_cuts_torque() {
    interlock(
        "servo-fault",
        |v| {
            v.servo_handle()
                .unwrap()
                .inject(actuator::sim::Fault::Overload)
        },
        true,
    );
}

#[test]
fn force_over_the_hard_limit_stops_and_returns() {
    interlock("force-limit", |v| v.set_force_offset_n(0.5), false);
}

#[test]
fn travel_limit_on_a_runaway_servo_cuts_torque() {
    interlock(
        "travel-limit",
        |v| {
            // No obstacle, and a goal far past the limit written straight into the servo, fast,
            // over and over (as a second program on the bus would) until torque goes off: the
            // approach's own steps cannot hold it back.
            v.set_test(None, 1).unwrap();
            let servo = v.servo_handle().unwrap().clone();
            std::thread::spawn(move || {
                for _ in 0..2000 {
                    let t = odisi::system_now_ns();
                    let on = servo.with_core(|c| {
                        let _ = c.write_item(t, &actuator::control_table::PROFILE_VELOCITY, 1000);
                        let _ = c.write_item(t, &actuator::control_table::GOAL_POSITION, 40_000);
                        c.snapshot(t).torque_enabled
                    });
                    if !on {
                        return;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
            });
        },
        true,
    );
}

#[test]
fn operator_stop_stops_returns_and_finishes_the_file() {
    let _g = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let hook: Hook = Box::new(|e, _| e.kind == experiment::EventKind::Phase(Phase::Approach));
    let (report, cap) = rt.block_on(run("cc2", 1, dir.path(), Some(hook)));
    assert_eq!(report.outcome, "operator-stop", "{report:?}");
    assert!(
        matches!(report.stopped_by, Some(StopReason::Operator)),
        "{report:?}"
    );
    let snap = cap.lock().unwrap().at_finish.unwrap();
    assert!(!snap.moving);
    assert!(report.final_position_mm.unwrap().abs() <= 0.05);
    let ev = events(&report.path);
    assert!(
        ev.iter()
            .any(|e| e.kind == EventKind::Abort && e.event == "operator-stop")
    );
}
