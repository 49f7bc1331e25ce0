//! Force units of the gauge, exact conversion to newtons, and the decimal numbers the gauge prints.
//!
//! A reply such as `-18.78 lbF` is parsed into a [`Decimal`] (integer mantissa and a count of
//! decimals) so that no rounding happens before the unit conversion. The conversion multiplies the
//! mantissa by the exact decimal value of the unit (for example 1 lbF = 4.4482216152605 N exactly,
//! from the international avoirdupois pound 0.45359237 kg and standard gravity 9.80665 m/s²) in
//! 128-bit integers and rounds once, correctly, to the nearest `f64`.

use std::fmt;

use crate::error::ReplyError;

/// Longest digit string accepted in a value (mantissa digits, not counting sign and point).
///
/// The gauge prints at most six or seven significant digits; eighteen keeps the mantissa inside
/// `i64` with room to spare and lets the 128-bit product below never overflow.
pub const MAX_VALUE_DIGITS: usize = 18;

/// The force units GCL2 can select, with the token the gauge prints after a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Unit {
    /// Newton, printed `N`, selected with `N`.
    #[default]
    Newton,
    /// Millinewton, printed `mN`, selected with `MN`.
    Millinewton,
    /// Kilonewton, printed `kN`, selected with `KN`.
    Kilonewton,
    /// Pound-force, printed `lbF`, selected with `LB`.
    PoundForce,
    /// Ounce-force, printed `ozF`, selected with `OZ`.
    OunceForce,
    /// Kilogram-force, printed `kgF`, selected with `KG`.
    KilogramForce,
    /// Gram-force, printed `gF`, selected with `G`.
    GramForce,
}

impl Unit {
    /// Every unit, in the order of the GCL2 command list.
    pub const ALL: [Unit; 7] = [
        Unit::PoundForce,
        Unit::OunceForce,
        Unit::KilogramForce,
        Unit::GramForce,
        Unit::Newton,
        Unit::Millinewton,
        Unit::Kilonewton,
    ];

    /// The token printed after a value (`lbF`, `N`, ...). `N` and `lbF` are confirmed from the
    /// manuals; the others follow the same pattern and are matched case-insensitively.
    pub fn token(self) -> &'static str {
        match self {
            Unit::Newton => "N",
            Unit::Millinewton => "mN",
            Unit::Kilonewton => "kN",
            Unit::PoundForce => "lbF",
            Unit::OunceForce => "ozF",
            Unit::KilogramForce => "kgF",
            Unit::GramForce => "gF",
        }
    }

    /// The GCL2 command that selects this unit (`N`, `MN`, `LB`, ...).
    pub fn command(self) -> &'static str {
        match self {
            Unit::Newton => "N",
            Unit::Millinewton => "MN",
            Unit::Kilonewton => "KN",
            Unit::PoundForce => "LB",
            Unit::OunceForce => "OZ",
            Unit::KilogramForce => "KG",
            Unit::GramForce => "G",
        }
    }

    /// Parse a unit token as printed in a reply or in `LIST` (`N`, `mN`, `lbF`, `LBF`, `lb`, ...).
    /// Case-insensitive; a trailing `F` is optional for the gravitational units.
    pub fn from_token(token: &str) -> Option<Unit> {
        let t = token.trim().to_ascii_lowercase();
        Some(match t.as_str() {
            "n" => Unit::Newton,
            "mn" => Unit::Millinewton,
            "kn" => Unit::Kilonewton,
            "lbf" | "lb" | "lbs" => Unit::PoundForce,
            "ozf" | "oz" => Unit::OunceForce,
            "kgf" | "kg" => Unit::KilogramForce,
            "gf" | "g" => Unit::GramForce,
            _ => return None,
        })
    }

    /// Exact size of one unit in newtons as `numerator × 10^-exponent`.
    fn newtons_exact(self) -> (u128, u32) {
        match self {
            Unit::Newton => (1, 0),
            Unit::Millinewton => (1, 3),
            Unit::Kilonewton => (1000, 0),
            // 0.45359237 kg × 9.80665 m/s² = 4.4482216152605 N (both factors exact by definition).
            Unit::PoundForce => (44_482_216_152_605, 13),
            // 1/16 lbF = 0.27801385095378125 N, exact.
            Unit::OunceForce => (27_801_385_095_378_125, 17),
            Unit::KilogramForce => (980_665, 5),
            // 1 gF = 0.00980665 N.
            Unit::GramForce => (980_665, 8),
        }
    }

    /// Size of one unit in newtons (rounded once to `f64`).
    pub fn newtons_per_unit(self) -> f64 {
        let (num, exp) = self.newtons_exact();
        correctly_rounded(false, num, exp)
    }
}

