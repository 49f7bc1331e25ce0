//! The virtual rig end to end in real time: the odisi client over TCP and the gauge driver over
//! the gauge's pty both read the mechanics of one rig.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use odisi::{Client, ClientConfig};
use rig_sim::devices::{VirtualRig, VirtualRigConfig};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odisi_client_and_gauge_driver_talk_to_the_virtual_rig() {
    let config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        test: Some("cv3".parse().unwrap()),
        ..VirtualRigConfig::default()
    };
    // A servo that holds 7 mm of tendon travel: past onset for cv3 (about 4.8 mm).
    let motor = |_t: u64| 7.0 / 2.0 * 4096.0;
    let rig = VirtualRig::start_with_motor(config, motor, "none".into(), None)
        .await
        .unwrap();
    let endpoints: serde_json::Value = serde_json::from_str(&rig.endpoints_json()).unwrap();
    assert!(
        endpoints["odisi"]
            .as_str()
            .unwrap()
            .starts_with("127.0.0.1:")
    );
    assert!(endpoints["gauge"].as_str().unwrap().starts_with("/dev/"));

    let port = gauge::open_serial(&rig.endpoints().gauge, 115_200).unwrap();
    let clock: Arc<dyn gauge::Clock> = Arc::new(gauge::SystemClock);
    let g = gauge::Gauge::connect(
        port,
        gauge::DriverConfig {
            zero_on_connect: false,
            ..Default::default()
        },
        clock,
    )
    .await
    .unwrap();
    let mut h = g.spawn();
    let reading = tokio::time::timeout(Duration::from_secs(20), h.readings.recv())
        .await
        .unwrap()
        .unwrap();
    let truth = rig.rig().latest_truth().unwrap().truth;
    assert!(truth.in_contact, "{truth:?}");
    assert!(truth.axial_force_n > 0.02);
    // Gauge noise 3 mN, 1 mN resolution.
    assert!(
        (reading.force_n - truth.axial_force_n).abs() < 0.02,
        "reading {} vs truth {}",
        reading.force_n,
        truth.axial_force_n
    );

    let client = Client::connect(&rig.endpoints().odisi, ClientConfig::default());
    let mut newest = client.newest(1).unwrap();
    let frame = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            if let Some(r) = newest.borrow_and_update().clone() {
                return r;
            }
            newest.changed().await.unwrap();
        }
    })
    .await
    .unwrap();
    assert_eq!(frame.measurement.data.len(), 263);
    // Bending toward the fiber past onset: tensile strain along most of the rod.
    let mean = frame
        .measurement
        .data
        .iter()
        .filter(|v| v.is_finite())
        .sum::<f32>()
        / 263.0;
    assert!(mean > 500.0, "mean strain {mean}");
    let markers = rig.markers();
    assert_eq!(markers.len(), 15);
    assert_eq!(rig.stats().solve_failures, 0);
    h.stop().await.unwrap();
    rig.shutdown();
}

