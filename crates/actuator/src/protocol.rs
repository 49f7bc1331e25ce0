//! Sans-IO Dynamixel Protocol 2.0 codec, both directions.
//!
//! Packet layout (all multi-byte fields little-endian):
//!
//! ```text
//! Instruction: FF FF FD 00 | ID | LEN_L LEN_H | INST | P1..Pn       | CRC_L CRC_H
//! Status:      FF FF FD 00 | ID | LEN_L LEN_H | 0x55 | ERR | P1..Pn | CRC_L CRC_H
//! ```
//!
//! `LEN` counts the bytes after the length field (instruction, parameters, CRC) *after* byte
//! stuffing. Stuffing inserts an extra `FD` after every `FF FF FD` inside the instruction and
//! parameter bytes; the CRC (CRC-16/BUYPASS, poly 0x8005, init 0, not reflected) covers the
//! stuffed bytes from the first header byte to the last parameter.
//!
//! Encoding appends to a caller-owned `Vec<u8>` (no allocation once it has capacity). Decoding is
//! done by [`PacketFinder`], a streaming finder that skips noise, checks length and CRC, unstuffs,
//! and resynchronises after a bad packet by skipping just past the false header.

use crc::{CRC_16_UMTS, Crc, Table};

/// The four header bytes (`FF FF FD` plus the reserved `00`).
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Broadcast ID: every device executes, only Ping (and Sync/Bulk Read) get replies.
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest ID a device may have.
pub const MAX_DEVICE_ID: u8 = 252;
/// Largest packet (header to CRC) the finder accepts; the ROBOTIS SDK uses the same bound.
pub const MAX_PACKET_LEN: usize = 1024;
/// Bytes before the instruction byte: header (4), id (1), length (2).
pub const PREFIX_LEN: usize = 7;

/// CRC-16/BUYPASS, which the `crc` catalogue names CRC-16/UMTS (same parameters).
const CRC16: Crc<u16, Table<16>> = Crc::<u16, Table<16>>::new(&CRC_16_UMTS);

/// CRC-16/BUYPASS of `bytes`, the Dynamixel Protocol 2.0 checksum.
#[must_use]
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// Instruction codes (Protocol 2.0).
pub mod inst {
    /// Ping.
    pub const PING: u8 = 0x01;
    /// Read.
    pub const READ: u8 = 0x02;
    /// Write.
    pub const WRITE: u8 = 0x03;
    /// Reg Write (executed later by Action).
    pub const REG_WRITE: u8 = 0x04;
    /// Action.
    pub const ACTION: u8 = 0x05;
    /// Factory Reset.
    pub const FACTORY_RESET: u8 = 0x06;
    /// Reboot.
    pub const REBOOT: u8 = 0x08;
    /// Clear (multi-turn revolution counter).
    pub const CLEAR: u8 = 0x10;
    /// Status packet (reply).
    pub const STATUS: u8 = 0x55;
    /// Sync Read.
    pub const SYNC_READ: u8 = 0x82;
    /// Sync Write.
    pub const SYNC_WRITE: u8 = 0x83;
    /// Bulk Read.
    pub const BULK_READ: u8 = 0x92;
    /// Bulk Write.
    pub const BULK_WRITE: u8 = 0x93;
}

/// The magic parameter bytes of the Clear instruction that reset the multi-turn count.
pub const CLEAR_MULTI_TURN: [u8; 5] = [0x01, 0x44, 0x58, 0x4C, 0x22];

/// Errors of the codec itself (framing, encoding limits, malformed parameters).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// The CRC at the end of a packet does not match the bytes before it.
    #[error("CRC mismatch: packet says {expected:#06x}, bytes give {computed:#06x}")]
    CrcMismatch {
        /// CRC carried by the packet.
        expected: u16,
        /// CRC computed over the received bytes.
        computed: u16,
    },
    /// The length field is below the minimum for the packet kind.
    #[error("length field {len} is below the minimum {min}")]
    LengthTooShort {
        /// Length field value.
        len: usize,
        /// Minimum for this packet kind.
        min: usize,
    },
    /// The packet would exceed [`MAX_PACKET_LEN`].
    #[error("packet of {len} bytes exceeds the maximum {max}")]
    FrameTooLong {
        /// Total packet length in bytes.
        len: usize,
        /// Maximum accepted.
        max: usize,
    },
    /// An ID that cannot appear on the bus (0xFD, 0xFF, or above 252 where a device ID is needed).
    #[error("invalid id {id:#04x}")]
    InvalidId {
        /// The offending id.
        id: u8,
    },
    /// A status packet was expected but another instruction code came.
    #[error("expected a status packet (0x55), got instruction {instruction:#04x}")]
    NotStatus {
        /// Instruction byte received.
        instruction: u8,
    },
    /// The parameters do not have the length the instruction needs.
    #[error(
        "instruction {instruction:#04x}: {len} parameter bytes do not fit (expected {expected})"
    )]
    BadParamLength {
        /// Instruction code.
        instruction: u8,
        /// Parameter bytes received.
        len: usize,
        /// What was expected, in words.
        expected: &'static str,
    },
    /// An instruction code this codec does not know.
    #[error("unknown instruction {instruction:#04x}")]
    UnknownInstruction {
        /// Instruction code.
        instruction: u8,
    },
    /// A status packet without its error byte.
    #[error("status packet without an error byte")]
    MissingErrorByte,
}

