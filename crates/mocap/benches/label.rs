//! Labelling throughput: frames per second for one frame at a time, and for a run against a
//! static setup.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::*;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mocap::{
    LabelConfig, ProbeCalibration, estimate_static_setup, label_frame, label_frame_static,
};

fn bench(c: &mut Criterion) {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let (frames, _) = dataset(&config, &cal, 11, 1, 1, &[]);
    let mut g = c.benchmark_group("label");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function("label_frame", |b| {
        b.iter(|| {
            for f in &frames {
                black_box(label_frame(black_box(f), &config, &cal).unwrap());
            }
        })
    });
    let (occluded, _) = dataset(&config, &cal, 11, 1, 1, &[4]);
    g.bench_function("label_frame_one_occluded", |b| {
        b.iter(|| {
            for f in &occluded {
                black_box(label_frame(black_box(f), &config, &cal).unwrap());
            }
        })
    });
    let setup = estimate_static_setup(&frames[..11], &config, &cal, 0.5).unwrap();
    g.bench_function("label_frame_static", |b| {
        b.iter(|| {
            for f in &frames {
                black_box(label_frame_static(black_box(f), &config, &setup).unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
