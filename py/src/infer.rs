//! Bindings of `clf-infer`: the bundle preprocessing on numpy arrays, the force-distribution
//! contract (region grid, Gaussian targets, readout), the paper's metrics and the Rust cascade.
//!
//! Type conversion only: every value is computed by `clf_infer`; the batch forms loop over rows
//! and call the per-frame function, releasing the GIL while they do.

use clf_infer::cascade::{CascadeConfig, MotorInput, RegressorPolicy};
use clf_infer::golden::Golden;
use clf_infer::{Regions, metrics, preprocess};
use numpy::ndarray::{Array2, Array3, Axis};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{f32_1d, f32_2d, f64_1d, f64_2d};
use crate::error::{self, ShapeError};

/// Filled rows and the mask of rows that could be filled.
type Filled<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<bool>>);

/// Linear NaN fill of one window `(G,)` float32; raises `PreprocessError` when it cannot.
#[pyfunction]
#[pyo3(signature = (frame, max_nan_fraction))]
fn fill_nan<'py>(
    py: Python<'py>,
    frame: &Bound<'py, PyAny>,
    max_nan_fraction: f64,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let frame = f32_1d(frame, "frame")?;
    let v = frame.as_array().to_vec();
    let (out, _) = py
        .detach(|| preprocess::fill_nan_linear(&v, max_nan_fraction))
        .map_err(error::preprocess)?;
    Ok(PyArray1::from_vec(py, out))
}

/// NaN fill of each row of `(n, G)` float32. Returns `(filled, ok)`: rows that cannot be filled
/// have `ok[i] = False` and are left NaN.
#[pyfunction]
#[pyo3(signature = (strain, max_nan_fraction))]
fn fill_nan_batch<'py>(
    py: Python<'py>,
    strain: &Bound<'py, PyAny>,
    max_nan_fraction: f64,
) -> PyResult<Filled<'py>> {
    let strain = f32_2d(strain, "strain")?;
    let x = strain.as_array().to_owned();
    let (out, ok) = py.detach(|| {
        let mut out = Array2::<f32>::from_elem(x.dim(), f32::NAN);
        let mut ok = Vec::with_capacity(x.nrows());
        let mut row = vec![0.0f32; x.ncols()];
        for (src, mut dst) in x.axis_iter(Axis(0)).zip(out.axis_iter_mut(Axis(0))) {
            row.iter_mut().zip(src.iter()).for_each(|(r, s)| *r = *s);
            let mut filled = vec![0.0f32; row.len()];
            let good =
                preprocess::fill_nan_linear_into(&row, max_nan_fraction, &mut filled).is_ok();
            if good {
                dst.iter_mut().zip(filled).for_each(|(d, f)| *d = f);
            }
            ok.push(good);
        }
        (out, ok)
    });
    Ok((out.into_pyarray(py), PyArray1::from_vec(py, ok)))
}

/// Segment-mean downsample of one filled window `(G,)` float32 to `(dim,)` float64.
#[pyfunction]
#[pyo3(signature = (filled, dim))]
fn gb_features<'py>(
    py: Python<'py>,
    filled: &Bound<'py, PyAny>,
    dim: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let filled = f32_1d(filled, "filled")?;
    let v = filled.as_array().to_vec();
    let out = py
        .detach(|| preprocess::segment_mean(&v, dim))
        .map_err(error::preprocess)?;
    Ok(PyArray1::from_vec(py, out))
}

/// Segment-mean downsample of each row of `(n, G)` float32 to `(n, dim)` float64.
#[pyfunction]
#[pyo3(signature = (filled, dim))]
fn gb_features_batch<'py>(
    py: Python<'py>,
    filled: &Bound<'py, PyAny>,
    dim: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let filled = f32_2d(filled, "filled")?;
    let x = filled.as_array().to_owned();
    let out = py
        .detach(|| {
            let mut out = Array2::<f64>::zeros((x.nrows(), dim));
            let mut row = vec![0.0f32; x.ncols()];
            let mut feat = vec![0.0f64; dim];
            for (src, mut dst) in x.axis_iter(Axis(0)).zip(out.axis_iter_mut(Axis(0))) {
                row.iter_mut().zip(src.iter()).for_each(|(r, s)| *r = *s);
                preprocess::segment_mean_into(&row, &mut feat)?;
                dst.iter_mut().zip(&feat).for_each(|(d, f)| *d = *f);
            }
            Ok(out)
        })
        .map_err(error::preprocess)?;
    Ok(out.into_pyarray(py))
}

