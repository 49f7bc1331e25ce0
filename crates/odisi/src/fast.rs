//! Fast path for measurement messages: a hand-written parser for the flat JSON object a
//! measurement is (strings, integers, arrays of numbers or `null`).
//!
//! It never reports an error. On anything outside that shape (escapes in strings, nested
//! objects, duplicate keys, numbers it cannot convert exactly, a missing field, a type other
//! than `"measurement"`) it returns `None` and the caller uses the serde path, which gives
//! the same result or the typed error. Tests and the fuzz target check that both paths agree.

use crate::message::{DeviceTime, Measurement, Message, Parsed};

struct P<'a> {
    b: &'a [u8],
    i: usize,
    /// Number arrays through [`P::by_separators`] (`false`: element by element only, the
    /// previous path, kept for the bench's comparison).
    blocks: bool,
}

/// Powers of ten exactly representable in f64 (Clinger's fast path).
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

impl<'a> P<'a> {
    #[inline]
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    #[inline]
    fn ws(&mut self) {
        while let Some(b' ' | b'\n' | b'\r' | b'\t') = self.peek() {
            self.i += 1;
        }
    }

    #[inline]
    fn eat(&mut self, c: u8) -> Option<()> {
        self.ws();
        if self.peek()? == c {
            self.i += 1;
            Some(())
        } else {
            None
        }
    }

