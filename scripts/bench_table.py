#!/usr/bin/env python3
"""`make bench`: every bench of the workspace, then one table of the figures.

Runs the headline bench (`benches/headline.rs`: OMSP bytes in, estimate line out), each crate's
benches and the regressor's training epoch (`py/scripts/time_training.py`), keeps each output
under ``--out`` (default ``reports/bench``) as ``NAME.log``, and writes ``table.md`` there: the
figure, clf-rig's value, the goal, the Python or previous path measured in the same run, and the
machine (load average before and after that bench, and when it ran: the machine may be shared).
``--only NAME ...`` runs some of the benches; the table still lists every bench that has a log
in ``--out``, each from its own last run, so a long set can be run in parts. Benches whose
figures are not tabulated here keep their full output in their log. Standard library only.

    python3 scripts/bench_table.py [--out DIR] [--only NAME ...] [--cargo CARGO] [--python PY]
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

# (name, cargo bench arguments); "training" is the Python script, not a cargo bench
BENCHES = [
    ("headline", ["-p", "clf-rig-benches", "--bench", "headline"]),
    ("odisi-decode", ["-p", "odisi", "--bench", "decode"]),
    ("clf-infer-latency", ["-p", "clf-infer", "--bench", "latency_distribution"]),
    ("clf-infer-cascade", ["-p", "clf-infer", "--bench", "cascade"]),
    ("training", []),
    ("odisi-stream", ["-p", "odisi", "--bench", "stream"]),
    ("actuator-codec", ["-p", "actuator", "--bench", "codec"]),
    ("actuator-poll", ["-p", "actuator", "--bench", "poll"]),
    ("gauge-poll-rate", ["-p", "gauge", "--bench", "poll_rate"]),
    ("mocap-label", ["-p", "mocap", "--bench", "label"]),
    ("rig-sim", ["-p", "rig-sim", "--bench", "solve"]),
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
        for gauges in (263, 10_000):
            fast = criterion_us(
                text, f"decode_parts_thread_cpu/json_fast_path_{gauges}_gauges"
            )
            previous = criterion_us(
                text,
                f"decode_parts_thread_cpu/json_fast_path_element_by_element_{gauges}_gauges",
            )
            rows.append(
                (
                    f"OMSP JSON fast path alone, {gauges} gauges (thread CPU time)",
                    fmt(fast),
                    "–",
                    f"previous (number arrays element by element) {fmt(previous)}",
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
    elif name == "training":
        line = next((ln for ln in text.splitlines()[::-1] if ln.startswith("{")), "{}")
        v = json.loads(line)
        names = {"paper": "CnnFilm (paper)", "clf2": "LocalNet (clf2)"}
        for recipe, r in (v.get("recipes") or {}).items():
            cur, prev = r.get("current") or {}, r.get("previous") or {}
            same = (
                "identical weights" if r.get("identical_weights") else "weights DIFFER"
            )
            figure = (
                f"training, one epoch of {names.get(recipe, recipe)}, "
                f"{r.get('contact_frames', 0):,} contact frames of {v.get('frames', 0):,}, "
                f"{v.get('threads')} torch thread"
            )
            value = (
                f"{cur.get('epoch_s', float('nan')):.2f} s "
                f"({r.get('speedup', float('nan')):.2f}x)"
            )
            previous = (
                f"previous loop {prev.get('epoch_s', float('nan')):.2f} s, {same}"
            )
            rows.append((figure, value, "½ the previous loop's", previous))
    elif name == "odisi-stream":
        m = re.search(
            r"newest-only @1 kHz.*?p50 (\S+ µs), p90 \S+ µs, p99 (\S+ µs)", text
        )
        if m:
            rows.append(
                (
                    "OMSP stream at 1 kHz, newest-only: latency write → consumer, p50 / p99",
                    f"{m.group(1)} / {m.group(2)}",
                    "–",
                    "–",
                )
            )
        m = re.search(
            r"lossless @1 kHz, ([\d.]+) s: simulator sent (\d+).*?lost (\d+)", text
        )
        if m:
            rows.append(
                (
                    f"OMSP stream at 1 kHz, lossless, {m.group(1)} s: measurements lost",
                    f"{m.group(3)} of {int(m.group(2)):,}",
                    "0",
                    "–",
                )
            )
    elif name == "gauge-poll-rate":
        for m in re.finditer(
            r"^\s+(with unit|numeric only), line model, sim thread\s+([\d.]+) polls/s.*?"
            r"wire limit\s+([\d.]+)/s",
            text,
            re.MULTILINE,
        ):
            rows.append(
                (
                    f"DFG55 ?C polls per second over a pty at 115 200 baud ({m.group(1)})",
                    f"{float(m.group(2)):,.0f}/s",
                    f"the wire's {float(m.group(3)):,.0f}/s",
                    "–",
                )
            )
    if not rows:
        rows = criterion_rows(text)
    return rows


def criterion_rows(text: str) -> list[tuple[str, str, str, str]]:
    """One row per criterion benchmark of a bench without rows of its own: the middle
    estimate of its time (and of its throughput, if it reports one)."""
    rows = []
    pat = re.compile(
        r"^(\S[^\n]*?)\s*\n?\s+time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]"
        r"(?:\s*\n\s+thrpt:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\])?",
        re.MULTILINE,
    )
    for m in pat.finditer(text):
        us = float(m.group(2)) * UNIT_US.get(m.group(3), float("nan"))
        value = f"{us * 1e3:.0f} ns" if us < 1.0 else fmt(us)
        if m.group(4):
            value += f" ({m.group(4)} {m.group(5)})"
        rows.append((m.group(1).strip(), value, "–", "–"))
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


def command(name: str, cargo_args: list[str], args: argparse.Namespace) -> list[str]:
    if name == "training":
        return [args.python, "py/scripts/time_training.py", "--json"]
    return [args.cargo, "bench", "--locked", *cargo_args]


def run(name: str, cmd: list[str], out: Path) -> bool:
    """Run one bench; its log starts with one line of JSON: the command, when, the load."""
    print(f"== {name}: {' '.join(cmd)}", flush=True)
    env = dict(os.environ)
    if (
        name == "training"
    ):  # the package of this checkout (its native module built in place)
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(ROOT / "py" / "python"), env.get("PYTHONPATH")) if p
        )
    load0 = os.getloadavg()[0]
    started = _dt.datetime.now(_dt.UTC)
    t = time.monotonic()
    proc = subprocess.run(
        cmd, check=False, cwd=ROOT, capture_output=True, text=True, env=env
    )
    secs = time.monotonic() - t
    load1 = os.getloadavg()[0]
    meta = {
        "cmd": cmd,
        "utc": f"{started:%Y-%m-%d %H:%M}",
        "seconds": round(secs),
        "load": [load0, load1],
        "returncode": proc.returncode,
    }
    (out / f"{name}.log").write_text(
        f"{json.dumps(meta)}\n$ {' '.join(cmd)}\n{proc.stdout}\n--- stderr ---\n{proc.stderr}"
    )
    if proc.returncode != 0:
        print(f"   failed ({proc.returncode}), see {out / (name + '.log')}", flush=True)
        return False
    print(f"   {secs:.0f} s, load average {load0:.1f} → {load1:.1f}", flush=True)
    return True


def table_rows(name: str, out: Path) -> list[tuple[str, ...]]:
    """The table's rows of one bench from its log (none if it has no log of this format)."""
    log = out / f"{name}.log"
    try:
        head, _, rest = log.read_text().partition("\n")
        meta = json.loads(head)
    except (OSError, ValueError):
        return []
    stdout = rest.partition("\n")[2].rsplit("\n--- stderr ---\n", 1)[0]
    l0, l1 = meta["load"]
    where = f"load {l0:.1f} → {l1:.1f}, {meta['utc']} UTC"
    if meta["returncode"] != 0:
        return [(name, "failed", "–", "–", where, log.name)]
    rows = rows_for(name, stdout)
    if not rows:
        return [(f"{name} (figures in its log)", "see log", "–", "–", where, log.name)]
    return [(*r, where, log.name) for r in rows]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "bench")
    ap.add_argument("--only", nargs="*", help="bench names to run (default: all)")
    ap.add_argument("--cargo", default=os.environ.get("CARGO", "cargo"))
    ap.add_argument("--python", default=os.environ.get("CLF_PYTHON", sys.executable))
    ap.add_argument(
        "--table-only",
        action="store_true",
        help="run nothing: rewrite table.md from the logs",
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(args.only or []) - {b[0] for b in BENCHES})
    if unknown:
        print(
            f"no bench named {unknown}; known: {[b[0] for b in BENCHES]}",
            file=sys.stderr,
        )
        return 2
    selected = [b for b in BENCHES if not args.only or b[0] in args.only]
    if args.table_only:
        selected = []
    failed = [
        name
        for name, cargo_args in selected
        if not run(name, command(name, cargo_args, args), args.out)
    ]
    table = [r for name, _ in BENCHES for r in table_rows(name, args.out)]
    lines = [
        "# clf-rig benches",
        "",
        (
            f"Machine: {machine()}. Written {_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} UTC by "
            "`make bench` (`scripts/bench_table.py`; `BENCH_ONLY=...` runs some benches, the "
            "others keep their last log). Each figure comes from one bench run, beside the "
            "Python or previous path in the same run; machine: the 1-minute load average "
            "before → after that bench, and when it ran; log: the bench's full output, written "
            "beside this table."
        ),
        "",
        "| figure | clf-rig | goal | Python or previous path, same run | machine | log |",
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