/// Factory Reset option byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FactoryReset {
    /// 0xFF: reset everything.
    All,
    /// 0x01: keep the ID.
    ExceptId,
    /// 0x02: keep the ID and the baud rate.
    ExceptIdAndBaud,
}

impl FactoryReset {
    /// Parameter byte on the wire.
    #[must_use]
    pub fn byte(self) -> u8 {
        match self {
            Self::All => 0xFF,
            Self::ExceptId => 0x01,
            Self::ExceptIdAndBaud => 0x02,
        }
    }

    /// Parse the parameter byte.
    #[must_use]
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            0xFF => Some(Self::All),
            0x01 => Some(Self::ExceptId),
            0x02 => Some(Self::ExceptIdAndBaud),
            _ => None,
        }
    }
}

/// One entry of a Bulk Read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BulkReadEntry {
    /// Device id.
    pub id: u8,
    /// Start address.
    pub addr: u16,
    /// Byte count.
    pub len: u16,
}

/// One entry of a Bulk Write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BulkWriteEntry<'a> {
    /// Device id.
    pub id: u8,
    /// Start address.
    pub addr: u16,
    /// Data to write.
    pub data: &'a [u8],
}

/// An instruction to encode (borrowed parameters, no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Instruction<'a> {
    /// Ping.
    Ping,
    /// Read `len` bytes from `addr`.
    Read {
        /// Start address.
        addr: u16,
        /// Byte count.
        len: u16,
    },
    /// Write `data` at `addr`.
    Write {
        /// Start address.
        addr: u16,
        /// Data.
        data: &'a [u8],
    },
    /// Register a write to be executed by Action.
    RegWrite {
        /// Start address.
        addr: u16,
        /// Data.
        data: &'a [u8],
    },
    /// Execute registered writes.
    Action,
    /// Factory reset.
    FactoryReset(FactoryReset),
    /// Reboot.
    Reboot,
    /// Clear the multi-turn revolution counter.
    ClearMultiTurn,
    /// Sync Read of `len` bytes at `addr` from each of `ids` (send to [`BROADCAST_ID`]).
    SyncRead {
        /// Start address.
        addr: u16,
        /// Byte count.
        len: u16,
        /// Devices, replying in this order.
        ids: &'a [u8],
    },
    /// Sync Write: `data` is `(id, bytes)` with every `bytes.len() == len`.
    SyncWrite {
        /// Start address.
        addr: u16,
        /// Byte count per device.
        len: u16,
        /// Per-device data.
        data: &'a [(u8, &'a [u8])],
    },
    /// Bulk Read.
    BulkRead(&'a [BulkReadEntry]),
    /// Bulk Write.
    BulkWrite(&'a [BulkWriteEntry<'a>]),
}

impl Instruction<'_> {
    /// Instruction code.
    #[must_use]
    pub fn code(&self) -> u8 {
        match self {
            Self::Ping => inst::PING,
            Self::Read { .. } => inst::READ,
            Self::Write { .. } => inst::WRITE,
            Self::RegWrite { .. } => inst::REG_WRITE,
            Self::Action => inst::ACTION,
            Self::FactoryReset(_) => inst::FACTORY_RESET,
            Self::Reboot => inst::REBOOT,
            Self::ClearMultiTurn => inst::CLEAR,
            Self::SyncRead { .. } => inst::SYNC_READ,
            Self::SyncWrite { .. } => inst::SYNC_WRITE,
            Self::BulkRead(_) => inst::BULK_READ,
            Self::BulkWrite(_) => inst::BULK_WRITE,
        }
    }

    /// Append the (unstuffed) parameter bytes to `out`.
    ///
    /// # Errors
    /// As [`encode_instruction`].
    pub fn params(&self, out: &mut Vec<u8>) -> Result<(), ProtocolError> {
        match *self {
            Self::Ping | Self::Action | Self::Reboot => {}
            Self::Read { addr, len } => {
                out.extend_from_slice(&addr.to_le_bytes());
                out.extend_from_slice(&len.to_le_bytes());
            }
            Self::Write { addr, data } | Self::RegWrite { addr, data } => {
                out.extend_from_slice(&addr.to_le_bytes());
                out.extend_from_slice(data);
            }
            Self::FactoryReset(option) => out.push(option.byte()),
            Self::ClearMultiTurn => out.extend_from_slice(&CLEAR_MULTI_TURN),
            Self::SyncRead { addr, len, ids } => {
                out.extend_from_slice(&addr.to_le_bytes());
                out.extend_from_slice(&len.to_le_bytes());
                for &id in ids {
                    check_device_id(id)?;
                    out.push(id);
                }
            }
            Self::SyncWrite { addr, len, data } => {
                out.extend_from_slice(&addr.to_le_bytes());
                out.extend_from_slice(&len.to_le_bytes());
                for &(id, bytes) in data {
                    check_device_id(id)?;
                    if bytes.len() != usize::from(len) {
                        return Err(ProtocolError::BadParamLength {
                            instruction: inst::SYNC_WRITE,
                            len: bytes.len(),
                            expected: "the common data length for every id",
                        });
                    }
                    out.push(id);
                    out.extend_from_slice(bytes);
                }
            }
            Self::BulkRead(entries) => {
                for e in entries {
                    check_device_id(e.id)?;
                    out.push(e.id);
                    out.extend_from_slice(&e.addr.to_le_bytes());
                    out.extend_from_slice(&e.len.to_le_bytes());
                }
            }
            Self::BulkWrite(entries) => {
                for e in entries {
                    check_device_id(e.id)?;
                    let len =
                        u16::try_from(e.data.len()).map_err(|_| ProtocolError::FrameTooLong {
                            len: e.data.len(),
                            max: MAX_PACKET_LEN,
                        })?;
                    out.push(e.id);
                    out.extend_from_slice(&e.addr.to_le_bytes());
                    out.extend_from_slice(&len.to_le_bytes());
                    out.extend_from_slice(e.data);
                }
            }
        }
        Ok(())
    }
}