/// Normalised CNN inputs of filled rows `(n, G)` float32 and motor positions `(n,)` float64:
/// strain `(n, 1, G)` float32 and motor `(n, 1)` float32.
#[pyfunction]
#[pyo3(signature = (filled, motor_mm, strain_mean, strain_std, motor_mean_mm, motor_std_mm))]
#[allow(clippy::type_complexity)]
fn cnn_input_batch<'py>(
    py: Python<'py>,
    filled: &Bound<'py, PyAny>,
    motor_mm: &Bound<'py, PyAny>,
    strain_mean: &Bound<'py, PyAny>,
    strain_std: &Bound<'py, PyAny>,
    motor_mean_mm: f64,
    motor_std_mm: f64,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray2<f32>>)> {
    let filled = f32_2d(filled, "filled")?;
    let motor = f64_1d(motor_mm, "motor_mm")?;
    let mean = f64_1d(strain_mean, "strain_mean")?.as_array().to_vec();
    let std = f64_1d(strain_std, "strain_std")?.as_array().to_vec();
    let x = filled.as_array().to_owned();
    let m = motor.as_array().to_vec();
    if m.len() != x.nrows() {
        return Err(error::shape_error(
            "motor_mm",
            &format!("({},)", x.nrows()),
            &[m.len()],
        ));
    }
    let (xs, xm) = py
        .detach(|| {
            let (n, g) = x.dim();
            let mut xs = Array3::<f32>::zeros((n, 1, g));
            let mut xm = Array2::<f32>::zeros((n, 1));
            let mut row = vec![0.0f32; g];
            let mut norm = vec![0.0f32; g];
            for (i, src) in x.axis_iter(Axis(0)).enumerate() {
                row.iter_mut().zip(src.iter()).for_each(|(r, s)| *r = *s);
                preprocess::normalise_into(&row, &mean, &std, &mut norm)?;
                xs.index_axis_mut(Axis(0), i)
                    .iter_mut()
                    .zip(&norm)
                    .for_each(|(d, v)| *d = *v);
                if let (Some(slot), Some(mm)) = (xm.get_mut((i, 0)), m.get(i)) {
                    *slot = preprocess::normalise_motor(*mm, motor_mean_mm, motor_std_mm);
                }
            }
            Ok((xs, xm))
        })
        .map_err(error::preprocess)?;
    Ok((xs.into_pyarray(py), xm.into_pyarray(py)))
}

