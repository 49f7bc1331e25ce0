#!/usr/bin/env python3
"""The paper-style Python path on the same frame as the Rust cascade bench.

Rebuilds the fixture bundle's very models (tests/fixtures/make_fixtures.py is deterministic),
checks them against the bundle's golden.json, then times one contact frame through:
numpy preprocessing (linear NaN fill, segment means, normalisation), scikit-learn
`GradientBoostingClassifier.predict_proba`, and the PyTorch CNN-FiLM in eager mode, batch 1,
under `torch.inference_mode()`, one thread. Prints a summary line and one JSON line with the
percentiles in µs. Run by `cargo bench -p clf-infer --bench latency_distribution`, or alone:

    $VENV/bin/python crates/clf-infer/benches/python_baseline.py [--iterations N]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FIXTURES = HERE.parent / "tests" / "fixtures"
sys.path.insert(0, str(FIXTURES))

import make_fixtures as mf
import torch


def preprocess(frame, dim, mean, std, motor_mm, motor_mean, motor_std):
    """Vectorised preprocessing (what a numpy pipeline would do)."""
    idx = np.arange(frame.size)
    ok = np.isfinite(frame)
    filled = (
        frame if ok.all() else np.interp(idx, idx[ok], frame[ok]).astype(np.float32)
    )
    n = filled.size
    bounds = (np.arange(dim) * n) // dim
    counts = np.diff(np.append(bounds, n))
    feats = np.add.reduceat(filled.astype(np.float64), bounds) / counts
    x = ((filled - mean) / std).astype(np.float32)
    m = np.float32((motor_mm - motor_mean) / motor_std)
    return feats, x, m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args()

    models = mf.build(mf.SEED)
    gb, model = models["gb"], models["model"]
    torch.set_num_threads(1)
    golden = json.loads((FIXTURES / "bundle" / "golden.json").read_text())
    case = next(
        c
        for c in golden["cases"]
        if c["expected"]["contact"] and None not in c["strain"]
    )
    frame = np.array(case["strain"], dtype=np.float32)
    mean = np.array(models["strain_mean"])
    std = np.array(models["strain_std"])
    args_pre = (
        mf.GB_DIM,
        mean,
        std,
        case["motor_mm"],
        models["motor_mean"],
        models["motor_std"],
    )

    # same models as the bundle: probabilities and tau of every golden case
    for c in golden["cases"]:
        f = mf.fill_nan(
            np.array(
                [np.nan if v is None else v for v in c["strain"]], dtype=np.float32
            )
        )
        x = mf.gb_features(f, mf.GB_DIM)
        assert (
            abs(
                gb.predict_proba(np.array([x]))[0, 1]
                - c["expected"]["contact_probability"]
            )
            < 1e-12
        )
        with torch.inference_mode():
            xs = torch.from_numpy(
                mf.normalise(f, models["strain_mean"], models["strain_std"])
            )[None, None]
            m = torch.tensor(
                [
                    [
                        mf.normalise_motor(
                            c["motor_mm"], models["motor_mean"], models["motor_std"]
                        )
                    ]
                ]
            )
            tau = model(xs, m)[0].numpy()
        assert np.max(np.abs(tau - np.array(c["expected"]["tau"]))) < 1e-6

    def once():
        feats, x, m = preprocess(frame, *args_pre)
        p = gb.predict_proba(feats[None, :])[0, 1]
        if p >= 0.5:
            with torch.inference_mode():
                tau = model(torch.from_numpy(x)[None, None], torch.tensor([[m]]))[0]
            j = int(torch.argmax(tau))
            return p, float(tau[j]), (j + 0.5) * mf.LENGTH_MM / mf.REGIONS
        return p, None, None

    assert once()[1] is not None, "the frame must be a contact frame"
    for _ in range(args.warmup):
        once()
    # context switches of this thread (Linux schedstat), read outside the timed section, to
    # separate samples during which the thread was descheduled (see latency_distribution.rs)
    try:
        fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
    except OSError:
        fd = None

    def switches():
        return None if fd is None else int(os.pread(fd, 96, 0).split()[2])

    ns = np.empty(args.iterations)
    clean = []
    for i in range(args.iterations):
        c0 = switches()
        t = time.perf_counter_ns()
        once()
        ns[i] = time.perf_counter_ns() - t
        if c0 is not None and c0 == switches():
            clean.append(ns[i])
    us = ns / 1000.0
    cus = np.array(clean) / 1000.0
    r = {
        "path": "numpy + scikit-learn predict_proba + PyTorch eager (batch 1, 1 thread)",
        "iterations": args.iterations,
        "mean_us": float(us.mean()),
        "p50_us": float(np.percentile(us, 50)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "clean_samples": int(cus.size),
    }
    if cus.size:
        r.update(
            clean_p50_us=float(np.percentile(cus, 50)),
            clean_p90_us=float(np.percentile(cus, 90)),
            clean_p99_us=float(np.percentile(cus, 99)),
        )
    print(
        f"{'python, contact frame (all samples)':<40} n={args.iterations:<5} mean {r['mean_us']:>7.1f} µs  "
        f"p50 {r['p50_us']:>7.1f}  p90 {r['p90_us']:>7.1f}  p99 {r['p99_us']:>7.1f}  max {r['max_us']:>8.1f}"
    )
    if cus.size:
        print(
            f"{'python, contact frame (not descheduled)':<40} n={cus.size:<5} p50 {r['clean_p50_us']:>7.1f}  "
            f"p90 {r['clean_p90_us']:>7.1f}  p99 {r['clean_p99_us']:>7.1f}"
        )
    print(json.dumps(r))


if __name__ == "__main__":
    main()
