//! The Python exception hierarchy of clf-rig and the mapping of every Rust error onto it.
//!
//! `ClfError` is the root; each subclass names a kind of failure a caller can handle
//! (`except clf_rig.ShapeError`), so no caller has to match message text. Rust error enums are
//! mapped variant by variant into these classes in the `From` impls below (one block per core
//! crate), keeping the Rust message, which carries the numbers.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyTypeError};
use pyo3::prelude::*;

create_exception!(
    clf_rig,
    ClfError,
    PyException,
    "Root of every error raised by clf-rig."
);
create_exception!(
    clf_rig,
    ProtocolError,
    ClfError,
    "A device protocol (OMSP, Dynamixel 2.0, GCL2) frame could not be decoded or was refused."
);
create_exception!(
    clf_rig,
    DeviceTimeout,
    ClfError,
    "A device did not answer in time."
);
create_exception!(
    clf_rig,
    ModelError,
    ClfError,
    "A model bundle is invalid (manifest, hashes, tree ensemble, ONNX graph) or failed to run."
);
create_exception!(
    clf_rig,
    ShapeError,
    ClfError,
    "An array has the wrong shape or length for the operation."
);
create_exception!(
    clf_rig,
    PreprocessError,
    ClfError,
    "A strain frame cannot be preprocessed (too many NaN gauges, none finite, bad parameters)."
);
create_exception!(
    clf_rig,
    DatasetError,
    ClfError,
    "A dataset cannot be built from the given recordings (missing topics, no samples, ...)."
);
create_exception!(
    clf_rig,
    RecordingError,
    ClfError,
    "An MCAP recording cannot be read or written (I/O, schema, CDR payload)."
);
create_exception!(
    clf_rig,
    MocapError,
    ClfError,
    "A motion-capture frame cannot be used (missing or occluded markers, bad calibration)."
);
create_exception!(
    clf_rig,
    SimulationError,
    ClfError,
    "The virtual rig refused its configuration or its solver failed."
);

/// Shape error naming the argument and both shapes.
pub fn shape_error(arg: &str, expected: &str, got: &[usize]) -> PyErr {
    ShapeError::new_err(format!(
        "argument '{arg}': expected shape {expected}, got {got:?}"
    ))
}

/// Type error naming the argument and both dtypes (rust-numpy never converts dtypes).
pub fn dtype_error(arg: &str, expected: &str, got: &str) -> PyErr {
    PyTypeError::new_err(format!(
        "argument '{arg}': expected a numpy array of dtype {expected}, got dtype {got} \
         (convert with np.asarray(x, dtype=np.{expected}))"
    ))
}

// --- clf-infer ------------------------------------------------------------------------------

/// `clf_infer::ShapeError` (shape from strain), variant by variant: bad parameters and frames
/// without a finite gauge cannot be processed; a frame with no gauge on the robot has the
/// wrong layout.
pub fn shape_from_strain(e: clf_infer::ShapeError) -> PyErr {
    use clf_infer::ShapeError as E;
    let msg = e.to_string();
    match e {
        E::Parameter { .. } | E::AllNan => PreprocessError::new_err(msg),
        E::NoGauge { .. } => ShapeError::new_err(msg),
    }
}

/// `clf_infer::PreprocessError`, variant by variant.
pub fn preprocess(e: clf_infer::PreprocessError) -> PyErr {
    use clf_infer::PreprocessError as E;
    let msg = e.to_string();
    match e {
        E::FrameTooShort { .. } | E::EmptyWindow | E::LengthMismatch { .. } => {
            ShapeError::new_err(msg)
        }
        E::BadDownsampleDim { .. } => ShapeError::new_err(msg),
        E::TooManyNan { .. } | E::AllNan { .. } => PreprocessError::new_err(msg),
    }
}

/// `clf_infer::TargetsError`, variant by variant (a bad value is Python's `ValueError`).
pub fn targets(e: clf_infer::TargetsError) -> PyErr {
    use clf_infer::TargetsError as E;
    let msg = e.to_string();
    match e {
        E::Length { .. } => ShapeError::new_err(msg),
        E::RegionCount(_)
        | E::RegionLength(_)
        | E::Sigma(_)
        | E::NonFiniteSample { .. }
        | E::NonFiniteTau { .. } => pyo3::exceptions::PyValueError::new_err(msg),
    }
}

/// `clf_infer::metrics::MetricsError`, variant by variant.
pub fn metrics(e: clf_infer::metrics::MetricsError) -> PyErr {
    use clf_infer::metrics::MetricsError as E;
    let msg = e.to_string();
    match e {
        E::Length { .. } => ShapeError::new_err(msg),
        E::NonFiniteScore { .. } | E::NonFiniteError { .. } => {
            pyo3::exceptions::PyValueError::new_err(msg)
        }
    }
}

/// `clf_infer::TreeError`, variant by variant.
pub fn trees(e: clf_infer::TreeError) -> PyErr {
    use clf_infer::TreeError as E;
    let msg = e.to_string();
    match e {
        E::Json(_) | E::Field { .. } | E::Malformed { .. } => ModelError::new_err(msg),
        E::FeatureCount { .. } => ShapeError::new_err(msg),
        E::NanFeature { .. } => PreprocessError::new_err(msg),
    }
}

