#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Writer cost at the rig's full rate: 263-gauge strain frames at 1 kHz plus actuator (100 Hz),
//! force (50 Hz), markers (100 Hz, 15 markers), truth (100 Hz), estimates (20 Hz), metadata and
//! protocol events, into a real file with 1 s chunks (zstd, on the calling thread).
//!
//! `cargo bench -p recording --bench writer`
//!
//! Throughput is in strain frames; the time for one iteration (1 s of rig data) divided by 1 s
//! is the fraction of one core the writer needs (`..._cpu_time` counts the thread's CPU time
//! only, which is what that fraction means on a busy machine). Bytes per strain frame are printed.

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn messages(seconds: f64) -> Vec<AnyMessage> {
    SynthRig::new(SynthConfig {
        duration_s: seconds,
        ..Default::default()
    })
    .collect()
}

fn write_all(path: &std::path::Path, msgs: &[AnyMessage]) -> WriteSummary {
    let mut w =
        RecordingWriter::create(path, &RecordingInfo::default(), WriterOptions::default()).unwrap();
    for m in msgs {
        write_any(&mut w, m).unwrap();
    }
    w.finish().unwrap()
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.mcap");

    // Size: 30 s of data.
    let long = messages(30.0);
    let s = write_all(&path, &long);
    let strain = s.per_topic.get("/odisi/strain").copied().unwrap_or(1);
    eprintln!(
        "size: {} bytes for {} strain frames ({} messages, {} chunks): {:.1} bytes per strain frame",
        s.bytes,
        strain,
        s.messages,
        s.chunks,
        s.bytes as f64 / strain as f64
    );

    let one_second = messages(1.0);
    let frames = one_second
        .iter()
        .filter(|m| matches!(m, AnyMessage::Strain(_)))
        .count() as u64;
    let mut g = c.benchmark_group("writer");
    g.throughput(Throughput::Elements(frames));
    g.sample_size(20);
    g.bench_function("one_second_of_rig_data", |b| {
        b.iter(|| write_all(&path, &one_second))
    });
    // The same, timed by the thread's CPU time rather than the wall clock: the fraction of one
    // core the writer needs, even while the machine is busy with other work.
    g.bench_function("one_second_of_rig_data_cpu_time", |b| {
        b.iter_custom(|iters| common::cpu_time(iters, || write_all(&path, &one_second)))
    });
    // Baseline in the same run: CDR encoding alone (no MCAP, no compression, no file).
    g.bench_function("cdr_encode_only", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for m in &one_second {
                n += m.to_cdr().len();
            }
            n
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
