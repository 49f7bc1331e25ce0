"""Leave-one-test-id cross-validation: fold logic (no leak), a small run, the report files.

The arrays here are built by the tests. Until this build carries the clf-infer binding the tests
feed the cross-validation precomputed features and a scaling of their own as the CNN input
(``_test_cnn_input``: deliberately not the bundle's normalisation); the run through the Rust
preprocessing is in test_end_to_end.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from clf_rig import cv, report
from clf_rig.cnn import CnnConfig
from clf_rig.dataset import Dataset
from clf_rig.errors import DatasetError
from clf_rig.gb import GbConfig
from clf_rig.train import Prepared, TrainConfig, fit_cascade

from .conftest import synthetic_dataset


def _test_cnn_input(filled, motor, stats):
    return (
        (filled / 100.0)[:, None, :].astype(np.float32),
        (motor[:, None] / 5.0).astype(np.float32),
    )


def _prepared(d: Dataset, dims=(4, 8)) -> Prepared:
    rng = np.random.default_rng(0)
    feats = {}
    for k in dims:
        f = rng.normal(size=(len(d), k))
        f[:, 0] += 3.0 * d.contact  # only the first feature is informative
        feats[k] = f
    return Prepared(d, d.strain.copy(), feats, 0)


CFG = TrainConfig(
    gb=GbConfig(dims=(4, 8), n_estimators=10, inner_folds=2), cnn=CnnConfig(epochs=2, batch_size=32)
)


def test_folds_hold_out_each_test_id_once() -> None:
    ids = np.array(["cc1", "cv2", "cv1", "cc1", "cv2", "cv1", "cv1"])
    seen = []
    for t, train, test in cv.folds(ids):
        seen.append(t)
        assert set(ids[test]) == {t}
        assert t not in set(ids[train])
        assert np.all(train ^ test)
    assert seen == ["cv1", "cv2", "cc1"]
    with pytest.raises(DatasetError, match=">= 2"):
        list(cv.folds(np.array(["cv1", "cv1"])))


def test_inner_cv_never_sees_the_held_out_id(monkeypatch) -> None:
    d = synthetic_dataset(["cv1", "cv2", "cv3", "cc1"], frames_per_id=20)
    prep = _prepared(d)
    seen: list[set[str]] = []
    import clf_rig.gb as gbmod

    real = gbmod.fit

    def spy(features, contact, groups, config, progress=None):
        seen.append(set(map(str, groups)))
        return real(features, contact, groups, config, progress)

    monkeypatch.setattr("clf_rig.train.gb.fit", spy)
    res = cv.cross_validate(prep, CFG, cnn_input=_test_cnn_input)
    assert [set(d.test_ids) - s for s in seen] == [{t} for t in res.test_ids]


def test_small_cross_validation_and_report(tmp_path) -> None:
    d = synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=24)
    res = cv.cross_validate(_prepared(d), CFG, cnn_input=_test_cnn_input)
    assert res.test_ids == ["cv1", "cv2", "cc1"]
    assert len(res.probability) == len(d)
    for t in res.test_ids:
        f = res.per_fold[t]
        assert f.n_frames == 24
        assert f.n_contact == 12
        assert f.roc_auc > 0.9  # the informative feature separates the classes
        assert np.isfinite(f.force_mae_n)
        assert np.isfinite(f.loc_mae_mm)
    files = report.write(res, tmp_path)
    names = sorted(p.name for p in files)
    assert names == [
        "classification_bars.png",
        "error_violins.png",
        "report.json",
        "roc_curves.png",
        "table.md",
    ]
    for p in files:
        assert p.stat().st_size > 0
    rj = json.loads((tmp_path / "report.json").read_text())
    assert set(rj) == {"cv1", "cv2", "cc1", "mean"}
    for k in ("roc_auc", "recall", "precision", "force_mae_n", "loc_mae_mm"):
        assert rj["mean"][k] == pytest.approx(np.nanmean([rj[t][k] for t in res.test_ids]))
    # the saved predictions reproduce the metrics
    again = cv.CvResult.load(tmp_path)
    assert again.report_json() == res.report_json()
    table = report.table_markdown(res)
    lines = table.splitlines()
    assert lines[2].startswith("| cv1 |")
    assert "0.995" in lines[2]
    assert lines[-1].startswith("| **mean** |")
    # the paper's mean over the same test ids: ROC-AUC (0.995 + 0.996 + 0.901) / 3
    assert "| 0.964 |" in lines[-1]
    assert "0.946" not in lines[-1]  # not its mean over all 16 rows


def test_paper_means() -> None:
    m = report.paper_mean()
    assert m["roc_auc"] == pytest.approx(0.946, abs=5e-4)
    assert m["force_mae_n"] == pytest.approx(0.011, abs=5e-4)
    # the text says 2.112 mm; the rows of its own table average 2.050 mm
    assert m["loc_mae_mm"] == pytest.approx(2.0496, abs=5e-4)
    assert report.PAPER_STATED_MEAN["loc_mae_mm"] == 2.112
    assert report.paper_mean(list(report.PAPER_TABLE_IV)) == m
    sub = report.paper_mean(["cv2", "cc5", "cv9"])  # cv9 is not in the paper's table
    assert sub["roc_auc"] == pytest.approx((0.996 + 0.745) / 2)
    assert np.isnan(report.paper_mean(["cv9"])["recall"])


def test_cascade_save_load(tmp_path) -> None:
    d = synthetic_dataset(["cv1", "cc1"], frames_per_id=20)
    prep = _prepared(d)
    c = fit_cascade(prep, np.ones(len(d), bool), CFG, cnn_input=_test_cnn_input)
    c.save(tmp_path / "m")
    from clf_rig.train import Cascade, predict

    c2 = Cascade.load(tmp_path / "m")
    rows = np.ones(len(d), bool)
    a = predict(c, prep, rows, _test_cnn_input)
    b = predict(c2, prep, rows, _test_cnn_input)
    np.testing.assert_array_equal(a.contact_probability, b.contact_probability)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert c2.config == CFG


def test_parallel_folds_give_the_serial_result() -> None:
    d = synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=16)
    prep = _prepared(d)
    a = cv.cross_validate(prep, CFG, cnn_input=_test_cnn_input)
    b = cv.cross_validate(prep, CFG, cnn_input=_test_cnn_input, jobs=2)
    assert a.report_json() == b.report_json()
    np.testing.assert_array_equal(a.force_pred_n, b.force_pred_n)
