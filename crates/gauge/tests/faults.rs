//! Faults: silence, garbage, truncated and late replies, stuck readings, stray lines, error
//! replies, out-of-range values, a closed port. Paused tokio time throughout.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use common::*;
use gauge::sim::{ConstantForce, Fault, SettableForce, SimConfig};
use gauge::{DriverConfig, DriverError, Gauge, HealthState, PollRate};

fn sim_1ms() -> SimConfig {
    SimConfig {
        reply_latency: Duration::from_millis(1),
        ..quiet_sim()
    }
}

fn at_20hz() -> DriverConfig {
    DriverConfig {
        poll: PollRate::Hz(20.0),
        zero_on_connect: false,
        ..DriverConfig::default()
    }
}

#[tokio::test(start_paused = true)]
async fn silence_makes_health_stale_within_two_poll_periods_and_recovers() {
    let (mut h, sim) = spawn_sim(sim_1ms(), ConstantForce(0.05), at_20hz()).await;
    let period = Duration::from_millis(50);
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 5).await;
    // Go silent right after a good reading.
    h.readings.recv().await.unwrap();
    while h.readings.try_recv().is_ok() {}
    sim.set_fault(Fault::Silent);
    let silent_from = tokio::time::Instant::now();
    let last_good_ns = h.health.borrow().last_good_ns.unwrap();
    let stale = wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Stale
    })
    .await;
    let went_bad_after = silent_from.elapsed();
    assert!(
        went_bad_after <= 2 * period,
        "stale after {went_bad_after:?}, limit {:?}",
        2 * period
    );
    assert_eq!(stale.last_good_ns, Some(last_good_ns));
    assert!(stale.updated_ns - last_good_ns <= 100_000_000);
    assert!(!stale.is_good_at(stale.updated_ns));
    // The protocol runner's view: the age keeps growing while silent.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let h2 = h.health.borrow().clone();
    assert_eq!(h2.state, HealthState::Stale);
    assert!(h2.timeouts >= 2, "{h2:?}");
    assert!(h2.age(h2.last_good_ns.unwrap() + 400_000_000).unwrap() >= Duration::from_millis(400));
    // Heal: readings and good health come back.
    sim.set_fault(Fault::None);
    let good = wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Good
    })
    .await;
    assert!(good.last_good_ns.unwrap() > last_good_ns);
    let r = h.readings.recv().await.unwrap();
    assert_eq!(r.force_n, 0.05);
    h.stop().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn silence_when_polling_as_fast_as_possible_goes_stale_at_the_age_limit() {
    let config = DriverConfig {
        health_max_age: Some(Duration::from_millis(10)),
        zero_on_connect: false,
        ..DriverConfig::default()
    };
    let (mut h, sim) = spawn_sim(sim_1ms(), ConstantForce(0.0), config).await;
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 20).await;
    sim.set_fault(Fault::Silent);
    let from = tokio::time::Instant::now();
    wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Stale
    })
    .await;
    // The last good reading was at or before the fault; the timer adds at most its 1 ms tick.
    assert!(
        from.elapsed() <= Duration::from_millis(11),
        "{:?}",
        from.elapsed()
    );
    h.stop().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn garbage_is_counted_never_delivered_and_health_recovers() {
    let (mut h, sim) = spawn_sim(sim_1ms(), ConstantForce(0.2), at_20hz()).await;
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 3).await;
    sim.set_fault(Fault::Garbage);
    let bad = wait_health(&mut h, Duration::from_secs(2), |x| {
        x.state == HealthState::Stale
    })
    .await;
    assert!(bad.frame_errors + bad.parse_errors >= 1, "{bad:?}");
    sim.set_fault(Fault::None);
    wait_health(&mut h, Duration::from_secs(2), |x| {
        x.state == HealthState::Good
    })
    .await;
    let health = h.stop().await.unwrap();
    assert!(health.frame_errors + health.parse_errors >= 1, "{health:?}");
    assert_eq!(h.newest.borrow().as_ref().unwrap().raw, "0.200 N");
}

