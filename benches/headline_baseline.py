#!/usr/bin/env python3
"""The paper-style Python path of the headline bench: OMSP bytes in, estimate line out.

Reads the frame the Rust bench wrote (one NUL-terminated OMSP measurement), then per
iteration: strip the NUL and the ``\\r\\n`` + 4-hex trailer, ``json.loads``, the strain as a
float32 numpy array (``null`` → NaN), the cascade of ``crates/clf-infer/benches/
python_baseline.py`` (numpy preprocessing, scikit-learn ``predict_proba`` on the bundle's trees,
the bundle's ONNX weights in PyTorch eager, or in onnxruntime), and the estimate line as
``json.dumps``. The CRC is not checked (Python's standard library has no CRC-16/ARC), which
favours Python. Prints summary lines and one JSON line (µs).

    $VENV/bin/python benches/headline_baseline.py --bundle models/paper \\
        --frame target/headline-bench/measurement_263.omsp --motor-mm 4.2
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(
    0, str(Path(__file__).resolve().parent.parent / "crates/clf-infer/benches")
)

from python_baseline import BaselineError, PaperPath, show, time_it


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path, required=True)
    ap.add_argument("--frame", type=Path, required=True)
    ap.add_argument("--motor-mm", type=float, required=True)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args()
    try:
        path = PaperPath(args.bundle)
        path.check_golden()
    except BaselineError as e:
        print(f"python baseline: {e}", file=sys.stderr)
        return 1
    raw = args.frame.read_bytes()
    motor = args.motor_mm

    def run(tau) -> str:
        text = raw[: raw.index(b"\0")][:-6]
        msg = json.loads(text)
        frame = np.array(
            [np.nan if v is None else v for v in msg["data"]], dtype=np.float32
        )
        t0 = time.perf_counter_ns()
        p, force, loc = path.estimate(frame, motor, tau)
        return json.dumps(
            {
                "time_ns": time.time_ns(),
                "sequence": msg["sequence number"],
                "contact_probability": p,
                "contact": force is not None,
                "location_mm": loc,
                "force_n": force,
                "latency_us": (time.perf_counter_ns() - t0) / 1000.0,
            }
        )

    results = {}
    for key, name, tau in (
        ("torch", "python, json.loads+sklearn+torch eager", path.tau_torch),
        ("onnxruntime", "python, json.loads+sklearn+onnxruntime", path.tau_ort),
    ):
        if not json.loads(run(tau))["contact"]:
            print("python baseline: the frame is not a contact frame", file=sys.stderr)
            return 1
        r = time_it(lambda tau=tau: run(tau), args.iterations, args.warmup)
        show(name, r)
        results[key] = r
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
