//! Decode speed: framing + CRC + JSON of one measurement message (263 and 10,000 gauges),
//! against Python's `json.loads` on the same bytes measured in the same run.
//!
//! `cargo bench -p odisi --bench decode`. Each case is measured twice: wall time, and the
//! thread's CPU time (what the decode costs when the machine is shared); the Python script
//! reports both too. The Python interpreter is `$ODISI_BENCH_PYTHON`,
//! else `~/.cache/clf-rig/venv/bin/python` (built by `make venv`) if present, else `python3`; set
//! `ODISI_BENCH_PYTHON=none` to skip the baseline.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use criterion::measurement::{Measurement as CriterionMeasurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput};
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

/// CPU time of the calling thread (`CLOCK_THREAD_CPUTIME_ID`): on a machine shared by
/// several builds, wall time includes the time the thread waited for a core; CPU time does not.
struct ThreadCpuTime {
    wall: WallTime,
}

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is supported on
    // Linux, and the return value is checked.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl CriterionMeasurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = Duration;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> Duration {
        Duration::from_nanos(thread_cpu_ns().saturating_sub(start))
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        self.wall.formatter()
    }
}

fn bench_decode<M: CriterionMeasurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("decode_measurement_{clock}"));
    for gauges in [263usize, 10_000] {
        let bytes = frame(gauges);
        let mut dec = Decoder::default();
        assert_eq!(decode_once(&mut dec, &bytes), gauges);
        // A fresh decoder per iteration (built outside the timing), so that repeating the
        // same frame is not reported as a sequence defect.
        g.throughput(Throughput::Elements(1));
        g.bench_function(format!("{gauges}_gauges"), |b| {
            b.iter_batched_ref(
                Decoder::default,
                |dec| decode_once(dec, black_box(&bytes)),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    g.finish();
    // Where the time goes: the checksum alone and the JSON fast path alone, on the same bytes.
    let mut g = c.benchmark_group(format!("decode_parts_{clock}"));
    for gauges in [263usize, 10_000] {
        let bytes = frame(gauges);
        // `{..}` + `\r\n` + 4 hex + NUL
        let json = &bytes[..bytes.len() - 7];
        assert!(odisi::__fast_measurement_accepts(json));
        g.throughput(Throughput::Bytes(json.len() as u64));
        g.bench_function(format!("crc_{gauges}_gauges"), |b| {
            b.iter(|| CrcMode::ArcWithCrlf.compute(black_box(json)))
        });
        // The same CRC by the catalogue's slice-by-16 table (the previous implementation).
        let table = crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_ARC);
        assert_eq!(
            CrcMode::ArcWithCrlf.compute(json),
            Some({
                let mut d = table.digest();
                d.update(json);
                d.update(b"\r\n");
                d.finalize()
            })
        );
        g.bench_function(format!("crc_table16_{gauges}_gauges"), |b| {
            b.iter(|| {
                let mut d = table.digest();
                d.update(black_box(json));
                d.update(b"\r\n");
                d.finalize()
            })
        });
        g.bench_function(format!("json_fast_path_{gauges}_gauges"), |b| {
            b.iter(|| odisi::__fast_measurement_accepts(black_box(json)))
        });
        // The same fast path reading its number arrays element by element (the previous
        // path, before the separators were found a block at a time).
        assert!(odisi::__fast_measurement_accepts_element_by_element(json));
        g.bench_function(
            format!("json_fast_path_element_by_element_{gauges}_gauges"),
            |b| b.iter(|| odisi::__fast_measurement_accepts_element_by_element(black_box(json))),
        );
    }
    g.finish();
}

fn python_baseline() {
    let python = std::env::var("ODISI_BENCH_PYTHON").unwrap_or_else(|_| {
        // The environment `make venv` builds (the Makefile's default VENV), else python3.
        let venv = std::env::var("HOME")
            .map(|h| format!("{h}/.cache/clf-rig/venv/bin/python"))
            .unwrap_or_default();
        if !venv.is_empty() && std::path::Path::new(&venv).exists() {
            venv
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

fn main() {
    let mut wall = Criterion::default()
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .configure_from_args();
    bench_decode(&mut wall, "wall");
    let mut cpu = Criterion::default()
        .with_measurement(ThreadCpuTime { wall: WallTime })
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .configure_from_args();
    bench_decode(&mut cpu, "thread_cpu");
    python_baseline();
    wall.final_summary();
}
