//! Flags attached to a reconstructed or labelled frame.

use serde::{Deserialize, Serialize};

/// How much a flag matters for the contact label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Severity {
    /// The label is still computed and trusted; the flag says what was worked around.
    Warning,
    /// The label must not be used (`FrameLabel::location_mm` returns `None`).
    Invalid,
}

/// Something noteworthy about a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Flag {
    /// A backbone marker was occluded or absent; the curve was fitted without it (the
    /// curvature-smoothness term bridges the gap; beyond the last seen marker the fitted
    /// curvature is extrapolated linearly).
    BackboneMarkerMissing { name: String },
    /// A marker had a NaN/infinite position without being flagged occluded; it was treated as
    /// missing.
    NonFiniteMarker { name: String },
    /// In-plane marker residual RMS of the backbone fit above the tolerance (wrong layout,
    /// swapped labels, a marker knocked off).
    BackboneFitPoor { rms_mm: f64, tolerance_mm: f64 },
    /// The backbone markers leave the bending plane by more than the tolerance (out-of-plane
    /// bending or a tilted base layout): the planar reconstruction does not hold.
    BackboneOutOfPlane { rms_mm: f64, tolerance_mm: f64 },
    /// The probe is farther than the tolerance from the body surface: no contact, or a wrong
    /// calibration.
    ProbeFar { gap_mm: f64, tolerance_mm: f64 },
    /// The probe circle overlaps the body by more than the tolerance: wrong calibration or
    /// geometry.
    ProbePenetrates { gap_mm: f64, tolerance_mm: f64 },
    /// The probe centre is farther from the bending plane than the tolerance.
    ProbeOutOfPlane { offset_mm: f64, tolerance_mm: f64 },
    /// The contact lies distal to the last visible backbone marker by more than the tolerance
    /// (tip markers occluded): the curve there is extrapolated, not measured.
    ContactBeyondMarkers {
        s_mm: f64,
        last_seen_mm: f64,
        tolerance_mm: f64,
    },
    /// The closest centreline point is the base or the tip: the probe is not beside the body.
    ContactAtEnd { s_mm: f64 },
}

impl Flag {
    /// Whether the flag invalidates the contact label.
    pub fn severity(&self) -> Severity {
        match self {
            Flag::BackboneMarkerMissing { .. } | Flag::NonFiniteMarker { .. } => Severity::Warning,
            Flag::BackboneFitPoor { .. }
            | Flag::BackboneOutOfPlane { .. }
            | Flag::ProbeFar { .. }
            | Flag::ProbePenetrates { .. }
            | Flag::ProbeOutOfPlane { .. }
            | Flag::ContactBeyondMarkers { .. }
            | Flag::ContactAtEnd { .. } => Severity::Invalid,
        }
    }
}
