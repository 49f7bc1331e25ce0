//! Simulated XM430: a sans-IO servo core ([`Xm430Core`]) plus a thin async shell ([`serve`])
//! that answers on any byte stream (a pty, `tokio::io::duplex`, a TCP socket).
//!
//! The core owns the control table image and applies the XM430's rules: access (read-only
//! items, EEPROM locked while torque is on) with the device error codes, value ranges, Status
//! Return Level, broadcast rules, Reg Write/Action, Reboot (multi-turn position collapses to
//! one turn), Clear, Factory Reset, Sync/Bulk Read/Write, and the Bus Watchdog(98). Motion follows the pure
//! [`crate::profile`] model from the Profile Velocity/Acceleration in the table; Present Current
//! follows a load the virtual rig sets. Faults can be injected. Time is always an argument.
//!
//! # Bus Watchdog
//! As the ROBOTIS e-Manual describes Bus Watchdog(98) (firmware v38 and later): a value of 1-127
//! arms it in 20 ms units. While Torque Enable(64) is 1, if no instruction packet arrives for
//! longer than that, the servo stops at once (as with Profile Velocity and Acceleration 0; the
//! model holds the position it had at the expiry instant), the item reads -1 (0xFF, Bus Watchdog
//! Error), and every write to a goal item (Goal PWM, Current, Velocity, Position) is refused
//! with Data Range Error until 0 is written to Bus Watchdog(98). Torque stays on; the alert bit
//! is not set. Any instruction packet addressed to this servo or broadcast counts as
//! communication (one with a bad CRC never reaches the core and does not). The e-Manual does
//! not say what a write of 1-127 does while the error stands; the model takes it as the new
//! value (the error then ends), so a careful driver writes 0 first.
//!
//! The shell paces replies like the wire: a reply is written `(instruction bytes + status bytes)
//! × 10 / baud + Return Delay Time` after the instruction arrived, so a client sees the timing of
//! a real bus even over a pty (which itself has no baud rate).

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use crate::control_table::{
    self as ct, Access, Area, EXTENDED_GOAL_LIMIT, Item, MA_PER_UNIT, Model, TABLE_LEN,
    TICKS_PER_REV, hw_error, moving_status, operating_mode,
};
use crate::profile::{self, ProfileParams, Trajectory};
use crate::protocol::{
    self, BROADCAST_ID, CLEAR_MULTI_TURN, DeviceError, FactoryReset, PacketFinder,
    ParsedInstruction, StatusFlags,
};

/// Simulator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Device id after power-up.
    pub id: u8,
    /// Model (sets the model number and the top speed of a step).
    pub model: Model,
    /// Firmware Version(6).
    pub firmware: u8,
    /// Baud Rate(8) code after power-up (1 = 57 600).
    pub baud_code: u8,
    /// Overload is declared when |load current| stays above Current Limit(38) this long
    /// (`None`: only by injection).
    pub overload_after: Option<Duration>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            id: 1,
            model: Model::W350,
            firmware: 46,
            baud_code: 1,
            overload_after: Some(Duration::from_secs(1)),
        }
    }
}

/// Faults to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Overload: Hardware Error Status bit 5, torque off, alert bit on every reply, until Reboot.
    Overload,
    /// Swallow the next `n` replies.
    NoReply(u32),
    /// Stop replying until [`SimHandle::clear_comm_faults`].
    Silence,
    /// Corrupt the CRC of the next `n` replies.
    CorruptReply(u32),
}

/// The servo's state at an instant, for the virtual rig and for tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSnapshot {
    /// Instant, ns.
    pub t_ns: u64,
    /// Present Position(132), ticks.
    pub present_position_ticks: i32,
    /// Exact (fractional) position, ticks.
    pub position_exact: f64,
    /// Present Velocity(128), 0.229 rpm units.
    pub present_velocity: i32,
    /// Velocity, ticks/s.
    pub velocity_ticks_s: f64,
    /// Goal Position(116), ticks.
    pub goal_position_ticks: i32,
    /// Moving(122).
    pub moving: bool,
    /// Moving Status(123).
    pub moving_status: u8,
    /// Torque Enable(64).
    pub torque_enabled: bool,
    /// Hardware Error Status(70).
    pub hardware_error: u8,
    /// Operating Mode(11).
    pub operating_mode: u8,
    /// Present Current(126), mA.
    pub present_current_ma: f64,
    /// Load the rig set, mA.
    pub load_current_ma: f64,
    /// Profile Velocity(112) raw.
    pub profile_velocity: u32,
    /// Profile Acceleration(108) raw.
    pub profile_acceleration: u32,
    /// Device id.
    pub id: u8,
    /// Instructions received (all ids).
    pub instructions_received: u64,
    /// Replies sent.
    pub replies_sent: u64,
    /// Bus Watchdog(98): 0 off, 1-127 armed (20 ms units), -1 expired.
    pub bus_watchdog: i8,
    /// Times the Bus Watchdog expired since power-up.
    pub watchdog_expiries: u64,
}

/// What the core produced for one packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Outcome {
    /// Bytes appended to the output buffer (0: no reply).
    pub reply_len: usize,
}

/// The simulated servo, sans-IO.
#[derive(Debug, Clone)]
pub struct Xm430Core {
    cfg: SimConfig,
    table: Vec<u8>,
    traj: Trajectory,
    boot_ns: u64,
    load_ma: f64,
    over_limit_since: Option<u64>,
    registered: Option<(u16, Vec<u8>)>,
    no_reply: u32,
    silent: bool,
    corrupt: u32,
    instructions: u64,
    replies: u64,
    /// Host time of the last instruction packet for this servo (the Bus Watchdog's reference).
    last_instruction_ns: u64,
    /// Times the Bus Watchdog expired.
    watchdog_expiries: u64,
}

fn le_i64(item: &Item, table: &[u8]) -> i64 {
    let a = usize::from(item.addr);
    table
        .get(a..a + usize::from(item.size))
        .and_then(|b| item.decode(b))
        .unwrap_or(0)
}

fn put(item: &Item, table: &mut [u8], v: i64) {
    let (b, n) = item.encode(v);
    let a = usize::from(item.addr);
    if let Some(dst) = table.get_mut(a..a + n) {
        dst.copy_from_slice(&b[..n]);
    }
}

/// Where a byte address belongs.
fn owner(addr: u16) -> Option<Result<&'static Item, ()>> {
    if let Some(i) = ct::item_at(addr) {
        Some(Ok(i))
    } else if ct::is_indirect(addr) {
        Some(Err(()))
    } else {
        None
    }
}