/// Shapes of the backbone from strain frames `(n, G)` float32 (gauge 0 at the parameters'
/// `first_gauge_mm`), in order, by `clf_infer::ShapeTracker`: with `motor_mm` `(n,)` float64
/// (tendon travel, NaN = unknown) and `track_scale`, the strain scale is measured against the
/// tendon's travel; `contact_mm` `(n,)` float64 (NaN = no contact) bridges the contact's
/// imprint. `params_json` overrides fields of `ShapeParams` (JSON object). Returns a dict:
/// `s_mm` `(P,)`, `x_mm`, `y_mm`, `curvature_per_m` `(n, P)`, `tip_x_mm`, `tip_y_mm`,
/// `tip_angle_deg`, `axial_ue`, `scale` `(n,)`, all float64.
#[pyfunction]
#[pyo3(signature = (strain, motor_mm = None, contact_mm = None, params_json = None, track_scale = true))]
fn shape_batch<'py>(
    py: Python<'py>,
    strain: &Bound<'py, PyAny>,
    motor_mm: Option<&Bound<'py, PyAny>>,
    contact_mm: Option<&Bound<'py, PyAny>>,
    params_json: Option<&str>,
    track_scale: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let strain = f32_2d(strain, "strain")?;
    let x = strain.as_array().to_owned();
    let n = x.nrows();
    let column = |a: Option<&Bound<'py, PyAny>>, name: &str| -> PyResult<Vec<f64>> {
        match a {
            None => Ok(vec![f64::NAN; n]),
            Some(a) => {
                let v = f64_1d(a, name)?.as_array().to_vec();
                if v.len() == n {
                    Ok(v)
                } else {
                    Err(error::shape_error(name, &format!("({n},)"), &[v.len()]))
                }
            }
        }
    };
    let motor = column(motor_mm, "motor_mm")?;
    let contact = column(contact_mm, "contact_mm")?;
    let params: clf_infer::ShapeParams = match params_json {
        Some(j) => serde_json::from_str(j)
            .map_err(|e| error::PreprocessError::new_err(format!("shape parameters: {e}")))?,
        None => clf_infer::ShapeParams::default(),
    };
    let kinematics = track_scale.then(clf_infer::TendonKinematics::default);
    let shapes = py
        .detach(|| {
            let mut tracker = clf_infer::ShapeTracker::new(params, kinematics)?;
            let mut row = vec![0.0f32; x.ncols()];
            let mut out = Vec::with_capacity(n);
            for (i, src) in x.axis_iter(Axis(0)).enumerate() {
                row.iter_mut().zip(src.iter()).for_each(|(r, s)| *r = *s);
                let m = motor.get(i).copied().filter(|v| v.is_finite());
                let c = contact.get(i).copied().filter(|v| v.is_finite());
                let shape = tracker.update(&row, m, c)?;
                out.push((shape, tracker.scale()));
            }
            Ok(out)
        })
        .map_err(error::shape_from_strain)?;
    let p = shapes.first().map_or(0, |(s, _)| s.s_mm.len());
    let mut xs = Array2::<f64>::from_elem((n, p), f64::NAN);
    let mut ys = xs.clone();
    let mut ks = xs.clone();
    for (i, (s, _)) in shapes.iter().enumerate() {
        if s.s_mm.len() != p {
            return Err(error::shape_error(
                "shape points",
                &format!("({p},)"),
                &[s.s_mm.len()],
            ));
        }
        for (dst, src) in [
            (&mut xs, &s.x_mm),
            (&mut ys, &s.y_mm),
            (&mut ks, &s.curvature_per_m),
        ] {
            dst.index_axis_mut(Axis(0), i)
                .iter_mut()
                .zip(src)
                .for_each(|(d, v)| *d = *v);
        }
    }
    let col = |f: fn(&(clf_infer::Shape, f64)) -> f64| {
        PyArray1::from_vec(py, shapes.iter().map(f).collect())
    };
    let d = PyDict::new(py);
    d.set_item(
        "s_mm",
        PyArray1::from_vec(
            py,
            shapes
                .first()
                .map(|(s, _)| s.s_mm.clone())
                .unwrap_or_default(),
        ),
    )?;
    d.set_item("x_mm", xs.into_pyarray(py))?;
    d.set_item("y_mm", ys.into_pyarray(py))?;
    d.set_item("curvature_per_m", ks.into_pyarray(py))?;
    d.set_item("tip_x_mm", col(|(s, _)| s.tip().0))?;
    d.set_item("tip_y_mm", col(|(s, _)| s.tip().1))?;
    d.set_item("tip_angle_deg", col(|(s, _)| s.tip_angle_deg()))?;
    d.set_item("axial_ue", col(|(s, _)| s.axial_ue))?;
    d.set_item("scale", col(|(_, k)| *k))?;
    Ok(d)
}

/// A model bundle loaded and validated by `clf-infer`, run by the Rust cascade.
#[pyclass(module = "clf_rig._native", name = "Cascade", unsendable)]
struct PyCascade {
    inner: clf_infer::Cascade,
    golden_json: String,
}

