//! Run the virtual rig in real time: the simulated ODiSI on TCP, the simulated XM430 and DFG55
//! on ptys, all fed by the rig model, and print the endpoints as one JSON line on stdout
//! (`{"odisi": "127.0.0.1:PORT", "motor": "/dev/pts/N", "gauge": "/dev/pts/M"}`). Operator
//! commands on stdin move the obstacle: `test cv3 [repetition]`, `clear`, `truth`, `stats`.
//!
//! ```text
//! cargo run -p rig-sim --release --example virtual_rig -- [--seed N] [--odisi-port P]
//!     [--rate HZ] [--test cv3] [--truth-out truth.jsonl] [--hold-mm X | --ramp-mm-s V]
//! ```
//! `--hold-mm` / `--ramp-mm-s` replace the servo with a stand-in motor (held, or ramping from
//! start), for looking at strain without driving a servo.

use rig_sim::devices::{RunOptions, VirtualRig, VirtualRigConfig, run};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut config = VirtualRigConfig::default();
    let mut hold_mm = 0.0_f64;
    let mut stand_in = false;
    let mut ramp: Option<f64> = None;
    let mut truth_out: Option<std::fs::File> = None;
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--seed" => config.seed = value()?.parse()?,
            "--odisi-port" => config.odisi_bind.set_port(value()?.parse()?),
            "--rate" => config.strain_rate_hz = value()?.parse()?,
            "--test" => config.test = Some(value()?.parse()?),
            "--hold-mm" => {
                hold_mm = value()?.parse()?;
                stand_in = true;
            }
            "--ramp-mm-s" => ramp = Some(value()?.parse()?),
            "--truth-out" => truth_out = Some(std::fs::File::create(value()?)?),
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    let lead = config.params.tendon.screw_lead_mm_per_rev;
    let ticks_per_rev = config.params.tendon.ticks_per_rev;
    let start = odisi::system_now_ns();
    let rig = if stand_in || ramp.is_some() {
        let motor = move |t_ns: u64| {
            let mm = match ramp {
                Some(v) => v * t_ns.saturating_sub(start) as f64 * 1e-9,
                None => hold_mm,
            };
            mm / lead * ticks_per_rev
        };
        VirtualRig::start_with_motor(config, motor, "none (stand-in motor)".into(), None).await?
    } else {
        VirtualRig::start(config).await?
    };
    let stdin = tokio::io::BufReader::new(tokio::io::stdin());
    let shutdown = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    run(
        &rig,
        stdin,
        std::io::stdout(),
        truth_out,
        shutdown,
        RunOptions::default(),
    )
    .await?;
    rig.shutdown();
    Ok(())
}