impl Xm430Core {
    /// Power up at `t_ns`, position 0.
    #[must_use]
    pub fn new(cfg: SimConfig, t_ns: u64) -> Self {
        let mut s = Self {
            table: vec![0; TABLE_LEN],
            traj: Trajectory::hold(t_ns, 0.0),
            boot_ns: t_ns,
            load_ma: 0.0,
            over_limit_since: None,
            registered: None,
            no_reply: 0,
            silent: false,
            corrupt: 0,
            instructions: 0,
            replies: 0,
            last_instruction_ns: t_ns,
            watchdog_expiries: 0,
            cfg,
        };
        s.load_defaults(true, true);
        s
    }

    fn load_defaults(&mut self, eeprom: bool, reset_id_and_baud: bool) {
        let id = self.get(&ct::ID);
        let baud = self.get(&ct::BAUD_RATE);
        for item in ct::ITEMS {
            if item.area == Area::Ram || eeprom {
                put(item, &mut self.table, item.default);
            }
        }
        if eeprom {
            put(
                &ct::MODEL_NUMBER,
                &mut self.table,
                i64::from(self.cfg.model.model_number()),
            );
            put(
                &ct::FIRMWARE_VERSION,
                &mut self.table,
                i64::from(self.cfg.firmware),
            );
            if reset_id_and_baud {
                put(&ct::ID, &mut self.table, i64::from(self.cfg.id));
                put(
                    &ct::BAUD_RATE,
                    &mut self.table,
                    i64::from(self.cfg.baud_code),
                );
            } else {
                put(&ct::ID, &mut self.table, id);
                put(&ct::BAUD_RATE, &mut self.table, baud);
            }
        }
    }

    fn get(&self, item: &Item) -> i64 {
        le_i64(item, &self.table)
    }

    /// Current device id.
    #[must_use]
    pub fn id(&self) -> u8 {
        u8::try_from(self.get(&ct::ID)).unwrap_or(self.cfg.id)
    }

    /// Bits per second the servo is set to.
    #[must_use]
    pub fn baud(&self) -> u32 {
        u8::try_from(self.get(&ct::BAUD_RATE))
            .ok()
            .and_then(ct::baud_from_code)
            .unwrap_or(57_600)
    }

    /// Return Delay Time.
    #[must_use]
    pub fn return_delay(&self) -> Duration {
        Duration::from_micros(u64::try_from(self.get(&ct::RETURN_DELAY_TIME)).unwrap_or(0) * 2)
    }

    fn torque_on(&self) -> bool {
        self.get(&ct::TORQUE_ENABLE) != 0
    }

    fn hw_error(&self) -> u8 {
        u8::try_from(self.get(&ct::HARDWARE_ERROR_STATUS)).unwrap_or(0)
    }

    fn mode(&self) -> u8 {
        u8::try_from(self.get(&ct::OPERATING_MODE)).unwrap_or(0)
    }

    fn step_speed(&self) -> f64 {
        // Velocity Limit(44) bounds the speed, and so does the motor itself.
        let limit_rpm = ct::VELOCITY_LIMIT.to_physical(self.get(&ct::VELOCITY_LIMIT));
        let rpm = limit_rpm.min(self.cfg.model.no_load_rpm());
        profile::velocity_units_to_ticks_s(rpm / ct::RPM_PER_UNIT)
    }

    fn profile_params(&self) -> ProfileParams {
        ProfileParams {
            velocity: u32::try_from(self.get(&ct::PROFILE_VELOCITY)).unwrap_or(0),
            acceleration: u32::try_from(self.get(&ct::PROFILE_ACCELERATION)).unwrap_or(0),
            time_based: self.get(&ct::DRIVE_MODE) & i64::from(ct::drive_mode::TIME_BASED_PROFILE)
                != 0,
            step_speed_ticks_s: self.step_speed(),
        }
    }

    /// Set the load (tendon tension expressed as motor current), mA.
    pub fn set_load_current_ma(&mut self, t_ns: u64, ma: f64) {
        self.advance(t_ns);
        self.load_ma = if ma.is_finite() { ma } else { 0.0 };
        self.advance(t_ns);
    }

    /// Inject a fault at `t_ns`.
    pub fn inject(&mut self, t_ns: u64, fault: Fault) {
        self.advance(t_ns);
        match fault {
            Fault::Overload => self.shutdown(t_ns, hw_error::OVERLOAD),
            Fault::NoReply(n) => self.no_reply = self.no_reply.saturating_add(n),
            Fault::Silence => self.silent = true,
            Fault::CorruptReply(n) => self.corrupt = self.corrupt.saturating_add(n),
        }
    }

    /// Clear NoReply / Silence / CorruptReply (hardware errors need a Reboot).
    pub fn clear_comm_faults(&mut self) {
        self.no_reply = 0;
        self.silent = false;
        self.corrupt = 0;
    }

    fn shutdown(&mut self, t_ns: u64, bits: u8) {
        let e = self.hw_error() | bits;
        put(&ct::HARDWARE_ERROR_STATUS, &mut self.table, i64::from(e));
        if self.get(&ct::SHUTDOWN) & i64::from(bits) != 0 {
            self.set_torque(t_ns, false);
        }
    }

    fn set_torque(&mut self, t_ns: u64, on: bool) {
        let s = self.traj.sample(t_ns);
        let mut pos = s.position.round();
        if on && self.mode() == operating_mode::POSITION {
            pos = wrap_one_turn(pos);
        }
        // Torque off: the motor stops driving; the model freezes it where it is (back-driving by
        // the tendon is not modelled). Torque on: it holds where it is and Goal = Present.
        self.traj = Trajectory::hold(t_ns, pos);
        put(&ct::TORQUE_ENABLE, &mut self.table, i64::from(on));
        if on {
            put(&ct::GOAL_POSITION, &mut self.table, clamp_i32(pos));
        }
    }

    /// The Bus Watchdog: stop and flag the error if no instruction came for longer than its
    /// period while torque is on. The stop happens at the expiry instant, however late the
    /// model is asked.
    fn check_watchdog(&mut self, t_ns: u64) {
        let units = self.get(&ct::BUS_WATCHDOG);
        if units <= 0 || !self.torque_on() {
            return;
        }
        let period_ns = u64::try_from(units).unwrap_or(0) * ct::BUS_WATCHDOG_UNIT_MS * 1_000_000;
        let expiry = self.last_instruction_ns.saturating_add(period_ns);
        if t_ns <= expiry {
            return;
        }
        let at = self.traj.sample(expiry);
        self.traj = Trajectory::hold(expiry, at.position);
        put(&ct::BUS_WATCHDOG, &mut self.table, ct::BUS_WATCHDOG_ERROR);
        self.watchdog_expiries += 1;
    }

    fn watchdog_error(&self) -> bool {
        self.get(&ct::BUS_WATCHDOG) == ct::BUS_WATCHDOG_ERROR
    }