fn check_device_id(id: u8) -> Result<(), ProtocolError> {
    if id > MAX_DEVICE_ID {
        Err(ProtocolError::InvalidId { id })
    } else {
        Ok(())
    }
}

fn check_bus_id(id: u8) -> Result<(), ProtocolError> {
    if id > MAX_DEVICE_ID && id != BROADCAST_ID {
        Err(ProtocolError::InvalidId { id })
    } else {
        Ok(())
    }
}

/// Append a complete packet: header, id, length, then `body` stuffed, then the CRC.
/// `body` is the instruction byte followed by the parameters (for a status packet:
/// `0x55`, error byte, parameters). Returns the number of bytes appended.
fn frame(id: u8, head: &[u8], params: &[u8], out: &mut Vec<u8>) -> Result<usize, ProtocolError> {
    let start = out.len();
    out.reserve(PREFIX_LEN + head.len() + params.len() + 2);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    let body_start = out.len();
    out.extend_from_slice(head);
    out.extend_from_slice(params);
    if out[body_start..].windows(3).any(|w| w == STUFF_TRIGGER) {
        // Rare: stuff. After every `FF FF FD` insert an extra `FD`.
        let raw: Vec<u8> = out.drain(body_start..).collect();
        let mut run = 0u8; // how much of `FF FF FD` the output currently ends with
        for b in raw {
            out.push(b);
            run = match (run, b) {
                (0 | 1, 0xFF) => run + 1,
                (2, 0xFF) => 2,
                (2, 0xFD) => {
                    out.push(0xFD);
                    0
                }
                _ => 0,
            };
        }
    }
    let len = out.len() - body_start + 2;
    let total = out.len() - start + 2;
    if total > MAX_PACKET_LEN {
        out.truncate(start);
        return Err(ProtocolError::FrameTooLong {
            len: total,
            max: MAX_PACKET_LEN,
        });
    }
    // `total` ≤ MAX_PACKET_LEN, so the length fits in u16.
    let len16 = u16::try_from(len).map_err(|_| ProtocolError::FrameTooLong {
        len: total,
        max: MAX_PACKET_LEN,
    })?;
    let [lo, hi] = len16.to_le_bytes();
    out[start + 5] = lo;
    out[start + 6] = hi;
    let crc = crc16(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Append an instruction packet for device `id` to `out`; returns the bytes appended.
///
/// # Errors
/// [`ProtocolError::InvalidId`] for ids that cannot appear on the bus,
/// [`ProtocolError::BadParamLength`] for inconsistent Sync Write data,
/// [`ProtocolError::FrameTooLong`] above [`MAX_PACKET_LEN`].
pub fn encode_instruction(
    id: u8,
    instruction: &Instruction<'_>,
    out: &mut Vec<u8>,
) -> Result<usize, ProtocolError> {
    check_bus_id(id)?;
    // Fast path for the short, fixed instructions the driver sends in its loop.
    let mut small = [0u8; 4];
    let params: &[u8];
    let holder: Vec<u8>;
    match *instruction {
        Instruction::Read { addr, len } => {
            small[..2].copy_from_slice(&addr.to_le_bytes());
            small[2..].copy_from_slice(&len.to_le_bytes());
            params = &small;
        }
        Instruction::Ping | Instruction::Action | Instruction::Reboot => params = &[],
        _ => {
            let mut tmp = Vec::new();
            instruction.params(&mut tmp)?;
            holder = tmp;
            params = &holder;
        }
    }
    let code = instruction.code();
    frame(id, &[code], params, out)
}

/// Append an instruction packet from a raw instruction code and its unstuffed parameters.
///
/// # Errors
/// [`ProtocolError::InvalidId`] and [`ProtocolError::FrameTooLong`].
pub fn encode_raw(
    id: u8,
    instruction: u8,
    params: &[u8],
    out: &mut Vec<u8>,
) -> Result<usize, ProtocolError> {
    check_bus_id(id)?;
    frame(id, &[instruction], params, out)
}

/// Append a status packet from device `id` with error byte `error` and `params`.
///
/// # Errors
/// [`ProtocolError::InvalidId`] and [`ProtocolError::FrameTooLong`].
pub fn encode_status(
    id: u8,
    error: u8,
    params: &[u8],
    out: &mut Vec<u8>,
) -> Result<usize, ProtocolError> {
    check_device_id(id)?;
    frame(id, &[inst::STATUS, error], params, out)
}

/// The sequence after which a stuffing `FD` is inserted.
const STUFF_TRIGGER: [u8; 3] = [0xFF, 0xFF, 0xFD];

/// Length on the wire of a packet whose unstuffed body (instruction plus parameters, and for
/// a status packet the error byte) is `body_len` bytes, assuming no stuffing occurs.
#[must_use]
pub const fn packet_len(body_len: usize) -> usize {
    PREFIX_LEN + body_len + 2
}

/// Errors a device reports in the low 7 bits of the status error byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// 0x01 Result Fail: the device could not process the instruction.
    #[error("result fail (0x01)")]
    ResultFail,
    /// 0x02 Instruction Error: undefined instruction, or Action without Reg Write.
    #[error("instruction error (0x02)")]
    Instruction,
    /// 0x03 CRC Error: the device received a packet with a bad CRC.
    #[error("CRC error reported by the device (0x03)")]
    Crc,
    /// 0x04 Data Range Error: the value is outside the item's range.
    #[error("data range error (0x04)")]
    DataRange,
    /// 0x05 Data Length Error: e.g. 2 bytes written to a 4-byte item.
    #[error("data length error (0x05)")]
    DataLength,
    /// 0x06 Data Limit Error: the value exceeds a limit set elsewhere.
    #[error("data limit error (0x06)")]
    DataLimit,
    /// 0x07 Access Error: read-only item, or EEPROM written while torque is on.
    #[error("access error (0x07)")]
    Access,
    /// Any other error number.
    #[error("unknown device error {0:#04x}")]
    Unknown(u8),
}

impl DeviceError {
    /// Error number (bits 0-6).
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::ResultFail => 1,
            Self::Instruction => 2,
            Self::Crc => 3,
            Self::DataRange => 4,
            Self::DataLength => 5,
            Self::DataLimit => 6,
            Self::Access => 7,
            Self::Unknown(c) => c & 0x7F,
        }
    }

    /// Decode an error number (bits 0-6); 0 means no error.
    #[must_use]
    pub fn from_code(code: u8) -> Option<Self> {
        match code & 0x7F {
            0 => None,
            1 => Some(Self::ResultFail),
            2 => Some(Self::Instruction),
            3 => Some(Self::Crc),
            4 => Some(Self::DataRange),
            5 => Some(Self::DataLength),
            6 => Some(Self::DataLimit),
            7 => Some(Self::Access),
            c => Some(Self::Unknown(c)),
        }
    }
}

