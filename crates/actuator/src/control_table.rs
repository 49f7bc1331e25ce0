//! XM430 (W350 and W210) control table, Protocol 2.0, as data.
//!
//! Every item has its address, size, access, memory area, default, signedness, valid range and
//! unit scale here; the driver and the simulator both read this table instead of scattering
//! numbers. Sources: ROBOTIS e-Manual XM430-W350 / W210 pages (see `protocols.md` 2.6).
//! Defaults that differ between W350 and W210 other than the model number are not known here
//! and are taken to be equal (marked in the crate docs as unverified).

/// Read/write access of an item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only: writes get an Access Error.
    R,
    /// Read and write.
    Rw,
}

/// Where an item lives: EEPROM items can only be written while torque is off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    /// Addresses 0-63: non-volatile, locked while Torque Enable = 1.
    Eeprom,
    /// Volatile, reset to defaults on power-up and reboot.
    Ram,
}

/// One control table item.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    /// Name as in the e-Manual.
    pub name: &'static str,
    /// Address.
    pub addr: u16,
    /// Size in bytes (1, 2 or 4).
    pub size: u8,
    /// Access.
    pub access: Access,
    /// Memory area.
    pub area: Area,
    /// Value after power-up / factory reset.
    pub default: i64,
    /// Two's-complement signed.
    pub signed: bool,
    /// Smallest value accepted on write (fixed range; limits set by other items are separate).
    pub min: i64,
    /// Largest value accepted on write.
    pub max: i64,
    /// Physical value per raw unit (1.0 where the item has no unit).
    pub scale: f64,
    /// Unit of `raw * scale`.
    pub unit: &'static str,
}

impl Item {
    /// One past the last address.
    #[must_use]
    pub fn end(&self) -> u16 {
        self.addr + u16::from(self.size)
    }

    /// Raw value from its little-endian bytes (sign-extended if the item is signed).
    #[must_use]
    pub fn decode(&self, bytes: &[u8]) -> Option<i64> {
        let b = bytes.get(..usize::from(self.size))?;
        Some(match (self.size, self.signed) {
            (1, false) => i64::from(b[0]),
            (1, true) => i64::from(b[0] as i8),
            (2, false) => i64::from(u16::from_le_bytes([b[0], b[1]])),
            (2, true) => i64::from(i16::from_le_bytes([b[0], b[1]])),
            (4, false) => i64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (4, true) => i64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            _ => return None,
        })
    }

    /// Little-endian bytes of `value` truncated to the item size (two's complement).
    #[must_use]
    pub fn encode(&self, value: i64) -> ([u8; 4], usize) {
        // Truncation to the item width is the wire format (two's complement).
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let b = (value as u32).to_le_bytes();
        (b, usize::from(self.size))
    }

    /// Physical value of a raw value.
    #[must_use]
    pub fn to_physical(&self, raw: i64) -> f64 {
        // Raw control-table values are at most 32 bits: exact in f64.
        #[allow(clippy::cast_precision_loss)]
        let r = raw as f64;
        r * self.scale
    }
}

// A positional constructor keeps the table below one line per field, like the e-Manual's.
#[allow(clippy::too_many_arguments)]
const fn item(
    name: &'static str,
    addr: u16,
    size: u8,
    access: Access,
    default: i64,
    signed: bool,
    min: i64,
    max: i64,
    scale: f64,
    unit: &'static str,
) -> Item {
    Item {
        name,
        addr,
        size,
        access,
        area: if addr < 64 { Area::Eeprom } else { Area::Ram },
        default,
        signed,
        min,
        max,
        scale,
        unit,
    }
}

use Access::{R, Rw};

/// Degrees per position unit (360/4096).
pub const DEG_PER_TICK: f64 = 0.087_890_625;
/// Ticks per output-shaft revolution.
pub const TICKS_PER_REV: i64 = 4096;
/// rpm per velocity unit.
pub const RPM_PER_UNIT: f64 = 0.229;
/// rev/min² per velocity-based Profile Acceleration unit.
pub const RPM2_PER_ACCEL_UNIT: f64 = 214.577;
/// mA per current unit.
pub const MA_PER_UNIT: f64 = 2.69;
/// Extended position (modes 4 and 5) Goal Position limit, ±256 rev.
pub const EXTENDED_GOAL_LIMIT: i64 = 1_048_575;

