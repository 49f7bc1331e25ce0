//! The cross-check sequence, performed with the Rust driver on a serial port (a real U2D2 or
//! the simulator's pty). The pytest `tests/python/test_actuator_dynamixel_sdk.py` performs the
//! same operations with ROBOTIS' `dynamixel_sdk` and compares what both put on the wire.
//!
//! Prints one JSON object per operation on stdout.
//!
//! ```text
//! cargo run -p actuator --example xm430_ops -- --port /dev/pts/5
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuator::driver::{DriverConfig, Error, Xm430};
use actuator::protocol::DeviceError;
use clap::Parser;
use serde_json::{Value, json};

#[derive(Parser, Debug)]
struct Args {
    /// Serial port path.
    #[arg(long)]
    port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 57_600)]
    baud: u32,
    /// Servo id.
    #[arg(long, default_value_t = 1)]
    id: u8,
    /// Latency margin added to each computed timeout, ms (no retries are made, so that the
    /// bytes on the wire are exactly the sequence; a loaded machine needs a generous margin).
    #[arg(long, default_value_t = 20)]
    margin_ms: u64,
}

fn err_code(e: &Error) -> Value {
    match e {
        Error::Device { error, .. } => json!(error.code()),
        other => json!(other.to_string()),
    }
}

fn emit(op: &str, r: Result<Value, Error>) {
    let line = match r {
        Ok(v) => json!({"op": op, "ok": true, "value": v}),
        Err(e) => json!({"op": op, "ok": false, "error": err_code(&e)}),
    };
    println!("{line}");
}

fn u32le(d: &[u8]) -> Value {
    json!(u32::from_le_bytes([d[0], d[1], d[2], d[3]]))
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let cfg = DriverConfig {
        id: args.id,
        baud: args.baud,
        retries: 0,
        latency_margin: std::time::Duration::from_millis(args.margin_ms),
        ..DriverConfig::default()
    };
    let dxl = Xm430::open(&args.port, cfg)?;
    emit("ping", dxl.ping().await.map(|p| json!(p.model_number)));
    emit("read_torque", dxl.read(64, 1).await.map(|d| json!(d[0])));
    emit("torque_on", dxl.write(64, &[1]).await.map(|()| Value::Null));
    emit("read_present", dxl.read(132, 4).await.map(|d| u32le(&d)));
    emit(
        "write_goal",
        dxl.write(116, &2048u32.to_le_bytes())
            .await
            .map(|()| Value::Null),
    );
    emit("read_goal", dxl.read(116, 4).await.map(|d| u32le(&d)));
    let r = dxl.write(11, &[4]).await;
    assert!(
        matches!(
            r,
            Err(Error::Device {
                error: DeviceError::Access,
                ..
            })
        ),
        "EEPROM write with torque on must be refused: {r:?}"
    );
    emit("eeprom_with_torque", r.map(|()| Value::Null));
    emit(
        "torque_off",
        dxl.write(64, &[0]).await.map(|()| Value::Null),
    );
    emit(
        "eeprom_mode4",
        dxl.write(11, &[4]).await.map(|()| Value::Null),
    );
    emit("read_mode", dxl.read(11, 1).await.map(|d| json!(d[0])));
    // Ends with Torque Enable = 0, which is what shutdown sends.
    emit("shutdown", dxl.shutdown().await.map(|()| Value::Null));
    Ok(())
}