/// Alert bit of the status error byte: the device has a hardware error (see address 70).
pub const ALERT_BIT: u8 = 0x80;

/// A decoded status error byte: the alert bit kept apart from the error number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatusFlags {
    /// Bit 7: a hardware error is present.
    pub alert: bool,
    /// Bits 0-6.
    pub error: Option<DeviceError>,
}

impl StatusFlags {
    /// Decode the error byte.
    #[must_use]
    pub fn from_byte(b: u8) -> Self {
        Self {
            alert: b & ALERT_BIT != 0,
            error: DeviceError::from_code(b),
        }
    }

    /// Encode the error byte.
    #[must_use]
    pub fn to_byte(self) -> u8 {
        (if self.alert { ALERT_BIT } else { 0 }) | self.error.map_or(0, DeviceError::code)
    }
}

/// A packet found on the wire, CRC checked, parameters unstuffed; borrows the finder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<'a> {
    /// Device id (or broadcast).
    pub id: u8,
    /// Instruction byte (`0x55` for a status packet).
    pub instruction: u8,
    /// Unstuffed parameter bytes (for a status packet: the error byte, then the data).
    pub params: &'a [u8],
}

/// A decoded status packet, borrowing its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status<'a> {
    /// Device id.
    pub id: u8,
    /// Error byte, decoded.
    pub flags: StatusFlags,
    /// Data bytes.
    pub data: &'a [u8],
}

impl<'a> Packet<'a> {
    /// Interpret as a status packet.
    ///
    /// # Errors
    /// [`ProtocolError::NotStatus`] or [`ProtocolError::MissingErrorByte`].
    pub fn status(&self) -> Result<Status<'a>, ProtocolError> {
        if self.instruction != inst::STATUS {
            return Err(ProtocolError::NotStatus {
                instruction: self.instruction,
            });
        }
        let (&err, data) = self
            .params
            .split_first()
            .ok_or(ProtocolError::MissingErrorByte)?;
        Ok(Status {
            id: self.id,
            flags: StatusFlags::from_byte(err),
            data,
        })
    }

    /// Interpret as an instruction packet (the device side).
    ///
    /// # Errors
    /// [`ProtocolError::UnknownInstruction`] and [`ProtocolError::BadParamLength`].
    pub fn instruction(&self) -> Result<ParsedInstruction<'a>, ProtocolError> {
        ParsedInstruction::parse(self.instruction, self.params)
    }
}

