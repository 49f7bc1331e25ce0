"""Reads a clf-rig recording with public MCAP tools and checks every value against what the
Rust writer says it wrote.

The recording and a JSON of the values written come from the Rust example
`crates/recording/examples/write_fixture.rs`, built and run by this test. Decoding goes through
the `mcap` package and `mcap-ros2-support` (`mcap_ros2.decoder.DecoderFactory`); the schema
texts are parsed with the rosidl parser vendored by `mcap-ros2-support`.

Run: $VENV/bin/python -m pytest tests/python/test_recording_mcap.py
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2._vendor.rosidl_adapter.parser import parse_message_string
from mcap_ros2.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[2]
MSG_DIR = REPO / "ros" / "clf_msgs" / "msg"

EXPECTED_TYPES = {
    "/odisi/strain": "clf_msgs/msg/StrainFrame",
    "/odisi/metadata": "std_msgs/msg/String",
    "/actuator/state": "clf_msgs/msg/ActuatorState",
    "/actuator/command": "clf_msgs/msg/ActuatorCommand",
    "/gauge/force": "clf_msgs/msg/Force",
    "/mocap/markers": "clf_msgs/msg/Markers",
    "/protocol/event": "clf_msgs/msg/ProtocolEvent",
    "/clf/estimate": "clf_msgs/msg/ContactEstimate",
    "/sim/truth": "clf_msgs/msg/ContactTruth",
    "/clf/shape": "clf_msgs/msg/Shape",
    "/clf/scene": "visualization_msgs/msg/MarkerArray",
}


# visualization_msgs/msg/Marker in ROS 2 Jazzy (common_interfaces 5.3).
MARKER_FIELDS = [
    "header",
    "ns",
    "id",
    "type",
    "action",
    "pose",
    "scale",
    "color",
    "lifetime",
    "frame_locked",
    "points",
    "colors",
    "texture_resource",
    "texture",
    "uv_coordinates",
    "text",
    "mesh_resource",
    "mesh_file",
    "mesh_use_embedded_materials",
]


def _cargo_target_dir() -> Path:
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return Path(json.loads(out)["target_directory"])


@pytest.fixture(scope="module")
def fixture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    subprocess.run(
        ["cargo", "build", "-q", "-p", "recording", "--examples"], cwd=REPO, check=True
    )
    exe = _cargo_target_dir() / "debug" / "examples" / "write_fixture"
    out = tmp_path_factory.mktemp("recording")
    mcap_path, json_path = out / "fixture.mcap", out / "fixture.json"
    subprocess.run([str(exe), str(mcap_path), str(json_path)], check=True)
    return mcap_path, json.loads(json_path.read_text())


def _same(expected, actual, where: str) -> None:
    """Compare a JSON value with a decoded one: null is NaN; floats within f32/f64 rounding."""
    if isinstance(expected, dict):
        for key, value in expected.items():
            _same(value, _get(actual, key), f"{where}.{key}")
        return
    if isinstance(expected, list):
        actual = list(actual)
        assert len(actual) == len(expected), (
            f"{where}: length {len(actual)} != {len(expected)}"
        )
        for i, (e, a) in enumerate(zip(expected, actual)):
            _same(e, a, f"{where}[{i}]")
        return
    if expected is None:
        assert isinstance(actual, float) and math.isnan(actual), (
            f"{where}: {actual!r} is not NaN"
        )
        return
    if isinstance(expected, bool):
        assert actual is expected or actual == expected, (
            f"{where}: {actual!r} != {expected!r}"
        )
        return
    if isinstance(expected, float):
        # f32 fields come back as the Python float of the f32; serde_json printed the same
        # f32 widened to f64, so they agree to f32 precision.
        assert actual == pytest.approx(expected, rel=1e-6, abs=1e-30), (
            f"{where}: {actual} != {expected}"
        )
        return
    assert actual == expected, f"{where}: {actual!r} != {expected!r}"


def _get(obj, key):
    if isinstance(obj, dict):
        return obj[key]
    return getattr(obj, key)


def test_every_message_decodes_to_the_values_written(fixture) -> None:
    mcap_path, doc = fixture
    expected = doc["messages"]
    decoded = []
    with mcap_path.open("rb") as f:
        reader = make_reader(
            f, validate_crcs=True, decoder_factories=[DecoderFactory()]
        )
        for schema, channel, message, ros_msg in reader.iter_decoded_messages(
            log_time_order=False
        ):
            decoded.append((schema, channel, message, ros_msg))
    assert len(decoded) == len(expected)
    topics_seen = set()
    for i, ((schema, channel, message, ros_msg), exp) in enumerate(
        zip(decoded, expected)
    ):
        assert channel.topic == exp["topic"], i
        assert schema.name == exp["type"] == EXPECTED_TYPES[channel.topic]
        assert message.log_time == exp["log_time_ns"] == message.publish_time
        if channel.topic == "/odisi/strain":
            # The MCAP sequence is the OMSP sequence number.
            assert message.sequence == exp["fields"]["sequence"]
        _same(exp["fields"], ros_msg, f"message {i} on {channel.topic}")
        topics_seen.add(channel.topic)
    assert topics_seen == set(EXPECTED_TYPES), topics_seen


def test_summary_profile_statistics_and_channels(fixture) -> None:
    mcap_path, doc = fixture
    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == len(doc["messages"])
    assert stats.channel_count == len(EXPECTED_TYPES)
    assert stats.chunk_count >= 2  # 1.2 s of data, chunks closed every second
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert "offered_qos_profiles" in channel.metadata
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "ros2msg"
        assert schema.name == EXPECTED_TYPES[channel.topic]
    assert summary.chunk_indexes and all(
        c.compression == "zstd" for c in summary.chunk_indexes
    )
    assert metadata["clf_rig"] == doc["metadata"]["clf_rig"]
    assert metadata["clf_rig"]["rig"] == "virtual"


def test_linear_read_validates_chunk_and_data_crcs(fixture) -> None:
    from mcap.reader import NonSeekingReader

    mcap_path, doc = fixture
    with mcap_path.open("rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        count = sum(1 for _ in reader.iter_messages())
    assert count == len(doc["messages"])


def _split_ros2msg(name: str, text: str) -> list[tuple[str, str]]:
    """Split MCAP ros2msg schema data into (type name, definition) per the ros2msg rules."""
    parts = re.split(r"^={80}\n", text, flags=re.MULTILINE)
    out = [(name, parts[0])]
    for part in parts[1:]:
        first, _, rest = part.partition("\n")
        assert first.startswith("MSG: "), first
        out.append((first[len("MSG: ") :], rest))
    return out


def test_schema_texts_are_the_msg_files_and_parse(fixture) -> None:
    mcap_path, _ = fixture
    with mcap_path.open("rb") as f:
        summary = make_reader(f).get_summary()
    for schema in summary.schemas.values():
        text = schema.data.decode()
        for type_name, definition in _split_ros2msg(schema.name, text):
            # `pkg/msg/Type` (clf_msgs) or `pkg/Type` (the dependencies of a ROS type, named
            # as its fields refer to them).
            parts = type_name.split("/")
            assert len(parts) in (2, 3) and (len(parts) == 2 or parts[1] == "msg")
            pkg, msg = parts[0], parts[-1]
            type_name = f"{pkg}/msg/{msg}"
            spec = parse_message_string(pkg, msg, definition)
            assert spec.fields, type_name
            if pkg == "clf_msgs":
                assert definition == (MSG_DIR / f"{msg}.msg").read_text(), type_name
            elif type_name == "std_msgs/msg/String":
                assert [(f.type.type, f.name) for f in spec.fields] == [
                    ("string", "data")
                ]
            elif type_name == "visualization_msgs/msg/Marker":
                # ROS 2 Jazzy's field order (the CDR follows it).
                assert [f.name for f in spec.fields] == MARKER_FIELDS, type_name
    strain = next(s for s in summary.schemas.values() if s.name.endswith("StrainFrame"))
    spec = parse_message_string("clf_msgs", "StrainFrame", strain.data.decode())
    assert [f.name for f in spec.fields][:3] == ["host_time_ns", "sequence", "channel"]
    assert {c.name: c.value for c in spec.constants} == {
        "QUALITY_STEPS": 250,
        "QUALITY_UNAVAILABLE": 255,
    }
    markers = next(s for s in summary.schemas.values() if s.name.endswith("/Markers"))
    names = [n for n, _ in _split_ros2msg(markers.name, markers.data.decode())]
    assert names == ["clf_msgs/msg/Markers", "clf_msgs/msg/Marker"]
    scene = next(s for s in summary.schemas.values() if s.name.endswith("MarkerArray"))
    names = [n for n, _ in _split_ros2msg(scene.name, scene.data.decode())]
    assert names[:2] == [
        "visualization_msgs/msg/MarkerArray",
        "visualization_msgs/Marker",
    ]


def test_dataset_tables_read_with_pyarrow_and_csv(fixture) -> None:
    """The dataset export, read with pyarrow and the csv module; targets recomputed here."""
    import csv

    import numpy as np
    import pyarrow.parquet as pq

    mcap_path, doc = fixture
    exe = _cargo_target_dir() / "debug" / "examples" / "export_dataset"
    prefix = mcap_path.with_name("dataset")
    subprocess.run([str(exe), str(prefix), str(mcap_path)], check=True)
    table = pq.read_table(prefix.with_suffix(".parquet"))
    with prefix.with_suffix(".csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert table.num_rows == len(rows) > 15  # 1.2 s at 20 Hz, minus the first ticks
    cols = table.to_pydict()
    names = table.column_names
    assert names[:10] == [
        "recording",
        "source",
        "time_ns",
        "time_s",
        "test_id",
        "repetition",
        "motor_mm",
        "force_n",
        "contact",
        "location_mm",
    ]
    assert names[10] == "strain_0" and names[10 + 262] == "strain_262"
    assert names[10 + 263] == "target_0" and names[-1] == "target_63"

    # Values against the messages written: latest at or before each tick.
    written = doc["messages"]

    def latest(topic: str, tick: int, field: str):
        best = None
        for m in written:
            if (
                m["topic"] == topic
                and m["log_time_ns"] <= tick
                and (best is None or m["log_time_ns"] >= best["log_time_ns"])
            ):
                best = m
        return best["fields"][field]

    width = 170.0 / 64
    centres = (np.arange(64) + 0.5) * width
    for i, row in enumerate(rows):
        tick = cols["time_ns"][i]
        assert tick % 50_000_000 == 0
        assert int(row["time_ns"]) == tick
        assert cols["motor_mm"][i] == latest("/actuator/state", tick, "position_mm")
        force = latest("/gauge/force", tick, "force_n")
        assert cols["force_n"][i] == force == float(row["force_n"])
        assert cols["contact"][i] == (force >= 0.01) == (row["contact"] == "1")
        strain = [cols[f"strain_{k}"][i] for k in range(263)]
        expect = latest("/odisi/strain", tick, "strain")
        assert all(
            (e is None and math.isnan(s)) or s == pytest.approx(e, rel=1e-7)
            for s, e in zip(strain, expect)
        )
        tau = np.array([cols[f"target_{j}"][i] for j in range(64)])
        if cols["contact"][i]:
            loc = cols["location_mm"][i]
            assert loc == latest("/sim/truth", tick, "location_mm")
            ref = force * np.exp(-((centres - loc) ** 2) / (2 * 2.65**2))
            np.testing.assert_allclose(tau, ref, rtol=1e-6, atol=1e-12)
        else:
            assert math.isnan(cols["location_mm"][i]) and row["location_mm"] == "NaN"
            assert not tau.any()
    assert any(cols["contact"]) and not all(cols["contact"])
