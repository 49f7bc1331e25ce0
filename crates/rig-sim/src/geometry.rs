//! Test ids, bending sides and the placement of the probe by the jig.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::rod::{Obstacle, Rod, free_shape_at_tip_angle};

/// Which side the probe is on, i.e. which tendon bends the rod into it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Side {
    /// `cv`: bending toward +y, the fiber reads tensile (paper: "convex").
    Convex,
    /// `cc`: bending toward −y, the fiber reads compressive (paper: "concave").
    Concave,
}

impl Side {
    /// Bending direction b = ±1 (sign of the curvature).
    pub fn sign(self) -> f64 {
        match self {
            Side::Convex => 1.0,
            Side::Concave => -1.0,
        }
    }
    fn prefix(self) -> &'static str {
        match self {
            Side::Convex => "cv",
            Side::Concave => "cc",
        }
    }
}

/// A test id: side and jig location 1..=8 (base to tip).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct TestId {
    side: Side,
    location: u8,
}

impl TestId {
    /// Build a test id; `location` must be 1..=8.
    pub fn new(side: Side, location: u8) -> Result<Self, SimError> {
        if (1..=8).contains(&location) {
            Ok(Self { side, location })
        } else {
            Err(SimError::UnknownTestId(format!(
                "{}{location}",
                side.prefix()
            )))
        }
    }
    /// All 16 test ids: cv1..cv8 then cc1..cc8.
    pub fn all() -> Vec<TestId> {
        let mut v = Vec::with_capacity(16);
        for side in [Side::Convex, Side::Concave] {
            for location in 1..=8 {
                v.push(Self { side, location });
            }
        }
        v
    }
    /// The side.
    pub fn side(self) -> Side {
        self.side
    }
    /// Jig location 1..=8.
    pub fn location(self) -> u8 {
        self.location
    }
    /// Zero-based jig index 0..=7.
    pub fn index(self) -> usize {
        usize::from(self.location - 1)
    }
}

impl fmt::Display for TestId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.side.prefix(), self.location)
    }
}

impl FromStr for TestId {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        let side = if t.starts_with("cv") {
            Side::Convex
        } else if t.starts_with("cc") {
            Side::Concave
        } else {
            return Err(SimError::UnknownTestId(s.to_owned()));
        };
        let location: u8 = t
            .get(2..)
            .and_then(|n| n.parse().ok())
            .ok_or_else(|| SimError::UnknownTestId(s.to_owned()))?;
        Self::new(side, location).map_err(|_| SimError::UnknownTestId(s.to_owned()))
    }
}

impl TryFrom<String> for TestId {
    type Error = SimError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<TestId> for String {
    fn from(t: TestId) -> Self {
        t.to_string()
    }
}

/// Where the jig puts the probe for one setup (physics.md 2.7, placement recipe).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Design contact arc length s_k, mm (the location label of the paper).
    pub design_s_mm: f64,
    /// Probe centre, mm, base frame.
    pub centre_mm: [f64; 2],
    /// Unit gauge axis (compression direction), base frame.
    pub axis: [f64; 2],
    /// Free tip angle at onset, rad.
    pub onset_tip_angle: f64,
}

impl Placement {
    /// Place the probe on the free shape of `rod` at tip angle `onset_tip_angle` (rad), touching
    /// at arc length `s_mm`, on the concave side of a bend in direction `side`, with the gauge
    /// axis tilted by `contact_angle` (rad) from the contact normal.
    pub fn on_free_shape(
        rod: &Rod,
        side: Side,
        offset_m: f64,
        s_mm: f64,
        onset_tip_angle: f64,
        reach_m: f64,
        contact_angle: f64,
    ) -> Self {
        let b = side.sign();
        let shape = free_shape_at_tip_angle(rod, b, offset_m, b * onset_tip_angle);
        let h = rod.cell_length();
        let s = s_mm * 1e-3;
        let p = shape.point_at(s, h);
        let th = shape.theta_at(s, h);
        // Normal toward the centre of curvature (the concave side): b·(−sin θ, cos θ).
        let n = [-b * th.sin(), b * th.cos()];
        let centre = [p[0] + reach_m * n[0], p[1] + reach_m * n[1]];
        let (sa, ca) = (b * contact_angle).sin_cos();
        let axis = [n[0] * ca - n[1] * sa, n[0] * sa + n[1] * ca];
        Self {
            design_s_mm: s_mm,
            centre_mm: [centre[0] * 1e3, centre[1] * 1e3],
            axis,
            onset_tip_angle,
        }
    }

    /// The obstacle the solver uses.
    pub fn obstacle(&self, reach_m: f64, compliance_m_per_n: f64) -> Obstacle {
        Obstacle {
            centre: [self.centre_mm[0] * 1e-3, self.centre_mm[1] * 1e-3],
            reach: reach_m,
            axis: self.axis,
            compliance: compliance_m_per_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_ids_round_trip_and_reject_bad_input() {
        let all = TestId::all();
        assert_eq!(all.len(), 16);
        for t in &all {
            let back: TestId = t.to_string().parse().unwrap();
            assert_eq!(*t, back);
        }
        assert_eq!("CV3".parse::<TestId>().unwrap().location(), 3);
        for bad in ["cv0", "cv9", "cx1", "cc", "", "cv1x", "cc-1"] {
            assert!(
                matches!(bad.parse::<TestId>(), Err(SimError::UnknownTestId(_))),
                "{bad}"
            );
        }
        let json = serde_json::to_string(&all[9]).unwrap();
        assert_eq!(json, "\"cc2\"");
        assert!(serde_json::from_str::<TestId>("\"cv10\"").is_err());
    }
}
