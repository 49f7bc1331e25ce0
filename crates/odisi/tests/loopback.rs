//! The client against the simulated interrogator over real loopback TCP, and the client's
//! reconnect and backlog behaviour over scripted in-memory streams with paused time.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use odisi::{
    Client, ClientConfig, ClientEvent, Connector, CrcMode, Defect, Message, Profile, ProfileSource,
    SensorLayout, SimConfig, SimServer, SystemStatus, encode_frame,
};
use tokio::io::{AsyncWriteExt, DuplexStream};
use tokio::sync::mpsc;
use tokio::time::timeout;

const LONG: Duration = Duration::from_secs(20);

async fn sim(rate_hz: f64, profile: Profile) -> SimServer {
    let config = SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz,
        metadata_period: Duration::from_millis(500),
        ..SimConfig::default()
    };
    SimServer::spawn(config, ProfileSource::new(SensorLayout::robot(), profile))
        .await
        .unwrap()
}

fn lossless_config(cap: usize) -> ClientConfig {
    ClientConfig {
        lossless_capacity: Some(cap),
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(200),
        ..ClientConfig::default()
    }
}

/// Next event matching `pred`, failing after LONG.
async fn next_matching(
    rx: &mut mpsc::Receiver<ClientEvent>,
    seen: &mut Vec<ClientEvent>,
    pred: impl Fn(&ClientEvent) -> bool,
) -> ClientEvent {
    timeout(LONG, async {
        loop {
            let ev = rx.recv().await.expect("client stopped");
            seen.push(ev.clone());
            if pred(&ev) {
                return ev;
            }
        }
    })
    .await
    .unwrap_or_else(|_| {
        panic!(
            "timed out; seen: {:#?}",
            &seen[seen.len().saturating_sub(8)..]
        )
    })
}

fn is_measurement(ev: &ClientEvent) -> bool {
    matches!(ev, ClientEvent::Measurement(_))
}

fn seq(ev: &ClientEvent) -> u32 {
    match ev {
        ClientEvent::Measurement(r) => r.measurement.sequence,
        other => panic!("not a measurement: {other:?}"),
    }
}

#[tokio::test]
async fn client_receives_ack_metadata_and_measurements_with_positions() {
    let server = sim(200.0, Profile::Constant(42.5)).await;
    let mut client = Client::connect(&server.local_addr().to_string(), lossless_config(4096));
    let mut rx = client.take_lossless().unwrap();
    let mut seen = Vec::new();
    next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Connected {
                down_for_ns: None,
                ..
            }
        )
    })
    .await;
    next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Acknowledged { .. })
    })
    .await;
    let ClientEvent::Metadata {
        metadata: md,
        host_time_ns,
    } = next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Metadata { .. })
    })
    .await
    else {
        unreachable!()
    };
    assert_eq!(md.status, Some(SystemStatus::Measuring));
    assert_eq!(md.sensor(1).unwrap().gauge_count(), Ok(Some(263)));
    assert!(host_time_ns > 1_600_000_000_000_000_000);
    let mut last = None;
    for _ in 0..20 {
        let ev = next_matching(&mut rx, &mut seen, is_measurement).await;
        let ClientEvent::Measurement(r) = &ev else {
            unreachable!()
        };
        assert_eq!(r.measurement.data.len(), 263);
        assert!(r.measurement.data.iter().all(|&v| v == 42.5));
        assert_eq!(r.checksum_ok, Some(true));
        assert!(r.host_time_ns > 1_600_000_000_000_000_000);
        if let Some(prev) = last {
            assert_eq!(r.measurement.sequence, prev + 1u32, "lossless and in order");
        }
        last = Some(r.measurement.sequence);
        let pos = r.gauge_positions_mm(&md).unwrap();
        assert_eq!(pos.len(), 263);
        assert!((pos[262] - 262.0 * 0.65).abs() < 1e-9);
    }
    // Newest-only view of channel 1 holds a recent measurement; other channels none.
    let newest = client.newest(1).unwrap();
    let latest = newest.borrow().clone().unwrap();
    assert!(latest.measurement.sequence >= last.unwrap());
    assert!(client.newest(2).unwrap().borrow().is_none());
    assert!(client.newest(0).is_none() && client.newest(9).is_none());
    assert!(client.metadata().borrow().is_some());
    let stats = client.stats();
    assert_eq!(stats.decoder.defects(), 0, "{stats:?}");
    assert_eq!(stats.connections, 1);
    assert!(
        !seen.iter().any(|e| matches!(e, ClientEvent::Defect { .. })),
        "no defects on a clean stream"
    );
    server.abort();
}

