"""Wall time of the leave-one-test-id cross-validation locally and on Ray, and Ray's cost per task.

    python py/scripts/time_ray.py DATASET.npz [cv options...]
    python py/scripts/time_ray.py --stand-in FRAMES_PER_REP [cv options...]

runs the same cross-validation (the cv options given; the dataset or the timing stand-in of
time_cv.py) four ways in one run: in this process, in two local processes (``--jobs 2``), on a
Ray instance started here with one CPU and with two CPUs (one fold per CPU, as ``--ray`` runs
it), checks that the four give the same table, and prints the wall times. Then the overhead of
a Ray task: 32 empty tasks that receive the same prepared dataset (one ``ray.put``), on two
CPUs, against the same tasks in the local pool. The README's estimates for a larger cluster are
made from these figures (fold time x tasks / cores + overhead per task).
"""

from __future__ import annotations

import os
import sys
import time

from time_cv import stand_in

from clf_rig import cli, cv, train
from clf_rig.dataset import Dataset
from clf_rig.executor import LocalExecutor, RayExecutor


def _empty(shared: object, i: int) -> int:
    return i


def _timed(label: str, run) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = run()
    dt = time.perf_counter() - t0
    print(f"{label:<28} {dt:7.1f} s", flush=True)
    return dt, out


def main() -> int:
    # a Ray instance on loopback for this run: no token authentication (no ~/.ray/auth_token);
    # read when ray is imported, which the executor does on first use
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    ap = cli.parser()
    sub = ap._subparsers._group_actions[0].choices["cv"]
    sub.prog = "time_ray.py"
    sub.add_argument("--stand-in", type=int, default=0, metavar="FRAMES_PER_REP")
    argv = sys.argv[1:]
    if argv and argv[0].startswith("--stand-in"):
        argv = ["-", *argv]
    a = sub.parse_args([*argv, "--out", "/tmp/clf_rig_time_ray"])
    d = stand_in(a.stand_in) if a.stand_in else Dataset.load(a.data)
    cfg = cli._config(a)
    prep = train.prepare(d, cfg)
    n = len(prep.data.test_ids)
    print(
        f"frames {len(d)}, folds {n}, epochs {cfg.cnn.epochs}, trees {cfg.gb.n_estimators}, "
        f"dims {cfg.gb.dims}, tune stride {cfg.gb.tune_stride}"
    )
    walls: dict[str, float] = {}
    results = {}
    walls["local, 1 process"], results["l1"] = _timed(
        "local, 1 process", lambda: cv.cross_validate(prep, cfg)
    )
    walls["local, 2 processes"], results["l2"] = _timed(
        "local, 2 processes", lambda: cv.cross_validate(prep, cfg, jobs=2)
    )
    overhead = {}
    for cpus in (1, 2):
        t0 = time.perf_counter()
        ex = RayExecutor(
            "local",
            init_kwargs={
                "num_cpus": cpus,
                "log_to_driver": False,
                "include_dashboard": False,
                "_node_ip_address": "127.0.0.2",  # loopback (127.0.0.1 is replaced)
            },
        )
        start = time.perf_counter() - t0
        try:
            label = f"Ray, {cpus} worker{'s' if cpus > 1 else ''}"
            walls[label], results[f"r{cpus}"] = _timed(
                label, lambda ex=ex: cv.cross_validate(prep, cfg, executor=ex)
            )
            print(f"  (ray.init with {cpus} CPU(s): {start:.1f} s, not counted)")
            if cpus == 2:
                items = [(str(i), i) for i in range(32)]
                ex.run(_empty, prep, items[:2])  # workers up
                dt_ray, _ = _timed(
                    "32 empty tasks, Ray", lambda ex=ex, items=items: ex.run(_empty, prep, items)
                )
                overhead["ray"] = dt_ray / len(items) * 2
        finally:
            ex.close()
    lp = LocalExecutor(2)
    dt_local, _ = _timed(
        "32 empty tasks, local pool", lambda: lp.run(_empty, prep, [(str(i), i) for i in range(32)])
    )
    overhead["local"] = dt_local / 32 * 2
    ref = results["l1"].report_json()
    same = all(r.report_json() == ref for r in results.values())
    print(f"same table all four ways: {same}")
    fold_s = walls["local, 1 process"] / n
    print(
        f"\nper fold (1 process): {fold_s:.1f} s; Ray overhead per task (CPU-seconds, 32 empty "
        f"tasks on 2 CPUs): {overhead['ray'] * 1000:.0f} ms (local pool: "
        f"{overhead['local'] * 1000:.0f} ms, pool start included)"
    )
    print("\n| run | wall | speed-up vs 1 process |\n|---|---|---|")
    for k, v in walls.items():
        print(f"| {k} | {v:.1f} s | {walls['local, 1 process'] / v:.2f} |")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