#[pymethods]
impl PyCascade {
    /// Load and validate the bundle folder `path` (every file against `SHA256SUMS`, the
    /// golden cases run: a bundle that fails one is refused). `always_regress` runs the CNN-FiLM on every
    /// frame (offline evaluation) instead of only on contact.
    #[new]
    #[pyo3(signature = (path, always_regress = false))]
    fn new(path: std::path::PathBuf, always_regress: bool) -> PyResult<Self> {
        let bundle = clf_infer::Bundle::load(&path).map_err(error::bundle)?;
        let golden_json = bundle.golden_json.clone();
        let config = CascadeConfig {
            regressor: if always_regress {
                RegressorPolicy::Always
            } else {
                RegressorPolicy::OnContact
            },
            ..CascadeConfig::default()
        };
        Ok(Self {
            inner: clf_infer::Cascade::from_bundle(bundle, config).map_err(error::bundle)?,
            golden_json,
        })
    }

    /// Number of gauges of the bundle's window.
    #[getter]
    fn gauge_count(&self) -> usize {
        self.inner.manifest().preprocessing.gauge_count
    }

    /// Estimates for frames `(n, gauges)` float32 (whole measurements; the bundle's window is
    /// taken) and motor positions `(n,)` float64 (NaN = missing). Returns a dict of arrays:
    /// `contact_probability`, `contact`, `force_n`, `location_mm`, `refined_location_mm`
    /// (NaN where the regressor did not run), `tau` `(n, R)` float32 (NaN likewise).
    #[pyo3(signature = (strain, motor_mm))]
    fn estimate<'py>(
        &mut self,
        py: Python<'py>,
        strain: &Bound<'py, PyAny>,
        motor_mm: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let strain = f32_2d(strain, "strain")?;
        let motor = f64_1d(motor_mm, "motor_mm")?;
        let x = strain.as_array().to_owned();
        let m = motor.as_array().to_vec();
        let n = x.nrows();
        if m.len() != n {
            return Err(error::shape_error(
                "motor_mm",
                &format!("({n},)"),
                &[m.len()],
            ));
        }
        let regions = self.inner.manifest().regions.count;
        let mut prob = Vec::with_capacity(n);
        let mut contact = Vec::with_capacity(n);
        let mut force = Vec::with_capacity(n);
        let mut loc = Vec::with_capacity(n);
        let mut refined = Vec::with_capacity(n);
        let mut tau = Array2::<f32>::from_elem((n, regions), f32::NAN);
        let mut row = vec![0.0f32; x.ncols()];
        for (i, src) in x.axis_iter(Axis(0)).enumerate() {
            row.iter_mut().zip(src.iter()).for_each(|(r, s)| *r = *s);
            let mi = m.get(i).copied().unwrap_or(f64::NAN);
            let motor = if mi.is_finite() {
                MotorInput::Measured(mi)
            } else {
                MotorInput::Missing
            };
            let est = self.inner.estimate(&row, motor).map_err(error::estimate)?;
            prob.push(est.contact_probability);
            contact.push(est.contact);
            force.push(est.force_n.unwrap_or(f64::NAN));
            loc.push(est.location_mm.unwrap_or(f64::NAN));
            refined.push(est.refined_location_mm.unwrap_or(f64::NAN));
            if let Some(t) = est.tau {
                if t.len() != regions {
                    return Err(ShapeError::new_err(format!(
                        "regressor returned {} regions, the bundle has {regions}",
                        t.len()
                    )));
                }
                tau.index_axis_mut(Axis(0), i)
                    .iter_mut()
                    .zip(t)
                    .for_each(|(d, v)| *d = v);
            }
        }
        let d = PyDict::new(py);
        d.set_item("contact_probability", PyArray1::from_vec(py, prob))?;
        d.set_item("contact", PyArray1::from_vec(py, contact))?;
        d.set_item("force_n", PyArray1::from_vec(py, force))?;
        d.set_item("location_mm", PyArray1::from_vec(py, loc))?;
        d.set_item("refined_location_mm", PyArray1::from_vec(py, refined))?;
        d.set_item("tau", tau.into_pyarray(py))?;
        Ok(d)
    }

    /// Check the bundle's own `golden.json` with this cascade. Returns a dict: `cases`,
    /// `max_feature_error`, `max_probability_error`, `max_tau_error`, `max_force_error`,
    /// `max_location_error_mm`, `failures` (list of str), `passed` (bool).
    fn verify_golden<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let golden = Golden::from_json(&self.golden_json).map_err(error::golden)?;
        let r = golden.verify(&mut self.inner).map_err(error::golden)?;
        let d = PyDict::new(py);
        d.set_item("cases", r.cases)?;
        d.set_item("max_feature_error", r.max_feature_error)?;
        d.set_item("max_probability_error", r.max_probability_error)?;
        d.set_item("max_tau_error", r.max_tau_error)?;
        d.set_item("max_force_error", r.max_force_error)?;
        d.set_item("max_location_error_mm", r.max_location_error_mm)?;
        d.set_item("passed", r.passed())?;
        d.set_item("failures", r.failures)?;
        Ok(d)
    }
}

