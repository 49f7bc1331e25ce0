from __future__ import annotations

import numpy as np
import pytest

from clf_rig import targets
from clf_rig.errors import ShapeError

GRID = targets.RegionGrid()


def test_grid_matches_the_format() -> None:
    assert GRID.width_mm == pytest.approx(2.65625)
    assert GRID.centres_mm[0] == pytest.approx(1.328125)
    assert GRID.centres_mm[-1] == pytest.approx(170.0 - 1.328125)


def test_encode_peaks_at_the_force_and_location() -> None:
    tau = targets.encode(np.array([0.05]), np.array([GRID.centres_mm[20]]), GRID, 2.65)
    assert tau.shape == (1, 64)
    assert tau.max() == pytest.approx(0.05)
    assert int(tau.argmax()) == 20
    # one region away: exp(-w^2 / (2 sigma^2))
    assert tau[0, 21] == pytest.approx(0.05 * np.exp(-(2.65625**2) / (2 * 2.65**2)))


def test_decode_round_trip_and_refinement() -> None:
    s_c = np.array([30.0, 100.7, 150.2])
    tau = targets.encode(np.array([0.02, 0.05, 0.08]), s_c, GRID, 2.65)
    dec = targets.decode(tau, GRID)
    np.testing.assert_allclose(dec.force_n, tau.max(axis=1))
    assert np.all(np.abs(dec.location_mm - s_c) <= GRID.width_mm / 2 + 1e-12)
    # the parabola through the log-free peak lands within a fraction of a region
    assert np.all(np.abs(dec.refined_location_mm - s_c) < 0.5)
    assert np.all(np.abs(dec.refined_location_mm - dec.location_mm) <= GRID.width_mm / 2)


def test_decode_ends_ties_and_flat() -> None:
    tau = np.zeros((3, 64))
    tau[0, 0] = 1.0  # end: no refinement
    tau[1, 5] = tau[1, 9] = 1.0  # tie: first index
    # row 2 all zero: argmax 0, non-negative denominator
    dec = targets.decode(tau, GRID)
    assert dec.region.tolist() == [0, 5, 0]
    np.testing.assert_allclose(dec.refined_location_mm, GRID.centres_mm[[0, 5, 0]])


def test_bad_shapes() -> None:
    with pytest.raises(ShapeError):
        targets.decode(np.zeros((2, 10)), GRID)
    with pytest.raises(ShapeError):
        targets.encode(np.zeros(2), np.zeros(3), GRID, 2.0)
    with pytest.raises(ValueError, match="finite"):
        targets.encode(np.array([0.1]), np.array([np.nan]), GRID, 2.0)
    with pytest.raises(ValueError, match="count"):
        targets.RegionGrid(0)
