//! Bindings of `recording`: the dataset builder (MCAP recordings -> one numpy array per column).
//!
//! Type conversion only: the samples are `recording::build_dataset`'s.

use numpy::IntoPyArray;
use numpy::PyArray1;
use numpy::ndarray::Array2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use recording::{DatasetOptions, LocationSource, MocapLocation, TruthLocation};

use crate::error;

/// Build the dataset of `paths` (in order) at `rate_hz`, with contact when the gauge force is
/// at least `contact_threshold_n` and the contact location from `labels`: `"truth"`, the virtual
/// rig's `/sim/truth` topic, or `"mocap"`, the `/mocap/markers` topic labelled by the mocap crate
/// (`recording::MocapLocation`) with `mocap_config_json` (a `mocap::LabelConfig` as JSON) and
/// `calibration_json` (a `mocap::ProbeCalibration`: `mount_layout_mm` `[[x, y, z]] * 3` and
/// `probe_centre_mm` `[x, y, z]`), both defaulting to the virtual rig's. A marker frame the mocap
/// crate refuses or flags invalid gives no location (NaN).
///
/// Returns a dict of numpy arrays, one row per sample: `strain` `(n, gauge_count)` float32,
/// `motor_mm`, `force_n`, `contact`, `location_mm` (NaN without contact), `test_id` (str),
/// `repetition`, `time_ns` (uint64), `time_s`, `recording` (index into `sources`), plus
/// `sources` (list of str), `reports` (one dict of counters per recording) and `damage` (the
/// message of the error that stopped the read early, or None: the samples before it are kept).
/// A read that fails before its first sample, and a recording without a topic the dataset needs
/// (`DatasetError`), raise the error instead.
#[pyfunction]
#[pyo3(signature = (paths, rate_hz = 20.0, contact_threshold_n = 0.01, gauge_count = 263,
                    first_gauge = 0, max_age_ns = 250_000_000, strain_channel = None,
                    labels = "truth", mocap_config_json = None, calibration_json = None))]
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
    labels: &str,
    mocap_config_json: Option<&str>,
    calibration_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let location = location_source(labels, mocap_config_json, calibration_json)?;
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
        .detach(|| recording::build_dataset(&paths, options, location))
        .map_err(error::recording)?;
    let ds = partial.value;
    // A read that stopped before the first sample has nothing to return: its error is raised.
    // So is a missing topic: nothing is damaged, but the samples it leaves lack a column (e.g.
    // every contact location, for a real-rig recording built with labels="truth").
    let damage = match partial.damage {
        Some(e) if ds.is_empty() => return Err(error::recording(e)),
        Some(e @ recording::RecordingError::MissingTopic { .. }) => {
            return Err(error::recording(e));
        }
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

/// The location source `labels` names, with its mocap configuration.
fn location_source(
    labels: &str,
    mocap_config_json: Option<&str>,
    calibration_json: Option<&str>,
) -> PyResult<Box<dyn LocationSource + Send>> {
    match labels {
        "truth" => {
            if mocap_config_json.is_some() || calibration_json.is_some() {
                return Err(error::DatasetError::new_err(
                    "mocap_config_json and calibration_json apply to labels=\"mocap\" only",
                ));
            }
            Ok(Box::new(TruthLocation))
        }
        "mocap" => {
            let config: mocap::LabelConfig = match mocap_config_json {
                None => mocap::LabelConfig::default(),
                Some(t) => serde_json::from_str(t).map_err(|e| {
                    error::MocapError::new_err(format!("label config is not valid JSON: {e}"))
                })?,
            };
            config.validate().map_err(error::mocap)?;
            let calibration: mocap::ProbeCalibration = match calibration_json {
                None => mocap::ProbeCalibration::default(),
                Some(t) => serde_json::from_str(t).map_err(|e| {
                    error::MocapError::new_err(format!("probe calibration is not valid JSON: {e}"))
                })?,
            };
            Ok(Box::new(MocapLocation::new(config, calibration)))
        }
        other => Err(error::DatasetError::new_err(format!(
            "labels must be \"truth\" or \"mocap\", got {other:?}"
        ))),
    }
}

/// Register the recording bindings.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(build_dataset, m)?)?;
    Ok(())
}
