//! Bindings of `recording`: the dataset builder (MCAP recordings -> one numpy array per column).
//!
//! Type conversion only: the samples are `recording::build_dataset`'s.

use numpy::IntoPyArray;
use numpy::PyArray1;
use numpy::ndarray::Array2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use recording::{DatasetOptions, TruthLocation};

use crate::error;

/// Build the dataset of `paths` (in order) at `rate_hz`, with contact when the gauge force is
/// at least `contact_threshold_n` and the location from the recording's `/sim/truth` topic.
///
/// Returns a dict of numpy arrays, one row per sample: `strain` `(n, gauge_count)` float32,
/// `motor_mm`, `force_n`, `contact`, `location_mm` (NaN without contact), `test_id` (str),
/// `repetition`, `time_ns` (uint64), `time_s`, `recording` (index into `sources`), plus
/// `sources` (list of str), `reports` (one dict of counters per recording) and `damage` (the
/// message of the error that stopped the read early, or None: the samples before it are kept).
/// A read that fails before its first sample raises the error instead.
#[pyfunction]
#[pyo3(signature = (paths, rate_hz = 20.0, contact_threshold_n = 0.01, gauge_count = 263,
                    first_gauge = 0, max_age_ns = 250_000_000, strain_channel = None))]
#[allow(clippy::too_many_arguments)]
fn build_dataset<'py>(
    py: Python<'py>,
    paths: Vec<std::path::PathBuf>,
    rate_hz: f64,
    contact_threshold_n: f64,
    gauge_count: usize,
    first_gauge: usize,
    max_age_ns: u64,
    strain_channel: Option<u8>,
) -> PyResult<Bound<'py, PyDict>> {
    let options = DatasetOptions {
        rate_hz,
        gauge_count,
        first_gauge,
        contact_threshold_n,
        max_age_ns,
        strain_channel,
        ..DatasetOptions::default()
    };
    let partial = py
        .detach(|| recording::build_dataset(&paths, options, Box::new(TruthLocation)))
        .map_err(error::recording)?;
    let ds = partial.value;
    // A read that stopped before the first sample has nothing to return: its error is raised.
    let damage = match partial.damage {
        Some(e) if ds.is_empty() => return Err(error::recording(e)),
        other => other,
    };
    let n = ds.len();
    let g = ds.gauge_count;
    let strain = Array2::from_shape_vec((n, g), ds.strain).map_err(|_| {
        error::DatasetError::new_err(format!(
            "dataset builder returned a strain column that is not {n} x {g}"
        ))
    })?;
    let d = PyDict::new(py);
    d.set_item("strain", strain.into_pyarray(py))?;
    d.set_item("motor_mm", PyArray1::from_vec(py, ds.motor_mm))?;
    d.set_item("force_n", PyArray1::from_vec(py, ds.force_n))?;
    d.set_item("contact", PyArray1::from_vec(py, ds.contact))?;
    d.set_item("location_mm", PyArray1::from_vec(py, ds.location_mm))?;
    d.set_item("test_id", ds.test_id)?;
    d.set_item(
        "repetition",
        PyArray1::from_vec(py, ds.repetition.into_iter().map(i64::from).collect()),
    )?;
    d.set_item("time_ns", PyArray1::from_vec(py, ds.time_ns))?;
    d.set_item("time_s", PyArray1::from_vec(py, ds.time_s))?;
    d.set_item("recording", PyArray1::from_vec(py, ds.recording))?;
    d.set_item(
        "sources",
        ds.sources
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>(),
    )?;
    let reports = ds
        .reports
        .iter()
        .map(|r| {
            let rd = PyDict::new(py);
            rd.set_item("path", r.path.display().to_string())?;
            rd.set_item("strain_frames", r.strain_frames)?;
            rd.set_item("ticks", r.ticks)?;
            rd.set_item("samples", r.samples)?;
            rd.set_item("dropped_no_motor", r.dropped_no_motor)?;
            rd.set_item("dropped_no_force", r.dropped_no_force)?;
            rd.set_item("dropped_stale_strain", r.dropped_stale_strain)?;
            rd.set_item("dropped_stale_motor", r.dropped_stale_motor)?;
            rd.set_item("dropped_stale_force", r.dropped_stale_force)?;
            rd.set_item("other_channel_frames", r.other_channel_frames)?;
            rd.set_item("strain_out_of_order", r.strain_out_of_order)?;
            rd.set_item("location_out_of_order", r.location_out_of_order)?;
            rd.set_item("contact_samples", r.contact_samples)?;
            rd.set_item("contact_without_location", r.contact_without_location)?;
            rd.set_item("damage", r.damage.clone())?;
            Ok(rd)
        })
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("reports", reports)?;
    d.set_item("damage", damage.map(|e| e.to_string()))?;
    Ok(d)
}

/// Register the recording bindings.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(build_dataset, m)?)?;
    Ok(())
}
