"""Pretraining the regressor on another data set (``--pretrain``), then fine-tuning: dense
virtual-rig sites, the cache, determinism, the command line, and refusals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from clf_rig import cli, cnn, sources, train
from clf_rig.cnn import CnnConfig
from clf_rig.dataset import Dataset
from clf_rig.errors import ClfError, DatasetError, SimulationError
from clf_rig.gb import GbConfig

from .conftest import synthetic_dataset


def _cfg(recipe: str, pretrain: str | None = None) -> train.TrainConfig:
    return train.TrainConfig(
        gb=GbConfig(dims=(8,), n_estimators=5, inner_folds=2),
        cnn=CnnConfig(epochs=2, batch_size=32),
        recipe=recipe,
        pretrain=pretrain,
    )


def test_dense_sites_cover_the_robot() -> None:
    s = sources.dense_sites(5.0)
    assert s[0] == 10.0
    assert s[-1] == 160.0
    np.testing.assert_allclose(np.diff(s), 5.0)
    with pytest.raises(SimulationError, match="spacing"):
        sources.dense_sites(0.0)


@pytest.mark.parametrize("recipe", ["paper", "clf2"])
def test_pretraining_is_cached_deterministic_and_changes_the_fit(
    recipe: str, tmp_path, monkeypatch
) -> None:
    monkeypatch.setenv("CLF_RIG_CACHE", str(tmp_path / "cache"))
    train._PRETRAINED.clear()
    sim = synthetic_dataset(["cv1", "cv2", "cc1", "cc2"], frames_per_id=40, seed=7)
    sim.save(tmp_path / "sim.npz")
    lab = synthetic_dataset(["cv3", "cc3"], frames_per_id=30, seed=8)
    cfg = _cfg(recipe, str(tmp_path / "sim.npz"))
    prep = train.prepare(lab, cfg)
    rows = np.ones(len(prep.data), bool)
    a = train.fit_cascade(prep, rows, cfg)
    files = sorted(p.name for p in (tmp_path / "cache" / "pretrained").glob("*.pt"))
    assert len(files) == 1
    # the normalisation is the pretraining set's, not the lab's
    _, stats = train.pretrained(cfg, lab.gauge_count)
    np.testing.assert_array_equal(a.stats.strain_std, stats.strain_std)
    # a second process (an empty in-memory cache) reads the file and gets the same result
    train._PRETRAINED.clear()
    b = train.fit_cascade(prep, rows, cfg)
    assert sorted(p.name for p in (tmp_path / "cache" / "pretrained").glob("*.pt")) == files
    xs, xm = train.preprocess.cnn_input(prep.filled, prep.data.motor_mm, a.stats)
    ya = cnn.predict(a.regressor, xs, xm)
    np.testing.assert_array_equal(ya, cnn.predict(b.regressor, xs, xm))
    # without pretraining the fit differs
    c = train.fit_cascade(prep, rows, _cfg(recipe))
    xc, mc = train.preprocess.cnn_input(prep.filled, prep.data.motor_mm, c.stats)
    assert not np.allclose(ya, cnn.predict(c.regressor, xc, mc))
    # other options, another pretrained net
    train.pretrained(replace(cfg, pretrain_epochs=1), lab.gauge_count)
    assert len(list((tmp_path / "cache" / "pretrained").glob("*.pt"))) == 2


def test_pretraining_refuses_a_mismatched_or_missing_set(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CLF_RIG_CACHE", str(tmp_path / "cache"))
    train._PRETRAINED.clear()
    sim = synthetic_dataset(["cv1", "cc1"], frames_per_id=30, seed=3)
    short = Dataset(
        np.ascontiguousarray(sim.strain[:, :200]),
        sim.motor_mm,
        sim.force_n,
        sim.contact,
        sim.location_mm,
        sim.test_id,
        sim.repetition,
        sim.time_ns,
    )
    short.save(tmp_path / "short.npz")
    with pytest.raises(DatasetError, match="200 gauges"):
        train.pretrained(_cfg("paper", str(tmp_path / "short.npz")), 263)
    with pytest.raises(DatasetError, match="cannot read"):
        train.pretrained(_cfg("paper", str(tmp_path / "none.npz")), 263)
    with pytest.raises(ValueError, match="finetune_lr_scale"):
        train.TrainConfig(finetune_lr_scale=0.0)


def test_cv_and_train_accept_pretrain(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CLF_RIG_CACHE", str(tmp_path / "cache"))
    train._PRETRAINED.clear()
    synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=30, seed=5).save(tmp_path / "sim.npz")
    synthetic_dataset(["cv3", "cv4", "cc3"], frames_per_id=30, seed=6).save(tmp_path / "lab.npz")
    common = [
        "--recipe",
        "clf2",
        "--pretrain",
        str(tmp_path / "sim.npz"),
        "--pretrain-epochs",
        "1",
        "--epochs",
        "1",
        "--dims",
        "8",
        "--trees",
        "5",
        "--inner-folds",
        "2",
    ]
    assert cli.main(["cv", str(tmp_path / "lab.npz"), *common, "--out", str(tmp_path / "cv")]) == 0
    rep = json.loads((tmp_path / "cv" / "report.json").read_text())
    assert set(rep) == {"cv3", "cv4", "cc3", "mean"}
    assert rep["mean"]["loc_mae_mm"] is not None
    assert (
        cli.main(["train", str(tmp_path / "lab.npz"), *common, "--out", str(tmp_path / "t")]) == 0
    )
    casc = train.Cascade.load(tmp_path / "t")
    assert casc.config.pretrain == str(tmp_path / "sim.npz")
    assert casc.config.pretrain_epochs == 1
    # the options that give a configuration name the pretraining set
    opts = cli.config_options(casc.config)
    i = opts.index("--pretrain")
    assert opts[i + 1] == str(tmp_path / "sim.npz")
    assert opts[opts.index("--finetune-lr-scale") + 1] == "0.3"


def test_norm_frames_and_motor_input_options() -> None:
    d = synthetic_dataset(["cv1", "cc1", "cv2"], frames_per_id=30, seed=9)
    cfg = _cfg("paper")
    prep = train.prepare(d, cfg)
    rows = np.ones(len(prep.data), bool)
    c = prep.data.contact & np.isfinite(prep.data.location_mm)
    m = prep.data.motor_mm
    every = train.fit_stats(cfg, prep.filled, m, c)
    contact = train.fit_stats(replace(cfg, norm_frames="contact"), prep.filled, m, c)
    np.testing.assert_allclose(contact.strain_mean, prep.filled[c].mean(axis=0), rtol=1e-6)
    assert not np.allclose(every.strain_mean, contact.strain_mean)
    off = train.fit_stats(replace(cfg, motor_input=False), prep.filled, m, c)
    _, xm = train.preprocess.cnn_input(prep.filled, m, off)
    assert np.abs(xm).max() < 1e-6
    casc = train.fit_cascade(prep, rows, replace(cfg, motor_input=False))
    assert casc.stats.motor_std_mm == train.MOTOR_OFF_STD_MM
    with pytest.raises(ValueError, match="norm_frames"):
        replace(cfg, norm_frames="some")


def test_study_variants_parse_fields_by_name() -> None:
    from clf_rig import study
    from clf_rig.errors import ClfError

    base = _cfg("paper")
    label, cfg = study.parse_variant('p-c=paper:norm_frames="contact",cnn.epochs=7', base)
    assert label == "p-c"
    assert cfg.norm_frames == "contact"
    assert cfg.cnn.epochs == 7
    label, cfg = study.parse_variant("flip=clf2:clf2.flip=true", base)
    assert cfg.recipe == "clf2"
    assert cfg.clf2.flip is True
    for bad in ("x=paper:cnn.epoch=3", "x=nope", "x=paper:cnn=3", "x=paper:norm_frames=1"):
        with pytest.raises(ClfError):
            study.parse_variant(bad, base)


def test_study_scores_a_recipe_with_and_without_pretraining(tmp_path, monkeypatch) -> None:
    """run_study with a pretraining robot: its dense set is made once, the chosen recipes get
    a ``+pretrain`` row per data set (the virtual rig replaced by synthetic data: quick)."""
    from clf_rig import study

    monkeypatch.setenv("CLF_RIG_CACHE", str(tmp_path / "cache"))
    train._PRETRAINED.clear()
    made: list[str] = []

    def fake_simulate(test_ids, repetitions, seed, rate_hz, params_json=None, **_kw):
        made.append("jig")
        return synthetic_dataset(list(test_ids), frames_per_id=25, seed=seed)

    def fake_dense(step_mm, repetitions, seed, rate_hz, params_json=None, **_kw):
        made.append(f"dense {step_mm}")
        return synthetic_dataset(["cv1", "cv2", "cc1", "cc2"], frames_per_id=25, seed=seed + 50)

    monkeypatch.setattr(sources, "simulate", fake_simulate)
    monkeypatch.setattr(sources, "simulate_dense", fake_dense)
    pre = study.PretrainSpec((study.DatasetSpec.parse("calibrated:7"),), 5.0, 1)
    cfg = _cfg("paper")
    res = study.run_study(
        [study.DatasetSpec.parse("bending-only:1")],
        study.recipe_configs(cfg, ["paper", "clf2"]),
        tmp_path / "data",
        test_ids=["cv3", "cc3", "cv4"],
        hold_out=["cv3"],
        pretrain=pre,
        pretrain_recipes=["clf2"],
    )
    assert sorted(made) == ["dense 5.0", "jig"]
    assert {r["recipe"] for r in res.rows} == {"paper", "clf2", "clf2+pretrain"}
    assert res.settings["pretrain"]["name"] == "dense-calibrated-s7-5mm-1rep"
    assert res.settings["configs"]["clf2+pretrain"]["pretrain"].endswith(
        "dense-calibrated-s7-5mm-1rep-20hz.npz"
    )
    assert len(list((tmp_path / "cache" / "pretrained").glob("*.pt"))) == 1
    for r in res.rows:
        assert np.isfinite(r["mean"]["loc_mae_mm"])


def test_study_pretrains_on_several_robots_pooled(tmp_path, monkeypatch) -> None:
    """--pretrain-sim with several robots: each one's dense set is simulated with its own
    family's parameters, and the recipe pretrains once on the pooled set, runs kept apart."""
    from clf_rig import study

    monkeypatch.setenv("CLF_RIG_CACHE", str(tmp_path / "cache"))
    train._PRETRAINED.clear()
    dense_params: list[dict] = []

    def fake_simulate(test_ids, repetitions, seed, rate_hz, params_json=None, **_kw):
        return synthetic_dataset(list(test_ids), frames_per_id=25, seed=seed)

    def fake_dense(step_mm, repetitions, seed, rate_hz, params_json=None, **_kw):
        dense_params.append(json.loads(params_json or "{}"))
        return synthetic_dataset(["cv1", "cc1"], frames_per_id=25, seed=seed + len(dense_params))

    monkeypatch.setattr(sources, "simulate", fake_simulate)
    monkeypatch.setattr(sources, "simulate_dense", fake_dense)
    robots = tuple(study.DatasetSpec.parse(x) for x in ("calibrated:7", "bending-only:7"))
    res = study.run_study(
        [study.DatasetSpec.parse("calibrated:1")],
        study.recipe_configs(_cfg("clf2"), ["clf2"]),
        tmp_path / "data",
        test_ids=["cv3", "cc3", "cv4"],
        hold_out=["cv3"],
        pretrain=study.PretrainSpec(robots, 5.0, 1),
    )
    assert len(dense_params) == 2
    assert dense_params[1]["fiber"]["imprint_ue_per_n"] == 0.0  # bending-only's own physics
    assert "imprint_ue_per_n" not in dense_params[0].get("fiber", {})
    pooled = res.settings["configs"]["clf2+pretrain"]["pretrain"]
    assert pooled.endswith("dense-calibrated-s7+bending-only-s7-5mm-1rep-20hz.npz")
    mixed = Dataset.load(pooled)
    assert len(mixed) == 2 * 2 * 25
    runs = {(t, int(r)) for t, r in zip(mixed.test_id, mixed.repetition)}
    assert len(runs) == 2 * 2 * 3  # 2 robots x 2 ids x 3 repetitions, none merged
    assert len(list((tmp_path / "cache" / "pretrained").glob("*.pt"))) == 1
    with pytest.raises(ClfError, match="named twice"):
        study.PretrainSpec((robots[0], robots[0]))