    /// A string without escapes or control characters, valid UTF-8.
    #[inline]
    fn string(&mut self) -> Option<&'a str> {
        std::str::from_utf8(self.raw_string()?).ok()
    }

    /// The bytes of a string without escapes or control characters (not checked for UTF-8:
    /// a key is compared with the known ASCII keys first, and checked only if it is none).
    #[inline]
    fn raw_string(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let rest = self.b.get(self.i..)?;
        let end = memchr::memchr(b'"', rest)?;
        let s = rest.get(..end)?;
        if s.iter().any(|&c| c == b'\\' || c < 0x20) {
            return None;
        }
        self.i += end + 1;
        Some(s)
    }

    /// A JSON number's parts: sign, its digits as an integer (at most 19 digits), the
    /// decimal exponent, and whether it had a fraction or exponent. `None` if malformed or
    /// too long (the serde path then decides).
    #[inline]
    fn number(&mut self) -> Option<(bool, u64, i32, bool)> {
        let s = self.b.get(self.i..)?;
        let mut k = 0usize;
        let neg = s.first() == Some(&b'-');
        if neg {
            k = 1;
        }
        let int_start = k;
        let mut mant: u64 = 0;
        digits(s, &mut k, &mut mant);
        let int_digits = k - int_start;
        if int_digits == 0 || (int_digits > 1 && s.get(int_start) == Some(&b'0')) {
            return None;
        }
        let mut frac_digits = 0usize;
        let mut real = false;
        if s.get(k) == Some(&b'.') {
            real = true;
            k += 1;
            let start = k;
            digits(s, &mut k, &mut mant);
            frac_digits = k - start;
            if frac_digits == 0 {
                return None;
            }
        }
        if int_digits + frac_digits > 19 {
            return None;
        }
        // At most 19 digits: fits in i32 as a negative exponent.
        let mut exp = -(frac_digits as i32);
        if let Some(b'e' | b'E') = s.get(k) {
            real = true;
            k += 1;
            let eneg = match s.get(k) {
                Some(b'-') => {
                    k += 1;
                    true
                }
                Some(b'+') => {
                    k += 1;
                    false
                }
                _ => false,
            };
            let start = k;
            let mut e: i32 = 0;
            while let Some(&c) = s.get(k) {
                let d = c.wrapping_sub(b'0');
                if d > 9 {
                    break;
                }
                e = e.checked_mul(10)?.checked_add(i32::from(d))?;
                k += 1;
            }
            if k == start {
                return None;
            }
            exp = exp.checked_add(if eneg { -e } else { e })?;
        }
        self.i += k;
        Some((neg, mant, exp, real))
    }

    /// A number (as the nearest f64, then f32, like serde_json's `f32` path) or `null`.
    #[inline]
    fn f32_or_null(&mut self) -> Option<f32> {
        self.ws();
        if self.peek()? == b'n' {
            return self.literal(b"null").map(|()| f32::NAN);
        }
        let (neg, mant, exp, _) = self.number()?;
        if mant == 0 {
            return Some(if neg { -0.0 } else { 0.0 });
        }
        // Exact in f64: mantissa below 2^53 and |exp| <= 22 (one correctly rounded operation).
        if mant >= 1 << 53 {
            return None;
        }
        let m = mant as f64;
        let v = if exp >= 0 {
            m * *POW10.get(usize::try_from(exp).ok()?)?
        } else {
            m / *POW10.get(usize::try_from(-exp).ok()?)?
        };
        let v = if neg { -v } else { v };
        Some(v as f32)
    }

    #[inline]
    fn literal(&mut self, lit: &[u8]) -> Option<()> {
        if self.b.get(self.i..self.i + lit.len())? == lit {
            self.i += lit.len();
            Some(())
        } else {
            None
        }
    }

    /// A non-negative integer without fraction or exponent.
    fn uint(&mut self) -> Option<u64> {
        self.ws();
        let (neg, mant, exp, real) = self.number()?;
        if neg || real || exp != 0 {
            return None;
        }
        Some(mant)
    }

    fn int(&mut self) -> Option<i64> {
        self.ws();
        let (neg, mant, exp, real) = self.number()?;
        if real || exp != 0 {
            return None;
        }
        let v = i64::try_from(mant).ok()?;
        Some(if neg { -v } else { v })
    }

    /// An array of numbers or `null`; `count` is the declared gauge count if it came
    /// before, the capacity to reserve (bounded by what the bytes left can hold).
    fn f32_array(&mut self, count: Option<u64>) -> Option<Vec<f32>> {
        self.eat(b'[')?;
        let left = self.b.len().saturating_sub(self.i);
        // Each element takes at least two bytes (digit and separator) but the last.
        let cap = count.map_or(left / 16, |n| {
            usize::try_from(n).unwrap_or(usize::MAX).min(left / 2 + 1)
        });
        let mut out = Vec::with_capacity(cap);
        self.ws();
        if self.peek()? == b']' {
            self.i += 1;
            return Some(out);
        }
        while self.blocks {
            match by_separators(self.b, self.i, &mut out) {
                Blocks::Closed(next) => {
                    self.i = next;
                    return Some(out);
                }
                Blocks::Tail(start) => {
                    self.i = start;
                    break;
                }
                Blocks::Other { start, end } => {
                    // An element `element` does not take: the general path, which must end
                    // exactly at the separator.
                    self.i = start;
                    let v = self.f32_or_null()?;
                    self.ws();
                    if self.i != end {
                        return None;
                    }
                    out.push(v);
                    self.i = end + 1;
                    if self.b.get(end) == Some(&b']') {
                        return Some(out);
                    }
                    self.i += usize::from(self.b.get(self.i) == Some(&b' '));
                }
            }
        }
        // Element by element: the last elements (less than a 64-byte block left) and arrays
        // when `blocks` is off.
        loop {
            // Inline fast path for `-?d+(.d+)?`; anything else goes through the general one.
            let v = match self.simple_f32() {
                Some(v) => v,
                None => self.f32_or_null()?,
            };
            out.push(v);
            // Separator: `,` or `, ` (fast), or general whitespace.
            match self.b.get(self.i) {
                Some(b',') => {
                    self.i += 1;
                    if self.b.get(self.i) == Some(&b' ') {
                        self.i += 1;
                    }
                    continue;
                }
                Some(b']') => {
                    self.i += 1;
                    return Some(out);
                }
                _ => {}
            }
            self.ws();
            match self.peek()? {
                b',' => self.i += 1,
                b']' => {
                    self.i += 1;
                    return Some(out);
                }
                _ => return None,
            }
        }
    }

    /// `-?[1-9]?d*(.d+)?` with at most 15 significant digits, without exponent, converted
    /// exactly through f64; `None` (nothing consumed) for anything else.
    #[inline(always)]
    fn simple_f32(&mut self) -> Option<f32> {
        let s = self.b.get(self.i..)?;
        let neg = s.first() == Some(&b'-');
        let mut k = usize::from(neg);
        let int_start = k;
        let mut mant = 0u64;
        // Integer parts are short: a plain loop beats SWAR here.
        while let Some(&c) = s.get(k) {
            let d = c.wrapping_sub(b'0');
            if d > 9 {
                break;
            }
            mant = mant.wrapping_mul(10).wrapping_add(u64::from(d));
            k += 1;
        }
        let int_digits = k - int_start;
        let mut frac = 0usize;
        if s.get(k) == Some(&b'.') {
            k += 1;
            let start = k;
            while let Some(&c) = s.get(k) {
                let d = c.wrapping_sub(b'0');
                if d > 9 {
                    break;
                }
                mant = mant.wrapping_mul(10).wrapping_add(u64::from(d));
                k += 1;
            }
            frac = k - start;
            if frac == 0 {
                return None;
            }
        }
        let leading_zero = int_digits > 1 && s.get(int_start) == Some(&b'0');
        if int_digits == 0
            || leading_zero
            || int_digits + frac > 15
            || matches!(s.get(k), Some(b'e' | b'E'))
        {
            return None;
        }
        // 15 digits < 2^53 and 10^15 exact: one correctly rounded division.
        let v = mant as f64 / *POW10.get(frac)?;
        self.i += k;
        // Sign without a branch (signs of strain values are unpredictable).
        let v = v as f32;
        Some(f32::from_bits(v.to_bits() | (u32::from(neg) << 31)))
    }

    /// Skips a value of an unknown key: string, number, literal, or a flat array of those.
    fn skip_value(&mut self) -> Option<()> {
        self.ws();
        match self.peek()? {
            b'"' => self.string().map(drop),
            b'n' => self.literal(b"null"),
            b't' => self.literal(b"true"),
            b'f' => self.literal(b"false"),
            b'[' => {
                self.i += 1;
                self.ws();
                if self.peek()? == b']' {
                    self.i += 1;
                    return Some(());
                }
                loop {
                    self.ws();
                    match self.peek()? {
                        b'[' | b'{' => return None,
                        _ => self.skip_value()?,
                    }
                    self.ws();
                    match self.peek()? {
                        b',' => self.i += 1,
                        b']' => {
                            self.i += 1;
                            return Some(());
                        }
                        _ => return None,
                    }
                }
            }
            b'-' | b'0'..=b'9' => self.number().map(drop),
            _ => None,
        }
    }
}

