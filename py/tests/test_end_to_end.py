"""A small run of the whole workflow: dataset -> Rust preprocessing -> cross-validation ->
training -> bundle export -> the Rust cascade loads the bundle and reproduces it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from clf_rig import _native, cli, cv, export, gb, preprocess, train
from clf_rig.cnn import CnnConfig
from clf_rig.errors import ModelError
from clf_rig.gb import GbConfig

from .conftest import synthetic_dataset

CFG = train.TrainConfig(
    gb=GbConfig(dims=(8, 16), n_estimators=15, inner_folds=2),
    cnn=CnnConfig(epochs=3, batch_size=32),
)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    d = synthetic_dataset(["cv1", "cv3", "cc2"], frames_per_id=30, seed=4)
    # NaN gauges in a few frames (one too many to fill: dropped by prepare)
    d.strain[3, 10:20] = np.nan
    d.strain[40, :100] = np.nan
    prep = train.prepare(d, CFG)
    casc = train.fit_cascade(prep, np.ones(len(prep.data), bool), CFG)
    out = tmp_path_factory.mktemp("bundle") / "tiny"
    export.export_bundle(casc, prep.data, out, "tiny", "pytest end-to-end", golden_count=6)
    return out, casc, prep


def test_prepare_drops_unfillable_frames(bundle) -> None:
    _, _, prep = bundle
    assert prep.dropped == 1
    assert not np.isnan(prep.filled).any()


def test_bundle_files_and_manifest(bundle) -> None:
    out, casc, _ = bundle
    assert sorted(p.name for p in out.iterdir()) == [
        "README.md",
        "SHA256SUMS",
        "bundle.json",
        "cnn_film.onnx",
        "gb.json",
        "golden.json",
    ]
    m = json.loads((out / "bundle.json").read_text())
    assert m["format_version"] == 2
    assert m["preprocessing"]["gb_downsample_dim"] == casc.classifier.dim
    # every file, bundle.json included, hashed in SHA256SUMS (sha256sum's format)
    sums = dict(
        reversed(line.split("  ", 1)) for line in (out / "SHA256SUMS").read_text().splitlines()
    )
    assert sorted(sums) == ["README.md", "bundle.json", "cnn_film.onnx", "gb.json", "golden.json"]
    assert all(export.sha256(out / f) == h for f, h in sums.items())
    assert m["training"]["onnx_max_abs_diff"] <= 1e-5
    assert "pytest end-to-end" in (out / "README.md").read_text()
    g = json.loads((out / "golden.json").read_text())
    assert any(None in c["strain"] for c in g["cases"])  # the fill is exercised
    assert {c["expected"]["contact"] for c in g["cases"]} == {True, False}


def test_gb_json_reproduces_predict_proba(bundle) -> None:
    out, casc, prep = bundle
    ens = gb.TreeEnsemble.load(str(out / "gb.json"))
    x = prep.features[casc.classifier.dim]
    np.testing.assert_allclose(
        ens.predict_proba(x), casc.classifier.predict_proba(x), rtol=0, atol=1e-9
    )


def test_rust_cascade_passes_the_golden_cases(bundle) -> None:
    out, _, _ = bundle
    r = _native.Cascade(out).verify_golden()
    assert r["passed"], r["failures"]
    assert r["cases"] == 6
    # the features in golden.json came through the binding; the cascade recomputes them in
    # its own preprocessing: the same code, so the same bits
    assert r["max_feature_error"] == 0.0
    assert r["max_tau_error"] <= 1e-5


def test_rust_cascade_matches_python_on_every_frame(bundle) -> None:
    out, casc, prep = bundle
    rows = np.arange(0, len(prep.data), 3)
    strain = prep.data.strain[rows]
    motor = prep.data.motor_mm[rows]
    est = _native.Cascade(out, always_regress=True).estimate(strain, motor)
    filled, ok = preprocess.fill_nan(strain, CFG.max_nan_fraction)
    assert ok.all()
    feats = preprocess.gb_features(filled, casc.classifier.dim)
    np.testing.assert_allclose(
        est["contact_probability"], casc.classifier.predict_proba(feats), rtol=0, atol=1e-9
    )
    xs, xm = preprocess.cnn_input(filled, motor, casc.stats)
    with torch.no_grad():
        ref = casc.regressor(torch.from_numpy(xs), torch.from_numpy(xm)).numpy()
    np.testing.assert_allclose(est["tau"], ref, rtol=0, atol=1e-5)
    # on-contact policy: no regression output where the classifier says no contact
    e2 = _native.Cascade(out).estimate(strain, motor)
    assert np.isnan(e2["force_n"][~e2["contact"]]).all()
    assert np.isfinite(e2["force_n"][e2["contact"]]).all()


def test_rust_cascade_errors(bundle, tmp_path) -> None:
    out, _, _ = bundle
    c = _native.Cascade(out)
    with pytest.raises(TypeError, match="float32"):
        c.estimate(np.zeros((1, 263)), np.zeros(1))
    with pytest.raises(_native.ShapeError, match="motor_mm"):
        c.estimate(np.zeros((2, 263), np.float32), np.zeros(1))
    with pytest.raises(_native.ShapeError, match="263"):
        c.estimate(np.zeros((1, 100), np.float32), np.zeros(1))
    with pytest.raises(_native.PreprocessError, match="NaN"):
        c.estimate(np.full((1, 263), np.nan, np.float32), np.zeros(1))
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(out, broken)
    (broken / "gb.json").write_text((broken / "gb.json").read_text() + " ")
    with pytest.raises(ModelError, match="SHA-256"):
        _native.Cascade(broken)
    # Edited statistics under a rewritten SHA256SUMS: refused by the golden cases at load.
    edited = tmp_path / "edited"
    shutil.copytree(out, edited)
    m = json.loads((edited / "bundle.json").read_text())
    m["preprocessing"]["strain_mean"] = [v + 500.0 for v in m["preprocessing"]["strain_mean"]]
    (edited / "bundle.json").write_text(json.dumps(m))
    export.write_checksums(edited)
    with pytest.raises(ModelError, match="golden case"):
        _native.Cascade(edited)
    # A version-1 bundle is upgraded in place after its old hashes are checked.
    old = tmp_path / "old"
    shutil.copytree(out, old)
    (old / "SHA256SUMS").unlink()
    m = json.loads((old / "bundle.json").read_text())
    m["format_version"] = 1
    for key in ("classifier", "regressor", "golden"):
        m[key]["sha256"] = export.sha256(old / m[key]["file"])
    (old / "bundle.json").write_text(json.dumps(m))
    with pytest.raises(ModelError, match="format_version"):
        _native.Cascade(old)
    export.upgrade_bundle(old)
    assert _native.Cascade(old).verify_golden()["passed"]
    with pytest.raises(ModelError, match="already"):
        export.upgrade_bundle(old)
    with pytest.raises(ModelError):
        _native.Cascade(tmp_path / "missing")


def test_cli_on_virtual_rig_data(tmp_path) -> None:
    """dataset (virtual rig) -> cv -> report -> train -> export -> Rust cascade."""
    assert (
        cli.main(
            [
                "dataset",
                "--simulate",
                "--test-ids",
                "cv1",
                "cc1",
                "cc2",
                "--repetitions",
                "1",
                "--seed",
                "3",
                "--out",
                str(tmp_path / "d.npz"),
            ]
        )
        == 0
    )
    common = ["--dims", "8", "16", "--trees", "10", "--epochs", "2", "--inner-folds", "2"]
    assert cli.main(["cv", str(tmp_path / "d.npz"), "--out", str(tmp_path / "rep"), *common]) == 0
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert set(rep) == {"cv1", "cc1", "cc2", "mean"}
    assert cli.main(["report", str(tmp_path / "rep")]) == 0
    assert cli.main(["train", str(tmp_path / "d.npz"), "--out", str(tmp_path / "m"), *common]) == 0
    assert (
        cli.main(
            [
                "export",
                str(tmp_path / "m"),
                str(tmp_path / "d.npz"),
                "--out",
                str(tmp_path / "b"),
                "--report",
                str(tmp_path / "rep"),
                "--golden",
                "4",
            ]
        )
        == 0
    )
    m = json.loads((tmp_path / "b" / "bundle.json").read_text())
    assert m["training"]["cv_mean"] == rep["mean"]
    assert m["training"]["command"].startswith("python -m clf_rig train ")
    assert (tmp_path / "b" / "report" / "roc_curves.png").exists()
    assert _native.Cascade(tmp_path / "b").verify_golden()["passed"]
    # a clf-rig error becomes exit status 2 with its class name
    assert (
        cli.main(["train", str(tmp_path / "rep" / "report.json"), "--out", str(tmp_path / "x")])
        == 2
    )


def test_cv_predictions_come_from_held_out_models(bundle) -> None:
    _, _, prep = bundle
    res = cv.cross_validate(prep, CFG)
    assert res.test_ids == ["cv1", "cv3", "cc2"]
    assert len(res.probability) == len(prep.data)
