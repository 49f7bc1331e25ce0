"""The generalisation study and the clf2 recipe: parameter overrides of the virtual rig, a tiny
study end to end (simulated data sets, CV folds, cross-robot scores, table, figure), the clf2
regressor's readout contract, and a clf2 bundle checked by the Rust cascade."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from clf_rig import _native, cli, cnn, export, recipes, sources, study, train
from clf_rig.cnn import CnnConfig
from clf_rig.errors import ClfError, SimulationError
from clf_rig.gb import GbConfig

from .conftest import synthetic_dataset


def test_rig_parameter_overrides_are_checked_by_name_and_value() -> None:
    assert sources.rig_params() is None
    text = sources.rig_params({"fiber.imprint_ue_per_n": 0, "fiber.contact_share": 0.0})
    assert json.loads(text) == {"fiber": {"contact_share": 0.0, "imprint_ue_per_n": 0}}
    with pytest.raises(SimulationError, match=r"fiber\.imprint_ue_per_nn"):
        sources.rig_params({"fiber.imprint_ue_per_nn": 0})
    with pytest.raises(SimulationError, match="a group"):
        sources.rig_params({"fiber": 1})
    with pytest.raises(SimulationError, match="imprint_ue_per_n"):
        sources.rig_params({"fiber.imprint_ue_per_n": -1.0})
    # a parameter file's typo is refused too (serde alone would ignore it)
    with pytest.raises(SimulationError, match=r"rod\.ei"):
        sources.rig_params(None, json.dumps({"rod": {"ei": 1e-3}}))
    assert sources.parse_override("gauge.filter_exponent=10") == ("gauge.filter_exponent", 10)
    with pytest.raises(ClfError):
        sources.parse_override("gauge.noise_n")


def test_bending_alone_removes_the_local_peak() -> None:
    """The study's bending-only family: with imprint and share 0 the strain at contact is the
    global bend only, so the peak at the contact point is gone (same seed, same run)."""
    base = sources.simulate(["cv4"], 1, seed=2)
    bend = sources.simulate(
        ["cv4"], 1, seed=2, params_json=sources.rig_params(study.FAMILIES["bending-only"])
    )
    for d, lo, hi in ((base, 600.0, np.inf), (bend, -np.inf, 300.0)):
        i = int(np.argmax(d.force_n))  # the stop, about 0.10 N
        k = round(d.location_mm[i] / 0.65 - 0.5)  # the gauge at the contact point
        x = d.strain[i].astype(np.float64)
        peak = x[k] - (x[k - 9] + x[k + 9]) / 2.0  # above the bend 6 mm either side
        assert lo < peak < hi, (d.meta["params_json"], peak)


def test_local_net_readout_is_force_times_location() -> None:
    torch.manual_seed(0)
    net = cnn.LocalNet(263, 64)
    net.eval()
    x = torch.randn(5, 1, 263)
    m = torch.randn(5, 1)
    with torch.no_grad():
        tau = net(x, m)
        logits, force = net.logits_and_force(x, m)
    np.testing.assert_allclose(tau.max(dim=1).values, force.abs(), rtol=1e-6)
    np.testing.assert_array_equal(tau.argmax(dim=1), logits.argmax(dim=1))
    net.scale_output(0.1)
    with torch.no_grad():
        np.testing.assert_allclose(net(x, m).max(dim=1).values, 0.1 * force.abs(), rtol=1e-5)
    # the region map averages the pooled positions within one region width
    w = net.to_regions.sum(dim=0)
    np.testing.assert_allclose(w, np.ones(64), rtol=1e-6)


def test_clf2_normalisation_is_one_scale() -> None:
    f = np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 5.0]], np.float32)
    s = recipes.norm_stats(f, np.array([1.0, 3.0]))
    np.testing.assert_array_equal(s.strain_mean, 0.0)
    np.testing.assert_allclose(s.strain_std, np.sqrt(np.mean(f.astype(np.float64) ** 2)))
    assert s.motor_mean_mm == 2.0
    assert s.motor_std_mm == 1.0


CFG2 = train.TrainConfig(
    gb=GbConfig(dims=(8,), n_estimators=10, inner_folds=2),
    cnn=CnnConfig(epochs=3, batch_size=32),
    recipe="clf2",
)


def test_clf2_bundle_runs_in_the_rust_cascade(tmp_path) -> None:
    d = synthetic_dataset(["cv1", "cv3", "cc2"], frames_per_id=30, seed=4)
    prep = train.prepare(d, CFG2)
    casc = train.fit_cascade(prep, np.ones(len(prep.data), bool), CFG2)
    assert isinstance(casc.regressor, cnn.LocalNet)
    casc.save(tmp_path / "trained")
    again = train.Cascade.load(tmp_path / "trained")
    assert again.config.recipe == "clf2"
    xs, xm = train.preprocess.cnn_input(prep.filled[:4], prep.data.motor_mm[:4], again.stats)
    np.testing.assert_allclose(
        cnn.predict(again.regressor, xs, xm), cnn.predict(casc.regressor, xs, xm)
    )
    out = tmp_path / "bundle"
    export.export_bundle(casc, prep.data, out, "tiny-clf2", "pytest clf2", golden_count=6)
    manifest = json.loads((out / "bundle.json").read_text())
    assert manifest["format_version"] == 2
    assert len(set(manifest["preprocessing"]["strain_std"])) == 1
    report = _native.Cascade(str(out)).verify_golden()
    assert report["passed"], report


def test_tiny_study_end_to_end(tmp_path) -> None:
    """Two virtual robots (the calibrated rig and bending alone), 4 test ids x 1 repetition,
    2 folds, both recipes, 1 epoch: every file, every row, finite scores."""
    argv = [
        "study",
        "--datasets",
        "calibrated:1",
        "bending-only:1",
        "--test-ids",
        "cv2",
        "cc2",
        "cv6",
        "cc6",
        "--repetitions",
        "1",
        "--hold-out",
        "cv2",
        "cc6",
        "--epochs",
        "1",
        "--dims",
        "8",
        "--trees",
        "5",
        "--inner-folds",
        "2",
        "--data-dir",
        str(tmp_path / "data"),
        "--out",
        str(tmp_path / "study"),
    ]
    assert cli.main(argv) == 0
    out = tmp_path / "study"
    assert sorted(p.name for p in out.iterdir()) == [
        "command.txt",
        "results.json",
        "study.png",
        "table.md",
    ]
    res = json.loads((out / "results.json").read_text())
    runs = {(r["kind"], r["dataset"], r["recipe"]) for r in res["rows"]}
    assert runs == {
        (k, ds, rec)
        for rec in ("paper", "clf2")
        for k, ds in (
            ("cv", "calibrated-s1"),
            ("cv", "bending-only-s1"),
            ("cross", "calibrated-s1 -> bending-only-s1"),
        )
    }
    for r in res["rows"]:
        ids = {"cv2", "cc6"} if r["kind"] == "cv" else {"cv2", "cc2", "cv6", "cc6"}
        assert set(r["per_test_id"]) == ids
        assert r["mean"]["loc_mae_mm"] is not None
        assert r["mean"]["loc_mae_mm"] >= 0.0
    table = (out / "table.md").read_text()
    assert table.count("| cv | ") == 4
    assert table.count("| cross | ") == 2
    assert "python -m clf_rig study --datasets calibrated:1" in table
    assert res["timings_s"]["total_s"] > 0
    # the data sets are kept and reused
    assert len(list((tmp_path / "data").glob("*.npz"))) == 2


def test_study_refuses_bad_requests(tmp_path) -> None:
    with pytest.raises(ClfError, match="unknown study family"):
        study.DatasetSpec.parse("wobbly:1")
    spec = study.DatasetSpec.parse("calibrated:1")
    cfgs = study.recipe_configs(CFG2, ["paper"])
    with pytest.raises(ClfError, match="not simulated"):
        study.run_study([spec], cfgs, tmp_path, test_ids=["cv1", "cv2"], hold_out=["cc8"])
    with pytest.raises(ClfError, match="named twice"):
        study.run_study([spec, spec], cfgs, tmp_path)


def test_a_data_set_that_cannot_be_simulated_names_its_robot_and_run(
    tmp_path, capsys, monkeypatch
) -> None:
    """The soft rod with its last jig site at 160 mm, cv8 (rig seed 1): in its third repetition
    the contact rolls over the rod's tip (the soft-rod family puts that site at 155 mm for this
    reason). The virtual rig's error carries the run; the study's names the robot too, writes
    no file, and the CLI reports it as a typed error (exit 2)."""
    soft = dict(study.FAMILIES["soft-rod"])
    del soft["probe.jig_locations_mm"]  # the rig's default sites, the last at 160 mm
    monkeypatch.setitem(study.FAMILIES, "soft-rod-160", soft)
    spec = study.DatasetSpec.parse("soft-rod-160:1")
    with pytest.raises(SimulationError) as native:
        sources.simulate(["cv8"], 3, 1, params_json=sources.rig_params(spec.overrides))
    assert (native.value.test_id, native.value.repetition) == ("cv8", 3)
    path = tmp_path / "soft.npz"
    task = study.DatasetTask(spec, ("cv8",), 3, 20.0, str(path))
    with pytest.raises(study.StudyDataError) as err:
        study.make_dataset(task)
    e = err.value
    assert isinstance(e, SimulationError)
    assert (e.dataset, e.family, e.seed, e.test_id, e.repetition) == (
        "soft-rod-160-s1",
        "soft-rod-160",
        1,
        "cv8",
        3,
    )
    assert "slid off the rod over its tip" in e.reason
    assert not e.reason.startswith("test cv8")
    assert "soft-rod-160-s1 (family 'soft-rod-160', rig seed 1" in str(e)
    assert "test id cv8 repetition 3 cannot be simulated" in str(e)
    assert not path.exists()
    argv = ["study", "--datasets", "soft-rod-160:1", "--test-ids", "cv8", "--data-dir"]
    argv += [str(tmp_path / "data"), "--out", str(tmp_path / "out")]
    assert cli.main(argv) == 2
    msg = capsys.readouterr().err
    assert "StudyDataError: study data set soft-rod-160-s1" in msg
    assert "test id cv8 repetition 3" in msg


def test_firm_contact_localisation_leaves_out_light_frames_only() -> None:
    """``loc_firm_mae_mm`` scores the frames in contact at a true force of at least
    ``FIRM_FORCE_N``; the paper's ``loc_mae_mm`` keeps every frame in contact."""
    f = study.FIRM_FORCE_N
    cols = {
        "test_id": np.array(["cv1"] * 6 + ["cc1"] * 4),
        "contact": np.array([False, True, True, True, True, False, False, True, True, True]),
        "probability": np.array([0.1, 0.9, 0.9, 0.9, 0.9, 0.2, 0.1, 0.8, 0.9, 0.9]),
        "force_true_n": np.array([0.0, f / 2, f, 2 * f, 3 * f, 0.0, 0.0, f / 4, 2 * f, 4 * f]),
        "force_pred_n": np.zeros(10),
        # light frames 30 mm off, firm ones 1 mm (cv1) and 2 mm (cc1) off
        "loc_true_mm": np.array([np.nan, 50, 50, 50, 50, np.nan, np.nan, 90, 90, 90]),
        "loc_pred_mm": np.array([0.0, 80, 51, 49, 51, 0.0, 0.0, 60, 92, 88]),
        "loc_refined_mm": np.array([0.0, 80, 51, 49, 51, 0.0, 0.0, 60, 92, 88]),
    }
    s = study.score(cols, 0.5)
    assert s["per_test_id"]["cv1"]["loc_firm_mae_mm"] == pytest.approx(1.0)
    assert s["per_test_id"]["cc1"]["loc_firm_mae_mm"] == pytest.approx(2.0)
    assert s["mean"]["loc_firm_mae_mm"] == pytest.approx(1.5)
    assert s["per_test_id"]["cv1"]["loc_mae_mm"] == pytest.approx((30 + 3) / 4)
    assert s["mean"]["loc_mae_mm"] == pytest.approx(((30 + 3) / 4 + (30 + 4) / 3) / 2)
    # a test id never firmly in contact has no firm score, and the mean skips it
    cols["force_true_n"] = np.where(cols["test_id"] == "cc1", f / 2, cols["force_true_n"])
    s = study.score(cols, 0.5)
    assert np.isnan(s["per_test_id"]["cc1"]["loc_firm_mae_mm"])
    assert s["mean"]["loc_firm_mae_mm"] == pytest.approx(1.0)