const POW10_U64: [u64; 9] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
];

/// Per byte of `v` (8 bytes, the first in the low byte): zero where the byte is an ASCII
/// digit, non-zero where it is not. (A byte of 0xFA or more carries into the next one, which
/// then may read as a non-digit: never a non-digit as a digit, and only above the first
/// non-digit.)
#[inline(always)]
fn nondigits(v: u64) -> u64 {
    // A byte is a digit iff its high nibble is 3 and adding 6 keeps it there.
    let hi = (v & 0xF0F0_F0F0_F0F0_F0F0)
        | ((v.wrapping_add(0x0606_0606_0606_0606) & 0xF0F0_F0F0_F0F0_F0F0) >> 4);
    hi ^ 0x3333_3333_3333_3333
}

/// The value of the first `n` (1..=8) bytes of `v` read as decimal digits (the caller has
/// checked they are digits), three multiplications instead of one per digit.
#[inline(always)]
fn digits_value(v: u64, n: usize) -> u64 {
    // Keep the n leading digits (low bytes), as the low digits of an 8-digit number.
    let d = (v & 0x0F0F_0F0F_0F0F_0F0F) << ((8 * (8 - n)) & 63);
    let d = d.wrapping_mul(2561) >> 8;
    let d = (d & 0x00FF_00FF_00FF_00FF).wrapping_mul(6_553_601) >> 16;
    (d & 0x0000_FFFF_0000_FFFF).wrapping_mul(42_949_672_960_001) >> 32
}

/// The 8 bytes of `b` from `at` as a little-endian word (the first byte lowest).
#[inline(always)]
fn load8(b: &[u8], at: usize) -> Option<u64> {
    let chunk: [u8; 8] = b.get(at..at.checked_add(8)?)?.try_into().ok()?;
    Some(u64::from_le_bytes(chunk))
}

/// A mask of the low `n` (0..=8) bytes.
#[inline(always)]
fn low_bytes(n: usize) -> u64 {
    u64::MAX.checked_shr(64 - 8 * n as u32).unwrap_or(0)
}

/// `x` (below 2^52) as f64, exactly, without `cvtsi2sd`'s dependence on the register's
/// previous value (which chains the conversions of consecutive numbers).
#[inline(always)]
fn exact_f64(x: u64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    f64::from_bits(TWO_52.to_bits() | x) - TWO_52
}

/// Sets the sign bit of `v` if `neg` (without a branch: strain signs are unpredictable).
#[inline(always)]
fn with_sign(v: f32, neg: bool) -> f32 {
    f32::from_bits(v.to_bits() | (u32::from(neg) << 31))
}

/// The number `b[start..end]` if it is `-?(0|[1-9]d{0,6})` or that with a fraction of at
/// most 8 digits and 15 digits in all, the value of [`P::simple_f32`] (correctly rounded to
/// f64, then f32); `None` for anything else (the general path decides). Reads up to 16
/// bytes from `start`, so no loop over the digits and no branch on their number when the
/// mantissa has 8 digits or fewer.
#[inline(always)]
fn element(b: &[u8], start: usize, end: usize) -> Option<f32> {
    let neg = *b.get(start)? == b'-';
    let p = start + usize::from(neg);
    let a = load8(b, p)?;
    let int = (nondigits(a).trailing_zeros() / 8) as usize;
    if int == 0 || int == 8 || (int > 1 && a as u8 == b'0') {
        return None;
    }
    let len = end.checked_sub(p)?;
    if len == int {
        // At most 7 digits: exact in f32.
        return Some(with_sign(digits_value(a, int) as f32, neg));
    }
    // int <= 7: the byte after the integer digits is in `a`.
    if (a >> (8 * int)) as u8 != b'.' {
        return None;
    }
    let digits = len - 1;
    let frac = digits.checked_sub(int).filter(|&f| f >= 1)?;
    let mant = if digits <= 8 {
        // The digits without the dot in one word: the integer digits from `a`, the
        // fraction from the word one byte further.
        let c = load8(b, p + 1)?;
        let keep = low_bytes(int);
        let merged = (a & keep) | (c & !keep);
        if nondigits(merged) & low_bytes(digits) != 0 {
            return None;
        }
        digits_value(merged, digits)
    } else {
        if frac > 8 {
            return None;
        }
        let f = load8(b, p + int + 1)?;
        if nondigits(f) & low_bytes(frac) != 0 {
            return None;
        }
        digits_value(a, int) * POW10_U64.get(frac)? + digits_value(f, frac)
    };
    // At most 15 digits: below 2^53, exact in f64; 10^frac exact: one correctly rounded
    // division, then f32 like serde_json's `f32`.
    let v = exact_f64(mant) / POW10.get(frac)?;
    Some(with_sign(v as f32, neg))
}

/// Where [`by_separators`] stopped.
enum Blocks {
    /// The array is complete; the index after its `]`.
    Closed(usize),
    /// Less than a block is left; the next element's start.
    Tail(usize),
    /// An element [`element`] does not take (`null`, an exponent, a long mantissa,
    /// whitespace other than one space after the comma, or not a number), `b[start..end]`,
    /// `b[end]` its separator.
    Other { start: usize, end: usize },
}

