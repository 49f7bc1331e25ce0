//! `clf-rig replay` throughput on the recorded fixture (`tests/fixtures/recordings/cv3.mcap`,
//! 1520 strain frames at 100 Hz, 426 gauge-contact frames) with the clf-infer test bundle:
//! the whole command minus printing, bundle load and file read included (what a user waits
//! for). Target: ≥ 5000 frames/s on one core
//! (`taskset -c 0 cargo bench -p clf-rig --bench replay`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use clf_rig::cli::{Labels, ReplayArgs};
use clf_rig::commands::replay::replay;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let args = |labels| ReplayArgs {
        file: root.join("tests/fixtures/recordings/cv3.mcap"),
        model: root.join("crates/clf-infer/tests/fixtures/bundle"),
        json: true,
        labels,
        location: None,
        max_frames: None,
        channel: None,
        contact_threshold: 0.01,
        max_label_age_ms: 250.0,
        live: Default::default(),
        speed: None,
    };
    let frames = replay(&args(Labels::Gauge)).unwrap().metrics.frames;
    let mut g = c.benchmark_group("replay");
    g.throughput(Throughput::Elements(frames));
    g.sample_size(20);
    g.bench_function("cv3_gauge_labels", |b| {
        let a = args(Labels::Gauge);
        b.iter(|| replay(&a).unwrap().metrics.frames);
    });
    g.bench_function("cv3_truth_labels", |b| {
        let a = args(Labels::Truth);
        b.iter(|| replay(&a).unwrap().metrics.frames);
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
