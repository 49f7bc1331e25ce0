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
        self.eat(b'"')?;
        let rest = self.b.get(self.i..)?;
        let end = memchr::memchr(b'"', rest)?;
        let s = rest.get(..end)?;
        if s.iter().any(|&c| c == b'\\' || c < 0x20) {
            return None;
        }
        self.i += end + 1;
        std::str::from_utf8(s).ok()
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

    fn f32_array(&mut self) -> Option<Vec<f32>> {
        self.eat(b'[')?;
        // Reserve from a cheap estimate of what is left.
        let mut out = Vec::with_capacity(self.b.len().saturating_sub(self.i) / 16);
        self.ws();
        if self.peek()? == b']' {
            self.i += 1;
            return Some(out);
        }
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

/// Appends the run of ASCII digits at `s[*k..]` to `mant` (wrapping: the caller rejects more
/// than 19 digits), eight at a time where 8 bytes are available (SWAR, no branch per digit).
#[inline]
fn digits(s: &[u8], k: &mut usize, mant: &mut u64) {
    while let Some(chunk) = s.get(*k..*k + 8) {
        let mut raw = [0u8; 8];
        raw.copy_from_slice(chunk);
        let v = u64::from_le_bytes(raw);
        // A byte is a digit iff its high nibble is 3 and adding 6 keeps it there.
        let hi = (v & 0xF0F0_F0F0_F0F0_F0F0)
            | ((v.wrapping_add(0x0606_0606_0606_0606) & 0xF0F0_F0F0_F0F0_F0F0) >> 4);
        let nondigit = hi ^ 0x3333_3333_3333_3333;
        let n = if nondigit == 0 {
            8
        } else {
            (nondigit.trailing_zeros() / 8) as usize
        };
        if n == 0 {
            return;
        }
        // Keep the n leading digits (low bytes), as the low digits of an 8-digit number.
        let d = v.wrapping_sub(0x3030_3030_3030_3030) << (8 * (8 - n) as u32);
        let d = (d & 0x0F0F_0F0F_0F0F_0F0F).wrapping_mul(2561) >> 8;
        let d = (d & 0x00FF_00FF_00FF_00FF).wrapping_mul(6_553_601) >> 16;
        let d = (d & 0x0000_FFFF_0000_FFFF).wrapping_mul(42_949_672_960_001) >> 32;
        *mant = mant
            .wrapping_mul(*POW10_U64.get(n).unwrap_or(&1))
            .wrapping_add(d);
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
    let mut p = P { b: json, i: 0 };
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
        let key = p.string()?;
        p.eat(b':')?;
        match key {
            "message type" => {
                if seen_type {
                    return None;
                }
                seen_type = true;
                if p.string()? != "measurement" {
                    return None;
                }
                is_measurement = true;
            }
            "message version" => set(&mut version, u32::try_from(p.uint()?).ok()?)?,
            "product" => set(&mut product, p.string()?)?,
            "system serial number" => set(&mut serial, p.string()?)?,
            "sequence number" => set(&mut sequence, u32::try_from(p.uint()?).ok()?)?,
            "year" => set(&mut year, i32::try_from(p.int()?).ok()?)?,
            "month" => set(&mut month, u8::try_from(p.uint()?).ok()?)?,
            "day" => set(&mut day, u8::try_from(p.uint()?).ok()?)?,
            "hours" => set(&mut hours, u8::try_from(p.uint()?).ok()?)?,
            "minutes" => set(&mut minutes, u8::try_from(p.uint()?).ok()?)?,
            "seconds" => set(&mut seconds, u8::try_from(p.uint()?).ok()?)?,
            "milliseconds" => set(&mut ms, u16::try_from(p.uint()?).ok()?)?,
            "time zone" => set(&mut tz, p.string()?)?,
            "channel" => set(&mut channel, u8::try_from(p.uint()?).ok()?)?,
            "number of gages" | "number of gauges" => set(&mut count, p.uint()?)?,
            "data" => set(&mut data, p.f32_array()?)?,
            "quality factor" => set(&mut quality, p.f32_array()?)?,
            // Keys the serde path reads for other message types: defer, so types are
            // checked in one place.
            "system status" | "test name" | "notes" | "software version" | "hardware version"
            | "firmware version" | "frmware version" | "measurement rate" | "sensors" | "gages"
            | "gauges" | "segments" => return None,
            _ => p.skip_value()?,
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
/// f32, NaN = NaN); returns whether the fast path accepted.
#[allow(clippy::panic)]
pub(crate) fn agree(json: &[u8]) -> bool {
    let Some(fast) = measurement(json) else {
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
        let mut p = P { b: &json, i: start };
        let mut inline = 0;
        for _ in 0..200 {
            inline += usize::from(p.simple_f32().is_some());
            p.i += usize::from(p.b[p.i] == b',') + usize::from(p.b[p.i + 1] == b' ');
        }
        assert_eq!(inline, 200, "{}", &text[start..start + 200]);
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
}
