//! Streaming figures over loopback against the simulated interrogator at 1 kHz:
//! 1. newest-only receive latency (simulator write → consumer wakes with the frame): p50/p99/max;
//! 2. lossless mode for 60 s: frames sent, received, lost.
//!
//! `cargo bench -p odisi --bench stream` (about 75 s). `ODISI_BENCH_LATENCY_SECS` (default 10)
//! and `ODISI_BENCH_LOSSLESS_SECS` (default 60) change the durations. These are measurements,
//! not pass/fail tests: the figures are printed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use odisi::{
    Client, ClientConfig, ClientEvent, Defect, SensorLayout, SimConfig, SimServer, StrainSource,
};

/// Robot layout; gauge 0 carries a running counter so the consumer can find the send time.
struct Stamped {
    sent: Arc<Mutex<Vec<Instant>>>,
}

impl StrainSource for Stamped {
    fn layout(&self) -> SensorLayout {
        SensorLayout::robot()
    }
    fn sample(&mut self, _channel: u8, _t_ns: u64, strain: &mut Vec<f32>, quality: &mut Vec<f32>) {
        let mut sent = self.sent.lock().unwrap();
        strain.push(sent.len() as f32);
        strain.extend((1..263).map(|k| (k as f32 * 0.37).sin() * 812.25));
        quality.resize(263, 0.95);
        sent.push(Instant::now());
    }
}

fn secs(var: &str, default: u64) -> u64 {
    std::env::var(var)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

async fn start(sent: Arc<Mutex<Vec<Instant>>>) -> SimServer {
    let config = SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz: 1000.0,
        ..SimConfig::default()
    };
    SimServer::spawn(config, Stamped { sent }).await.unwrap()
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

async fn latency(duration: Duration) {
    let sent = Arc::new(Mutex::new(Vec::new()));
    let server = start(sent.clone()).await;
    let client = Client::connect(&server.local_addr().to_string(), ClientConfig::default());
    let mut rx = client.newest(1).unwrap();
    // Warm up one second.
    let warm = Instant::now() + Duration::from_secs(1);
    while Instant::now() < warm {
        rx.changed().await.unwrap();
    }
    let mut lat_us = Vec::new();
    let mut last_counter = None;
    let mut skipped = 0u64;
    let end = Instant::now() + duration;
    while Instant::now() < end {
        rx.changed().await.unwrap();
        let now = Instant::now();
        let Some(r) = rx.borrow_and_update().clone() else {
            continue;
        };
        let counter = r.measurement.data[0] as usize;
        let t = sent.lock().unwrap()[counter];
        lat_us.push(now.duration_since(t).as_secs_f64() * 1e6);
        if let Some(prev) = last_counter {
            skipped += (counter - prev - 1) as u64;
        }
        last_counter = Some(counter);
    }
    lat_us.sort_by(f64::total_cmp);
    let s = client.stats();
    println!(
        "newest-only @1 kHz, {} s: {} frames seen by the consumer, {} superseded before it woke \
         (newest-only), latency write→consumer p50 {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, \
         p99.9 {:.0} µs, max {:.0} µs; decoder defects {}",
        duration.as_secs(),
        lat_us.len(),
        skipped,
        pct(&lat_us, 0.5),
        pct(&lat_us, 0.9),
        pct(&lat_us, 0.99),
        pct(&lat_us, 0.999),
        lat_us.last().copied().unwrap_or(f64::NAN),
        s.decoder.defects(),
    );
    server.abort();
}

async fn lossless(duration: Duration) {
    let sent = Arc::new(Mutex::new(Vec::new()));
    let server = start(sent.clone()).await;
    let h = server.handle();
    let config = ClientConfig {
        lossless_capacity: Some(4096),
        ..ClientConfig::default()
    };
    let mut client = Client::connect(&server.local_addr().to_string(), config);
    let mut rx = client.take_lossless().unwrap();
    let mut received = 0u64;
    let mut first_counter = None;
    let mut expected_seq: Option<u32> = None;
    let mut out_of_order = 0u64;
    let mut defects = Vec::new();
    let mut overflow = 0u64;
    let started = Instant::now();
    let end = started + duration;
    while Instant::now() < end {
        let Ok(Some(ev)) = tokio::time::timeout(Duration::from_secs(1), rx.recv()).await else {
            continue;
        };
        match ev {
            ClientEvent::Measurement(r) => {
                received += 1;
                first_counter.get_or_insert(r.measurement.data[0] as u64);
                if let Some(e) = expected_seq
                    && e != r.measurement.sequence
                {
                    out_of_order += 1;
                }
                expected_seq = Some(r.measurement.sequence.wrapping_add(1));
            }
            ClientEvent::Defect { defect, .. } => defects.push(defect),
            ClientEvent::Overflow { dropped } => overflow += dropped,
            _ => {}
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    // Stop the simulator, then drain what is in flight.
    server.abort();
    while let Ok(Some(ev)) = tokio::time::timeout(Duration::from_millis(500), rx.recv()).await {
        match ev {
            ClientEvent::Measurement(_) => received += 1,
            ClientEvent::Defect { defect, .. } => defects.push(defect),
            ClientEvent::Overflow { dropped } => overflow += dropped,
            _ => {}
        }
    }
    let sim = h.stats();
    let gaps: u64 = defects
        .iter()
        .map(|d| match d {
            Defect::SequenceGap { missing, .. } => u64::from(*missing),
            _ => 0,
        })
        .sum();
    let skipped_at_start = first_counter.unwrap_or(0);
    let stats = client.stats();
    println!(
        "lossless @1 kHz, {elapsed:.1} s: simulator sent {} measurements ({:.1} Hz), client \
         received {} (the first {} were sent before the connection), lost {} (sequence gaps {}, \
         queue overflow {}, out of order {}), decoder defects {}, lossless_dropped {}",
        sim.measurements,
        sim.measurements as f64 / elapsed,
        received,
        skipped_at_start,
        sim.measurements.saturating_sub(received),
        gaps,
        overflow,
        out_of_order,
        stats.decoder.defects(),
        stats.lossless_dropped,
    );
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is read from the arguments.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        latency(Duration::from_secs(secs("ODISI_BENCH_LATENCY_SECS", 10))).await;
        lossless(Duration::from_secs(secs("ODISI_BENCH_LOSSLESS_SECS", 60))).await;
    });
}
