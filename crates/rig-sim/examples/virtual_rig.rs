//! Run the virtual rig in real time: the simulated ODiSI on TCP and the simulated DFG55 on a pty,
//! fed by the rig model, and print the endpoints as one JSON line on stdout. Operator commands
//! on stdin move the obstacle: `test cv3 [repetition]`, `clear`, `truth`, `stats`.
//!
//! ```text
//! cargo run -p rig-sim --release --example virtual_rig -- [--seed N] [--odisi-port P]
//!     [--rate HZ] [--test cv3] [--hold-mm X | --ramp-mm-s V] [--truth-out truth.jsonl]
//! ```
//! Without the servo simulator, the motor is a stand-in: held at `--hold-mm` (default 0) or
//! ramping at `--ramp-mm-s` from start.
use std::io::Write;
use std::time::Duration;

use rig_sim::devices::{OperatorCommand, VirtualRig, VirtualRigConfig};
use tokio::io::AsyncBufReadExt;

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut config = VirtualRigConfig::default();
    let mut hold_mm = 0.0_f64;
    let mut ramp: Option<f64> = None;
    let mut truth_out: Option<std::fs::File> = None;
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--seed" => config.seed = value()?.parse()?,
            "--odisi-port" => config.odisi_bind.set_port(value()?.parse()?),
            "--rate" => config.strain_rate_hz = value()?.parse()?,
            "--test" => config.test = Some(value()?.parse()?),
            "--hold-mm" => hold_mm = value()?.parse()?,
            "--ramp-mm-s" => ramp = Some(value()?.parse()?),
            "--truth-out" => truth_out = Some(std::fs::File::create(value()?)?),
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let lead = config.params.tendon.screw_lead_mm_per_rev;
    let ticks_per_rev = config.params.tendon.ticks_per_rev;
    let start = odisi::system_now_ns();
    let motor = move |t_ns: u64| {
        let mm = match ramp {
            Some(v) => v * t_ns.saturating_sub(start) as f64 * 1e-9,
            None => hold_mm,
        };
        mm / lead * ticks_per_rev
    };
    let rig =
        VirtualRig::start_with_motor(config, motor, "none (stand-in motor)".into(), None).await?;
    println!("{}", rig.endpoints_json());
    std::io::stdout().flush()?;
    let mut lines = tokio::io::BufReader::new(tokio::io::stdin()).lines();
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            line = lines.next_line() => {
                let Some(line) = line? else { break };
                if line.trim().is_empty() {
                    continue;
                }
                match line.parse::<OperatorCommand>() {
                    Ok(cmd) => match rig.apply(&cmd) {
                        Ok(Some(out)) => println!("{out}"),
                        Ok(None) => {}
                        Err(e) => eprintln!("{e}"),
                    },
                    Err(e) => eprintln!("{e}"),
                }
            }
            _ = tick.tick() => {
                // Keep the mechanics moving (and the truth log filled) even with no client.
                rig.rig().advance(odisi::system_now_ns());
                if let Some(f) = truth_out.as_mut() {
                    for t in rig.drain_truth() {
                        serde_json::to_writer(&mut *f, &t)?;
                        f.write_all(b"\n")?;
                    }
                }
            }
        }
    }
    rig.shutdown();
    Ok(())
}
