//! The virtual rig end to end in real time: the odisi client over TCP and the gauge driver over
//! the gauge's pty both read the mechanics of one rig.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use odisi::{Client, ClientConfig};
use rig_sim::devices::{VirtualRig, VirtualRigConfig};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odisi_client_and_gauge_driver_talk_to_the_virtual_rig() {
    let config = VirtualRigConfig {
        odisi_bind: "127.0.0.1:0".parse().unwrap(),
        test: Some("cv3".parse().unwrap()),
        ..VirtualRigConfig::default()
    };
    // A servo that holds 7 mm of tendon travel: past onset for cv3 (about 4.8 mm).
    let motor = |_t: u64| 7.0 / 2.0 * 4096.0;
    let rig = VirtualRig::start_with_motor(config, motor, "none".into(), None)
        .await
        .unwrap();
    let endpoints: serde_json::Value = serde_json::from_str(&rig.endpoints_json()).unwrap();
    assert!(
        endpoints["odisi"]
            .as_str()
            .unwrap()
            .starts_with("127.0.0.1:")
    );
    assert!(endpoints["gauge"].as_str().unwrap().starts_with("/dev/"));

    let port = gauge::open_serial(&rig.endpoints().gauge, 115_200).unwrap();
    let clock: Arc<dyn gauge::Clock> = Arc::new(gauge::SystemClock);
    let g = gauge::Gauge::connect(
        port,
        gauge::DriverConfig {
            zero_on_connect: false,
            ..Default::default()
        },
        clock,
    )
    .await
    .unwrap();
    let mut h = g.spawn();
    let reading = tokio::time::timeout(Duration::from_secs(20), h.readings.recv())
        .await
        .unwrap()
        .unwrap();
    let truth = rig.rig().latest_truth().unwrap().truth;
    assert!(truth.in_contact, "{truth:?}");
    assert!(truth.axial_force_n > 0.02);
    // Gauge noise 3 mN, 1 mN resolution.
    assert!(
        (reading.force_n - truth.axial_force_n).abs() < 0.02,
        "reading {} vs truth {}",
        reading.force_n,
        truth.axial_force_n
    );

    let client = Client::connect(&rig.endpoints().odisi, ClientConfig::default());
    let mut newest = client.newest(1).unwrap();
    let frame = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            if let Some(r) = newest.borrow_and_update().clone() {
                return r;
            }
            newest.changed().await.unwrap();
        }
    })
    .await
    .unwrap();
    assert_eq!(frame.measurement.data.len(), 263);
    // Bending toward the fiber past onset: tensile strain along most of the rod.
    let mean = frame
        .measurement
        .data
        .iter()
        .filter(|v| v.is_finite())
        .sum::<f32>()
        / 263.0;
    assert!(mean > 500.0, "mean strain {mean}");
    let markers = rig.markers();
    assert_eq!(markers.len(), 15);
    assert_eq!(rig.stats().solve_failures, 0);
    h.stop().await.unwrap();
    rig.shutdown();
}
