//! `clf_rig._native`: the Rust side of the `clf_rig` Python package.
//!
//! This crate only converts types: numpy arrays and Python objects in, calls into the core crates,
//! numpy arrays and Python objects out, and Rust errors into the exception classes of
//! [`error`]. One binding file per core crate; no protocol, physics or inference logic lives here.
//! numpy conveniences live in the plain-Python package (`py/python/clf_rig`).

mod arrays;
mod error;
mod infer;
mod mocap;
mod recording;
mod sim;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ClfError", py.get_type::<error::ClfError>())?;
    m.add("ProtocolError", py.get_type::<error::ProtocolError>())?;
    m.add("DeviceTimeout", py.get_type::<error::DeviceTimeout>())?;
    m.add("ModelError", py.get_type::<error::ModelError>())?;
    m.add("ShapeError", py.get_type::<error::ShapeError>())?;
    m.add("PreprocessError", py.get_type::<error::PreprocessError>())?;
    m.add("DatasetError", py.get_type::<error::DatasetError>())?;
    m.add("RecordingError", py.get_type::<error::RecordingError>())?;
    m.add("MocapError", py.get_type::<error::MocapError>())?;
    m.add("SimulationError", py.get_type::<error::SimulationError>())?;
    infer::register(m)?;
    sim::register(m)?;
    recording::register(m)?;
    mocap::register(m)?;
    Ok(())
}
