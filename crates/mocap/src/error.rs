//! Typed errors of the crate. Messages carry the numbers and names that explain them.

use std::fmt;

/// The two rigid marker triangles the code poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RigidBody {
    /// The base mount (`base_1..3`), which defines the base frame.
    Base,
    /// The force-gauge mount (`mount_1..3`), which carries the probe.
    Mount,
}

impl fmt::Display for RigidBody {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RigidBody::Base => f.write_str("base"),
            RigidBody::Mount => f.write_str("gauge mount"),
        }
    }
}

/// Everything that stops a frame from being reconstructed or labelled, or a file from being read.
#[derive(Debug, thiserror::Error)]
pub enum MocapError {
    /// A marker the computation needs is absent from the frame or flagged occluded.
    #[error("marker {name} is missing or occluded")]
    MissingMarker { name: String },
    /// A marker is not flagged occluded but its position is NaN or infinite.
    #[error(
        "marker {name} has a non-finite position {position:?} mm without being flagged occluded"
    )]
    NonFinitePosition { name: String, position: [f64; 3] },
    /// Two markers in one frame carry the same name.
    #[error("marker {name} appears {count} times in one frame")]
    DuplicateMarker { name: String, count: usize },
    /// Too many backbone markers are occluded to reconstruct the backbone.
    #[error(
        "only {present} backbone markers usable, at least {required} required (missing: {missing:?})"
    )]
    TooFewBackboneMarkers {
        present: usize,
        required: usize,
        missing: Vec<String>,
    },
    /// An inter-marker distance of a rigid triangle differs from its layout by more than the tolerance.
    #[error(
        "{body} is not rigid: |{first}-{second}| = {measured_mm:.3} mm, layout {expected_mm:.3} mm, tolerance {tolerance_mm:.3} mm"
    )]
    NonRigid {
        body: RigidBody,
        first: String,
        second: String,
        expected_mm: f64,
        measured_mm: f64,
        tolerance_mm: f64,
    },
    /// The three markers of a rigid triangle (layout or measurement) are nearly collinear.
    #[error(
        "{body} marker triangle is degenerate: area {area_mm2:.3} mm², at least {min_mm2:.3} mm² required"
    )]
    DegenerateTriangle {
        body: RigidBody,
        area_mm2: f64,
        min_mm2: f64,
    },
    /// A rigid body that should be static over a run moved (marker scatter above the limit).
    #[error(
        "{body} moved during the run: marker scatter {scatter_mm:.3} mm RMS exceeds {limit_mm:.3} mm"
    )]
    SetupMoved {
        body: RigidBody,
        scatter_mm: f64,
        limit_mm: f64,
    },
    /// A configuration value is out of its valid range.
    #[error("invalid configuration: {field} = {value}: {reason}")]
    InvalidConfig {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// The curvature fit did not converge.
    #[error(
        "backbone fit did not converge after {iterations} iterations (marker residual RMS {rms_mm:.3} mm)"
    )]
    FitDidNotConverge { iterations: usize, rms_mm: f64 },
    /// A probe calibration had too few usable frames.
    #[error(
        "probe calibration needs at least {required} usable touch frames, got {usable} of {given}"
    )]
    NotEnoughTouchFrames {
        usable: usize,
        given: usize,
        required: usize,
    },
    /// The calibration residual (scatter of the per-frame estimates) is above the limit.
    #[error("probe calibration residual RMS {rms_mm:.3} mm exceeds {limit_mm:.3} mm")]
    CalibrationResidual { rms_mm: f64, limit_mm: f64 },
    /// A frame given for calibration cannot be used.
    #[error("calibration frame {frame} is unusable: {flag:?}")]
    CalibrationFrameFlagged { frame: u64, flag: crate::flag::Flag },
    /// An arc length outside the manipulator was given.
    #[error("arc length {s_mm} mm is outside [0, {length_mm}] mm")]
    ArcLengthOutOfRange { s_mm: f64, length_mm: f64 },
    /// The estimate and truth slices of an accuracy comparison differ in length.
    #[error("accuracy comparison needs equal lengths: {estimates} estimates, {truths} truths")]
    LengthMismatch { estimates: usize, truths: usize },
    /// A Nexus CSV file has no `Trajectories` section.
    #[error("no 'Trajectories' section found in {lines} lines")]
    CsvNoTrajectories { lines: usize },
    /// A Nexus CSV header line is not what the format prescribes.
    #[error("Nexus CSV line {line}: {reason} (found {found:?})")]
    CsvHeader {
        line: usize,
        reason: &'static str,
        found: String,
    },
    /// A Nexus CSV data cell does not parse.
    #[error("Nexus CSV line {line}, column {column}: cannot parse {text:?}")]
    CsvField {
        line: usize,
        column: usize,
        text: String,
    },
    /// A marker's X, Y, Z cells are partly empty.
    #[error("Nexus CSV line {line}: marker {marker} has {empty} of 3 coordinates empty")]
    CsvPartialMarker {
        line: usize,
        marker: String,
        empty: usize,
    },
    /// A Nexus CSV data row has more cells than the header declares.
    #[error("Nexus CSV line {line}: {found} cells, header declares {expected}")]
    CsvRowLength {
        line: usize,
        expected: usize,
        found: usize,
    },
    /// Units other than millimetres.
    #[error("Nexus CSV line {line}, column {column}: unit {unit:?} is not supported (only mm)")]
    CsvUnit {
        line: usize,
        column: usize,
        unit: String,
    },
    /// Writing a CSV file failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
}