    /// An instruction packet for this servo arrived at `t_ns`.
    fn communicated(&mut self, t_ns: u64) {
        self.check_watchdog(t_ns);
        self.last_instruction_ns = self.last_instruction_ns.max(t_ns);
    }

    /// Bring time forward: Bus Watchdog, overload detection and the Present* items.
    fn advance(&mut self, t_ns: u64) {
        self.check_watchdog(t_ns);
        if let Some(after) = self.cfg.overload_after {
            let limit_ma = ct::CURRENT_LIMIT.to_physical(self.get(&ct::CURRENT_LIMIT));
            if self.torque_on() && self.load_ma.abs() > limit_ma {
                let since = *self.over_limit_since.get_or_insert(t_ns);
                let after_ns = u64::try_from(after.as_nanos()).unwrap_or(u64::MAX);
                if t_ns.saturating_sub(since) >= after_ns {
                    self.shutdown(t_ns, hw_error::OVERLOAD);
                    self.over_limit_since = None;
                }
            } else {
                self.over_limit_since = None;
            }
        }
        let s = self.traj.sample(t_ns);
        let tick = (t_ns.saturating_sub(self.boot_ns) / 1_000_000) % 32_768;
        put(
            &ct::REALTIME_TICK,
            &mut self.table,
            i64::try_from(tick).unwrap_or(0),
        );
        put(&ct::MOVING, &mut self.table, i64::from(s.in_progress));
        let mut ms = u8::from(!s.in_progress) * moving_status::IN_POSITION;
        if s.in_progress {
            ms |= moving_status::PROFILE_ONGOING;
        }
        ms |= self.traj.kind().bits() << moving_status::PROFILE_TYPE_SHIFT;
        put(&ct::MOVING_STATUS, &mut self.table, i64::from(ms));
        let cur = if self.torque_on() {
            (self.load_ma / MA_PER_UNIT)
                .round()
                .clamp(-32768.0, 32767.0)
        } else {
            0.0
        };
        // Clamped to i16 range above.
        #[allow(clippy::cast_possible_truncation)]
        put(&ct::PRESENT_CURRENT, &mut self.table, cur as i64);
        let vel = profile::ticks_s_to_velocity_units(s.velocity).round();
        put(&ct::PRESENT_VELOCITY, &mut self.table, clamp_i32(vel));
        put(&ct::VELOCITY_TRAJECTORY, &mut self.table, clamp_i32(vel));
        put(
            &ct::PRESENT_POSITION,
            &mut self.table,
            clamp_i32(s.position.round()),
        );
        put(
            &ct::POSITION_TRAJECTORY,
            &mut self.table,
            clamp_i32(s.position.round()),
        );
    }

    /// The state at `t_ns`.
    pub fn snapshot(&mut self, t_ns: u64) -> SimSnapshot {
        self.advance(t_ns);
        let s = self.traj.sample(t_ns);
        let g = |i: &Item| self.get(i);
        SimSnapshot {
            t_ns,
            present_position_ticks: i32::try_from(g(&ct::PRESENT_POSITION)).unwrap_or(0),
            position_exact: s.position,
            present_velocity: i32::try_from(g(&ct::PRESENT_VELOCITY)).unwrap_or(0),
            velocity_ticks_s: s.velocity,
            goal_position_ticks: i32::try_from(g(&ct::GOAL_POSITION)).unwrap_or(0),
            moving: g(&ct::MOVING) != 0,
            moving_status: u8::try_from(g(&ct::MOVING_STATUS)).unwrap_or(0),
            torque_enabled: self.torque_on(),
            hardware_error: self.hw_error(),
            operating_mode: self.mode(),
            present_current_ma: ct::PRESENT_CURRENT.to_physical(g(&ct::PRESENT_CURRENT)),
            load_current_ma: self.load_ma,
            profile_velocity: u32::try_from(g(&ct::PROFILE_VELOCITY)).unwrap_or(0),
            profile_acceleration: u32::try_from(g(&ct::PROFILE_ACCELERATION)).unwrap_or(0),
            id: self.id(),
            instructions_received: self.instructions,
            replies_sent: self.replies,
            bus_watchdog: i8::try_from(g(&ct::BUS_WATCHDOG)).unwrap_or(0),
            watchdog_expiries: self.watchdog_expiries,
        }
    }

    /// Check a write of `data` at `addr` against the XM430's rules.
    fn check_write(&self, addr: u16, data: &[u8]) -> Result<(), DeviceError> {
        let len = u16::try_from(data.len()).map_err(|_| DeviceError::DataLength)?;
        let end = usize::from(addr) + data.len();
        if end > TABLE_LEN {
            return Err(DeviceError::Access);
        }
        for a in addr..addr + len {
            if owner(a).is_none() {
                return Err(DeviceError::Access);
            }
        }
        for item in ct::items_in(addr, len) {
            if item.addr < addr || item.end() > addr + len {
                return Err(DeviceError::DataLength);
            }
        }
        for item in ct::items_in(addr, len) {
            if item.access == Access::R {
                return Err(DeviceError::Access);
            }
            if item.area == Area::Eeprom && self.torque_on() {
                return Err(DeviceError::Access);
            }
        }
        for item in ct::items_in(addr, len) {
            let off = usize::from(item.addr - addr);
            let v = data.get(off..).and_then(|b| item.decode(b)).unwrap_or(0);
            if v < item.min || v > item.max {
                return Err(DeviceError::DataRange);
            }
            self.check_limits(item, v)?;
        }
        Ok(())
    }

    fn check_limits(&self, item: &Item, v: i64) -> Result<(), DeviceError> {
        let limit = |l: &Item| self.get(l);
        let a = item.addr;
        let goal_item = [
            ct::GOAL_PWM.addr,
            ct::GOAL_CURRENT.addr,
            ct::GOAL_VELOCITY.addr,
            ct::GOAL_POSITION.addr,
        ]
        .contains(&a);
        if goal_item && self.watchdog_error() {
            // Bus Watchdog Error: the goal items are read-only until 0 is written to 98.
            return Err(DeviceError::DataRange);
        }
        let bad = if a == ct::OPERATING_MODE.addr {
            (!u8::try_from(v).is_ok_and(operating_mode::is_valid)).then_some(DeviceError::DataRange)
        } else if a == ct::GOAL_POSITION.addr {
            if self.mode() == operating_mode::POSITION {
                (v < limit(&ct::MIN_POSITION_LIMIT) || v > limit(&ct::MAX_POSITION_LIMIT))
                    .then_some(DeviceError::DataLimit)
            } else {
                (v.abs() > EXTENDED_GOAL_LIMIT).then_some(DeviceError::DataRange)
            }
        } else if a == ct::GOAL_VELOCITY.addr {
            (v.abs() > limit(&ct::VELOCITY_LIMIT)).then_some(DeviceError::DataLimit)
        } else if a == ct::GOAL_CURRENT.addr {
            (v.abs() > limit(&ct::CURRENT_LIMIT)).then_some(DeviceError::DataLimit)
        } else if a == ct::GOAL_PWM.addr {
            (v.abs() > limit(&ct::PWM_LIMIT)).then_some(DeviceError::DataLimit)
        } else {
            None
        };
        bad.map_or(Ok(()), Err)
    }

