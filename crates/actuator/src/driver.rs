//! Async XM430 driver.
//!
//! # Design: a port task and a handle
//! [`Xm430::spawn`] moves the port into a tokio task (the *port task*) and returns a handle.
//! The handle sends requests over a bounded channel; the port task encodes them, writes them,
//! waits for the status packet with a timeout computed from the baud rate and Return Delay Time,
//! retries CRC errors and timeouts a bounded number of times, and applies the safety policy:
//!
//! - **Fatal errors turn torque off.** An I/O error, a request that still fails after its
//!   retries (a timeout or CRC storm: the link is unusable), or a status packet with the alert
//!   bit (a hardware error: addr 70 is read and reported) makes the task send Torque Enable = 0
//!   (best effort) and enter the *faulted* state, in which every command that could make the
//!   motor move (Torque Enable = 1, any Goal item) is refused with [`Error::Faulted`] until an
//!   explicit [`Xm430::reboot`] (operator action).
//! - **Dropping the handle turns torque off.** `Drop` cannot be async, so the handle owns only
//!   the channel: when it goes away the port task notices, sends Torque Enable = 0 and ends.
//!   [`Xm430::open`] (real ports) runs the port task on its own thread with its own runtime and
//!   the handle's `Drop` joins that thread, so the torque-off is sent even when the caller's
//!   runtime is ending or gone. [`Xm430::spawn`] (any stream) runs it as a task of the caller's
//!   runtime, which must keep running for the torque-off to go out. Either way
//!   [`Xm430::shutdown`] awaits the torque-off and reports its result.
//! - **Software travel limits**: positions in mm are checked against [`TravelLimits`] before a
//!   packet is built (extended position mode ignores the servo's own position limits).
//! - **Device errors** (Data Limit, Access, ...) are returned as [`Error::Device`]; a failed goal
//!   write is followed by [`Xm430::stop`] so that the motor holds where it is.
//! - **The servo stops when its host goes silent**: with [`DriverConfig::bus_watchdog`] set,
//!   bring-up arms the XM430's Bus Watchdog(98) (firmware v38 or later). If no instruction
//!   packet reaches the servo for longer than that while torque is on (the host process died,
//!   the cable came out), the servo stops by itself and refuses goal writes with Data Range
//!   Error until bring-up clears it. A caller that keeps polling (as `clf-rig record` does every
//!   10-20 ms) keeps it fed.

use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::{mpsc, oneshot};

use crate::control_table::{self as ct, Item, Model, hw_error, operating_mode};
use crate::protocol::{self, DeviceError, Instruction, PacketFinder, ProtocolError, StatusFlags};
use crate::sim::wire_time;
use crate::units::{BallScrew, current_units_to_ma, velocity_units_to_rpm};

/// Software travel limits, mm of tendon travel from home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TravelLimits {
    /// Lowest allowed position, mm.
    pub min_mm: f64,
    /// Highest allowed position, mm.
    pub max_mm: f64,
}

impl Default for TravelLimits {
    fn default() -> Self {
        // The rig needs ~10 mm of pull to bend the manipulator past 90°; a little slack below home.
        Self {
            min_mm: -2.0,
            max_mm: 20.0,
        }
    }
}

/// Driver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// Servo id (default 1).
    pub id: u8,
    /// Baud rate of the bus (default 57 600); used for timeouts and to open real ports.
    pub baud: u32,
    /// Models accepted by bring-up.
    pub expected_models: Vec<Model>,
    /// Return Delay Time(9) to set at bring-up (`None`: keep the servo's value).
    pub return_delay_time: Option<u8>,
    /// Drive Mode(10) to set at bring-up (default 0: normal direction, velocity-based profile).
    pub drive_mode: u8,
    /// Profile Velocity(112), 0.229 rpm units (default 50 ≈ 11.5 rpm).
    pub profile_velocity: u32,
    /// Profile Acceleration(108), 214.577 rev/min² units (default 10).
    pub profile_acceleration: u32,
    /// Retries after the first attempt, for timeouts and CRC errors (default 3).
    pub retries: u32,
    /// Added to the computed wire time of each request: USB adapter latency and scheduling.
    /// Default 20 ms (the FTDI default latency timer is 16 ms; with `latency_timer = 1`, 5 ms
    /// is plenty).
    pub latency_margin: Duration,
    /// Ball screw.
    pub screw: BallScrew,
    /// Software travel limits.
    pub travel: TravelLimits,
    /// Depth of the request channel to the port task.
    pub queue: usize,
    /// Wait after a Reboot before the next request (the servo restarts; the duration is not
    /// documented by ROBOTIS, 500 ms is a conservative guess).
    pub reboot_settle: Duration,
    /// Bus Watchdog(98) armed by [`Xm430::bring_up`]: the servo stops by itself when no
    /// instruction reaches it for longer than this with torque on. 20 ms steps, 20-2540 ms
    /// (rounded up to the next step). `None` (the default): left off. Needs firmware v38.
    pub bus_watchdog: Option<Duration>,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            id: 1,
            baud: 57_600,
            expected_models: vec![Model::W350, Model::W210],
            return_delay_time: None,
            drive_mode: 0,
            profile_velocity: 50,
            profile_acceleration: 10,
            retries: 3,
            latency_margin: Duration::from_millis(20),
            screw: BallScrew::default(),
            travel: TravelLimits::default(),
            queue: 8,
            reboot_settle: Duration::from_millis(500),
            bus_watchdog: None,
        }
    }
}

/// Why the driver is faulted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultReason {
    /// The port failed.
    #[error("port I/O error: {0}")]
    Io(String),
    /// The servo stopped answering (or answered garbage) through every retry.
    #[error("no valid reply after {attempts} attempts")]
    NoResponse {
        /// Attempts made.
        attempts: u32,
    },
    /// The servo reported a hardware error (Hardware Error Status bits).
    #[error("hardware error status {bits:#04x} ({names})", names = hw_error::names(*bits).join(", "))]
    Hardware {
        /// Hardware Error Status(70).
        bits: u8,
    },
}

