//! Latency distribution of the whole cascade on one contact frame (p50/p90/p99/p99.9 over
//! 10 000 runs, which criterion does not report), for the paper-recipe fixture bundle and,
//! in the same run, the `clf2` fixture bundle (LocalNet regressor), replay rate on one core, and the Python
//! baseline on the same bundle's weights (scikit-learn `predict_proba` with PyTorch eager, and
//! with onnxruntime, batch 1; `benches/python_baseline.py` loads the bundle, nothing is
//! retrained) measured in the same run.
//!
//! `cargo bench -p clf-infer --bench latency_distribution`
//!
//! `CLF_PROFILE_NODES=1` adds each regressor plan's time node by node.
//!
//! The Python baseline runs when an interpreter with scikit-learn, torch, onnx and onnxruntime
//! is found:
//! `$CLF_PYTHON`, else `~/.cache/clf-rig/venv/bin/python` (built by `make venv`), else `python3`. Set `CLF_SKIP_PYTHON=1` to
//! skip it. Criterion's own CLI flags (e.g. `--bench`) are accepted and ignored.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

mod common;

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use clf_infer::metrics::LatencySummary;
use clf_infer::{
    BatchFrame, Cascade, CascadeConfig, MotorInput, RegressorPolicy, ReplayAccumulator,
};

const ITERATIONS: usize = 10_000;
const WARMUP: usize = 1_000;

/// The thread's context-switch count from `/proc/thread-self/schedstat` (Linux), read outside
/// the timed section: a sample during which it changed was descheduled, and its wall time
/// includes other processes' work on a shared machine.
struct Schedstat(Option<std::fs::File>);

impl Schedstat {
    fn open() -> Self {
        Self(std::fs::File::open("/proc/thread-self/schedstat").ok())
    }

    fn field(&self, index: usize) -> Option<u64> {
        use std::os::unix::fs::FileExt;
        let mut buf = [0u8; 96];
        let n = self.0.as_ref()?.read_at(&mut buf, 0).ok()?;
        std::str::from_utf8(&buf[..n])
            .ok()?
            .split_whitespace()
            .nth(index)?
            .parse()
            .ok()
    }

    fn switches(&self) -> Option<u64> {
        self.field(2)
    }

    /// Time the thread has run on a CPU, ns.
    fn cpu_ns(&self) -> Option<u64> {
        self.field(0)
    }
}

/// Frames per second of wall time and, when schedstat is readable, per second the thread ran
/// on a CPU (what a shared machine's load does not change).
fn rate(frames: usize, wall_s: f64, cpu_ns: Option<u64>) -> String {
    #[allow(clippy::cast_precision_loss)]
    let n = frames as f64;
    match cpu_ns {
        #[allow(clippy::cast_precision_loss)]
        Some(ns) if ns > 0 => format!(
            "{:.0} frames/s, {:.0} frames per thread-CPU second",
            n / wall_s,
            n / (ns as f64 * 1e-9)
        ),
        _ => format!("{:.0} frames/s", n / wall_s),
    }
}

struct Measured {
    all: LatencySummary,
    /// Samples with no context switch inside them; `None` without schedstat.
    undisturbed: Option<LatencySummary>,
}

fn measure(mut f: impl FnMut()) -> Measured {
    for _ in 0..WARMUP {
        f();
    }
    let sched = Schedstat::open();
    let mut ns = Vec::with_capacity(ITERATIONS);
    let mut clean = Vec::with_capacity(ITERATIONS);
    for _ in 0..ITERATIONS {
        let c0 = sched.switches();
        let t = Instant::now();
        f();
        let d = u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let c1 = sched.switches();
        ns.push(d);
        if c0.is_some() && c0 == c1 {
            clean.push(d);
        }
    }
    Measured {
        all: LatencySummary::from_ns(&ns).unwrap(),
        undisturbed: LatencySummary::from_ns(&clean),
    }
}

fn show_summary(name: &str, s: &LatencySummary) {
    println!(
        "{name:<40} n={:<5} mean {:>7.1} µs  p50 {:>7.1}  p90 {:>7.1}  p99 {:>7.1}  p99.9 {:>8.1}  max {:>8.1}",
        s.count, s.mean_us, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
    );
}

fn show(name: &str, m: &Measured) {
    show_summary(&format!("{name} (all samples)"), &m.all);
    if let Some(u) = &m.undisturbed {
        show_summary(&format!("{name} (not descheduled)"), u);
    }
}

/// The Rust cascade's speed-up over one Python path's figures (its JSON object).
fn speedup(name: &str, py: &serde_json::Value, rust: &Measured) {
    if let (Some(p50), Some(p99)) = (py["p50_us"].as_f64(), py["p99_us"].as_f64()) {
        println!(
            "Rust cascade vs python {name} (all samples): {:.1}x at p50, {:.1}x at p99",
            p50 / rust.all.p50_us,
            p99 / rust.all.p99_us
        );
    }
    if let (Some(p50), Some(p99), Some(u)) = (
        py["clean_p50_us"].as_f64(),
        py["clean_p99_us"].as_f64(),
        rust.undisturbed.as_ref(),
    ) {
        println!(
            "Rust cascade vs python {name} (not descheduled): {:.1}x at p50, {:.1}x at p99",
            p50 / u.p50_us,
            p99 / u.p99_us
        );
    }
}

