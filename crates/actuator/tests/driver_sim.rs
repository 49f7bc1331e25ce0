//! The driver against the simulated XM430 (in-memory stream, paused time: instant and
//! deterministic).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use actuator::control_table::{self as ct, Model};
use actuator::driver::{DriverConfig, Error, HomingConfig};
use actuator::protocol::DeviceError;
use actuator::sim::SimConfig;
use common::{rig, rig_with, run_for};

#[tokio::test(start_paused = true)]
async fn bring_up_sets_extended_position_and_profile() {
    let (mut dxl, sim) = rig();
    let info = dxl.bring_up().await.unwrap();
    assert_eq!(info.model_number, 1020);
    let s = sim.snapshot();
    assert_eq!(s.operating_mode, 4);
    assert!(s.torque_enabled);
    assert_eq!(s.profile_velocity, 50);
    assert_eq!(s.profile_acceleration, 10);
    assert_eq!(dxl.read_item(&ct::OPERATING_MODE).await.unwrap(), 4);
}

#[tokio::test(start_paused = true)]
async fn bring_up_refuses_an_unexpected_model() {
    let cfg = DriverConfig {
        expected_models: vec![Model::W210],
        ..DriverConfig::default()
    };
    let (mut dxl, sim) = rig_with(cfg, SimConfig::default());
    let e = dxl.bring_up().await.unwrap_err();
    assert!(matches!(e, Error::ModelMismatch { found: 1020, .. }), "{e}");
    assert!(!sim.snapshot().torque_enabled);
}

#[tokio::test(start_paused = true)]
async fn moves_in_mm_after_homing_and_reports_state() {
    let (mut dxl, sim) = rig();
    dxl.bring_up().await.unwrap();
    assert!(matches!(dxl.move_to_mm(1.0).await, Err(Error::NotHomed)));
    let home = dxl.set_home_here().await.unwrap();
    assert_eq!(home, 0);
    // Default lead 4 mm/rev: 5 mm = 1.25 rev = 5120 ticks.
    assert_eq!(dxl.move_to_mm(5.0).await.unwrap(), 5120);
    run_for(200).await;
    let s = dxl.state().await.unwrap();
    assert!(s.moving);
    assert!(s.velocity_mm_s > 0.0);
    assert!(s.ticks > 0 && s.ticks < 5120);
    assert_eq!(s.moving_status & 0x02, 0x02);
    run_for(30_000).await;
    let s = dxl.state().await.unwrap();
    assert!(!s.moving);
    assert_eq!(s.ticks, 5120);
    assert!((s.position_mm.unwrap() - 5.0).abs() < 1e-9);
    assert_eq!(sim.snapshot().present_position_ticks, 5120);
    // Present Current follows the load the rig sets.
    sim.set_load_current_ma(269.0);
    let f = dxl.poll().await.unwrap();
    assert_eq!(f.current_raw, 100);
    assert_eq!(f.ticks, 5120);
}

#[tokio::test(start_paused = true)]
async fn travel_limits_are_enforced_before_the_wire() {
    let (mut dxl, sim) = rig();
    dxl.bring_up().await.unwrap();
    dxl.set_home_here().await.unwrap();
    let before = sim.snapshot().instructions_received;
    for mm in [25.0, -3.0, f64::NAN, f64::INFINITY] {
        let e = dxl.move_to_mm(mm).await.unwrap_err();
        assert!(matches!(e, Error::OutsideTravel { .. }), "{mm}: {e}");
    }
    assert_eq!(
        sim.snapshot().instructions_received,
        before,
        "nothing was sent"
    );
    assert_eq!(sim.snapshot().goal_position_ticks, 0);
}

#[tokio::test(start_paused = true)]
async fn eeprom_write_with_torque_on_is_a_typed_device_error() {
    let (mut dxl, _sim) = rig();
    dxl.bring_up().await.unwrap();
    let e = dxl.write_item(&ct::OPERATING_MODE, 3).await.unwrap_err();
    assert!(
        matches!(
            e,
            Error::Device {
                id: 1,
                instruction: 0x03,
                error: DeviceError::Access
            }
        ),
        "{e}"
    );
    // Still usable afterwards.
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
}

#[tokio::test(start_paused = true)]
async fn transient_corruption_and_silence_are_retried() {
    let (dxl, sim) = rig();
    sim.inject(actuator::sim::Fault::CorruptReply(2));
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
    sim.inject(actuator::sim::Fault::NoReply(3));
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
}

