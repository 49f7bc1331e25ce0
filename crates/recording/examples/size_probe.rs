//! Prints the on-disk size per strain frame of a synthetic recording (263 gauges at 1 kHz plus
//! the other streams at their usual rates):
//! `cargo run -p recording --example size_probe [SECONDS [ZSTD_LEVEL [NOISE_UE [DECIMALS|full]]]]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn main() {
    let seconds: f64 = std::env::args().nth(1).map_or(20.0, |s| s.parse().unwrap());
    let level: u32 = std::env::args()
        .nth(2)
        .map_or(WriterOptions::default().zstd_level, |s| s.parse().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("probe.mcap");
    let noise: f64 = std::env::args().nth(3).map_or(3.0, |s| s.parse().unwrap());
    let decimals = match std::env::args().nth(4).as_deref() {
        None => Some(1),
        Some("full") => None,
        Some(d) => Some(d.parse().unwrap()),
    };
    let cfg = SynthConfig {
        duration_s: seconds,
        noise_ue: noise,
        strain_decimals: decimals,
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
