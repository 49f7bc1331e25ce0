//! The Python exception hierarchy of clf-rig and the mapping of every Rust error onto it.
//!
//! `ClfError` is the root; each subclass names a kind of failure a caller can handle
//! (`except clf_rig.ShapeError`), so no caller has to match message text. Rust error enums are
//! mapped variant by variant into these classes in the `From` impls below (one block per core
//! crate), keeping the Rust message, which carries the numbers.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyTypeError};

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