def test_dataset_families_pools_virtual_robots(tmp_path, monkeypatch, capsys) -> None:
    """`dataset --simulate --families A B`: one set of both robots, each simulated with its
    family's overrides (and --set on top), runs kept apart; an unknown family is refused."""
    seen: list[dict] = []

    def fake_dense(step_mm, repetitions, seed, rate_hz, params_json=None, **_kw):
        seen.append(json.loads(params_json or "{}"))
        return synthetic_dataset(["cv1", "cc1"], frames_per_id=20, seed=len(seen))

    monkeypatch.setattr(sources, "simulate_dense", fake_dense)
    out = tmp_path / "pool.npz"
    argv = ["dataset", "--simulate", "--dense-sites", "5", "--families", "calibrated"]
    argv += ["local-double", "--set", "odisi.white_ue=6", "--out", str(out)]
    assert cli.main(argv) == 0
    assert [p.get("fiber", {}).get("imprint_ue_per_n") for p in seen] == [None, 24000.0]
    assert all(p["odisi"]["white_ue"] == 6 for p in seen)
    d = Dataset.load(out)
    assert d.meta["families"] == ["calibrated", "local-double"]
    assert len({(t, int(r)) for t, r in zip(d.test_id, d.repetition)}) == 2 * 2 * 3
    bad = ["dataset", "--simulate", "--families", "nope", "--out", str(tmp_path / "x.npz")]
    assert cli.main(bad) == 2
    assert not (tmp_path / "x.npz").exists()
    no_sim = ["dataset", "--recordings", str(tmp_path / "r.mcap"), "--families", "calibrated"]
    assert cli.main([*no_sim, "--out", str(tmp_path / "y.npz")]) == 2
    assert "--families needs --simulate" in capsys.readouterr().err
    assert not (tmp_path / "y.npz").exists()