fn python() -> Option<PathBuf> {
    if std::env::var_os("CLF_SKIP_PYTHON").is_some() {
        return None;
    }
    if let Some(p) = std::env::var_os("CLF_PYTHON") {
        return Some(p.into());
    }
    // The environment `make venv` builds (the Makefile's default VENV).
    if let Some(home) = std::env::var_os("HOME") {
        let venv = PathBuf::from(home).join(".cache/clf-rig/venv/bin/python");
        if venv.exists() {
            return Some(venv);
        }
    }
    Some("python3".into())
}

/// The cascade on one contact frame (asserted to be one first).
fn contact_latency(cascade: &mut Cascade, frame: &[f32], motor: f64) -> Measured {
    assert!(
        cascade
            .estimate(frame, MotorInput::Measured(motor))
            .unwrap()
            .contact
    );
    measure(|| {
        black_box(
            cascade
                .estimate(black_box(frame), MotorInput::Measured(motor))
                .unwrap(),
        );
    })
}

/// The bundle's regressor alone on the input the cascade last ran it on: the plan the cascade
/// runs, and tract's own plan of the same model (no rewrites), in the same run.
fn regressor_alone(dir: &Path, cascade: &Cascade, motor: f64, tau: &mut Vec<f32>, name: &str) {
    let bundle = clf_infer::Bundle::load(dir).unwrap();
    let strain = cascade.last_preprocessed().cnn_strain.clone();
    let m = bundle.manifest.preprocessing.motor_input(motor);
    let mut untuned = bundle.regressor.__tract_plan().unwrap();
    let mut tuned = bundle.regressor;
    tau.resize(tuned.regions(), 0.0);
    let cnn = measure(|| {
        tuned.run_into(black_box(&strain), m, tau).unwrap();
        black_box(&tau);
    });
    show(&format!("{name} alone, tuned plan"), &cnn);
    let cnn_tract = measure(|| {
        untuned.run_into(black_box(&strain), m, tau).unwrap();
        black_box(&tau);
    });
    show(&format!("{name} alone, tract's own plan"), &cnn_tract);
    if std::env::var_os("CLF_PROFILE_NODES").is_some() {
        profile_nodes(name, &strain, m, &mut tuned, &mut untuned);
    }
}

/// Where a run's time goes, node by node, in both plans (`CLF_PROFILE_NODES=1`): each
/// node's mean over 2000 runs, wall time (nodes under 0.5 µs left out).
fn profile_nodes(
    name: &str,
    strain: &[f32],
    motor: f32,
    tuned: &mut clf_infer::CnnFilm,
    untuned: &mut clf_infer::CnnFilm,
) {
    const RUNS: usize = 2000;
    for (plan, r) in [("tuned plan", tuned), ("tract's own plan", untuned)] {
        r.__profile_nodes(strain, motor, WARMUP).unwrap();
        let nodes = r.__profile_nodes(strain, motor, RUNS).unwrap();
        #[allow(clippy::cast_precision_loss)]
        let us = |ns: u128| ns as f64 / RUNS as f64 / 1e3;
        let total: u128 = nodes.iter().map(|n| n.2).sum();
        println!(
            "{name}, {plan}, per node: {:.1} µs per run in all",
            us(total)
        );
        for (node, op, ns) in nodes.iter().filter(|n| us(n.2) >= 0.5) {
            println!("  {:>7.2} µs  {op:<24} {node}", us(*ns));
        }
    }
}

/// The `clf2` fixture bundle's cascade on one contact frame, and its LocalNet alone (the
/// cascade's tuned plan and tract's own plan).
fn clf2(tau: &mut Vec<f32>) {
    let dir = common::clf2_bundle_dir();
    let (mut cascade, golden) = common::load_from(&dir, CascadeConfig::default());
    let (frame, motor) = common::contact_frame(&golden);
    let contact = contact_latency(&mut cascade, &frame, motor);
    show("clf2 cascade, contact frame", &contact);
    regressor_alone(&dir, &cascade, motor, tau, "clf2 LocalNet");
}

