"""Metrics against hand-checkable cases and scikit-learn's own functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn import metrics as skm

from clf_rig import metrics
from clf_rig.errors import ShapeError


def test_hand_checked_confusion() -> None:
    y = np.array([1, 1, 1, 0, 0, 0, 0])
    p = np.array([1, 1, 0, 1, 0, 0, 0])
    # TP 2, FN 1, FP 1, TN 3
    assert metrics.recall(y, p) == pytest.approx(2 / 3)
    assert metrics.precision(y, p) == pytest.approx(2 / 3)


def test_hand_checked_auc_with_ties() -> None:
    # positives 0.8, 0.4; negatives 0.4, 0.1 -> pairs: (0.8>0.4) 1, (0.8>0.1) 1,
    # (0.4=0.4) 1/2, (0.4>0.1) 1 -> 3.5 / 4
    y = np.array([1, 1, 0, 0])
    s = np.array([0.8, 0.4, 0.4, 0.1])
    assert metrics.roc_auc(y, s) == pytest.approx(0.875)


def test_perfect_and_inverted_auc() -> None:
    y = np.array([0, 0, 1, 1])
    assert metrics.roc_auc(y, np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert metrics.roc_auc(y, np.array([0.9, 0.8, 0.2, 0.1])) == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_against_sklearn(seed: int) -> None:
    rng = np.random.default_rng(seed)
    y = rng.random(300) < 0.3
    s = np.round(rng.random(300) * 0.6 + 0.4 * y, 2)  # rounded: many ties
    assert metrics.roc_auc(y, s) == pytest.approx(skm.roc_auc_score(y, s), abs=1e-12)
    pred = s >= 0.5
    assert metrics.recall(y, pred) == pytest.approx(skm.recall_score(y, pred))
    assert metrics.precision(y, pred) == pytest.approx(skm.precision_score(y, pred))
    fpr, tpr = metrics.roc_curve(y, s)
    sk_fpr, sk_tpr, _ = skm.roc_curve(y, s, drop_intermediate=False)
    np.testing.assert_allclose(fpr, sk_fpr)
    np.testing.assert_allclose(tpr, sk_tpr)
    t = rng.normal(size=50)
    q = rng.normal(size=50)
    assert metrics.mae(t, q) == pytest.approx(skm.mean_absolute_error(t, q))


def test_undefined_values_are_nan() -> None:
    assert math.isnan(metrics.roc_auc(np.array([1, 1]), np.array([0.3, 0.4])))
    assert math.isnan(metrics.precision(np.array([1, 0]), np.array([0, 0])))
    assert math.isnan(metrics.recall(np.array([0, 0]), np.array([1, 0])))
    assert math.isnan(metrics.mae(np.array([]), np.array([])))


def test_bad_input() -> None:
    with pytest.raises(ShapeError):
        metrics.recall(np.array([1, 0]), np.array([1, 0, 1]))
    with pytest.raises(ValueError, match="0/1"):
        metrics.recall(np.array([2, 0]), np.array([1, 0]))
    with pytest.raises(ValueError, match="finite"):
        metrics.roc_auc(np.array([1, 0]), np.array([np.nan, 0.1]))
    with pytest.raises(ShapeError):
        metrics.roc_auc(np.zeros((2, 2)), np.zeros((2, 2)))


def test_fold_and_mean() -> None:
    f1 = metrics.fold_metrics(
        np.array([1, 0, 1, 0]),
        np.array([0.9, 0.2, 0.4, 0.6]),
        0.5,
        np.array([0.05, 0.02]),
        np.array([0.04, 0.04]),
        np.array([10.0, 20.0]),
        np.array([12.0, 19.0]),
    )
    assert f1.roc_auc == pytest.approx(0.75)
    assert f1.recall == pytest.approx(0.5)
    assert f1.precision == pytest.approx(0.5)
    assert f1.force_mae_n == pytest.approx(0.015)
    assert f1.loc_mae_mm == pytest.approx(1.5)
    f2 = metrics.fold_metrics(
        np.array([0, 0]),
        np.array([0.1, 0.2]),
        0.5,
        np.array([]),
        np.array([]),
        np.array([]),
        np.array([]),
    )
    m = metrics.mean_metrics([f1, f2])
    assert m["roc_auc"] == pytest.approx(0.75)  # f2 undefined: skipped, not counted as 0
    assert m["loc_mae_mm"] == pytest.approx(1.5)