    /// Apply a write already checked.
    fn apply_write(&mut self, t_ns: u64, addr: u16, data: &[u8]) -> Result<(), DeviceError> {
        let len = u16::try_from(data.len()).map_err(|_| DeviceError::DataLength)?;
        // Torque Enable first: it changes how the rest applies.
        let mode_before = self.mode();
        for item in ct::items_in(addr, len) {
            let off = usize::from(item.addr - addr);
            let v = data.get(off..).and_then(|b| item.decode(b)).unwrap_or(0);
            if item.addr == ct::TORQUE_ENABLE.addr {
                if v != 0 && self.hw_error() != 0 {
                    // After a shutdown only a Reboot restores torque.
                    return Err(DeviceError::ResultFail);
                }
                if (v != 0) != self.torque_on() {
                    self.set_torque(t_ns, v != 0);
                }
                continue;
            }
            put(item, &mut self.table, v);
        }
        // Indirect ranges: stored, not mapped.
        for a in addr..addr + len {
            if ct::is_indirect(a)
                && let (Some(dst), Some(&b)) = (
                    self.table.get_mut(usize::from(a)),
                    data.get(usize::from(a - addr)),
                )
            {
                *dst = b;
            }
        }
        let mode_after = self.mode();
        if mode_after != mode_before {
            // A mode switch resets the profile; mode 3 collapses the position to one turn.
            put(&ct::PROFILE_VELOCITY, &mut self.table, 0);
            put(&ct::PROFILE_ACCELERATION, &mut self.table, 0);
            if mode_after == operating_mode::POSITION {
                let p = wrap_one_turn(self.traj.sample(t_ns).position.round());
                self.traj = Trajectory::hold(t_ns, p);
            }
        }
        let goal_written = ct::items_in(addr, len).any(|i| i.addr == ct::GOAL_POSITION.addr);
        if goal_written && self.torque_on() && is_position_mode(mode_after) {
            let goal = self.get(&ct::GOAL_POSITION);
            let now = self.traj.sample(t_ns);
            // i32 range: exact in f64.
            #[allow(clippy::cast_precision_loss)]
            let goal_f = goal as f64;
            self.traj = Trajectory::plan(
                t_ns,
                now.position,
                now.velocity,
                goal_f,
                &self.profile_params(),
            );
        }
        Ok(())
    }

    fn write(&mut self, t_ns: u64, addr: u16, data: &[u8]) -> Result<(), DeviceError> {
        self.check_write(addr, data)?;
        self.apply_write(t_ns, addr, data)
    }

    fn read(
        &mut self,
        t_ns: u64,
        addr: u16,
        len: u16,
        out: &mut Vec<u8>,
    ) -> Result<(), DeviceError> {
        let end = usize::from(addr) + usize::from(len);
        if len == 0 {
            return Err(DeviceError::DataLength);
        }
        if end > TABLE_LEN {
            return Err(DeviceError::Access);
        }
        self.advance(t_ns);
        out.extend_from_slice(self.table.get(usize::from(addr)..end).unwrap_or_default());
        Ok(())
    }

    fn reboot(&mut self, t_ns: u64) {
        let p = wrap_one_turn(self.traj.sample(t_ns).position.round());
        self.load_defaults(false, false);
        self.traj = Trajectory::hold(t_ns, p);
        self.boot_ns = t_ns;
        self.registered = None;
        self.over_limit_since = None;
        self.advance(t_ns);
    }

    /// Write one item at `t_ns` under the same rules as a Write instruction (for a virtual rig
    /// that drives the servo without a byte stream).
    ///
    /// # Errors
    /// The device error a Write instruction would report.
    pub fn write_item(&mut self, t_ns: u64, item: &Item, value: i64) -> Result<(), DeviceError> {
        self.communicated(t_ns);
        self.advance(t_ns);
        let (b, n) = item.encode(value);
        self.write(t_ns, item.addr, b.get(..n).unwrap_or_default())
    }

    /// Read one item at `t_ns` (Present* items brought up to date first).
    #[must_use]
    pub fn read_item(&mut self, t_ns: u64, item: &Item) -> i64 {
        self.advance(t_ns);
        self.get(item)
    }