impl fmt::Display for Unit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.token())
    }
}

/// A decimal number exactly as the gauge printed it: `mantissa × 10^-scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Decimal {
    /// Signed integer of all printed digits (`-18.78` → `-1878`).
    pub mantissa: i64,
    /// Number of digits after the decimal point (`-18.78` → `2`).
    pub scale: u32,
    /// Whether the text carried an explicit sign (`+` or `-`). A gauge set to omit the sign never
    /// prints one.
    pub signed: bool,
}

impl Decimal {
    /// Parse `[+-]?digits[.digits]` (also `.5` and `5.`). Surrounding whitespace is the caller's
    /// business; anything else is an error naming the text.
    pub fn parse(text: &str) -> Result<Decimal, ReplyError> {
        let bad = || ReplyError::BadNumber {
            text: text.to_owned(),
        };
        let bytes = text.as_bytes();
        let (negative, signed, rest) = match bytes.first() {
            Some(b'-') => (true, true, bytes.get(1..).unwrap_or_default()),
            Some(b'+') => (false, true, bytes.get(1..).unwrap_or_default()),
            _ => (false, false, bytes),
        };
        let mut mantissa: i64 = 0;
        let mut digits = 0usize;
        let mut scale = 0u32;
        let mut seen_point = false;
        for &b in rest {
            match b {
                b'0'..=b'9' => {
                    digits += 1;
                    if digits > MAX_VALUE_DIGITS {
                        return Err(ReplyError::NumberTooLong {
                            digits,
                            max: MAX_VALUE_DIGITS,
                        });
                    }
                    // Cannot overflow: at most 18 digits.
                    mantissa = mantissa * 10 + i64::from(b - b'0');
                    if seen_point {
                        scale += 1;
                    }
                }
                b'.' if !seen_point => seen_point = true,
                _ => return Err(bad()),
            }
        }
        if digits == 0 {
            return Err(bad());
        }
        Ok(Decimal {
            mantissa: if negative { -mantissa } else { mantissa },
            scale,
            signed,
        })
    }

    /// The value in its own unit, rounded once to `f64`.
    pub fn to_f64(self) -> f64 {
        correctly_rounded(
            self.mantissa < 0,
            u128::from(self.mantissa.unsigned_abs()),
            self.scale,
        )
    }

    /// The value converted to newtons with a single, correct rounding.
    pub fn to_newtons(self, unit: Unit) -> f64 {
        let (num, exp) = unit.newtons_exact();
        // |mantissa| < 10^18 and num < 3×10^16, so the product stays below 3×10^34 < 2^127.
        let magnitude = u128::from(self.mantissa.unsigned_abs()) * num;
        correctly_rounded(self.mantissa < 0, magnitude, self.scale + exp)
    }
}

impl fmt::Display for Decimal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.mantissa < 0 { "-" } else { "" };
        let mag = self.mantissa.unsigned_abs();
        if self.scale == 0 {
            return write!(f, "{sign}{mag}");
        }
        let pow = 10u64.pow(self.scale.min(18));
        write!(
            f,
            "{sign}{}.{:0width$}",
            mag / pow,
            mag % pow,
            width = self.scale as usize
        )
    }
}

