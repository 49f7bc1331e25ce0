"""Evaluation metrics of the paper (section III-C).

Computed by ``clf_infer::metrics`` through the bindings, the code ``clf-rig replay`` scores with
(sums as numpy's, so the numbers are those numpy gave); this module checks and converts arrays.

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

from clf_rig import _native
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


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


def roc_curve(y_true: NDArray, score: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """False- and true-positive rates as the threshold sweeps down through the scores.

    Points are at each distinct score (ties form one step), starting at (0, 0) and ending at (1, 1).
    A single-class ``y_true`` gives ``([nan], [nan])``.
    """
    y = _labels(y_true, "y_true")
    s = np.ascontiguousarray(score, dtype=np.float64)
    _pair(y, s, "y_true", "score")
    curve = _native.roc_curve(np.ascontiguousarray(y), s)
    if curve is None:
        nan = np.array([np.nan])
        return nan, nan
    return curve


def roc_auc(y_true: NDArray, score: NDArray) -> float:
    """Area under the ROC curve (trapezoidal over tie steps: ties count one half)."""
    y = _labels(y_true, "y_true")
    s = np.ascontiguousarray(score, dtype=np.float64)
    _pair(y, s, "y_true", "score")
    return _nan(_native.roc_auc(np.ascontiguousarray(y), s))


def _precision_recall(y_true: NDArray, y_pred: NDArray) -> tuple[float, float]:
    y = _labels(y_true, "y_true")
    p = _labels(y_pred, "y_pred")
    _pair(y, p, "y_true", "y_pred")
    prec, rec = _native.precision_recall(np.ascontiguousarray(y), np.ascontiguousarray(p))
    return _nan(prec), _nan(rec)


def recall(y_true: NDArray, y_pred: NDArray) -> float:
    """``TP / (TP + FN)``; NaN with no true contact."""
    return _precision_recall(y_true, y_pred)[1]


def precision(y_true: NDArray, y_pred: NDArray) -> float:
    """``TP / (TP + FP)``; NaN with no predicted contact."""
    return _precision_recall(y_true, y_pred)[0]


def mae(y_true: NDArray, y_pred: NDArray) -> float:
    """Mean absolute error; NaN of no samples; every value must be finite."""
    t = np.ascontiguousarray(y_true, dtype=np.float64)
    p = np.ascontiguousarray(y_pred, dtype=np.float64)
    _pair(t, p, "y_true", "y_pred")
    return _nan(_native.mae(t.reshape(-1), p.reshape(-1)))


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
        out[k] = _nan(_native.mean_of_finite(vals))
    return out
