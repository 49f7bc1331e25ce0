//! Simulated XM430 on a pseudo-terminal.
//!
//! Opens a pty pair, prints one JSON line on stdout with the path clients open
//! (`{"pty":"/dev/pts/N","id":1,"model_number":1020,"baud":57600}`), and serves the simulated
//! servo on it until killed or until stdin closes. `--capture FILE` writes every byte received
//! from the client to FILE. Logs go to stderr (`RUST_LOG=debug`).
//!
//! ```text
//! cargo run -p actuator --example xm430_sim -- --capture /tmp/rx.bin
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write as _;

use actuator::control_table::Model;
use actuator::sim::{Pacing, PtySim, ServeOptions, SimConfig};
use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Simulated Dynamixel XM430 answering on a pty")]
struct Args {
    /// Write every byte received from the client to this file.
    #[arg(long)]
    capture: Option<std::path::PathBuf>,
    /// Servo id.
    #[arg(long, default_value_t = 1)]
    id: u8,
    /// Model: w350 (1020) or w210 (1030).
    #[arg(long, default_value = "w350")]
    model: String,
    /// Reply timing: wire (as at the servo's baud rate) or immediate.
    #[arg(long, default_value = "wire")]
    pacing: String,
}

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let args = Args::parse();
    let model = match args.model.as_str() {
        "w350" => Model::W350,
        "w210" => Model::W210,
        other => return Err(format!("unknown model {other}").into()),
    };
    let pacing = match args.pacing.as_str() {
        "wire" => Pacing::Wire,
        "immediate" => Pacing::Immediate,
        other => return Err(format!("unknown pacing {other}").into()),
    };
    let capture = args
        .capture
        .as_ref()
        .map(std::fs::File::create)
        .transpose()?;
    let sim = PtySim::start(
        SimConfig {
            id: args.id,
            model,
            ..SimConfig::default()
        },
        ServeOptions { pacing, capture },
    )?;
    let line = serde_json::json!({
        "pty": sim.path,
        "id": args.id,
        "model_number": model.model_number(),
        "baud": 57_600,
    });
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")?;
    out.flush()?;
    drop(out);
    // Serve until stdin closes (or the process is killed).
    tokio::task::spawn_blocking(|| {
        let mut sink = Vec::new();
        let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut sink);
    })
    .await?;
    drop(sim);
    Ok(())
}
