//! Against a real DFG55. Compiled always, run only on request with a device path:
//!
//! ```text
//! CLF_GAUGE_PORT=/dev/ttyUSB0 [CLF_GAUGE_BAUD=115200] cargo test -p gauge --test hardware -- --ignored --nocapture
//! ```
//!
//! Leave the probe free: the driver zeroes on connect. The test then asks you (on stderr) to
//! press the probe by hand for a few seconds and checks that the force goes positive, which
//! confirms the polarity setting.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr)]

use std::sync::Arc;
use std::time::Duration;

use gauge::{DriverConfig, Gauge, HealthState, SystemClock, open_serial};

#[tokio::test]
#[ignore = "needs a DFG55: set CLF_GAUGE_PORT and run with --ignored"]
async fn real_gauge_connects_polls_and_reads_a_push_as_positive() {
    let path = std::env::var("CLF_GAUGE_PORT").expect("CLF_GAUGE_PORT=/dev/tty...");
    let baud = std::env::var("CLF_GAUGE_BAUD")
        .ok()
        .map(|b| b.parse().expect("CLF_GAUGE_BAUD is a number"))
        .unwrap_or(115_200);
    let port = open_serial(&path, baud).unwrap();
    let g = Gauge::connect(port, DriverConfig::default(), Arc::new(SystemClock))
        .await
        .unwrap();
    eprintln!("connected: {:?}", g.info());
    let mut h = g.spawn();
    eprintln!("press the probe now (5 s)...");
    let mut max: f64 = 0.0;
    let mut n = 0u64;
    let until = tokio::time::Instant::now() + Duration::from_secs(5);
    while tokio::time::Instant::now() < until {
        if let Ok(Some(r)) = tokio::time::timeout(Duration::from_secs(1), h.readings.recv()).await {
            max = max.max(r.force_n);
            n += 1;
        }
    }
    let health = h.stop().await.unwrap();
    eprintln!(
        "{n} readings in 5 s ({:.0}/s), max {max} N, {health:?}",
        n as f64 / 5.0
    );
    assert!(n > 10, "too few readings");
    assert!(
        max > 0.05,
        "a push did not read positive: check GaugeSign / PushLoads"
    );
    assert_ne!(health.state, HealthState::Stale);
}