/// Model Number(0).
pub const MODEL_NUMBER: Item = item("Model Number", 0, 2, R, 1020, false, 0, 65535, 1.0, "");
/// Model Information(2).
pub const MODEL_INFORMATION: Item = item(
    "Model Information",
    2,
    4,
    R,
    0,
    false,
    0,
    u32::MAX as i64,
    1.0,
    "",
);
/// Firmware Version(6).
pub const FIRMWARE_VERSION: Item = item("Firmware Version", 6, 1, R, 46, false, 0, 255, 1.0, "");
/// ID(7).
pub const ID: Item = item("ID", 7, 1, Rw, 1, false, 0, 252, 1.0, "");
/// Baud Rate(8).
pub const BAUD_RATE: Item = item("Baud Rate", 8, 1, Rw, 1, false, 0, 7, 1.0, "");
/// Return Delay Time(9), 2 µs per unit.
pub const RETURN_DELAY_TIME: Item =
    item("Return Delay Time", 9, 1, Rw, 250, false, 0, 254, 2.0, "us");
/// Drive Mode(10).
pub const DRIVE_MODE: Item = item("Drive Mode", 10, 1, Rw, 0, false, 0, 13, 1.0, "");
/// Operating Mode(11).
pub const OPERATING_MODE: Item = item("Operating Mode", 11, 1, Rw, 3, false, 0, 16, 1.0, "");
/// Secondary(Shadow) ID(12).
pub const SECONDARY_ID: Item = item("Secondary ID", 12, 1, Rw, 255, false, 0, 255, 1.0, "");
/// Protocol Type(13).
pub const PROTOCOL_TYPE: Item = item("Protocol Type", 13, 1, Rw, 2, false, 1, 2, 1.0, "");
/// Homing Offset(20).
pub const HOMING_OFFSET: Item = item(
    "Homing Offset",
    20,
    4,
    Rw,
    0,
    true,
    -1_044_479,
    1_044_479,
    DEG_PER_TICK,
    "deg",
);
/// Moving Threshold(24).
pub const MOVING_THRESHOLD: Item = item(
    "Moving Threshold",
    24,
    4,
    Rw,
    10,
    false,
    0,
    1023,
    RPM_PER_UNIT,
    "rpm",
);
/// Temperature Limit(31).
pub const TEMPERATURE_LIMIT: Item = item(
    "Temperature Limit",
    31,
    1,
    Rw,
    80,
    false,
    0,
    100,
    1.0,
    "degC",
);
/// Max Voltage Limit(32).
pub const MAX_VOLTAGE_LIMIT: Item = item(
    "Max Voltage Limit",
    32,
    2,
    Rw,
    160,
    false,
    60,
    160,
    0.1,
    "V",
);
/// Min Voltage Limit(34).
pub const MIN_VOLTAGE_LIMIT: Item =
    item("Min Voltage Limit", 34, 2, Rw, 95, false, 60, 160, 0.1, "V");
/// PWM Limit(36).
pub const PWM_LIMIT: Item = item("PWM Limit", 36, 2, Rw, 885, false, 0, 885, 0.113, "%");
/// Current Limit(38).
pub const CURRENT_LIMIT: Item = item(
    "Current Limit",
    38,
    2,
    Rw,
    1193,
    false,
    0,
    1193,
    MA_PER_UNIT,
    "mA",
);
/// Acceleration Limit(40).
pub const ACCELERATION_LIMIT: Item = item(
    "Acceleration Limit",
    40,
    4,
    Rw,
    32767,
    false,
    0,
    32767,
    RPM2_PER_ACCEL_UNIT,
    "rev/min^2",
);
/// Velocity Limit(44).
pub const VELOCITY_LIMIT: Item = item(
    "Velocity Limit",
    44,
    4,
    Rw,
    350,
    false,
    0,
    1023,
    RPM_PER_UNIT,
    "rpm",
);
/// Max Position Limit(48) (position mode 3 only).
pub const MAX_POSITION_LIMIT: Item = item(
    "Max Position Limit",
    48,
    4,
    Rw,
    4095,
    false,
    0,
    4095,
    DEG_PER_TICK,
    "deg",
);
/// Min Position Limit(52) (position mode 3 only).
pub const MIN_POSITION_LIMIT: Item = item(
    "Min Position Limit",
    52,
    4,
    Rw,
    0,
    false,
    0,
    4095,
    DEG_PER_TICK,
    "deg",
);
/// Shutdown(63).
pub const SHUTDOWN: Item = item("Shutdown", 63, 1, Rw, 52, false, 0, 255, 1.0, "");
/// Torque Enable(64).
pub const TORQUE_ENABLE: Item = item("Torque Enable", 64, 1, Rw, 0, false, 0, 1, 1.0, "");
/// LED(65).
pub const LED: Item = item("LED", 65, 1, Rw, 0, false, 0, 1, 1.0, "");
/// Status Return Level(68).
pub const STATUS_RETURN_LEVEL: Item =
    item("Status Return Level", 68, 1, Rw, 2, false, 0, 2, 1.0, "");