#[tokio::test]
async fn simulator_faults_show_up_as_typed_defects() {
    let server = sim(200.0, Profile::Constant(1.0)).await;
    let h = server.handle();
    let mut client = Client::connect(&server.local_addr().to_string(), lossless_config(8192));
    let mut rx = client.take_lossless().unwrap();
    let mut seen = Vec::new();
    next_matching(&mut rx, &mut seen, is_measurement).await;

    // NaN gauges.
    h.set_nan_gauges(vec![0, 100, 262]);
    let ev = next_matching(
        &mut rx,
        &mut seen,
        |e| matches!(e, ClientEvent::Measurement(r) if r.measurement.data[100].is_nan()),
    )
    .await;
    let ClientEvent::Measurement(r) = ev else {
        unreachable!()
    };
    assert!(r.measurement.data[0].is_nan() && r.measurement.data[262].is_nan());
    assert_eq!(r.measurement.data.iter().filter(|v| v.is_nan()).count(), 3);
    h.set_nan_gauges(vec![]);

    // Empty frames: skipped and reported, no sequence gap.
    h.send_empty_frames(2);
    for _ in 0..2 {
        next_matching(&mut rx, &mut seen, |e| {
            matches!(
                e,
                ClientEvent::Defect {
                    defect: Defect::EmptyData { channel: 1, .. },
                    ..
                }
            )
        })
        .await;
    }

    // Skipped sequence numbers.
    h.skip_sequence(5);
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Defect {
                defect: Defect::SequenceGap { .. },
                ..
            }
        )
    })
    .await;
    let ClientEvent::Defect {
        defect:
            Defect::SequenceGap {
                expected,
                got,
                missing,
                ..
            },
        ..
    } = ev
    else {
        unreachable!()
    };
    assert_eq!((missing, got.wrapping_sub(expected)), (5, 5));

    // Bad checksum: reported, delivered by default.
    h.corrupt_checksum(1);
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Defect {
                defect: Defect::ChecksumMismatch { .. },
                ..
            }
        )
    })
    .await;
    let ClientEvent::Defect {
        defect:
            Defect::ChecksumMismatch {
                expected,
                computed,
                delivered,
                mode,
            },
        ..
    } = ev
    else {
        unreachable!()
    };
    assert_eq!(expected ^ computed, 0x5A5A);
    assert!(delivered);
    assert_eq!(mode, CrcMode::ArcWithCrlf);

    // Truncated message: dropped and reported; the next one arrives; one sequence missing.
    h.truncate_messages(1);
    next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Defect {
                defect: Defect::TruncatedMessage { .. },
                ..
            }
        )
    })
    .await;
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Defect {
                defect: Defect::SequenceGap { .. },
                ..
            }
        )
    })
    .await;
    assert!(matches!(
        ev,
        ClientEvent::Defect {
            defect: Defect::SequenceGap { missing: 1, .. },
            ..
        }
    ));
    next_matching(&mut rx, &mut seen, is_measurement).await;

    // Tare.
    h.send_tare();
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Tare { .. })
    })
    .await;
    let ClientEvent::Tare { tare, .. } = ev else {
        unreachable!()
    };
    assert_eq!((tare.channel, tare.data.len()), (1, 263));

    // Stopped: a metadata message says so at once and measurements stop.
    h.set_status(SystemStatus::Stopped);
    next_matching(
        &mut rx,
        &mut seen,
        |e| matches!(e, ClientEvent::Metadata { metadata, .. } if metadata.status == Some(SystemStatus::Stopped)),
    )
    .await;
    let sent = h.stats().measurements;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(
        h.stats().measurements <= sent + 1,
        "no measurements while stopped"
    );
    h.set_status(SystemStatus::Measuring);
    next_matching(&mut rx, &mut seen, is_measurement).await;

    let s = client.stats().decoder;
    assert_eq!(s.empty_data, 2);
    assert!(
        s.sequence_gaps >= 2 && s.truncated == 1 && s.checksum_mismatch == 1,
        "{s:?}"
    );
    assert_eq!(h.stats().partial_writes, 0, "one write per message");
    server.abort();
}

