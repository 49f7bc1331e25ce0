//! The driver against the simulated gauge (in-memory pipe, paused tokio time) and a scripted gauge.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use common::*;
use gauge::codec::Mode;
use gauge::sim::{AckStyle, ConstantForce, SettableForce, SimConfig, SimIdentity};
use gauge::{
    Command, DriverConfig, DriverError, Gauge, GaugeErrorCode, GaugeSign, HealthState, Polarity,
    PollRate, PushLoads, Unit,
};

fn latency(ms: u64) -> SimConfig {
    SimConfig {
        reply_latency: Duration::from_millis(ms),
        ..quiet_sim()
    }
}

#[tokio::test(start_paused = true)]
async fn connect_checks_identity_and_applies_settings() {
    let sim = SimConfig {
        unit: Unit::PoundForce,
        filter_current: 5,
        mode: Mode::PeakCompression,
        identity: SimIdentity {
            serial: "1234567".into(),
            ..SimIdentity::default()
        },
        ..latency(1)
    };
    let config = DriverConfig {
        filter_current: Some(0),
        filter_displayed: Some(3),
        expected_model: Some("DFG55".into()),
        ..DriverConfig::default()
    };
    let (g, handle) = connect_sim(sim, ConstantForce(0.0), config).await.unwrap();
    let info = g.info();
    assert_eq!(info.model, "DFG55-10");
    assert_eq!(info.name.as_deref(), Some("DFG55"));
    assert_eq!(info.firmware.as_deref(), Some("1.00"));
    assert_eq!(info.serial.as_deref(), Some("1234567"));
    assert_eq!(info.unit, Unit::Newton);
    assert!(info.unit_in_reply);
    let list = info.settings.as_ref().unwrap();
    assert_eq!(list.unit, Some(Unit::Newton));
    assert_eq!(list.filter_current, Some(0));
    assert_eq!(list.filter_displayed, Some(3));
    assert_eq!(list.mode, Some(Mode::PeakCompression));
    let state = handle.state().unwrap();
    assert_eq!(state.unit, Unit::Newton);
    assert_eq!(state.filter_current, 0);
    assert_eq!(state.filter_displayed, 3);
    assert_eq!(info.first_reading.as_ref().unwrap().raw, "0.000 N");
}

#[tokio::test(start_paused = true)]
async fn zero_on_connect_removes_the_bias() {
    let sim = SimConfig {
        bias_n: 0.35,
        ..latency(1)
    };
    let (g, _) = connect_sim(sim.clone(), ConstantForce(0.0), DriverConfig::default())
        .await
        .unwrap();
    assert_eq!(g.info().first_reading.as_ref().unwrap().force_n, 0.0);
    let no_zero = DriverConfig {
        zero_on_connect: false,
        ..DriverConfig::default()
    };
    let (g, _) = connect_sim(sim, ConstantForce(0.0), no_zero).await.unwrap();
    assert_eq!(g.info().first_reading.as_ref().unwrap().force_n, 0.35);
}

