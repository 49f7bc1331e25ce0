//! The driver and the simulator over a real pseudo-terminal, the slave reopened by path at
//! 57 600 baud, exactly as a U2D2 would be opened. Real time (a few hundred ms).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuator::driver::{DriverConfig, Xm430};
use actuator::sim::{Pacing, PtySim, ServeOptions, SimConfig, SimHandle, serve};
use tokio_serial::SerialPort as _;

#[tokio::test]
async fn bring_up_and_move_over_a_pty() {
    let pty = PtySim::start(SimConfig::default(), ServeOptions::default()).unwrap();
    let (sim, path) = (pty.handle.clone(), pty.path.clone());
    let mut dxl = Xm430::open(&path, DriverConfig::default()).unwrap();
    let info = dxl.bring_up().await.unwrap();
    assert_eq!(info.model_number, 1020);
    dxl.set_home_here().await.unwrap();
    let goal = dxl.move_to_mm(0.5).await.unwrap();
    assert_eq!(goal, 512);
    assert_eq!(sim.snapshot().goal_position_ticks, 512);
    let t0 = std::time::Instant::now();
    for _ in 0..10 {
        dxl.poll().await.unwrap();
    }
    // Ten polls cannot be faster than the wire allows (6.58 ms each at 57 600 baud).
    assert!(t0.elapsed() >= std::time::Duration::from_millis(65));
    dxl.shutdown().await.unwrap();
    assert!(!sim.snapshot().torque_enabled);
}

fn sim_on_pty(rt: &tokio::runtime::Runtime) -> (SimHandle, String, tokio_serial::SerialStream) {
    rt.block_on(async {
        let (master, slave) = tokio_serial::SerialStream::pair().unwrap();
        let path = slave.name().unwrap();
        let sim = SimHandle::new(SimConfig::default());
        tokio::spawn(serve(
            master,
            sim.clone(),
            ServeOptions {
                pacing: Pacing::Wire,
                capture: None,
            },
        ));
        (sim, path, slave)
    })
}

#[test]
fn dropping_an_opened_driver_turns_torque_off_even_after_its_runtime_is_gone() {
    let sim_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let (sim, path, _slave) = sim_on_pty(&sim_rt);
    // The application's runtime ends while the handle is still alive (e.g. returned from
    // `main`'s async block); the port thread does not depend on it.
    let app_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dxl = app_rt.block_on(async {
        let mut d = Xm430::open(&path, DriverConfig::default()).unwrap();
        d.bring_up().await.unwrap();
        d.set_home_here().await.unwrap();
        d.move_to_mm(8.0).await.unwrap();
        d
    });
    drop(app_rt);
    assert!(sim.snapshot().torque_enabled);
    assert!(sim.snapshot().moving);
    drop(dxl); // joins the port thread, which sends Torque Enable = 0 first
    let s = sim.snapshot();
    assert!(!s.torque_enabled);
    assert!(!s.moving);
}

#[test]
fn opening_a_missing_port_is_a_typed_error() {
    let e = Xm430::open("/dev/this-port-does-not-exist", DriverConfig::default()).unwrap_err();
    assert!(
        matches!(e, actuator::driver::Error::Open { ref path, .. } if path.contains("does-not-exist")),
        "{e}"
    );
}
