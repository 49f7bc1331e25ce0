"""`clf-rig infer --ros2` seen by an independent DDS implementation: Eclipse Cyclone DDS.

Cyclone DDS's Python binding (`cyclonedds` from PyPI, C library in the wheel) plays the part of a
ROS 2 node: it subscribes to the DDS topics a ROS 2 subscription would use (`rt/clf/estimate`,
`rt/odisi/strain`) with the DDS type names `rosidl` generates and the QoS `rclpy` would ask for.
The IDL types are derived here from `ros/clf_msgs/msg/*.msg` (nothing in this file restates a
field), so these tests fail when the Rust encoding, the `.msg` files and the DDS types drift
apart:

- every message type, as clf-rig's MCAP writer encodes it (`write_fixture`), decodes through the
  `.msg`-derived DDS type to the values written;
- while `clf-rig infer --ros2 --ros2-streams` runs on the virtual rig, the estimates received
  over DDS equal infer's JSON lines (matched on the frame time) and the MCAP it records at the
  same time, and the strain frames equal the MCAP's; the publication's type name and QoS are
  what ROS 2 expects (checked on the discovery data, and by the fact that a ROS-default reader
  matches: Cyclone does not match a wrong type name or an incompatible QoS, as the controls
  in the same run show);
- `clf-rig record --ros2 --ros2-streams` publishes the device streams it logs: the force and
  actuator samples received over DDS (sensor-data QoS, rosidl type names) equal the messages of
  the recording made at the same time;
- with no subscriber, and with a reliable subscriber that never reads, the estimator's frame
  count and latency percentiles stay those of `infer` without `--ros2`, run at the same time on
  the same stream.

DDS stays on this machine: Cyclone is bound to the loopback interface without multicast
(`CYCLONEDDS_URI`), clf-rig runs with `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, and the domain
id is chosen per test session.

Run: $VENV/bin/python -m pytest tests/python/test_ros2_dds.py
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
MSG_DIR = REPO / "ros" / "clf_msgs" / "msg"
MODEL = REPO / "models" / "default"
RIG_CONFIG = REPO / "examples" / "virtual-rig.toml"

# Cyclone reads its configuration when the first domain is created in this process: loopback
# only, no multicast, discovery by unicast to the well-known ports on 127.0.0.1.
CYCLONE_LOOPBACK = (
    "<CycloneDDS><Domain Id='any'><General>"
    "<Interfaces><NetworkInterface name='lo'/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General>"
    "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>"
    "<Peers><Peer address='127.0.0.1'/></Peers></Discovery>"
    "</Domain></CycloneDDS>"
)
os.environ["CYCLONEDDS_URI"] = CYCLONE_LOOPBACK

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import types as t
from cyclonedds.internal import InvalidSample
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_recording_mcap import _cargo_target_dir, _same

# Four domains per test session, from 130..229 (ports 7400 + 250 * domain stay below 65 536).
DOMAIN_BASE = 130 + os.getpid() % 25 * 4


# --- DDS types from the .msg files ------------------------------------------------------------

PRIMITIVES: dict[str, Any] = {
    "bool": bool,
    "byte": t.byte,
    "char": t.uint8,
    "int8": t.int8,
    "uint8": t.uint8,
    "int16": t.int16,
    "uint16": t.uint16,
    "int32": t.int32,
    "uint32": t.uint32,
    "int64": t.int64,
    "uint64": t.uint64,
    "float32": t.float32,
    "float64": t.float64,
    "string": str,
}
FIELD_TYPE = re.compile(
    r"^(?P<base>[A-Za-z][\w/]*?)(?:<=(?P<strbound>\d+))?"
    r"(?:\[(?P<bounded><=)?(?P<size>\d*)\])?$"
)


def dds_type_name(ros_type: str) -> str:
    """`pkg/msg/Type` (or `pkg/Type`) as rosidl names it for DDS: `pkg::msg::dds_::Type_`."""
    parts = ros_type.split("/")
    pkg, name = parts[0], parts[-1]
    return f"{pkg}::msg::dds_::{name}_"


def msg_fields(text: str) -> list[tuple[str, str]]:
    """(type, name) of each field of a .msg text, constants and comments left out."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        kind, rest = line.split(None, 1)
        name = rest.split(None, 1)[0]
        if "=" in name or (len(rest.split()) > 1 and rest.split()[1].startswith("=")):
            continue  # a constant: NAME=VALUE
        out.append((kind, name))
    return out


