"""Evaluation metrics of the paper (section III-C), in plain numpy.

Contact classification: ROC-AUC (threshold-free), recall ``TP / (TP + FN)`` and precision
``TP / (TP + FP)`` at the bundle's threshold. Force and localisation: mean absolute error.
An undefined value (ROC-AUC of a single-class fold, precision with no predicted contact, recall
with no true contact, MAE of no samples) is NaN, never a silent 0 or 1; means over folds skip NaN
and say how many folds they used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from clf_rig.errors import ShapeError


def _labels(y: NDArray, name: str) -> NDArray[np.bool_]:
    a = np.asarray(y)
    if a.ndim != 1:
        raise ShapeError(f"{name} must be 1-D, got shape {a.shape}")
    if a.dtype == np.bool_:
        return a
    if not np.all(np.isin(a, (0, 1))):
        raise ValueError(f"{name} must hold only 0/1 (or bool) labels")
    return a.astype(bool)


def _pair(a: NDArray, b: NDArray, na: str, nb: str) -> None:
    if np.shape(a) != np.shape(b):
        raise ShapeError(f"{na} and {nb} differ in shape: {np.shape(a)} vs {np.shape(b)}")


def roc_curve(y_true: NDArray, score: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """False- and true-positive rates as the threshold sweeps down through the scores.

    Points are at each distinct score (ties form one step), starting at (0, 0) and ending at (1, 1).
    """
    y = _labels(y_true, "y_true")
    s = np.asarray(score, dtype=np.float64)
    _pair(y, s, "y_true", "score")
    if np.any(~np.isfinite(s)):
        raise ValueError("score must be finite")
    pos = int(y.sum())
    neg = y.size - pos
    if pos == 0 or neg == 0:
        nan = np.array([np.nan])
        return nan, nan
    order = np.argsort(-s, kind="mergesort")
    s_sorted = s[order]
    y_sorted = y[order]
    tp = np.cumsum(y_sorted)
    fp = np.cumsum(~y_sorted)
    last_of_tie = np.r_[np.diff(s_sorted) != 0, True]
    tpr = np.r_[0.0, tp[last_of_tie] / pos]
    fpr = np.r_[0.0, fp[last_of_tie] / neg]
    return fpr, tpr


def roc_auc(y_true: NDArray, score: NDArray) -> float:
    """Area under the ROC curve (trapezoidal over tie steps: ties count one half)."""
    fpr, tpr = roc_curve(y_true, score)
    if np.isnan(fpr[0]):
        return float("nan")
    return float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2.0))


def recall(y_true: NDArray, y_pred: NDArray) -> float:
    y = _labels(y_true, "y_true")
    p = _labels(y_pred, "y_pred")
    _pair(y, p, "y_true", "y_pred")
    tp = int(np.sum(y & p))
    fn = int(np.sum(y & ~p))
    return float("nan") if tp + fn == 0 else tp / (tp + fn)


def precision(y_true: NDArray, y_pred: NDArray) -> float:
    y = _labels(y_true, "y_true")
    p = _labels(y_pred, "y_pred")
    _pair(y, p, "y_true", "y_pred")
    tp = int(np.sum(y & p))
    fp = int(np.sum(~y & p))
    return float("nan") if tp + fp == 0 else tp / (tp + fp)


def mae(y_true: NDArray, y_pred: NDArray) -> float:
    t = np.asarray(y_true, dtype=np.float64)
    p = np.asarray(y_pred, dtype=np.float64)
    _pair(t, p, "y_true", "y_pred")
    if t.size == 0:
        return float("nan")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise ValueError("mae needs finite values")
    return float(np.mean(np.abs(t - p)))


METRIC_KEYS = ("roc_auc", "recall", "precision", "force_mae_n", "loc_mae_mm")


@dataclass(frozen=True)
class FoldMetrics:
    roc_auc: float
    recall: float
    precision: float
    force_mae_n: float
    loc_mae_mm: float
    n_frames: int
    n_contact: int

    def as_dict(self) -> dict[str, float | int]:
        return {
            "roc_auc": self.roc_auc,
            "recall": self.recall,
            "precision": self.precision,
            "force_mae_n": self.force_mae_n,
            "loc_mae_mm": self.loc_mae_mm,
            "n_frames": self.n_frames,
            "n_contact": self.n_contact,
        }


def fold_metrics(
    contact_true: NDArray,
    contact_probability: NDArray,
    threshold: float,
    force_true_n: NDArray,
    force_pred_n: NDArray,
    loc_true_mm: NDArray,
    loc_pred_mm: NDArray,
) -> FoldMetrics:
    """All five metrics of one held-out test id.

    The classification metrics use every frame; the force and localisation errors use the frames
    in true contact (``force_*`` and ``loc_*`` are given for those frames only).
    """
    y = _labels(contact_true, "contact_true")
    prob = np.asarray(contact_probability, dtype=np.float64)
    pred = prob >= threshold
    return FoldMetrics(
        roc_auc=roc_auc(y, prob),
        recall=recall(y, pred),
        precision=precision(y, pred),
        force_mae_n=mae(force_true_n, force_pred_n),
        loc_mae_mm=mae(loc_true_mm, loc_pred_mm),
        n_frames=int(y.size),
        n_contact=int(y.sum()),
    )


def mean_metrics(folds: list[FoldMetrics]) -> dict[str, float]:
    """Unweighted mean over folds of each metric, NaN folds skipped (the paper's mean row)."""
    out: dict[str, float] = {}
    for k in METRIC_KEYS:
        vals = np.array([getattr(f, k) for f in folds], dtype=np.float64)
        good = vals[np.isfinite(vals)]
        out[k] = float(np.mean(good)) if good.size else float("nan")
    return out