#[tokio::test(start_paused = true)]
async fn homing_against_a_stop() {
    let (mut dxl, sim) = rig();
    dxl.bring_up().await.unwrap();
    // A mechanical stop 2000 ticks below the power-up position: the rig's load jumps there.
    let watcher = {
        let sim = sim.clone();
        tokio::spawn(async move {
            loop {
                let s = sim.snapshot();
                sim.set_load_current_ma(if s.position_exact <= -2000.0 {
                    800.0
                } else {
                    0.0
                });
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        })
    };
    let report = dxl
        .home_against_stop(HomingConfig::default())
        .await
        .unwrap();
    assert!(
        report.stop_ticks <= -2000 && report.stop_ticks > -2200,
        "{report:?}"
    );
    // 1 mm back-off at 4 mm/rev = 1024 ticks.
    assert_eq!(report.home_ticks, report.stop_ticks + 1024);
    run_for(20_000).await;
    let s = dxl.state().await.unwrap();
    assert_eq!(s.ticks, report.home_ticks);
    assert!(s.position_mm.unwrap().abs() < 1e-9);
    assert_eq!(sim.snapshot().profile_velocity, 50, "profile restored");
    watcher.abort();
}

#[tokio::test(start_paused = true)]
async fn homing_fails_cleanly_without_a_stop() {
    let (mut dxl, sim) = rig();
    dxl.bring_up().await.unwrap();
    let h = HomingConfig {
        max_travel_mm: 0.5,
        ..HomingConfig::default()
    };
    let e = dxl.home_against_stop(h).await.unwrap_err();
    assert!(matches!(e, Error::HomingFailed { .. }), "{e}");
    assert!(dxl.home_ticks().is_none());
    assert!(!sim.snapshot().moving);
}

#[tokio::test(start_paused = true)]
async fn return_delay_setting_is_applied() {
    let cfg = DriverConfig {
        return_delay_time: Some(0),
        ..DriverConfig::default()
    };
    let (mut dxl, _sim) = rig_with(cfg, SimConfig::default());
    dxl.bring_up().await.unwrap();
    assert_eq!(dxl.read_item(&ct::RETURN_DELAY_TIME).await.unwrap(), 0);
}

#[tokio::test(start_paused = true)]
async fn reply_timing_follows_baud_rate_and_return_delay() {
    let (dxl, sim) = rig();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    // Ping: 10 + 14 bytes at 57 600 baud = 4.167 ms, + 0.5 ms return delay (the paused clock
    // moves in whole milliseconds).
    let t0 = tokio::time::Instant::now();
    dxl.ping().await.unwrap();
    let e = ms(t0.elapsed());
    assert!((4.6..6.0).contains(&e), "{e} ms");
    // Read of 100 bytes: 14 + 111 bytes = 21.70 ms + 0.5 ms.
    let t0 = tokio::time::Instant::now();
    dxl.read(0, 100).await.unwrap();
    let e = ms(t0.elapsed());
    assert!((22.2..24.0).contains(&e), "{e} ms");
    // The servo switched to 1 Mbps (its Baud Rate item drives the timing) and no return delay:
    // 125 bytes take 1.25 ms.
    let t = sim.clock().now_ns();
    sim.with_core(|c| {
        c.write_item(t, &ct::BAUD_RATE, 3).unwrap();
        c.write_item(t, &ct::RETURN_DELAY_TIME, 0).unwrap();
    });
    let t0 = tokio::time::Instant::now();
    dxl.read(0, 100).await.unwrap();
    let e = ms(t0.elapsed());
    assert!((1.2..3.0).contains(&e), "{e} ms");
}

#[tokio::test(start_paused = true)]
async fn bring_up_arms_the_bus_watchdog_and_clears_an_expired_one() {
    let cfg = DriverConfig {
        bus_watchdog: Some(Duration::from_millis(100)),
        ..DriverConfig::default()
    };
    let (mut dxl, sim) = rig_with(cfg.clone(), SimConfig::default());
    dxl.bring_up().await.unwrap();
    assert_eq!(dxl.read_item(&ct::BUS_WATCHDOG).await.unwrap(), 5);
    dxl.set_home_here().await.unwrap();
    dxl.move_to_mm(10.0).await.unwrap();
    run_for(50).await;
    assert!(sim.snapshot().moving);
    // The host goes quiet: the servo stops on its own 100 ms after the last packet.
    run_for(200).await;
    let s = sim.snapshot();
    assert!(!s.moving, "{s:?}");
    assert!(s.torque_enabled);
    assert_eq!(s.bus_watchdog, -1);
    // Goal writes are refused until the error is cleared...
    let e = dxl.move_to_mm(10.0).await.unwrap_err();
    assert!(matches!(e, Error::WatchdogExpired { id: 1 }), "{e}");
    let e = dxl.move_to_mm_at(10.0, 40).await.unwrap_err();
    assert!(matches!(e, Error::WatchdogExpired { id: 1 }), "{e}");
    let e = dxl.write_item(&ct::GOAL_POSITION, 100).await.unwrap_err();
    assert!(
        matches!(
            e,
            Error::Device {
                error: DeviceError::DataRange,
                ..
            }
        ),
        "{e}"
    );
    let seen = dxl.inspect().await.unwrap();
    assert!(seen.watchdog_expired());
    assert!(seen.torque_enabled);
    // ...which the next bring-up does, and arms it again.
    dxl.bring_up().await.unwrap();
    assert_eq!(sim.snapshot().bus_watchdog, 5);
    // Speed and goal in one write.
    assert_eq!(dxl.move_to_mm_at(10.0, 40).await.unwrap(), 10_240);
    run_for(50).await;
    let s = sim.snapshot();
    assert!(s.moving);
    assert_eq!(s.profile_velocity, 40);
    assert_eq!(s.goal_position_ticks, 10_240);

    // Firmware without the watchdog: refused by name, torque never turned on.
    let (mut old, sim) = rig_with(
        cfg,
        SimConfig {
            firmware: 37,
            ..SimConfig::default()
        },
    );
    let e = old.bring_up().await.unwrap_err();
    assert!(matches!(e, Error::NoBusWatchdog { firmware: 37 }), "{e}");
    assert!(!sim.snapshot().torque_enabled);
}
