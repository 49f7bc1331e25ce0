"""The preprocessing bindings: hand-checked values, NaN handling, shapes, dtypes, error types.

Identity with the Rust cascade's own preprocessing is shown in test_end_to_end.py (the golden
features computed here are compared with those the cascade computes: difference exactly 0).
"""

from __future__ import annotations

import numpy as np
import pytest

from clf_rig import _native, preprocess
from clf_rig.errors import ClfError, PreprocessError, ShapeError
from clf_rig.preprocess import NormStats

NAN = np.nan


def f32(*v: float) -> np.ndarray:
    return np.array(v, dtype=np.float32)


def test_linear_fill_interior_and_edges() -> None:
    out = preprocess.fill_nan_frame(f32(NAN, 2, NAN, NAN, 8, NAN), 0.9)
    np.testing.assert_array_equal(out, f32(2, 2, 4, 6, 8, 8))
    assert out.dtype == np.float32


def test_fill_is_the_f64_interpolation_rounded_once() -> None:
    a, b = np.float32(0.1), np.float32(0.7)
    out = preprocess.fill_nan_frame(f32(a, NAN, NAN, b), 0.5)
    t = np.array([1 / 3, 2 / 3])
    want = (np.float64(a) + (np.float64(b) - np.float64(a)) * t).astype(np.float32)
    np.testing.assert_array_equal(out[1:3], want)


def test_nan_limits() -> None:
    with pytest.raises(PreprocessError, match="2 of 4 gauges are NaN"):
        preprocess.fill_nan_frame(f32(1, NAN, NAN, 2), 0.25)
    with pytest.raises(PreprocessError, match="all 3"):
        preprocess.fill_nan_frame(f32(NAN, NAN, NAN), 1.0)
    filled, ok = preprocess.fill_nan(np.array([[1, NAN, 3], [NAN, NAN, NAN]], np.float32), 0.5)
    assert ok.tolist() == [True, False]
    np.testing.assert_array_equal(filled[0], f32(1, 2, 3))
    assert np.isnan(filled[1]).all()
    # +-inf counts as missing too
    np.testing.assert_array_equal(preprocess.fill_nan_frame(f32(1, np.inf, 3), 0.5), f32(1, 2, 3))


def test_segment_means() -> None:
    x = np.arange(10, dtype=np.float32)[None, :]
    np.testing.assert_array_equal(preprocess.gb_features(x, 3), [[1.0, 4.0, 7.5]])
    np.testing.assert_array_equal(preprocess.gb_features(x, 10), x.astype(np.float64))
    np.testing.assert_array_equal(preprocess.gb_features(x, 1), [[4.5]])
    rng = np.random.default_rng(0)
    y = rng.normal(0, 300, (5, 263)).astype(np.float32)
    batch = preprocess.gb_features(y, 32)
    single = np.stack([_native.gb_features(r, 32) for r in y])
    np.testing.assert_array_equal(batch, single)
    assert batch.dtype == np.float64
    with pytest.raises(ShapeError, match=r"1..=10"):
        preprocess.gb_features(x, 11)
    with pytest.raises(ShapeError, match=r"outside 1\.\.=10"):
        _native.gb_features_batch(x, 0)


def test_cnn_input() -> None:
    filled = np.array([[1, 2, 3], [4, 5, 6]], np.float32)
    st = NormStats(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 4.0]), 5.0, 2.0)
    xs, xm = preprocess.cnn_input(filled, np.array([5.0, 6.0]), st)
    assert xs.shape == (2, 1, 3)
    assert xm.shape == (2, 1)
    assert xs.dtype == xm.dtype == np.float32
    np.testing.assert_array_equal(xs[:, 0], np.array([[0, 0, 0], [3, 1.5, 0.75]], np.float32))
    np.testing.assert_array_equal(xm[:, 0], f32(0, 0.5))
    with pytest.raises(ShapeError, match="motor_mm"):
        preprocess.cnn_input(filled, np.array([5.0]), st)
    with pytest.raises(ShapeError, match="gauges"):
        preprocess.cnn_input(filled[:, :2], np.array([5.0, 6.0]), st)


@pytest.mark.parametrize("fn", ["fill_nan_batch", "gb_features_batch"])
def test_native_refuses_wrong_dtype_and_shape(fn: str) -> None:
    f = getattr(_native, fn)
    arg = 0.5 if fn == "fill_nan_batch" else 2
    with pytest.raises(
        TypeError, match="expected a numpy array of dtype float32, got dtype float64"
    ):
        f(np.zeros((2, 4)), arg)
    with pytest.raises(ShapeError, match=r"expected shape \(n, m\), got \[4\]"):
        f(np.zeros(4, np.float32), arg)
    with pytest.raises(TypeError, match="expected a numpy array, got list"):
        f([[1.0, 2.0]], arg)


def test_python_layer_names_the_conversion() -> None:
    with pytest.raises(TypeError, match="float32"):
        preprocess.fill_nan(np.zeros((2, 4)), 0.2)
    with pytest.raises(ShapeError):
        preprocess.fill_nan(np.zeros(4, np.float32), 0.2)
    with pytest.raises(TypeError, match="float64"):
        preprocess.cnn_input(
            np.zeros((1, 3), np.float32),
            np.zeros(1, np.float32),
            NormStats(np.zeros(3), np.ones(3), 0.0, 1.0),
        )


def test_non_contiguous_input_is_accepted() -> None:
    x = np.arange(40, dtype=np.float32).reshape(4, 10)[:, ::2]
    np.testing.assert_array_equal(
        preprocess.gb_features(x, 5), preprocess.gb_features(np.ascontiguousarray(x), 5)
    )


def test_errors_are_clf_errors() -> None:
    assert issubclass(PreprocessError, ClfError)
    assert preprocess.available()


def test_norm_stats() -> None:
    x = np.array([[1, 5], [3, 5]], np.float32)
    st = NormStats.fit(x, np.array([1.0, 3.0]))
    np.testing.assert_array_equal(st.strain_mean, [2.0, 5.0])
    np.testing.assert_array_equal(st.strain_std, [1.0, 1.0])  # constant gauge -> 1
    assert st.motor_mean_mm == 2.0
    assert st.motor_std_mm == 1.0
