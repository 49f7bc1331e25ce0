//! A simulated DFG55 on a pseudo-terminal, for checking a setup without the gauge.
//!
//! ```text
//! cargo run -p gauge --example dfg55_sim -- [options]
//! ```
//!
//! Prints one JSON line with the pty path, e.g.
//! `{"path":"/dev/pts/3","baud":115200,"model":"DFG55-10","source":"triangle 0..2 N over 10 s"}`,
//! then serves GCL2 on it until killed. Open the path at 115 200 8N1 with any serial program
//! (`picocom -b 115200 --omap crlf /dev/pts/3`, pyserial, or the clf-rig gauge driver) and send
//! `?C` followed by CR.
//!
//! Options:
//! - `--force N`            constant force, N (compression positive)
//! - `--ramp PEAK_N`        triangle wave 0 → PEAK_N → 0 (the default, 2 N)
//! - `--period S`           triangle period, s (default 10)
//! - `--unit U`             unit at power-on: N, mN, kN, lbF, ozF, kgF, gF (default N)
//! - `--numeric-only`       print values without the unit
//! - `--sign S`             normal | inverted | omitted (default normal: compression positive)
//! - `--noise N`            noise per internal sample, N (default 0.003)
//! - `--bias N`             load-cell offset before zeroing, N (default 0)
//! - `--capacity N`         capacity, N (default 10) and `--resolution N` (default 0.001)
//! - `--latency-ms MS`      processing delay per reply (default 1)
//! - `--no-wire`            do not imitate 115 200 baud line timing (reply as fast as possible)
//! - `--seed S`             noise seed
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use gauge::sim::{ConstantForce, ForceSource, Pty, SimConfig, Simulator, TriangleForce, WireModel};
use gauge::{Clock, GaugeSign, SystemClock, Unit};

struct Options {
    sim: SimConfig,
    constant: Option<f64>,
    peak_n: f64,
    period_s: f64,
}

fn parse(args: &[String]) -> Result<Options, String> {
    let mut o = Options {
        sim: SimConfig {
            wire: Some(WireModel { baud: 115_200 }),
            precise_timing: true,
            reply_latency: Duration::from_millis(1),
            ..SimConfig::default()
        },
        constant: None,
        peak_n: 2.0,
        period_s: 10.0,
    };
    let mut it = args.iter();
    let num = |v: Option<&String>, name: &str| -> Result<f64, String> {
        v.ok_or_else(|| format!("{name} needs a value"))?
            .parse::<f64>()
            .map_err(|e| format!("{name}: {e}"))
            .and_then(|x| {
                if x.is_finite() {
                    Ok(x)
                } else {
                    Err(format!("{name} must be finite"))
                }
            })
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--force" => o.constant = Some(num(it.next(), a)?),
            "--ramp" => o.peak_n = num(it.next(), a)?,
            "--period" => o.period_s = num(it.next(), a)?,
            "--unit" => {
                let v = it.next().ok_or("--unit needs a value")?;
                o.sim.unit = Unit::from_token(v).ok_or_else(|| format!("unknown unit {v}"))?;
            }
            "--numeric-only" => o.sim.with_unit = false,
            "--sign" => {
                o.sim.sign = match it.next().map(String::as_str) {
                    Some("normal") => GaugeSign::CompressionPositive,
                    Some("inverted") => GaugeSign::TensionPositive,
                    Some("omitted") => GaugeSign::Omitted,
                    other => return Err(format!("--sign normal|inverted|omitted, got {other:?}")),
                }
            }
            "--noise" => o.sim.noise_sigma_n = num(it.next(), a)?.abs(),
            "--bias" => o.sim.bias_n = num(it.next(), a)?,
            "--capacity" => o.sim.capacity.capacity_n = num(it.next(), a)?,
            "--resolution" => o.sim.capacity.resolution_n = num(it.next(), a)?,
            "--latency-ms" => {
                o.sim.reply_latency = Duration::from_secs_f64(num(it.next(), a)?.max(0.0) / 1e3);
            }
            "--no-wire" => {
                o.sim.wire = None;
                o.sim.precise_timing = false;
            }
            "--seed" => {
                o.sim.seed = it
                    .next()
                    .ok_or("--seed needs a value")?
                    .parse()
                    .map_err(|e| format!("--seed: {e}"))?;
            }
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown option {other}")),
        }
    }
    if o.sim.capacity.resolution_n <= 0.0 || o.sim.capacity.capacity_n <= 0.0 {
        return Err("capacity and resolution must be positive".into());
    }
    Ok(o)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let o = match parse(&args) {
        Ok(o) => o,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("dfg55_sim: {e}");
            }
            eprintln!(
                "usage: dfg55_sim [--force N | --ramp PEAK_N --period S] [--unit U] [--numeric-only] \
                 [--sign normal|inverted|omitted] [--noise N] [--bias N] [--capacity N] \
                 [--resolution N] [--latency-ms MS] [--no-wire] [--seed S]"
            );
            return ExitCode::from(2);
        }
    };
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let (source, description): (Box<dyn ForceSource>, String) = match o.constant {
        Some(f) => (Box::new(ConstantForce(f)), format!("constant {f} N")),
        None => (
            Box::new(TriangleForce {
                peak_n: o.peak_n,
                period_s: o.period_s,
                t0_ns: clock.now_ns(),
            }),
            format!("triangle 0..{} N over {} s", o.peak_n, o.period_s),
        ),
    };
    let (master, path, _guard) = match Pty::open() {
        Ok(p) => p.into_blocking(),
        Err(e) => {
            eprintln!("dfg55_sim: cannot open a pty: {e}");
            return ExitCode::FAILURE;
        }
    };
    let line = serde_json::json!({
        "path": path,
        "baud": o.sim.wire.map(|w| w.baud),
        "model": o.sim.identity.model,
        "unit": o.sim.unit.token(),
        "numeric_only": !o.sim.with_unit,
        "source": description,
    });
    println!("{line}");
    let sim = Simulator::new(o.sim, BoxedSource(source), clock);
    // A thread of its own with blocking I/O keeps the imitated line timing accurate.
    match sim.serve_blocking(master) {
        Ok(stats) => {
            eprintln!("dfg55_sim: port closed after {} commands", stats.commands);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dfg55_sim: {e}");
            ExitCode::FAILURE
        }
    }
}

struct BoxedSource(Box<dyn ForceSource>);

impl ForceSource for BoxedSource {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self.0.force_n(t_ns)
    }
}
