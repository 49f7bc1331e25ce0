"""Gradient boosting: inner-CV tuning of the downsample dimension and the gb.json round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clf_rig import gb
from clf_rig.errors import ModelError, ShapeError


def _features(seed: int = 0, n: int = 240) -> tuple[dict[int, np.ndarray], np.ndarray, np.ndarray]:
    """Features where only D=4 carries the label (D=2 is noise): inner CV must pick 4."""
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.4
    groups = np.array([f"cv{1 + i // 40}" for i in range(n)])  # 6 ids of 40 consecutive rows
    f4 = rng.normal(size=(n, 4))
    f4[:, 2] += 2.5 * y
    f2 = rng.normal(size=(n, 2))
    return {2: f2, 4: f4}, y, groups


def test_inner_cv_picks_the_informative_dimension() -> None:
    feats, y, groups = _features()
    cfg = gb.GbConfig(dims=(2, 4), n_estimators=30)
    m = gb.fit(feats, y, groups, cfg)
    assert m.dim == 4
    assert m.inner_auc[4] > m.inner_auc[2]
    assert m.inner_auc[4] > 0.85


def test_fit_is_deterministic_and_callable_features_work() -> None:
    feats, y, groups = _features(1)
    cfg = gb.GbConfig(dims=(2, 4), n_estimators=20, subsample=0.7, seed=3)
    a = gb.fit(feats, y, groups, cfg)
    b = gb.fit(feats.__getitem__, y, groups, cfg)
    np.testing.assert_array_equal(a.predict_proba(feats[4]), b.predict_proba(feats[4]))


def test_gb_json_round_trip_matches_predict_proba(tmp_path) -> None:
    feats, y, groups = _features(2)
    m = gb.fit(feats, y, groups, gb.GbConfig(dims=(4,), n_estimators=50))
    doc = gb.to_json(m)
    p = tmp_path / "gb.json"
    p.write_text(json.dumps(doc))
    ens = gb.TreeEnsemble.load(str(p))
    rng = np.random.default_rng(9)
    x = np.vstack([feats[4], rng.normal(size=(200, 4)) * 3])
    np.testing.assert_allclose(ens.predict_proba(x), m.predict_proba(x), rtol=0, atol=1e-9)
    assert doc["n_features"] == 4
    assert doc["scale"] == 0.1
    assert all(
        t["feature"][i] == -1 for t in doc["trees"] for i, lf in enumerate(t["left"]) if lf == -1
    )
    # the f32 rounding rule: a value just above a threshold in f64 that rounds onto it
    # must go left as in scikit-learn
    t0 = doc["trees"][0]
    f, thr = t0["feature"][0], t0["threshold"][0]
    probe = np.zeros((1, 4))
    probe[0, f] = np.nextafter(np.float32(thr), np.float32(np.inf)).astype(np.float64) - 1e-12
    np.testing.assert_allclose(ens.predict_proba(probe), m.predict_proba(probe), atol=1e-9)


def test_errors() -> None:
    feats, y, groups = _features()
    with pytest.raises(ModelError, match="single class"):
        gb.fit(feats, np.zeros_like(y), groups, gb.GbConfig(dims=(4,)))
    with pytest.raises(ShapeError):
        gb.fit({4: feats[4][:10]}, y, groups, gb.GbConfig(dims=(4,)))
    m = gb.fit(feats, y, groups, gb.GbConfig(dims=(4,), n_estimators=5))
    ens = gb.TreeEnsemble(gb.to_json(m))
    with pytest.raises(ShapeError):
        ens.predict_proba(np.zeros((1, 3)))
    with pytest.raises(ModelError, match="NaN"):
        ens.predict_proba(np.full((1, 4), np.nan))
    with pytest.raises(ModelError, match="format"):
        gb.TreeEnsemble({"format": "x"})
