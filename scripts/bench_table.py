#!/usr/bin/env python3
"""`make bench`: every bench of the workspace, then one table of the figures.

Runs the headline bench (`benches/headline.rs`: OMSP bytes in, estimate line out) and each
crate's benches, keeps each output under ``--out`` (default ``reports/bench``), and writes
``table.md`` there: figure, goal, the Python path measured in the same run, and the machine
(CPU, cores, load average during the bench: the machine may be shared). Benches whose figures
are not tabulated here keep their full output in their log. Standard library only.

    python3 scripts/bench_table.py [--out DIR] [--only NAME ...] [--cargo CARGO]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# (name, cargo bench arguments)
BENCHES = [
    ("headline", ["-p", "clf-rig-benches", "--bench", "headline"]),
    ("odisi-decode", ["-p", "odisi", "--bench", "decode"]),
    ("clf-infer-latency", ["-p", "clf-infer", "--bench", "latency_distribution"]),
    ("clf-infer-cascade", ["-p", "clf-infer", "--bench", "cascade"]),
    ("odisi-stream", ["-p", "odisi", "--bench", "stream"]),
    ("actuator-codec", ["-p", "actuator", "--bench", "codec"]),
    ("actuator-poll", ["-p", "actuator", "--bench", "poll"]),
    ("gauge-poll-rate", ["-p", "gauge", "--bench", "poll_rate"]),
    ("mocap-label", ["-p", "mocap", "--bench", "label"]),
    ("rig-sim", ["-p", "rig-sim"]),
    ("recording-writer", ["-p", "recording", "--bench", "writer"]),
    ("recording-dataset", ["-p", "recording", "--bench", "dataset"]),
    ("clf-rig-replay", ["-p", "clf-rig", "--bench", "replay"]),
]

UNIT_US = {"ns": 1e-3, "µs": 1.0, "us": 1.0, "ms": 1e3, "s": 1e6}


def criterion_us(text: str, name: str) -> float | None:
    """The middle estimate of criterion's `time: [lo mid hi]` after the line naming `name`."""
    m = re.search(
        re.escape(name) + r"\s*\n?\s*time:\s*\[\S+ \S+ (\S+) (\S+) \S+ \S+\]", text
    )
    return float(m.group(1)) * UNIT_US[m.group(2)] if m else None


def percentiles(text: str, label: str) -> tuple[float, float] | None:
    """p50 and p99 (µs) of the summary line starting with `label`."""
    for line in text.splitlines():
        if line.startswith(label):
            p50 = re.search(r"p50\s+([\d.]+)", line)
            p99 = re.search(r"p99\s+([\d.]+)", line)
            if p50 and p99:
                return float(p50.group(1)), float(p99.group(1))
    return None


def fmt(v: float | None, unit: str = "µs") -> str:
    if v is None:
        return "–"
    return f"{v:,.1f} {unit}" if v < 100 else f"{v:,.0f} {unit}"


