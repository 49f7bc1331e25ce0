"""Mocap relabelling through the bindings, on marker frames built here by hand.

A straight manipulator lies along +x of the base frame (which is also the world frame: the base
markers sit at the default base layout); backbone markers are 12.2 mm above the centreline at
s_i = i * 170 / 9. The probe circle (radius 2 mm) touches the body (radius 7.5 mm) from +y at
arc length 100 mm, so its centre is at (100, 9.5, 0); the gauge mount carries a marker triangle
40 mm further out.
"""

from __future__ import annotations

import numpy as np
import pytest

from clf_rig import _native
from clf_rig.errors import MocapError, ShapeError

BASE = [[-20.0, -25.0, 10.0], [-20.0, 25.0, 10.0], [-50.0, 0.0, 10.0]]
MOUNT_LAYOUT = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [0.0, 0.0, 30.0]])
MOUNT_ORIGIN = np.array([100.0, 49.5, 0.0])
PROBE_CENTRE = np.array([100.0, 9.5, 0.0]) - MOUNT_ORIGIN  # in the mount frame


def _frames(n: int = 4) -> tuple[list[str], np.ndarray]:
    names = (
        [f"base_{i}" for i in (1, 2, 3)]
        + [f"cm_{i}" for i in range(1, 10)]
        + [f"mount_{i}" for i in (1, 2, 3)]
    )
    one = (
        BASE
        + [[i * 170 / 9, 0.0, 12.2] for i in range(1, 10)]
        + [list(MOUNT_ORIGIN + m) for m in MOUNT_LAYOUT]
    )
    return names, np.repeat(np.array(one)[None], n, axis=0)


def _relabel(names, pos, **kw):
    n = pos.shape[0]
    return _native.relabel(
        names,
        pos,
        list(range(n)),
        [i * 10_000_000 for i in range(n)],
        MOUNT_LAYOUT,
        PROBE_CENTRE,
        **kw,
    )


def test_contact_at_the_known_arc_length() -> None:
    names, pos = _frames()
    r = _relabel(names, pos)
    assert r["error"] == [None] * 4
    np.testing.assert_allclose(r["s_mm"], 100.0, atol=0.05)
    np.testing.assert_allclose(r["gap_mm"], 0.0, atol=0.05)
    assert r["valid"].all()
    np.testing.assert_allclose(r["location_mm"], 100.0, atol=0.05)


def test_occlusion_and_failures_per_frame() -> None:
    names, pos = _frames(3)
    pos[1, names.index("cm_5")] = np.nan  # one backbone marker occluded: still labelled
    pos[2, names.index("mount_2")] = np.nan  # a mount marker lost: this frame fails alone
    r = _relabel(names, pos)
    assert r["error"][0] is None
    assert r["error"][1] is None
    assert abs(r["s_mm"][1] - 100.0) < 0.5
    assert r["error"][2] is not None
    assert "mount_2" in r["error"][2]
    assert np.isnan(r["location_mm"][2])


def test_input_errors() -> None:
    names, pos = _frames(2)
    with pytest.raises(ShapeError, match="positions_mm"):
        _relabel(names[:-1], pos)
    with pytest.raises(TypeError, match="float64"):
        _relabel(names, pos.astype(np.float32))
    with pytest.raises(ShapeError, match="probe_centre_mm"):
        _native.relabel(names, pos, [0, 1], [0, 1], MOUNT_LAYOUT, np.zeros(2))
    with pytest.raises(MocapError, match="JSON"):
        _relabel(names, pos, config_json="{")