/// `clf_infer::RegressorError`, variant by variant.
pub fn regressor(e: clf_infer::RegressorError) -> PyErr {
    use clf_infer::RegressorError as E;
    let msg = e.to_string();
    match e {
        E::Decode { .. }
        | E::ExternalData { .. }
        | E::MissingTensor { .. }
        | E::TensorMismatch { .. }
        | E::Prepare { .. }
        | E::Run { .. }
        | E::NonFinite { .. } => ModelError::new_err(msg),
        E::InputLength { .. } => ShapeError::new_err(msg),
    }
}

/// `clf_infer::BundleError`, variant by variant.
pub fn bundle(e: clf_infer::BundleError) -> PyErr {
    use clf_infer::BundleError as E;
    let msg = e.to_string();
    match e {
        E::Io { .. }
        | E::Json { .. }
        | E::Field { .. }
        | E::HashMismatch { .. }
        | E::FileOutsideBundle { .. }
        | E::Checksums { .. }
        | E::Unlisted { .. }
        | E::Missing { .. }
        | E::NotAFile { .. }
        | E::TooManyFiles
        | E::Golden { .. }
        | E::GoldenCase { .. }
        | E::Trees { .. }
        | E::Regressor(_) => ModelError::new_err(msg),
    }
}

/// `clf_infer::EstimateError`, by its source.
pub fn estimate(e: clf_infer::EstimateError) -> PyErr {
    use clf_infer::EstimateError as E;
    match e {
        E::Preprocess(p) => preprocess(p),
        E::Classifier(t) => trees(t),
        E::Regressor(r) => regressor(r),
    }
}

/// `clf_infer::GoldenError`, variant by variant (a failing case keeps its name).
pub fn golden(e: clf_infer::GoldenError) -> PyErr {
    use clf_infer::GoldenError as E;
    let msg = e.to_string();
    match e {
        E::Json(_) | E::Field { .. } => ModelError::new_err(msg),
        E::Estimate { source, .. } => {
            let inner = estimate(*source);
            Python::attach(|py| {
                let t = inner.get_type(py);
                PyErr::from_type(t, msg)
            })
        }
    }
}

// --- rig-sim --------------------------------------------------------------------------------

/// `rig_sim::SimError`, variant by variant. An error of one protocol run carries the run as
/// attributes of the `SimulationError`: `test_id` (str) and `repetition` (int).
pub fn sim(e: rig_sim::SimError) -> PyErr {
    use rig_sim::SimError as E;
    let msg = e.to_string();
    let run = match e {
        E::InRun {
            test_id,
            repetition,
            ..
        }
        | E::StopForceNotReached {
            test_id,
            repetition,
            ..
        }
        | E::ProtocolAborted {
            test_id,
            repetition,
            ..
        } => Some((test_id, repetition)),
        E::InvalidParameter { .. }
        | E::UnknownTestId(_)
        | E::NoConvergence { .. }
        | E::ContactOffRod { .. } => None,
    };
    let err = SimulationError::new_err(msg);
    let Some((test_id, repetition)) = run else {
        return err;
    };
    Python::attach(|py| {
        let value = err.value(py);
        match (
            value.setattr("test_id", test_id),
            value.setattr("repetition", repetition),
        ) {
            (Ok(()), Ok(())) => err,
            (Err(e), _) | (_, Err(e)) => e,
        }
    })
}

// --- recording ------------------------------------------------------------------------------

/// `recording::RecordingError`, variant by variant.
pub fn recording(e: recording::RecordingError) -> PyErr {
    use recording::RecordingError as E;
    let msg = e.to_string();
    match e {
        E::Io { .. }
        | E::Mcap { .. }
        | E::Damaged { .. }
        | E::NotMcap { .. }
        | E::UnknownSchema { .. }
        | E::UnsupportedEncoding { .. }
        | E::Decode { .. }
        | E::UnknownChannel { .. }
        | E::NothingRecoverable { .. }
        | E::Parquet { .. } => RecordingError::new_err(msg),
        E::MissingTopic { .. } | E::InvalidOption { .. } => DatasetError::new_err(msg),
        E::GaugePitchMismatch { .. } => DatasetError::new_err(msg),
        E::GaugeCountMismatch { .. } | E::RaggedDataset { .. } => ShapeError::new_err(msg),
    }
}

// --- mocap ----------------------------------------------------------------------------------

/// `mocap::MocapError`, variant by variant.
pub fn mocap(e: mocap::MocapError) -> PyErr {
    use mocap::MocapError as E;
    let msg = e.to_string();
    match e {
        E::MissingMarker { .. }
        | E::NonFinitePosition { .. }
        | E::DuplicateMarker { .. }
        | E::TooFewBackboneMarkers { .. }
        | E::NonRigid { .. }
        | E::DegenerateTriangle { .. }
        | E::SetupMoved { .. }
        | E::InvalidConfig { .. }
        | E::FitDidNotConverge { .. }
        | E::NotEnoughTouchFrames { .. }
        | E::CalibrationResidual { .. }
        | E::CalibrationFrameFlagged { .. }
        | E::ArcLengthOutOfRange { .. } => MocapError::new_err(msg),
        E::LengthMismatch { .. } => ShapeError::new_err(msg),
        E::CsvNoTrajectories { .. }
        | E::CsvHeader { .. }
        | E::CsvField { .. }
        | E::CsvPartialMarker { .. }
        | E::CsvRowLength { .. }
        | E::CsvUnit { .. }
        | E::Io { .. } => RecordingError::new_err(msg),
    }
}
