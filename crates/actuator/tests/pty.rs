//! The driver and the simulator over a real pseudo-terminal, the slave reopened by path at
//! 57 600 baud, exactly as a U2D2 would be opened. Real time (a few hundred ms).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuator::driver::{DriverConfig, Xm430};
use actuator::sim::{Pacing, ServeOptions, SimConfig, SimHandle, serve};
use tokio_serial::SerialPort as _;

#[tokio::test]
async fn bring_up_and_move_over_a_pty() {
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
    drop(slave);
}
