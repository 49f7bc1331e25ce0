"""One implementation of each contract: the region grid, the Gaussian targets, the readout and the
paper's metrics are computed by ``clf_infer`` (Rust) for both the Python package and the cascade.

These tests pin two things:

- the Python API gives, to the bit (to a few ulps where numpy's ``exp`` is involved, which
  depends on the CPU), the numbers the package computed when these functions were written in
  numpy (the reference formulas below are those numpy expressions, kept as test
  oracles only), so training targets, cross-validation scores and reports do not move;
- the cascade of ``models/default`` reads its force distributions out exactly as
  ``clf_rig.targets.decode`` does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clf_rig import _native, metrics, targets
from clf_rig.errors import ShapeError

GRID = targets.RegionGrid()
MODEL = Path(__file__).resolve().parents[2] / "models" / "default"


# --- the numpy expressions the package used before (oracles) ---------------------------------


def ref_centres(grid: targets.RegionGrid) -> np.ndarray:
    return (np.arange(grid.count, dtype=np.float64) + 0.5) * (grid.length_mm / grid.count)


def ref_encode(force: np.ndarray, loc: np.ndarray, grid: targets.RegionGrid, sigma: float):
    d = ref_centres(grid)[None, :] - loc[:, None]
    return force[:, None] * np.exp(-(d * d) / (2.0 * sigma * sigma))


def ref_decode(t: np.ndarray, grid: targets.RegionGrid):
    n = t.shape[0]
    j = np.argmax(t, axis=1)
    rows = np.arange(n)
    force = t[rows, j]
    loc = ref_centres(grid)[j]
    w = grid.length_mm / grid.count
    refined = loc.copy()
    inner = (j > 0) & (j < grid.count - 1)
    if np.any(inner):
        ji, ri = j[inner], rows[inner]
        a, b, c = t[ri, ji - 1], t[ri, ji], t[ri, ji + 1]
        den = a - 2.0 * b + c
        ok = den < 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(ok, w * 0.5 * (a - c) / np.where(ok, den, -1.0), 0.0)
        refined[inner] = loc[inner] + np.clip(off, -w / 2.0, w / 2.0)
    return force, loc, refined, j


def ref_roc(y: np.ndarray, s: np.ndarray):
    pos = int(y.sum())
    neg = y.size - pos
    order = np.argsort(-s, kind="mergesort")
    s_sorted, y_sorted = s[order], y[order]
    tp, fp = np.cumsum(y_sorted), np.cumsum(~y_sorted)
    last = np.r_[np.diff(s_sorted) != 0, True]
    fpr = np.r_[0.0, fp[last] / neg]
    tpr = np.r_[0.0, tp[last] / pos]
    return fpr, tpr, float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2.0))


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


# --- targets -----------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_targets_and_readout_are_the_numpy_numbers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = targets.RegionGrid(int(rng.integers(3, 100)), float(rng.uniform(50, 300)))
    assert same_bits(grid.centres_mm, ref_centres(grid))
    n = 200
    force = rng.uniform(0.001, 0.3, n)
    loc = rng.uniform(-5.0, grid.length_mm + 5.0, n)
    sigma = float(rng.uniform(0.5, 10.0))
    tau = targets.encode(force, loc, grid, sigma)
    # The oracle's exp is numpy's, whose result depends on the CPU (its AVX-512 path differs
    # from libm by an ulp or two); the arithmetic around it is the same to the bit.
    np.testing.assert_array_max_ulp(tau, ref_encode(force, loc, grid, sigma), maxulp=4)
    # Readout of noisy predictions, of targets, and of rows with ties, flat rows and ends.
    pred = (tau + rng.normal(0, 0.01, tau.shape)).astype(np.float32).astype(np.float64)
    pred[0] = 0.0
    pred[1, :] = pred[1, 0]
    pred[2, [3, 7]] = pred[2].max() + 1.0
    pred[3, 0] = pred[3].max() + 1.0
    pred[4, -1] = pred[4].max() + 1.0
    for t in (pred, tau):
        dec = targets.decode(t, grid)
        f, lo, r, j = ref_decode(t, grid)
        assert same_bits(dec.force_n, f)
        assert same_bits(dec.location_mm, lo)
        assert same_bits(dec.refined_location_mm, r)
        assert same_bits(dec.region, j.astype(np.int64))


def test_target_errors_are_typed() -> None:
    with pytest.raises(ShapeError):
        targets.encode(np.zeros((2, 2)), np.zeros((2, 2)), GRID, 2.0)
    with pytest.raises(ValueError, match="sigma"):
        targets.encode(np.array([0.1]), np.array([1.0]), GRID, 0.0)
    with pytest.raises(ValueError, match="finite"):
        targets.decode(np.full((1, 64), np.nan), GRID)
    with pytest.raises(ValueError, match="length"):
        targets.RegionGrid(64, -1.0)
    with pytest.raises(ValueError, match="count"):
        targets.RegionGrid(-3)
    with pytest.raises(TypeError, match="float64"):
        _native.gaussian_targets(np.zeros(2, np.float32), np.zeros(2), 64, 170.0, 2.0)


# --- metrics -----------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_metrics_are_the_numpy_numbers(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 3000))
    y = rng.random(n) < rng.uniform(0.05, 0.95)
    y[0], y[1] = True, False
    # Coarse scores: many ties, as the trees give.
    s = np.round(rng.random(n) * 0.6 + 0.4 * y, int(rng.integers(1, 4)))
    fpr, tpr, auc = ref_roc(y, s)
    got_fpr, got_tpr = metrics.roc_curve(y, s)
    assert same_bits(got_fpr, fpr)
    assert same_bits(got_tpr, tpr)
    assert metrics.roc_auc(y, s) == auc
    t = rng.normal(0, 10, n) * np.exp(rng.uniform(-8, 8, n))
    p = t + rng.normal(0, 1, n)
    assert metrics.mae(t, p) == float(np.mean(np.abs(t - p)))
    pred = s >= 0.5
    tp, fp, fn = int(np.sum(y & pred)), int(np.sum(~y & pred)), int(np.sum(y & ~pred))
    assert metrics.precision(y, pred) == tp / (tp + fp)
    assert metrics.recall(y, pred) == tp / (tp + fn)
    folds = [metrics.fold_metrics(y, s, 0.5, t, p, t, p) for _ in range(3)]
    vals = np.array([f.roc_auc for f in folds] + [np.nan])
    assert metrics.mean_metrics(folds)["roc_auc"] == float(np.mean(vals[np.isfinite(vals)]))


# --- the cascade reads out with the same function --------------------------------------------


def test_the_cascade_reads_out_as_decode() -> None:
    cascade = _native.Cascade(str(MODEL), always_regress=True)
    rng = np.random.default_rng(7)
    strain = rng.normal(0, 40, (32, cascade.gauge_count)).astype(np.float32)
    motor = rng.uniform(0, 10, 32)
    est = cascade.estimate(strain, motor)
    tau = np.asarray(est["tau"], dtype=np.float64)
    assert tau.shape == (32, 64)
    dec = targets.decode(tau, GRID)
    assert same_bits(dec.force_n, np.asarray(est["force_n"], dtype=np.float64))
    assert same_bits(dec.location_mm, np.asarray(est["location_mm"], dtype=np.float64))
    assert same_bits(
        dec.refined_location_mm, np.asarray(est["refined_location_mm"], dtype=np.float64)
    )