    /// Handle one received packet at `t_ns`; any reply is appended to `out`.
    pub fn handle(&mut self, pkt: &protocol::Packet<'_>, t_ns: u64, out: &mut Vec<u8>) -> Outcome {
        let my_id = self.id();
        let broadcast = pkt.id == BROADCAST_ID;
        if pkt.id != my_id && !broadcast {
            return Outcome::default();
        }
        if pkt.instruction == protocol::inst::STATUS {
            return Outcome::default();
        }
        self.instructions += 1;
        self.communicated(t_ns);
        self.advance(t_ns);
        let srl = self.get(&ct::STATUS_RETURN_LEVEL);
        let mut data = Vec::new();
        // (reply allowed, result)
        let (reply, result): (bool, Result<(), DeviceError>) = match pkt.instruction() {
            Err(protocol::ProtocolError::UnknownInstruction { .. }) => {
                (!broadcast && srl >= 2, Err(DeviceError::Instruction))
            }
            Err(_) => (!broadcast && srl >= 2, Err(DeviceError::DataLength)),
            Ok(i) => match i {
                ParsedInstruction::Ping => {
                    data.extend_from_slice(&self.cfg.model.model_number().to_le_bytes());
                    data.push(self.cfg.firmware);
                    (true, Ok(()))
                }
                ParsedInstruction::Read { addr, len } => {
                    let r = self.read(t_ns, addr, len, &mut data);
                    (!broadcast && srl >= 1, r)
                }
                ParsedInstruction::Write { addr, data: d } => {
                    (!broadcast && srl >= 2, self.write(t_ns, addr, d))
                }
                ParsedInstruction::RegWrite { addr, data: d } => {
                    let r = self.check_write(addr, d).map(|()| {
                        self.registered = Some((addr, d.to_vec()));
                        put(&ct::REGISTERED_INSTRUCTION, &mut self.table, 1);
                    });
                    (!broadcast && srl >= 2, r)
                }
                ParsedInstruction::Action => {
                    let r = match self.registered.take() {
                        Some((addr, d)) => {
                            put(&ct::REGISTERED_INSTRUCTION, &mut self.table, 0);
                            self.write(t_ns, addr, &d)
                        }
                        None => Err(DeviceError::Instruction),
                    };
                    (!broadcast && srl >= 2, r)
                }
                ParsedInstruction::FactoryReset(opt) => {
                    let r = match opt {
                        None => Err(DeviceError::DataRange),
                        Some(FactoryReset::All) if broadcast => Err(DeviceError::DataRange),
                        Some(_) if self.torque_on() => Err(DeviceError::Access),
                        Some(o) => Ok(o),
                    };
                    let reply = !broadcast && srl >= 2;
                    let n = self.reply(my_id, r.err(), &[], reply, out);
                    if let Ok(o) = r {
                        let keep_baud = o == FactoryReset::ExceptIdAndBaud;
                        let keep_id = o != FactoryReset::All;
                        let (id, baud) = (self.get(&ct::ID), self.get(&ct::BAUD_RATE));
                        self.load_defaults(true, true);
                        if keep_id {
                            put(&ct::ID, &mut self.table, id);
                        }
                        if keep_baud {
                            put(&ct::BAUD_RATE, &mut self.table, baud);
                        }
                        self.reboot(t_ns);
                    }
                    return n;
                }
                ParsedInstruction::Reboot => {
                    let n = self.reply(my_id, None, &[], !broadcast && srl >= 2, out);
                    self.reboot(t_ns);
                    return n;
                }
                ParsedInstruction::Clear(p) => {
                    let r = if p != CLEAR_MULTI_TURN {
                        Err(DeviceError::DataRange)
                    } else if self.traj.sample(t_ns).in_progress {
                        Err(DeviceError::ResultFail)
                    } else {
                        let p = wrap_one_turn(self.traj.sample(t_ns).position.round());
                        self.traj = Trajectory::hold(t_ns, p);
                        self.advance(t_ns);
                        Ok(())
                    };
                    (!broadcast && srl >= 2, r)
                }
                ParsedInstruction::SyncRead { addr, len, ids } => {
                    if !broadcast || !ids.contains(&my_id) {
                        return Outcome::default();
                    }
                    let r = self.read(t_ns, addr, len, &mut data);
                    (srl >= 1, r)
                }
                i @ ParsedInstruction::SyncWrite { addr, .. } => {
                    if let Some(d) = i.sync_write_data(my_id) {
                        // No status for Sync Write; an error is simply not applied.
                        let _ = self.write(t_ns, addr, d);
                    }
                    return Outcome::default();
                }
                i @ ParsedInstruction::BulkRead(_) => {
                    let Some((addr, len)) = i.bulk_read_entry(my_id) else {
                        return Outcome::default();
                    };
                    let r = self.read(t_ns, addr, len, &mut data);
                    (broadcast && srl >= 1, r)
                }
                i @ ParsedInstruction::BulkWrite(_) => {
                    if let Some((addr, d)) = i.bulk_write_entry(my_id) {
                        let _ = self.write(t_ns, addr, d);
                    }
                    return Outcome::default();
                }
            },
        };
        let (err, payload) = match result {
            Ok(()) => (None, &data[..]),
            Err(e) => (Some(e), &[][..]),
        };
        self.reply(my_id, err, payload, reply, out)
    }

    fn reply(
        &mut self,
        id: u8,
        err: Option<DeviceError>,
        data: &[u8],
        allowed: bool,
        out: &mut Vec<u8>,
    ) -> Outcome {
        if !allowed {
            return Outcome::default();
        }
        if self.silent {
            return Outcome::default();
        }
        if self.no_reply > 0 {
            self.no_reply -= 1;
            return Outcome::default();
        }
        let flags = StatusFlags {
            alert: self.hw_error() != 0,
            error: err,
        };
        let start = out.len();
        let Ok(n) = protocol::encode_status(id, flags.to_byte(), data, out) else {
            return Outcome::default();
        };
        if self.corrupt > 0 {
            self.corrupt -= 1;
            if let Some(last) = out.last_mut() {
                *last ^= 0x5A;
            }
        }
        debug_assert_eq!(out.len() - start, n);
        self.replies += 1;
        Outcome { reply_len: n }
    }
}

fn is_position_mode(m: u8) -> bool {
    matches!(
        m,
        operating_mode::POSITION
            | operating_mode::EXTENDED_POSITION
            | operating_mode::CURRENT_BASED_POSITION
    )
}

fn wrap_one_turn(p: f64) -> f64 {
    // 4096 is exact in f64.
    #[allow(clippy::cast_precision_loss)]
    let t = TICKS_PER_REV as f64;
    p.rem_euclid(t)
}

fn clamp_i32(v: f64) -> i64 {
    // Clamped to i32 before the cast.
    #[allow(clippy::cast_possible_truncation)]
    let r = v.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i64;
    r
}

/// A cloneable handle on a simulated servo: the virtual rig reads its state and sets its load,
/// tests inject faults, the shell serves it.
#[derive(Debug, Clone)]
pub struct SimHandle {
    core: Arc<Mutex<Xm430Core>>,
    clock: SimClock,
}

/// The simulator's time base: host time (ns since the Unix epoch) derived from tokio's clock,
/// so that tests with paused time stay deterministic.
#[derive(Debug, Clone, Copy)]
pub struct SimClock {
    base: tokio::time::Instant,
    base_ns: u64,
}

impl SimClock {
    /// Start now (requires a tokio runtime context only when read under paused time).
    #[must_use]
    pub fn start() -> Self {
        let base_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Self {
            base: tokio::time::Instant::now(),
            base_ns,
        }
    }

    /// Host time now, ns since the Unix epoch.
    #[must_use]
    pub fn now_ns(&self) -> u64 {
        let e = u64::try_from(self.base.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.base_ns.saturating_add(e)
    }

    /// The tokio instant of a host time.
    #[must_use]
    pub fn instant_of(&self, t_ns: u64) -> tokio::time::Instant {
        self.base + Duration::from_nanos(t_ns.saturating_sub(self.base_ns))
    }
}

impl SimHandle {
    /// A servo powered up now.
    #[must_use]
    pub fn new(cfg: SimConfig) -> Self {
        let clock = SimClock::start();
        Self {
            core: Arc::new(Mutex::new(Xm430Core::new(cfg, clock.now_ns()))),
            clock,
        }
    }

    fn with<R>(&self, f: impl FnOnce(&mut Xm430Core) -> R) -> R {
        let mut g = self.core.lock().unwrap_or_else(PoisonError::into_inner);
        f(&mut g)
    }

    /// The clock the servo runs on.
    #[must_use]
    pub fn clock(&self) -> SimClock {
        self.clock
    }

    /// State at host time `t_ns`.
    #[must_use]
    pub fn snapshot_at(&self, t_ns: u64) -> SimSnapshot {
        self.with(|c| c.snapshot(t_ns))
    }