class TypeRegistry:
    """IDL structs built from .msg texts (clf_msgs from the files, std_msgs/String by hand)."""

    def __init__(self) -> None:
        self.types: dict[str, type[IdlStruct]] = {}
        self.texts = {
            f"clf_msgs/msg/{p.stem}": p.read_text()
            for p in sorted(MSG_DIR.glob("*.msg"))
        }
        self.texts["std_msgs/msg/String"] = "string data\n"

    def field_type(self, pkg: str, kind: str) -> Any:
        m = FIELD_TYPE.match(kind)
        assert m, f"field type {kind!r} not understood"
        base = m["base"]
        if base in PRIMITIVES:
            elem = PRIMITIVES[base]
            if base == "string" and m["strbound"]:
                elem = t.bounded_str[int(m["strbound"])]
        else:
            ref = base if "/" in base else f"{pkg}/{base}"
            ref_pkg, ref_name = ref.split("/")[0], ref.split("/")[-1]
            elem = self.get(f"{ref_pkg}/msg/{ref_name}")
        if m.group(0).endswith("]"):
            size = m["size"]
            if not size:
                return t.sequence[elem]
            if m["bounded"]:
                return t.sequence[elem, int(size)]
            return t.array[elem, int(size)]
        return elem

    def add_schema(self, ros_type: str, data: str) -> None:
        """Types from outside clf_msgs (visualization_msgs for /clf/scene and what it uses) from
        an MCAP ros2msg schema: the top type, then each `MSG: pkg/msg/Type` dependency. A type
        already known (every clf_msgs type, from its .msg file) is kept as it is."""
        parts = re.split(r"^=+\nMSG: (\S+)\n", data, flags=re.MULTILINE)
        texts = {ros_type: parts[0]}
        for dep, text in zip(parts[1::2], parts[2::2]):
            pkg, *_, name = dep.split("/")
            texts[f"{pkg}/msg/{name}"] = text
        for k, v in texts.items():
            self.texts.setdefault(k, v)

    def get(self, ros_type: str) -> type[IdlStruct]:
        if ros_type not in self.types:
            pkg, _, name = ros_type.split("/")
            fields = {
                fname: self.field_type(pkg, kind)
                for kind, fname in msg_fields(self.texts[ros_type])
            }
            self.types[ros_type] = make_idl_struct(
                f"{name}_", dds_type_name(ros_type), fields
            )
        return self.types[ros_type]


REGISTRY = TypeRegistry()


def as_dict(sample: Any) -> dict[str, Any]:
    out = {}
    for name in sample.__annotations__:
        v = getattr(sample, name)
        if isinstance(v, IdlStruct):
            v = as_dict(v)
        elif isinstance(v, list) and v and isinstance(v[0], IdlStruct):
            v = [as_dict(x) for x in v]
        out[name] = v
    return out


# --- helpers ----------------------------------------------------------------------------------


def build_clf_rig() -> Path:
    subprocess.run(
        ["cargo", "build", "-q", "--locked", "-p", "clf-rig", "--features", "ros2"],
        cwd=REPO,
        check=True,
    )
    return _cargo_target_dir() / "debug" / "clf-rig"


def nan_or(v: float | None) -> float:
    return math.nan if v is None else v


def same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@dataclass
class Procs:
    procs: list[subprocess.Popen] = field(default_factory=list)

    def start(self, args: list[str], **kw: Any) -> subprocess.Popen:
        p = subprocess.Popen(args, **kw)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# The control token each started sim printed, by its control address.