/// Driver errors.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Port I/O.
    #[error("serial I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Opening a serial port.
    #[error("opening serial port {path}: {source}")]
    Open {
        /// Port path.
        path: String,
        /// Cause.
        source: tokio_serial::Error,
    },
    /// No status packet within the timeout.
    #[error("no reply from id {id} within {timeout_us} us")]
    Timeout {
        /// Servo id.
        id: u8,
        /// Timeout used, µs.
        timeout_us: u64,
    },
    /// A malformed or corrupted packet.
    #[error("protocol: {0}")]
    Protocol(#[from] ProtocolError),
    /// A reply from another id.
    #[error("reply from id {got}, expected {expected}")]
    WrongId {
        /// Requested id.
        expected: u8,
        /// Id in the reply.
        got: u8,
    },
    /// A reply with the wrong amount of data.
    #[error("reply carries {got} data bytes, expected {expected}")]
    UnexpectedLength {
        /// Expected bytes.
        expected: usize,
        /// Received bytes.
        got: usize,
    },
    /// Retries used up; `last` is the last failure.
    #[error("gave up after {attempts} attempts: {last}")]
    RetriesExhausted {
        /// Attempts made.
        attempts: u32,
        /// Last failure.
        last: Box<Error>,
    },
    /// The servo answered with an error number.
    #[error("id {id} refused instruction {instruction:#04x}: {error}")]
    Device {
        /// Servo id.
        id: u8,
        /// Instruction.
        instruction: u8,
        /// Error.
        error: DeviceError,
    },
    /// The servo reported a hardware error; torque has been turned off.
    #[error("id {id}: hardware error status {bits:#04x} ({names}); torque turned off", names = hw_error::names(*bits).join(", "))]
    HardwareAlert {
        /// Servo id.
        id: u8,
        /// Hardware Error Status(70).
        bits: u8,
    },
    /// A motion command while faulted.
    #[error("driver is faulted ({0}); reboot the servo to continue")]
    Faulted(FaultReason),
    /// Bring-up found another model.
    #[error("model number {found} is not an expected XM430 ({expected:?})")]
    ModelMismatch {
        /// Found.
        found: u16,
        /// Accepted.
        expected: Vec<u16>,
    },
    /// A position outside the software travel limits.
    #[error("{requested_mm} mm is outside the travel limits [{min_mm}, {max_mm}] mm")]
    OutsideTravel {
        /// Requested.
        requested_mm: f64,
        /// Limit.
        min_mm: f64,
        /// Limit.
        max_mm: f64,
    },
    /// A goal outside extended position range (±1 048 575 ticks).
    #[error("goal {ticks} ticks is outside ±{limit}")]
    OutsideRange {
        /// Goal.
        ticks: i64,
        /// Limit.
        limit: i64,
    },
    /// A position in mm needs a home.
    #[error(
        "not homed: positions in mm need a home (multi-turn position resets on power-up and reboot)"
    )]
    NotHomed,
    /// Homing did not find the stop.
    #[error("homing: no stop found within {travelled_mm:.3} mm")]
    HomingFailed {
        /// Travel covered.
        travelled_mm: f64,
    },
    /// A bad setting.
    #[error("invalid setting: {0}")]
    Config(&'static str),
    /// A goal was refused because the servo's Bus Watchdog had expired.
    #[error(
        "id {id}: the Bus Watchdog expired (no instruction reached the servo within its period): the servo stopped by itself and refuses goals until bring-up clears it"
    )]
    WatchdogExpired {
        /// Servo id.
        id: u8,
    },
    /// A Bus Watchdog was asked of a servo whose firmware has none.
    #[error(
        "firmware v{firmware} has no Bus Watchdog (it needs v38 or later): update the firmware or configure the watchdog off"
    )]
    NoBusWatchdog {
        /// Firmware Version(6).
        firmware: u8,
    },
    /// The port task has ended.
    #[error("the port task has ended")]
    Closed,
}

/// Result alias.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Ping reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PingInfo {
    /// Model Number.
    pub model_number: u16,
    /// Firmware Version.
    pub firmware: u8,
}

/// The 10-byte poll (126..135): current, velocity, position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastState {
    /// Host time the reply was complete, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Present Current raw (2.69 mA).
    pub current_raw: i16,
    /// Present Velocity raw (0.229 rpm).
    pub velocity_raw: i32,
    /// Present Position, ticks.
    pub ticks: i32,
}

/// Full actuator state (one 16-byte read of 120..135; Hardware Error Status read only when
/// the alert bit is set).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorState {
    /// Host time the reply was complete, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Realtime Tick(120), ms, wraps at 32 768.
    pub realtime_tick: u16,
    /// Present Position, ticks (multi-turn).
    pub ticks: i32,
    /// Tendon travel from home, mm (`None` until homed).
    pub position_mm: Option<f64>,
    /// Output speed, rpm.
    pub velocity_rpm: f64,
    /// Tendon speed, mm/s.
    pub velocity_mm_s: f64,
    /// Present Current, mA.
    pub current_ma: f64,
    /// Moving(122).
    pub moving: bool,
    /// Moving Status(123).
    pub moving_status: u8,
    /// Hardware Error Status(70) (0 when the alert bit is clear).
    pub hardware_error: u8,
}

/// What a servo was doing before bring-up touched it: read by [`Xm430::inspect`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoCondition {
    /// Torque Enable(64).
    pub torque_enabled: bool,
    /// Moving(122).
    pub moving: bool,
    /// Present Position(132), ticks.
    pub present_ticks: i32,
    /// Goal Position(116), ticks.
    pub goal_ticks: i32,
    /// Hardware Error Status(70).
    pub hardware_error: u8,
    /// Bus Watchdog(98) (`None` before firmware v38): -1 when it expired, i.e. the servo's last
    /// host went silent while torque was on.
    pub bus_watchdog: Option<i8>,
}

