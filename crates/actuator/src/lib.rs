//! Dynamixel Protocol 2.0 codec, XM430 driver and simulated servo.
//!
//! The XM430 pulls the tendons through the ball screw; it is the only thing in the rig that
//! moves. This crate has four layers, each usable alone:
//!
//! | module | what | I/O |
//! |---|---|---|
//! | [`protocol`] | sans-IO Protocol 2.0 codec, both directions: every instruction (ping, read, write, reg write, action, factory reset, reboot, clear, sync/bulk read/write), status packets with the error byte decoded ([`protocol::DeviceError`], alert bit apart), CRC-16/BUYPASS (via the `crc` crate), byte stuffing, a streaming [`protocol::PacketFinder`] that skips noise and resynchronises | none |
//! | [`control_table`] | the XM430-W350/W210 control table as data: address, size, access, area, default, range, units | none |
//! | [`units`], [`profile`] | ball-screw conversion ticks ↔ mm; the pure trapezoidal profile model (time is an argument) | none |
//! | [`driver`] | async driver generic over the port (`AsyncRead + AsyncWrite + Unpin`), bring-up, polling, goals in mm with software travel limits, stop, homing, torque off on drop and on fatal errors | tokio |
//! | [`sim`] | simulated XM430: [`sim::Xm430Core`] (sans-IO) and [`sim::serve`] (any byte stream, e.g. a pty), with a cloneable [`sim::SimHandle`] for the virtual rig | tokio |
//!
//! # Using the driver
//! ```no_run
//! # async fn run() -> Result<(), actuator::driver::Error> {
//! use actuator::driver::{DriverConfig, Xm430};
//! use actuator::units::{BallScrew, Direction};
//!
//! let cfg = DriverConfig {
//!     screw: BallScrew { lead_mm_per_rev: 4.0, direction: Direction::Normal },
//!     ..DriverConfig::default()
//! };
//! let mut dxl = Xm430::open("/dev/ttyUSB0", cfg)?;
//! dxl.bring_up().await?;            // ping, model check, mode 4, profile, torque on
//! dxl.set_home_here().await?;       // or home_against_stop(..)
//! dxl.move_to_mm(3.0).await?;       // refused before the wire outside the travel limits
//! let s = dxl.state().await?;       // one 16-byte read: tick, moving, status, current, velocity, position
//! dxl.stop().await?;                // hold the present position
//! dxl.shutdown().await?;            // torque off, awaited
//! # Ok(()) }
//! ```
//!
//! # Units and defaults (assumptions marked)
//! - 4096 ticks per output revolution; tendon travel `mm = (ticks − home) / 4096 × lead ×
//!   direction`, positive = pulling.
//! - **The default lead, 4 mm/rev (an SFU1204 screw), is an assumption**: the rig's screw is not
//!   documented. Set [`units::BallScrew::lead_mm_per_rev`] and the direction from the hardware.
//! - Default travel limits −2 … 20 mm from home ([`driver::TravelLimits`]); extended position
//!   mode (4) ignores the servo's own position limits, so these are the only limits.
//! - Default profile: Profile Velocity 50 (11.5 rpm ≈ 0.76 mm/s at 4 mm/rev), Profile
//!   Acceleration 10.
//!
//! # Timeouts and retries
//! Each request waits `(L_instruction + L_status) × 10 / baud + Return Delay Time + margin`,
//! where `L_status = 11 + data bytes` and the margin (default 20 ms) covers the USB adapter's
//! latency timer. The Return Delay Time is learnt at bring-up (read, or set by
//! [`driver::DriverConfig::return_delay_time`]). Timeouts, CRC errors, wrong ids and wrong
//! lengths are retried [`driver::DriverConfig::retries`] times (default 3); after a failed
//! attempt the line is drained until quiet so that a late reply cannot be taken for the next
//! one. Device error numbers are returned at once, never retried (except the device's CRC error).
//!
//! # Safety
//! See [`driver`] for the design: the port is owned by a task; dropping the handle, an I/O
//! error, an exhausted retry budget or a hardware alert make that task send Torque Enable = 0
//! and (for the fatal cases) refuse every motion command until an explicit reboot. A goal the
//! servo refuses is followed by a stop (hold the present position). A driver made by
//! [`driver::Xm430::open`] owns a port thread that its `Drop` joins, so the torque-off goes out
//! even at the end of a program; one made by [`driver::Xm430::spawn`] needs its runtime alive.
//! [`driver::Xm430::shutdown`] awaits the torque-off and reports the result.
//!
//! # Bringing up a real XM430
//! 1. **Wiring.** XM430 TTL (3-pin JST EH) to a ROBOTIS **U2D2**; power the servo with 12 V
//!    (U2D2 Power Hub or SMPS2Dynamixel), never from USB. Connect grounds.
//! 2. **Port and permissions.** The U2D2 is an FTDI device: `/dev/ttyUSB0` (check `dmesg`).
//!    Add the user to `dialout`. Prefer the stable `/dev/serial/by-id/usb-FTDI_..._<serial>-if00-port0` path.
//! 3. **USB latency.** The FTDI latency timer defaults to 16 ms, which adds up to 16 ms to every
//!    reply. Set it to 1 ms: `echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer`,
//!    or permanently with a udev rule
//!    `ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", ATTR{latency_timer}="1"`.
//!    Then `latency_margin` can be lowered to about 5 ms.
//! 4. **Ids and baud.** Factory settings are id 1 at 57 600 baud, which are the driver defaults.
//!    Use ROBOTIS Dynamixel Wizard 2.0 (or this driver's `ping` on each id) to find a servo with
//!    unknown settings; on a shared bus every servo needs its own id. ID(7) and Baud Rate(8) are
//!    EEPROM: change them with torque off, then set [`driver::DriverConfig::id`] / `baud`.
//!    Setting Return Delay Time(9) to 0 (`return_delay_time: Some(0)`) shortens each poll by
//!    0.5 ms.
//! 5. **Direction and lead.** With torque off, turn the screw by hand one revolution and check
//!    that `state().ticks` changes by 4096 in the direction you expect for pulling; set
//!    `BallScrew::direction` (or Drive Mode bit 0) accordingly and the measured lead.
//! 6. **Homing.** Multi-turn position is reset to within one revolution on every power-up and
//!    reboot, so home after every power-up: either bring the carriage to its reference with torque off
//!    and call [`driver::Xm430::set_home_here`], or run [`driver::Xm430::home_against_stop`]
//!    against a mechanical stop with a slow search speed and a current threshold well below the
//!    Current Limit (start with 200-300 mA and check the free-running current first).
//! 7. **First moves** with narrow travel limits and a slow profile; widen them once the motion
//!    matches the scale of the rig.
//! 8. **Hardware errors** (overload, overheating, voltage): the servo turns torque off itself,
//!    the alert bit appears in every reply and the driver refuses motion. Find the cause, then
//!    call [`driver::Xm430::reboot`], bring up and home again.
//!
//! # What the simulator models, and what it does not
//! Modelled: the control table image with access rules and error numbers (Access Error for
//! read-only items and for EEPROM writes while torque is on, Data Length for partial items,
//! Data Range / Data Limit for values), Status Return Level, broadcast rules, Return Delay Time,
//! reply timing at the baud rate, the velocity- and time-based profiles (step, rectangular,
//! triangular, trapezoidal, replanning from the present velocity), Moving and Moving Status,
//! Realtime Tick, Present Current from the load the rig sets, overload (injected, or sustained
//! load above Current Limit for 1 s) with the alert bit and torque off until Reboot, Reboot and
//! Clear collapsing the multi-turn position, mode switches resetting the profile, Reg Write /
//! Action, Factory Reset, Sync/Bulk Read/Write, and injected lost or corrupted replies.
//!
//! Not modelled (the simulator is exact on the wire, simple in the physics):
//! - servo dynamics: the position follows the profile exactly (no PID, following error,
//!   compliance, backlash or gear friction); gains are stored but have no effect;
//! - current from acceleration or friction (Present Current is only the rig's load); PWM;
//!   input voltage (constant 12.0 V) and temperature (constant 30 °C); the other hardware
//!   errors unless injected by writing the core;
//! - back-driving by the tendon while torque is off (the position freezes);
//! - Drive Mode bit 0 (reverse direction) and Homing Offset(20): stored, but Present Position is
//!   not shifted or mirrored by them (the driver keeps its home itself and uses neither);
//! - the time a reboot takes (the servo answers at once afterwards) and the LED;
//! - replies to instructions with a bad CRC (the simulator stays silent; a real servo may
//!   answer with error 0x03); Indirect Address mapping (the bytes are stored, not mapped);
//!   Bus Watchdog; Secondary ID; Protocol 1.0; Fast Sync/Bulk Read; control-table backup;
//! - the order and timing of several servos answering one Sync/Bulk Read;
//! - EEPROM persistence across restarts of the simulator; W210-specific defaults other than
//!   the model number and no-load speed (taken equal to the W350's, unverified).
//!
//! Some error numbers for edge cases are inferred, not documented: writes to reserved
//! addresses (Access Error), Torque Enable = 1 while a hardware error is present (Result Fail),
//! Goal Position outside ±1 048 575 in mode 4 (Data Range) and outside the position limits in
//! mode 3 (Data Limit).
//!
//! # Seams
//! `driver::ActuatorState` carries `host_time_ns`, `realtime_tick`, `ticks`, `position_mm`,
//! velocity in rpm and mm/s, `current_ma`, `moving`, `moving_status`, `hardware_error`;
//! [`sim::SimHandle`] gives the virtual rig `snapshot()` / `snapshot_at(t_ns)`,
//! `set_load_current_ma`, `inject`; [`profile::Trajectory`] is the pure motion model.
pub mod control_table;
pub mod driver;
pub mod profile;
pub mod protocol;
pub mod sim;
pub mod units;