#[tokio::test(start_paused = true)]
async fn garbage_never_reaches_the_readings() {
    let (mut h, sim) = spawn_sim(sim_1ms(), ConstantForce(0.2), at_20hz()).await;
    for round in 0..3 {
        sim.set_fault(if round % 2 == 0 {
            Fault::Garbage
        } else {
            Fault::Truncate
        });
        tokio::time::sleep(Duration::from_millis(500)).await;
        sim.set_fault(Fault::None);
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    let health = h.stop().await.unwrap();
    let mut count = 0;
    while let Ok(r) = h.readings.try_recv() {
        assert_eq!(r.raw, "0.200 N");
        assert_eq!(r.force_n, 0.2);
        count += 1;
    }
    assert_eq!(count, health.readings);
    assert!(count >= 10, "{health:?}");
    assert!(health.frame_errors + health.parse_errors >= 5, "{health:?}");
    // Truncated replies leave partial lines that time out.
    assert!(health.timeouts >= 1, "{health:?}");
    assert!(health.partial_bytes >= 1, "{health:?}");
}

#[tokio::test(start_paused = true)]
async fn late_replies_are_dropped_as_stale_not_misattributed() {
    let src = SettableForce::new(0.1);
    let config = DriverConfig {
        reply_timeout: Duration::from_millis(30),
        ..at_20hz()
    };
    let (mut h, sim) = spawn_sim(sim_1ms(), src.clone(), config).await;
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 3).await;
    // Replies now come 40 ms after the command: after the 30 ms timeout.
    sim.set_extra_latency(Duration::from_millis(40));
    tokio::time::sleep(Duration::from_millis(500)).await;
    sim.set_extra_latency(Duration::ZERO);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let health = h.stop().await.unwrap();
    assert!(health.timeouts >= 3, "{health:?}");
    assert!(health.stale >= 3, "{health:?}");
    while let Ok(r) = h.readings.try_recv() {
        assert!(
            r.latency_ns() < 30_000_000,
            "a reading older than the timeout was delivered: {r:?}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn stray_lines_are_counted_as_stale() {
    let (mut h, sim) = spawn_sim(sim_1ms(), ConstantForce(0.3), at_20hz()).await;
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 2).await;
    sim.inject(b"9.999 N\r\n");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let health = h.stop().await.unwrap();
    assert!(health.stale >= 1, "{health:?}");
    while let Ok(r) = h.readings.try_recv() {
        assert_eq!(r.force_n, 0.3, "the stray 9.999 N was taken as a reading");
    }
}

#[tokio::test(start_paused = true)]
async fn stuck_reading_is_flagged() {
    let src = SettableForce::new(0.1);
    let config = DriverConfig {
        stuck_after: Some(Duration::from_millis(200)),
        ..at_20hz()
    };
    let (mut h, sim) = spawn_sim(sim_1ms(), src.clone(), config).await;
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 2).await;
    sim.set_fault(Fault::Stuck);
    // The true force moves, the gauge keeps saying 0.100 N.
    for i in 0..10u32 {
        src.set(0.1 + f64::from(i) * 0.05);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let stuck = wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Stuck
    })
    .await;
    assert!(stuck.readings >= 5);
    assert_eq!(h.newest.borrow().as_ref().unwrap().raw, "0.100 N");
    sim.set_fault(Fault::None);
    wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Good
    })
    .await;
    assert_eq!(h.newest.borrow().as_ref().unwrap().raw, "0.550 N");
    h.stop().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn out_of_range_and_error_replies_are_counted() {
    let src = SettableForce::new(0.0);
    let (mut h, _) = spawn_sim(sim_1ms(), src.clone(), at_20hz()).await;
    // 20 N on a 10 N gauge with a 1.5 overload factor: implausible.
    src.set(20.0);
    tokio::time::sleep(Duration::from_millis(200)).await;
    src.set(1.0);
    wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Good && x.readings > 0
    })
    .await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let health = h.stop().await.unwrap();
    assert!(health.out_of_range >= 3, "{health:?}");
    while let Ok(r) = h.readings.try_recv() {
        assert!(r.force_n <= 15.0, "{r:?}");
    }

    // A gauge that answers every other poll with *11 and one with an unknown unit.
    let n = Arc::new(AtomicU32::new(0));
    let n2 = n.clone();
    let port = scripted(basic_script(move || {
        match n2.fetch_add(1, Ordering::Relaxed) % 4 {
            1 => "*11".into(),
            3 => "0.5 furlongs".into(),
            _ => "0.500 N".into(),
        }
    }));
    let g = Gauge::connect(port, at_20hz(), clock()).await.unwrap();
    let mut h = g.spawn();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let health = h.stop().await.unwrap();
    assert!(health.gauge_errors >= 5, "{health:?}");
    assert!(health.parse_errors >= 5, "{health:?}");
    assert!(health.readings >= 5, "{health:?}");
}

#[tokio::test(start_paused = true)]
async fn overlong_line_is_a_frame_error() {
    let n = Arc::new(AtomicU32::new(0));
    let n2 = n.clone();
    let port = scripted(basic_script(move || {
        if n2.fetch_add(1, Ordering::Relaxed) == 3 {
            "1".repeat(500)
        } else {
            "0.001 N".into()
        }
    }));
    let g = Gauge::connect(port, at_20hz(), clock()).await.unwrap();
    let mut h = g.spawn();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let health = h.stop().await.unwrap();
    assert_eq!(health.frame_errors, 1, "{health:?}");
    assert!(health.readings >= 5, "{health:?}");
}

#[tokio::test(start_paused = true)]
async fn closed_port_stops_the_driver_with_an_error() {
    let (port, sim_end) = tokio::io::duplex(4096);
    let sim = gauge::Simulator::new(sim_1ms(), ConstantForce(0.0), clock());
    let serving = tokio::spawn(sim.serve(sim_end));
    let g = Gauge::connect(port, at_20hz(), clock()).await.unwrap();
    let mut h = g.spawn();
    wait_health(&mut h, Duration::from_secs(1), |x| x.readings >= 2).await;
    serving.abort();
    let _ = serving.await;
    let stopped = wait_health(&mut h, Duration::from_secs(1), |x| {
        x.state == HealthState::Stopped
    })
    .await;
    assert_eq!(stopped.stop_reason.as_deref(), Some("gauge port closed"));
    assert!(matches!(h.stop().await, Err(DriverError::Closed)));
}
