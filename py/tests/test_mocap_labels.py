"""Datasets from recordings with contact locations from the markers (``labels="mocap"``).

A real rig has no ``/sim/truth``: its locations come from the motion-capture markers. The
committed virtual-rig recording (``tests/fixtures/recordings/cv3.mcap``, made by ``clf-rig
record``; see its README) has both, so the marker labels are checked against the rig's truth, and
a copy without ``/sim/truth`` (written here with the ``mcap`` package) stands in for a real-rig
recording.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from clf_rig import _native, cli, sources
from clf_rig.dataset import Dataset
from clf_rig.errors import DatasetError, MocapError

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "fixtures" / "recordings" / "cv3.mcap"


@pytest.fixture(scope="module")
def without_truth(tmp_path_factory) -> Path:
    """The fixture recording with every topic but ``/sim/truth``, as from the real rig."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    out = tmp_path_factory.mktemp("hw") / "cv3-no-truth.mcap"
    with FIXTURE.open("rb") as src, out.open("wb") as dst:
        reader = make_reader(src)
        w = Writer(dst)
        w.start(profile=reader.get_header().profile, library="clf-rig tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == "/sim/truth":
                continue
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            w.add_message(
                channels[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        w.finish()
    return out


def test_marker_locations_agree_with_the_rigs_truth() -> None:
    truth = sources.from_recordings([FIXTURE])
    markers = sources.from_recordings([FIXTURE], labels="mocap")
    assert markers.meta["labels"] == "mocap"
    assert truth.meta["labels"] == "truth"
    both = np.intersect1d(truth.time_ns[truth.contact], markers.time_ns[markers.contact])
    assert both.size > 50
    lt = truth.location_mm[np.isin(truth.time_ns, both)]
    lm = markers.location_mm[np.isin(markers.time_ns, both)]
    err = np.abs(lt - lm)
    # the backbone fit through 9 noisy markers, against the simulator's own contact point
    assert np.median(err) < 0.5, np.median(err)
    assert np.percentile(err, 95) < 1.5, np.percentile(err, 95)
    # contact labels and the other columns do not depend on where the location comes from
    common = np.isin(truth.time_ns, markers.time_ns)
    np.testing.assert_array_equal(
        truth.force_n[common], markers.force_n[np.isin(markers.time_ns, truth.time_ns)]
    )


def test_a_recording_without_truth_needs_the_markers(without_truth) -> None:
    with pytest.raises(DatasetError, match="sim/truth"):
        sources.from_recordings([without_truth])
    d = sources.from_recordings([without_truth], labels="mocap")
    ref = sources.from_recordings([FIXTURE], labels="mocap")
    np.testing.assert_array_equal(d.time_ns, ref.time_ns)
    np.testing.assert_array_equal(d.location_mm, ref.location_mm)
    assert np.isfinite(d.location_mm[d.contact]).all()
    assert d.contact.sum() > 50


def test_calibration_is_used() -> None:
    # moving the probe centre 5 mm along the body moves the contact location with it
    default = {"mount_layout_mm": [[0, -20, 15], [0, 20, 15], [30, 0, 15]]}
    ref = sources.from_recordings(
        [FIXTURE], labels="mocap", calibration={**default, "probe_centre_mm": [-40, 0, 0]}
    )
    np.testing.assert_array_equal(
        ref.location_mm, sources.from_recordings([FIXTURE], labels="mocap").location_mm
    )
    moved = sources.from_recordings(
        [FIXTURE], labels="mocap", calibration={**default, "probe_centre_mm": [-40, 5, 0]}
    )
    assert not np.array_equal(moved.location_mm, ref.location_mm, equal_nan=True)


def test_bad_label_options() -> None:
    with pytest.raises(DatasetError, match="labels"):
        sources.from_recordings([FIXTURE], labels="vicon")
    with pytest.raises(DatasetError, match="labels"):
        _native.build_dataset([FIXTURE], labels="vicon")
    with pytest.raises(DatasetError, match="mocap"):
        sources.from_recordings([FIXTURE], calibration={"probe_centre_mm": [0, 0, 0]})
    with pytest.raises(DatasetError, match="mocap"):
        _native.build_dataset([FIXTURE], calibration_json="{}")
    with pytest.raises(MocapError, match="probe calibration"):
        _native.build_dataset([FIXTURE], labels="mocap", calibration_json='{"probe_centre_mm": 1}')
    with pytest.raises(MocapError, match="label config"):
        _native.build_dataset([FIXTURE], labels="mocap", mocap_config_json="[1, 2]")


def test_cli_dataset_labels_mocap(tmp_path, without_truth, capsys) -> None:
    out = tmp_path / "d.npz"
    assert (
        cli.main(
            ["dataset", "--recordings", str(without_truth), "--labels", "mocap", "--out", str(out)]
        )
        == 0
    )
    d = Dataset.load(out)
    assert d.meta["labels"] == "mocap"
    assert "--labels mocap" in d.meta["command"]
    cal = tmp_path / "cal.json"
    cal.write_text("not json", encoding="utf-8")
    args = ["dataset", "--recordings", str(without_truth), "--labels", "mocap"]
    assert cli.main([*args, "--probe-calibration", str(cal), "--out", str(out)]) == 2
    assert "not a readable JSON" in capsys.readouterr().err
    assert cli.main(["dataset", "--simulate", "--labels", "mocap", "--out", str(out)]) == 2
    assert cli.main(["dataset", "--recordings", str(without_truth), "--out", str(out)]) == 2