/// The elements of a number array from `start` (the first element's start) into `out`,
/// their ends found first: the `,` and `]` of 64 bytes at a time ([`separators`]), so that
/// each element is read from its start and end alone ([`element`]) and the reading of one
/// does not wait for the end of the one before. An element of a valid array holds neither
/// `,` nor `]`, so the first one after its start ends it: the caller accepts exactly what
/// the element-by-element loop accepts, with the same values.
#[inline(never)]
fn by_separators(b: &[u8], mut start: usize, out: &mut Vec<f32>) -> Blocks {
    let mut at = start;
    let Some(mut mask) = separators(b, at) else {
        return Blocks::Tail(start);
    };
    loop {
        while mask == 0 {
            at += 64;
            let Some(m) = separators(b, at) else {
                return Blocks::Tail(start);
            };
            mask = m;
        }
        let end = at + mask.trailing_zeros() as usize;
        mask &= mask - 1;
        let Some(v) = element(b, start, end) else {
            return Blocks::Other { start, end };
        };
        out.push(v);
        if b.get(end) == Some(&b']') {
            return Blocks::Closed(end + 1);
        }
        start = end + 1;
        start += usize::from(b.get(start) == Some(&b' '));
    }
}

/// Bit `k` set where `b[at + k]` is `,` or `]`, for the 64 bytes from `at`; `None` if fewer
/// are left.
#[inline(always)]
fn separators(b: &[u8], at: usize) -> Option<u64> {
    let block: &[u8; 64] = b.get(at..at.checked_add(64)?)?.try_into().ok()?;
    Some(separators_in(block))
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn separators_in(block: &[u8; 64]) -> u64 {
    // SAFETY: SSE2 is part of the x86_64 baseline (every x86_64 CPU has it, and the target
    // enables it by default), so calling a function compiled for it cannot meet a CPU
    // without it. The function itself reads only from `block`, by value.
    #[allow(unsafe_code)]
    unsafe {
        separators_sse2(block)
    }
}

/// [`separators`] with SSE2: 16 bytes per compare, one bit per byte by `pmovmskb`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn separators_sse2(block: &[u8; 64]) -> u64 {
    use std::arch::x86_64::{
        _mm_cmpeq_epi8, _mm_movemask_epi8, _mm_or_si128, _mm_set_epi64x, _mm_set1_epi8,
    };
    let comma = _mm_set1_epi8(b',' as i8);
    let close = _mm_set1_epi8(b']' as i8);
    let mut mask = 0u64;
    for (k, half) in block.chunks_exact(16).enumerate() {
        let (lo, hi) = half.split_at(8);
        let word = |w: &[u8]| {
            let mut raw = [0u8; 8];
            raw.copy_from_slice(w);
            i64::from_le_bytes(raw)
        };
        let v = _mm_set_epi64x(word(hi), word(lo));
        let hit = _mm_or_si128(_mm_cmpeq_epi8(v, comma), _mm_cmpeq_epi8(v, close));
        // The mask has 16 bits: the sign-extending cast keeps them in the low half.
        mask |= u64::from(_mm_movemask_epi8(hit) as u16) << (16 * k);
    }
    mask
}

#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn separators_in(block: &[u8; 64]) -> u64 {
    separators_swar(block)
}

/// [`separators`] with 64-bit words (the path on targets other than x86_64; the tests
/// check it against the SSE2 one).
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
fn separators_swar(block: &[u8; 64]) -> u64 {
    /// High bit of each byte of `v` that equals the byte repeated in `c` (exact: no
    /// carries between bytes).
    fn equal(v: u64, c: u64) -> u64 {
        let x = v ^ c;
        !(((x & 0x7F7F_7F7F_7F7F_7F7F) + 0x7F7F_7F7F_7F7F_7F7F) | x) & 0x8080_8080_8080_8080
    }
    let mut mask = 0u64;
    for (k, w) in block.chunks_exact(8).enumerate() {
        let mut raw = [0u8; 8];
        raw.copy_from_slice(w);
        let v = u64::from_le_bytes(raw);
        let hit = equal(v, 0x2C2C_2C2C_2C2C_2C2C) | equal(v, 0x5D5D_5D5D_5D5D_5D5D);
        // One bit per byte: the high bits gathered into the top byte.
        let bits = ((hit >> 7).wrapping_mul(0x0102_0408_1020_4080)) >> 56;
        mask |= bits << (8 * k);
    }
    mask
}

/// Appends the run of ASCII digits at `s[*k..]` to `mant` (wrapping: the caller rejects more
/// than 19 digits), eight at a time where 8 bytes are available (SWAR, no branch per digit).
#[inline]
fn digits(s: &[u8], k: &mut usize, mant: &mut u64) {
    while let Some(v) = load8(s, *k) {
        let nondigit = nondigits(v);
        let n = (nondigit.trailing_zeros() / 8) as usize;
        if n == 0 {
            return;
        }
        *mant = mant
            .wrapping_mul(*POW10_U64.get(n).unwrap_or(&1))
            .wrapping_add(digits_value(v, n));
        *k += n;
        if n < 8 {
            return;
        }
    }
    while let Some(&c) = s.get(*k) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        *mant = mant.wrapping_mul(10).wrapping_add(u64::from(d));
        *k += 1;
    }
}

