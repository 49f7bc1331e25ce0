//! A small CDR (XCDR1, little endian, "plain CDR" as ROS 2 uses it) writer and reader.
//!
//! Rules implemented, as read by `rosidl` and by `mcap-ros2-support`:
//! - a 4-byte encapsulation header `00 01 00 00` (CDR_LE, no options);
//! - primitives little endian, each aligned to its own size (1, 2, 4 or 8 bytes), alignment
//!   counted from just after the encapsulation header;
//! - `bool` is one byte, 0 or 1;
//! - a string is a `u32` length that counts the trailing NUL, then the bytes, then the NUL;
//! - an unbounded sequence is a `u32` element count, then the elements (each aligned);
//! - a fixed-size array is the elements alone, no count.
//!
//! Hand-written rather than serde-based: the messages are few and flat, this keeps decoding of
//! a 263-gauge strain frame to a bulk copy, and the byte layout is visible in one place.

use crate::error::CdrError;

/// Encapsulation header for little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
const HEADER_LEN: usize = 4;

/// Largest element count accepted for a sequence or string (guards allocation on corrupt input).
pub const MAX_SEQUENCE_LEN: usize = 16 * 1024 * 1024;

/// Serialises one message into a reusable byte buffer.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding only the encapsulation header.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// A writer with room for `capacity` bytes of payload.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + HEADER_LEN);
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf }
    }

    /// Forget the payload written so far (keeps the allocation).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_LE_HEADER);
    }

    /// The encoded message: header and payload.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Take the encoded message.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER_LEN;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    fn len_u32(&mut self, len: usize) {
        // Lengths beyond u32 cannot be represented in CDR; messages here are far smaller, and a
        // saturated length makes the reader fail loudly instead of misreading silently.
        self.u32(u32::try_from(len).unwrap_or(u32::MAX));
    }

    /// A string: length including the NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.len_u32(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// `float32[]`.
    pub fn f32_seq(&mut self, v: &[f32]) {
        self.len_u32(v.len());
        self.buf.reserve(v.len() * 4);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// `uint8[]`.
    pub fn u8_seq(&mut self, v: &[u8]) {
        self.len_u32(v.len());
        self.buf.extend_from_slice(v);
    }

    /// `float64[N]` (fixed size: no count).
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }

    /// Element count of a sequence of structures; the caller then encodes each element.
    pub fn seq_len(&mut self, len: usize) {
        self.len_u32(len);
    }
}

