//! The whole live path in one process, on one thread: OMSP bytes of one 263-gauge measurement
//! in → framing, CRC and JSON (`odisi::Decoder`) → preprocessing → GB classifier → CNN–FiLM
//! (`clf_infer::Cascade`, `models/paper`) → the estimate line `clf-rig infer` prints (JSON),
//! beside the paper-style Python path on the same bytes and the same bundle in the same run
//! (`headline_baseline.py`: `json.loads` + numpy + scikit-learn + PyTorch eager, and with
//! onnxruntime). The bundle is the paper's so that both sides run the same network (the Python
//! path has the CNN–FiLM only); `models/default`'s LocalNet takes about the same time in Rust
//! (`cargo bench -p clf-infer --bench latency_distribution`).
//!
//! `cargo bench -p clf-rig-benches --bench headline` (or `make bench`, which runs every bench
//! and writes one table). The frame is the bundle's first golden contact case without NaN,
//! sent as the interrogator sends it (CRC-16/ARC over JSON + CRLF); each iteration decodes a
//! new message (consecutive sequence numbers, so no defect is reported). Samples during which
//! the thread was descheduled (Linux schedstat) are reported apart, as in
//! `crates/clf-infer/benches/latency_distribution.rs`. The last line is one JSON object with
//! the figures, for `scripts/bench_table.py`.
//!
//! Python: `$CLF_PYTHON`, else `~/.cache/clf-rig/venv/bin/python` (`make venv`), else
//! `python3`; `CLF_SKIP_PYTHON=1` skips it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use clf_infer::metrics::LatencySummary;
use clf_infer::{Cascade, CascadeConfig, EstimateLine, Golden, MotorInput};
use odisi::{CrcMode, Decoder, DeviceTime, Event, Measurement, Message, encode_frame};

const ITERATIONS: usize = 10_000;
const WARMUP: usize = 1_000;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// This thread's context switches (`/proc/thread-self/schedstat`), read outside the timing.
struct Schedstat(Option<std::fs::File>);

impl Schedstat {
    fn open() -> Self {
        Self(std::fs::File::open("/proc/thread-self/schedstat").ok())
    }

    fn switches(&self) -> Option<u64> {
        use std::os::unix::fs::FileExt;
        let mut buf = [0u8; 96];
        let n = self.0.as_ref()?.read_at(&mut buf, 0).ok()?;
        std::str::from_utf8(&buf[..n])
            .ok()?
            .split_whitespace()
            .nth(2)?
            .parse()
            .ok()
    }
}

fn measurement(strain: &[f32], sequence: u32) -> Measurement {
    Measurement {
        channel: 1,
        sequence,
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
        data: strain.to_vec(),
        #[allow(clippy::cast_precision_loss)]
        quality: (0..strain.len())
            .map(|k| 0.3 + 0.69 * ((k * 7919) % 1000) as f32 / 1000.0)
            .collect(),
    }
}

fn show(name: &str, s: &LatencySummary) {
    println!(
        "{name:<44} n={:<5} mean {:>7.1} µs  p50 {:>7.1}  p90 {:>7.1}  p99 {:>7.1}  max {:>8.1}",
        s.count, s.mean_us, s.p50_us, s.p90_us, s.p99_us, s.max_us
    );
}

fn python() -> Option<PathBuf> {
    if std::env::var_os("CLF_SKIP_PYTHON").is_some() {
        return None;
    }
    if let Some(p) = std::env::var_os("CLF_PYTHON") {
        return Some(p.into());
    }
    if let Some(home) = std::env::var_os("HOME") {
        let venv = PathBuf::from(home).join(".cache/clf-rig/venv/bin/python");
        if venv.exists() {
            return Some(venv);
        }
    }
    Some("python3".into())
}