/// An instruction as a device receives it (borrowed from the finder).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParsedInstruction<'a> {
    /// Ping.
    Ping,
    /// Read.
    Read {
        /// Start address.
        addr: u16,
        /// Byte count.
        len: u16,
    },
    /// Write.
    Write {
        /// Start address.
        addr: u16,
        /// Data.
        data: &'a [u8],
    },
    /// Reg Write.
    RegWrite {
        /// Start address.
        addr: u16,
        /// Data.
        data: &'a [u8],
    },
    /// Action.
    Action,
    /// Factory Reset with its option byte (`None` if the byte is not a known option).
    FactoryReset(Option<FactoryReset>),
    /// Reboot.
    Reboot,
    /// Clear with its raw parameters (multi-turn reset when equal to [`CLEAR_MULTI_TURN`]).
    Clear(&'a [u8]),
    /// Sync Read.
    SyncRead {
        /// Start address.
        addr: u16,
        /// Byte count.
        len: u16,
        /// Devices in reply order.
        ids: &'a [u8],
    },
    /// Sync Write: iterate with [`ParsedInstruction::sync_write_data`].
    SyncWrite {
        /// Start address.
        addr: u16,
        /// Byte count per device.
        len: u16,
        /// `(id, data[len])` repeated.
        raw: &'a [u8],
    },
    /// Bulk Read: `(id, addr u16, len u16)` repeated.
    BulkRead(&'a [u8]),
    /// Bulk Write: `(id, addr u16, len u16, data)` repeated.
    BulkWrite(&'a [u8]),
}

fn le16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

impl<'a> ParsedInstruction<'a> {
    /// Parse an instruction code and its unstuffed parameters.
    ///
    /// # Errors
    /// [`ProtocolError::UnknownInstruction`] and [`ProtocolError::BadParamLength`].
    pub fn parse(code: u8, p: &'a [u8]) -> Result<Self, ProtocolError> {
        let bad = |expected| ProtocolError::BadParamLength {
            instruction: code,
            len: p.len(),
            expected,
        };
        Ok(match code {
            inst::PING => Self::Ping,
            inst::READ => {
                if p.len() != 4 {
                    return Err(bad("4 (address, length)"));
                }
                Self::Read {
                    addr: le16(p, 0).ok_or(bad("4"))?,
                    len: le16(p, 2).ok_or(bad("4"))?,
                }
            }
            inst::WRITE | inst::REG_WRITE => {
                let addr = le16(p, 0).ok_or(bad("at least 3 (address, data)"))?;
                let data = p.get(2..).unwrap_or_default();
                if data.is_empty() {
                    return Err(bad("at least 3 (address, data)"));
                }
                if code == inst::WRITE {
                    Self::Write { addr, data }
                } else {
                    Self::RegWrite { addr, data }
                }
            }
            inst::ACTION => Self::Action,
            inst::FACTORY_RESET => {
                let &[b] = p else {
                    return Err(bad("1 (option)"));
                };
                Self::FactoryReset(FactoryReset::from_byte(b))
            }
            inst::REBOOT => Self::Reboot,
            inst::CLEAR => Self::Clear(p),
            inst::SYNC_READ => Self::SyncRead {
                addr: le16(p, 0).ok_or(bad("at least 4"))?,
                len: le16(p, 2).ok_or(bad("at least 4"))?,
                ids: p.get(4..).unwrap_or_default(),
            },
            inst::SYNC_WRITE => {
                let addr = le16(p, 0).ok_or(bad("at least 4"))?;
                let len = le16(p, 2).ok_or(bad("at least 4"))?;
                let raw = p.get(4..).unwrap_or_default();
                if !raw.len().is_multiple_of(usize::from(len) + 1) {
                    return Err(bad("a multiple of (1 + data length) after the header"));
                }
                Self::SyncWrite { addr, len, raw }
            }
            inst::BULK_READ => {
                if !p.len().is_multiple_of(5) {
                    return Err(bad("a multiple of 5"));
                }
                Self::BulkRead(p)
            }
            inst::BULK_WRITE => Self::BulkWrite(p),
            other => return Err(ProtocolError::UnknownInstruction { instruction: other }),
        })
    }

    /// For Sync Write: the data addressed to `id`, if any.
    #[must_use]
    pub fn sync_write_data(&self, id: u8) -> Option<&'a [u8]> {
        let Self::SyncWrite { len, raw, .. } = *self else {
            return None;
        };
        raw.chunks_exact(usize::from(len) + 1)
            .find(|c| c.first() == Some(&id))
            .and_then(|c| c.get(1..))
    }

    /// For Bulk Read: the `(addr, len)` requested from `id`, if any.
    #[must_use]
    pub fn bulk_read_entry(&self, id: u8) -> Option<(u16, u16)> {
        let Self::BulkRead(raw) = *self else {
            return None;
        };
        raw.chunks_exact(5)
            .find(|c| c.first() == Some(&id))
            .and_then(|c| Some((le16(c, 1)?, le16(c, 3)?)))
    }

    /// For Bulk Write: the `(addr, data)` addressed to `id`, if any (`None` also when the
    /// parameters are malformed).
    #[must_use]
    pub fn bulk_write_entry(&self, id: u8) -> Option<(u16, &'a [u8])> {
        let Self::BulkWrite(mut raw) = *self else {
            return None;
        };
        while !raw.is_empty() {
            let eid = *raw.first()?;
            let addr = le16(raw, 1)?;
            let len = usize::from(le16(raw, 3)?);
            let data = raw.get(5..5 + len)?;
            if eid == id {
                return Some((addr, data));
            }
            raw = raw.get(5 + len..)?;
        }
        None
    }
}

/// Counters the finder keeps about what it threw away.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FinderStats {
    /// Bytes skipped while looking for a header (noise).
    pub noise_bytes: u64,
    /// Packets rejected (bad CRC, bad length).
    pub bad_packets: u64,
    /// Good packets returned.
    pub packets: u64,
}

/// Streaming packet finder: push bytes as they arrive, pull packets out.
///
/// It searches for `FF FF FD 00`, waits for the length the packet announces, checks the CRC
/// and unstuffs. On a bad length or CRC it reports the error and resumes the search one byte
/// after the rejected header, so a truncated packet followed by a good one costs only the
/// truncated one.
#[derive(Debug, Default)]
pub struct PacketFinder {
    buf: Vec<u8>,
    start: usize,
    scratch: Vec<u8>,
    stats: FinderStats,
}