/// Registered Instruction(69).
pub const REGISTERED_INSTRUCTION: Item =
    item("Registered Instruction", 69, 1, R, 0, false, 0, 1, 1.0, "");
/// Hardware Error Status(70).
pub const HARDWARE_ERROR_STATUS: Item =
    item("Hardware Error Status", 70, 1, R, 0, false, 0, 255, 1.0, "");
/// Velocity I Gain(76).
pub const VELOCITY_I_GAIN: Item =
    item("Velocity I Gain", 76, 2, Rw, 1920, false, 0, 16383, 1.0, "");
/// Velocity P Gain(78).
pub const VELOCITY_P_GAIN: Item = item("Velocity P Gain", 78, 2, Rw, 100, false, 0, 16383, 1.0, "");
/// Position D Gain(80).
pub const POSITION_D_GAIN: Item = item("Position D Gain", 80, 2, Rw, 0, false, 0, 16383, 1.0, "");
/// Position I Gain(82).
pub const POSITION_I_GAIN: Item = item("Position I Gain", 82, 2, Rw, 0, false, 0, 16383, 1.0, "");
/// Position P Gain(84).
pub const POSITION_P_GAIN: Item = item("Position P Gain", 84, 2, Rw, 800, false, 0, 16383, 1.0, "");
/// Feedforward 2nd Gain(88).
pub const FEEDFORWARD_2ND_GAIN: Item = item(
    "Feedforward 2nd Gain",
    88,
    2,
    Rw,
    0,
    false,
    0,
    16383,
    1.0,
    "",
);
/// Feedforward 1st Gain(90).
pub const FEEDFORWARD_1ST_GAIN: Item = item(
    "Feedforward 1st Gain",
    90,
    2,
    Rw,
    0,
    false,
    0,
    16383,
    1.0,
    "",
);
/// Bus Watchdog(98): 0 off (a write of 0 also clears the error), 1-127 armed in 20 ms units,
/// -1 (reads as 0xFF) after it expired. Signed, so that a write of 0x80-0xFF is out of range.
pub const BUS_WATCHDOG: Item = item("Bus Watchdog", 98, 1, Rw, 0, true, 0, 127, 20.0, "ms");
/// Bus Watchdog(98) value after it expired (Bus Watchdog Error).
pub const BUS_WATCHDOG_ERROR: i64 = -1;
/// Bus Watchdog(98) time unit, ms.
pub const BUS_WATCHDOG_UNIT_MS: u64 = 20;
/// Goal PWM(100).
pub const GOAL_PWM: Item = item("Goal PWM", 100, 2, Rw, 885, true, -885, 885, 0.113, "%");
/// Goal Current(102).
pub const GOAL_CURRENT: Item = item(
    "Goal Current",
    102,
    2,
    Rw,
    0,
    true,
    -1193,
    1193,
    MA_PER_UNIT,
    "mA",
);
/// Goal Velocity(104).
pub const GOAL_VELOCITY: Item = item(
    "Goal Velocity",
    104,
    4,
    Rw,
    0,
    true,
    -1023,
    1023,
    RPM_PER_UNIT,
    "rpm",
);
/// Profile Acceleration(108).
pub const PROFILE_ACCELERATION: Item = item(
    "Profile Acceleration",
    108,
    4,
    Rw,
    0,
    false,
    0,
    32767,
    RPM2_PER_ACCEL_UNIT,
    "rev/min^2",
);
/// Profile Velocity(112).
pub const PROFILE_VELOCITY: Item = item(
    "Profile Velocity",
    112,
    4,
    Rw,
    0,
    false,
    0,
    32767,
    RPM_PER_UNIT,
    "rpm",
);
/// Goal Position(116).
pub const GOAL_POSITION: Item = item(
    "Goal Position",
    116,
    4,
    Rw,
    0,
    true,
    -EXTENDED_GOAL_LIMIT,
    EXTENDED_GOAL_LIMIT,
    DEG_PER_TICK,
    "deg",
);
/// Realtime Tick(120).
pub const REALTIME_TICK: Item = item("Realtime Tick", 120, 2, R, 0, false, 0, 32767, 1.0, "ms");
/// Moving(122).
pub const MOVING: Item = item("Moving", 122, 1, R, 0, false, 0, 1, 1.0, "");
/// Moving Status(123).
pub const MOVING_STATUS: Item = item("Moving Status", 123, 1, R, 0, false, 0, 255, 1.0, "");
/// Present PWM(124).
pub const PRESENT_PWM: Item = item("Present PWM", 124, 2, R, 0, true, -885, 885, 0.113, "%");
/// Present Current(126).
pub const PRESENT_CURRENT: Item = item(
    "Present Current",
    126,
    2,
    R,
    0,
    true,
    -32768,
    32767,
    MA_PER_UNIT,
    "mA",
);
/// Present Velocity(128).
pub const PRESENT_VELOCITY: Item = item(
    "Present Velocity",
    128,
    4,
    R,
    0,
    true,
    i32::MIN as i64,
    i32::MAX as i64,
    RPM_PER_UNIT,
    "rpm",
);
/// Present Position(132).
pub const PRESENT_POSITION: Item = item(
    "Present Position",
    132,
    4,
    R,
    0,
    true,
    i32::MIN as i64,
    i32::MAX as i64,
    DEG_PER_TICK,
    "deg",
);
/// Velocity Trajectory(136).
pub const VELOCITY_TRAJECTORY: Item = item(
    "Velocity Trajectory",
    136,
    4,
    R,
    0,
    true,
    i32::MIN as i64,
    i32::MAX as i64,
    RPM_PER_UNIT,
    "rpm",
);
/// Position Trajectory(140).
pub const POSITION_TRAJECTORY: Item = item(
    "Position Trajectory",
    140,
    4,
    R,
    0,
    true,
    i32::MIN as i64,
    i32::MAX as i64,
    DEG_PER_TICK,
    "deg",
);
/// Present Input Voltage(144).
pub const PRESENT_INPUT_VOLTAGE: Item = item(
    "Present Input Voltage",
    144,
    2,
    R,
    120,
    false,
    0,
    65535,
    0.1,
    "V",
);
/// Present Temperature(146).
pub const PRESENT_TEMPERATURE: Item = item(
    "Present Temperature",
    146,
    1,
    R,
    30,
    false,
    0,
    255,
    1.0,
    "degC",
);

