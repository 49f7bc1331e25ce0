//! The gauge crate's simulator, fed by the shared rig, read by the gauge crate's driver.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use gauge::sim::{SimConfig, Simulator};
use gauge::{Clock, DriverConfig, Gauge, TokioClock};
use rig_sim::virtual_rig::{RigForce, SharedRig, StepConfig};
use rig_sim::{Rig, RigParams};

const EPOCH_NS: u64 = 1_767_225_600_000_000_000;

#[tokio::test(start_paused = true)]
async fn the_gauge_driver_reads_the_contact_force_of_the_virtual_rig() {
    let rig = Rig::new(RigParams::default(), 3).unwrap();
    // The servo pulls at 3 mm/s from the epoch (2 mm/rev, 4096 ticks/rev).
    let motor = |t_ns: u64| (t_ns.saturating_sub(EPOCH_NS)) as f64 * 1e-9 * 3.0 / 2.0 * 4096.0;
    let shared = SharedRig::new(rig, motor, StepConfig::default());
    shared.set_test(Some("cv2".parse().unwrap()), 1).unwrap();
    let clock: Arc<dyn Clock> = Arc::new(TokioClock::starting_at(EPOCH_NS));
    let config = SimConfig {
        noise_sigma_n: 0.0,
        reply_latency: Duration::from_millis(1),
        ..SimConfig::default()
    };
    let sim = Simulator::new(config, RigForce(shared.clone()), clock.clone());
    let (driver_end, sim_end) = tokio::io::duplex(4096);
    tokio::spawn(async move {
        let _ = sim.serve(sim_end).await;
    });
    let g = Gauge::connect(driver_end, DriverConfig::default(), clock)
        .await
        .unwrap();
    let mut h = g.spawn();
    let mut first_contact_reading = None;
    let mut last = None;
    for _ in 0..20_000 {
        let r = h.readings.recv().await.unwrap();
        if r.force_n >= 0.01 && first_contact_reading.is_none() {
            first_contact_reading = Some(r.clone());
        }
        let done = r.force_n >= 0.08;
        last = Some(r);
        if done {
            break;
        }
    }
    let last = last.unwrap();
    assert!(
        last.force_n >= 0.08,
        "never reached 0.08 N: {}",
        last.force_n
    );
    let first = first_contact_reading.unwrap();
    let truth = shared.latest_truth().unwrap();
    assert!(truth.truth.in_contact);
    // The reading follows the rig's true axial force (no noise, 1 mN resolution, short lag).
    assert!(
        (truth.truth.axial_force_n - last.force_n).abs() < 0.01,
        "truth {} vs reading {}",
        truth.truth.axial_force_n,
        last.force_n
    );
    // Contact at about 5 mm of travel: 1.3–2.5 s after the start at 3 mm/s.
    let t = (first.host_time_ns - EPOCH_NS) as f64 * 1e-9;
    assert!((1.3..2.5).contains(&t), "first contact reading at {t} s");
    assert_eq!(shared.stats().solve_failures, 0);
    h.stop().await.unwrap();
}