def rows_for(name: str, text: str) -> list[tuple[str, str, str, str]]:
    """(figure, measured, goal, Python or the previous path in the same run) rows of one
    bench's output."""
    rows = []
    if name == "headline":
        line = next((ln for ln in text.splitlines()[::-1] if ln.startswith("{")), "{}")
        v = json.loads(line)
        r = (
            (v.get("rust") or {}).get("undisturbed")
            or (v.get("rust") or {}).get("all")
            or {}
        )
        py = (v.get("python") or {}).get("torch") or {}
        ort = (v.get("python") or {}).get("onnxruntime") or {}
        rows.append(
            (
                "headline: OMSP bytes → estimate line, p50 / p99 (not descheduled)",
                f"{fmt(r.get('p50_us'))} / {fmt(r.get('p99_us'))}",
                "–",
                (
                    f"torch eager {fmt(py.get('clean_p50_us'))} / {fmt(py.get('clean_p99_us'))}; "
                    f"onnxruntime {fmt(ort.get('clean_p50_us'))} / {fmt(ort.get('clean_p99_us'))}"
                ),
            )
        )
    elif name == "odisi-decode":
        for gauges, goal in ((263, "≤ 4 µs"), (10_000, "≤ 150 µs")):
            cpu = criterion_us(text, f"decode_measurement_thread_cpu/{gauges}_gauges")
            py = re.search(
                rf"measurement_{gauges}\.omsp .*cpu_median_us=([\d.]+)", text
            )
            rows.append(
                (
                    f"OMSP decode, {gauges} gauges (thread CPU time)",
                    fmt(cpu),
                    goal,
                    f"json.loads {fmt(float(py.group(1)) if py else None)}",
                )
            )
    elif name == "clf-infer-latency":
        c = percentiles(text, "cascade, contact frame (not descheduled)")
        py = percentiles(text, "python sklearn+torch eager, contact (not descheduled)")
        ort = percentiles(text, "python sklearn+onnxruntime, contact (not descheduled)")
        rows.append(
            (
                "cascade, one contact frame, p50 / p99 (not descheduled)",
                f"{fmt(c[0])} / {fmt(c[1])}" if c else "–",
                "≤ 40 µs / ≤ 100 µs",
                (f"torch eager {fmt(py[0])} / {fmt(py[1])}" if py else "torch eager –")
                + (f"; onnxruntime {fmt(ort[0])} / {fmt(ort[1])}" if ort else ""),
            )
        )
        m = re.search(r"replay \(regress every frame\).*?([\d.]+) frames/s", text)
        rate = f"{float(m.group(1)):,.0f} frames/s" if m else "–"
        for batch in (16, 64):
            b = re.search(
                rf"replay \(every frame, batch {batch}\).*?([\d.]+) frames/s", text
            )
            rows.append(
                (
                    f"replay, regress every frame, one core, batches of {batch}",
                    f"{float(b.group(1)):,.0f} frames/s" if b else "–",
                    "≥ 30,000 frames/s",
                    f"previous (frame by frame) {rate}",
                )
            )
    return rows


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    rustc = subprocess.run(
        ["rustc", "--version"], check=False, capture_output=True, text=True
    ).stdout.strip()
    return f"{model}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}, {rustc}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "bench")
    ap.add_argument("--only", nargs="*", help="bench names to run (default: all)")
    ap.add_argument("--cargo", default=os.environ.get("CARGO", "cargo"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    selected = [b for b in BENCHES if not args.only or b[0] in args.only]
    if not selected:
        print(
            f"no bench named {args.only}; known: {[b[0] for b in BENCHES]}",
            file=sys.stderr,
        )
        return 2
    table = []
    failed = []
    for name, cargo_args in selected:
        cmd = [args.cargo, "bench", "--locked", *cargo_args]
        print(f"== {name}: {' '.join(cmd)}", flush=True)
        load0 = os.getloadavg()[0]
        t = time.monotonic()
        proc = subprocess.run(
            cmd, check=False, cwd=ROOT, capture_output=True, text=True
        )
        secs = time.monotonic() - t
        load1 = os.getloadavg()[0]
        log = args.out / f"{name}.log"
        log.write_text(
            f"$ {' '.join(cmd)}\n{proc.stdout}\n--- stderr ---\n{proc.stderr}"
        )
        load = f"{load0:.1f} → {load1:.1f}"
        if proc.returncode != 0:
            failed.append(name)
            table.append((name, "failed", "–", "–", load, log.name))
            print(f"   failed ({proc.returncode}), see {log}", flush=True)
            continue
        rows = rows_for(name, proc.stdout)
        for fig, val, goal, py in rows:
            table.append((fig, val, goal, py, load, log.name))
        if not rows:
            table.append(
                (f"{name} (figures in its log)", "see log", "–", "–", load, log.name)
            )
        print(f"   {secs:.0f} s, load average {load}", flush=True)
    lines = [
        "# clf-rig benches",
        "",
        (
            f"Machine: {machine()}. Run {_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} UTC by "
            "`make bench`. Load average: 1-minute, before → after each bench."
        ),
        "",
        "| figure | clf-rig | goal | Python or previous path, same run | load | log |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {' | '.join(r)} |" for r in table]
    text = "\n".join(lines) + "\n"
    (args.out / "table.md").write_text(text)
    print()
    print(text)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
