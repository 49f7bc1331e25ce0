//! Bindings of `rig-sim`: the virtual rig's batch mode (whole protocol runs, no sockets, no
//! real time) as numpy columns.
//!
//! Type conversion only: the runs are `rig_sim::run_test`; this file turns its frames into one
//! array per field.

use numpy::IntoPyArray;
use numpy::PyArray1;
use numpy::ndarray::Array2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rig_sim::{BatchOptions, Frame, Rig, RigParams, TestId};

use crate::error;

/// Run the protocol (`repetitions` runs per test id) on the virtual rig, seeded.
///
/// `params_json` is a JSON object of rig parameters (missing fields take their defaults; see
/// `rig_sim::RigParams`); `rate_hz` and `repetitions` override its protocol. Returns a dict of
/// numpy arrays, one row per frame: `strain` `(n, gauges)` float32 (µε, NaN = dropout),
/// `motor_mm`, `motor_ticks`, `gauge_force_n`, `contact` (gauge reading >= the contact
/// threshold), `truth_in_contact`, `truth_s_c_mm` (NaN without contact), `design_s_mm`,
/// `truth_axial_force_n`, `test_id` (str), `repetition`, `frame_index`, `time_s`, `phase` (str),
/// `strain_missed`, and `gauge_pitch_mm` (float).
#[pyfunction]
#[pyo3(signature = (test_ids, repetitions = 3, seed = 0, rate_hz = 20.0, params_json = None))]
fn simulate_protocol<'py>(
    py: Python<'py>,
    test_ids: Vec<String>,
    repetitions: u32,
    seed: u64,
    rate_hz: f64,
    params_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut params: RigParams = match params_json {
        None => RigParams::default(),
        Some(text) => serde_json::from_str(text).map_err(|e| {
            error::SimulationError::new_err(format!("rig parameters are not valid JSON: {e}"))
        })?,
    };
    params.batch.rate_hz = rate_hz;
    params.protocol.procedure.repetitions = repetitions;
    let tests = test_ids
        .iter()
        .map(|t| t.parse::<TestId>().map_err(error::sim))
        .collect::<PyResult<Vec<_>>>()?;
    let pitch = params.fiber.pitch_mm;
    let frames: Vec<Frame> = py
        .detach(|| {
            let mut rig = Rig::new(params, seed)?;
            let mut all = Vec::new();
            for t in tests {
                all.extend(rig_sim::run_test(&mut rig, t, BatchOptions::default())?);
            }
            Ok(all)
        })
        .map_err(error::sim)?;
    let n = frames.len();
    let g = frames.first().map_or(0, |f| f.strain_ue.len());
    let mut strain = Array2::<f32>::from_elem((n, g), f32::NAN);
    for (mut row, f) in strain.rows_mut().into_iter().zip(&frames) {
        if f.strain_ue.len() != g {
            return Err(error::shape_error(
                "strain",
                &format!("({g},) per frame"),
                &[f.strain_ue.len()],
            ));
        }
        row.iter_mut().zip(&f.strain_ue).for_each(|(d, v)| *d = *v);
    }
    let col = |get: fn(&Frame) -> f64| PyArray1::from_vec(py, frames.iter().map(get).collect());
    let d = PyDict::new(py);
    d.set_item("strain", strain.into_pyarray(py))?;
    d.set_item("motor_mm", col(|f| f.motor_mm))?;
    d.set_item(
        "motor_ticks",
        PyArray1::from_vec(py, frames.iter().map(|f| f.motor_ticks).collect()),
    )?;
    d.set_item("gauge_force_n", col(|f| f.gauge_force_n))?;
    d.set_item(
        "contact",
        PyArray1::from_vec(py, frames.iter().map(|f| f.contact).collect()),
    )?;
    d.set_item(
        "truth_in_contact",
        PyArray1::from_vec(py, frames.iter().map(|f| f.truth.in_contact).collect()),
    )?;
    d.set_item("truth_s_c_mm", col(|f| f.truth.s_c_mm))?;
    d.set_item("design_s_mm", col(|f| f.truth.design_s_mm))?;
    d.set_item("truth_axial_force_n", col(|f| f.truth.axial_force_n))?;
    d.set_item("truth_tip_x_mm", col(|f| f.truth.tip_x_mm))?;
    d.set_item("truth_tip_y_mm", col(|f| f.truth.tip_y_mm))?;
    d.set_item(
        "test_id",
        frames
            .iter()
            .map(|f| f.test_id.to_string())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "repetition",
        PyArray1::from_vec(py, frames.iter().map(|f| i64::from(f.repetition)).collect()),
    )?;
    d.set_item(
        "frame_index",
        PyArray1::from_vec(py, frames.iter().map(|f| i64::from(f.index)).collect()),
    )?;
    d.set_item("time_s", col(|f| f.time_s))?;
    d.set_item(
        "phase",
        frames
            .iter()
            .map(|f| f.phase.to_string())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "strain_missed",
        PyArray1::from_vec(py, frames.iter().map(|f| f.strain_missed).collect()),
    )?;
    d.set_item("gauge_pitch_mm", pitch)?;
    Ok(d)
}

/// The virtual rig's default parameters (`rig_sim::RigParams::default()`) as a JSON object: the
/// names and types that a parameter file or an override may set.
#[pyfunction]
fn rig_params_default_json() -> PyResult<String> {
    serde_json::to_string(&RigParams::default())
        .map_err(|e| error::SimulationError::new_err(format!("rig parameters: {e}")))
}

/// Check a JSON object of rig parameters the way `simulate_protocol` reads it (missing fields
/// take their defaults) and validate every value (`RigParams::validate`): the error names the
/// first bad parameter.
#[pyfunction]
fn rig_params_validate(params_json: &str) -> PyResult<()> {
    let params: RigParams = serde_json::from_str(params_json).map_err(|e| {
        error::SimulationError::new_err(format!("rig parameters are not valid JSON: {e}"))
    })?;
    params.validate().map_err(error::sim)
}

/// Register the rig-sim bindings.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_protocol, m)?)?;
    m.add_function(wrap_pyfunction!(rig_params_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(rig_params_validate, m)?)?;
    Ok(())
}
