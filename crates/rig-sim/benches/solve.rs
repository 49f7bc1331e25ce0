//! Speed of the quasi-static solver and of batch-mode protocol runs.
//!
//! `cargo bench -p rig-sim --bench solve`
//!
//! - `contact_warm/1khz`: one warm-started solve with contact per 1 ms of motion at 0.8 mm/s
//!   (the virtual rig streaming strain at 1 kHz). Target: median <= 100 µs.
//! - `contact_warm/20hz`: the same at the batch frame rate (0.04 mm per solve).
//! - `free_warm/20hz`: free bending, the baseline cost of one solve without contact.
//! - `batch/repetition`: one full protocol repetition as `clf-rig record` runs it (the
//!   `experiment::Runner` in simulated time: 2 s settle, approach at 0.5 mm/s to 0.10 N, stop,
//!   return; mechanics every 20 ms, gauge at 400 Hz, servo at 50 Hz, frames at 20 Hz) with every
//!   nuisance on. Target: <= 0.5 s.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rig_sim::{BatchOptions, Rig, RigParams, TestId, run_repetition};

fn rig_in_contact(test: &str) -> (Rig, f64) {
    let mut rig = Rig::new(RigParams::default(), 1).unwrap();
    rig.set_test(Some(test.parse().unwrap())).unwrap();
    rig.start_run(1).unwrap();
    let mut travel = 0.0;
    while rig.truth().axial_force_n < 0.03 {
        travel += 0.04;
        rig.step(0.05, travel).unwrap();
    }
    (rig, travel)
}

fn bench_solve(c: &mut Criterion) {
    let mut g = c.benchmark_group("contact_warm");
    g.throughput(Throughput::Elements(1));
    for (name, dl, dt) in [("1khz", 0.0008, 0.001), ("20hz", 0.04, 0.05)] {
        let (mut rig, start) = rig_in_contact("cv6");
        let mut travel = start;
        let mut dir = 1.0;
        g.bench_function(name, |b| {
            b.iter(|| {
                // Oscillate within the contact range so every solve stays in contact.
                if travel > start + 1.0 {
                    dir = -1.0;
                } else if travel < start {
                    dir = 1.0;
                }
                travel += dir * dl;
                let eq = rig.step(dt, travel).unwrap();
                assert!(eq.contact.is_some());
            });
        });
    }
    g.finish();
    let mut g = c.benchmark_group("free_warm");
    g.throughput(Throughput::Elements(1));
    let mut rig = Rig::new(RigParams::default(), 1).unwrap();
    let mut travel = 1.0;
    let mut dir = 1.0;
    g.bench_function("20hz", |b| {
        b.iter(|| {
            if travel > 4.0 {
                dir = -1.0;
            } else if travel < 1.0 {
                dir = 1.0;
            }
            travel += dir * 0.04;
            rig.step(0.05, travel).unwrap();
        });
    });
    g.finish();
    let mut g = c.benchmark_group("batch");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    let mut rig = Rig::new(RigParams::default(), 1).unwrap();
    let test: TestId = "cv6".parse().unwrap();
    let mut rep = 0;
    g.bench_function("repetition", |b| {
        b.iter(|| {
            rep = rep % 3 + 1;
            run_repetition(&mut rig, test, rep, BatchOptions::default())
                .unwrap()
                .len()
        });
    });
    g.finish();
}

criterion_group!(benches, bench_solve);
criterion_main!(benches);