_TOKENS: dict[str, str] = {}


def start_sim(procs: Procs, exe: Path) -> dict[str, Any]:
    sim = procs.start(
        [str(exe), "sim", "--config", str(RIG_CONFIG), "--test", "cv3"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    assert sim.stdout is not None
    line = sim.stdout.readline()
    assert line, "clf-rig sim printed no endpoints"
    endpoints: dict[str, Any] = json.loads(line)
    _TOKENS[endpoints["control"]] = endpoints["token"]
    return endpoints


def start_fanout(procs: Procs, upstream: str, clients: int) -> str:
    relay = procs.start(
        [
            sys.executable,
            str(REPO / "scripts" / "omsp_fanout.py"),
            "--upstream",
            upstream,
            "--clients",
            str(clients),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert relay.stdout is not None
    port = relay.stdout.readline().strip()
    assert port.isdigit(), f"fanout printed {port!r}"
    return f"127.0.0.1:{port}"


def infer_cmd(
    exe: Path, odisi: str, control: str, seconds: float, *extra: str
) -> list[str]:
    return [
        str(exe),
        "infer",
        "--model",
        str(MODEL),
        "--odisi",
        odisi,
        "--sim-control",
        control,
        "--sim-token",
        _TOKENS[control],
        "--duration",
        str(seconds),
        *extra,
    ]


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def ros_default_qos() -> Qos:
    """What rclpy asks for with `create_subscription(..., 10)`: the ROS 2 default profile."""
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(10),
        Policy.Durability.Volatile,
    )


def sensor_data_qos() -> Qos:
    """`rclpy.qos.qos_profile_sensor_data`."""
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.History.KeepLast(5),
        Policy.Durability.Volatile,
    )


class Collector(threading.Thread):
    """Takes every sample of some readers, with its arrival time, until stopped."""

    def __init__(self, readers: dict[str, DataReader]) -> None:
        super().__init__(daemon=True)
        self.readers = readers
        self.samples: dict[str, list[Any]] = {k: [] for k in readers}
        self.matched: dict[str, list[Any]] = {k: [] for k in readers}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            got = False
            for name, reader in self.readers.items():
                for s in reader.take(N=256):
                    got = True
                    # Instance-state notices (the writer leaving) carry no data.
                    if not isinstance(s, InvalidSample):
                        self.samples[name].append(s)
                if not self.matched[name]:
                    self.matched[name] = [
                        reader.get_matched_publication_data(h)
                        for h in reader.get_matched_publications()
                    ]
            if not got:
                time.sleep(0.002)


def summary_numbers(stderr: str) -> dict[str, float]:
    """Frames, estimates, drops and cascade latency percentiles from infer's summary."""
    m = re.search(
        r"frames seen (\d+), estimates (\d+) .*?dropped \(newest-only, sequence gaps\) (\d+)",
        stderr,
    )
    assert m, stderr[-2000:]
    lat = re.search(
        r"cascade latency µs: p50 ([\d.]+), p90 ([\d.]+), p99 ([\d.]+)", stderr
    )
    assert lat, stderr[-2000:]
    return {
        "frames": float(m[1]),
        "estimates": float(m[2]),
        "dropped": float(m[3]),
        "p50": float(lat[1]),
        "p90": float(lat[2]),
        "p99": float(lat[3]),
    }


def ros2_topic_line(stderr: str, topic: str) -> dict[str, int]:
    m = re.search(
        re.escape(topic)
        + r" \([^)]*\): published (\d+), refused by DDS (\d+), subscribers up to (\d+)",
        stderr,
    )
    assert m, stderr[-3000:]
    return {
        "published": int(m[1]),
        "refused": int(m[2]),
        "subscribers": int(m[3]),
    }


# --- drift: the Rust encoding of every type against the .msg-derived DDS types ----------------


def test_every_recorded_type_decodes_through_the_msg_derived_dds_type(
    tmp_path: Path,
) -> None:
    subprocess.run(
        ["cargo", "build", "-q", "-p", "recording", "--examples"], cwd=REPO, check=True
    )
    exe = _cargo_target_dir() / "debug" / "examples" / "write_fixture"
    mcap_path, json_path = tmp_path / "fixture.mcap", tmp_path / "fixture.json"
    subprocess.run([str(exe), str(mcap_path), str(json_path)], check=True)
    expected = json.loads(json_path.read_text())["messages"]
    seen: set[str] = set()
    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages(log_time_order=False))
    assert len(messages) == len(expected)
    for i, ((schema, channel, message), exp) in enumerate(zip(messages, expected)):
        assert schema is not None and schema.name == exp["type"]
        if not schema.name.startswith("clf_msgs/"):
            REGISTRY.add_schema(schema.name, schema.data.decode())
        cls = REGISTRY.get(schema.name)
        sample = cls.deserialize(message.data)
        _same(exp["fields"], as_dict(sample), f"message {i} on {channel.topic}")
        # Nothing left over: re-encoding the decoded sample gives the same bytes back (up to
        # the trailing padding a DDS writer may add).
        again = sample.serialize()
        assert again.rstrip(b"\0") == message.data.rstrip(b"\0"), (i, channel.topic)
        seen.add(schema.name)
    # Every .msg file with a topic of its own was covered (Marker rides inside Markers).
    clf_types = {f"clf_msgs/msg/{p.stem}" for p in MSG_DIR.glob("*.msg")}
    assert (seen & clf_types) | {"clf_msgs/msg/Marker"} == clf_types, seen
    assert {"std_msgs/msg/String", "visualization_msgs/msg/MarkerArray"} <= seen, seen


def test_a_field_order_change_in_a_msg_file_would_be_caught() -> None:
    """The check above is sensitive to drift: swapping two fields of the .msg breaks decoding."""
    text = (MSG_DIR / "ContactEstimate.msg").read_text()
    fields = msg_fields(text)
    swapped = [fields[1], fields[0], *fields[2:]]
    cls = make_idl_struct(
        "ContactEstimateSwapped_",
        "clf_msgs::msg::dds_::ContactEstimateSwapped_",
        {n: REGISTRY.field_type("clf_msgs", k) for k, n in swapped},
    )
    right = REGISTRY.get("clf_msgs/msg/ContactEstimate")
    sample = right(
        host_time_ns=1,
        frame_host_time_ns=2,
        contact_probability=0.5,
        contact=True,
        location_mm=3.0,
        refined_location_mm=4.0,
        force_n=0.1,
        force_distribution=[1.0, 2.0],
    )
    other = cls.deserialize(sample.serialize())
    assert (other.host_time_ns, other.frame_host_time_ns) != (1, 2)


# --- live: infer --ros2 on the virtual rig ----------------------------------------------------


@dataclass
class LiveRun:
    lines: list[dict[str, Any]]
    stderr: str
    mcap: Path
    estimates: list[Any]
    strain: list[Any]
    matched: dict[str, list[Any]]
    wrong_type_matches: int
    reliable_strain_matches: int
    reliable_strain_incompatible: int


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> LiveRun:
    exe = build_clf_rig()
    out = tmp_path_factory.mktemp("ros2")
    domain = DOMAIN_BASE
    estimate_type = REGISTRY.get("clf_msgs/msg/ContactEstimate")
    strain_type = REGISTRY.get("clf_msgs/msg/StrainFrame")

    # The subscriber a ROS 2 node would be.
    dp = DomainParticipant(domain)
    est_topic = Topic(dp, "rt/clf/estimate", estimate_type)
    strain_topic = Topic(dp, "rt/odisi/strain", strain_type)
    readers = {
        "estimate": DataReader(dp, est_topic, qos=ros_default_qos()),
        "strain": DataReader(dp, strain_topic, qos=sensor_data_qos()),
    }
    # Controls, in a second participant: a reader of the right topic under a non-ROS type
    # name, and a reliable (ROS-default) reader of the best-effort strain topic. Neither may
    # match; if they did, matching would prove nothing about names and QoS.
    dp2 = DomainParticipant(domain)
    wrong_type = make_idl_struct(
        "ContactEstimate",
        "clf_msgs::msg::ContactEstimate",
        {
            n: REGISTRY.field_type("clf_msgs", k)
            for k, n in msg_fields((MSG_DIR / "ContactEstimate.msg").read_text())
        },
    )
    wrong_reader = DataReader(dp2, Topic(dp2, "rt/clf/estimate", wrong_type))
    reliable_strain = DataReader(
        dp2, Topic(dp2, "rt/odisi/strain", strain_type), qos=ros_default_qos()
    )

    collector = Collector(readers)
    collector.start()
    procs = Procs()
    try:
        ep = start_sim(procs, exe)
        mcap_path = out / "infer.mcap"
        infer = procs.start(
            infer_cmd(
                exe,
                ep["odisi"],
                ep["control"],
                6.0,
                "--ros2",
                "--ros2-streams",
                "--mcap",
                str(mcap_path),
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ros_env(domain),
        )
        stdout, stderr = infer.communicate(timeout=240)
        assert infer.returncode == 0, stderr[-3000:]
        time.sleep(0.5)
        wrong_matches = len(wrong_reader.get_matched_publications())
        incompatible = (
            reliable_strain.get_requested_incompatible_qos_status().total_count
        )
        reliable_matches = len(reliable_strain.get_matched_publications())
    finally:
        collector.stop.set()
        collector.join(timeout=10)
        procs.stop_all()
    return LiveRun(
        lines=[json.loads(x) for x in stdout.splitlines() if x.strip()],
        stderr=stderr,
        mcap=mcap_path,
        estimates=collector.samples["estimate"],
        strain=collector.samples["strain"],
        matched=collector.matched,
        wrong_type_matches=wrong_matches,
        reliable_strain_matches=reliable_matches,
        reliable_strain_incompatible=incompatible,
    )


def estimate_equals_line(s: Any, line: dict[str, Any]) -> bool:
    """A received ContactEstimate carries exactly the values of infer's JSON line."""
    return (
        s.frame_host_time_ns == line["time_ns"]
        and s.contact_probability == line["contact_probability"]
        and s.contact is line["contact"]
        and same_float(s.location_mm, nan_or(line["location_mm"]))
        and same_float(s.refined_location_mm, nan_or(line["refined_location_mm"]))
        and same_float(s.force_n, nan_or(line["force_n"]))
        and (len(s.force_distribution) > 0)
        == (line["contact"] and not line["regressor_skipped"])
        and s.host_time_ns >= s.frame_host_time_ns
    )


def test_estimates_over_dds_equal_the_json_lines(live: LiveRun) -> None:
    assert len(live.lines) >= 100, live.stderr[-2000:]
    received = live.estimates
    assert len(received) >= 50, (len(received), live.stderr[-2000:])
    # Both are in publication order (DDS reliable delivery keeps it). A frame time may name
    # two lines (frames read together share their host receive time), so each sample is
    # paired with the next line that has its frame time and its values.
    matched: list[int] = []
    i = 0
    for s in received:
        j = i
        while j < len(live.lines) and not estimate_equals_line(s, live.lines[j]):
            j += 1
        same_time = [
            line for line in live.lines if line["time_ns"] == s.frame_host_time_ns
        ]
        assert j < len(live.lines), (
            f"no JSON line after line {i} equals the estimate {s}; "
            f"lines of its frame time: {same_time}"
        )
        matched.append(j)
        i = j + 1
    # Reliable: once the subscriber was matched, no estimate went missing (the first ones
    # were published before discovery completed, as DDS volatile durability allows).
    missing = (matched[-1] - matched[0] + 1) - len(matched)
    ros = ros2_topic_line(live.stderr, "/clf/estimate")
    assert missing <= ros["refused"], (
        missing,
        len(matched),
        ros,
    )
    assert len(live.lines) - matched[-1] <= 5, (len(live.lines), matched[-1])
    assert ros["published"] == len(live.lines)
    assert ros["subscribers"] >= 1


def test_dds_samples_are_the_mcap_messages(live: LiveRun) -> None:
    """The DDS payloads and the MCAP payloads come from one encoder: same values."""
    estimates: dict[tuple[int, int], Any] = {}
    strain: dict[int, Any] = {}
    with live.mcap.open("rb") as f:
        for _schema, channel, _message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=["/clf/estimate", "/odisi/strain"]):
            if channel.topic == "/clf/estimate":
                estimates[(msg.frame_host_time_ns, msg.host_time_ns)] = msg
            else:
                strain[msg.sequence] = msg
    assert len(estimates) == len(live.lines)
    for s in live.estimates:
        m = estimates[(s.frame_host_time_ns, s.host_time_ns)]
        for name in s.__annotations__:
            a, b = getattr(s, name), getattr(m, name)
            if isinstance(a, float):
                assert same_float(a, b), name
            elif isinstance(a, list):
                assert a == list(b), name
            else:
                assert a == b, name
    assert len(live.strain) >= 20, (len(live.strain), live.stderr[-2000:])
    json_seqs = {line["sequence"]: line["time_ns"] for line in live.lines}
    for s in live.strain:
        m = strain[s.sequence]
        assert s.host_time_ns == json_seqs[s.sequence] == m.host_time_ns
        assert s.channel == m.channel == 1
        assert len(s.strain) == len(m.strain) == 263
        assert all(same_float(a, b) for a, b in zip(s.strain, m.strain))
        assert list(s.quality) == list(m.quality)
        assert s.device_time_zone == m.device_time_zone
        assert (s.device_year, s.device_millisecond) == (
            m.device_year,
            m.device_millisecond,
        )
        assert s.gauge_pitch_mm == m.gauge_pitch_mm


def test_type_names_and_qos_are_what_ros2_expects(live: LiveRun) -> None:
    est = live.matched["estimate"]
    assert len(est) == 1, est
    e = est[0]
    assert e.topic_name == "rt/clf/estimate"
    assert e.type_name == "clf_msgs::msg::dds_::ContactEstimate_"
    assert isinstance(e.qos[Policy.Reliability], Policy.Reliability.Reliable), e.qos
    assert e.qos[Policy.Durability] in (None, Policy.Durability.Volatile), e.qos
    strain = live.matched["strain"]
    assert len(strain) == 1, strain
    s = strain[0]
    assert s.topic_name == "rt/odisi/strain"
    assert s.type_name == "clf_msgs::msg::dds_::StrainFrame_"
    assert s.qos[Policy.Reliability] == Policy.Reliability.BestEffort, s.qos
    assert s.qos[Policy.Durability] in (None, Policy.Durability.Volatile), s.qos
    # The controls: a type name that is not rosidl's, and a reliable reader of a best-effort
    # topic, are not matched by Cyclone; the second is reported as incompatible QoS.
    assert live.wrong_type_matches == 0
    assert live.reliable_strain_matches == 0
    assert live.reliable_strain_incompatible >= 1


# --- record --ros2-streams: the device streams -------------------------------------------------


def same_value(a: Any, b: Any) -> bool:
    if isinstance(a, float):
        return same_float(a, float(b))
    if isinstance(a, list):
        return a == list(b)
    return a == b


def test_record_publishes_the_device_streams_it_logs(tmp_path: Path) -> None:
    exe = build_clf_rig()
    domain = DOMAIN_BASE + 3
    force_type = REGISTRY.get("clf_msgs/msg/Force")
    actuator_type = REGISTRY.get("clf_msgs/msg/ActuatorState")
    dp = DomainParticipant(domain)
    readers = {
        "/gauge/force": DataReader(
            dp, Topic(dp, "rt/gauge/force", force_type), qos=sensor_data_qos()
        ),
        "/actuator/state": DataReader(
            dp, Topic(dp, "rt/actuator/state", actuator_type), qos=sensor_data_qos()
        ),
    }
    # Control: a reliable reader of a best-effort stream must not match.
    dp2 = DomainParticipant(domain)
    reliable_force = DataReader(
        dp2, Topic(dp2, "rt/gauge/force", force_type), qos=ros_default_qos()
    )
    collector = Collector(readers)
    collector.start()
    procs = Procs()
    try:
        rec = procs.start(
            [
                str(exe),
                "record",
                "--config",
                str(RIG_CONFIG),
                "--test",
                "cv3",
                "--out",
                str(tmp_path),
                "--quiet",
                "--ros2",
                "--ros2-streams",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            env=ros_env(domain),
        )
        # The in-process virtual rig: bring-up, settle, the start of the approach; then the
        # operator's Ctrl-C (the motor stops, the file is closed).
        time.sleep(8.0)
        rec.send_signal(signal.SIGINT)
        _, stderr = rec.communicate(timeout=120)
        time.sleep(0.5)
        incompatible = (
            reliable_force.get_requested_incompatible_qos_status().total_count
        )
        reliable_matches = len(reliable_force.get_matched_publications())
    finally:
        collector.stop.set()
        collector.join(timeout=10)
        procs.stop_all()
    # 130: the operator's stop; 3: an interlock of a loaded machine (strain late) ended it
    # first. Either way the file is closed and holds what was logged.
    assert rec.returncode in (0, 3, 130), stderr[-3000:]
    logged: dict[str, dict[int, Any]] = {k: {} for k in readers}
    with (tmp_path / "cv3.mcap").open("rb") as f:
        for _schema, channel, _message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=list(readers)):
            logged[channel.topic][msg.host_time_ns] = msg
    for topic, type_name in (
        ("/gauge/force", "clf_msgs::msg::dds_::Force_"),
        ("/actuator/state", "clf_msgs::msg::dds_::ActuatorState_"),
    ):
        received = collector.samples[topic]
        assert len(received) >= 20, (topic, len(received), stderr[-2000:])
        for s in received:
            m = logged[topic].get(s.host_time_ns)
            assert m is not None, (topic, s)
            for name in s.__annotations__:
                assert same_value(getattr(s, name), getattr(m, name)), (
                    topic,
                    name,
                    s,
                    m,
                )
        ros = ros2_topic_line(stderr, topic)
        # Every reading the recording logged was published (and nothing was refused).
        assert ros["published"] >= len(logged[topic]) > 0, (
            topic,
            ros,
            len(logged[topic]),
        )
        assert ros["refused"] == 0, ros
        matched = collector.matched[topic]
        assert len(matched) == 1, matched
        assert matched[0].topic_name == "rt" + topic
        assert matched[0].type_name == type_name
        assert matched[0].qos[Policy.Reliability] == Policy.Reliability.BestEffort
    # Without --infer there is no estimate topic; and the reliable control did not match.
    assert "/clf/estimate (" not in stderr, stderr[-2000:]
    assert reliable_matches == 0
    assert incompatible >= 1


# --- the estimator is not slowed by the publisher ---------------------------------------------


def test_no_subscriber_and_a_stalled_subscriber_leave_the_estimator_alone(
    tmp_path: Path,
) -> None:
    """Three infers on one stream at the same time: without --ros2, with --ros2 and nobody
    listening, with --ros2 and a reliable subscriber that never takes a sample (keep-all with
    a small resource limit, so it stops acknowledging). Frame counts and latency percentiles
    must agree within the noise of three processes sharing two cores."""
    exe = build_clf_rig()
    quiet_domain, stalled_domain = DOMAIN_BASE + 1, DOMAIN_BASE + 2
    seconds = 8.0
    procs = Procs()
    try:
        # The stalled subscriber lives in a process of its own: Cyclone takes most of a minute
        # to delete a keep-all reader holding rejected samples of a writer that has left, so it
        # reports and exits without tearing down.
        stalled = procs.start(
            [
                sys.executable,
                __file__,
                "stalled-reader",
                str(stalled_domain),
                str(seconds + 6),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert stalled.stdout is not None
        assert stalled.stdout.readline().strip() == "ready"
        ep = start_sim(procs, exe)
        shared = start_fanout(procs, ep["odisi"], 3)
        runs = {
            "plain": procs.start(
                infer_cmd(exe, shared, ep["control"], seconds),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            ),
            "quiet": procs.start(
                infer_cmd(exe, shared, ep["control"], seconds, "--ros2"),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                env=ros_env(quiet_domain),
            ),
            "stalled": procs.start(
                infer_cmd(exe, shared, ep["control"], seconds, "--ros2"),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                env=ros_env(stalled_domain),
            ),
        }
        errs = {k: p.communicate(timeout=240)[1] for k, p in runs.items()}
        for k, p in runs.items():
            assert p.returncode == 0, (k, errs[k][-3000:])
        report = json.loads(stalled.communicate(timeout=60)[0])
    finally:
        procs.stop_all()
    n = {k: summary_numbers(e) for k, e in errs.items()}
    base = n["plain"]
    assert base["estimates"] >= 100, n
    for k in ("quiet", "stalled"):
        r = n[k]
        # The relay gives every client the same frames; the estimator keeps up with them or
        # drops (newest-only) the same share as the run without --ros2.
        assert r["frames"] >= 0.85 * base["frames"], (k, n)
        assert r["estimates"] >= 0.85 * base["estimates"], (k, n)
        # (Up to an eighth more frames skipped: three estimators sharing two cores with the
        # rest of the machine; a publisher that blocked the estimator would skip most of them.)
        assert r["dropped"] <= base["dropped"] + 0.125 * base["frames"] + 10, (k, n)
        assert r["p50"] <= 1.5 * base["p50"] + 50.0, (k, n)
        assert r["p90"] <= 1.5 * base["p90"] + 100.0, (k, n)
        assert r["p99"] <= 2.0 * base["p99"] + 500.0, (k, n)
    quiet = ros2_topic_line(errs["quiet"], "/clf/estimate")
    assert quiet["subscribers"] == 0 and quiet["published"] == n["quiet"]["estimates"]
    stall = ros2_topic_line(errs["stalled"], "/clf/estimate")
    # The stalled subscriber was matched and did stall: it refused samples once its four
    # slots were full (and stopped acknowledging them), while the estimator went on.
    assert stall["subscribers"] >= 1 and report["matched"] >= 1, (report, stall)
    assert report["rejected"] > 0, report


def stalled_reader(domain: int, seconds: float) -> None:
    """A reliable keep-all reader of /clf/estimate with room for 4 samples that never takes
    one: prints `ready`, then after `seconds` a JSON report, and exits without cleaning up."""
    dp = DomainParticipant(domain)
    reader = DataReader(
        dp,
        Topic(dp, "rt/clf/estimate", REGISTRY.get("clf_msgs/msg/ContactEstimate")),
        qos=Qos(
            Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
            Policy.History.KeepAll,
            Policy.ResourceLimits(
                max_samples=4, max_instances=1, max_samples_per_instance=4
            ),
        ),
    )
    print("ready", flush=True)
    deadline = time.monotonic() + seconds
    matched = 0
    while time.monotonic() < deadline:
        matched = max(matched, len(reader.get_matched_publications()))
        time.sleep(0.1)
    report = {
        "matched": matched,
        "rejected": reader.get_sample_rejected_status().total_count,
    }
    print(json.dumps(report), flush=True)
    os._exit(0)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "stalled-reader":
        stalled_reader(int(sys.argv[2]), float(sys.argv[3]))