    /// State now.
    #[must_use]
    pub fn snapshot(&self) -> SimSnapshot {
        self.snapshot_at(self.clock.now_ns())
    }

    /// Set the load current (tendon tension → motor current), mA.
    pub fn set_load_current_ma(&self, ma: f64) {
        let t = self.clock.now_ns();
        self.with(|c| c.set_load_current_ma(t, ma));
    }

    /// Inject a fault now.
    pub fn inject(&self, fault: Fault) {
        let t = self.clock.now_ns();
        self.with(|c| c.inject(t, fault));
    }

    /// Clear communication faults.
    pub fn clear_comm_faults(&self) {
        self.with(Xm430Core::clear_comm_faults);
    }

    /// Run `f` on the core (tests, the virtual rig).
    pub fn with_core<R>(&self, f: impl FnOnce(&mut Xm430Core) -> R) -> R {
        self.with(f)
    }
}

/// How the shell times its replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pacing {
    /// Like the wire, to within tens of µs: the wait runs as `std::thread::sleep` on tokio's
    /// blocking pool (tokio's own timer has 1 ms resolution). Real time only: for paused-time
    /// tests use `Coarse`. For pty use and benches.
    #[default]
    Wire,
    /// Like the wire, sleeping on the serving thread itself (`std::thread::sleep`): for a shell
    /// that runs alone on its own thread's current-thread runtime, where a blocking sleep holds up
    /// nothing else and saves the two wake-ups (pool thread, then task) of `Wire`. Real time only.
    OwnThread,
    /// Like the wire at tokio's millisecond timer resolution only (for paused-time tests).
    Coarse,
    /// Reply at once.
    Immediate,
}

/// Shell options.
#[derive(Debug, Default)]
pub struct ServeOptions {
    /// Reply timing.
    pub pacing: Pacing,
    /// Write every received byte here (capture of what the client sent).
    pub capture: Option<std::fs::File>,
}

/// Time a packet of `bytes` takes on the wire at `baud`, 8N1 (10 bits per byte).
#[must_use]
pub fn wire_time(bytes: usize, baud: u32) -> Duration {
    let bits = u64::try_from(bytes).unwrap_or(u64::MAX).saturating_mul(10);
    Duration::from_nanos(bits.saturating_mul(1_000_000_000) / u64::from(baud.max(1)))
}

/// Serve the simulated servo on `port` until end of stream; returns the I/O error that ended it,
/// if any.
///
/// # Errors
/// I/O errors of the port or of the capture file.
pub async fn serve<P>(mut port: P, sim: SimHandle, mut opts: ServeOptions) -> std::io::Result<()>
where
    P: AsyncRead + AsyncWrite + Unpin,
{
    use std::io::Write as _;
    let mut finder = PacketFinder::new();
    let mut buf = vec![0u8; 4096];
    let mut out = Vec::with_capacity(1024);
    loop {
        let n = port.read(&mut buf).await?;
        if n == 0 {
            return Ok(());
        }
        let rx = sim.clock.now_ns();
        let rx_bytes = buf.get(..n).unwrap_or_default();
        if let Some(f) = opts.capture.as_mut() {
            f.write_all(rx_bytes)?;
            f.flush()?;
        }
        finder.push(rx_bytes);
        while let Some(r) = finder.next_packet() {
            let Ok(pkt) = r else { continue };
            let inst_len = protocol::PREFIX_LEN + 1 + pkt.params.len() + 2;
            out.clear();
            let (outcome, baud, rdt) = sim.with(|c| {
                let o = c.handle(&pkt, rx, &mut out);
                (o, c.baud(), c.return_delay())
            });
            if outcome.reply_len == 0 {
                continue;
            }
            let delay = wire_time(inst_len + outcome.reply_len, baud) + rdt;
            let deadline = sim.clock.instant_of(rx) + delay;
            pace(opts.pacing, deadline).await;
            // No flush: on a serial port it is a blocking tcdrain().
            port.write_all(&out).await?;
        }
    }
}

