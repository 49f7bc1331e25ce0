//! Helpers shared by the integration tests: a simulator on an in-memory pipe, a scripted gauge.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use gauge::sim::{ForceSource, SimConfig, SimHandle, Simulator};
use gauge::{Clock, DriverConfig, DriverError, Gauge, GaugeHandle, LineDecoder, TokioClock};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

/// A fixed epoch for test clocks (2026-01-01T00:00:00Z).
pub const EPOCH_NS: u64 = 1_767_225_600_000_000_000;

pub fn clock() -> Arc<dyn Clock> {
    Arc::new(TokioClock::starting_at(EPOCH_NS))
}

/// A quiet simulator (no noise) with `config` changes applied by the caller.
pub fn quiet_sim() -> SimConfig {
    SimConfig {
        noise_sigma_n: 0.0,
        ..SimConfig::default()
    }
}

/// Start a simulator on one end of a duplex pipe; return the other end and its handle.
pub fn start_sim<S: ForceSource>(config: SimConfig, source: S) -> (DuplexStream, SimHandle) {
    let (driver_end, sim_end) = tokio::io::duplex(4096);
    let sim = Simulator::new(config, source, clock());
    let handle = sim.handle();
    tokio::spawn(async move {
        let _ = sim.serve(sim_end).await;
    });
    (driver_end, handle)
}

/// Connect a driver to a simulator.
pub async fn connect_sim<S: ForceSource>(
    sim: SimConfig,
    source: S,
    config: DriverConfig,
) -> Result<(Gauge<DuplexStream>, SimHandle), DriverError> {
    let (port, handle) = start_sim(sim, source);
    let g = Gauge::connect(port, config, clock()).await?;
    Ok((g, handle))
}

/// Connect and spawn.
pub async fn spawn_sim<S: ForceSource>(
    sim: SimConfig,
    source: S,
    config: DriverConfig,
) -> (GaugeHandle, SimHandle) {
    let (g, h) = connect_sim(sim, source, config).await.expect("connect");
    (g.spawn(), h)
}

/// A fake gauge that answers each command line with what `script` returns (`None` = silence).
/// Replies get CRLF appended. Used for replies the simulator never produces.
pub fn scripted<F>(mut script: F) -> DuplexStream
where
    F: FnMut(&str) -> Option<String> + Send + 'static,
{
    let (driver_end, mut fake) = tokio::io::duplex(4096);
    tokio::spawn(async move {
        let mut dec = LineDecoder::default();
        let mut buf = [0u8; 256];
        loop {
            let n = match fake.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            dec.feed(&buf[..n]);
            while let Some(line) = dec.next_line() {
                let Ok(line) = line else { continue };
                if line.trim().is_empty() {
                    continue;
                }
                if let Some(reply) = script(line.trim()) {
                    let mut out = reply.into_bytes();
                    out.extend_from_slice(b"\r\n");
                    if fake.write_all(&out).await.is_err() {
                        return;
                    }
                }
            }
        }
    });
    driver_end
}

/// Answers like a well-behaved gauge in newtons, with `reading` for `?C`.
pub fn basic_script(
    mut reading: impl FnMut() -> String + Send + 'static,
) -> impl FnMut(&str) -> Option<String> + Send + 'static {
    move |cmd: &str| match cmd {
        "RN" => Some("DFG55".into()),
        "RM" => Some("DFG55-10".into()),
        "RV" => Some("1.00".into()),
        "RS" => Some("42".into()),
        "LIST" => Some("V1.00;N;CUR;FLTC0;FLTP0;AOUT00;AOFF0;FULL;MIT;POL;B0".into()),
        "?C" => Some(reading()),
        _ => None,
    }
}

/// Wait (in tokio time) until `pred` holds for the health value, or panic after `limit`.
pub async fn wait_health(
    handle: &mut GaugeHandle,
    limit: Duration,
    mut pred: impl FnMut(&gauge::Health) -> bool,
) -> gauge::Health {
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        {
            let h = handle.health.borrow_and_update();
            if pred(&h) {
                return h.clone();
            }
        }
        tokio::select! {
            r = handle.health.changed() => r.expect("driver alive"),
            () = tokio::time::sleep_until(deadline) => {
                panic!("health condition not met within {limit:?}: {:?}", *handle.health.borrow());
            }
        }
    }
}
