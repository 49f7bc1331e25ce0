"""Strain preprocessing, through the Rust implementation in ``clf-infer`` (docs/bundle-format.md).

Every piece of strain handling that the cascade does at run time (NaN fill, segment-mean
downsample for the trees, normalisation of the CNN input) is computed here by the same Rust code
that ``clf-rig infer`` runs, so a bundle never depends on two implementations agreeing. This module
only checks and converts arrays; it never computes a feature itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import _native
from clf_rig.errors import ClfError, ShapeError


@dataclass(frozen=True)
class NormStats:
    """Normalisation of the CNN inputs, fitted on the training frames (``bundle.json``)."""

    strain_mean: NDArray[np.float64]
    strain_std: NDArray[np.float64]
    motor_mean_mm: float
    motor_std_mm: float

    @classmethod
    def fit(cls, filled: NDArray[np.float32], motor_mm: NDArray[np.float64]) -> NormStats:
        """Per-gauge mean and standard deviation of filled strain; the same for motor position.

        A standard deviation below 1e-6 (a constant gauge) is replaced by 1 so that every std in
        the bundle is finite and > 0, as the reader requires.
        """
        x = np.asarray(filled, dtype=np.float64)
        m = np.asarray(motor_mm, dtype=np.float64)
        if x.ndim != 2 or m.shape != (x.shape[0],) or x.shape[0] < 2:
            raise ShapeError(
                f"NormStats.fit needs filled strain (n >= 2, gauges) and motor (n,), got "
                f"{x.shape} and {m.shape}"
            )
        sd = x.std(axis=0)
        sd = np.where(sd > 1e-6, sd, 1.0)
        msd = float(m.std())
        return cls(x.mean(axis=0), sd, float(m.mean()), msd if msd > 1e-9 else 1.0)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["strain_mean"] = [float(v) for v in self.strain_mean]
        d["strain_std"] = [float(v) for v in self.strain_std]
        return d


def _native_fn(name: str) -> Any:
    fn = getattr(_native, name, None)
    if fn is None:
        raise ClfError(
            f"clf_rig._native has no {name!r}: this build lacks the clf-infer preprocessing "
            "binding (rebuild the package from a tree that contains crates/clf-infer)"
        )
    return fn


def _strain2d(strain: NDArray, name: str = "strain") -> NDArray[np.float32]:
    a = np.asarray(strain)
    if a.dtype != np.float32:
        raise TypeError(
            f"{name}: expected dtype float32 (µε as the interrogator sends it), got {a.dtype}; "
            f"convert with np.asarray({name}, dtype=np.float32)"
        )
    if a.ndim != 2:
        raise ShapeError(f"{name}: expected shape (frames, gauges), got {a.shape}")
    return np.ascontiguousarray(a)


def fill_nan(
    strain: NDArray[np.float32], max_nan_fraction: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Linear NaN fill of each frame ``[n, G]``; returns the filled frames and a row mask.

    A row with more than ``max_nan_fraction`` NaN gauges (or none finite) cannot be filled: its
    mask entry is False and its row is left NaN. Use :func:`fill_nan_frame` to get the error.
    """
    s = _strain2d(strain)
    return _native_fn("fill_nan_batch")(s, float(max_nan_fraction))


def fill_nan_frame(frame: NDArray[np.float32], max_nan_fraction: float) -> NDArray[np.float32]:
    """Linear NaN fill of one frame ``[G]``; raises :class:`PreprocessError` when it cannot."""
    a = np.asarray(frame)
    if a.dtype != np.float32:
        raise TypeError(f"frame: expected dtype float32, got {a.dtype}")
    if a.ndim != 1:
        raise ShapeError(f"frame: expected shape (gauges,), got {a.shape}")
    return _native_fn("fill_nan")(np.ascontiguousarray(a), float(max_nan_fraction))


def gb_features(filled: NDArray[np.float32], dim: int) -> NDArray[np.float64]:
    """Segment-mean downsample ``[n, G] -> [n, dim]`` (f64) of filled frames."""
    s = _strain2d(filled, "filled")
    if not 1 <= int(dim) <= s.shape[1]:
        raise ShapeError(f"downsample dimension must be in 1..={s.shape[1]}, got {dim}")
    return _native_fn("gb_features_batch")(s, int(dim))


def cnn_input(
    filled: NDArray[np.float32], motor_mm: NDArray[np.float64], stats: NormStats
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Normalised CNN inputs: strain ``[n, 1, G]`` f32 and motor ``[n, 1]`` f32."""
    s = _strain2d(filled, "filled")
    m = np.asarray(motor_mm)
    if m.dtype != np.float64:
        raise TypeError(f"motor_mm: expected dtype float64, got {m.dtype}")
    if m.shape != (s.shape[0],):
        raise ShapeError(f"motor_mm: expected shape ({s.shape[0]},), got {m.shape}")
    g = s.shape[1]
    if stats.strain_mean.shape != (g,) or stats.strain_std.shape != (g,):
        raise ShapeError(
            f"normalisation has {stats.strain_mean.shape} means and {stats.strain_std.shape} "
            f"stds for {g} gauges"
        )
    return _native_fn("cnn_input_batch")(
        s,
        np.ascontiguousarray(m),
        np.ascontiguousarray(stats.strain_mean, dtype=np.float64),
        np.ascontiguousarray(stats.strain_std, dtype=np.float64),
        float(stats.motor_mean_mm),
        float(stats.motor_std_mm),
    )


def available() -> bool:
    """True when this build carries the clf-infer preprocessing binding."""
    return all(
        hasattr(_native, n) for n in ("fill_nan_batch", "gb_features_batch", "cnn_input_batch")
    )
