//! The OMSP checksum: CRC-16 with poly 0x8005, written as 4 hex characters before the NUL.
//!
//! The manual names only "CRC-16-ANSI (0x8005)" and is inconsistent about whether the
//! trailing `\r\n` is covered, and its example checksums match no variant tried. The variant
//! is therefore a setting ([`CrcMode`]), and by default a mismatch is counted and reported
//! but the frame is still delivered ([`MismatchPolicy::Deliver`]) until the variant has been
//! confirmed on a real interrogator.

use std::fmt;
use std::str::FromStr;

use crc_fast::{CrcAlgorithm, Digest};

/// CRC-16/ARC: reflected, init 0, xorout 0, check `0xBB3D`. The usual meaning of "CRC-16-ANSI".
const ARC: CrcAlgorithm = CrcAlgorithm::Crc16Arc;
/// CRC-16/BUYPASS (the catalogue's CRC-16/UMTS): unreflected, init 0, check `0xFEE8`.
const BUYPASS: CrcAlgorithm = CrcAlgorithm::Crc16Umts;

/// The 16-bit checksum of `parts` in order, by carry-less multiplication where the CPU has it.
fn crc16(algorithm: CrcAlgorithm, parts: &[&[u8]]) -> u16 {
    let mut digest = Digest::new(algorithm);
    for p in parts {
        digest.update(p);
    }
    // A CRC-16 digest holds 16 bits.
    (digest.finalize() & 0xFFFF) as u16
}

/// Which CRC variant is checked, and over which bytes. In a configuration file it is written by
/// its settings name ([`CrcMode::name`]), e.g. `"arc_with_crlf"`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum CrcMode {
    /// CRC-16/ARC over the JSON text including the `\r\n` that follows it (manual p.89). Default.
    #[default]
    ArcWithCrlf,
    /// CRC-16/ARC over the JSON text from `{` to `}` only (manual p.91 wording).
    ArcNoCrlf,
    /// CRC-16/BUYPASS over the JSON text including `\r\n`.
    BuypassWithCrlf,
    /// CRC-16/BUYPASS over the JSON text only.
    BuypassNoCrlf,
    /// No check: the 4 hex characters are parsed but not compared.
    Off,
}

impl CrcMode {
    /// Every mode, in the order of the settings names.
    pub const ALL: [CrcMode; 5] = [
        CrcMode::ArcWithCrlf,
        CrcMode::ArcNoCrlf,
        CrcMode::BuypassWithCrlf,
        CrcMode::BuypassNoCrlf,
        CrcMode::Off,
    ];

    /// The settings name (`arc_with_crlf`, ...).
    pub fn name(self) -> &'static str {
        match self {
            CrcMode::ArcWithCrlf => "arc_with_crlf",
            CrcMode::ArcNoCrlf => "arc_no_crlf",
            CrcMode::BuypassWithCrlf => "buypass_with_crlf",
            CrcMode::BuypassNoCrlf => "buypass_no_crlf",
            CrcMode::Off => "off",
        }
    }

    /// Computes the checksum of a message under this mode. `json` is the text from `{` to `}`
    /// without the `\r\n`; with a `*_with_crlf` mode the `\r\n` is appended to the digest.
    /// Returns `None` for [`CrcMode::Off`].
    pub fn compute(self, json: &[u8]) -> Option<u16> {
        let (crc, crlf) = match self {
            CrcMode::ArcWithCrlf => (ARC, true),
            CrcMode::ArcNoCrlf => (ARC, false),
            CrcMode::BuypassWithCrlf => (BUYPASS, true),
            CrcMode::BuypassNoCrlf => (BUYPASS, false),
            CrcMode::Off => return None,
        };
        Some(if crlf {
            crc16(crc, &[json, b"\r\n"])
        } else {
            crc16(crc, &[json])
        })
    }
}

impl fmt::Display for CrcMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A CRC mode name that is not one of the five known ones.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown CRC mode {0:?} (expected arc_with_crlf, arc_no_crlf, buypass_with_crlf, buypass_no_crlf or off)"
)]
pub struct UnknownCrcMode(pub String);

impl FromStr for CrcMode {
    type Err = UnknownCrcMode;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CrcMode::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownCrcMode(s.to_owned()))
    }
}

/// What the decoder does with a frame whose checksum does not match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum MismatchPolicy {
    /// Report the mismatch (a [`crate::Defect::ChecksumMismatch`] event and a counter) and
    /// still deliver the frame if its JSON parses. Default, because the CRC variant the
    /// interrogator uses has not been confirmed on hardware.
    #[default]
    Deliver,
    /// Report the mismatch and drop the frame.
    Drop,
}

