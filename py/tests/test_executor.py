"""The executor seam without Ray: results by name, failures named with the others' results kept,
cross-validation folds that fail (the Ray back end: test_ray.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clf_rig import cv
from clf_rig.errors import ClfError
from clf_rig.executor import LocalExecutor, TaskFailed, make

from .conftest import synthetic_dataset
from .test_cv import CFG, _prepared, _test_cnn_input


def _scaled(shared: dict[str, float], x: int) -> float:
    if x == 3:
        raise ValueError("three is refused")
    return shared["scale"] * x


def test_results_come_back_by_name_and_a_failure_keeps_the_others() -> None:
    ex = LocalExecutor(1)
    items = [(f"item{x}", x) for x in range(5)]
    with pytest.raises(TaskFailed) as e:
        ex.run(_scaled, {"scale": 2.0}, items, what="item")
    assert e.value.failures == {"item3": "ValueError: three is refused"}
    assert e.value.results == {"item0": 0.0, "item1": 2.0, "item2": 4.0, "item4": 8.0}
    assert "1 of 5 items failed (item3: ValueError: three is refused)" in str(e.value)
    ok = ex.run(_scaled, {"scale": 0.5}, [("b", 4), ("a", 2)])
    assert list(ok) == ["b", "a"]
    assert ok == {"b": 2.0, "a": 1.0}


def _square(x: int) -> int:
    if x < 0:
        raise ValueError(f"{x} is negative")
    return x * x


@pytest.mark.parametrize("jobs", [1, 2])
def test_map_keeps_the_order_of_the_items(jobs: int) -> None:  # 2: a process pool
    ex = LocalExecutor(jobs)
    assert ex.map(_square, [3, 1, 2]) == [9, 1, 4]
    with pytest.raises(TaskFailed) as e:
        ex.map(_square, [2, -1], what="cell", names=["a", "b"])
    assert e.value.failures == {"b": "ValueError: -1 is negative"}
    assert e.value.results == {"a": 4}


def test_outcomes_stream_through_the_progress_wrapper() -> None:
    seen: list[str] = []

    def progress(stream):
        for o in stream:
            seen.append(o.name)
            yield o

    LocalExecutor(1).run(_scaled, {"scale": 1.0}, [("x", 1), ("y", 2)], progress=progress)
    assert seen == ["x", "y"]


def test_names_must_be_unique_and_local_is_the_default() -> None:
    with pytest.raises(ClfError, match="unique"):
        LocalExecutor(1).run(_scaled, {"scale": 1.0}, [("x", 1), ("x", 2)])
    ex = make(None, jobs=3, threads=2)
    assert isinstance(ex, LocalExecutor)
    assert ex.workers == 3


def test_a_failing_fold_is_named_and_the_others_are_kept() -> None:
    # cc1 is the only test id in contact: the fold holding it out has a single class to train
    # on, the two others train
    d = synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=16)
    d.contact[d.test_id != "cc1"] = False
    d.location_mm[d.test_id != "cc1"] = np.nan
    d.force_n[d.test_id != "cc1"] = 0.0
    prep = _prepared(d)
    with pytest.raises(cv.FoldsFailed) as e:
        cv.cross_validate(prep, CFG, cnn_input=_test_cnn_input)
    assert list(e.value.failures) == ["cc1"]
    assert "ModelError" in e.value.failures["cc1"]
    assert "1 of 3 folds failed (cc1: ModelError" in str(e.value)
    part = e.value.partial
    assert part is not None
    assert part.test_ids == ["cv1", "cv2"]
    assert len(part.probability) == int(np.sum(d.test_id != "cc1"))


def test_cv_command_writes_the_finished_folds_and_names_the_failed_one(tmp_path, capsys) -> None:
    from clf_rig import cli

    d = synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=16)
    d.contact[d.test_id != "cc1"] = False
    d.location_mm[d.test_id != "cc1"] = np.nan
    d.force_n[d.test_id != "cc1"] = 0.0
    d.save(tmp_path / "d.npz")
    out = tmp_path / "cv"
    rc = cli.main(
        ["cv", str(tmp_path / "d.npz"), "--dims", "8", "--trees", "5", "--epochs", "1",
         "--out", str(out)]
    )  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert "FoldsFailed: 1 of 3 folds failed (cc1: ModelError" in err
    failed = json.loads((out / "failed_folds.json").read_text())
    assert list(failed) == ["cc1"]
    report = json.loads((out / "report.json").read_text())
    assert set(report) == {"cv1", "cv2", "mean"}
    assert (out / "command.txt").read_text().startswith("python -m clf_rig cv ")
    assert (out / "table.md").read_text().count("| cv") == 2