fn set<T>(slot: &mut Option<T>, v: T) -> Option<()> {
    if slot.is_some() {
        return None; // duplicate key: serde reports it
    }
    *slot = Some(v);
    Some(())
}

/// Parses a measurement message, or `None` to defer to the serde path.
pub(crate) fn measurement(json: &[u8]) -> Option<Parsed> {
    measurement_with(json, true)
}

/// [`measurement`]; `blocks: false` reads number arrays element by element only (the
/// previous path, for the bench and the tests that compare both).
pub(crate) fn measurement_with(json: &[u8], blocks: bool) -> Option<Parsed> {
    let mut p = P {
        b: json,
        i: 0,
        blocks,
    };
    p.eat(b'{')?;
    let mut is_measurement = false;
    let mut version = None;
    let mut product = None;
    let mut serial = None;
    let mut sequence = None;
    let (mut year, mut month, mut day, mut hours, mut minutes, mut seconds, mut ms) =
        (None, None, None, None, None, None, None);
    let mut tz = None;
    let mut channel = None;
    let mut count = None;
    let mut data = None;
    let mut quality = None;
    let mut seen_type = false;
    p.ws();
    if p.peek()? == b'}' {
        return None;
    }
    loop {
        let key = p.raw_string()?;
        p.eat(b':')?;
        match key {
            b"message type" => {
                if seen_type {
                    return None;
                }
                seen_type = true;
                if p.string()? != "measurement" {
                    return None;
                }
                is_measurement = true;
            }
            b"message version" => set(&mut version, u32::try_from(p.uint()?).ok()?)?,
            b"product" => set(&mut product, p.string()?)?,
            b"system serial number" => set(&mut serial, p.string()?)?,
            b"sequence number" => set(&mut sequence, u32::try_from(p.uint()?).ok()?)?,
            b"year" => set(&mut year, i32::try_from(p.int()?).ok()?)?,
            b"month" => set(&mut month, u8::try_from(p.uint()?).ok()?)?,
            b"day" => set(&mut day, u8::try_from(p.uint()?).ok()?)?,
            b"hours" => set(&mut hours, u8::try_from(p.uint()?).ok()?)?,
            b"minutes" => set(&mut minutes, u8::try_from(p.uint()?).ok()?)?,
            b"seconds" => set(&mut seconds, u8::try_from(p.uint()?).ok()?)?,
            b"milliseconds" => set(&mut ms, u16::try_from(p.uint()?).ok()?)?,
            b"time zone" => set(&mut tz, p.string()?)?,
            b"channel" => set(&mut channel, u8::try_from(p.uint()?).ok()?)?,
            b"number of gages" | b"number of gauges" => set(&mut count, p.uint()?)?,
            b"data" => set(&mut data, p.f32_array(count)?)?,
            b"quality factor" => set(&mut quality, p.f32_array(count)?)?,
            // Keys the serde path reads for other message types: defer, so types are
            // checked in one place.
            b"system status" | b"test name" | b"notes" | b"software version"
            | b"hardware version" | b"firmware version" | b"frmware version"
            | b"measurement rate" | b"sensors" | b"gages" | b"gauges" | b"segments" => return None,
            _ => {
                // An unknown key: serde refuses one that is not UTF-8.
                std::str::from_utf8(key).ok()?;
                p.skip_value()?;
            }
        }
        p.ws();
        match p.peek()? {
            b',' => p.i += 1,
            b'}' => {
                p.i += 1;
                break;
            }
            _ => return None,
        }
    }
    p.ws();
    if p.i != json.len() || !is_measurement {
        return None;
    }
    let m = Measurement {
        channel: channel?,
        sequence: sequence?,
        device_time: DeviceTime {
            year: year?,
            month: month?,
            day: day?,
            hours: hours?,
            minutes: minutes?,
            seconds: seconds?,
            milliseconds: ms?,
            time_zone: tz.unwrap_or_default().to_owned(),
        },
        serial: serial.unwrap_or_default().to_owned(),
        product: product.unwrap_or_default().to_owned(),
        version: version?,
        data: data?,
        quality: quality.unwrap_or_default(),
    };
    Some(Parsed {
        message: Message::Measurement(m),
        declared_gauges: Some(count?),
    })
}

