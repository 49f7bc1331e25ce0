//! Against a real XM430 on a U2D2. Compiled always, run only on request:
//!
//! ```text
//! CLF_XM430_PORT=/dev/ttyUSB0 cargo test -p actuator --test hardware -- --ignored
//! ```
//! It brings the servo up, homes at the present position, moves 0.2 mm and back with the
//! default profile, polls, and turns torque off. Keep the screw free to move 0.2 mm (51 ticks at
//! the default 4 mm/rev lead) in both directions.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use actuator::driver::{DriverConfig, Xm430};

#[tokio::test]
#[ignore = "needs a real XM430: set CLF_XM430_PORT and run with --ignored"]
async fn bring_up_small_move_and_torque_off_on_real_hardware() {
    let port = std::env::var("CLF_XM430_PORT").expect("CLF_XM430_PORT=/dev/ttyUSB0");
    let mut dxl = Xm430::open(&port, DriverConfig::default()).unwrap();
    let info = dxl.bring_up().await.unwrap();
    assert!(matches!(info.model_number, 1020 | 1030));
    let home = dxl.set_home_here().await.unwrap();
    for target in [0.2, 0.0] {
        let goal = dxl.move_to_mm(target).await.unwrap();
        let mut arrived = false;
        for _ in 0..300 {
            tokio::time::sleep(Duration::from_millis(10)).await;
            let s = dxl.state().await.unwrap();
            if !s.moving {
                assert!((s.ticks - goal).abs() <= 2, "{s:?}");
                arrived = true;
                break;
            }
        }
        assert!(arrived, "no arrival at {target} mm within 3 s");
    }
    let s = dxl.poll().await.unwrap();
    assert!((s.ticks - home).abs() <= 2);
    dxl.shutdown().await.unwrap();
}
