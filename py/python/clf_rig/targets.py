"""Region grid, Gaussian force-distribution targets and their decoding (docs/bundle-format.md).

``R`` equal regions over ``L`` mm; region ``j`` has centre ``s_j = (j + 0.5) L / R``. The
target of a frame with force ``F`` at arc length ``s_c`` is
``tau_j = F exp(-(s_j - s_c)^2 / (2 sigma^2))``.
From a predicted ``tau``: force ``max_j tau_j``, location ``s_{argmax}`` (first index on ties) and a
parabola-refined location.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from clf_rig.errors import ShapeError

PAPER_REGIONS = 64
PAPER_LENGTH_MM = 170.0


@dataclass(frozen=True)
class RegionGrid:
    """``count`` equal regions over ``length_mm`` of arc length from the base."""

    count: int = PAPER_REGIONS
    length_mm: float = PAPER_LENGTH_MM

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"region count must be >= 1, got {self.count}")
        if not (np.isfinite(self.length_mm) and self.length_mm > 0):
            raise ValueError(f"region length must be finite and > 0 mm, got {self.length_mm}")

    @property
    def width_mm(self) -> float:
        return self.length_mm / self.count

    @property
    def centres_mm(self) -> NDArray[np.float64]:
        return (np.arange(self.count, dtype=np.float64) + 0.5) * self.width_mm


def encode(
    force_n: NDArray[np.floating],
    location_mm: NDArray[np.floating],
    grid: RegionGrid,
    sigma_mm: float,
) -> NDArray[np.float64]:
    """Gaussian-encoded force distributions ``[n, R]`` for forces and contact locations ``[n]``."""
    force = np.asarray(force_n, dtype=np.float64)
    loc = np.asarray(location_mm, dtype=np.float64)
    if force.ndim != 1 or loc.shape != force.shape:
        raise ShapeError(
            f"force_n and location_mm must be 1-D of equal length, got {force.shape} and "
            f"{loc.shape}"
        )
    if not (np.isfinite(sigma_mm) and sigma_mm > 0):
        raise ValueError(f"sigma_mm must be finite and > 0, got {sigma_mm}")
    if not (np.all(np.isfinite(force)) and np.all(np.isfinite(loc))):
        raise ValueError("force_n and location_mm must be finite (select contact frames first)")
    d = grid.centres_mm[None, :] - loc[:, None]
    return force[:, None] * np.exp(-(d * d) / (2.0 * sigma_mm * sigma_mm))


@dataclass(frozen=True)
class Decoded:
    force_n: NDArray[np.float64]
    location_mm: NDArray[np.float64]
    refined_location_mm: NDArray[np.float64]
    region: NDArray[np.int64]


def decode(tau: NDArray[np.floating], grid: RegionGrid) -> Decoded:
    """Force, location and refined location of each row of ``tau`` ``[n, R]``."""
    t = np.asarray(tau, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != grid.count:
        raise ShapeError(f"tau must have shape (n, {grid.count}), got {t.shape}")
    n = t.shape[0]
    j = np.argmax(t, axis=1)  # first index on ties
    rows = np.arange(n)
    force = t[rows, j]
    centres = grid.centres_mm
    loc = centres[j]
    w = grid.width_mm
    refined = loc.copy()
    inner = (j > 0) & (j < grid.count - 1)
    if np.any(inner):
        ji = j[inner]
        ri = rows[inner]
        a = t[ri, ji - 1]
        b = t[ri, ji]
        c = t[ri, ji + 1]
        den = a - 2.0 * b + c
        ok = den < 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(ok, w * 0.5 * (a - c) / np.where(ok, den, -1.0), 0.0)
        off = np.clip(off, -w / 2.0, w / 2.0)
        refined[inner] = loc[inner] + off
    return Decoded(force_n=force, location_mm=loc, refined_location_mm=refined, region=j)
