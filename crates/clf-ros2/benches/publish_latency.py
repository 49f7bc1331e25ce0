#!/usr/bin/env python3
"""Estimate-to-DDS-publish latency of `clf-rig infer --ros2` at 100 Hz, beside `infer` without
`--ros2`, in the same run.

The virtual rig (`clf-rig sim`, 100 Hz strain) feeds two `infer` processes at once through
`scripts/omsp_fanout.py`: one plain, one with `--ros2 --ros2-streams` and an Eclipse Cyclone
DDS subscriber on `rt/clf/estimate` (ROS default QoS) and `rt/odisi/strain` (sensor data), so
the publisher does the work of a graph with a listener. Both summaries are printed side by
side: frames, estimates, cascade latency percentiles, and for the ROS 2 run the time from an
estimate being made to its DDS write returning (`message to publish`, per topic, with the time
inside the write beside it; for strain frames it counts from the frame's arrival, so it includes
the cascade). Target: estimate p99 <= 1 ms. DDS stays on the loopback interface.

Run (from the repository root, after `cargo build --release -p clf-rig --features ros2`):
    $VENV/bin/python crates/clf-ros2/benches/publish_latency.py [--seconds 30] [--profile release]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "tests" / "python"))

import test_ros2_dds as t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--profile", choices=["release", "debug"], default="release")
    ap.add_argument("--domain", type=int, default=t.DOMAIN_BASE)
    a = ap.parse_args()
    exe = t._cargo_target_dir() / a.profile / "clf-rig"
    if not exe.exists():
        print(
            f"no {exe}: cargo build --{a.profile} -p clf-rig --features ros2",
            file=sys.stderr,
        )
        return 2

    dp = t.DomainParticipant(a.domain)
    readers = {
        "estimate": t.DataReader(
            dp,
            t.Topic(
                dp, "rt/clf/estimate", t.REGISTRY.get("clf_msgs/msg/ContactEstimate")
            ),
            qos=t.ros_default_qos(),
        ),
        "strain": t.DataReader(
            dp,
            t.Topic(dp, "rt/odisi/strain", t.REGISTRY.get("clf_msgs/msg/StrainFrame")),
            qos=t.sensor_data_qos(),
        ),
    }
    collector = t.Collector(readers)
    collector.start()
    procs = t.Procs()
    try:
        ep = t.start_sim(procs, exe)
        shared = t.start_fanout(procs, ep["odisi"], 2)
        runs = {
            "infer": procs.start(
                t.infer_cmd(exe, shared, ep["control"], a.seconds),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            ),
            "infer --ros2": procs.start(
                t.infer_cmd(
                    exe, shared, ep["control"], a.seconds, "--ros2", "--ros2-streams"
                ),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
                env=t.ros_env(a.domain),
            ),
        }
        errs = {k: p.communicate(timeout=a.seconds + 120)[1] for k, p in runs.items()}
        time.sleep(0.3)
    finally:
        collector.stop.set()
        collector.join(timeout=10)
        procs.stop_all()
    for k, p in runs.items():
        if p.returncode != 0:
            print(f"{k} failed:\n{errs[k][-3000:]}", file=sys.stderr)
            return 1

    load = os.getloadavg()
    print(
        f"clf-rig infer at 100 Hz on the virtual rig, {a.seconds:.0f} s, {a.profile} build, "
        f"load average {load[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"{'':14} {'frames':>7} {'estimates':>9} {'dropped':>7} {'cascade p50':>11} {'p90':>7} {'p99':>7} µs"
    )
    for k, e in errs.items():
        n = t.summary_numbers(e)
        print(
            f"{k:14} {n['frames']:7.0f} {n['estimates']:9.0f} {n['dropped']:7.0f} "
            f"{n['p50']:11.1f} {n['p90']:7.1f} {n['p99']:7.1f}"
        )
    ros = errs["infer --ros2"]
    print("ROS 2 publisher (estimate made -> DDS write returned), µs:")
    ok = True
    for line in ros.splitlines():
        line = line.strip()
        if line.startswith(("/clf/estimate", "/odisi/strain")):
            print("  " + line)
            if line.startswith("/clf/estimate"):
                p99 = float(line.split("p99 ")[1].split(",")[0])
                ok = p99 <= 1000.0
    print(
        f"received by the Cyclone subscriber: {len(collector.samples['estimate'])} estimates, "
        f"{len(collector.samples['strain'])} strain frames"
    )
    print(f"target estimate p99 <= 1000 µs: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
