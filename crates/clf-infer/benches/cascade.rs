//! Criterion benches of the cascade: one frame (contact and free), its parts, and replay rate.
//!
//! `cargo bench -p clf-infer --bench cascade`
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::hint::black_box;

use clf_infer::{CascadeConfig, MotorInput, RegressorPolicy};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn one_frame(c: &mut Criterion) {
    let (mut cascade, golden) = common::load(CascadeConfig::default());
    let (frame, motor) = common::contact_frame(&golden);
    let free = golden.cases.iter().find(|c| !c.expected.contact).unwrap();
    let (free_frame, free_motor) = (free.frame(), free.motor_mm);
    assert!(
        cascade
            .estimate(&frame, MotorInput::Measured(motor))
            .unwrap()
            .contact
    );

    let mut g = c.benchmark_group("cascade");
    g.throughput(Throughput::Elements(1));
    g.bench_function("contact_frame", |b| {
        b.iter(|| {
            cascade
                .estimate(black_box(&frame), MotorInput::Measured(motor))
                .unwrap()
        })
    });
    g.bench_function("free_frame", |b| {
        b.iter(|| {
            cascade
                .estimate(black_box(&free_frame), MotorInput::Measured(free_motor))
                .unwrap()
        })
    });
    g.finish();

    // The parts, to see where the time goes.
    let bundle = clf_infer::Bundle::load(common::bundle_dir()).unwrap();
    let pre = bundle.manifest.preprocessing.clone();
    let trees = bundle.classifier;
    let mut cnn = bundle.regressor;
    let p = pre.run(&frame).unwrap();
    let m = pre.motor_input(motor);
    let mut g = c.benchmark_group("parts");
    g.throughput(Throughput::Elements(1));
    let mut scratch = clf_infer::Preprocessed::default();
    g.bench_function("preprocess", |b| {
        b.iter(|| pre.run_into(black_box(&frame), true, &mut scratch).unwrap())
    });
    g.bench_function("trees", |b| {
        b.iter(|| trees.predict_proba(black_box(&p.features)).unwrap())
    });
    let mut tau = vec![0.0f32; 64];
    g.bench_function("cnn_film", |b| {
        b.iter(|| cnn.run_into(black_box(&p.cnn_strain), m, &mut tau).unwrap())
    });
    g.finish();
}

fn replay(c: &mut Criterion) {
    let n = 1000;
    for (name, policy) in [
        ("replay_contact_or_label", RegressorPolicy::OnContact),
        ("replay_always_regress", RegressorPolicy::Always),
    ] {
        let (mut cascade, golden) = common::load(CascadeConfig {
            regressor: policy,
            ..CascadeConfig::default()
        });
        let frames = common::replay_frames(&golden, n);
        let mut g = c.benchmark_group("replay");
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(20);
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut contacts = 0usize;
                for (f, m, truth) in &frames {
                    let e = cascade
                        .estimate_with(black_box(f), MotorInput::Measured(*m), truth.contact)
                        .unwrap();
                    contacts += usize::from(e.contact);
                }
                contacts
            })
        });
        g.finish();
    }
}

criterion_group!(benches, one_frame, replay);
criterion_main!(benches);
