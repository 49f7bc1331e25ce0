//! Shared set-up: the driver and the simulated servo joined by an in-memory duplex stream.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use actuator::driver::{DriverConfig, Xm430};
use actuator::sim::{Pacing, ServeOptions, SimConfig, SimHandle, serve};

pub fn rig_with(cfg: DriverConfig, sim_cfg: SimConfig) -> (Xm430, SimHandle) {
    let (a, b) = tokio::io::duplex(4096);
    let sim = SimHandle::new(sim_cfg);
    tokio::spawn(serve(
        b,
        sim.clone(),
        ServeOptions {
            pacing: Pacing::Coarse,
            capture: None,
        },
    ));
    (Xm430::spawn(a, cfg), sim)
}

pub fn rig() -> (Xm430, SimHandle) {
    rig_with(DriverConfig::default(), SimConfig::default())
}

/// Let the servo run for `ms` of (paused, auto-advanced) time.
pub async fn run_for(ms: u64) {
    tokio::time::sleep(std::time::Duration::from_millis(ms)).await;
}
