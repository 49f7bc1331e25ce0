//! Decode speed: framing + CRC + JSON of one measurement message (263 and 10,000 gauges),
//! against Python's `json.loads` on the same bytes measured in the same run.
//!
//! `cargo bench -p odisi --bench decode`. The Python interpreter is `$ODISI_BENCH_PYTHON`,
//! else `/work/.venv-dev/bin/python` if present, else `python3`; set
//! `ODISI_BENCH_PYTHON=none` to skip the baseline.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group};
use odisi::{
    CrcMode, Decoder, DeviceTime, Event, Measurement, Message, StrainSource, encode_frame,
    sim::{Profile, ProfileSource, SensorLayout},
};

/// A measurement frame with realistic number formatting: strain from a travelling wave
/// plus a fraction (so every value has 5-8 significant digits), quality in 0.3..1.
fn frame(gauges: usize) -> Vec<u8> {
    let mut src = ProfileSource::new(
        SensorLayout::uniform(1, gauges, 0.65),
        Profile::Sine {
            amplitude: 1234.5,
            frequency_hz: 0.37,
            wavelength_mm: 41.0,
            offset: -17.25,
        },
    );
    let (mut data, mut quality) = (Vec::new(), Vec::new());
    src.sample(1, 1_700_000_000_123_456_789, &mut data, &mut quality);
    for (k, q) in quality.iter_mut().enumerate() {
        *q = 0.3 + 0.69 * (((k * 7919) % 1000) as f32 / 1000.0);
    }
    if let Some(v) = data.get_mut(5) {
        *v = f32::NAN;
    }
    let m = Measurement {
        channel: 1,
        sequence: 123_456,
        device_time: DeviceTime {
            year: 2026,
            month: 12,
            day: 13,
            hours: 8,
            minutes: 30,
            seconds: 1,
            milliseconds: 250,
            time_zone: "UTC-0".into(),
        },
        serial: "SIM0001".into(),
        product: "ODiSI 6000".into(),
        version: 2,
        data,
        quality,
    };
    let mut out = Vec::new();
    encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
    out
}

fn decode_once(dec: &mut Decoder, bytes: &[u8]) -> usize {
    dec.push(bytes, 0);
    let mut n = 0;
    while let Some(ev) = dec.poll_event() {
        if let Event::Message(f) = ev {
            if let Message::Measurement(m) = f.message {
                n += m.data.len();
            }
        } else {
            panic!("unexpected defect {ev:?}");
        }
    }
    n
}

fn bench_decode(c: &mut Criterion) {
    let mut g = c.benchmark_group("decode_measurement");
    for gauges in [263usize, 10_000] {
        let bytes = frame(gauges);
        let mut dec = Decoder::default();
        assert_eq!(decode_once(&mut dec, &bytes), gauges);
        // Every push decodes one frame; the decoder's sequence tracking sees repeats, so
        // track globally off: use a fresh decoder per iteration batch instead.
        g.throughput(Throughput::Elements(1));
        g.bench_function(format!("{gauges}_gauges_frames"), |b| {
            b.iter_batched_ref(
                Decoder::default,
                |dec| decode_once(dec, black_box(&bytes)),
                criterion::BatchSize::SmallInput,
            )
        });
        g.throughput(Throughput::Bytes(bytes.len() as u64));
        g.bench_function(format!("{gauges}_gauges_bytes"), |b| {
            b.iter_batched_ref(
                Decoder::default,
                |dec| decode_once(dec, black_box(&bytes)),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

fn python_baseline() {
    let python = std::env::var("ODISI_BENCH_PYTHON").unwrap_or_else(|_| {
        if std::path::Path::new("/work/.venv-dev/bin/python").exists() {
            "/work/.venv-dev/bin/python".into()
        } else {
            "python3".into()
        }
    });
    if python == "none" {
        return;
    }
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/odisi-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let mut files = Vec::new();
    for gauges in [263usize, 10_000] {
        let p = dir.join(format!("measurement_{gauges}.omsp"));
        let bytes = frame(gauges);
        std::fs::write(&p, &bytes).unwrap();
        println!(
            "frame {gauges} gauges: {} bytes -> {}",
            bytes.len(),
            p.display()
        );
        files.push(p);
    }
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/json_loads_baseline.py");
    match Command::new(&python).arg(&script).args(&files).output() {
        Ok(out) if out.status.success() => {
            println!("Python json.loads baseline ({python}):");
            print!("{}", String::from_utf8_lossy(&out.stdout));
        }
        Ok(out) => println!(
            "Python baseline failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => println!("Python baseline not run ({python}): {e}"),
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1));
    targets = bench_decode
}

fn main() {
    benches();
    python_baseline();
    Criterion::default().configure_from_args().final_summary();
}
