"""Region grid, Gaussian force-distribution targets and their decoding (docs/bundle-format.md).

``R`` equal regions over ``L`` mm; region ``j`` has centre ``s_j = (j + 0.5) L / R``. The
target of a frame with force ``F`` at arc length ``s_c`` is
``tau_j = F exp(-(s_j - s_c)^2 / (2 sigma^2))``.
From a predicted ``tau``: force ``max_j tau_j``, location ``s_{argmax}`` (first index on ties) and a
parabola-refined location.

Computed by ``clf_infer::targets`` through the bindings, the code the cascade reads its
estimates out with: this module checks and converts arrays and computes nothing itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from clf_rig import _native
from clf_rig.errors import ShapeError

PAPER_REGIONS = 64
PAPER_LENGTH_MM = 170.0


@dataclass(frozen=True)
class RegionGrid:
    """``count`` equal regions over ``length_mm`` of arc length from the base."""

    count: int = PAPER_REGIONS
    length_mm: float = PAPER_LENGTH_MM

    def __post_init__(self) -> None:
        # The grid's own check (ValueError naming the bad value).
        _native.region_centres(int(self.count), float(self.length_mm))

    @property
    def width_mm(self) -> float:
        return self.length_mm / self.count

    @property
    def centres_mm(self) -> NDArray[np.float64]:
        return _native.region_centres(int(self.count), float(self.length_mm))


def encode(
    force_n: NDArray[np.floating],
    location_mm: NDArray[np.floating],
    grid: RegionGrid,
    sigma_mm: float,
) -> NDArray[np.float64]:
    """Gaussian-encoded force distributions ``[n, R]`` for forces and contact locations ``[n]``."""
    force = np.ascontiguousarray(force_n, dtype=np.float64)
    loc = np.ascontiguousarray(location_mm, dtype=np.float64)
    if force.ndim != 1 or loc.shape != force.shape:
        raise ShapeError(
            f"force_n and location_mm must be 1-D of equal length, got {force.shape} and "
            f"{loc.shape}"
        )
    return _native.gaussian_targets(
        force, loc, int(grid.count), float(grid.length_mm), float(sigma_mm)
    )


@dataclass(frozen=True)
class Decoded:
    force_n: NDArray[np.float64]
    location_mm: NDArray[np.float64]
    refined_location_mm: NDArray[np.float64]
    region: NDArray[np.int64]


def decode(tau: NDArray[np.floating], grid: RegionGrid) -> Decoded:
    """Force, location and refined location of each row of ``tau`` ``[n, R]``."""
    t = np.ascontiguousarray(tau, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != grid.count:
        raise ShapeError(f"tau must have shape (n, {grid.count}), got {t.shape}")
    force, loc, refined, region = _native.readout_batch(t, int(grid.count), float(grid.length_mm))
    return Decoded(force_n=force, location_mm=loc, refined_location_mm=refined, region=region)