impl ServoCondition {
    /// The Bus Watchdog expired.
    #[must_use]
    pub fn watchdog_expired(&self) -> bool {
        self.bus_watchdog == Some(-1)
    }
}

/// Bus Watchdog(98) units for a period: 20 ms steps, rounded up.
///
/// # Errors
/// [`Error::Config`] outside 1-2540 ms.
pub fn bus_watchdog_units(period: Duration) -> Result<u8> {
    let ms = period.as_secs_f64() * 1e3;
    let unit = 20.0;
    if !(ms > 0.0 && ms <= 127.0 * unit) {
        return Err(Error::Config(
            "the Bus Watchdog period must be in (0, 2540] ms",
        ));
    }
    // In 1..=127 after the check above.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let units = (ms / unit).ceil().clamp(1.0, 127.0) as u8;
    Ok(units)
}

/// Homing against a mechanical stop: move slowly until the current shows contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomingConfig {
    /// Direction of the search: `true` toward negative mm (releasing), the usual case.
    pub toward_negative: bool,
    /// Search speed, Profile Velocity units (0.229 rpm).
    pub profile_velocity: u32,
    /// |Present Current| at or above this means the stop is reached, mA.
    pub current_threshold_ma: f64,
    /// Give up after this much travel, mm.
    pub max_travel_mm: f64,
    /// Home is this far from the stop (away from it), mm.
    pub backoff_mm: f64,
    /// Poll period during the search.
    pub poll: Duration,
}

impl Default for HomingConfig {
    fn default() -> Self {
        Self {
            toward_negative: true,
            profile_velocity: 10,
            current_threshold_ma: 300.0,
            max_travel_mm: 30.0,
            backoff_mm: 1.0,
            poll: Duration::from_millis(20),
        }
    }
}

/// What homing found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomingReport {
    /// Ticks where the stop was detected.
    pub stop_ticks: i32,
    /// Ticks now defined as 0 mm.
    pub home_ticks: i32,
}

struct Reply {
    flags: StatusFlags,
    data: Vec<u8>,
    host_time_ns: u64,
}

enum Msg {
    Transact {
        id: u8,
        instruction: u8,
        params: Vec<u8>,
        /// Data bytes the status must carry (`None`: any; no reply expected for broadcast).
        expect_len: Option<usize>,
        reply: oneshot::Sender<Result<Option<Reply>>>,
    },
    ClearFault,
    Shutdown(oneshot::Sender<Result<()>>),
}

/// Handle on an XM430 served by a port task. See the module docs for the safety design.
#[derive(Debug)]
pub struct Xm430 {
    tx: mpsc::Sender<Msg>,
    cfg: DriverConfig,
    home_ticks: Option<i64>,
    /// The port thread of [`Xm430::open`], joined on drop.
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Xm430 {
    fn drop(&mut self) {
        // Close the channel (the port task then turns torque off) and, for a port thread, wait
        // for it: the torque-off is then sent even when the program is ending. Bounded by the
        // request timeouts (well under a second).
        let (closed, _) = mpsc::channel(1);
        drop(std::mem::replace(&mut self.tx, closed));
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the XM430 port thread panicked");
        }
    }
}

impl std::fmt::Debug for Msg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Msg")
    }
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

fn is_motion(instruction: u8, params: &[u8]) -> bool {
    let addr = |p: &[u8]| p.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]]));
    match instruction {
        protocol::inst::WRITE | protocol::inst::REG_WRITE => {
            let Some(a) = addr(params) else { return false };
            let data = params.get(2..).unwrap_or_default();
            let covers = |item: &Item| {
                a < item.end() && usize::from(a) + data.len() > usize::from(item.addr)
            };
            let torque_on = covers(&ct::TORQUE_ENABLE)
                && data
                    .get(usize::from(ct::TORQUE_ENABLE.addr.saturating_sub(a)))
                    .is_some_and(|&v| v != 0);
            let goal = (ct::GOAL_PWM.addr..ct::GOAL_POSITION.end()).any(|g| {
                (a..a.saturating_add(u16::try_from(data.len()).unwrap_or(u16::MAX))).contains(&g)
            });
            torque_on || goal
        }
        protocol::inst::ACTION
        | protocol::inst::SYNC_WRITE
        | protocol::inst::BULK_WRITE
        | protocol::inst::FACTORY_RESET => true,
        _ => false,
    }
}

struct PortTask<P> {
    port: P,
    rx: mpsc::Receiver<Msg>,
    finder: PacketFinder,
    buf: Vec<u8>,
    tx_buf: Vec<u8>,
    id: u8,
    baud: u32,
    return_delay: Duration,
    margin: Duration,
    retries: u32,
    fault: Option<FaultReason>,
}

impl<P: AsyncRead + AsyncWrite + Unpin> PortTask<P> {
    async fn run(mut self) {
        while let Some(msg) = self.rx.recv().await {
            match msg {
                Msg::Transact {
                    id,
                    instruction,
                    params,
                    expect_len,
                    reply,
                } => {
                    let r = self.execute(id, instruction, &params, expect_len).await;
                    // The caller may have gone away (cancelled); the result is then moot.
                    let _ = reply.send(r);
                }
                Msg::ClearFault => self.fault = None,
                Msg::Shutdown(done) => {
                    let r = self.torque_off().await;
                    let _ = done.send(r);
                    return;
                }
            }
        }
        // Every handle is gone: leave the motor without torque.
        if let Err(e) = self.torque_off().await {
            tracing::warn!(error = %e, "torque off after the handle was dropped failed");
        }
    }

    async fn torque_off(&mut self) -> Result<()> {
        let params = [
            ct::TORQUE_ENABLE.addr.to_le_bytes()[0],
            ct::TORQUE_ENABLE.addr.to_le_bytes()[1],
            0,
        ];
        self.attempts(
            self.id,
            protocol::inst::WRITE,
            &params,
            Some(0),
            1 + self.retries,
        )
        .await
        .map(|_| ())
    }