/// Indirect Address 1..28 (168..223) and 29..56 (578..633), 2 bytes each, RW, RAM.
pub const INDIRECT_ADDRESS_RANGES: [(u16, u16); 2] = [(168, 224), (578, 634)];
/// Indirect Data 1..28 (224..251) and 29..56 (634..661), 1 byte each, RW, RAM.
pub const INDIRECT_DATA_RANGES: [(u16, u16); 2] = [(224, 252), (634, 662)];
/// Size of the table image (one past the last address).
pub const TABLE_LEN: usize = 662;

/// Every named item, ordered by address (the indirect ranges are listed separately).
pub const ITEMS: &[Item] = &[
    MODEL_NUMBER,
    MODEL_INFORMATION,
    FIRMWARE_VERSION,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    DRIVE_MODE,
    OPERATING_MODE,
    SECONDARY_ID,
    PROTOCOL_TYPE,
    HOMING_OFFSET,
    MOVING_THRESHOLD,
    TEMPERATURE_LIMIT,
    MAX_VOLTAGE_LIMIT,
    MIN_VOLTAGE_LIMIT,
    PWM_LIMIT,
    CURRENT_LIMIT,
    ACCELERATION_LIMIT,
    VELOCITY_LIMIT,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    SHUTDOWN,
    TORQUE_ENABLE,
    LED,
    STATUS_RETURN_LEVEL,
    REGISTERED_INSTRUCTION,
    HARDWARE_ERROR_STATUS,
    VELOCITY_I_GAIN,
    VELOCITY_P_GAIN,
    POSITION_D_GAIN,
    POSITION_I_GAIN,
    POSITION_P_GAIN,
    FEEDFORWARD_2ND_GAIN,
    FEEDFORWARD_1ST_GAIN,
    BUS_WATCHDOG,
    GOAL_PWM,
    GOAL_CURRENT,
    GOAL_VELOCITY,
    PROFILE_ACCELERATION,
    PROFILE_VELOCITY,
    GOAL_POSITION,
    REALTIME_TICK,
    MOVING,
    MOVING_STATUS,
    PRESENT_PWM,
    PRESENT_CURRENT,
    PRESENT_VELOCITY,
    PRESENT_POSITION,
    VELOCITY_TRAJECTORY,
    POSITION_TRAJECTORY,
    PRESENT_INPUT_VOLTAGE,
    PRESENT_TEMPERATURE,
];

