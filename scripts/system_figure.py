"""The README's picture of the system: strain along the robot and the cascade's force distribution.

Takes the frames of one contact (one test id, one repetition) from a recording (``.mcap``, through
the Rust dataset builder), a dataset (``.npz``) or the virtual rig's batch mode (``--simulate``),
runs the Rust cascade of a model bundle on them through the bindings
(``clf_rig._native.Cascade``, the code ``clf-rig infer`` runs), and draws

- top: the strain along the manipulator (µε against arc length s from the base) of a frame just
  before contact and of frames at rising gauge force up to the stop;
- bottom: the estimated force distribution over the bundle's regions (``tau``, N) of the same
  frames, with the estimated force and location (triangles) next to the gauge force and the true
  contact location (stars).

The picture in the README (``docs/system.png``) is made from a recording of ``make reproduce``
(which records with ``examples/virtual-rig.toml``, seed 1, not the training data):

    ~/.cache/clf-rig/venv/bin/python scripts/system_figure.py \\
        reports/reproduce/recordings/cv5.mcap --model models/paper --out docs/system.png

Without a recording, ``--simulate cv5 --seed 7`` runs the same protocol in rig-sim's batch mode.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def load_frames(a: argparse.Namespace):  # -> clf_rig.dataset.Dataset
    from clf_rig import sources
    from clf_rig.dataset import Dataset

    if a.simulate:
        return sources.simulate([a.simulate], a.repetition, a.seed, a.rate_hz)
    if a.data is None:
        sys.exit(
            "system_figure: give a recording (.mcap), a dataset (.npz) or --simulate TEST"
        )
    if a.data.suffix == ".npz":
        return Dataset.load(a.data)
    if a.data.suffix == ".mcap":
        return sources.from_recordings([a.data], a.rate_hz)
    sys.exit(f"system_figure: {a.data}: expected a .mcap recording or a .npz dataset")


def pick(d, test_id: str | None, repetition: int, n: int):
    """Row indices: the last free frame before contact, then ``n`` contact frames at rising force."""
    ids = d.test_ids
    if not ids:
        sys.exit("system_figure: no frames")
    t = test_id or ids[0]
    rows = np.flatnonzero((d.test_id == t) & (d.repetition == repetition))
    if rows.size == 0:
        sys.exit(
            f"system_figure: no frames of {t} repetition {repetition} (test ids: {ids})"
        )
    contact = d.contact[rows]
    if not contact.any():
        sys.exit(f"system_figure: {t} repetition {repetition} has no contact frame")
    first = int(np.argmax(contact))
    # the approach: from the first contact frame to the peak of the gauge force
    peak = first + int(
        np.argmax(np.where(contact[first:], d.force_n[rows[first:]], -np.inf))
    )
    approach = rows[first : peak + 1]
    f = d.force_n[approach]
    targets = np.linspace(0.0, 1.0, n + 1)[1:] * f.max()
    chosen = sorted({int(approach[np.argmin(np.abs(f - x))]) for x in targets})
    free = [int(rows[first - 1])] if first > 0 else []
    return t, free, chosen


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "data", nargs="?", type=Path, help="recording (.mcap) or dataset (.npz)"
    )
    ap.add_argument(
        "--simulate", metavar="TEST", help="rig-sim batch mode run of this test id"
    )
    ap.add_argument(
        "--seed", type=int, default=7, help="with --simulate (training used 0)"
    )
    ap.add_argument(
        "--model", type=Path, default=Path("models/default"), help="model bundle"
    )
    ap.add_argument(
        "--test", default=None, help="test id (default: the first in the data)"
    )
    ap.add_argument("--repetition", type=int, default=1)
    ap.add_argument("--frames", type=int, default=4, help="contact frames to draw")
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=Path("docs/system.png"))
    a = ap.parse_args(argv)
    if a.simulate and a.data is not None:
        ap.error("give either DATA or --simulate")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from clf_rig import _native
    from matplotlib.lines import Line2D

    d = load_frames(a)
    t, free, chosen = pick(d, a.test or a.simulate, a.repetition, a.frames)
    manifest = json.loads((a.model / "bundle.json").read_text(encoding="utf-8"))
    pre, reg = manifest["preprocessing"], manifest["regions"]
    cascade = _native.Cascade(str(a.model), always_regress=True)
    rows = free + chosen
    est = cascade.estimate(np.ascontiguousarray(d.strain[rows]), d.motor_mm[rows])

    g0, g = pre["first_gauge"], pre["gauge_count"]
    pitch = pre["gauge_pitch_mm"]
    s_gauge = np.arange(g) * pitch
    r, length = reg["count"], reg["length_mm"]
    width = length / r
    s_region = (np.arange(r) + 0.5) * width

    fig, (top, bottom) = plt.subplots(
        2,
        1,
        sharex=True,
        figsize=(9.0, 6.4),
        gridspec_kw={"height_ratios": [1.15, 1.0]},
    )
    colours = plt.cm.viridis(np.linspace(0.15, 0.85, len(chosen)))
    for i in free:
        top.plot(
            s_gauge,
            d.strain[i, g0 : g0 + g],
            color="0.6",
            lw=1.2,
            label="just before contact",
        )
    for k, (i, c) in enumerate(zip(chosen, colours, strict=True)):
        j = len(free) + k
        top.plot(
            s_gauge,
            d.strain[i, g0 : g0 + g],
            color=c,
            lw=1.4,
            label=f"gauge {d.force_n[i]:.3f} N",
        )
        tau = est["tau"][j]
        bottom.bar(s_region, tau, width=width, color=c, alpha=0.35, edgecolor=c, lw=0.8)
        bottom.plot(
            est["location_mm"][j],
            est["force_n"][j],
            "v",
            color=c,
            ms=9,
            mec="k",
            mew=0.6,
        )
        bottom.plot(
            d.location_mm[i], d.force_n[i], "*", color=c, ms=13, mec="k", mew=0.6
        )
    s_true = d.location_mm[chosen[-1]]
    for ax in (top, bottom):
        ax.axvline(s_true, color="k", ls=":", lw=1.0)
        ax.grid(alpha=0.3)
    top.set_ylabel("strain (µε)")
    top.legend(loc="best", fontsize=8, title="frames of the approach", title_fontsize=8)
    top.set_title(
        f"{t}, repetition {a.repetition}: fiber strain along the robot and the cascade's "
        f"{r}-region force distribution",
        fontsize=10,
    )
    bottom.set_ylabel("estimated force distribution τ (N)")
    bottom.set_xlabel("arc length s from the base (mm)")
    bottom.set_xlim(0, max(length, s_gauge[-1]))
    bottom.set_ylim(bottom=0)
    bottom.legend(
        handles=[
            Line2D(
                [],
                [],
                ls="",
                marker="v",
                color="0.5",
                mec="k",
                label="estimate: max τ at argmax",
            ),
            Line2D(
                [],
                [],
                ls="",
                marker="*",
                ms=11,
                color="0.5",
                mec="k",
                label="truth: gauge force at contact s",
            ),
            Line2D(
                [], [], ls=":", color="k", label=f"true contact s = {s_true:.1f} mm"
            ),
        ],
        loc="upper left",
        fontsize=8,
    )
    src = f"--simulate {a.simulate} --seed {a.seed}" if a.simulate else a.data.name
    fig.text(
        0.01,
        0.005,
        f"data: {src}; model: {manifest.get('name', a.model.name)} ({a.model}); "
        f"P(contact) of the frames: {' '.join(f'{p:.2f}' for p in est['contact_probability'])}",
        fontsize=7,
        color="0.35",
    )
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=130)
    print(
        json.dumps(
            {
                "out": str(a.out),
                "test_id": t,
                "rows": rows,
                "gauge_force_n": [round(float(d.force_n[i]), 4) for i in rows],
                "true_location_mm": [round(float(d.location_mm[i]), 2) for i in rows],
                "estimated_force_n": [round(float(x), 4) for x in est["force_n"]],
                "estimated_location_mm": [
                    round(float(x), 2) for x in est["location_mm"]
                ],
                "contact_probability": [
                    round(float(x), 3) for x in est["contact_probability"]
                ],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