/// The region grid of `count` regions over `length_mm`, checked.
fn regions(count: i64, length_mm: f64) -> PyResult<Regions> {
    let count = usize::try_from(count).map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(format!("region count must be >= 1, got {count}"))
    })?;
    Regions::new(count, length_mm).map_err(error::targets)
}

/// Centres `(count,)` float64 of the region grid, mm from the base (`clf_infer::targets`).
#[pyfunction]
#[pyo3(signature = (count, length_mm))]
fn region_centres<'py>(
    py: Python<'py>,
    count: i64,
    length_mm: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    Ok(PyArray1::from_vec(
        py,
        regions(count, length_mm)?.centres_mm(),
    ))
}

/// Gaussian force targets `(n, count)` float64 of forces and locations `(n,)` float64.
#[pyfunction]
#[pyo3(signature = (force_n, location_mm, count, length_mm, sigma_mm))]
fn gaussian_targets<'py>(
    py: Python<'py>,
    force_n: &Bound<'py, PyAny>,
    location_mm: &Bound<'py, PyAny>,
    count: i64,
    length_mm: f64,
    sigma_mm: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let grid = regions(count, length_mm)?;
    let force = f64_1d(force_n, "force_n")?.as_array().to_vec();
    let loc = f64_1d(location_mm, "location_mm")?.as_array().to_vec();
    let n = force.len();
    let tau = py
        .detach(|| grid.encode(&force, &loc, sigma_mm))
        .map_err(error::targets)?;
    let tau = Array2::from_shape_vec((n, grid.count), tau)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    Ok(tau.into_pyarray(py))
}

/// Force, location, refined location `(n,)` float64 and region `(n,)` int64 of each row of
/// `tau` `(n, count)` float64.
type Decoded<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
);

/// The readout of each row of `tau` (`clf_infer::targets::Regions::readout`).
#[pyfunction]
#[pyo3(signature = (tau, count, length_mm))]
fn readout_batch<'py>(
    py: Python<'py>,
    tau: &Bound<'py, PyAny>,
    count: i64,
    length_mm: f64,
) -> PyResult<Decoded<'py>> {
    let grid = regions(count, length_mm)?;
    let tau = f64_2d(tau, "tau")?;
    let t = tau.as_array();
    if t.ncols() != grid.count {
        return Err(error::shape_error(
            "tau",
            &format!("(n, {})", grid.count),
            t.shape(),
        ));
    }
    let flat: Vec<f64> = t.iter().copied().collect();
    let rows = py.detach(|| grid.decode(&flat)).map_err(error::targets)?;
    let force: Vec<f64> = rows.iter().map(|r| r.force_n).collect();
    let loc: Vec<f64> = rows.iter().map(|r| r.location_mm).collect();
    let refined: Vec<f64> = rows.iter().map(|r| r.refined_location_mm).collect();
    let region: Vec<i64> = rows
        .iter()
        .map(|r| i64::try_from(r.region).unwrap_or(i64::MAX))
        .collect();
    Ok((
        PyArray1::from_vec(py, force),
        PyArray1::from_vec(py, loc),
        PyArray1::from_vec(py, refined),
        PyArray1::from_vec(py, region),
    ))
}

