//! Achieved `?C` poll rate of the driver against the simulated DFG55 over a pty at 115 200 baud,
//! as a fraction of what the wire allows.
//!
//! ```text
//! cargo bench -p gauge --bench poll_rate            # GAUGE_BENCH_SECS=3 by default
//! ```
//!
//! A pty has no baud rate of its own, so the simulator imitates the line: each reply is released
//! when the command (`?C\r`, 3 bytes) and the reply would have crossed a 115 200 baud 8N1 line
//! (10 bits per byte), after any earlier reply. The wire limit for one outstanding request is
//!
//! ```text
//! polls/s = baud / (10 × (command bytes + reply bytes))
//! ```
//!
//! With units, the reply to a 10 N gauge reading 1.234 N is `1.234 N\r\n` (9 bytes):
//! 115 200 / (10 × 12) = 960 polls/s. Numeric-only, `1.234\r\n` (7 bytes): 1 152 polls/s.
//! The simulator runs on a thread of its own with blocking I/O (as a real gauge is a device of
//! its own), and once as a task on the driver's runtime for comparison. A last run without the
//! line model shows the driver's own ceiling on the pty. The driver's turnaround (reply arrival
//! to next request) is printed beside each, with the share of the wire it alone would allow.
//!
//! # Where the time goes
//! A poll is: the driver writes `?C\r` → the pty's flip-buffer worker (a kernel thread) moves
//! it → the simulator wakes and stamps the arrival → it sleeps until arrival + 1 042 µs (with
//! units; 868 µs numeric-only) and spins the last 150 µs → it writes the reply → the kernel
//! worker again → the driver's runtime wakes, parses, and writes the next `?C`. The simulator
//! is never early (see `tests/line_model.rs` and `tests/pty.rs`), so everything above the wire
//! time is scheduling: two kernel-worker hops and two thread wake-ups per poll, each 5–30 µs
//! on an idle core and up to a CPU-bound neighbour's time slice (several ms) when the cores
//! are busy. Measured per poll on the 2-core development VM with other jobs running
//! (load 3–5): request → simulator read median 6–50 µs; reply due → written median 0.3 µs
//! (mean 2–20 µs since the serving thread asks for a 0.1 ms scheduler slice; before, mean
//! 15–80 µs with a p99 up to 3 ms); written → driver read median 20–60 µs; driver turnaround
//! 3–5 µs (readings are published after the next request is written; before, 11–20 µs). On a
//! loaded machine the achieved rate moves by ±5 % from run to run.
//!
//! # Figures (2-core VM, `cargo bench -p gauge --bench poll_rate`, 3 s per configuration)
//! Achieved (mean) rate as a share of the wire limit; median period in brackets.
//!
//! The simulator on its own thread releases a reply as a line does, byte by byte in effect: the
//! text when its last byte would have arrived, the terminator (which completes the line) when
//! its own last byte would have. The driver then wakes up for the text while the terminator is
//! still on the imitated line, and the second hand-off finds it awake; with the whole reply in
//! one write, every poll paid one wake-up of an idle virtual CPU (about 100 µs). The async-task
//! simulator writes in one piece (a second timed wait on the runtime cost more than it saved).
//!
//! ```text
//!                                  wire limit  quiet machine (load 0.9-1.2), four runs
//! with unit, simulator thread        960/s     92.2 91.9 90.8 90.8   (92.9 92.4 91.9 91.8)
//! numeric only, simulator thread   1 152/s     90.7 90.4 89.9 90.1   (91.5 91.4 91.1 91.2)
//! with unit, simulator async task    960/s     91.5                  (92.7)
//! ```
//!
//! Before that change, on the same machine: with unit 87–90 %, numeric only 85–89 %, and with two
//! model trainings on both cores 84–91 % (the mean is then lowered by the 1–2 % of polls that
//! wait out a neighbour's time slice, RTT p99 2–3 ms). What is left above the wire time is the
//! pty's two kernel-worker hops and thread wake-ups per poll (RTT median about 1 120 µs against
//! 1 042 µs of wire time with units); the simulator's replies leave within 1 µs of due (median)
//! and the driver needs 3–5 µs from a reply to the next request.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use gauge::sim::{ConstantForce, Pty, SimConfig, Simulator, WireModel};
use gauge::{DriverConfig, Gauge, SystemClock, open_serial};

const BAUD: u32 = 115_200;

struct Run {
    name: &'static str,
    polls_per_s: f64,
    reply_bytes: usize,
    wire_limit: f64,
    median_latency_us: f64,
    mean_latency_us: f64,
    p99_latency_us: f64,
    turnaround_us: f64,
    median_rate: f64,
    timeouts: u64,
    defects: u64,
}

