"""The dataset builder through the bindings, against the same builder's Parquet export.

The recording comes from the Rust example ``crates/recording/examples/write_fixture.rs`` and the
reference columns from ``export_dataset.rs`` (both built here with cargo), so this checks the
conversion: same samples, same values, right dtypes; and the error types.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from clf_rig import _native, sources
from clf_rig.errors import DatasetError, RecordingError

REPO = Path(__file__).resolve().parents[2]


def _target_dir() -> Path:
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return Path(json.loads(out)["target_directory"])


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, Path]:
    subprocess.run(
        [
            "cargo",
            "build",
            "-q",
            "-p",
            "recording",
            "--example",
            "write_fixture",
            "--example",
            "export_dataset",
        ],
        cwd=REPO,
        check=True,
    )
    ex = _target_dir() / "debug" / "examples"
    out = tmp_path_factory.mktemp("rec")
    mcap = out / "fixture.mcap"
    subprocess.run([str(ex / "write_fixture"), str(mcap), str(out / "fixture.json")], check=True)
    subprocess.run([str(ex / "export_dataset"), str(out / "ref"), str(mcap)], check=True)
    return mcap, out / "ref.parquet"


def test_same_samples_as_the_rust_export(recording) -> None:
    import pyarrow.parquet as pq

    mcap, parquet = recording
    cols = _native.build_dataset([mcap])
    ref = pq.read_table(parquet).to_pydict()
    n = len(ref["time_ns"])
    assert n > 10
    assert cols["strain"].shape == (n, 263)
    assert cols["strain"].dtype == np.float32
    np.testing.assert_array_equal(cols["time_ns"], np.array(ref["time_ns"], dtype=np.uint64))
    np.testing.assert_array_equal(cols["motor_mm"], ref["motor_mm"])
    np.testing.assert_array_equal(cols["force_n"], ref["force_n"])
    np.testing.assert_array_equal(cols["contact"], np.array(ref["contact"], dtype=bool))
    np.testing.assert_array_equal(
        cols["location_mm"], np.array(ref["location_mm"], dtype=np.float64)
    )
    assert cols["test_id"] == ref["test_id"]
    strain_ref = np.array([ref[f"strain_{i}"] for i in range(263)], dtype=np.float32).T
    np.testing.assert_array_equal(cols["strain"], strain_ref)
    assert cols["damage"] is None
    assert cols["reports"][0]["samples"] == n


def test_dataset_from_recordings(recording) -> None:
    mcap, _ = recording
    d = sources.from_recordings([mcap])
    assert len(d) > 10
    assert np.isfinite(d.location_mm[d.contact]).all()
    assert d.meta["recordings"] == [str(mcap)]


def test_errors(tmp_path, recording) -> None:
    mcap, _ = recording
    bad = tmp_path / "not.mcap"
    bad.write_bytes(b"hello, not an mcap file")
    with pytest.raises(RecordingError, match="not an MCAP"):
        _native.build_dataset([bad])
    with pytest.raises(RecordingError):
        _native.build_dataset([tmp_path / "missing.mcap"])
    with pytest.raises(DatasetError, match="rate_hz"):
        _native.build_dataset([mcap], rate_hz=-1.0)


def test_contact_without_location_is_dropped_and_counted() -> None:
    # The committed virtual-rig recording (tests/fixtures/recordings, made by `clf-rig record`)
    # has gauge-contact samples after the rod left the probe: /sim/truth gives no location.
    mcap = REPO / "tests" / "fixtures" / "recordings" / "cv3.mcap"
    cols = _native.build_dataset([mcap])
    bad = np.asarray(cols["contact"]) & ~np.isfinite(cols["location_mm"])
    assert bad.sum() > 0
    d = sources.from_recordings([mcap])
    assert len(d) == len(cols["motor_mm"]) - int(bad.sum())
    assert d.meta["contact_without_location_dropped"] == int(bad.sum())
    assert np.isfinite(d.location_mm[d.contact]).all()
    np.testing.assert_array_equal(d.time_ns, np.asarray(cols["time_ns"])[~bad])
    assert list(d.test_id) == [t for t, b in zip(cols["test_id"], bad, strict=True) if not b]