#[tokio::test]
async fn dropped_connection_reconnects_and_reports_the_gap() {
    let server = sim(200.0, Profile::Constant(1.0)).await;
    let h = server.handle();
    let mut client = Client::connect(&server.local_addr().to_string(), lossless_config(8192));
    let mut rx = client.take_lossless().unwrap();
    let mut seen = Vec::new();
    let before = seq(&next_matching(&mut rx, &mut seen, is_measurement).await);
    h.drop_connection();
    next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Disconnected { .. })
    })
    .await;
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Connected { .. })
    })
    .await;
    let ClientEvent::Connected { down_for_ns, .. } = ev else {
        unreachable!()
    };
    assert!(down_for_ns.is_some());
    next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Acknowledged { .. })
    })
    .await;
    // The interrogator kept counting: the first measurement after the gap says how many were
    // missed.
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(
            e,
            ClientEvent::Defect {
                defect: Defect::SequenceGap { .. },
                ..
            }
        ) || is_measurement(e)
    })
    .await;
    let after = seq(&next_matching(&mut rx, &mut seen, is_measurement).await);
    assert!(after > before);
    if let ClientEvent::Defect {
        defect: Defect::SequenceGap { missing, .. },
        ..
    } = ev
    {
        assert!(missing >= 1);
    }
    assert_eq!(client.stats().connections, 2);
    assert_eq!(h.stats().connections, 2);
    server.abort();
}

#[tokio::test]
async fn stalled_stream_is_detected_and_reopened() {
    let server = sim(200.0, Profile::Constant(1.0)).await;
    let h = server.handle();
    let config = ClientConfig {
        stall_timeout: Duration::from_millis(300),
        ..lossless_config(8192)
    };
    let mut client = Client::connect(&server.local_addr().to_string(), config);
    let mut rx = client.take_lossless().unwrap();
    let mut seen = Vec::new();
    next_matching(&mut rx, &mut seen, is_measurement).await;
    h.stall_for(Duration::from_secs(2));
    let ev = next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Disconnected { .. })
    })
    .await;
    let ClientEvent::Disconnected { reason, .. } = ev else {
        unreachable!()
    };
    assert!(reason.contains("stall"), "{reason}");
    assert_eq!(client.stats().stalls, 1);
    // The simulator serves the next client once the stalled connection closes.
    next_matching(&mut rx, &mut seen, |e| {
        matches!(e, ClientEvent::Connected { .. })
    })
    .await;
    server.abort();
}

// ---------------------------------------------------------------------------------------
// Scripted connections (in-memory, paused time)
// ---------------------------------------------------------------------------------------

enum Step {
    Fail,
    Stream(DuplexStream),
}

#[derive(Clone)]
struct Scripted(Arc<Mutex<VecDeque<Step>>>);

impl Connector for Scripted {
    type Stream = DuplexStream;
    fn connect(
        &mut self,
    ) -> impl std::future::Future<Output = std::io::Result<DuplexStream>> + Send {
        let step = self.0.lock().unwrap().pop_front();
        async move {
            match step {
                Some(Step::Stream(s)) => Ok(s),
                Some(Step::Fail) => Err(std::io::Error::new(
                    std::io::ErrorKind::ConnectionRefused,
                    "refused",
                )),
                None => std::future::pending().await,
            }
        }
    }
}

