//! The odisi crate's simulated interrogator streams the virtual rig's strain over loopback TCP
//! to the odisi client.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use odisi::{Client, ClientConfig, ClientEvent, SimConfig, SimServer};
use rig_sim::virtual_rig::{RigStrain, SharedRig, StepConfig};
use rig_sim::{Rig, RigParams};

#[tokio::test]
async fn the_odisi_client_receives_the_rigs_strain() {
    let rig = Rig::new(RigParams::default(), 9).unwrap();
    // The servo holds 6 mm of tendon travel (free bending, ~1000 µε).
    let shared = SharedRig::new(rig, |_t: u64| 6.0 / 2.0 * 4096.0, StepConfig::default());
    let source = RigStrain::new(shared.clone());
    let config = SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz: 200.0,
        ..SimConfig::default()
    };
    let server = SimServer::spawn(config, source.clone()).await.unwrap();
    source.attach(server.handle());
    let mut client = Client::connect(
        &server.local_addr().to_string(),
        ClientConfig {
            lossless_capacity: Some(1024),
            ..ClientConfig::default()
        },
    );
    let mut rx = client.take_lossless().unwrap();
    let mut frames = Vec::new();
    tokio::time::timeout(Duration::from_secs(30), async {
        while frames.len() < 20 {
            if let Some(ClientEvent::Measurement(r)) = rx.recv().await {
                frames.push(r);
            }
        }
    })
    .await
    .expect("20 measurements within 30 s");
    let m = &frames.last().unwrap().measurement;
    assert_eq!(m.data.len(), 263);
    assert_eq!(m.quality.len(), 263);
    let finite: Vec<f32> = m.data.iter().copied().filter(|v| v.is_finite()).collect();
    assert!(finite.len() > 250);
    let mean = finite.iter().sum::<f32>() / finite.len() as f32;
    // δ·Δl/(d·L) = 0.16 · 6/(5.5·170) ≈ 1027 µε, less the axial term and drift.
    assert!((800.0..1200.0).contains(&mean), "mean strain {mean}");
    assert!(shared.stats().steps >= 1);
    server.abort();
}
