//! Prints the on-disk size per strain frame of a synthetic recording (263 gauges at 1 kHz plus
//! the other streams at their usual rates): `cargo run -p recording --example size_probe [SECONDS]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn main() {
    let seconds: f64 = std::env::args().nth(1).map_or(20.0, |s| s.parse().unwrap());
    let level: u32 = std::env::args().nth(2).map_or(0, |s| s.parse().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("probe.mcap");
    let cfg = SynthConfig {
        duration_s: seconds,
        ..Default::default()
    };
    let mut w = RecordingWriter::create(
        &path,
        &RecordingInfo::default(),
        WriterOptions {
            zstd_level: level,
            ..Default::default()
        },
    )
    .unwrap();
    for m in SynthRig::new(cfg) {
        write_any(&mut w, &m).unwrap();
    }
    let s = w.finish().unwrap();
    let strain = s.per_topic.get("/odisi/strain").copied().unwrap_or(1);
    println!(
        "{} messages, {} strain frames, {} chunks, {} bytes, {:.1} bytes per strain frame",
        s.messages,
        strain,
        s.chunks,
        s.bytes,
        s.bytes as f64 / strain as f64
    );
}