fn measurement_frame(seq: u32) -> Vec<u8> {
    let m = odisi::Measurement {
        channel: 1,
        sequence: seq,
        version: 2,
        data: vec![seq as f32; 263],
        quality: vec![1.0; 263],
        ..odisi::Measurement::default()
    };
    let mut out = Vec::new();
    encode_frame(&Message::Measurement(m), CrcMode::ArcWithCrlf, &mut out);
    out
}

#[tokio::test(start_paused = true)]
async fn reconnect_backoff_doubles_and_is_capped() {
    let mut steps: VecDeque<Step> = (0..6).map(|_| Step::Fail).collect();
    let (client_end, mut server_end) = tokio::io::duplex(1 << 16);
    steps.push_back(Step::Stream(client_end));
    let config = ClientConfig {
        lossless_capacity: Some(64),
        backoff_initial: Duration::from_millis(100),
        backoff_max: Duration::from_millis(1000),
        ..ClientConfig::default()
    };
    let mut client = Client::with_connector(Scripted(Arc::new(Mutex::new(steps))), config);
    let mut rx = client.take_lossless().unwrap();
    let mut delays = Vec::new();
    loop {
        match timeout(LONG, rx.recv()).await.unwrap().unwrap() {
            ClientEvent::ConnectFailed {
                attempt,
                retry_in,
                error,
            } => {
                assert_eq!(attempt as usize, delays.len() + 1);
                assert!(error.contains("refused"));
                delays.push(retry_in.as_millis());
            }
            ClientEvent::Connected {
                failed_attempts, ..
            } => {
                assert_eq!(failed_attempts, 6);
                break;
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(delays, vec![100, 200, 400, 800, 1000, 1000]);
    server_end.write_all(&measurement_frame(7)).await.unwrap();
    let ev = timeout(LONG, rx.recv()).await.unwrap().unwrap();
    assert_eq!(seq(&ev), 7);
}

#[tokio::test(start_paused = true)]
async fn slow_lossless_consumer_never_blocks_the_reader() {
    let (client_end, mut server_end) = tokio::io::duplex(1 << 20);
    let steps = VecDeque::from([Step::Stream(client_end), Step::Fail]);
    let config = ClientConfig {
        lossless_capacity: Some(16),
        backoff_initial: Duration::from_millis(100),
        ..ClientConfig::default()
    };
    let mut client = Client::with_connector(Scripted(Arc::new(Mutex::new(steps))), config);
    let mut rx = client.take_lossless().unwrap();
    let newest = client.newest(1).unwrap();
    // 200 frames while nobody reads the lossless queue.
    for s in 0..200 {
        server_end.write_all(&measurement_frame(s)).await.unwrap();
    }
    drop(server_end);
    // The newest-only view reaches the last frame although the queue is full.
    let mut w = newest.clone();
    timeout(
        LONG,
        w.wait_for(|m| m.as_ref().is_some_and(|r| r.measurement.sequence == 199)),
    )
    .await
    .unwrap()
    .unwrap();
    // Drain: measurements delivered plus drops reported add up to everything emitted.
    let mut measurements = 0u64;
    let mut reported = 0u64;
    let mut other = 0u64;
    loop {
        match timeout(LONG, rx.recv()).await.unwrap().unwrap() {
            ClientEvent::Measurement(_) => measurements += 1,
            ClientEvent::Overflow { dropped } => reported += dropped,
            ClientEvent::ConnectFailed { .. } => {
                other += 1;
                break;
            }
            _ => other += 1,
        }
    }
    let stats = client.stats();
    assert_eq!(stats.decoder.measurements, 200);
    assert_eq!(stats.lossless_dropped, reported, "every drop is reported");
    assert!(reported > 0);
    // Connected + 200 measurements + Disconnected + ConnectFailed were emitted.
    assert_eq!(measurements + reported + other, 203);
}