    async fn execute(
        &mut self,
        id: u8,
        instruction: u8,
        params: &[u8],
        expect_len: Option<usize>,
    ) -> Result<Option<Reply>> {
        if let Some(f) = &self.fault
            && is_motion(instruction, params)
        {
            return Err(Error::Faulted(f.clone()));
        }
        let r = self
            .attempts(id, instruction, params, expect_len, 1 + self.retries)
            .await;
        match r {
            // The reply to Reboot still carries the alert the reboot clears.
            Ok(Some(reply)) if reply.flags.alert && instruction != protocol::inst::REBOOT => {
                if let Some(FaultReason::Hardware { bits }) = self.fault {
                    // Already handled: torque was turned off when the alert first came.
                    return Err(Error::HardwareAlert { id, bits });
                }
                let bits = self.read_hw_error(id).await.unwrap_or(0);
                tracing::error!(id, bits, "hardware error reported; turning torque off");
                let _ = self.torque_off().await;
                self.fault = Some(FaultReason::Hardware { bits });
                Err(Error::HardwareAlert { id, bits })
            }
            Ok(Some(reply)) => {
                if let Some(error) = reply.flags.error {
                    return Err(Error::Device {
                        id,
                        instruction,
                        error,
                    });
                }
                self.track_return_delay(instruction, params, &reply);
                Ok(Some(reply))
            }
            Ok(None) => Ok(None),
            Err(e @ Error::RetriesExhausted { attempts, .. }) => {
                tracing::error!(error = %e, "link lost; turning torque off");
                // One more try, in case the link recovers: a fatal error must leave torque off.
                let _ = self
                    .attempts(self.id, protocol::inst::WRITE, &[64, 0, 0], Some(0), 1)
                    .await;
                self.fault = Some(FaultReason::NoResponse { attempts });
                Err(e)
            }
            Err(Error::Io(e)) => {
                self.fault = Some(FaultReason::Io(e.to_string()));
                Err(Error::Io(e))
            }
            Err(e) => Err(e),
        }
    }

    fn track_return_delay(&mut self, instruction: u8, params: &[u8], reply: &Reply) {
        let rdt = ct::RETURN_DELAY_TIME.addr;
        let addr = params.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]]));
        let value = match (instruction, addr) {
            (protocol::inst::WRITE, Some(a)) if a <= rdt => params.get(2 + usize::from(rdt - a)),
            (protocol::inst::READ, Some(a)) if a <= rdt => reply.data.get(usize::from(rdt - a)),
            _ => None,
        };
        if let Some(&v) = value {
            self.return_delay = Duration::from_micros(u64::from(v) * 2);
        }
    }

    async fn read_hw_error(&mut self, id: u8) -> Result<u8> {
        let a = ct::HARDWARE_ERROR_STATUS.addr.to_le_bytes();
        let p = [a[0], a[1], 1, 0];
        let r = self
            .attempts(id, protocol::inst::READ, &p, Some(1), 2)
            .await?;
        Ok(r.and_then(|r| r.data.first().copied()).unwrap_or(0))
    }

    fn timeout_for(&self, tx_len: usize, expect_len: Option<usize>) -> Duration {
        // A status packet: header(4) id(1) len(2) 0x55 err crc(2) = 11 bytes plus data; a reply
        // of unknown length is budgeted at 64 data bytes.
        let rx_len = 11 + expect_len.unwrap_or(64);
        wire_time(tx_len + rx_len, self.baud) + self.return_delay + self.margin
    }

    async fn attempts(
        &mut self,
        id: u8,
        instruction: u8,
        params: &[u8],
        expect_len: Option<usize>,
        max: u32,
    ) -> Result<Option<Reply>> {
        let mut last = None;
        for attempt in 0..max {
            match self.once(id, instruction, params, expect_len).await {
                Ok(r) => return Ok(r),
                Err(e @ (Error::Io(_) | Error::Protocol(ProtocolError::InvalidId { .. }))) => {
                    return Err(e);
                }
                Err(
                    e @ Error::Device {
                        error: DeviceError::Crc,
                        ..
                    },
                ) => {
                    tracing::debug!(attempt, error = %e, "retrying");
                    last = Some(e);
                }
                Err(e @ Error::Device { .. }) => return Err(e),
                Err(e) => {
                    tracing::debug!(attempt, error = %e, "retrying");
                    // Let a late or partial reply pass before the next attempt.
                    self.drain().await?;
                    last = Some(e);
                }
            }
        }
        Err(Error::RetriesExhausted {
            attempts: max,
            last: Box::new(last.unwrap_or(Error::Closed)),
        })
    }

    async fn drain(&mut self) -> Result<()> {
        let quiet = wire_time(32, self.baud) + self.return_delay + Duration::from_millis(2);
        loop {
            match tokio::time::timeout(quiet, self.port.read(&mut self.buf)).await {
                Err(_) => break,
                Ok(Ok(0)) => {
                    return Err(Error::Io(std::io::Error::from(
                        std::io::ErrorKind::UnexpectedEof,
                    )));
                }
                Ok(Ok(_)) => {}
                Ok(Err(e)) => return Err(Error::Io(e)),
            }
        }
        self.finder.clear();
        Ok(())
    }

    async fn once(
        &mut self,
        id: u8,
        instruction: u8,
        params: &[u8],
        expect_len: Option<usize>,
    ) -> Result<Option<Reply>> {
        self.tx_buf.clear();
        protocol::encode_raw(id, instruction, params, &mut self.tx_buf)?;
        self.finder.clear();
        // No flush: on a serial port it is tcdrain(), which blocks the executor thread for the
        // whole transmission; the kernel sends the bytes anyway.
        self.port.write_all(&self.tx_buf).await?;
        let broadcast = id == protocol::BROADCAST_ID;
        if broadcast && instruction != protocol::inst::PING {
            return Ok(None);
        }
        let timeout = self.timeout_for(self.tx_buf.len(), expect_len);
        let deadline = tokio::time::Instant::now() + timeout;
        // A framing error (noise, a truncated or corrupted packet) does not end the wait: the
        // reply may still follow. It is reported if nothing good arrives in time.
        let mut framing: Option<ProtocolError> = None;
        loop {
            // Look at what is buffered first.
            while let Some(r) = self.finder.next_packet() {
                let p = match r {
                    Ok(p) => p,
                    Err(e) => {
                        framing = Some(e);
                        continue;
                    }
                };
                if p.instruction != protocol::inst::STATUS {
                    // An echo of our own packet (some adapters) or another master: skip.
                    continue;
                }
                let s = p.status()?;
                if s.id != id && !broadcast {
                    return Err(Error::WrongId {
                        expected: id,
                        got: s.id,
                    });
                }
                if s.flags.error.is_none()
                    && let Some(n) = expect_len
                    && s.data.len() != n
                {
                    return Err(Error::UnexpectedLength {
                        expected: n,
                        got: s.data.len(),
                    });
                }
                if s.flags.error == Some(DeviceError::Crc) {
                    // The servo saw a corrupted instruction: retried by `attempts`.
                    return Err(Error::Device {
                        id,
                        instruction,
                        error: DeviceError::Crc,
                    });
                }
                return Ok(Some(Reply {
                    flags: s.flags,
                    data: s.data.to_vec(),
                    host_time_ns: now_ns(),
                }));
            }
            let n = match tokio::time::timeout_at(deadline, self.port.read(&mut self.buf)).await {
                Err(_) => {
                    return Err(framing.map_or(
                        Error::Timeout {
                            id,
                            timeout_us: u64::try_from(timeout.as_micros()).unwrap_or(u64::MAX),
                        },
                        Error::Protocol,
                    ));
                }
                Ok(r) => r?,
            };
            if n == 0 {
                return Err(Error::Io(std::io::Error::from(
                    std::io::ErrorKind::UnexpectedEof,
                )));
            }
            self.finder.push(self.buf.get(..n).unwrap_or_default());
        }
    }
}

