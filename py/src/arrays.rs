//! numpy argument extraction with errors that name the argument, the expected and the actual
//! dtype or shape (rust-numpy alone raises a bare `TypeError` and never converts dtypes).

use numpy::{
    PyArrayDescrMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::error::{dtype_error, shape_error};

fn untyped<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<Bound<'py, PyUntypedArray>> {
    obj.cast::<PyUntypedArray>().cloned().map_err(|_| {
        let got = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".to_owned());
        pyo3::exceptions::PyTypeError::new_err(format!(
            "argument '{arg}': expected a numpy array, got {got}"
        ))
    })
}

fn check<'py>(
    obj: &Bound<'py, PyAny>,
    arg: &str,
    ndim: usize,
    dtype: &str,
    shape_text: &str,
) -> PyResult<()> {
    let arr = untyped(obj, arg)?;
    let got_dtype = arr.dtype().str()?.to_string();
    let kind_ok = {
        let d = arr.dtype();
        match dtype {
            "float32" => d.is_equiv_to(&numpy::dtype::<f32>(obj.py())),
            "float64" => d.is_equiv_to(&numpy::dtype::<f64>(obj.py())),
            _ => false,
        }
    };
    if !kind_ok {
        return Err(dtype_error(arg, dtype, &got_dtype));
    }
    if arr.ndim() != ndim {
        return Err(shape_error(arg, shape_text, arr.shape()));
    }
    Ok(())
}

/// A 1-D float32 array.
pub fn f32_1d<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray1<'py, f32>> {
    check(obj, arg, 1, "float32", "(n,)")?;
    obj.extract()
}

/// A 2-D float32 array.
pub fn f32_2d<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray2<'py, f32>> {
    check(obj, arg, 2, "float32", "(n, m)")?;
    obj.extract()
}

/// A 1-D float64 array.
pub fn f64_1d<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray1<'py, f64>> {
    check(obj, arg, 1, "float64", "(n,)")?;
    obj.extract()
}

/// A 2-D float64 array.
pub fn f64_2d<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray2<'py, f64>> {
    check(obj, arg, 2, "float64", "(n, m)")?;
    obj.extract()
}

/// A 3-D float64 array.
pub fn f64_3d<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray3<'py, f64>> {
    check(obj, arg, 3, "float64", "(n, m, k)")?;
    obj.extract()
}
