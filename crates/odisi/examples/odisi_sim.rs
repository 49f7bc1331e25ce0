//! A stand-alone simulated interrogator, e.g. to test a network setup or a client.
//!
//! ```sh
//! cargo run -p odisi --example odisi_sim -- [BIND] [RATE_HZ]
//! # default 127.0.0.1:50000 at 100 Hz; 0.0.0.0:50000 to serve other machines
//! ```
//! It streams the robot layout (1 channel, 263 gauges at 0.65 mm) with a travelling
//! 100 µε sine wave, metadata every 2 s, and prints its counters every 5 s.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use odisi::{ProfileSource, SimConfig, SimServer};

#[tokio::main]
async fn main() {
    let mut args = std::env::args().skip(1);
    let bind = args.next().unwrap_or_else(|| "127.0.0.1:50000".into());
    let rate_hz: f64 = args
        .next()
        .map_or(100.0, |r| r.parse().expect("rate in Hz"));
    let config = SimConfig {
        bind: bind.parse().expect("BIND as ip:port"),
        rate_hz,
        ..SimConfig::default()
    };
    let server = SimServer::spawn(config, ProfileSource::default())
        .await
        .expect("bind");
    eprintln!("OMSP simulator on {} at {rate_hz} Hz", server.local_addr());
    let h = server.handle();
    loop {
        tokio::time::sleep(Duration::from_secs(5)).await;
        eprintln!("{:?}", h.stats());
    }
}