/// `N` bytes of `d` at `at` (the reply length is checked before, so this fails only on a bug).
fn field<const N: usize>(d: &[u8], at: usize) -> Result<[u8; N]> {
    d.get(at..at + N)
        .and_then(|b| <[u8; N]>::try_from(b).ok())
        .ok_or(Error::UnexpectedLength {
            expected: at + N,
            got: d.len(),
        })
}

fn port_task<P>(port: P, rx: mpsc::Receiver<Msg>, cfg: &DriverConfig) -> PortTask<P> {
    PortTask {
        port,
        rx,
        finder: PacketFinder::new(),
        buf: vec![0; 1024],
        tx_buf: Vec::with_capacity(64),
        id: cfg.id,
        baud: cfg.baud,
        // The servo's default until bring-up reads the real value.
        return_delay: Duration::from_micros(500),
        margin: cfg.latency_margin,
        retries: cfg.retries,
        fault: None,
    }
}

fn open_serial(path: &str, baud: u32) -> Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt as _;
    tokio_serial::new(path, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(|source| Error::Open {
            path: path.to_owned(),
            source,
        })
}

impl Xm430 {
    /// Start the port task on `port` as a task of the current tokio runtime (tests, in-memory
    /// streams, ports created by the caller). Dropping the handle makes the task turn torque
    /// off, which needs that runtime to keep running; see [`Xm430::open`] for a port that does
    /// not depend on it.
    ///
    /// # Panics
    /// Outside a tokio runtime.
    pub fn spawn<P>(port: P, cfg: DriverConfig) -> Self
    where
        P: AsyncRead + AsyncWrite + Unpin + Send + 'static,
    {
        let (tx, rx) = mpsc::channel(cfg.queue.max(1));
        tokio::spawn(port_task(port, rx, &cfg).run());
        Self {
            tx,
            cfg,
            home_ticks: None,
            thread: None,
        }
    }