fn main() {
    let bundle = root().join("models/paper");
    let mut cascade = Cascade::load(&bundle, CascadeConfig::default()).expect("models/paper");
    let golden = Golden::from_json(&std::fs::read_to_string(bundle.join("golden.json")).unwrap())
        .expect("golden.json");
    let case = golden
        .cases
        .iter()
        .find(|c| c.expected.contact && c.strain.iter().all(Option::is_some))
        .expect("a golden contact case without NaN");
    let strain = case.frame();
    let motor_mm = case.motor_mm;

    // One frame per iteration, consecutive sequence numbers.
    let total = WARMUP + ITERATIONS;
    let frames: Vec<Vec<u8>> = (0..total)
        .map(|i| {
            let mut out = Vec::new();
            let m = measurement(&strain, u32::try_from(i).unwrap());
            encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
            out
        })
        .collect();
    let dir = root().join("target/headline-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let frame_path = dir.join("measurement_263.omsp");
    std::fs::write(&frame_path, &frames[0]).unwrap();

    let mut decoder = Decoder::default();
    let mut line = Vec::with_capacity(512);
    let mut contacts = 0usize;
    let mut once = |bytes: &[u8], now_ns: u64| {
        let t = Instant::now();
        decoder.push(bytes, now_ns);
        while let Some(ev) = decoder.poll_event() {
            let Event::Message(f) = ev else {
                panic!("defect {ev:?}")
            };
            let Message::Measurement(m) = f.message else {
                continue;
            };
            let est = cascade
                .estimate(&m.data, MotorInput::Measured(motor_mm))
                .unwrap();
            let latency = u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX);
            contacts += usize::from(est.contact);
            line.clear();
            serde_json::to_writer(
                &mut line,
                &EstimateLine::new(f.host_time_ns, m.sequence, latency, &est),
            )
            .unwrap();
            line.push(b'\n');
            black_box(&line);
        }
        u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX)
    };
    for (i, f) in frames.iter().take(WARMUP).enumerate() {
        once(f, i as u64);
    }
    let sched = Schedstat::open();
    let (mut all, mut clean) = (Vec::with_capacity(ITERATIONS), Vec::new());
    for (i, f) in frames.iter().enumerate().skip(WARMUP) {
        let c0 = sched.switches();
        let d = once(black_box(f), i as u64);
        all.push(d);
        if c0.is_some() && c0 == sched.switches() {
            clean.push(d);
        }
    }
    assert_eq!(contacts, total, "every frame is a contact frame");
    let all = LatencySummary::from_ns(&all).unwrap();
    let clean = LatencySummary::from_ns(&clean);
    println!(
        "headline: OMSP bytes ({} B, 263 gauges) -> estimate line, models/paper, {ITERATIONS} frames, one thread",
        frames[0].len()
    );
    println!("{}", String::from_utf8_lossy(&line).trim_end());
    show("rust, bytes -> line (all samples)", &all);
    if let Some(c) = &clean {
        show("rust, bytes -> line (not descheduled)", c);
    }
    let mut summary = serde_json::json!({
        "bench": "headline",
        "frame_bytes": frames[0].len(),
        "rust": { "all": all, "undisturbed": clean },
    });

    if let Some(py) = python() {
        let script = root().join("benches/headline_baseline.py");
        let out = Command::new(&py)
            .arg(&script)
            .arg("--bundle")
            .arg(&bundle)
            .arg("--frame")
            .arg(&frame_path)
            .arg("--motor-mm")
            .arg(format!("{motor_mm:?}"))
            .arg("--iterations")
            .arg("2000")
            .output();
        match out {
            Ok(o) if o.status.success() => {
                let text = String::from_utf8_lossy(&o.stdout);
                for l in text.lines().filter(|l| !l.starts_with('{')) {
                    println!("{l}");
                }
                let v: serde_json::Value = text
                    .lines()
                    .find(|l| l.starts_with('{'))
                    .and_then(|l| serde_json::from_str(l).ok())
                    .unwrap_or_default();
                for (key, name) in [
                    ("torch", "json.loads + sklearn + torch eager"),
                    ("onnxruntime", "json.loads + sklearn + onnxruntime"),
                ] {
                    let r = &v[key];
                    if let Some(p50) = r["p50_us"].as_f64() {
                        print!(
                            "Rust vs python {name}: {:.1}x at p50 (all samples)",
                            p50 / all.p50_us
                        );
                        if let (Some(cp50), Some(c)) = (r["clean_p50_us"].as_f64(), &clean) {
                            print!(", {:.1}x at p50 (not descheduled)", cp50 / c.p50_us);
                        }
                        println!();
                    }
                }
                summary["python"] = v;
            }
            Ok(o) => println!(
                "python baseline failed ({}): {}",
                o.status,
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            ),
            Err(e) => println!(
                "python baseline not run: {} could not start: {e}",
                py.display()
            ),
        }
    } else {
        println!("python baseline: skipped (CLF_SKIP_PYTHON)");
    }
    println!("{summary}");
}
