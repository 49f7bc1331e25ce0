//! Every failure path leaves the motor without torque or holding its position, observed on the
//! simulated servo through its handle.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use actuator::control_table as ct;
use actuator::driver::{Error, FaultReason, Xm430};
use actuator::sim::{Fault, SimHandle};
use common::{rig, run_for};

/// Bring up, home at 0, start a long move and let it get going.
async fn moving() -> (Xm430, SimHandle) {
    let (mut dxl, sim) = rig();
    dxl.bring_up().await.unwrap();
    dxl.set_home_here().await.unwrap();
    dxl.move_to_mm(15.0).await.unwrap();
    run_for(500).await;
    let s = sim.snapshot();
    assert!(s.moving && s.torque_enabled);
    (dxl, sim)
}

#[tokio::test(start_paused = true)]
async fn hardware_error_turns_torque_off_and_blocks_motion_until_reboot() {
    let (mut dxl, sim) = moving().await;
    sim.inject(Fault::Overload);
    let e = dxl.state().await.unwrap_err();
    assert!(
        matches!(e, Error::HardwareAlert { id: 1, bits: 0x20 }),
        "{e}"
    );
    assert!(e.to_string().contains("overload"), "{e}");
    let s = sim.snapshot();
    assert!(!s.torque_enabled);
    assert!(!s.moving);
    // Motion refused by the driver itself.
    let before = sim.snapshot().instructions_received;
    let e = dxl.write_item(&ct::TORQUE_ENABLE, 1).await.unwrap_err();
    assert!(
        matches!(e, Error::Faulted(FaultReason::Hardware { bits: 0x20 })),
        "{e}"
    );
    assert!(matches!(dxl.move_to_mm(1.0).await, Err(Error::Faulted(_))));
    assert_eq!(sim.snapshot().instructions_received, before);
    // Reads still work for diagnosis... with the alert bit still set they report it again.
    assert!(matches!(dxl.ping().await, Err(Error::HardwareAlert { .. })));
    // Operator action: reboot, bring up again, re-home.
    dxl.reboot().await.unwrap();
    assert!(dxl.home_ticks().is_none());
    dxl.bring_up().await.unwrap();
    assert!(sim.snapshot().torque_enabled);
    assert_eq!(sim.snapshot().hardware_error, 0);
}

#[tokio::test(start_paused = true)]
async fn sustained_overload_from_the_rig_load_turns_torque_off() {
    let (dxl, sim) = moving().await;
    sim.set_load_current_ma(4000.0);
    // Keep polling the way an application does; the servo shuts down after 1 s over the limit.
    let mut err = None;
    for _ in 0..200 {
        run_for(20).await;
        if let Err(e) = dxl.poll().await {
            err = Some(e);
            break;
        }
    }
    assert!(
        matches!(err, Some(Error::HardwareAlert { bits: 0x20, .. })),
        "{err:?}"
    );
    assert!(!sim.snapshot().torque_enabled);
}

#[tokio::test(start_paused = true)]
async fn timeout_storm_turns_torque_off() {
    let (dxl, sim) = moving().await;
    // The servo still hears us but its replies are lost.
    sim.inject(Fault::Silence);
    let e = dxl.poll().await.unwrap_err();
    assert!(
        matches!(e, Error::RetriesExhausted { attempts: 4, ref last } if matches!(**last, Error::Timeout { .. })),
        "{e}"
    );
    let s = sim.snapshot();
    assert!(!s.torque_enabled, "torque off reached the servo");
    assert!(!s.moving);
    // Further motion is refused even once the link is back.
    sim.clear_comm_faults();
    assert!(matches!(
        dxl.move_to_mm(2.0).await,
        Err(Error::Faulted(FaultReason::NoResponse { attempts: 4 }))
    ));
    assert!(!sim.snapshot().torque_enabled);
}

#[tokio::test(start_paused = true)]
async fn crc_storm_turns_torque_off() {
    let (dxl, sim) = moving().await;
    sim.inject(Fault::CorruptReply(1000));
    let e = dxl.poll().await.unwrap_err();
    assert!(
        matches!(e, Error::RetriesExhausted { ref last, .. } if matches!(**last, Error::Protocol(_))),
        "{e}"
    );
    assert!(!sim.snapshot().torque_enabled);
}

#[tokio::test(start_paused = true)]
async fn dropping_the_driver_turns_torque_off() {
    let (dxl, sim) = moving().await;
    drop(dxl);
    run_for(100).await;
    let s = sim.snapshot();
    assert!(!s.torque_enabled);
    assert!(!s.moving);
}

#[tokio::test(start_paused = true)]
async fn shutdown_turns_torque_off() {
    let (dxl, sim) = moving().await;
    dxl.shutdown().await.unwrap();
    assert!(!sim.snapshot().torque_enabled);
}

#[tokio::test(start_paused = true)]
async fn refused_goal_leaves_the_motor_holding() {
    let (dxl, sim) = moving().await;
    // Someone switched the servo to one-turn position mode behind the driver's back: the next
    // goal is beyond its position limits and the servo refuses it.
    let t = sim.clock().now_ns();
    sim.with_core(|c| {
        use actuator::protocol::{Instruction, PacketFinder, encode_instruction};
        let mut send = |i: Instruction<'_>| {
            let mut tx = Vec::new();
            encode_instruction(1, &i, &mut tx).unwrap();
            let mut f = PacketFinder::new();
            f.push(&tx);
            let p = f.next_packet().unwrap().unwrap();
            c.handle(&p, t, &mut Vec::new());
        };
        send(Instruction::Write {
            addr: 64,
            data: &[0],
        });
        send(Instruction::Write {
            addr: 11,
            data: &[3],
        });
        send(Instruction::Write {
            addr: 64,
            data: &[1],
        });
    });
    let e = dxl.move_to_mm(10.0).await.unwrap_err();
    assert!(
        matches!(
            e,
            Error::Device {
                error: actuator::protocol::DeviceError::DataLimit,
                ..
            }
        ),
        "{e}"
    );
    run_for(5_000).await;
    let a = sim.snapshot();
    run_for(5_000).await;
    let b = sim.snapshot();
    assert!(a.torque_enabled && b.torque_enabled);
    assert!(!b.moving);
    assert_eq!(
        a.present_position_ticks, b.present_position_ticks,
        "holding"
    );
    assert_eq!(b.goal_position_ticks, b.present_position_ticks);
}

#[tokio::test(start_paused = true)]
async fn stop_holds_the_present_position() {
    let (dxl, sim) = moving().await;
    let held = dxl.stop().await.unwrap();
    run_for(10_000).await;
    let s = sim.snapshot();
    assert!(!s.moving && s.torque_enabled);
    assert_eq!(s.goal_position_ticks, held);
    assert_eq!(s.present_position_ticks, held);
}