    /// Open a serial port (a U2D2, or a pty path) at `cfg.baud`, 8N1, on a dedicated port
    /// thread with its own single-threaded runtime. The handle can be used from any runtime.
    /// Dropping it turns torque off and joins the thread, so the torque-off is sent even at the
    /// end of a program (the drop blocks for that long: one request, a few ms). If the servo is
    /// a simulator served by the same single-threaded runtime that drops the handle, it cannot
    /// answer while the drop blocks; call [`Xm430::shutdown`] first in that case.
    ///
    /// # Errors
    /// [`Error::Open`] if the port cannot be opened, [`Error::Io`] if the thread cannot start.
    pub fn open(path: &str, cfg: DriverConfig) -> Result<Self> {
        let (tx, rx) = mpsc::channel(cfg.queue.max(1));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<()>>(1);
        let path_owned = path.to_owned();
        let task_cfg = cfg.clone();
        let thread = std::thread::Builder::new()
            .name("xm430-port".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(Error::Io(e)));
                        return;
                    }
                };
                rt.block_on(async move {
                    match open_serial(&path_owned, task_cfg.baud) {
                        Ok(port) => {
                            let _ = ready_tx.send(Ok(()));
                            port_task(port, rx, &task_cfg).run().await;
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                        }
                    }
                });
            })?;
        let opened = ready_rx.recv().unwrap_or(Err(Error::Closed));
        if let Err(e) = opened {
            let _ = thread.join();
            return Err(e);
        }
        Ok(Self {
            tx,
            cfg,
            home_ticks: None,
            thread: Some(thread),
        })
    }

    /// Settings.
    #[must_use]
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    async fn transact(
        &self,
        instruction: &Instruction<'_>,
        expect_len: Option<usize>,
    ) -> Result<Option<Reply>> {
        let mut params = Vec::new();
        instruction.params(&mut params)?;
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(Msg::Transact {
                id: self.cfg.id,
                instruction: instruction.code(),
                params,
                expect_len,
                reply,
            })
            .await
            .map_err(|_| Error::Closed)?;
        rx.await.map_err(|_| Error::Closed)?
    }

    async fn reply(
        &self,
        instruction: &Instruction<'_>,
        expect_len: Option<usize>,
    ) -> Result<Reply> {
        self.transact(instruction, expect_len)
            .await?
            .ok_or(Error::Config("broadcast id: no reply"))
    }

    /// Ping.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn ping(&self) -> Result<PingInfo> {
        let r = self.reply(&Instruction::Ping, Some(3)).await?;
        let [lo, hi, fw] = r.data[..] else {
            return Err(Error::UnexpectedLength {
                expected: 3,
                got: r.data.len(),
            });
        };
        Ok(PingInfo {
            model_number: u16::from_le_bytes([lo, hi]),
            firmware: fw,
        })
    }

    /// Read `len` bytes at `addr`.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn read(&self, addr: u16, len: u16) -> Result<Vec<u8>> {
        Ok(self
            .reply(&Instruction::Read { addr, len }, Some(usize::from(len)))
            .await?
            .data)
    }

    /// Read one item, decoded (sign-extended where signed).
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn read_item(&self, item: &Item) -> Result<i64> {
        let d = self.read(item.addr, u16::from(item.size)).await?;
        item.decode(&d).ok_or(Error::UnexpectedLength {
            expected: usize::from(item.size),
            got: d.len(),
        })
    }

    /// Write raw bytes at `addr`.
    ///
    /// # Errors
    /// Any transport or device error; [`Error::Faulted`] for motion commands while faulted.
    pub async fn write(&self, addr: u16, data: &[u8]) -> Result<()> {
        self.transact(&Instruction::Write { addr, data }, Some(0))
            .await
            .map(|_| ())
    }

    /// Write one item.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn write_item(&self, item: &Item, value: i64) -> Result<()> {
        let (b, n) = item.encode(value);
        self.write(item.addr, &b[..n]).await
    }

    /// Torque off.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn torque_off(&self) -> Result<()> {
        self.write_item(&ct::TORQUE_ENABLE, 0).await
    }

    /// Reboot (operator action): clears a hardware error and the faulted state. The multi-turn
    /// position collapses to one turn, so the home is forgotten; run [`Xm430::bring_up`] and
    /// home again.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn reboot(&mut self) -> Result<()> {
        self.home_ticks = None;
        self.transact(&Instruction::Reboot, Some(0)).await?;
        tokio::time::sleep(self.cfg.reboot_settle).await;
        self.tx
            .send(Msg::ClearFault)
            .await
            .map_err(|_| Error::Closed)
    }

    /// What the servo is doing now, before anything is changed: torque, motion, present and
    /// goal position, hardware error, Bus Watchdog. For start-up checks (a servo left pushing
    /// by a host that died).
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn inspect(&self) -> Result<ServoCondition> {
        let info = self.ping().await?;
        let get = |item: &'static Item| self.read_item(item);
        let torque = get(&ct::TORQUE_ENABLE).await?;
        let hw = get(&ct::HARDWARE_ERROR_STATUS).await?;
        let goal = get(&ct::GOAL_POSITION).await?;
        let moving = get(&ct::MOVING).await?;
        let present = get(&ct::PRESENT_POSITION).await?;
        let watchdog = if info.firmware >= 38 {
            Some(get(&ct::BUS_WATCHDOG).await?)
        } else {
            None
        };
        Ok(ServoCondition {
            torque_enabled: torque != 0,
            moving: moving != 0,
            present_ticks: i32::try_from(present).unwrap_or(i32::MAX),
            goal_ticks: i32::try_from(goal).unwrap_or(i32::MAX),
            hardware_error: u8::try_from(hw).unwrap_or(u8::MAX),
            bus_watchdog: watchdog.map(|w| i8::try_from(w).unwrap_or(-1)),
        })
    }

    /// Bring-up: ping and model check; torque off; a Bus Watchdog Error left by an earlier host
    /// cleared (and logged); Return Delay Time (if set), Operating Mode 4 (extended position),
    /// Drive Mode; Profile Acceleration and Velocity; torque on; the Bus Watchdog armed (if
    /// configured).
    ///
    /// # Errors
    /// [`Error::ModelMismatch`], [`Error::NoBusWatchdog`] and any transport or device error.
    pub async fn bring_up(&mut self) -> Result<PingInfo> {
        let watchdog = self.cfg.bus_watchdog.map(bus_watchdog_units).transpose()?;
        let info = self.ping().await?;
        if !self
            .cfg
            .expected_models
            .iter()
            .any(|m| m.model_number() == info.model_number)
        {
            return Err(Error::ModelMismatch {
                found: info.model_number,
                expected: self
                    .cfg
                    .expected_models
                    .iter()
                    .map(|m| m.model_number())
                    .collect(),
            });
        }
        if watchdog.is_some() && info.firmware < 38 {
            return Err(Error::NoBusWatchdog {
                firmware: info.firmware,
            });
        }
        self.torque_off().await?;
        if info.firmware >= 38 {
            if self.read_item(&ct::BUS_WATCHDOG).await? == ct::BUS_WATCHDOG_ERROR {
                tracing::warn!(
                    id = self.cfg.id,
                    "the servo's Bus Watchdog had expired: its last host went silent with torque on; clearing it"
                );
            }
            // 0 disarms and clears a Bus Watchdog Error (goal writes are refused until then).
            self.write_item(&ct::BUS_WATCHDOG, 0).await?;
        }
        if let Some(rdt) = self.cfg.return_delay_time {
            self.write_item(&ct::RETURN_DELAY_TIME, i64::from(rdt))
                .await?;
        } else {
            // Learn the servo's value so that timeouts fit it.
            self.read_item(&ct::RETURN_DELAY_TIME).await?;
        }
        if self.read_item(&ct::OPERATING_MODE).await?
            != i64::from(operating_mode::EXTENDED_POSITION)
        {
            self.write_item(
                &ct::OPERATING_MODE,
                i64::from(operating_mode::EXTENDED_POSITION),
            )
            .await?;
        }
        self.write_item(&ct::DRIVE_MODE, i64::from(self.cfg.drive_mode))
            .await?;
        self.write_item(
            &ct::PROFILE_ACCELERATION,
            i64::from(self.cfg.profile_acceleration),
        )
        .await?;
        self.write_item(&ct::PROFILE_VELOCITY, i64::from(self.cfg.profile_velocity))
            .await?;
        self.write_item(&ct::TORQUE_ENABLE, 1).await?;
        if let Some(units) = watchdog {
            self.write_item(&ct::BUS_WATCHDOG, i64::from(units)).await?;
            tracing::debug!(
                id = self.cfg.id,
                "Bus Watchdog armed: {} ms",
                u64::from(units) * ct::BUS_WATCHDOG_UNIT_MS
            );
        }
        Ok(info)
    }

    /// The 10-byte poll: Present Current, Velocity, Position (126..135).
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn poll(&self) -> Result<FastState> {
        let r = self
            .reply(&Instruction::Read { addr: 126, len: 10 }, Some(10))
            .await?;
        let d = &r.data;
        Ok(FastState {
            host_time_ns: r.host_time_ns,
            current_raw: i16::from_le_bytes(field(d, 0)?),
            velocity_raw: i32::from_le_bytes(field(d, 2)?),
            ticks: i32::from_le_bytes(field(d, 6)?),
        })
    }

    /// Full state: one read of 120..135 (Realtime Tick, Moving, Moving Status, PWM, current,
    /// velocity, position). A hardware error arrives as [`Error::HardwareAlert`] (the alert bit
    /// is checked on every reply).
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn state(&self) -> Result<ActuatorState> {
        let r = self
            .reply(&Instruction::Read { addr: 120, len: 16 }, Some(16))
            .await?;
        let d = &r.data;
        let ticks = i32::from_le_bytes(field(d, 12)?);
        let rpm = velocity_units_to_rpm(i32::from_le_bytes(field(d, 8)?));
        let [moving, moving_status] = field(d, 2)?;
        Ok(ActuatorState {
            host_time_ns: r.host_time_ns,
            realtime_tick: u16::from_le_bytes(field(d, 0)?),
            ticks,
            position_mm: self
                .home_ticks
                .map(|h| self.cfg.screw.ticks_to_mm(i64::from(ticks) - h)),
            velocity_rpm: rpm,
            velocity_mm_s: self.cfg.screw.rpm_to_mm_s(rpm),
            current_ma: current_units_to_ma(i16::from_le_bytes(field(d, 6)?)),
            moving: moving != 0,
            moving_status,
            hardware_error: 0,
        })
    }

    /// Define the present position as 0 mm.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn set_home_here(&mut self) -> Result<i32> {
        let t = self.poll().await?.ticks;
        self.home_ticks = Some(i64::from(t));
        Ok(t)
    }

    /// Define `ticks` (Present Position) as 0 mm.
    pub fn set_home_ticks(&mut self, ticks: i64) {
        self.home_ticks = Some(ticks);
    }

    /// Home ticks, if homed.
    #[must_use]
    pub fn home_ticks(&self) -> Option<i64> {
        self.home_ticks
    }

    /// Absolute ticks for a position in mm, checked against the travel limits.
    ///
    /// # Errors
    /// [`Error::NotHomed`], [`Error::OutsideTravel`], [`Error::OutsideRange`].
    pub fn ticks_for_mm(&self, mm: f64) -> Result<i32> {
        let home = self.home_ticks.ok_or(Error::NotHomed)?;
        let t = self.cfg.travel;
        if !(mm >= t.min_mm && mm <= t.max_mm) {
            return Err(Error::OutsideTravel {
                requested_mm: mm,
                min_mm: t.min_mm,
                max_mm: t.max_mm,
            });
        }
        let rel = self
            .cfg
            .screw
            .mm_to_ticks(mm)
            .ok_or(Error::Config("ball-screw lead must be finite and non-zero"))?;
        let ticks = home.saturating_add(rel);
        if ticks.abs() > ct::EXTENDED_GOAL_LIMIT {
            return Err(Error::OutsideRange {
                ticks,
                limit: ct::EXTENDED_GOAL_LIMIT,
            });
        }
        i32::try_from(ticks).map_err(|_| Error::OutsideRange {
            ticks,
            limit: ct::EXTENDED_GOAL_LIMIT,
        })
    }

    /// Move to `mm` of tendon travel from home. Refused before the wire outside the travel
    /// limits. If the servo refuses the goal, the driver commands a stop (hold) and returns the
    /// servo's error.
    ///
    /// # Errors
    /// See [`Xm430::ticks_for_mm`], and any transport or device error.
    pub async fn move_to_mm(&self, mm: f64) -> Result<i32> {
        let ticks = self.ticks_for_mm(mm)?;
        self.goal_ticks(ticks).await?;
        Ok(ticks)
    }

    /// Move to `mm` at Profile Velocity `profile_velocity` (0.229 rpm units): one write of
    /// Profile Velocity(112) and Goal Position(116) together, so the speed cannot go stale
    /// between the two. Checked and stopped on refusal like [`Xm430::move_to_mm`].
    ///
    /// # Errors
    /// See [`Xm430::ticks_for_mm`], and any transport or device error.
    pub async fn move_to_mm_at(&self, mm: f64, profile_velocity: u32) -> Result<i32> {
        let ticks = self.ticks_for_mm(mm)?;
        let mut data = [0u8; 8];
        data[..4].copy_from_slice(&profile_velocity.to_le_bytes());
        data[4..].copy_from_slice(&ticks.to_le_bytes());
        let r = self.write(ct::PROFILE_VELOCITY.addr, &data).await;
        self.after_goal(r).await.map(|()| ticks)
    }

    async fn goal_ticks(&self, ticks: i32) -> Result<()> {
        let r = self.write_item(&ct::GOAL_POSITION, i64::from(ticks)).await;
        self.after_goal(r).await
    }

    /// A refused goal: name an expired Bus Watchdog, otherwise hold where the servo is.
    async fn after_goal(&self, r: Result<()>) -> Result<()> {
        match r {
            Err(
                e @ Error::Device {
                    error: DeviceError::DataRange,
                    ..
                },
            ) if self.read_item(&ct::BUS_WATCHDOG).await.ok() == Some(ct::BUS_WATCHDOG_ERROR) => {
                tracing::error!(error = %e, "goal refused: the Bus Watchdog expired");
                Err(Error::WatchdogExpired { id: self.cfg.id })
            }
            Err(e @ Error::Device { .. }) => {
                if let Err(stop) = self.stop().await {
                    tracing::warn!(error = %stop, "stop after a refused goal failed");
                }
                Err(e)
            }
            r => r,
        }
    }

    /// Hold the present position (Goal Position := Present Position). Returns the ticks held.
    ///
    /// # Errors
    /// Any transport or device error.
    pub async fn stop(&self) -> Result<i32> {
        let t = self.poll().await?.ticks;
        self.write_item(&ct::GOAL_POSITION, i64::from(t)).await?;
        Ok(t)
    }

    /// Home against a mechanical stop: search slowly, detect the stop by current, hold, define
    /// home `backoff_mm` away from it, move there, restore the profile velocity. Travel limits
    /// do not apply during the search (the home is unknown); `max_travel_mm` bounds it.
    ///
    /// # Errors
    /// [`Error::HomingFailed`] if no stop is found; any transport or device error (a hardware
    /// alert during the search turns torque off).
    pub async fn home_against_stop(&mut self, h: HomingConfig) -> Result<HomingReport> {
        let screw = self.cfg.screw;
        let dir = if h.toward_negative { -1.0 } else { 1.0 };
        let start = self.poll().await?.ticks;
        let span = screw
            .mm_to_ticks(dir * h.max_travel_mm)
            .ok_or(Error::Config("ball-screw lead must be finite and non-zero"))?;
        let target =
            (i64::from(start) + span).clamp(-ct::EXTENDED_GOAL_LIMIT, ct::EXTENDED_GOAL_LIMIT);
        let target = i32::try_from(target).map_err(|_| Error::Config("homing target"))?;
        self.write_item(&ct::PROFILE_VELOCITY, i64::from(h.profile_velocity))
            .await?;
        self.goal_ticks(target).await?;
        let found = loop {
            tokio::time::sleep(h.poll).await;
            let s = self.state().await?;
            if s.current_ma.abs() >= h.current_threshold_ma {
                break Some(self.stop().await?);
            }
            if !s.moving {
                // Reached the end of the search (or stopped short) without contact.
                break None;
            }
        };
        let restore = self
            .write_item(&ct::PROFILE_VELOCITY, i64::from(self.cfg.profile_velocity))
            .await;
        let Some(stop_ticks) = found else {
            restore?;
            return Err(Error::HomingFailed {
                travelled_mm: screw
                    .ticks_to_mm(i64::from(target) - i64::from(start))
                    .abs(),
            });
        };
        restore?;
        let back = screw
            .mm_to_ticks(-dir * h.backoff_mm)
            .ok_or(Error::Config("ball-screw lead must be finite and non-zero"))?;
        let home = i64::from(stop_ticks) + back;
        self.home_ticks = Some(home);
        let home32 = self.ticks_for_mm(0.0)?;
        self.goal_ticks(home32).await?;
        Ok(HomingReport {
            stop_ticks,
            home_ticks: home32,
        })
    }

    /// Turn torque off and end the port task, awaiting both. Prefer this to dropping the handle
    /// at the end of a program.
    ///
    /// # Errors
    /// The torque-off result.
    pub async fn shutdown(self) -> Result<()> {
        let (done, rx) = oneshot::channel();
        self.tx
            .send(Msg::Shutdown(done))
            .await
            .map_err(|_| Error::Closed)?;
        rx.await.map_err(|_| Error::Closed)?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_messages_carry_the_numbers() {
        let e = Error::Protocol(ProtocolError::CrcMismatch {
            expected: 0x1234,
            computed: 0xABCD,
        });
        assert_eq!(
            e.to_string(),
            "protocol: CRC mismatch: packet says 0x1234, bytes give 0xabcd"
        );
        let e = Error::HardwareAlert { id: 1, bits: 0x24 };
        assert_eq!(
            e.to_string(),
            "id 1: hardware error status 0x24 (overheating, overload); torque turned off"
        );
        let e = Error::OutsideTravel {
            requested_mm: 25.0,
            min_mm: -2.0,
            max_mm: 20.0,
        };
        assert_eq!(
            e.to_string(),
            "25 mm is outside the travel limits [-2, 20] mm"
        );
        let e = Error::Device {
            id: 1,
            instruction: 3,
            error: DeviceError::Access,
        };
        assert_eq!(
            e.to_string(),
            "id 1 refused instruction 0x03: access error (0x07)"
        );
        let e = Error::RetriesExhausted {
            attempts: 4,
            last: Box::new(Error::Timeout {
                id: 1,
                timeout_us: 26_576,
            }),
        };
        assert_eq!(
            e.to_string(),
            "gave up after 4 attempts: no reply from id 1 within 26576 us"
        );
    }

    #[test]
    fn motion_commands_are_recognised() {
        assert!(is_motion(protocol::inst::WRITE, &[64, 0, 1]));
        assert!(!is_motion(protocol::inst::WRITE, &[64, 0, 0]));
        assert!(is_motion(protocol::inst::WRITE, &[116, 0, 0, 0, 0, 0]));
        assert!(is_motion(protocol::inst::WRITE, &[104, 0, 0, 0, 0, 0]));
        assert!(!is_motion(protocol::inst::WRITE, &[65, 0, 1]));
        assert!(!is_motion(protocol::inst::READ, &[116, 0, 4, 0]));
        // A block write that spans Torque Enable with 1.
        assert!(is_motion(protocol::inst::WRITE, &[63, 0, 52, 1]));
    }
}
