//! Bindings of `mocap`: relabelling a run's marker frames with a probe calibration.
//!
//! Type conversion only: every label is `mocap::relabel`'s.

use mocap::{LabelConfig, Marker, MarkerFrame, ProbeCalibration};
use numpy::{PyArray1, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{f64_1d, f64_2d, f64_3d};
use crate::error;

/// Contact locations of marker frames.
///
/// `names` (m marker names: `base_1..3`, `cm_1..9`, `mount_1..3`), `positions_mm` `(n, m, 3)`
/// float64 in the motion-capture world frame (NaN = occluded), `frame` and `host_time_ns`
/// `(n,)` sequences of integers, the probe calibration (`mount_layout_mm` `(3, 3)` and
/// `probe_centre_mm` `(3,)` float64, mount frame) and optionally `config_json` (a
/// `mocap::LabelConfig` as JSON; default geometry and tolerances otherwise).
///
/// Returns a dict of arrays, one entry per frame: `location_mm` (the contact arc length where the
/// label is valid, else NaN), `s_mm` and `gap_mm` (closest approach, NaN where the frame failed),
/// `valid`, `backbone_rms_mm`, `flags` (list of lists of str) and `error` (str or None).
#[pyfunction]
#[pyo3(signature = (names, positions_mm, frame, host_time_ns, mount_layout_mm, probe_centre_mm,
                    config_json = None))]
#[allow(clippy::too_many_arguments)]
fn relabel<'py>(
    py: Python<'py>,
    names: Vec<String>,
    positions_mm: &Bound<'py, PyAny>,
    frame: Vec<u64>,
    host_time_ns: Vec<u64>,
    mount_layout_mm: &Bound<'py, PyAny>,
    probe_centre_mm: &Bound<'py, PyAny>,
    config_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let pos: PyReadonlyArray3<'py, f64> = f64_3d(positions_mm, "positions_mm")?;
    let shape = pos.shape().to_vec();
    let n = frame.len();
    if shape.get(1) != Some(&names.len()) || shape.get(2) != Some(&3) || shape.first() != Some(&n) {
        return Err(error::shape_error(
            "positions_mm",
            &format!("({n}, {}, 3) (frames, names, xyz)", names.len()),
            &shape,
        ));
    }
    if host_time_ns.len() != n {
        return Err(error::shape_error(
            "host_time_ns",
            &format!("({n},)"),
            &[host_time_ns.len()],
        ));
    }
    let layout = f64_2d(mount_layout_mm, "mount_layout_mm")?;
    let layout = layout.as_array();
    if layout.shape() != [3, 3] {
        return Err(error::shape_error(
            "mount_layout_mm",
            "(3, 3)",
            layout.shape(),
        ));
    }
    let centre = f64_1d(probe_centre_mm, "probe_centre_mm")?
        .as_array()
        .to_vec();
    let centre: [f64; 3] = centre
        .try_into()
        .map_err(|v: Vec<f64>| error::shape_error("probe_centre_mm", "(3,)", &[v.len()]))?;
    let mut mount = [[0.0; 3]; 3];
    for (i, row) in mount.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = layout[[i, j]];
        }
    }
    let calibration = ProbeCalibration {
        mount_layout_mm: mount,
        probe_centre_mm: centre,
    };
    let config: LabelConfig = match config_json {
        None => LabelConfig::default(),
        Some(t) => serde_json::from_str(t).map_err(|e| {
            error::MocapError::new_err(format!("label config is not valid JSON: {e}"))
        })?,
    };
    config.validate().map_err(error::mocap)?;
    let p = pos.as_array();
    let frames: Vec<MarkerFrame> = (0..n)
        .map(|i| MarkerFrame {
            frame: frame[i],
            host_time_ns: host_time_ns[i],
            markers: names
                .iter()
                .enumerate()
                .map(|(k, name)| {
                    let xyz = [p[[i, k, 0]], p[[i, k, 1]], p[[i, k, 2]]];
                    if xyz.iter().all(|v| v.is_nan()) {
                        Marker::occluded(name.clone())
                    } else {
                        Marker::new(name.clone(), xyz)
                    }
                })
                .collect(),
        })
        .collect();
    let labels = py.detach(|| mocap::relabel(&frames, &config, &calibration));
    let mut location = Vec::with_capacity(n);
    let mut s = Vec::with_capacity(n);
    let mut gap = Vec::with_capacity(n);
    let mut valid = Vec::with_capacity(n);
    let mut rms = Vec::with_capacity(n);
    let mut flags = Vec::with_capacity(n);
    let mut errors = Vec::with_capacity(n);
    for l in labels {
        match l {
            Ok(l) => {
                location.push(l.location_mm().unwrap_or(f64::NAN));
                s.push(l.contact.s_mm);
                gap.push(l.contact.gap_mm);
                valid.push(l.is_valid());
                rms.push(l.backbone_rms_mm);
                flags.push(l.flags.iter().map(|f| format!("{f:?}")).collect::<Vec<_>>());
                errors.push(None);
            }
            Err(e) => {
                location.push(f64::NAN);
                s.push(f64::NAN);
                gap.push(f64::NAN);
                valid.push(false);
                rms.push(f64::NAN);
                flags.push(Vec::new());
                errors.push(Some(e.to_string()));
            }
        }
    }
    let d = PyDict::new(py);
    d.set_item("location_mm", PyArray1::from_vec(py, location))?;
    d.set_item("s_mm", PyArray1::from_vec(py, s))?;
    d.set_item("gap_mm", PyArray1::from_vec(py, gap))?;
    d.set_item("valid", PyArray1::from_vec(py, valid))?;
    d.set_item("backbone_rms_mm", PyArray1::from_vec(py, rms))?;
    d.set_item("flags", flags)?;
    d.set_item("error", errors)?;
    Ok(d)
}

/// Register the mocap bindings.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(relabel, m)?)?;
    Ok(())
}