/// All three device clients against the full virtual rig: the actuator driver moves the
/// simulated XM430, whose motion bends the rod into the probe; the gauge driver reads the force
/// and the servo's Present Current rises with the tendon tension.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_servo_drives_the_rig_into_the_probe() {
    let config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        test: Some("cv2".parse().unwrap()),
        ..VirtualRigConfig::default()
    };
    let rig = VirtualRig::start(config).await.unwrap();
    assert!(rig.endpoints().motor.starts_with("/dev/"));
    let screw = actuator::units::BallScrew {
        lead_mm_per_rev: 2.0,
        ..Default::default()
    };
    let mut dxl = actuator::driver::Xm430::open(
        &rig.endpoints().motor,
        // About 2.3 mm/s of tendon travel (300 × 0.229 rpm, 2 mm/rev) keeps the test short.
        actuator::driver::DriverConfig {
            screw,
            profile_velocity: 300,
            ..Default::default()
        },
    )
    .unwrap();
    dxl.bring_up().await.unwrap();
    dxl.set_home_here().await.unwrap();
    let idle_ma = dxl.state().await.unwrap().current_ma;
    dxl.move_to_mm(7.5).await.unwrap();

    let port = gauge::open_serial(&rig.endpoints().gauge, 115_200).unwrap();
    let clock: Arc<dyn gauge::Clock> = Arc::new(gauge::SystemClock);
    let g = gauge::Gauge::connect(port, gauge::DriverConfig::default(), clock)
        .await
        .unwrap();
    let mut h = g.spawn();
    let reading = tokio::time::timeout(Duration::from_secs(60), async {
        loop {
            let r = h.readings.recv().await.unwrap();
            if r.force_n > 0.03 {
                return r;
            }
        }
    })
    .await
    .expect("the gauge reads a contact within 60 s");
    let truth = rig.rig().latest_truth().unwrap().truth;
    assert!(truth.in_contact && truth.travel_mm > 4.0, "{truth:?}");
    assert!((reading.force_n - truth.axial_force_n).abs() < 0.03);
    let state = dxl.state().await.unwrap();
    assert!(
        state.current_ma >= idle_ma,
        "current {} mA vs idle {idle_ma} mA",
        state.current_ma
    );
    assert_eq!(rig.stats().solve_failures, 0);
    h.stop().await.unwrap();
    dxl.shutdown().await.unwrap();
    rig.shutdown();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_prints_endpoints_applies_commands_and_logs_truth() {
    use rig_sim::devices::{RunOptions, run};
    let config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        ..VirtualRigConfig::default()
    };
    let rig =
        VirtualRig::start_with_motor(config, |_t: u64| 7.0 / 2.0 * 4096.0, "none".into(), None)
            .await
            .unwrap();
    let commands: &[u8] = b"test cc4 2\ntruth\nbogus\n";
    let mut out = Vec::new();
    let mut truth = Vec::new();
    let shutdown = tokio::time::sleep(Duration::from_millis(400));
    run(
        &rig,
        commands,
        &mut out,
        Some(&mut truth),
        shutdown,
        RunOptions {
            tick: Duration::from_millis(20),
        },
    )
    .await
    .unwrap();
    let out = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert!(lines[0].contains("\"odisi\":\"127.0.0.1:"), "{out}");
    assert!(lines[1].contains("\"test_id\":\"cc4\""), "{out}");
    assert!(
        lines[2].starts_with("{\"error\":\"bad command `bogus`"),
        "{out}"
    );
    let truth = String::from_utf8(truth).unwrap();
    assert!(truth.lines().count() >= 5, "{truth}");
    assert!(
        truth
            .lines()
            .last()
            .unwrap()
            .contains("\"in_contact\":true")
    );
    assert_eq!(rig.rig().test().unwrap().to_string(), "cc4");
}

