"""Time the full leave-one-test-id cross-validation (the speed target: <= 20 min on 2 cores).

    python py/scripts/time_cv.py DATASET.npz [--jobs 2] [cv options...]

prints the wall time of preprocessing and of the cross-validation, and the table. With
``--stand-in FRAMES_PER_REP`` instead of a dataset it times a dataset of the default's shape
(16 test ids x 3 repetitions x FRAMES_PER_REP frames, 263 gauges, ~15 % in contact) whose strain
is a simple bump model: for timing only, its metrics mean nothing.
"""

from __future__ import annotations

import resource
import sys
import time

import numpy as np

from clf_rig import cli, cv, report, train
from clf_rig.dataset import PAPER_TEST_IDS, Dataset


def stand_in(frames_per_rep: int, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    s = np.arange(263) * 0.65
    rows = []
    for k, t in enumerate(PAPER_TEST_IDS):
        loc = 10.0 + 150.0 * (k % 8) / 7.0
        sign = 1.0 if t.startswith("cv") else -1.0
        for rep in (1, 2, 3):
            for i in range(frames_per_rep):
                phase = i / frames_per_rep
                motor = 8.0 * min(phase, 1 - phase) * 2
                force = (
                    max(0.0, 0.1 * (1 - abs(phase - 0.5) / 0.075))
                    if abs(phase - 0.5) < 0.075
                    else 0.0
                )
                contact = force >= 0.01
                strain = sign * 40.0 * motor * (1 - s / 170.0)
                strain = strain + sign * 3000 * force * np.exp(-((s - loc) ** 2) / 150.0)
                strain = strain + rng.normal(0, 3.0, 263)
                rows.append(
                    (
                        strain.astype(np.float32),
                        motor,
                        force,
                        contact,
                        loc if contact else np.nan,
                        t,
                        rep,
                        i * 50_000_000,
                    )
                )
    cols = list(zip(*rows))
    return Dataset(
        np.stack(cols[0]),
        np.array(cols[1]),
        np.array(cols[2]),
        np.array(cols[3]),
        np.array(cols[4]),
        np.array(cols[5]),
        np.array(cols[6]),
        np.array(cols[7], dtype=np.uint64),
        meta={"source": "timing stand-in"},
    )


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the fold workers)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime


def main() -> int:
    ap = cli.parser()
    sub = ap._subparsers._group_actions[0].choices["cv"]  # reuse the cv options
    sub.prog = "time_cv.py"
    sub.add_argument("--stand-in", type=int, default=0, metavar="FRAMES_PER_REP")
    argv = sys.argv[1:]
    if argv and argv[0].startswith("--stand-in"):
        argv = ["-", *argv]
    a = sub.parse_args([*argv, "--out", "/tmp/clf_rig_time_cv"] if "--out" not in argv else argv)
    t0 = time.perf_counter()
    d = stand_in(a.stand_in) if a.stand_in else Dataset.load(a.data)
    cfg = cli._config(a)
    t1 = time.perf_counter()
    prep = train.prepare(d, cfg)
    t2 = time.perf_counter()
    c2 = _cpu()
    res = cv.cross_validate(prep, cfg, jobs=a.jobs)
    t3 = time.perf_counter()
    c3 = _cpu()
    print(
        f"frames {len(d)} ({int(d.contact.sum())} in contact), test ids {len(d.test_ids)}, "
        f"jobs {a.jobs}, epochs {cfg.cnn.epochs}, dims {cfg.gb.dims}"
    )
    print(
        f"load {t1 - t0:.1f} s, preprocess {t2 - t1:.1f} s, cross-validation {t3 - t2:.1f} s "
        f"({(t3 - t2) / 60:.1f} min wall, {(c3 - c2) / 60:.1f} min CPU over all processes)"
    )
    print(report.table_markdown(res))
    print({k: round(v, 4) for k, v in res.mean.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