fn main() {
    let (mut cascade, golden) = common::load(CascadeConfig::default());
    let (frame, motor) = common::contact_frame(&golden);

    println!(
        "clf-infer cascade latency, {ITERATIONS} runs after {WARMUP} warm-up runs, one thread"
    );
    let contact = contact_latency(&mut cascade, &frame, motor);
    show("cascade, contact frame", &contact);
    // The same frame through `estimate_into` with one `Estimate` kept from run to run: no
    // allocation of the cascade's own.
    let mut kept = cascade
        .estimate(&frame, MotorInput::Measured(motor))
        .unwrap();
    let reused = measure(|| {
        cascade
            .estimate_into(
                black_box(&frame),
                MotorInput::Measured(motor),
                false,
                &mut kept,
            )
            .unwrap();
        black_box(&kept);
    });
    show("cascade, contact frame, estimate_into", &reused);

    // The CNN–FiLM alone on the same frame's input (the cascade last ran it on it through
    // `estimate_into`).
    let mut tau = Vec::new();
    regressor_alone(&common::bundle_dir(), &cascade, motor, &mut tau, "CNN-FiLM");
    let free = golden.cases.iter().find(|c| !c.expected.contact).unwrap();
    let free_frame = free.frame();
    let s = measure(|| {
        black_box(
            cascade
                .estimate(black_box(&free_frame), MotorInput::Measured(free.motor_mm))
                .unwrap(),
        );
    });
    show("cascade, free frame", &s);

    // The `clf2` recipe's fixture bundle (LocalNet regressor) in the same run: its cascade on
    // its own first contact case, and its regressor alone, tuned and tract's own plan.
    clf2(&mut tau);

    // Replay rate over many frames on one core: as `clf-rig replay` runs it (regressor on
    // classifier contact or true contact, metrics accumulated), and with the regressor forced
    // on every frame (the worst case).
    let frames = common::replay_frames(&golden, 5000);
    for (name, policy) in [
        ("replay (contact or label)", RegressorPolicy::OnContact),
        ("replay (regress every frame)", RegressorPolicy::Always),
    ] {
        cascade.set_config(CascadeConfig {
            regressor: policy,
            ..CascadeConfig::default()
        });
        let mut acc = ReplayAccumulator::new();
        let sched = Schedstat::open();
        let cpu0 = sched.cpu_ns();
        let t = Instant::now();
        let mut contacts = 0usize;
        for (f, m, truth) in &frames {
            let t0 = Instant::now();
            let e = cascade
                .estimate_with(black_box(f), MotorInput::Measured(*m), truth.contact)
                .unwrap();
            acc.push_latency_ns(u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX));
            acc.push(truth, &e);
            contacts += usize::from(e.contact);
        }
        let secs = t.elapsed().as_secs_f64();
        let cpu = sched.cpu_ns().zip(cpu0).map(|(b, a)| b.saturating_sub(a));
        println!(
            "{name:<28} {} frames ({contacts} contact) in {secs:.3} s: {}",
            frames.len(),
            rate(frames.len(), secs, cpu)
        );
        let m = acc.finish();
        assert_eq!(m.force_samples, m.contact_frames);
    }

    // The same frames with the regressor planned for batches (`Cascade::enable_batches`):
    // every frame regressed, the frames going through the CNN–FiLM a batch at a time.
    cascade.set_config(CascadeConfig {
        regressor: RegressorPolicy::Always,
        ..CascadeConfig::default()
    });
    for batch in [8usize, 16, 32, 64] {
        cascade.enable_batches(batch).unwrap();
        let input: Vec<BatchFrame<'_>> = frames
            .iter()
            .map(|(f, m, truth)| BatchFrame {
                data: f,
                motor: MotorInput::Measured(*m),
                regress_anyway: truth.contact,
            })
            .collect();
        let mut out = Vec::with_capacity(batch);
        let mut acc = ReplayAccumulator::new();
        let sched = Schedstat::open();
        let cpu0 = sched.cpu_ns();
        let t = Instant::now();
        let mut contacts = 0usize;
        for (chunk, truths) in input.chunks(batch).zip(frames.chunks(batch)) {
            cascade.estimate_batch(black_box(chunk), &mut out);
            for (e, (_, _, truth)) in out.iter().zip(truths) {
                let e = e.as_ref().unwrap();
                acc.push(truth, e);
                contacts += usize::from(e.contact);
            }
        }
        let secs = t.elapsed().as_secs_f64();
        let cpu = sched.cpu_ns().zip(cpu0).map(|(b, a)| b.saturating_sub(a));
        println!(
            "{:<28} {} frames ({contacts} contact) in {secs:.3} s: {}",
            format!("replay (every frame, batch {batch})"),
            frames.len(),
            rate(frames.len(), secs, cpu)
        );
        let m = acc.finish();
        assert_eq!(m.force_samples, m.contact_frames);
    }

    let Some(py) = python() else {
        println!("python baseline: skipped (CLF_SKIP_PYTHON)");
        return;
    };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/python_baseline.py");
    let out = Command::new(&py)
        .arg(&script)
        .arg("--bundle")
        .arg(common::bundle_dir())
        .arg("--iterations")
        .arg("2000")
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            for l in text.lines().filter(|l| !l.starts_with('{')) {
                println!("{l}");
            }
            let line = text.lines().find(|l| l.starts_with('{')).unwrap_or("{}");
            let v: serde_json::Value = serde_json::from_str(line).unwrap_or_default();
            for (name, r) in [
                ("sklearn + torch eager", &v),
                ("sklearn + onnxruntime", &v["onnxruntime"]),
            ] {
                speedup(name, r, &contact);
            }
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
}