/// Parses the 4 ASCII hex characters of the checksum field (either case).
pub(crate) fn parse_hex4(field: &[u8]) -> Option<u16> {
    let [a, b, c, d] = field else { return None };
    let mut v: u16 = 0;
    for &ch in [a, b, c, d] {
        let n = match ch {
            b'0'..=b'9' => ch - b'0',
            b'a'..=b'f' => ch - b'a' + 10,
            b'A'..=b'F' => ch - b'A' + 10,
            _ => return None,
        };
        v = (v << 4) | u16::from(n);
    }
    Some(v)
}

/// Writes `value` as 4 uppercase hex characters (`%04X`, as in the manual's examples).
pub(crate) fn push_hex4(out: &mut Vec<u8>, value: u16) {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    for shift in [12u16, 8, 4, 0] {
        out.push(HEX[usize::from((value >> shift) & 0xF)]);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The self-consistent vector of protocols.md 1.9: 352 bytes of JSON, plus `\r\n`.
    pub const VECTOR: &str = r#"{"message type": "measurement", "message version": 2, "product": "ODiSI 6000", "system serial number": "SIM0001", "sequence number": 0, "year": 2024, "month": 1, "day": 2, "hours": 3, "minutes": 4, "seconds": 5, "milliseconds": 6, "time zone": "UTC-0", "channel": 1, "number of gages": 3, "data": [12.5, -3.25, null], "quality factor": [0.9, 0.8, 0.0]}"#;

    #[test]
    fn check_values_of_the_catalogue() {
        assert_eq!(crc16(ARC, &[b"123456789"]), 0xBB3D);
        assert_eq!(crc16(BUYPASS, &[b"123456789"]), 0xFEE8);
    }

    /// The SIMD CRC against the catalogue's table implementation, at every length around the
    /// SIMD block sizes and split anywhere.
    #[test]
    fn fast_crc_equals_the_table_crc() {
        use crc::{CRC_16_ARC, CRC_16_UMTS, Crc};
        let table = [Crc::<u16>::new(&CRC_16_ARC), Crc::<u16>::new(&CRC_16_UMTS)];
        let data: Vec<u8> = (0..3000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for (alg, reference) in [ARC, BUYPASS].into_iter().zip(&table) {
            for n in (0..300).chain([511, 512, 513, 1023, 1024, 1025, 2999, 3000]) {
                let d = &data[..n];
                assert_eq!(crc16(alg, &[d]), reference.checksum(d), "{alg:?} len {n}");
                let (a, b) = d.split_at(n / 3);
                assert_eq!(
                    crc16(alg, &[a, b]),
                    reference.checksum(d),
                    "{alg:?} split {n}"
                );
            }
        }
    }

    #[test]
    fn test_vector_of_protocols_notes() {
        assert_eq!(VECTOR.len(), 352);
        assert_eq!(
            CrcMode::ArcWithCrlf.compute(VECTOR.as_bytes()),
            Some(0xB8C8)
        );
        assert_eq!(
            CrcMode::BuypassWithCrlf.compute(VECTOR.as_bytes()),
            Some(0xBCAA)
        );
        assert_eq!(CrcMode::Off.compute(VECTOR.as_bytes()), None);
        // Without the CRLF the value differs (so the mode matters).
        assert_ne!(CrcMode::ArcNoCrlf.compute(VECTOR.as_bytes()), Some(0xB8C8));
        assert_eq!(
            CrcMode::ArcNoCrlf.compute(VECTOR.as_bytes()),
            Some(crc16(ARC, &[VECTOR.as_bytes()]))
        );
    }

    #[test]
    fn names_round_trip_and_unknown_is_an_error() {
        for m in CrcMode::ALL {
            assert_eq!(m.name().parse::<CrcMode>(), Ok(m));
        }
        let err = "crc16".parse::<CrcMode>().unwrap_err();
        assert!(err.to_string().contains("\"crc16\""));
    }

    #[test]
    fn hex_field() {
        assert_eq!(parse_hex4(b"B8C8"), Some(0xB8C8));
        assert_eq!(parse_hex4(b"b8c8"), Some(0xB8C8));
        assert_eq!(parse_hex4(b"B8C"), None);
        assert_eq!(parse_hex4(b"B8CG"), None);
        let mut v = Vec::new();
        push_hex4(&mut v, 0x0A1F);
        assert_eq!(v, b"0A1F");
    }
}