def test_dataset_several_seeds_pool_one_robot_per_seed_and_family(
    tmp_path, monkeypatch, capsys
) -> None:
    """`dataset --simulate --families A B --seed 7 8`: four robots, seed by seed and each
    seed's families in order (as the study's --pretrain-sim list builds its pool), runs kept
    apart; a seed named twice is refused and nothing is written."""
    seen: list[tuple[int, float | None]] = []

    def fake_dense(step_mm, repetitions, seed, rate_hz, params_json=None, **_kw):
        p = json.loads(params_json or "{}")
        seen.append((seed, p.get("fiber", {}).get("imprint_ue_per_n")))
        return synthetic_dataset(["cv1", "cc1"], frames_per_id=20, seed=len(seen))

    monkeypatch.setattr(sources, "simulate_dense", fake_dense)
    out = tmp_path / "pool.npz"
    argv = ["dataset", "--simulate", "--dense-sites", "5", "--families", "calibrated"]
    argv += ["bending-only", "--seed", "7", "8", "--out", str(out)]
    assert cli.main(argv) == 0
    assert seen == [(7, None), (7, 0.0), (8, None), (8, 0.0)]
    d = Dataset.load(out)
    assert d.meta["seeds"] == [7, 8]
    assert len(d) == 4 * 2 * 20
    assert len({(t, int(r)) for t, r in zip(d.test_id, d.repetition)}) == 4 * 2 * 3
    twice = ["dataset", "--simulate", "--seed", "3", "3", "--out", str(tmp_path / "x.npz")]
    assert cli.main(twice) == 2
    assert "names a virtual robot twice" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_study_tasks_are_kept_and_reused(tmp_path, monkeypatch) -> None:
    """With a task cache a study run again reuses its finished folds (nothing is trained)."""
    from clf_rig import study

    monkeypatch.setattr(
        sources,
        "simulate",
        lambda test_ids, repetitions, seed, rate_hz, params_json=None, **_kw: synthetic_dataset(
            list(test_ids), frames_per_id=25, seed=seed
        ),
    )
    kw = {
        "test_ids": ["cv3", "cc3", "cv4"],
        "hold_out": ["cv3", "cc3"],
        "task_cache": tmp_path / "tasks",
    }
    specs = [study.DatasetSpec.parse("calibrated:1")]
    cfgs = study.recipe_configs(_cfg("paper"), ["paper"])
    first = study.run_study(specs, cfgs, tmp_path / "data", **kw)
    assert len(list((tmp_path / "tasks").glob("*.pkl"))) == 2
    monkeypatch.setattr(train, "fit_cascade", lambda *a, **k: pytest.fail("trained again"))
    again = study.run_study(specs, cfgs, tmp_path / "data", **{**kw, "hold_out": ["cc3"]})
    assert again.rows[0]["per_test_id"]["cc3"] == first.rows[0]["per_test_id"]["cc3"]
