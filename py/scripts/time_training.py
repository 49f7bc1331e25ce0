"""Time one training epoch of the regressor, the previous loop beside the current one.

    python py/scripts/time_training.py [DATASET.npz] [--epochs 3] [--repeats 2] [--threads 1]
                                       [--recipes paper clf2] [--profile] [--json]

For each recipe (``paper``: :func:`clf_rig.cnn.fit`, CnnFilm; ``clf2``:
:func:`clf_rig.recipes.fit_local`, LocalNet) it trains on the dataset's contact frames (what
``train`` and every cross-validation fold train the regressor on) with the recipe's default
options, once inside :func:`clf_rig.cnn.previous_loop` (the loop as it was before its
speedups) and once without, alternating, ``--repeats`` times each, and prints the median seconds
per epoch (the first epoch of each fit is left out: it warms torch's kernels up), the CPU seconds
per epoch of this process, and whether both loops gave bit-identical weights. The machine may be
shared: the load average before and after is printed beside the figures.

Without a dataset it makes (once) the virtual rig's dataset of seed 1, about 20k frames:
``python -m clf_rig dataset --simulate --seed 1 --out $TMPDIR/clf-rig-sim-seed1.npz``.
``--profile`` prints torch's profiler table (self CPU time per operator) of one epoch of each.
``--json`` prints one JSON line of the figures last (``scripts/bench_table.py`` reads it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from clf_rig import cnn, preprocess, recipes, targets, train
from clf_rig.dataset import Dataset

LOOPS = ("previous", "current")


def default_dataset() -> Path:
    path = Path(tempfile.gettempdir()) / "clf-rig-sim-seed1.npz"
    if not path.exists():
        cmd = [sys.executable, "-m", "clf_rig", "dataset", "--simulate", "--seed", "1"]
        subprocess.run([*cmd, "--out", str(path)], check=True)
    return path


class EpochClock:
    """The ``progress`` iterable of a fit: records wall and CPU time at each epoch's end."""

    def __init__(self, epochs: int) -> None:
        self.epochs = epochs
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def __iter__(self) -> Iterator[int]:
        w, c = time.perf_counter(), time.process_time()
        for e in range(self.epochs):
            yield e
            w1, c1 = time.perf_counter(), time.process_time()
            self.wall.append(w1 - w)
            self.cpu.append(c1 - c)
            w, c = w1, c1


Fit = Callable[[EpochClock], torch.nn.Module]


def run(fit: Fit, clock: EpochClock, loop: str) -> torch.nn.Module:
    if loop == "previous":
        with cnn.previous_loop():
            return fit(clock)
    return fit(clock)


def trainer(recipe: str, data: Dataset, cfg: train.TrainConfig) -> tuple[int, Fit]:
    """The contact frames' count and a function training the recipe's regressor on them."""
    prep = train.prepare(data, cfg)
    d = prep.data
    c = d.contact & np.isfinite(d.location_mm)
    stats = train.fit_stats(cfg, prep.filled, d.motor_mm, c)
    xs, xm = preprocess.cnn_input(
        np.ascontiguousarray(prep.filled[c]), np.ascontiguousarray(d.motor_mm[c]), stats
    )
    force, loc = d.force_n[c], d.location_mm[c]
    if recipe == "paper":
        tau = targets.encode(force, loc, cfg.grid, cfg.sigma_mm)

        def fit(clock: EpochClock) -> torch.nn.Module:
            return cnn.fit(xs, xm, tau, cfg.cnn, clock)

    else:
        pitch = train.gauge_pitch_mm(d)

        def fit(clock: EpochClock) -> torch.nn.Module:
            return recipes.fit_local(
                xs,
                xm,
                force,
                loc,
                stats,
                cfg.cnn,
                cfg.clf2,
                cfg.regions,
                cfg.length_mm,
                pitch,
                clock,
            )

    return int(c.sum()), fit


def same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def profile(fit: Fit, loop: str) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    run(fit, EpochClock(1), loop)  # warm up
    with torch_profile(activities=[ProfilerActivity.CPU]) as p:
        run(fit, EpochClock(1), loop)
    print(p.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", type=Path)
    ap.add_argument("--epochs", type=int, default=3, help="epochs per fit (the first is warm-up)")
    ap.add_argument("--repeats", type=int, default=2, help="fits per loop and recipe")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the default: 1)")
    ap.add_argument("--recipes", nargs="+", choices=recipes.RECIPES, default=list(recipes.RECIPES))
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.epochs < 2 or a.repeats < 1:
        ap.error("--epochs must be >= 2 (the first is warm-up) and --repeats >= 1")
    path = a.dataset or default_dataset()
    data = Dataset.load(path)
    load0 = os.getloadavg()
    print(
        f"dataset {path}: {len(data)} frames, {int(data.contact.sum())} in contact; "
        f"torch {torch.__version__}, {a.threads} thread(s), {os.cpu_count()} logical CPUs; "
        f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}",
        flush=True,
    )
    out: dict[str, Any] = {"frames": len(data), "threads": a.threads, "recipes": {}}
    for recipe in a.recipes:
        cfg = train.TrainConfig(
            recipe=recipe, cnn=cnn.CnnConfig(epochs=a.epochs, threads=a.threads)
        )
        n, fit = trainer(recipe, data, cfg)
        wall: dict[str, list[float]] = {k: [] for k in LOOPS}
        cpu: dict[str, list[float]] = {k: [] for k in LOOPS}
        models: dict[str, torch.nn.Module] = {}
        for _ in range(a.repeats):
            for loop in LOOPS:
                clock = EpochClock(a.epochs)
                models[loop] = run(fit, clock, loop)
                wall[loop] += clock.wall[1:]
                cpu[loop] += clock.cpu[1:]
        same = same_weights(models["previous"], models["current"])
        fig = {
            k: {"epoch_s": statistics.median(wall[k]), "epoch_cpu_s": statistics.median(cpu[k])}
            for k in LOOPS
        }
        fig["speedup"] = fig["previous"]["epoch_s"] / fig["current"]["epoch_s"]
        fig["contact_frames"] = n
        fig["identical_weights"] = same
        out["recipes"][recipe] = fig
        print(
            f"{recipe}: {n} contact frames, batch {cfg.cnn.batch_size}; seconds per epoch "
            f"(median of {len(wall['current'])}): previous loop {fig['previous']['epoch_s']:.3f} "
            f"({fig['previous']['epoch_cpu_s']:.3f} CPU), current {fig['current']['epoch_s']:.3f} "
            f"({fig['current']['epoch_cpu_s']:.3f} CPU), {fig['speedup']:.2f}x; "
            f"weights identical: {'yes' if same else 'NO'}",
            flush=True,
        )
        if a.profile:
            for loop in LOOPS:
                print(f"-- {recipe}, {loop} loop, one epoch:")
                profile(fit, loop)
    load1 = os.getloadavg()
    out["load"] = [load0[0], load1[0]]
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
