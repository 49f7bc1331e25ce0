//! Ball-screw units: servo ticks (4096 per output revolution) ↔ tendon travel in mm.

use crate::control_table::{MA_PER_UNIT, RPM_PER_UNIT, TICKS_PER_REV};

/// Default ball-screw lead in mm per revolution.
///
/// **An assumption**: the rig's screw is not documented. 4 mm/rev is the lead of the common
/// SFU1204 screw; set the real value in [`BallScrew::lead_mm_per_rev`] before use.
pub const DEFAULT_LEAD_MM_PER_REV: f64 = 4.0;

/// Sense of the screw: which way positive ticks move the tendon. In a configuration file:
/// `"normal"` or `"reversed"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Positive ticks pull the tendon (positive mm).
    #[default]
    Normal,
    /// Positive ticks release the tendon.
    Reversed,
}

impl Direction {
    fn sign(self) -> f64 {
        match self {
            Self::Normal => 1.0,
            Self::Reversed => -1.0,
        }
    }
}

/// Conversion between servo ticks and tendon travel (mm, positive = pulling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallScrew {
    /// Lead in mm of travel per output revolution.
    pub lead_mm_per_rev: f64,
    /// Direction.
    pub direction: Direction,
}

impl Default for BallScrew {
    fn default() -> Self {
        Self {
            lead_mm_per_rev: DEFAULT_LEAD_MM_PER_REV,
            direction: Direction::Normal,
        }
    }
}

/// Ticks per revolution as f64.
// 4096 is exact in f64.
#[allow(clippy::cast_precision_loss)]
const TICKS_PER_REV_F: f64 = TICKS_PER_REV as f64;

impl BallScrew {
    /// mm of travel per tick.
    #[must_use]
    pub fn mm_per_tick(&self) -> f64 {
        self.lead_mm_per_rev / TICKS_PER_REV_F * self.direction.sign()
    }

    /// Tendon travel (mm) of a tick offset from home.
    #[must_use]
    pub fn ticks_to_mm(&self, ticks: i64) -> f64 {
        // Tick counts are at most ±2^31: exact in f64.
        #[allow(clippy::cast_precision_loss)]
        let t = ticks as f64;
        t * self.mm_per_tick()
    }

    /// Tick offset from home for a travel in mm (rounded to the nearest tick); `None` if the
    /// lead is zero or not finite, or the result does not fit in i64.
    #[must_use]
    pub fn mm_to_ticks(&self, mm: f64) -> Option<i64> {
        let per = self.mm_per_tick();
        if per == 0.0 || !per.is_finite() || !mm.is_finite() {
            return None;
        }
        let t = (mm / per).round();
        // Range checked before the cast.
        #[allow(clippy::cast_possible_truncation)]
        (t.abs() < 9.0e15).then_some(t as i64)
    }

    /// Tendon speed (mm/s) of an output-shaft speed in rpm.
    #[must_use]
    pub fn rpm_to_mm_s(&self, rpm: f64) -> f64 {
        rpm / 60.0 * self.lead_mm_per_rev * self.direction.sign()
    }

    /// Output-shaft speed (rpm, unsigned) for a tendon speed in mm/s.
    #[must_use]
    pub fn mm_s_to_rpm(&self, mm_s: f64) -> f64 {
        (mm_s / self.lead_mm_per_rev * 60.0).abs()
    }
}

/// Present Velocity units → rpm.
#[must_use]
pub fn velocity_units_to_rpm(units: i32) -> f64 {
    f64::from(units) * RPM_PER_UNIT
}

/// Present Current units → mA.
#[must_use]
pub fn current_units_to_ma(units: i16) -> f64 {
    f64::from(units) * MA_PER_UNIT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_revolution_is_one_lead() {
        let s = BallScrew::default();
        assert!((s.ticks_to_mm(4096) - 4.0).abs() < 1e-12);
        assert_eq!(s.mm_to_ticks(4.0), Some(4096));
        assert_eq!(s.mm_to_ticks(-1.0), Some(-1024));
        let r = BallScrew {
            lead_mm_per_rev: 2.0,
            direction: Direction::Reversed,
        };
        assert!((r.ticks_to_mm(2048) + 1.0).abs() < 1e-12);
        assert_eq!(r.mm_to_ticks(1.0), Some(-2048));
        assert!((r.rpm_to_mm_s(60.0) + 2.0).abs() < 1e-12);
        assert!((r.mm_s_to_rpm(-2.0) - 60.0).abs() < 1e-12);
        let z = BallScrew {
            lead_mm_per_rev: 0.0,
            direction: Direction::Normal,
        };
        assert_eq!(z.mm_to_ticks(1.0), None);
        assert_eq!(s.mm_to_ticks(f64::NAN), None);
        assert!((velocity_units_to_rpm(100) - 22.9).abs() < 1e-9);
        assert!((current_units_to_ma(-10) + 26.9).abs() < 1e-9);
    }
}
