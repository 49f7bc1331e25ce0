#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Dataset builder speed against real time: a recording of 263-gauge strain at 1 kHz plus the
//! other streams into 20 Hz samples. The target is 200x real time (an hour in 18 s).
//!
//! `cargo bench -p recording --bench dataset`
//!
//! Throughput is in strain frames (1000 per second of recording): `N` Kelem/s is `N` times real
//! time. Baseline in the same run: reading every message of the file without decoding any.

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

const SECONDS: f64 = 60.0;

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hour-slice.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingInfo::default(), WriterOptions::default())
        .unwrap();
    let mut frames = 0u64;
    for m in SynthRig::new(SynthConfig {
        duration_s: SECONDS,
        cycle_s: 8.0,
        ..Default::default()
    }) {
        frames += u64::from(matches!(m, AnyMessage::Strain(_)));
        write_any(&mut w, &m).unwrap();
    }
    let s = w.finish().unwrap();
    eprintln!(
        "recording: {SECONDS} s, {frames} strain frames, {} bytes",
        s.bytes
    );

    let mut g = c.benchmark_group("dataset");
    g.throughput(Throughput::Elements(frames));
    g.sample_size(10);
    let read_only = || {
        let mut r = RecordingReader::open(&path).unwrap();
        let mut n = 0u64;
        r.for_each_message(|m| {
            n += m.data.len() as u64;
            Ok(())
        })
        .unwrap();
        n
    };
    g.bench_function("read_every_message_only_cpu_time", |b| {
        b.iter_custom(|iters| common::cpu_time(iters, read_only))
    });
    g.bench_function("read_every_message_only", |b| b.iter(read_only));
    let build = || {
        let ds = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
            .unwrap()
            .into_result()
            .unwrap();
        assert!(ds.len() as f64 > SECONDS * 19.0);
        ds.len()
    };
    g.bench_function("build_20hz_dataset_cpu_time", |b| {
        b.iter_custom(|iters| common::cpu_time(iters, build))
    });
    g.bench_function("build_20hz_dataset", |b| {
        b.iter(|| {
            let ds = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
                .unwrap()
                .into_result()
                .unwrap();
            assert!(ds.len() as f64 > SECONDS * 19.0);
            ds.len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
