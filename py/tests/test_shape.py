"""Shape from strain through the bindings (`clf_infer::ShapeTracker`), on a protocol run of the
virtual rig: the tip against the rig's true tip, the scale from the tendon's travel, errors."""

from __future__ import annotations

import numpy as np
import pytest

import clf_rig
from clf_rig import _native


@pytest.fixture(scope="module")
def run() -> dict[str, object]:
    # One repetition of cv3 at 20 Hz, seed 1 (about 90 frames).
    return _native.simulate_protocol(["cv3"], 1, 1, 20.0)


def _contact(run: dict[str, object]) -> np.ndarray:
    s_c = np.asarray(run["truth_s_c_mm"], dtype=np.float64)
    return np.where(np.asarray(run["truth_in_contact"]), s_c, np.nan)


def test_the_tip_follows_the_rig_and_the_tendon_scale_helps(run: dict[str, object]) -> None:
    strain = np.asarray(run["strain"], dtype=np.float32)
    motor = np.asarray(run["motor_mm"], dtype=np.float64)
    tracked = _native.shape_batch(strain, motor, _contact(run))
    nominal = _native.shape_batch(strain, motor, _contact(run), track_scale=False)
    n = strain.shape[0]
    p = tracked["s_mm"].shape[0]
    assert tracked["x_mm"].shape == (n, p)
    assert tracked["y_mm"].shape == (n, p)
    assert tracked["s_mm"][0] == 0.0
    assert tracked["s_mm"][-1] == pytest.approx(170.0)
    np.testing.assert_allclose(tracked["x_mm"][:, -1], tracked["tip_x_mm"])
    true_tip = np.stack([run["truth_tip_x_mm"], run["truth_tip_y_mm"]], axis=1)

    def tip_error(d: dict[str, np.ndarray]) -> np.ndarray:
        tip = np.stack([d["tip_x_mm"], d["tip_y_mm"]], axis=1)
        return np.hypot(*(tip - true_tip).T)

    err, err_nominal = tip_error(tracked), tip_error(nominal)
    # The bend reaches tens of mm at the tip; the shape stays within a few mm of it.
    assert np.abs(true_tip[:, 1]).max() > 50.0
    assert err.mean() < 2.0, err.mean()
    assert err.max() < 5.0, err.max()
    assert err.mean() < err_nominal.mean(), (err.mean(), err_nominal.mean())
    assert (nominal["scale"] == 1.0).all()
    assert abs(tracked["scale"][-1] - 1.0) > 0.01  # this run's δ is not the nominal one


def test_without_motor_positions_the_scale_stays_nominal(run: dict[str, object]) -> None:
    strain = np.asarray(run["strain"], dtype=np.float32)
    d = _native.shape_batch(strain)
    assert (d["scale"] == 1.0).all()


def test_bad_input_raises_typed_errors(run: dict[str, object]) -> None:
    strain = np.asarray(run["strain"], dtype=np.float32)
    with pytest.raises(clf_rig.ShapeError, match="motor_mm"):
        _native.shape_batch(strain, np.zeros(3))
    with pytest.raises(TypeError):
        _native.shape_batch(strain.astype(np.float64))
    with pytest.raises(clf_rig.PreprocessError, match="fiber_offset_mm"):
        _native.shape_batch(strain, params_json='{"fiber_offset_mm": -1.0}')
    with pytest.raises(clf_rig.PreprocessError, match="NaN"):
        _native.shape_batch(np.full((2, 263), np.nan, dtype=np.float32))
    with pytest.raises(clf_rig.ShapeError, match="no gauge on the robot"):
        _native.shape_batch(strain[:2], params_json='{"first_gauge_mm": 500.0}')