/// The wire tap on the servo's side of the pty sees the driver's Goal Position write, stamped
/// between the call and its acknowledgement; the injected force offset reaches the gauge's
/// readings and heals; the servo runs at the configured baud; the gauge runs on its own thread.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wire_tap_times_goal_writes_and_the_force_offset_reaches_the_gauge() {
    let mut config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        gauge_thread: true,
        ..VirtualRigConfig::default()
    };
    assert!(matches!(
        config.set_motor_baud(250_000),
        Err(rig_sim::devices::VirtualRigError::UnsupportedBaud { baud: 250_000 })
    ));
    config.set_motor_baud(1_000_000).unwrap();
    let rig = VirtualRig::start(config).await.unwrap();
    assert_eq!(
        rig.servo_handle().unwrap().with_core(|c| c.baud()),
        1_000_000
    );
    let mut dxl = actuator::driver::Xm430::open(
        &rig.endpoints().motor,
        actuator::driver::DriverConfig {
            baud: 1_000_000,
            ..Default::default()
        },
    )
    .unwrap();
    dxl.bring_up().await.unwrap();
    dxl.set_home_here().await.unwrap();
    let _ = rig.take_goal_writes();
    let before = odisi::system_now_ns();
    let ticks = dxl.move_to_mm(0.2).await.unwrap();
    let after = odisi::system_now_ns();
    let writes = rig.take_goal_writes();
    let w = writes
        .iter()
        .find(|w| w.ticks == ticks)
        .unwrap_or_else(|| panic!("no goal write of {ticks} in {writes:?}"));
    assert!(
        (before..=after).contains(&w.wire_time_ns),
        "{before} <= {} <= {after}",
        w.wire_time_ns
    );
    assert!(rig.take_goal_writes().is_empty());
    assert_eq!(rig.goal_writes_dropped(), 0);

    // No obstacle: the gauge reads about zero until the offset is injected.
    let port = gauge::open_serial(&rig.endpoints().gauge, 115_200).unwrap();
    let clock: Arc<dyn gauge::Clock> = Arc::new(gauge::SystemClock);
    let g = gauge::Gauge::connect(
        port,
        gauge::DriverConfig {
            zero_on_connect: false,
            ..Default::default()
        },
        clock,
    )
    .await
    .unwrap();
    let mut h = g.spawn();
    let mut wait_for = async |pred: &dyn Fn(f64) -> bool| {
        tokio::time::timeout(Duration::from_secs(20), async {
            loop {
                let r = h.readings.recv().await.unwrap();
                if pred(r.force_n) {
                    return r.force_n;
                }
            }
        })
        .await
    };
    let idle = wait_for(&|_| true).await.unwrap();
    assert!(idle.abs() < 0.05, "idle reading {idle}");
    rig.set_force_offset_n(0.5);
    let pressed = wait_for(&|f| f > 0.4)
        .await
        .expect("the offset reaches the gauge");
    assert!((pressed - 0.5).abs() < 0.05, "pressed reading {pressed}");
    rig.set_force_offset_n(0.0);
    wait_for(&|f| f.abs() < 0.05)
        .await
        .expect("the offset heals");
    h.stop().await.unwrap();
    dxl.shutdown().await.unwrap();
    rig.shutdown();
}

/// The simulated servo answers on the time of its wire even while the rig's runtime is held up
/// (a busy interrogator or mechanics task, a runtime starved on a loaded machine): like a real
/// servo's microcontroller, it does not wait for the rest of the rig. Here the rig's only runtime
/// thread is blocked for 600 ms while a driver on its own thread pings the servo: every ping must
/// be answered in time, where a servo served by a task of that runtime would give no reply at all
/// (the driver's 4 attempts take about 120 ms).
#[tokio::test(flavor = "current_thread")]
async fn the_servo_answers_while_the_rig_runtime_is_held_up() {
    let config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        test: Some("cv2".parse().unwrap()),
        ..VirtualRigConfig::default()
    };
    let rig = VirtualRig::start(config).await.unwrap();
    let path = rig.endpoints().motor.clone();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel::<()>();
    let driver = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let dxl =
                actuator::driver::Xm430::open(&path, actuator::driver::DriverConfig::default())
                    .unwrap();
            // One exchange before the rig's runtime is held up.
            dxl.ping().await.unwrap();
            ready_tx.send(()).unwrap();
            let start = std::time::Instant::now();
            let mut pings = 0u32;
            while start.elapsed() < Duration::from_millis(400) {
                dxl.ping()
                    .await
                    .unwrap_or_else(|e| panic!("ping {pings} while the rig was held up: {e}"));
                pings += 1;
            }
            pings
        })
    });
    ready_rx.await.unwrap();
    // Hold up the rig's runtime (its only thread) while the driver pings.
    std::thread::sleep(Duration::from_millis(600));
    let pings = driver.join().unwrap();
    // A ping exchange is 24 bytes at 57 600 baud (4.2 ms) plus 0.5 ms of Return Delay Time.
    assert!(pings >= 20, "only {pings} pings in 400 ms");
}
