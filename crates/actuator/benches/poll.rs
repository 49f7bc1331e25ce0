//! State-poll round trip against the simulated XM430 over a pty at 57 600 baud, compared with
//! the rate the wire allows.
//!
//! The simulator paces each reply like a real bus: it writes the status packet
//! `(L_inst + L_status) × 10 / baud + Return Delay Time` after the instruction arrived. So the
//! wire-limited period of one poll is
//!
//! ```text
//! T_wire = (L_inst + L_status) × 10 bit / baud + RDT
//! 10-byte poll (126..135): L_inst = 14, L_status = 11 + 10 = 21
//!   → 35 × 10 / 57 600 s + 500 µs = 6.076 ms + 0.500 ms = 6.576 ms → 152.1 polls/s
//! 16-byte state (120..135): L_inst = 14, L_status = 27
//!   → 41 × 10 / 57 600 s + 500 µs = 7.118 ms + 0.500 ms = 7.618 ms → 131.3 polls/s
//! ```
//! (RDT = Return Delay Time(9) = 250 × 2 µs, the factory default.) A baseline in the same run
//! measures the same exchange with the simulator answering at once: the software and pty
//! overhead alone.
//!
//! `cargo bench -p actuator --bench poll`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use actuator::driver::{DriverConfig, Xm430};
use actuator::sim::{Pacing, ServeOptions, SimConfig, SimHandle, serve, wire_time};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use tokio_serial::SerialPort as _;

fn rig(rt: &tokio::runtime::Runtime, pacing: Pacing) -> (Xm430, tokio_serial::SerialStream) {
    rt.block_on(async {
        let (master, slave) = tokio_serial::SerialStream::pair().unwrap();
        let path = slave.name().unwrap();
        let sim = SimHandle::new(SimConfig::default());
        tokio::spawn(serve(
            master,
            sim,
            ServeOptions {
                pacing,
                capture: None,
            },
        ));
        // A generous latency margin: on a loaded machine a scheduling stall must not end the
        // bench (it only lengthens the wait for a reply that is late anyway).
        let cfg = DriverConfig {
            latency_margin: Duration::from_millis(200),
            ..DriverConfig::default()
        };
        let dxl = Xm430::open(&path, cfg).unwrap();
        dxl.ping().await.unwrap();
        (dxl, slave)
    })
}

fn poll(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let rdt = Duration::from_micros(500);
    let (fast, _slave_fast) = rig(&rt, Pacing::Immediate);
    let (dxl, _slave) = rig(&rt, Pacing::Wire);
    let mut g = c.benchmark_group("pty_57600");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("poll_10_bytes_unpaced_baseline", |b| {
        b.iter_custom(|iters| {
            rt.block_on(async {
                let t0 = Instant::now();
                for _ in 0..iters {
                    fast.poll().await.unwrap();
                }
                t0.elapsed()
            })
        });
    });
    for (name, status_len) in [("poll_10_bytes", 21usize), ("state_16_bytes", 27)] {
        let t_wire = wire_time(14 + status_len, 57_600) + rdt;
        let mut measured = Duration::ZERO;
        let mut n = 0u64;
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                rt.block_on(async {
                    let t0 = Instant::now();
                    for _ in 0..iters {
                        if status_len == 21 {
                            dxl.poll().await.unwrap();
                        } else {
                            dxl.state().await.unwrap();
                        }
                    }
                    let e = t0.elapsed();
                    measured += e;
                    n += iters;
                    e
                })
            });
        });
        #[allow(clippy::cast_precision_loss)]
        let mean = measured.as_secs_f64() / n.max(1) as f64;
        eprintln!(
            "{name}: wire-limited period {:.3} ms ({:.1}/s); measured mean {:.3} ms ({:.1}/s); {:.1}% of the wire rate",
            t_wire.as_secs_f64() * 1e3,
            1.0 / t_wire.as_secs_f64(),
            mean * 1e3,
            1.0 / mean,
            100.0 * t_wire.as_secs_f64() / mean
        );
    }
    g.finish();
}

criterion_group!(benches, poll);
criterion_main!(benches);