/// A simulated servo served on a fresh pseudo-terminal by a task of the current runtime.
/// Clients open [`PtySim::path`] (e.g. `/dev/pts/5`) like a U2D2. Dropping it stops serving.
#[derive(Debug)]
pub struct PtySim {
    /// Handle on the servo.
    pub handle: SimHandle,
    /// Path of the pty's client end.
    pub path: String,
    // Our own open client end keeps the pty alive while clients come and go.
    _slave: tokio_serial::SerialStream,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl PtySim {
    /// Open a pty pair and serve a new simulated servo on it.
    ///
    /// # Errors
    /// If the pty cannot be created or has no name.
    ///
    /// # Panics
    /// Outside a tokio runtime.
    pub fn start(cfg: SimConfig, opts: ServeOptions) -> std::io::Result<Self> {
        use tokio_serial::SerialPort as _;
        let (master, slave) = tokio_serial::SerialStream::pair().map_err(std::io::Error::other)?;
        let path = slave
            .name()
            .ok_or_else(|| std::io::Error::other("pty without a name"))?;
        let handle = SimHandle::new(cfg);
        let task = tokio::spawn(serve(master, handle.clone(), opts));
        Ok(Self {
            handle,
            path,
            _slave: slave,
            task,
        })
    }
}

impl Drop for PtySim {
    fn drop(&mut self) {
        self.task.abort();
    }
}

async fn pace(p: Pacing, deadline: tokio::time::Instant) {
    match p {
        Pacing::Immediate => {}
        Pacing::Coarse => tokio::time::sleep_until(deadline).await,
        Pacing::OwnThread => {
            let now = tokio::time::Instant::now();
            if deadline > now {
                std::thread::sleep(deadline - now);
            }
        }
        Pacing::Wire => {
            let now = tokio::time::Instant::now();
            if deadline > now {
                // tokio's timer has 1 ms resolution and, on a busy machine, wakes late: sleep on
                // a blocking-pool thread instead (nanosleep, ~50 µs slack), leaving the executor
                // free.
                let d = deadline - now;
                if tokio::task::spawn_blocking(move || std::thread::sleep(d))
                    .await
                    .is_err()
                {
                    tokio::time::sleep_until(deadline).await;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Instruction, encode_instruction};

    fn exchange(
        core: &mut Xm430Core,
        t: u64,
        i: &Instruction<'_>,
    ) -> Option<(StatusFlags, Vec<u8>)> {
        let mut tx = Vec::new();
        encode_instruction(1, i, &mut tx).unwrap();
        let mut f = PacketFinder::new();
        f.push(&tx);
        let pkt = f.next_packet().unwrap().unwrap();
        let mut out = Vec::new();
        let o = core.handle(&pkt, t, &mut out);
        if o.reply_len == 0 {
            return None;
        }
        let mut g = PacketFinder::new();
        g.push(&out);
        let p = g.next_packet()?.ok()?;
        let s = p.status().ok()?;
        Some((s.flags, s.data.to_vec()))
    }

    fn write(core: &mut Xm430Core, t: u64, addr: u16, data: &[u8]) -> StatusFlags {
        exchange(core, t, &Instruction::Write { addr, data })
            .unwrap()
            .0
    }

    #[test]
    fn ping_and_access_rules() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        let (f, d) = exchange(&mut c, 0, &Instruction::Ping).unwrap();
        assert_eq!(f, StatusFlags::default());
        assert_eq!(d, [0xFC, 0x03, 46]);
        assert_eq!(write(&mut c, 0, 11, &[4]).error, None);
        assert_eq!(write(&mut c, 0, 64, &[1]).error, None);
        // EEPROM while torque on.
        assert_eq!(write(&mut c, 0, 11, &[3]).error, Some(DeviceError::Access));
        // Read-only item.
        assert_eq!(
            write(&mut c, 0, 132, &[0, 0, 0, 0]).error,
            Some(DeviceError::Access)
        );
        // Partial item.
        assert_eq!(
            write(&mut c, 0, 116, &[0, 2]).error,
            Some(DeviceError::DataLength)
        );
        // Out of range.
        assert_eq!(
            write(&mut c, 0, 64, &[2]).error,
            Some(DeviceError::DataRange)
        );
        let big = 2_000_000i32.to_le_bytes();
        assert_eq!(
            write(&mut c, 0, 116, &big).error,
            Some(DeviceError::DataRange)
        );
        assert_eq!(write(&mut c, 0, 64, &[0]).error, None);
        assert_eq!(
            write(&mut c, 0, 11, &[7]).error,
            Some(DeviceError::DataRange)
        );
    }

    #[test]
    fn status_return_level_and_broadcast() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        assert!(write(&mut c, 0, 68, &[1]).error.is_none());
        assert!(
            exchange(
                &mut c,
                0,
                &Instruction::Write {
                    addr: 65,
                    data: &[1]
                }
            )
            .is_none()
        );
        assert!(exchange(&mut c, 0, &Instruction::Read { addr: 65, len: 1 }).is_some());
        assert!(write_level0(&mut c));
        assert!(exchange(&mut c, 0, &Instruction::Read { addr: 65, len: 1 }).is_none());
        assert!(exchange(&mut c, 0, &Instruction::Ping).is_some());
    }

    fn write_level0(c: &mut Xm430Core) -> bool {
        exchange(
            c,
            0,
            &Instruction::Write {
                addr: 68,
                data: &[0],
            },
        )
        .is_none()
            && c.get(&ct::STATUS_RETURN_LEVEL) == 0
    }

    #[test]
    fn profile_motion_and_moving_flags() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        write(&mut c, 0, 11, &[4]);
        write(&mut c, 0, 108, &20u32.to_le_bytes());
        write(&mut c, 0, 112, &100u32.to_le_bytes());
        write(&mut c, 0, 64, &[1]);
        write(&mut c, 0, 116, &8192i32.to_le_bytes());
        let s = c.snapshot(100_000_000);
        assert!(s.moving);
        assert_eq!(s.moving_status & 0x02, 0x02);
        assert_eq!(s.moving_status >> 4, 3);
        assert!(s.present_position_ticks > 0 && s.present_position_ticks < 8192);
        let s = c.snapshot(10_000_000_000);
        assert!(!s.moving);
        assert_eq!(s.present_position_ticks, 8192);
        assert_eq!(s.moving_status & 0x01, 0x01);
        // Reboot collapses the multi-turn position and turns torque off.
        assert!(exchange(&mut c, 10_000_000_000, &Instruction::Reboot).is_some());
        let s = c.snapshot(10_000_000_001);
        assert_eq!(s.present_position_ticks, 0);
        assert!(!s.torque_enabled);
    }

    const MS: u64 = 1_000_000;

    /// Extended position mode, a slow profile, torque on and a far goal at t = 0; the Bus
    /// Watchdog set to `units` × 20 ms.
    fn moving_with_watchdog(units: u8) -> Xm430Core {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        write(&mut c, 0, 11, &[4]);
        write(&mut c, 0, 108, &20u32.to_le_bytes());
        write(&mut c, 0, 112, &100u32.to_le_bytes());
        write(&mut c, 0, 64, &[1]);
        assert_eq!(write(&mut c, 0, 98, &[units]).error, None);
        write(&mut c, 0, 116, &100_000i32.to_le_bytes());
        c
    }

    #[test]
    fn bus_watchdog_stops_the_servo_when_the_host_goes_silent() {
        // 5 units = 100 ms. Nothing after the goal write at t = 0.
        let mut c = moving_with_watchdog(5);
        let before = c.snapshot(99 * MS);
        assert!(before.moving);
        assert_eq!(before.bus_watchdog, 5);
        // Asked late (2 s on), the servo stopped where it was at 100 ms, not later.
        let at_expiry = c.traj.sample(100 * MS).position;
        let after = c.snapshot(2_000 * MS);
        assert!(!after.moving, "{after:?}");
        assert!(
            (after.position_exact - at_expiry).abs() < 1.0,
            "{} vs {at_expiry}",
            after.position_exact
        );
        assert!(after.position_exact < 50_000.0);
        assert!(after.torque_enabled, "torque stays on");
        assert_eq!(after.bus_watchdog, -1);
        assert_eq!(after.watchdog_expiries, 1);
        assert_eq!(after.hardware_error, 0);
        // The error reads as 0xFF; the alert bit is not set.
        let (f, d) = exchange(&mut c, 2_000 * MS, &Instruction::Read { addr: 98, len: 1 }).unwrap();
        assert_eq!(d, [0xFF]);
        assert!(!f.alert);
        // Goal items are refused with Data Range Error; other writes go through.
        for (addr, data) in [
            (116u16, &100_000i32.to_le_bytes()[..]),
            (104, &10i32.to_le_bytes()[..]),
            (102, &10i16.to_le_bytes()[..]),
            (100, &10i16.to_le_bytes()[..]),
        ] {
            assert_eq!(
                write(&mut c, 2_000 * MS, addr, data).error,
                Some(DeviceError::DataRange),
                "goal item {addr}"
            );
        }
        assert_eq!(write(&mut c, 2_000 * MS, 65, &[1]).error, None);
        assert!(!c.snapshot(2_001 * MS).moving);
        // Writing 0 clears the error; goals are accepted again.
        assert_eq!(write(&mut c, 2_010 * MS, 98, &[0]).error, None);
        assert_eq!(c.snapshot(2_010 * MS).bus_watchdog, 0);
        assert_eq!(
            write(&mut c, 2_020 * MS, 116, &100_000i32.to_le_bytes()).error,
            None
        );
        // Disarmed: long silence does not stop it.
        assert!(c.snapshot(2_500 * MS).moving);
    }

    #[test]
    fn bus_watchdog_fed_by_any_instruction_and_idle_without_torque() {
        let mut c = moving_with_watchdog(5);
        // A read every 80 ms keeps it armed and moving.
        for k in 1..=20u64 {
            assert!(exchange(&mut c, k * 80 * MS, &Instruction::Ping).is_some());
        }
        let s = c.snapshot(1_650 * MS);
        assert!(s.moving);
        assert_eq!(s.bus_watchdog, 5);
        // A packet for another id does not count.
        let mut tx = Vec::new();
        encode_instruction(7, &Instruction::Ping, &mut tx).unwrap();
        let mut f = PacketFinder::new();
        f.push(&tx);
        let pkt = f.next_packet().unwrap().unwrap();
        let mut out = Vec::new();
        c.handle(&pkt, 1_700 * MS, &mut out);
        assert_eq!(c.snapshot(1_750 * MS).bus_watchdog, -1);

        // Torque off: not monitored.
        let mut c = moving_with_watchdog(1);
        write(&mut c, 0, 64, &[0]);
        let s = c.snapshot(5_000 * MS);
        assert_eq!(s.bus_watchdog, 1);
        assert_eq!(s.watchdog_expiries, 0);
        // Values outside 0-127 are refused (0xFF is the error status, not a setting).
        for v in [0x80u8, 0xFF] {
            assert_eq!(
                write(&mut c, 5_000 * MS, 98, &[v]).error,
                Some(DeviceError::DataRange)
            );
        }
        // A Reboot restores the default: off.
        let mut c = moving_with_watchdog(1);
        assert_eq!(c.snapshot(100 * MS).bus_watchdog, -1);
        exchange(&mut c, 100 * MS, &Instruction::Reboot);
        assert_eq!(c.snapshot(101 * MS).bus_watchdog, 0);
    }

    #[test]
    fn overload_by_load_and_by_injection() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        write(&mut c, 0, 64, &[1]);
        c.set_load_current_ma(0, 500.0);
        let s = c.snapshot(1);
        assert!((s.present_current_ma - 500.0).abs() < 2.0);
        c.set_load_current_ma(1, 5000.0);
        assert!(c.snapshot(900_000_000).torque_enabled);
        let s = c.snapshot(1_100_000_000);
        assert!(!s.torque_enabled);
        assert_eq!(s.hardware_error, hw_error::OVERLOAD);
        let (f, _) = exchange(&mut c, 1_100_000_000, &Instruction::Ping).unwrap();
        assert!(f.alert);
        c.set_load_current_ma(1_100_000_000, 0.0);
        assert_eq!(
            write(&mut c, 1_100_000_000, 64, &[1]).error,
            Some(DeviceError::ResultFail)
        );
        exchange(&mut c, 1_200_000_000, &Instruction::Reboot);
        let (f, _) = exchange(&mut c, 1_300_000_000, &Instruction::Ping).unwrap();
        assert!(!f.alert);
        assert_eq!(write(&mut c, 1_300_000_000, 64, &[1]).error, None);
        c.inject(1_300_000_000, Fault::Overload);
        assert!(!c.snapshot(1_300_000_001).torque_enabled);
    }

