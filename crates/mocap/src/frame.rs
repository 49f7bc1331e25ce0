//! Marker frames: named marker positions in mm in the motion-capture world frame.

use serde::{Deserialize, Serialize};

use crate::error::MocapError;

/// Names of the three base-mount markers, in layout order.
pub const BASE_MARKERS: [&str; 3] = ["base_1", "base_2", "base_3"];
/// Names of the three gauge-mount markers, in layout order.
pub const MOUNT_MARKERS: [&str; 3] = ["mount_1", "mount_2", "mount_3"];

/// Name of backbone marker `i` (1-based, `cm_1` nearest the base).
pub fn backbone_marker_name(i: usize) -> String {
    format!("cm_{i}")
}

/// One labelled marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Marker name without subject prefix (`cm_3`, `mount_1`, ...).
    pub name: String,
    /// Position in mm in the motion-capture world frame (NaN when occluded).
    pub position_mm: [f64; 3],
    /// True when the system did not see the marker in this frame.
    pub occluded: bool,
}

impl Marker {
    /// A visible marker.
    pub fn new(name: impl Into<String>, position_mm: [f64; 3]) -> Self {
        Self {
            name: name.into(),
            position_mm,
            occluded: false,
        }
    }

    /// An occluded marker (position NaN).
    pub fn occluded(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            position_mm: [f64::NAN; 3],
            occluded: true,
        }
    }
}

/// All markers seen at one motion-capture frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerFrame {
    /// Motion-capture frame number.
    pub frame: u64,
    /// Host time, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// The markers, in any order. Names must be unique.
    pub markers: Vec<Marker>,
}

/// What a frame says about one named marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum MarkerState {
    /// Visible, finite position.
    Seen([f64; 3]),
    /// Flagged occluded, or not in the frame at all.
    Missing,
    /// Not flagged occluded, but the position is NaN or infinite.
    NonFinite([f64; 3]),
}

impl MarkerFrame {
    /// The marker called `name`, if present (the first one if duplicated).
    pub fn get(&self, name: &str) -> Option<&Marker> {
        self.markers.iter().find(|m| m.name == name)
    }

    /// State of a named marker; a duplicated name is an error.
    pub(crate) fn state(&self, name: &str) -> Result<MarkerState, MocapError> {
        let mut found = None;
        let mut count = 0usize;
        for m in self.markers.iter().filter(|m| m.name == name) {
            count += 1;
            found = Some(m);
        }
        if count > 1 {
            return Err(MocapError::DuplicateMarker {
                name: name.to_owned(),
                count,
            });
        }
        Ok(match found {
            None => MarkerState::Missing,
            Some(m) if m.occluded => MarkerState::Missing,
            Some(m) if m.position_mm.iter().all(|v| v.is_finite()) => {
                MarkerState::Seen(m.position_mm)
            }
            Some(m) => MarkerState::NonFinite(m.position_mm),
        })
    }

    /// Position of a marker that must be present: missing and non-finite are errors.
    pub(crate) fn require(&self, name: &str) -> Result<[f64; 3], MocapError> {
        match self.state(name)? {
            MarkerState::Seen(p) => Ok(p),
            MarkerState::Missing => Err(MocapError::MissingMarker {
                name: name.to_owned(),
            }),
            MarkerState::NonFinite(position) => Err(MocapError::NonFinitePosition {
                name: name.to_owned(),
                position,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_of_markers() {
        let f = MarkerFrame {
            frame: 1,
            host_time_ns: 0,
            markers: vec![
                Marker::new("a", [1.0, 2.0, 3.0]),
                Marker::occluded("b"),
                Marker::new("c", [f64::NAN, 0.0, 0.0]),
                Marker::new("d", [0.0; 3]),
                Marker::new("d", [1.0; 3]),
            ],
        };
        assert_eq!(f.state("a").unwrap(), MarkerState::Seen([1.0, 2.0, 3.0]));
        assert_eq!(f.state("b").unwrap(), MarkerState::Missing);
        assert_eq!(f.state("zz").unwrap(), MarkerState::Missing);
        assert!(matches!(f.state("c").unwrap(), MarkerState::NonFinite(_)));
        assert!(matches!(
            f.state("d"),
            Err(MocapError::DuplicateMarker { count: 2, .. })
        ));
        assert!(matches!(
            f.require("b"),
            Err(MocapError::MissingMarker { .. })
        ));
        assert!(matches!(
            f.require("c"),
            Err(MocapError::NonFinitePosition { .. })
        ));
    }
}