fn bools<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<Vec<bool>> {
    let a: numpy::PyReadonlyArray1<'py, bool> = obj.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(format!(
            "argument '{arg}': expected a 1-D numpy array of dtype bool"
        ))
    })?;
    Ok(a.as_array().to_vec())
}

/// The ROC curve `(fpr, tpr)` of bool labels and float64 scores, or `None` with one class.
#[pyfunction]
#[pyo3(signature = (labels, scores))]
#[allow(clippy::type_complexity)]
fn roc_curve<'py>(
    py: Python<'py>,
    labels: &Bound<'py, PyAny>,
    scores: &Bound<'py, PyAny>,
) -> PyResult<Option<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)>> {
    let y = bools(labels, "labels")?;
    let s = f64_1d(scores, "scores")?.as_array().to_vec();
    let curve = metrics::roc_curve(&y, &s).map_err(error::metrics)?;
    Ok(curve.map(|(f, t)| (PyArray1::from_vec(py, f), PyArray1::from_vec(py, t))))
}

/// ROC-AUC of bool labels and float64 scores; `None` with one class.
#[pyfunction]
#[pyo3(signature = (labels, scores))]
fn roc_auc(labels: &Bound<'_, PyAny>, scores: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    let y = bools(labels, "labels")?;
    let s = f64_1d(scores, "scores")?.as_array().to_vec();
    metrics::roc_auc(&y, &s).map_err(error::metrics)
}

/// `(precision, recall)` of paired bool decisions; each `None` when undefined.
#[pyfunction]
#[pyo3(signature = (truth, predicted))]
fn precision_recall(
    truth: &Bound<'_, PyAny>,
    predicted: &Bound<'_, PyAny>,
) -> PyResult<(Option<f64>, Option<f64>)> {
    let t = bools(truth, "truth")?;
    let p = bools(predicted, "predicted")?;
    let c = metrics::Confusion::from_pairs(&t, &p).map_err(error::metrics)?;
    Ok((c.precision(), c.recall()))
}

/// Mean absolute error of float64 arrays; `None` when empty.
#[pyfunction]
#[pyo3(signature = (truth, predicted))]
fn mae(truth: &Bound<'_, PyAny>, predicted: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    let t = f64_1d(truth, "truth")?.as_array().to_vec();
    let p = f64_1d(predicted, "predicted")?.as_array().to_vec();
    metrics::mae(&t, &p).map_err(error::metrics)
}

/// Mean of the finite values of a float64 array; `None` when there is none.
#[pyfunction]
#[pyo3(signature = (values))]
fn mean_of_finite(values: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    let v = f64_1d(values, "values")?.as_array().to_vec();
    Ok(metrics::mean_of_finite(&v))
}

/// Register the clf-infer bindings.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fill_nan, m)?)?;
    m.add_function(wrap_pyfunction!(fill_nan_batch, m)?)?;
    m.add_function(wrap_pyfunction!(gb_features, m)?)?;
    m.add_function(wrap_pyfunction!(gb_features_batch, m)?)?;
    m.add_function(wrap_pyfunction!(cnn_input_batch, m)?)?;
    m.add_function(wrap_pyfunction!(shape_batch, m)?)?;
    m.add_function(wrap_pyfunction!(region_centres, m)?)?;
    m.add_function(wrap_pyfunction!(gaussian_targets, m)?)?;
    m.add_function(wrap_pyfunction!(readout_batch, m)?)?;
    m.add_function(wrap_pyfunction!(roc_curve, m)?)?;
    m.add_function(wrap_pyfunction!(roc_auc, m)?)?;
    m.add_function(wrap_pyfunction!(precision_recall, m)?)?;
    m.add_function(wrap_pyfunction!(mae, m)?)?;
    m.add_function(wrap_pyfunction!(mean_of_finite, m)?)?;
    m.add_class::<PyCascade>()?;
    Ok(())
}