impl PacketFinder {
    /// An empty finder.
    #[must_use]
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(2 * MAX_PACKET_LEN),
            start: 0,
            scratch: Vec::with_capacity(MAX_PACKET_LEN),
            stats: FinderStats::default(),
        }
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && (self.start == self.buf.len() || self.start > MAX_PACKET_LEN) {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Drop everything buffered (e.g. after a timeout, before a new request).
    pub fn clear(&mut self) {
        self.stats.noise_bytes += (self.buf.len() - self.start) as u64;
        self.buf.clear();
        self.start = 0;
    }

    /// Bytes buffered and not yet consumed.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.buf.len() - self.start
    }

    /// What was skipped or rejected so far.
    #[must_use]
    pub fn stats(&self) -> FinderStats {
        self.stats
    }

    /// The next complete packet, an error for a rejected one, or `None` if more bytes are needed.
    pub fn next_packet(&mut self) -> Option<Result<Packet<'_>, ProtocolError>> {
        {
            let avail = &self.buf[self.start..];
            // Find the header.
            let pos = avail.windows(4).position(|w| w == HEADER);
            let Some(pos) = pos else {
                // Keep up to 3 trailing bytes that could begin a header.
                let keep = avail.len().min(3);
                let skip = avail.len() - keep;
                self.stats.noise_bytes += skip as u64;
                self.start += skip;
                return None;
            };
            if pos > 0 {
                self.stats.noise_bytes += pos as u64;
                self.start += pos;
            }
            let avail = &self.buf[self.start..];
            if avail.len() < PREFIX_LEN {
                return None;
            }
            let len = usize::from(u16::from_le_bytes([avail[5], avail[6]]));
            let total = PREFIX_LEN + len;
            if len < 3 {
                self.reject();
                return Some(Err(ProtocolError::LengthTooShort { len, min: 3 }));
            }
            if total > MAX_PACKET_LEN {
                self.reject();
                return Some(Err(ProtocolError::FrameTooLong {
                    len: total,
                    max: MAX_PACKET_LEN,
                }));
            }
            if avail.len() < total {
                return None;
            }
            let pkt = &avail[..total];
            let expected = u16::from_le_bytes([pkt[total - 2], pkt[total - 1]]);
            let computed = crc16(&pkt[..total - 2]);
            if expected != computed {
                self.reject();
                return Some(Err(ProtocolError::CrcMismatch { expected, computed }));
            }
            let id = pkt[4];
            let instruction = pkt[7];
            // Unstuff the parameters into the scratch buffer.
            self.scratch.clear();
            let body = &pkt[PREFIX_LEN..total - 2];
            let mut i = if body.windows(3).any(|w| w == STUFF_TRIGGER) {
                0
            } else {
                // Common case: nothing stuffed.
                self.scratch.extend_from_slice(body);
                body.len()
            };
            while i < body.len() {
                let b = body[i];
                self.scratch.push(b);
                if b == 0xFD && i >= 2 && body[i - 1] == 0xFF && body[i - 2] == 0xFF {
                    // `FF FF FD FD` → `FF FF FD`; skip the stuffed `FD`.
                    if body.get(i + 1) == Some(&0xFD) {
                        i += 1;
                    }
                }
                i += 1;
            }
            self.start += total;
            self.stats.packets += 1;
            let params = self.scratch.get(1..).unwrap_or_default();
            Some(Ok(Packet {
                id,
                instruction,
                params,
            }))
        }
    }

    fn reject(&mut self) {
        self.stats.bad_packets += 1;
        self.start += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect()
    }

    fn enc(id: u8, i: &Instruction<'_>) -> Vec<u8> {
        let mut v = Vec::new();
        encode_instruction(id, i, &mut v).unwrap();
        v
    }

    #[test]
    fn crc_is_buypass() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
    }

    #[test]
    fn reference_instruction_packets() {
        let cases: &[(Instruction<'_>, &str)] = &[
            (Instruction::Ping, "FF FF FD 00 01 03 00 01 19 4E"),
            (
                Instruction::Read { addr: 132, len: 4 },
                "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
            ),
            (
                Instruction::Write {
                    addr: 116,
                    data: &512u32.to_le_bytes(),
                },
                "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
            ),
            (
                Instruction::Write {
                    addr: 64,
                    data: &[1],
                },
                "FF FF FD 00 01 06 00 03 40 00 01 DB 66",
            ),
            (
                Instruction::Write {
                    addr: 11,
                    data: &[4],
                },
                "FF FF FD 00 01 06 00 03 0B 00 04 59 63",
            ),
            (
                Instruction::Read { addr: 126, len: 10 },
                "FF FF FD 00 01 07 00 02 7E 00 0A 00 36 F9",
            ),
            (Instruction::Reboot, "FF FF FD 00 01 03 00 08 2F 4E"),
            (
                Instruction::Write {
                    addr: 116,
                    data: &[0xFF, 0xFF, 0xFD, 0x00],
                },
                "FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7",
            ),
        ];
        for (i, want) in cases {
            assert_eq!(enc(1, i), hex(want), "{i:?}");
        }
        let sync = Instruction::SyncRead {
            addr: 132,
            len: 4,
            ids: &[1, 2],
        };
        assert_eq!(
            enc(BROADCAST_ID, &sync),
            hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
        );
    }

    #[test]
    fn reference_status_packets() {
        let cases: &[(u8, &[u8], &str)] = &[
            (
                0,
                &[0x06, 0x04, 0x26],
                "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D",
            ),
            (
                0,
                &[0xA6, 0, 0, 0],
                "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",
            ),
            (0, &[], "FF FF FD 00 01 04 00 55 00 A1 0C"),
        ];
        for (err, params, want) in cases {
            let mut v = Vec::new();
            encode_status(1, *err, params, &mut v).unwrap();
            assert_eq!(v, hex(want));
            // And back.
            let mut f = PacketFinder::new();
            f.push(&v);
            let p = f.next_packet().unwrap().unwrap();
            let s = p.status().unwrap();
            assert_eq!(s.id, 1);
            assert_eq!(s.flags, StatusFlags::default());
            assert_eq!(s.data, *params);
        }
    }

    #[test]
    fn ping_reply_model_number() {
        let mut f = PacketFinder::new();
        f.push(&hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"));
        let p = f.next_packet().unwrap().unwrap();
        let s = p.status().unwrap();
        assert_eq!(u16::from_le_bytes([s.data[0], s.data[1]]), 1030);
        assert_eq!(s.data[2], 38);
    }

    #[test]
    fn reference_instructions_parse_back() {
        let mut f = PacketFinder::new();
        f.push(&hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7"));
        let p = f.next_packet().unwrap().unwrap();
        assert_eq!(
            p.instruction().unwrap(),
            ParsedInstruction::Write {
                addr: 116,
                data: &[0xFF, 0xFF, 0xFD, 0x00]
            }
        );
        f.push(&hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
        let p = f.next_packet().unwrap().unwrap();
        assert_eq!(p.id, BROADCAST_ID);
        assert_eq!(
            p.instruction().unwrap(),
            ParsedInstruction::SyncRead {
                addr: 132,
                len: 4,
                ids: &[1, 2]
            }
        );
    }

    #[test]
    fn every_instruction_round_trips() {
        let d: &[u8] = &[1, 2, 3, 4];
        let bulk_r = [
            BulkReadEntry {
                id: 1,
                addr: 132,
                len: 4,
            },
            BulkReadEntry {
                id: 2,
                addr: 126,
                len: 10,
            },
        ];
        let bulk_w = [
            BulkWriteEntry {
                id: 1,
                addr: 116,
                data: d,
            },
            BulkWriteEntry {
                id: 3,
                addr: 64,
                data: &[1],
            },
        ];
        let sw: [(u8, &[u8]); 2] = [(1, d), (2, &[9, 9, 9, 9])];
        let all = [
            Instruction::Ping,
            Instruction::Read { addr: 1, len: 2 },
            Instruction::Write { addr: 116, data: d },
            Instruction::RegWrite { addr: 116, data: d },
            Instruction::Action,
            Instruction::FactoryReset(FactoryReset::ExceptId),
            Instruction::Reboot,
            Instruction::ClearMultiTurn,
            Instruction::SyncRead {
                addr: 132,
                len: 4,
                ids: &[1, 2, 3],
            },
            Instruction::SyncWrite {
                addr: 116,
                len: 4,
                data: &sw,
            },
            Instruction::BulkRead(&bulk_r),
            Instruction::BulkWrite(&bulk_w),
        ];
        for i in &all {
            let bytes = enc(1, i);
            let mut f = PacketFinder::new();
            f.push(&bytes);
            let p = f.next_packet().unwrap().unwrap();
            assert_eq!(p.instruction, i.code());
            let parsed = p.instruction().unwrap();
            match (i, parsed) {
                (
                    Instruction::Write { addr, data },
                    ParsedInstruction::Write { addr: a, data: b },
                )
                | (
                    Instruction::RegWrite { addr, data },
                    ParsedInstruction::RegWrite { addr: a, data: b },
                ) => {
                    assert_eq!((*addr, *data), (a, b));
                }
                (Instruction::SyncWrite { .. }, p @ ParsedInstruction::SyncWrite { .. }) => {
                    assert_eq!(p.sync_write_data(2), Some(&[9u8, 9, 9, 9][..]));
                    assert_eq!(p.sync_write_data(7), None);
                }
                (Instruction::BulkRead(_), p @ ParsedInstruction::BulkRead(_)) => {
                    assert_eq!(p.bulk_read_entry(2), Some((126, 10)));
                }
                (Instruction::BulkWrite(_), p @ ParsedInstruction::BulkWrite(_)) => {
                    assert_eq!(p.bulk_write_entry(3), Some((64, &[1u8][..])));
                    assert_eq!(p.bulk_write_entry(1), Some((116, d)));
                }
                (Instruction::ClearMultiTurn, ParsedInstruction::Clear(p)) => {
                    assert_eq!(p, CLEAR_MULTI_TURN);
                }
                (Instruction::FactoryReset(o), ParsedInstruction::FactoryReset(p)) => {
                    assert_eq!(Some(*o), p);
                }
                _ => {}
            }
        }
    }

    #[test]
    fn stuffing_round_trips_awkward_payloads() {
        let payloads: &[&[u8]] = &[
            &[0xFF, 0xFF, 0xFD],
            &[0xFF, 0xFF, 0xFD, 0xFD],
            &[0xFF, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD],
            &[0xFD, 0xFF, 0xFF, 0xFD, 0xFD, 0xFD],
        ];
        for data in payloads {
            let bytes = enc(1, &Instruction::Write { addr: 0xFFFF, data });
            let mut f = PacketFinder::new();
            f.push(&bytes);
            let p = f.next_packet().unwrap().unwrap();
            assert_eq!(
                p.instruction().unwrap(),
                ParsedInstruction::Write { addr: 0xFFFF, data },
                "{bytes:02X?}"
            );
        }
    }

    #[test]
    fn finder_skips_noise_and_resynchronises() {
        let good = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        let mut stream = vec![0x00, 0xFF, 0x13, 0xFF, 0xFF, 0xFD];
        // Truncated packet (announces 8 more bytes, delivers 4), then a good one.
        stream.extend_from_slice(&good[..10]);
        stream.extend_from_slice(&good);
        // A corrupted copy, then a good one.
        let mut bad = good.clone();
        bad[9] ^= 0x40;
        stream.extend_from_slice(&bad);
        stream.extend_from_slice(&good);
        let mut f = PacketFinder::new();
        let mut goods = 0;
        let mut errors = Vec::new();
        // Feed one byte at a time: the finder must not depend on read boundaries.
        for b in &stream {
            f.push(&[*b]);
            while let Some(r) = f.next_packet() {
                match r {
                    Ok(p) => {
                        assert_eq!(p.status().unwrap().data, &[0xA6, 0, 0, 0]);
                        goods += 1;
                    }
                    Err(e) => errors.push(e),
                }
            }
        }
        assert_eq!(goods, 2, "errors: {errors:?}");
        assert!(
            errors
                .iter()
                .all(|e| matches!(e, ProtocolError::CrcMismatch { .. }))
        );
        assert_eq!(errors.len(), 2);
        assert!(f.stats().noise_bytes > 0);
    }

    #[test]
    fn finder_rejects_bad_lengths() {
        let mut f = PacketFinder::new();
        f.push(&hex("FF FF FD 00 01 01 00 55 00"));
        assert!(matches!(
            f.next_packet(),
            Some(Err(ProtocolError::LengthTooShort { len: 1, min: 3 }))
        ));
        f.clear();
        f.push(&hex("FF FF FD 00 01 FF FF 55"));
        assert!(matches!(
            f.next_packet(),
            Some(Err(ProtocolError::FrameTooLong { .. }))
        ));
    }

    #[test]
    fn status_flags_keep_alert_apart() {
        let f = StatusFlags::from_byte(0x87);
        assert!(f.alert);
        assert_eq!(f.error, Some(DeviceError::Access));
        assert_eq!(f.to_byte(), 0x87);
        let f = StatusFlags::from_byte(0x80);
        assert!(f.alert);
        assert_eq!(f.error, None);
        for code in 1..=7 {
            assert_eq!(DeviceError::from_code(code).unwrap().code(), code);
        }
    }

    #[test]
    fn invalid_ids_and_params_are_refused() {
        let mut v = Vec::new();
        assert_eq!(
            encode_instruction(0xFD, &Instruction::Ping, &mut v),
            Err(ProtocolError::InvalidId { id: 0xFD })
        );
        let sw: [(u8, &[u8]); 1] = [(1, &[1, 2])];
        assert!(matches!(
            encode_instruction(
                BROADCAST_ID,
                &Instruction::SyncWrite {
                    addr: 116,
                    len: 4,
                    data: &sw
                },
                &mut v
            ),
            Err(ProtocolError::BadParamLength { .. })
        ));
        let big = vec![0u8; MAX_PACKET_LEN];
        assert!(matches!(
            encode_instruction(
                1,
                &Instruction::Write {
                    addr: 0,
                    data: &big
                },
                &mut v
            ),
            Err(ProtocolError::FrameTooLong { .. })
        ));
        assert!(v.is_empty());
        assert!(matches!(
            ParsedInstruction::parse(inst::READ, &[1, 2, 3]),
            Err(ProtocolError::BadParamLength { .. })
        ));
        assert!(matches!(
            ParsedInstruction::parse(0x77, &[]),
            Err(ProtocolError::UnknownInstruction { instruction: 0x77 })
        ));
    }

    #[test]
    fn packets_between_noise_are_all_recovered() {
        // Deterministic pseudo-random packets (with stuffing-prone data) separated by noise
        // that never contains a header.
        let mut x: u32 = 0x9E37_79B9;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for _ in 0..300 {
            let gap = (next() % 5) as usize;
            stream.resize(stream.len() + gap, 0x11);
            let len = (next() % 12) as usize;
            let data: Vec<u8> = (0..len)
                .map(|_| [0xFF, 0xFD, 0x00, 0x42][(next() % 4) as usize])
                .collect();
            encode_status(1, 0, &data, &mut stream).unwrap();
            sent.push(data);
        }
        let mut f = PacketFinder::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(7) {
            f.push(chunk);
            while let Some(r) = f.next_packet() {
                got.push(r.unwrap().status().unwrap().data.to_vec());
            }
        }
        assert_eq!(got, sent);
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        // A deterministic pseudo-random stream with many header fragments.
        let mut x: u32 = 0x1234_5678;
        let mut f = PacketFinder::new();
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let b = match x % 7 {
                0 | 1 => 0xFF,
                2 => 0xFD,
                3 => 0x00,
                _ => (x >> 8) as u8,
            };
            f.push(&[b]);
            while let Some(r) = f.next_packet() {
                if let Ok(p) = r {
                    let _ = p.status();
                    let _ = p.instruction();
                }
            }
        }
        assert!(f.pending() <= MAX_PACKET_LEN);
    }
}
