//! The driver and the simulator over a real pseudo-terminal, opened by path at 115 200 baud 8N1
//! as a user would open the gauge. Real time: the assertions are on values, not on speed.
#![cfg(unix)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use gauge::sim::{Pty, SettableForce, SimConfig, Simulator, WireModel};
use gauge::{DriverConfig, Gauge, HealthState, SystemClock, open_serial};

#[tokio::test]
async fn driver_reads_the_simulator_over_a_pty() {
    let (master, path, guard) = Pty::open().unwrap().into_parts().unwrap();
    let src = SettableForce::new(0.0);
    let sim = Simulator::new(
        SimConfig {
            noise_sigma_n: 0.0,
            wire: Some(WireModel { baud: 115_200 }),
            precise_timing: true,
            ..SimConfig::default()
        },
        src.clone(),
        Arc::new(SystemClock),
    );
    let serving = tokio::spawn(async move {
        let _guard = guard;
        sim.serve(master).await
    });
    let port = open_serial(&path, 115_200).unwrap();
    let config = DriverConfig {
        // Generous on a loaded machine: this test is about correctness, not speed.
        reply_timeout: Duration::from_millis(500),
        health_max_age: Some(Duration::from_secs(2)),
        ..DriverConfig::default()
    };
    let g = Gauge::connect(port, config, Arc::new(SystemClock))
        .await
        .unwrap();
    assert_eq!(g.info().model, "DFG55-10");
    let mut h = g.spawn();
    src.set(0.042);
    let mut got = 0;
    while got < 50 {
        let r = tokio::time::timeout(Duration::from_secs(5), h.readings.recv())
            .await
            .unwrap()
            .unwrap();
        if r.raw == "0.042 N" {
            assert_eq!(r.force_n, 0.042);
            // A reply cannot beat the wire: ?C\r (3 bytes) + "0.042 N\r\n" (9 bytes) at 11 520 B/s.
            let bound = WireModel { baud: 115_200 }.time(3 + r.raw.len() + 2);
            assert!(
                r.latency_ns() >= u64::try_from(bound.as_nanos()).unwrap(),
                "{} ns < {bound:?}",
                r.latency_ns()
            );
            got += 1;
        }
    }
    assert_eq!(h.health.borrow().state, HealthState::Good);
    let health = h.stop().await.unwrap();
    assert_eq!(health.parse_errors + health.frame_errors, 0, "{health:?}");
    serving.abort();
}

/// The simulator on a thread of its own (as the bench and the virtual rig run it), timed with
/// its sleep-and-spin wait: no reply beats the line, whatever the reply's length.
#[test]
fn blocking_simulator_never_beats_the_wire() {
    let pty = Pty::open().unwrap();
    let path = pty.path.clone();
    let (master, _, guard) = pty.into_blocking();
    let wire = WireModel { baud: 115_200 };
    let sim = Simulator::new(
        SimConfig {
            noise_sigma_n: 0.0,
            with_unit: false,
            wire: Some(wire),
            precise_timing: true,
            ..SimConfig::default()
        },
        SettableForce::new(-0.25),
        Arc::new(SystemClock),
    );
    let handle = sim.handle();
    let serving = std::thread::spawn(move || {
        let _guard = guard;
        sim.serve_blocking(master)
    });
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let port = open_serial(&path, 115_200).unwrap();
        let config = DriverConfig {
            zero_on_connect: false,
            reply_timeout: Duration::from_millis(500),
            health_max_age: Some(Duration::from_secs(2)),
            ..DriverConfig::default()
        };
        let g = Gauge::connect(port, config, Arc::new(SystemClock))
            .await
            .unwrap();
        assert!(!g.info().unit_in_reply);
        let mut h = g.spawn();
        for _ in 0..50 {
            let r = tokio::time::timeout(Duration::from_secs(5), h.readings.recv())
                .await
                .unwrap()
                .unwrap();
            assert_eq!(r.raw, "-0.250");
            // `?C\r` and the reply with its CRLF.
            let bound = wire.time(3 + r.raw.len() + 2);
            assert!(
                r.latency_ns() >= u64::try_from(bound.as_nanos()).unwrap(),
                "{} ns < {bound:?}",
                r.latency_ns()
            );
        }
        h.stop().await.unwrap();
    });
    handle.shutdown();
    serving.join().unwrap().unwrap();
}
