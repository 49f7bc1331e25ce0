"""The commands on a Ray cluster: a two-node cluster on loopback started here (ray_cluster.py),
one for the whole module (starting Ray costs seconds).

- ``cv`` on the cluster equals the local run fold by fold;
- a worker killed while its fold runs: Ray runs the fold again, the result is the same and the
  log shows the retry;
- ``dataset --simulate`` split into one task per test id equals the single run;
- a tiny ``study`` with ``--ray`` equals the local study;
- a 4-trial ``sweep`` writes its best options, and ``cv`` with them reproduces its score.

Data: the synthetic strain of conftest.py (a bump at the contact location), preprocessed by the
Rust code; torch runs one thread per task.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import clf_rig
from clf_rig import cli, cv, train
from clf_rig.cnn import CnnConfig
from clf_rig.dataset import Dataset
from clf_rig.gb import GbConfig
from clf_rig.train import TrainConfig

from .conftest import synthetic_dataset
from .ray_cluster import LocalCluster

# each start line of a retried fold must reach the log (Ray folds repeats by default; the
# setting is read when ray is imported)
os.environ.setdefault("RAY_DEDUP_LOGS", "0")
os.environ["RAY_AUTH_MODE"] = "disabled"  # as the test cluster's nodes (ray_cluster.py)
pytest.importorskip("ray", reason="the ray extra (pip install './py[ray]')")

pytestmark = pytest.mark.ray

CFG = TrainConfig(
    gb=GbConfig(dims=(8, 16), n_estimators=10, inner_folds=2),
    cnn=CnnConfig(epochs=3, batch_size=32),
)
IDS = ["cv1", "cv2", "cc1", "cc2"]


@pytest.fixture(scope="module")
def cluster():
    path = str(Path(clf_rig.__file__).resolve().parents[1])
    # a node whose agents start too slowly on a loaded machine makes its raylet give up: one
    # more try with a fresh folder and fresh ports (each try is bounded and cleans up after
    # itself)
    try:
        c = LocalCluster(python_path=path).start()
    except RuntimeError as first:
        print(f"the test cluster did not start, trying once more: {str(first)[:300]}")
        c = LocalCluster(python_path=path).start()
    try:
        yield c
    finally:
        c.stop()
        left = c.leftovers()
        assert not left, f"processes of the test cluster still running: {left}"


@pytest.fixture(scope="module")
def data() -> Dataset:
    return synthetic_dataset(IDS, frames_per_id=40)


@pytest.fixture(scope="module")
def local(data):
    return cv.cross_validate(train.prepare(data, CFG), CFG)


def _same(a: cv.CvResult, b: cv.CvResult) -> None:
    assert a.test_ids == b.test_ids
    assert a.chosen_dim == b.chosen_dim
    assert a.report_json() == b.report_json()
    for k in ("probability", "force_pred_n", "loc_pred_mm", "loc_refined_mm"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_cv_on_the_cluster_equals_the_local_run(cluster, data, local) -> None:
    from clf_rig.executor import RayExecutor

    with RayExecutor(cluster.address) as ex:
        assert "2 node(s), 2 CPUs, 1 CPU(s) per task" in ex.describe()
        assert ex.workers == 2
        remote = cv.cross_validate(train.prepare(data, CFG), CFG, executor=ex)
    _same(local, remote)


def test_a_killed_worker_is_retried_with_the_same_result(cluster, data, local, capfd) -> None:
    from clf_rig.executor import RayExecutor

    killed: list[int] = []

    def kill_cv2() -> None:
        import signal

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            for pid in cluster.busy_workers("fold cv2"):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_cv2)
    killer.start()
    with RayExecutor(cluster.address) as ex:
        got = cv.cross_validate(train.prepare(data, CFG), CFG, executor=ex)
    killer.join()
    assert killed, "the worker running fold cv2 was never seen"
    _same(local, got)
    # Ray's own retry notice and the fold's start in the killed worker and in another one reach
    # the driver's log
    log = ""
    started: set[int] = set()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        out, err = capfd.readouterr()
        log += out + err
        started = {int(p) for p in re.findall(r"fold cv2 started \(pid (\d+)", log)}
        if "retries remaining" in log and len(started) >= 2:
            break
        time.sleep(0.5)
    assert "A worker died or was killed while executing a task" in log
    assert "retries remaining, so the task will be retried" in log
    assert killed[0] in started, log[-3000:]
    assert len(started) == 2, log[-3000:]


def test_a_failing_fold_is_named_and_the_others_kept(cluster) -> None:
    from clf_rig.executor import RayExecutor

    d = synthetic_dataset(["cv1", "cv2", "cc1"], frames_per_id=24)
    keep = d.test_id == "cc1"
    d.contact[~keep] = False
    d.location_mm[~keep] = np.nan
    d.force_n[~keep] = 0.0
    with RayExecutor(cluster.address) as ex, pytest.raises(cv.FoldsFailed) as e:
        cv.cross_validate(train.prepare(d, CFG), CFG, executor=ex)
    assert list(e.value.failures) == ["cc1"]
    assert e.value.failures["cc1"].startswith("ModelError: ")
    assert e.value.partial is not None
    assert e.value.partial.test_ids == ["cv1", "cv2"]


def test_simulated_dataset_split_by_test_id_equals_one_run(cluster, tmp_path) -> None:
    base = ["dataset", "--simulate", "--test-ids", "cv3", "cc6", "--repetitions", "1"]
    assert cli.main([*base, "--seed", "5", "--out", str(tmp_path / "one.npz")]) == 0
    assert cli.main([*base, "--seed", "5", "--ray", cluster.address,
                     "--out", str(tmp_path / "ray.npz")]) == 0  # fmt: skip
    one = Dataset.load(tmp_path / "one.npz")
    split = Dataset.load(tmp_path / "ray.npz")
    assert split.test_ids == one.test_ids == ["cv3", "cc6"]
    for k in ("strain", "motor_mm", "force_n", "contact", "location_mm", "test_id", "time_ns"):
        np.testing.assert_array_equal(getattr(split, k), getattr(one, k), err_msg=k)
    for k in ("frames_with_true_contact", "contact_frames_without_true_contact", "test_ids"):
        assert split.meta[k] == one.meta[k]


def test_sweep_writes_best_options_that_cv_reproduces(cluster, data, tmp_path) -> None:
    path = tmp_path / "data.npz"
    data.save(path)
    space = {
        "lr": {"loguniform": [5e-4, 3e-3]},
        "epochs": {"randint": [2, 5]},
        "sigma_mm": {"uniform": [2.0, 4.0]},
        "dims": {"choice": [[8], [8, 16]]},
    }
    (tmp_path / "space.json").write_text(json.dumps(space))
    base = ["--trees", "10", "--inner-folds", "2", "--batch-size", "32", "--seed", "0"]
    out = tmp_path / "sweep"
    rc = cli.main(
        ["sweep", str(path), *base, "--trials", "4", "--space", str(tmp_path / "space.json"),
         "--grace-folds", "1", "--ray", cluster.address, "--out", str(out)]
    )  # fmt: skip
    assert rc == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["format"] == "clf-rig-sweep"
    assert len(doc["trials"]) == 4
    params = [t["params"] for t in doc["trials"]]
    assert len({json.dumps(p, sort_keys=True) for p in params}) == 4  # four configurations
    for p in params:
        assert 2 <= p["epochs"] < 5
        assert 5e-4 <= p["lr"] <= 3e-3
    best = doc["best"]
    full = [t for t in doc["trials"] if t["folds"] == len(IDS)]
    assert best["means"]["loc_mae_mm"] == min(t["means"]["loc_mae_mm"] for t in full)
    opts = shlex.split((out / "best_options.txt").read_text())
    assert opts == best["options"]
    # the written options give the best trial's configuration, and cv reproduces its score
    again = tmp_path / "cv"
    assert cli.main(["cv", str(path), *opts, "--ray", cluster.address, "--out", str(again)]) == 0
    report = json.loads((again / "report.json").read_text())
    for k, v in best["means"].items():
        assert report["mean"][k] == v, k


def test_study_on_the_cluster_equals_the_local_run(cluster, tmp_path) -> None:
    """A tiny study (one virtual robot, 3 test ids x 1 repetition, one fold, the paper's
    recipe) with and without --ray: the same scores."""
    base = [
        "study", "--datasets", "calibrated:1", "--test-ids", "cv2", "cc2", "cv6",
        "--repetitions", "1", "--hold-out", "cv2", "--recipes", "paper", "--epochs", "1",
        "--dims", "8", "--trees", "5", "--inner-folds", "2",
    ]  # fmt: skip
    for name, extra in (("local", []), ("ray", ["--ray", cluster.address])):
        argv = [*base, *extra, "--data-dir", str(tmp_path / name / "data")]
        assert cli.main([*argv, "--out", str(tmp_path / name / "study")]) == 0
    rows = {
        name: json.loads((tmp_path / name / "study" / "results.json").read_text())["rows"]
        for name in ("local", "ray")
    }
    assert len(rows["local"]) == 1
    assert rows["ray"] == rows["local"]