    #[test]
    fn direct_item_access_follows_the_same_rules() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        c.write_item(0, &ct::OPERATING_MODE, 4).unwrap();
        c.write_item(0, &ct::TORQUE_ENABLE, 1).unwrap();
        assert_eq!(
            c.write_item(0, &ct::DRIVE_MODE, 1),
            Err(DeviceError::Access)
        );
        assert_eq!(
            c.write_item(0, &ct::PRESENT_POSITION, 1),
            Err(DeviceError::Access)
        );
        c.write_item(0, &ct::GOAL_POSITION, -4096).unwrap();
        assert_eq!(c.read_item(60_000_000_000, &ct::PRESENT_POSITION), -4096);
    }

    #[test]
    fn comm_faults() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        c.inject(0, Fault::NoReply(1));
        assert!(exchange(&mut c, 0, &Instruction::Ping).is_none());
        assert!(exchange(&mut c, 0, &Instruction::Ping).is_some());
        c.inject(0, Fault::CorruptReply(1));
        assert!(
            exchange(&mut c, 0, &Instruction::Ping).is_none(),
            "CRC must fail"
        );
        c.inject(0, Fault::Silence);
        assert!(exchange(&mut c, 0, &Instruction::Ping).is_none());
        c.clear_comm_faults();
        assert!(exchange(&mut c, 0, &Instruction::Ping).is_some());
    }

    #[test]
    fn reg_write_action_clear_and_factory_reset() {
        let mut c = Xm430Core::new(SimConfig::default(), 0);
        let (f, _) = exchange(&mut c, 0, &Instruction::Action).unwrap();
        assert_eq!(f.error, Some(DeviceError::Instruction));
        exchange(
            &mut c,
            0,
            &Instruction::RegWrite {
                addr: 65,
                data: &[1],
            },
        );
        assert_eq!(c.get(&ct::REGISTERED_INSTRUCTION), 1);
        assert_eq!(c.get(&ct::LED), 0);
        exchange(&mut c, 0, &Instruction::Action);
        assert_eq!(c.get(&ct::LED), 1);
        write(&mut c, 0, 11, &[4]);
        write(&mut c, 0, 64, &[1]);
        write(&mut c, 0, 116, &(-5000i32).to_le_bytes());
        let (f, _) = exchange(&mut c, 1_000, &Instruction::ClearMultiTurn).unwrap();
        assert_eq!(f.error, Some(DeviceError::ResultFail), "moving");
        let (f, _) = exchange(&mut c, 60_000_000_000, &Instruction::ClearMultiTurn).unwrap();
        assert_eq!(f.error, None);
        assert_eq!(
            c.snapshot(60_000_000_001).present_position_ticks,
            (-5000i32).rem_euclid(4096)
        );
        write(&mut c, 60_000_000_001, 64, &[0]);
        write(&mut c, 0, 7, &[3]);
        assert_eq!(c.id(), 3);
        let mut tx = Vec::new();
        encode_instruction(
            3,
            &Instruction::FactoryReset(FactoryReset::ExceptId),
            &mut tx,
        )
        .unwrap();
        let mut f = PacketFinder::new();
        f.push(&tx);
        let p = f.next_packet().unwrap().unwrap();
        let mut out = Vec::new();
        c.handle(&p, 1, &mut out);
        assert_eq!(c.id(), 3);
        assert_eq!(c.get(&ct::OPERATING_MODE), 3);
    }
}
