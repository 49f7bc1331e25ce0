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

/// Sequence numbers of the first `n` measurements from a rig that misses half its frames.
async fn sequences(missed_frames: bool, n: usize) -> Vec<u32> {
    let mut params = RigParams::default();
    params.odisi.missed_frame_prob = 0.5;
    let rig = Rig::new(params, 9).unwrap();
    let shared = SharedRig::new(rig, |_t: u64| 0.0, StepConfig::default());
    let source = RigStrain::new(shared).with_missed_frames(missed_frames);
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
    let mut seqs = Vec::new();
    tokio::time::timeout(Duration::from_secs(30), async {
        while seqs.len() < n {
            if let Some(ClientEvent::Measurement(r)) = rx.recv().await {
                seqs.push(r.measurement.sequence);
            }
        }
    })
    .await
    .expect("measurements within 30 s");
    server.abort();
    seqs
}

#[tokio::test]
async fn missed_frames_skip_sequence_numbers_only_when_asked() {
    let gaps = |s: &[u32]| {
        s.windows(2)
            .filter(|w| w[1] != w[0].wrapping_add(1))
            .count()
    };
    let passed = sequences(true, 20).await;
    assert!(gaps(&passed) > 0, "no gaps in {passed:?}");
    let contiguous = sequences(false, 20).await;
    assert_eq!(gaps(&contiguous), 0, "gaps in {contiguous:?}");
}