/// Panics unless both paths agree wherever the fast path accepts (floats within 1 ulp of
/// f32, NaN = NaN), and unless the fast path reads number arrays by separators exactly as
/// element by element (the same acceptance, the same bits); returns whether the fast path
/// accepted.
#[allow(clippy::panic)]
pub(crate) fn agree(json: &[u8]) -> bool {
    let fast = measurement(json);
    let serial = measurement_with(json, false);
    let bits = |p: &Option<Parsed>| {
        p.as_ref().map(|p| match &p.message {
            Message::Measurement(m) => (
                m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                m.quality.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            ),
            _ => (Vec::new(), Vec::new()),
        })
    };
    assert_eq!(
        bits(&fast),
        bits(&serial),
        "by separators vs element by element: {}",
        String::from_utf8_lossy(json)
    );
    let Some(fast) = fast else {
        return false;
    };
    let slow = crate::message::parse_json_serde(json, 0, false).unwrap_or_else(|e| {
        panic!(
            "fast path accepted what serde rejects ({e}): {}",
            String::from_utf8_lossy(json)
        )
    });
    assert_eq!(fast.declared_gauges, slow.declared_gauges);
    let (Message::Measurement(a), Message::Measurement(b)) = (&fast.message, &slow.message) else {
        panic!("kinds differ")
    };
    let close = |x: &[f32], y: &[f32]| {
        x.len() == y.len()
            && x.iter().zip(y).all(|(p, q)| {
                (p.is_nan() && q.is_nan())
                    || p == q
                    || (p.to_bits().abs_diff(q.to_bits()) <= 1 && p.signum() == q.signum())
            })
    };
    assert!(close(&a.data, &b.data), "{:?} vs {:?}", a.data, b.data);
    assert!(close(&a.quality, &b.quality));
    let (mut a2, mut b2) = (a.clone(), b.clone());
    for m in [&mut a2, &mut b2] {
        m.data.clear();
        m.quality.clear();
    }
    assert_eq!(a2, b2);
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::parse_json_serde;

    const HEAD: &str = r#"{"message type": "measurement", "message version": 2, "product": "ODiSI 6000", "system serial number": "SIM0001", "sequence number": 7, "year": 2024, "month": 1, "day": 2, "hours": 3, "minutes": 4, "seconds": 5, "milliseconds": 6, "time zone": "UTC-0", "channel": 1, "#;

    fn with_data(items: &str, n: usize) -> String {
        format!(r#"{HEAD}"number of gages": {n}, "data": [{items}]}}"#)
    }

    #[test]
    fn number_forms_agree_or_defer() {
        let accepted = [
            "0",
            "-0",
            "0.0",
            "-0.0",
            "1",
            "12.5",
            "-3.25",
            "805",
            "-754.5",
            "0.000123",
            "123456789012345",
            "1.5e3",
            "-2E-2",
            "1e+2",
            "1e22",
            "1e-7",
            "null",
            "16777217",
            "8388608.5",
        ];
        for v in accepted {
            assert!(agree(with_data(v, 1).as_bytes()), "{v}");
        }
        // Valid but outside the exact fast path: either path, same result.
        for v in [
            "3.4028235e38",
            "0.30000001192092896",
            "1e-30",
            "12345678901234567890",
            "9007199254740993",
        ] {
            let j = with_data(v, 1);
            assert!(agree(j.as_bytes()) || parse_json_serde(j.as_bytes(), 0, false).is_ok());
        }
        // Invalid JSON or beyond the exact fast path: deferred, never accepted.
        for v in [
            "01",
            "+1",
            ".5",
            "1.",
            "1e",
            "-",
            "1e400",
            "12345678901234567890123",
            "NaN",
            "Infinity",
            "1.0e-400",
            "0x10",
            "1_0",
            "nul",
            "true",
            "\"1\"",
            "[1]",
        ] {
            assert!(measurement(with_data(v, 1).as_bytes()).is_none(), "{v}");
        }
    }

    #[test]
    fn random_values_agree() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut accepted = 0;
        for round in 0..300 {
            let n = (next() % 50) as usize;
            let items: Vec<String> = (0..n)
                .map(|_| {
                    let bits = next();
                    match bits % 5 {
                        0 => "null".to_owned(),
                        1 => format!("{}", ((bits >> 40) as f32 - 8_388_608.0) / 1024.0),
                        2 => format!("{:e}", ((bits >> 40) as f32) * 1e-3),
                        3 => format!("{}", (bits >> 20) as i64 - (1 << 42)),
                        _ => format!("{:.3}", ((bits >> 30) as f64 / 4096.0) - 1e6),
                    }
                })
                .collect();
            let sep = if round % 3 == 0 { ",\n\t " } else { ", " };
            let json = with_data(&items.join(sep), n);
            accepted += usize::from(agree(json.as_bytes()));
        }
        assert!(accepted > 250, "the fast path took only {accepted} of 300");
    }

    /// What the encoder writes for a measurement (as the simulator and the benches send it)
    /// takes the fast path, every number through the inline number path.
    #[test]
    fn encoded_measurements_take_the_fast_path() {
        let data: Vec<f32> = (0..263u16)
            .map(|k| 1234.5 * (f32::from(k) * 0.1).sin() - 17.25)
            .collect();
        let m = crate::message::Measurement {
            channel: 1,
            sequence: 7,
            device_time: crate::message::DeviceTime {
                year: 2026,
                month: 12,
                day: 13,
                hours: 8,
                minutes: 30,
                seconds: 1,
                milliseconds: 250,
                time_zone: "UTC-0".into(),
            },
            serial: "SIM0001".into(),
            product: "ODiSI 6000".into(),
            version: 2,
            quality: vec![0.75; data.len()],
            data,
        };
        let mut json = Vec::new();
        crate::message::measurement_json(&m, &mut json);
        assert!(agree(&json), "{}", String::from_utf8_lossy(&json));
        let text = String::from_utf8_lossy(&json).into_owned();
        let start = text.find("\"data\": [").unwrap() + 9;
        let mut p = P {
            b: &json,
            i: start,
            blocks: true,
        };
        let mut inline = 0;
        for _ in 0..200 {
            inline += usize::from(p.simple_f32().is_some());
            p.i += usize::from(p.b[p.i] == b',') + usize::from(p.b[p.i + 1] == b' ');
        }
        assert_eq!(inline, 200, "{}", &text[start..start + 200]);
        // And each of them by separators, through `element` (not the general path).
        let end = start + text[start..].find(']').unwrap();
        let mut at = start;
        for item in text[start..end].split(", ") {
            assert!(element(&json, at, at + item.len()).is_some(), "{item}");
            at += item.len() + 2;
        }
    }

    #[test]
    fn structure_variants() {
        let base = with_data("1, 2", 2);
        assert!(agree(base.as_bytes()));
        // Unknown keys with flat values are skipped.
        let extra = base.replacen("{", r#"{"x": [1, "a", null, true], "y": -1.5e3, "#, 1);
        assert!(agree(extra.as_bytes()));
        // Deferred: nested values, escapes, duplicates, other types, metadata keys.
        for j in [
            base.replacen("{", r#"{"x": {"a": 1}, "#, 1),
            base.replace("SIM0001", "SIM\\u0041"),
            base.replacen("{", r#"{"channel": 1, "#, 1),
            base.replace("\"measurement\"", "\"tare\""),
            base.replacen("{", r#"{"sensors": [], "#, 1),
            base.replace("\"sequence number\": 7, ", ""),
            base.replace("\"channel\": 1", "\"channel\": 1.0"),
            base.replace("\"channel\": 1", "\"channel\": 300"),
            format!("{base} x"),
            base.replace("]}", "]"),
        ] {
            assert!(measurement(j.as_bytes()).is_none(), "{j}");
        }
        // Whitespace everywhere is fine.
        let spaced = base.replace(": ", " :\n ").replace(", ", " ,\t");
        assert!(agree(spaced.as_bytes()));
    }

    /// `element` on `text` alone (padded so that its 16-byte reads stay inside the buffer):
    /// `Some` must be the correctly rounded value (Rust's f64 parse, then f32) to the bit.
    fn element_of(text: &str) -> Option<f32> {
        let mut buf = text.as_bytes().to_vec();
        buf.extend_from_slice(b", 0.5, 0.25, 0.125]");
        let v = element(&buf, 0, text.len());
        if let Some(v) = v {
            let want = text.parse::<f64>().unwrap() as f32;
            assert_eq!(v.to_bits(), want.to_bits(), "{text}: {v} vs {want}");
        }
        v
    }

    #[test]
    fn element_takes_the_common_forms_exactly() {
        for t in [
            "0",
            "-0",
            "7",
            "-7",
            "1234567",
            "-1234567",
            "0.0",
            "-0.0",
            "0.5",
            "-0.5",
            "12.5",
            "805",
            "-754.5",
            "0.3544",
            "1234.567",
            "-1234.5678", // 8 digits: one word
            "-1012.95306",
            "1234567.12345678",
            "0.12345678",
            "-0.00000001", // two words
            "1.2345678",
            "9999999.9",
            "0.30000001",
            "8388608.5",
            "1677721.5",
        ] {
            assert!(element_of(t).is_some(), "{t}");
        }
        // Negative zero keeps its sign.
        assert_eq!(element_of("-0").unwrap().to_bits(), (-0.0f32).to_bits());
        assert_eq!(element_of("-0.0").unwrap().to_bits(), (-0.0f32).to_bits());
        // Left to the general path: 8 or more integer digits, more than 8 fraction digits,
        // exponents, null, leading zeros, incomplete numbers, anything else.
        for t in [
            "12345678",
            "12345678.5",
            "0.123456789",
            "1.5e3",
            "1E2",
            "null",
            "01",
            "01.5",
            "-01.5",
            "1.",
            ".5",
            "-",
            "-.5",
            "--1",
            "+1",
            "1.2.3",
            "1_0",
            "nan",
            "",
            " 1",
            "1 ",
            "\"1\"",
            "1.5x",
        ] {
            assert!(element_of(t).is_none(), "{t}");
        }
    }

    #[test]
    fn element_agrees_with_the_correctly_rounded_value_on_random_decimals() {
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        let mut taken = 0;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let int_digits = 1 + (x % 7) as usize;
            let frac_digits = ((x >> 8) % 10) as usize;
            let digits: String = (0..int_digits + frac_digits)
                .map(|k| char::from(b'0' + ((x >> (16 + 3 * (k % 15))) % 10) as u8))
                .collect();
            let (i, f) = digits.split_at(int_digits);
            let i = i.trim_start_matches('0');
            let i = if i.is_empty() { "0" } else { i };
            let sign = if x >> 63 == 1 { "-" } else { "" };
            let t = if f.is_empty() {
                format!("{sign}{i}")
            } else {
                format!("{sign}{i}.{f}")
            };
            taken += usize::from(element_of(&t).is_some());
        }
        assert!(taken > 15_000, "element took only {taken} of 20000");
    }

    /// Arrays long enough for the separator blocks, each number at every offset within a
    /// block and an 8-byte word: the same bits as element by element and as serde, and the
    /// array read by separators to its end.
    #[test]
    fn arrays_by_separators_at_every_offset() {
        let forms = [
            "-1012.95306",
            "0.8927",
            "805",
            "-754.5",
            "null",
            "-0",
            "0.0",
            "12345678.5",
            "1.5e3",
            "-2E-2",
            "0.123456789",
            "332.21924",
            "9999999.9",
            "1e22",
            "-0.0",
        ];
        for pad in 0..70 {
            let items: Vec<&str> = (0..40)
                .map(|k| forms[(k * 7 + pad) % forms.len()])
                .collect();
            let sep = if pad % 5 == 0 { "," } else { ", " };
            // A quality array after the data, so that the data's last elements have a
            // whole block after them.
            let quality = vec!["0.75"; items.len()].join(", ");
            let json = with_data(&items.join(sep), items.len())
                .replacen("\"UTC-0\"", &format!("\"UTC-0{}\"", "x".repeat(pad)), 1)
                .replace("]}", &format!("], \"quality factor\": [{quality}]}}"));
            assert!(agree(json.as_bytes()), "{json}");
            // The data array itself, read by separators to its `]`.
            let start = json.find("\"data\": [").unwrap() + 9;
            let b = json.as_bytes();
            let (mut out, mut at, mut general) = (Vec::new(), start, 0);
            let end = loop {
                match by_separators(b, at, &mut out) {
                    Blocks::Closed(next) => break next,
                    Blocks::Tail(t) => panic!("stopped at {t} of {}: {json}", b.len()),
                    Blocks::Other { end, .. } => {
                        general += 1;
                        out.push(f32::NAN);
                        if b[end] == b']' {
                            break end + 1;
                        }
                        at = end + 1 + usize::from(b[end + 1] == b' ');
                    }
                }
            };
            assert_eq!(out.len(), items.len());
            assert_eq!(b[end - 1], b']');
            // `null`, the exponents, the long mantissa and the 9-digit fraction.
            assert_eq!(
                general,
                items
                    .iter()
                    .filter(|t| t.contains(['n', 'e', 'E'])
                        || **t == "12345678.5"
                        || **t == "0.123456789")
                    .count()
            );
        }
    }

    #[test]
    fn malformed_long_arrays_defer() {
        let good: Vec<String> = (0..60).map(|k| format!("{}.25", k * 13)).collect();
        let base = with_data(&good.join(", "), good.len());
        assert!(agree(base.as_bytes()));
        for bad in [
            base.replace("13.25, 26.25", "13.25 26.25"),
            base.replace("13.25, 26.25", "13.25,, 26.25"),
            base.replace("13.25, 26.25", "13.25, \"26,25\""),
            base.replace("13.25, 26.25", "13.25, [26.25]"),
            base.replace("13.25, 26.25", "13.25, 026.25"),
            base.replace("13.25, 26.25", "13.25, 26.25.5"),
            base.replace("13.25, 26.25", "13.25, 26.25x"),
            base.replace("13.25, 26.25", "13.25, -"),
            base.replace("]}", ", ]}"),
            base.replace("]}", "}"),
        ] {
            assert!(measurement(bad.as_bytes()).is_none(), "{bad}");
            assert!(!agree(bad.as_bytes()));
        }
        // Whitespace the blocks do not expect goes through the general path.
        let spaced = with_data(&good.join(" ,\n\t "), good.len());
        assert!(agree(spaced.as_bytes()));
        let spaced = with_data(&format!(" {} ", good.join(",  ")), good.len());
        assert!(agree(spaced.as_bytes()));
    }

    #[test]
    fn separators_swar_equals_sse2() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for round in 0..2_000 {
            let mut block = [0u8; 64];
            for b in &mut block {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                *b = match x % 8 {
                    0 => b',',
                    1 => b']',
                    2 => b',' ^ (1 << ((x >> 8) % 8)),
                    3 => b']' ^ (1 << ((x >> 8) % 8)),
                    _ => (x >> 16) as u8,
                };
            }
            if round == 0 {
                block = [b','; 64];
            }
            let want: u64 = block
                .iter()
                .enumerate()
                .map(|(k, &b)| u64::from(b == b',' || b == b']') << k)
                .sum();
            assert_eq!(separators_swar(&block), want);
            assert_eq!(separators_in(&block), want);
        }
    }

    #[test]
    fn keys_are_matched_as_bytes_and_unknown_ones_checked_for_utf8() {
        let base = with_data("1, 2", 2);
        let mut bad = base.clone().into_bytes();
        let at = base.find("\"channel\"").unwrap();
        bad.splice(at..at, b"\"x\xff\": 1, ".iter().copied());
        assert!(measurement(&bad).is_none());
        assert!(parse_json_serde(&bad, 0, false).is_err());
        // Invalid UTF-8 in a value the fast path keeps: deferred too.
        let bad = base.replace("SIM0001", "SIM\u{1}").into_bytes();
        assert!(measurement(&bad).is_none());
    }

    #[test]
    fn the_declared_count_only_sizes_the_reservation() {
        let items: Vec<String> = (0..300).map(|k| format!("{k}.5")).collect();
        for n in ["0", "1", "300", "100000000", "9999999999999999999"] {
            let json = with_data(&items.join(", "), 300).replace(
                "\"number of gages\": 300",
                &format!("\"number of gages\": {n}"),
            );
            assert!(agree(json.as_bytes()), "{n}");
            let Some(Parsed {
                message: Message::Measurement(m),
                ..
            }) = measurement(json.as_bytes())
            else {
                panic!("{n}")
            };
            assert_eq!(m.data.len(), 300);
            assert!(m.data.capacity() <= json.len() / 2 + 1, "{n}");
        }
    }
}