async fn run(name: &'static str, with_unit: bool, wire: bool, blocking: bool, secs: f64) -> Run {
    let sim = Simulator::new(
        SimConfig {
            noise_sigma_n: 0.0,
            with_unit,
            wire: wire.then_some(WireModel { baud: BAUD }),
            precise_timing: wire,
            ..SimConfig::default()
        },
        ConstantForce(1.234),
        Arc::new(SystemClock),
    );
    let handle = sim.handle();
    let pty = Pty::open().unwrap();
    let path = pty.path.clone();
    let serving = if blocking {
        // The simulator on a thread of its own, as a real gauge is a device of its own.
        let (master, _, guard) = pty.into_blocking();
        std::thread::spawn(move || {
            let _guard = guard;
            let _ = sim.serve_blocking(master);
        });
        None
    } else {
        let (master, _, guard) = pty.into_parts().unwrap();
        Some(tokio::spawn(async move {
            let _guard = guard;
            sim.serve(master).await
        }))
    };
    let port = open_serial(&path, BAUD).unwrap();
    let config = DriverConfig {
        zero_on_connect: false,
        health_max_age: Some(Duration::from_secs(1)),
        readings_capacity: 1 << 20,
        ..DriverConfig::default()
    };
    let g = Gauge::connect(port, config, Arc::new(SystemClock))
        .await
        .unwrap();
    let reply_bytes = g.info().first_reading.as_ref().unwrap().raw.len() + 2;
    let mut h = g.spawn();
    // Warm up, then count readings over the measuring window.
    tokio::time::sleep(Duration::from_millis(200)).await;
    while h.readings.try_recv().is_ok() {}
    let start = Instant::now();
    let mut latencies = Vec::new();
    let mut turnaround = Vec::new();
    let mut periods = Vec::new();
    let mut prev: Option<u64> = None;
    while start.elapsed().as_secs_f64() < secs {
        if let Some(r) = h.readings.recv().await {
            latencies.push(r.latency_ns());
            if let Some(p) = prev {
                // From a reply's arrival to the next request: the driver's own share of a poll.
                turnaround.push(r.request_time_ns.saturating_sub(p));
                periods.push(r.host_time_ns.saturating_sub(p));
            }
            prev = Some(r.host_time_ns);
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let health = h.stop().await.unwrap();
    handle.shutdown();
    if let Some(s) = serving {
        s.abort();
    }
    latencies.sort_unstable();
    let median = latencies.get(latencies.len() / 2).copied().unwrap_or(0);
    let p99 = latencies
        .get(latencies.len() * 99 / 100)
        .copied()
        .unwrap_or(0);
    let mean = latencies.iter().sum::<u64>() as f64 / latencies.len().max(1) as f64;
    let mean_turn = turnaround.iter().sum::<u64>() as f64 / turnaround.len().max(1) as f64;
    periods.sort_unstable();
    let median_period = periods.get(periods.len() / 2).copied().unwrap_or(1).max(1);
    let bits = 10.0 * (3 + reply_bytes) as f64;
    Run {
        name,
        polls_per_s: latencies.len() as f64 / elapsed,
        reply_bytes,
        wire_limit: f64::from(BAUD) / bits,
        median_latency_us: median as f64 / 1e3,
        mean_latency_us: mean / 1e3,
        p99_latency_us: p99 as f64 / 1e3,
        turnaround_us: mean_turn / 1e3,
        median_rate: 1e9 / median_period as f64,
        timeouts: health.timeouts,
        defects: health.stale + health.parse_errors + health.frame_errors,
    }
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is accepted.
    let secs: f64 = std::env::var("GAUGE_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let load_before = std::fs::read_to_string("/proc/loadavg").ok();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let runs = rt.block_on(async {
        vec![
            run("with unit, line model, sim thread", true, true, true, secs).await,
            run(
                "numeric only, line model, sim thread",
                false,
                true,
                true,
                secs,
            )
            .await,
            run(
                "with unit, line model, sim async task",
                true,
                true,
                false,
                secs,
            )
            .await,
            run(
                "with unit, no line model (pty speed)",
                true,
                false,
                false,
                secs,
            )
            .await,
        ]
    });
    println!(
        "gauge poll_rate: ?C round trips against the simulated DFG55 over a pty, {secs} s each"
    );
    // Other work on the machine shows in the tails: say what it was beside the figures.
    if let Some(load) = &load_before {
        println!("  load average before the runs: {}", load.trim());
    }
    println!(
        "  wire limit = {BAUD} baud / (10 bits × (3 command bytes + reply bytes)), one request outstanding"
    );
    println!(
        "  achieved = polls counted / elapsed; median = 1 / median poll period (robust to preemption on a loaded machine)"
    );
    for r in &runs {
        println!(
            "  {:<40} {:>8.1} polls/s  reply {} B  wire limit {:>7.1}/s  achieved {:>6.1}%  median {:>6.1}%  RTT median {:>7.1} µs, mean {:>7.1} µs, p99 {:>7.1} µs; driver turnaround mean {:>5.1} µs (alone it would allow {:>5.1}% of the wire)  timeouts {}  defects {}",
            r.name,
            r.polls_per_s,
            r.reply_bytes,
            r.wire_limit,
            100.0 * r.polls_per_s / r.wire_limit,
            100.0 * r.median_rate / r.wire_limit,
            r.median_latency_us,
            r.mean_latency_us,
            r.p99_latency_us,
            r.turnaround_us,
            100.0 * (1e6 / r.wire_limit) / (1e6 / r.wire_limit + r.turnaround_us),
            r.timeouts,
            r.defects,
        );
    }
}