/// The named item starting at or containing `addr`, if any.
#[must_use]
pub fn item_at(addr: u16) -> Option<&'static Item> {
    ITEMS.iter().find(|i| i.addr <= addr && addr < i.end())
}

/// Items (named) overlapping `[addr, addr + len)`.
pub fn items_in(addr: u16, len: u16) -> impl Iterator<Item = &'static Item> {
    let end = u32::from(addr) + u32::from(len);
    ITEMS
        .iter()
        .filter(move |i| u32::from(i.addr) < end && u32::from(i.end()) > u32::from(addr))
}

/// True if `addr` lies in an indirect address or data range.
#[must_use]
pub fn is_indirect(addr: u16) -> bool {
    INDIRECT_ADDRESS_RANGES
        .iter()
        .chain(INDIRECT_DATA_RANGES.iter())
        .any(|&(a, b)| (a..b).contains(&addr))
}

/// Hardware Error Status(70) bits.
pub mod hw_error {
    /// Input voltage out of range.
    pub const INPUT_VOLTAGE: u8 = 0x01;
    /// Overheating.
    pub const OVERHEATING: u8 = 0x04;
    /// Motor encoder malfunction.
    pub const MOTOR_ENCODER: u8 = 0x08;
    /// Electrical shock.
    pub const ELECTRICAL_SHOCK: u8 = 0x10;
    /// Overload (persistent load above the maximum).
    pub const OVERLOAD: u8 = 0x20;

    /// Names of the bits set in `bits`.
    #[must_use]
    pub fn names(bits: u8) -> Vec<&'static str> {
        [
            (INPUT_VOLTAGE, "input voltage"),
            (OVERHEATING, "overheating"),
            (MOTOR_ENCODER, "motor encoder"),
            (ELECTRICAL_SHOCK, "electrical shock"),
            (OVERLOAD, "overload"),
        ]
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|&(_, n)| n)
        .collect()
    }
}

/// Moving Status(123) bits.
pub mod moving_status {
    /// Arrived at the goal (within the in-position window).
    pub const IN_POSITION: u8 = 0x01;
    /// A profile is being executed.
    pub const PROFILE_ONGOING: u8 = 0x02;
    /// Following error.
    pub const FOLLOWING_ERROR: u8 = 0x08;
    /// Bits 4-5: profile type (11 trapezoidal, 10 triangular, 01 rectangular, 00 step).
    pub const PROFILE_TYPE_SHIFT: u8 = 4;
}

/// Operating Mode(11) values.
pub mod operating_mode {
    /// Current control.
    pub const CURRENT: u8 = 0;
    /// Velocity control.
    pub const VELOCITY: u8 = 1;
    /// Position control (one turn, position limits apply).
    pub const POSITION: u8 = 3;
    /// Extended position (multi-turn, ±256 rev, position limits ignored).
    pub const EXTENDED_POSITION: u8 = 4;
    /// Current-based position.
    pub const CURRENT_BASED_POSITION: u8 = 5;
    /// PWM.
    pub const PWM: u8 = 16;

