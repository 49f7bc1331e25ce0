//! Records synthetic rig streams in real time (263 gauges at 1 kHz and every other topic, host
//! time = the wall clock) until it is killed. Used by the kill -9 test (`tests/crash.rs`); also
//! handy to try `clf-rig recover` by hand:
//!
//! `cargo run -p recording --example record_until_killed -- OUT.mcap` then `kill -9` it.
//!
//! Every 100 strain frames it prints the log time (ns) of the frame just written to stdout, so
//! whoever kills it knows what had been written last.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: record_until_killed OUT.mcap");
    let start = now_ns();
    let cfg = SynthConfig {
        start_ns: start,
        duration_s: 3600.0,
        ..Default::default()
    };
    let info = RecordingInfo {
        virtual_rig: true,
        test_id: "cv1".into(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        ..Default::default()
    };
    let mut w = RecordingWriter::create(&path, &info, WriterOptions::default()).unwrap();
    let mut out = std::io::stdout().lock();
    let mut strain = 0u64;
    for m in SynthRig::new(cfg) {
        let t = m.log_time_ns();
        let now = now_ns();
        if t > now {
            std::thread::sleep(Duration::from_nanos(t - now));
        }
        write_any(&mut w, &m).unwrap();
        w.poll(now_ns()).unwrap();
        if matches!(m, AnyMessage::Strain(_)) {
            strain += 1;
            if strain.is_multiple_of(100) {
                writeln!(out, "{t}").unwrap();
                out.flush().unwrap();
            }
        }
    }
    w.finish().unwrap();
}
