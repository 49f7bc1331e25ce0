from __future__ import annotations

import numpy as np
import pytest

from clf_rig.dataset import Dataset, id_order
from clf_rig.errors import DatasetError, ShapeError


def test_round_trip(tmp_path, small_dataset: Dataset) -> None:
    small_dataset.meta["source"] = "synthetic"
    small_dataset.save(tmp_path / "d.npz")
    d = Dataset.load(tmp_path / "d.npz")
    assert d.test_ids == ["cv1", "cv2", "cc1", "cc2"]
    np.testing.assert_array_equal(d.strain, small_dataset.strain)
    assert d.meta == {"source": "synthetic"}
    assert d.strain.dtype == np.float32


def test_order_of_test_ids() -> None:
    ids = ["cc2", "cv10", "cv2", "cc1", "cv1"]
    assert sorted(ids, key=id_order) == ["cv1", "cv2", "cv10", "cc1", "cc2"]
    with pytest.raises(DatasetError, match="xy3"):
        id_order("xy3")


def _cols(n: int = 3, g: int = 5) -> dict:
    return dict(
        strain=np.zeros((n, g), np.float32),
        motor_mm=np.zeros(n),
        force_n=np.zeros(n),
        contact=np.zeros(n, bool),
        location_mm=np.full(n, np.nan),
        test_id=np.array(["cv1"] * n),
        repetition=np.ones(n, np.int64),
        time_ns=np.zeros(n, np.uint64),
    )


def test_validation() -> None:
    Dataset(**_cols())
    c = _cols()
    c["strain"] = c["strain"].astype(np.float64)
    with pytest.raises(TypeError, match="float32"):
        Dataset(**c)
    c = _cols()
    c["motor_mm"] = np.zeros(4)
    with pytest.raises(ShapeError, match="motor_mm"):
        Dataset(**c)
    c = _cols()
    c["contact"][0] = True
    with pytest.raises(DatasetError, match="location"):
        Dataset(**c)
    c = _cols()
    c["test_id"][1] = "zz"
    with pytest.raises(DatasetError):
        Dataset(**c)
    c = _cols()
    c["force_n"][0] = np.nan
    with pytest.raises(DatasetError, match="finite"):
        Dataset(**c)


def test_load_refuses_other_files(tmp_path) -> None:
    np.savez(tmp_path / "x.npz", a=np.zeros(2))
    with pytest.raises(DatasetError, match="not a clf-rig-dataset"):
        Dataset.load(tmp_path / "x.npz")
