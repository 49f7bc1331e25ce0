"""The virtual rig's batch mode through the bindings: columns, labels, determinism, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clf_rig import _native, sources
from clf_rig.errors import SimulationError


@pytest.fixture(scope="module")
def run() -> dict:
    return _native.simulate_protocol(["cc2"], 1, 7, 20.0)


def test_columns_and_protocol(run) -> None:
    n = len(run["motor_mm"])
    assert n > 100
    assert run["strain"].shape == (n, 263)
    assert run["strain"].dtype == np.float32
    assert run["motor_mm"].dtype == np.float64
    assert run["contact"].dtype == np.bool_
    assert set(run["test_id"]) == {"cc2"}
    assert run["gauge_pitch_mm"] == pytest.approx(0.65)
    # the protocol runner's phases (experiment::Phase)
    assert run["phase"][0] == "settling"
    assert run["phase"][-1] == "returning"
    # the paper's labels: contact = gauge reading >= 0.01 N; the approach stops near 0.10 N
    np.testing.assert_array_equal(run["contact"], run["gauge_force_n"] >= 0.01)
    assert 0.09 <= run["gauge_force_n"].max() <= 0.13
    assert run["contact"].any()
    assert (~run["contact"]).any()
    s = run["truth_s_c_mm"][run["truth_in_contact"]]
    assert np.all((s > 0) & (s < 170))


def test_seeded(run) -> None:
    again = _native.simulate_protocol(["cc2"], 1, 7, 20.0)
    np.testing.assert_array_equal(again["strain"], run["strain"])
    other = _native.simulate_protocol(["cc2"], 1, 8, 20.0)
    assert not np.array_equal(other["strain"], run["strain"], equal_nan=True)


def test_dataset_from_the_virtual_rig() -> None:
    d = sources.simulate(["cv5"], repetitions=1, seed=3)
    assert d.test_ids == ["cv5"]
    assert np.isfinite(d.location_mm[d.contact]).all()
    assert np.isnan(d.location_mm[~d.contact]).all()
    assert d.meta["source"] == "rig-sim batch mode"


def test_errors() -> None:
    with pytest.raises(SimulationError, match="xx9"):
        _native.simulate_protocol(["xx9"], 1)
    with pytest.raises(SimulationError, match="JSON"):
        _native.simulate_protocol(["cv1"], 1, 0, 20.0, "{not json")
    with pytest.raises(SimulationError, match=r"rate_hz|protocol"):
        _native.simulate_protocol(["cv1"], 1, 0, -5.0)
    with pytest.raises(SimulationError, match="pitch"):
        _native.simulate_protocol(["cv1"], 1, 0, 20.0, json.dumps({"fiber": {"pitch_mm": -1}}))
    with pytest.raises(TypeError):
        _native.simulate_protocol("cv1", 1)


def test_cli_dataset_simulate(tmp_path) -> None:
    from clf_rig import cli
    from clf_rig.dataset import Dataset

    out = tmp_path / "sim.npz"
    assert (
        cli.main(
            [
                "dataset",
                "--simulate",
                "--test-ids",
                "cc7",
                "--repetitions",
                "1",
                "--seed",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    d = Dataset.load(out)
    assert d.test_ids == ["cc7"]
    assert set(d.repetition.tolist()) == {1}
    assert d.meta["command"].startswith("python -m clf_rig dataset --simulate")
    assert cli.main(["dataset", "--simulate", "--test-ids", "zz1", "--out", str(out)]) == 2