    /// True for the values the XM430 accepts.
    #[must_use]
    pub fn is_valid(m: u8) -> bool {
        matches!(
            m,
            CURRENT | VELOCITY | POSITION | EXTENDED_POSITION | CURRENT_BASED_POSITION | PWM
        )
    }
}

/// Drive Mode(10) bits.
pub mod drive_mode {
    /// Reverse direction.
    pub const REVERSE: u8 = 0x01;
    /// Time-based profile (Profile Velocity/Acceleration in ms).
    pub const TIME_BASED_PROFILE: u8 = 0x04;
    /// Torque on by goal update.
    pub const TORQUE_ON_BY_GOAL_UPDATE: u8 = 0x08;
}

/// The bus speeds Baud Rate(8) can select, bits per second, in the order of its codes 0-7.
pub const BAUD_RATES: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// Bits per second → Baud Rate(8) value, `None` for a speed the XM430 cannot be set to.
#[must_use]
pub fn baud_code(baud: u32) -> Option<u8> {
    BAUD_RATES
        .iter()
        .position(|&b| b == baud)
        .and_then(|i| u8::try_from(i).ok())
}

/// Baud Rate(8) value → bits per second.
#[must_use]
pub fn baud_from_code(code: u8) -> Option<u32> {
    BAUD_RATES.get(usize::from(code)).copied()
}

/// XM430 variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    /// XM430-W350 (model number 1020).
    W350,
    /// XM430-W210 (model number 1030).
    W210,
}

impl Model {
    /// Model Number(0).
    #[must_use]
    pub fn model_number(self) -> u16 {
        match self {
            Self::W350 => 1020,
            Self::W210 => 1030,
        }
    }

    /// The model with this model number.
    #[must_use]
    pub fn from_model_number(n: u16) -> Option<Self> {
        match n {
            1020 => Some(Self::W350),
            1030 => Some(Self::W210),
            _ => None,
        }
    }

    /// No-load speed at 12 V in rpm (e-Manual specifications).
    #[must_use]
    pub fn no_load_rpm(self) -> f64 {
        match self {
            Self::W350 => 46.0,
            Self::W210 => 77.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_are_ordered_and_do_not_overlap() {
        for w in ITEMS.windows(2) {
            assert!(
                w[0].end() <= w[1].addr,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        for i in ITEMS {
            assert!(matches!(i.size, 1 | 2 | 4), "{}", i.name);
            assert!(
                i.min <= i.default && i.default <= i.max || i.access == Access::R,
                "{}",
                i.name
            );
            assert!(usize::from(i.end()) <= TABLE_LEN);
            assert_eq!(i.area == Area::Eeprom, i.addr < 64);
        }
    }

    #[test]
    fn lookup_and_codec() {
        assert_eq!(item_at(118).map(|i| i.name), Some("Goal Position"));
        assert_eq!(item_at(64).map(|i| i.addr), Some(64));
        assert!(item_at(66).is_none());
        let names: Vec<_> = items_in(126, 10).map(|i| i.name).collect();
        assert_eq!(
            names,
            ["Present Current", "Present Velocity", "Present Position"]
        );
        let (b, n) = PRESENT_POSITION.encode(-5);
        assert_eq!(PRESENT_POSITION.decode(&b[..n]), Some(-5));
        let (b, n) = PRESENT_CURRENT.encode(-300);
        assert_eq!(n, 2);
        assert_eq!(PRESENT_CURRENT.decode(&b[..n]), Some(-300));
        assert!((PRESENT_CURRENT.to_physical(100) - 269.0).abs() < 1e-9);
        assert!((RETURN_DELAY_TIME.to_physical(250) - 500.0).abs() < 1e-9);
        assert_eq!(baud_from_code(1), Some(57_600));
        assert_eq!(baud_from_code(8), None);
        for (code, &baud) in (0u8..).zip(BAUD_RATES.iter()) {
            assert_eq!(baud_code(baud), Some(code));
            assert_eq!(baud_from_code(code), Some(baud));
        }
        assert_eq!(baud_code(250_000), None);
        assert_eq!(Model::from_model_number(1030), Some(Model::W210));
        assert_eq!(hw_error::names(0x21), ["input voltage", "overload"]);
    }
}