/// Reads one message, checking bounds on every field.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    /// Payload after the encapsulation header.
    data: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Check the encapsulation header and position the reader after it.
    pub fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let Some((header, data)) = bytes.split_first_chunk::<4>() else {
            return Err(CdrError::TooShort { len: bytes.len() });
        };
        // Byte 1 is the representation identifier: 0x01 = CDR_LE. Byte 0 is 0 for plain CDR.
        if header[0] != 0 || header[1] != 0x01 {
            return Err(CdrError::UnsupportedEncapsulation { header: *header });
        }
        Ok(Self { data, pos: 0 })
    }

    /// Bytes of payload not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    fn align(&mut self, n: usize) {
        let pad = (n - self.pos % n) % n;
        self.pos += pad;
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).ok_or(CdrError::UnexpectedEnd {
            field,
            offset: self.pos,
            needed: n,
            len: self.data.len(),
        })?;
        match self.data.get(self.pos..end) {
            Some(s) => {
                self.pos = end;
                Ok(s)
            }
            None => Err(CdrError::UnexpectedEnd {
                field,
                offset: self.pos,
                needed: n,
                len: self.data.len(),
            }),
        }
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let s = self.take(N, field)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        Ok(out)
    }

    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.array::<1>(field)?[0])
    }

    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::InvalidBool { field, value }),
        }
    }

    pub fn u16(&mut self, field: &'static str) -> Result<u16, CdrError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }

    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array(field)?))
    }

    pub fn u64(&mut self, field: &'static str) -> Result<u64, CdrError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    pub fn f32(&mut self, field: &'static str) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.array(field)?))
    }

    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array(field)?))
    }

    /// Element count of a sequence (or length of a string), bounded by [`MAX_SEQUENCE_LEN`] and
    /// by the bytes left (`min_elem_size` bytes per element at least).
    pub fn seq_len(
        &mut self,
        field: &'static str,
        min_elem_size: usize,
    ) -> Result<usize, CdrError> {
        let len = self.u32(field)? as usize;
        if len > MAX_SEQUENCE_LEN || len.saturating_mul(min_elem_size) > self.remaining() {
            return Err(CdrError::SequenceTooLong {
                field,
                len,
                remaining: self.remaining(),
            });
        }
        Ok(len)
    }

    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let len = self.seq_len(field, 1)?;
        if len == 0 {
            // Some writers encode an empty string as length 0 without a NUL; accept it.
            return Ok(String::new());
        }
        let bytes = self.take(len, field)?;
        let text = match bytes.split_last() {
            Some((0, text)) => text,
            _ => return Err(CdrError::MissingNul { field }),
        };
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::InvalidUtf8 { field })
    }

    /// `float32[]` into `out` (cleared first; the allocation is kept).
    pub fn f32_seq_into(
        &mut self,
        field: &'static str,
        out: &mut Vec<f32>,
    ) -> Result<(), CdrError> {
        let len = self.seq_len(field, 4)?;
        let bytes = self.take(len * 4, field)?;
        out.clear();
        out.extend(
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        );
        Ok(())
    }

    /// `uint8[]` into `out` (cleared first).
    pub fn u8_seq_into(&mut self, field: &'static str, out: &mut Vec<u8>) -> Result<(), CdrError> {
        let len = self.seq_len(field, 1)?;
        let bytes = self.take(len, field)?;
        out.clear();
        out.extend_from_slice(bytes);
        Ok(())
    }

    /// `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float32_matches_reference_bytes() {
        // std_msgs/msg/Float32{1.5} as produced by mcap-ros2-support (protocols.md 5.3).
        let mut w = CdrWriter::new();
        w.f32(1.5);
        assert_eq!(w.as_bytes(), &[0, 1, 0, 0, 0, 0, 0xC0, 0x3F]);
    }

    #[test]
    fn point_matches_reference_bytes() {
        // geometry_msgs/msg/Point{1,2,3}: no padding, doubles start right after the header.
        let mut w = CdrWriter::new();
        w.f64(1.0);
        w.f64(2.0);
        w.f64(3.0);
        let b = w.as_bytes();
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..12], &1.0f64.to_le_bytes());
        assert_eq!(b.len(), 28);
    }

    #[test]
    fn alignment_counts_from_after_header() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.u64(9);
        // 1 byte, 7 padding, 8 bytes.
        assert_eq!(w.as_bytes().len(), 4 + 16);
        let mut r = CdrReader::new(w.as_bytes()).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u64("b").unwrap(), 9);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn string_counts_nul() {
        let mut w = CdrWriter::new();
        w.string("ab");
        assert_eq!(w.as_bytes(), &[0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0]);
        let mut r = CdrReader::new(w.as_bytes()).unwrap();
        assert_eq!(r.string("s").unwrap(), "ab");
    }

    #[test]
    fn truncated_input_is_a_typed_error() {
        let mut w = CdrWriter::new();
        w.f32_seq(&[1.0, 2.0, 3.0]);
        let b = &w.as_bytes()[..w.as_bytes().len() - 2];
        let mut r = CdrReader::new(b).unwrap();
        let mut out = Vec::new();
        let err = r.f32_seq_into("strain", &mut out).unwrap_err();
        assert!(
            matches!(
                err,
                CdrError::SequenceTooLong {
                    field: "strain",
                    len: 3,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn bad_header_and_bool_are_rejected() {
        assert!(matches!(
            CdrReader::new(&[0, 0, 0, 0, 1]),
            Err(CdrError::UnsupportedEncapsulation { .. })
        ));
        assert!(matches!(
            CdrReader::new(&[0, 1]),
            Err(CdrError::TooShort { len: 2 })
        ));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2]).unwrap();
        assert!(matches!(
            r.bool("moving"),
            Err(CdrError::InvalidBool { value: 2, .. })
        ));
    }
}