/// `±magnitude × 10^-exp` rounded once to the nearest `f64`. Rust's float parser is correctly
/// rounded, so going through the exact decimal text gives the single rounding.
fn correctly_rounded(negative: bool, magnitude: u128, exp: u32) -> f64 {
    let text = format!("{}{}e-{}", if negative { "-" } else { "" }, magnitude, exp);
    // The text is always a valid float literal; 0.0 cannot be reached.
    text.parse::<f64>().unwrap_or(0.0)
}

/// Round `value` to the nearest multiple of `step` (half away from zero), as the gauge display does.
pub fn quantise(value: f64, step: f64) -> f64 {
    if step <= 0.0 || !step.is_finite() {
        return value;
    }
    (value / step).round() * step
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_parse_and_display_round_trip() {
        for text in [
            "0", "-18.78", "4.285", "+0.001", "-0.000", "12.", ".5", "100000",
        ] {
            let d = Decimal::parse(text).unwrap();
            let again = Decimal::parse(&d.to_string()).unwrap();
            assert_eq!(d.mantissa, again.mantissa, "{text}");
            assert_eq!(d.scale, again.scale, "{text}");
        }
        assert_eq!(Decimal::parse("-18.78").unwrap().mantissa, -1878);
        assert_eq!(Decimal::parse("-18.78").unwrap().scale, 2);
    }

    #[test]
    fn decimal_rejects_garbage() {
        for text in [
            "", "-", "+", ".", "1.2.3", "1e3", "abc", "1,5", "--1", "nan", "inf",
        ] {
            assert!(Decimal::parse(text).is_err(), "{text:?} accepted");
        }
        assert!(matches!(
            Decimal::parse("1234567890123456789"),
            Err(ReplyError::NumberTooLong {
                digits: 19,
                max: 18
            })
        ));
    }

    #[test]
    fn conversions_are_exact_to_one_rounding() {
        let one = Decimal::parse("1").unwrap();
        assert_eq!(one.to_newtons(Unit::PoundForce), 4.4482216152605);
        assert_eq!(one.to_newtons(Unit::KilogramForce), 9.80665);
        assert_eq!(one.to_newtons(Unit::GramForce), 0.00980665);
        assert_eq!(one.to_newtons(Unit::OunceForce), 4.4482216152605 / 16.0);
        assert_eq!(one.to_newtons(Unit::Millinewton), 0.001);
        assert_eq!(one.to_newtons(Unit::Kilonewton), 1000.0);
        // 16 ozF is exactly 1 lbF.
        let sixteen = Decimal::parse("16").unwrap();
        assert_eq!(
            sixteen.to_newtons(Unit::OunceForce),
            one.to_newtons(Unit::PoundForce)
        );
        // -18.78 lbF = -83.537601934592190 N exactly (18.78 × 4.4482216152605).
        let v = Decimal::parse("-18.78")
            .unwrap()
            .to_newtons(Unit::PoundForce);
        assert_eq!(v, -83.53760193459219);
        // 0.1 N printed as 100 mN is the same double as 0.1.
        assert_eq!(
            Decimal::parse("100").unwrap().to_newtons(Unit::Millinewton),
            0.1
        );
    }

    #[test]
    fn tokens_round_trip() {
        for u in Unit::ALL {
            assert_eq!(Unit::from_token(u.token()), Some(u));
            assert_eq!(
                Unit::from_token(&u.token().to_ascii_uppercase()),
                Some(u),
                "{u}"
            );
        }
        assert_eq!(Unit::from_token("furlong"), None);
    }

    #[test]
    fn quantise_rounds_to_step() {
        assert!((quantise(0.0123, 0.001) - 0.012).abs() < 1e-12);
        assert!((quantise(-0.0127, 0.001) + 0.013).abs() < 1e-12);
        assert_eq!(quantise(1.234, 0.0), 1.234);
    }
}