#[tokio::test(start_paused = true)]
async fn wrong_model_is_refused() {
    let config = DriverConfig {
        expected_model: Some("M5-2".into()),
        ..DriverConfig::default()
    };
    let err = connect_sim(latency(1), ConstantForce(0.0), config)
        .await
        .err()
        .unwrap();
    assert!(
        matches!(&err, DriverError::WrongModel { expected, got } if expected == "M5-2" && got == "DFG55-10"),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn every_ack_style_is_accepted() {
    for ack in [
        AckStyle::Silent,
        AckStyle::EmptyLine,
        AckStyle::Text("R".into()),
    ] {
        let sim = SimConfig {
            ack: ack.clone(),
            bias_n: 0.2,
            ..latency(1)
        };
        let (g, handle) = connect_sim(sim, ConstantForce(1.0), DriverConfig::default())
            .await
            .unwrap_or_else(|e| panic!("{ack:?}: {e}"));
        assert_eq!(g.info().model, "DFG55-10", "{ack:?}");
        // Zero took the bias and the 1 N load as tare.
        assert_eq!(handle.state().unwrap().tare_n, 1.2, "{ack:?}");
        let mut h = g.spawn();
        let r = h.readings.recv().await.unwrap();
        assert_eq!(r.raw, "0.000 N", "{ack:?}");
        let health = h.stop().await.unwrap();
        assert_eq!(health.parse_errors, 0, "{ack:?}");
        assert_eq!(health.stale, 0, "{ack:?}");
    }
}

#[tokio::test(start_paused = true)]
async fn readings_follow_the_source_in_newtons() {
    let src = SettableForce::new(0.0);
    let (mut h, _) = spawn_sim(latency(1), src.clone(), DriverConfig::default()).await;
    src.set(1.2344);
    let mut seen = None;
    for _ in 0..20 {
        let r = h.readings.recv().await.unwrap();
        if r.raw == "1.234 N" {
            seen = Some(r);
            break;
        }
    }
    let r = seen.expect("reading of the new force");
    assert_eq!(r.force_n, 1.234);
    assert_eq!(r.unit, Unit::Newton);
    assert!(r.host_time_ns > EPOCH_NS);
    // Latency 1 ms in the simulator, so the round trip is at least that.
    assert!(r.latency_ns() >= 1_000_000, "{}", r.latency_ns());
    h.stop().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn polarity_options_give_push_positive() {
    // (gauge prints, mounting, source compression) → expected force_n
    let cases = [
        (
            GaugeSign::CompressionPositive,
            PushLoads::Compression,
            0.5,
            0.5,
        ),
        (GaugeSign::TensionPositive, PushLoads::Compression, 0.5, 0.5),
        (
            GaugeSign::CompressionPositive,
            PushLoads::Tension,
            -0.5,
            0.5,
        ),
        (GaugeSign::TensionPositive, PushLoads::Tension, -0.5, 0.5),
        (
            GaugeSign::CompressionPositive,
            PushLoads::Compression,
            -0.25,
            -0.25,
        ),
        (GaugeSign::Omitted, PushLoads::Compression, -0.25, 0.25),
    ];
    for (sign, push, source, expected) in cases {
        let sim = SimConfig { sign, ..latency(1) };
        let config = DriverConfig {
            polarity: Polarity { gauge: sign, push },
            zero_on_connect: false,
            ..DriverConfig::default()
        };
        let (g, _) = connect_sim(sim, ConstantForce(source), config)
            .await
            .unwrap();
        let r = g.info().first_reading.clone().unwrap();
        assert_eq!(
            r.force_n, expected,
            "{sign:?} {push:?} {source} ({})",
            r.raw
        );
    }
}

#[tokio::test(start_paused = true)]
async fn numeric_only_and_other_units_convert() {
    // Numeric-only replies are in the unit the driver selected.
    let sim = SimConfig {
        with_unit: false,
        ..latency(1)
    };
    let config = DriverConfig {
        zero_on_connect: false,
        ..DriverConfig::default()
    };
    let (g, _) = connect_sim(sim, ConstantForce(2.5), config.clone())
        .await
        .unwrap();
    assert!(!g.info().unit_in_reply);
    let r = g.info().first_reading.clone().unwrap();
    assert_eq!((r.raw.as_str(), r.force_n), ("2.500", 2.5));

    // Leaving the gauge in its own unit: replies are converted exactly.
    for unit in Unit::ALL {
        let sim = SimConfig { unit, ..latency(1) };
        let config = DriverConfig {
            unit: None,
            ..config.clone()
        };
        let (g, _) = connect_sim(sim, ConstantForce(1.0), config).await.unwrap();
        let r = g.info().first_reading.clone().unwrap();
        assert_eq!(r.unit, unit);
        let (number, token) = r.raw.split_once(' ').unwrap();
        assert_eq!(token, unit.token());
        let exact = gauge::Decimal::parse(number).unwrap().to_newtons(unit);
        assert_eq!(r.force_n, exact, "{}", r.raw);
        let (step, _) = gauge::sim::Capacity::DFG55_10N.step(unit);
        let half_step_n = step * unit.newtons_per_unit() / 2.0;
        assert!(
            (r.force_n - 1.0).abs() <= half_step_n + 1e-12,
            "{}: {} N",
            r.raw,
            r.force_n
        );
    }
}

#[tokio::test(start_paused = true)]
async fn fixed_rate_polls_on_schedule_and_every_reading_reaches_the_recorder() {
    let config = DriverConfig {
        poll: PollRate::Hz(20.0),
        ..DriverConfig::default()
    };
    let (mut h, sim) = spawn_sim(latency(2), ConstantForce(0.1), config).await;
    let start = tokio::time::Instant::now();
    let mut last_seq = 0;
    let mut times = Vec::new();
    for _ in 0..40 {
        let r = h.readings.recv().await.unwrap();
        assert_eq!(r.seq, last_seq + 1, "no poll lost");
        last_seq = r.seq;
        times.push(r.request_time_ns);
    }
    let elapsed = start.elapsed();
    // 40 polls at 20 Hz: 39 periods after the first, which is sent at once.
    assert!(
        elapsed >= Duration::from_millis(1950) && elapsed <= Duration::from_millis(2000),
        "{elapsed:?}"
    );
    for w in times.windows(2) {
        assert_eq!(w[1] - w[0], 50_000_000, "poll spacing");
    }
    let newest = h.newest.borrow().clone().unwrap();
    assert_eq!(newest.seq, last_seq);
    let health = h.stop().await.unwrap();
    assert_eq!(health.readings, 40);
    assert_eq!(health.dropped, 0);
    assert_eq!(health.timeouts, 0);
    assert_eq!(health.state, HealthState::Stopped);
    assert_eq!(health.stop_reason.as_deref(), Some("stop requested"));
    // Connect sends RM RN RV RS, N, Z, LIST and one ?C; then the 40 polls.
    assert!(sim.stats().commands >= 48, "{:?}", sim.stats());
}

#[tokio::test(start_paused = true)]
async fn a_full_channel_drops_and_counts_but_newest_keeps_up() {
    let config = DriverConfig {
        readings_capacity: 4,
        ..DriverConfig::default()
    };
    let (mut h, _) = spawn_sim(latency(1), ConstantForce(0.1), config).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let health = h.health.borrow().clone();
    assert!(health.readings > 50, "{health:?}");
    assert_eq!(health.dropped, health.readings - 4, "{health:?}");
    let newest = h.newest.borrow().clone().unwrap();
    assert_eq!(newest.seq, health.readings);
    // The four kept are the first four.
    for seq in 1..=4 {
        assert_eq!(h.readings.recv().await.unwrap().seq, seq);
    }
    h.stop().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn zero_and_queries_between_polls() {
    let src = SettableForce::new(0.0);
    let (mut h, sim) = spawn_sim(latency(1), src.clone(), DriverConfig::default()).await;
    src.set(0.75);
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert_eq!(h.newest.borrow().as_ref().unwrap().force_n, 0.75);
    h.zero().await.unwrap();
    assert!((sim.state().unwrap().tare_n - 0.75).abs() < 1e-12);
    // Readings after the zero read 0.
    while let Ok(r) = h.readings.try_recv() {
        let _ = r;
    }
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert_eq!(h.newest.borrow().as_ref().unwrap().force_n, 0.0);
    let peak = h
        .command(Command::Read(gauge::codec::ReadingKind::PeakCompression))
        .await;
    assert_eq!(peak.unwrap().as_deref(), Some("0.000 N"));
    let err = h.command(Command::Memory).await.unwrap_err();
    assert!(
        matches!(
            err,
            DriverError::BadReply {
                source: gauge::ReplyError::Gauge {
                    code: GaugeErrorCode::NotApplicable
                },
                ..
            }
        ),
        "MEM is *11 on the simulator: {err}"
    );
    let health = h.stop().await.unwrap();
    assert_eq!(
        health.parse_errors + health.stale + health.timeouts,
        0,
        "{health:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn setting_not_applied_is_an_error() {
    // A gauge that ignores `N` and stays in lbF.
    let port = scripted(|cmd| match cmd {
        "RM" => Some("DFG55-10".into()),
        "RN" | "RV" | "RS" => Some("x".into()),
        "LIST" => Some("V1.00;LBF;CUR;FLTC0;FLTP0;AOUT00;AOFF0;FULL;MIT;POL;B0".into()),
        "?C" => Some("0.0000 lbF".into()),
        _ => None,
    });
    let err = Gauge::connect(port, DriverConfig::default(), clock())
        .await
        .err()
        .unwrap();
    assert!(
        matches!(&err, DriverError::SettingNotApplied { setting: "unit", wanted, got } if wanted == "N" && got == "lbF"),
        "{err}"
    );

    // Without LIST the unit of the first reply is checked.
    let port = scripted(|cmd| match cmd {
        "RM" => Some("DFG55-10".into()),
        "RN" | "RV" | "RS" | "LIST" => Some("*10".into()),
        "?C" => Some("0.0000 lbF".into()),
        _ => None,
    });
    let err = Gauge::connect(port, DriverConfig::default(), clock())
        .await
        .err()
        .unwrap();
    assert!(
        matches!(
            &err,
            DriverError::SettingNotApplied {
                setting: "unit",
                ..
            }
        ),
        "{err}"
    );

    // A filter that did not take.
    let port = scripted(basic_script(|| "0.000 N".into()));
    let config = DriverConfig {
        filter_current: Some(4),
        ..DriverConfig::default()
    };
    let err = Gauge::connect(port, config, clock()).await.err().unwrap();
    assert!(
        matches!(&err, DriverError::SettingNotApplied { setting: "current filter", wanted, got } if wanted == "4" && got == "0"),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn rejected_setting_and_missing_identity_fields() {
    let port = scripted(|cmd| match cmd {
        "RM" => Some("DFG55-10".into()),
        "RN" | "RV" | "RS" => Some("*10".into()),
        "N" => Some("*10".into()),
        _ => None,
    });
    let err = Gauge::connect(port, DriverConfig::default(), clock())
        .await
        .err()
        .unwrap();
    assert!(
        matches!(&err, DriverError::Rejected { command, code: GaugeErrorCode::IllegalCommand } if command == "N"),
        "{err}"
    );

    // RN/RV/RS unsupported and LIST unsupported: connect still works.
    let port = scripted(|cmd| match cmd {
        "RM" => Some("DFG55-10".into()),
        "?C" => Some("0.012 N".into()),
        _ => Some("*10".into()),
    });
    let config = DriverConfig {
        zero_on_connect: false,
        unit: None,
        ..DriverConfig::default()
    };
    let g = Gauge::connect(port, config, clock()).await.unwrap();
    assert_eq!(g.info().name, None);
    assert_eq!(g.info().serial, None);
    assert_eq!(g.info().settings, None);
    assert_eq!(g.info().first_reading.as_ref().unwrap().force_n, 0.012);
}

#[tokio::test(start_paused = true)]
async fn nothing_on_the_line_fails_connect_with_no_reply() {
    let port = scripted(|_| None);
    let err = Gauge::connect(port, DriverConfig::default(), clock())
        .await
        .err()
        .unwrap();
    assert!(
        matches!(&err, DriverError::NoReply { command, .. } if command == "RM"),
        "{err}"
    );
}

#[tokio::test(start_paused = true)]
async fn invalid_configuration_is_refused() {
    for config in [
        DriverConfig {
            poll: PollRate::Hz(0.0),
            ..DriverConfig::default()
        },
        DriverConfig {
            filter_current: Some(11),
            ..DriverConfig::default()
        },
        DriverConfig {
            capacity_n: -1.0,
            ..DriverConfig::default()
        },
    ] {
        let port = scripted(basic_script(|| "0.000 N".into()));
        let err = Gauge::connect(port, config, clock()).await.err().unwrap();
        assert!(matches!(err, DriverError::Config(_)), "{err}");
    }
}

#[tokio::test(start_paused = true)]
async fn a_zero_during_polling_does_not_flag_the_gauge_stale() {
    let config = DriverConfig {
        poll: PollRate::Hz(20.0),
        ..DriverConfig::default()
    };
    let (mut h, sim) = spawn_sim(latency(1), ConstantForce(0.4), config).await;
    let mut watch = h.health.clone();
    let watcher = tokio::spawn(async move {
        let mut states = Vec::new();
        while watch.changed().await.is_ok() {
            let s = watch.borrow_and_update().state;
            states.push(s);
            if s == HealthState::Stopped {
                break;
            }
        }
        states
    });
    for _ in 0..5 {
        tokio::time::sleep(Duration::from_millis(130)).await;
        h.zero().await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    h.stop().await.unwrap();
    let states = watcher.await.unwrap();
    assert!(!states.contains(&HealthState::Stale), "{states:?}");
    assert!(sim.stats().commands > 20);
}

#[tokio::test(start_paused = true)]
async fn a_gauge_that_streams_unasked_fails_connect() {
    use tokio::io::AsyncWriteExt;
    let (port, mut fake) = tokio::io::duplex(4096);
    tokio::spawn(async move {
        loop {
            if fake.write_all(b"0.000 N\r\n").await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    });
    let start = tokio::time::Instant::now();
    let err = Gauge::connect(port, DriverConfig::default(), clock())
        .await
        .err()
        .unwrap();
    assert!(
        matches!(&err, DriverError::Unsolicited { lines, .. } if *lines > 100),
        "{err}"
    );
    assert!(start.elapsed() <= gauge::driver::CONNECT_QUIET_LIMIT + Duration::from_millis(1));
}
