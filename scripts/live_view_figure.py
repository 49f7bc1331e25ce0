"""The README's picture of the live view: the panels of docs/foxglove/clf-rig.json drawn with
matplotlib from a recording that carries the estimates, the shape and its 3D scene.

Not a screenshot of Foxglove or Lichtblick: the same topics and fields each panel plots, read
from the MCAP file with the `mcap` and `mcap-ros2-support` packages, at the frame of the largest
estimated force (the time plots end there, as a live view's would).

    clf-rig record --config scripts/demo-rig.toml --test cv3 --out /tmp/rec --infer models/paper
    python scripts/live_view_figure.py /tmp/rec/cv3.mcap docs/live-view.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPICS = (
    "/odisi/strain",
    "/clf/estimate",
    "/clf/shape",
    "/clf/scene",
    "/gauge/force",
    "/sim/truth",
)


def read(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {t: [] for t in TOPICS}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(
            topics=list(TOPICS)
        ):
            out[channel.topic].append((message.log_time, msg))
    for v in out.values():
        v.sort(key=lambda x: x[0])
    return out


def latest(series: list[tuple[int, object]], t: int) -> object | None:
    best = None
    for lt, m in series:
        if lt > t:
            break
        best = m
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    d = read(args.recording)
    for t in ("/clf/estimate", "/clf/shape", "/clf/scene", "/odisi/strain"):
        if not d[t]:
            raise SystemExit(f"{args.recording}: no {t} messages (record with --infer)")
    # The frame of the largest estimated force, else the last one.
    forces = [
        (m.force_n if math.isfinite(m.force_n) else -1.0, t)
        for t, m in d["/clf/estimate"]
    ]
    _, t_est = max(forces)
    est = latest(d["/clf/estimate"], t_est)
    shape = min(
        d["/clf/shape"],
        key=lambda x: abs(x[1].frame_host_time_ns - est.frame_host_time_ns),
    )[1]
    scene = latest(d["/clf/scene"], shape.host_time_ns) or d["/clf/scene"][0][1]
    strain = latest(d["/odisi/strain"], est.frame_host_time_ns)
    t0 = d["/clf/estimate"][0][0]

    fig = plt.figure(figsize=(15, 8.5), constrained_layout=True)
    gs = fig.add_gridspec(3, 3, width_ratios=[1.1, 1.2, 0.8])
    ax_strain = fig.add_subplot(gs[0:2, 0])
    ax_regions = fig.add_subplot(gs[2, 0])
    ax_scene = fig.add_subplot(gs[0:2, 1])
    ax_shape = fig.add_subplot(gs[0, 2])
    ax_prob = fig.add_subplot(gs[1, 2])
    ax_force = fig.add_subplot(gs[2, 1:])

    s = np.asarray(strain.strain, dtype=float)
    ax_strain.plot(np.arange(s.size), s, lw=1)
    ax_strain.set_title("Strain along the robot (µε against gauge index)")
    ax_strain.set_xlabel("gauge index (0.65 mm pitch from the base)")
    ax_strain.set_ylabel("µε")

    fd = np.asarray(est.force_distribution, dtype=float)
    if fd.size:
        ax_regions.bar(np.arange(fd.size), fd, width=0.9)
        ax_regions.axvline(int(np.argmax(fd)), color="C3", lw=1, label="estimate")
        ax_regions.legend(loc="upper left")
    ax_regions.set_title("Force distribution over the 64 regions (N)")
    ax_regions.set_xlabel("region")

    # The 3D panel seen from above: the markers of /clf/scene in their frame (mm).
    for m in scene.markers:
        color = (m.color.r, m.color.g, m.color.b)
        if m.type == 4:  # LINE_STRIP
            xs = [p.x * 1e3 for p in m.points]
            ys = [p.y * 1e3 for p in m.points]
            if m.ns == "body":
                ax_scene.plot(
                    xs, ys, color=color, alpha=m.color.a, lw=14, solid_capstyle="round"
                )
            else:
                ax_scene.plot(
                    xs, ys, color=color, lw=1.5, label="backbone (shape from strain)"
                )
        elif m.type == 2:  # SPHERE
            label = {
                "tip": "tip",
                "contact": "estimated contact",
                "truth": "true contact",
            }.get(m.ns)
            ax_scene.plot(
                m.pose.position.x * 1e3,
                m.pose.position.y * 1e3,
                "o",
                color=color,
                ms=7,
                label=label,
            )
        elif m.type == 3:  # CYLINDER: the probe, seen end on
            ax_scene.add_patch(
                plt.Circle(
                    (m.pose.position.x * 1e3, m.pose.position.y * 1e3),
                    m.scale.x * 500,
                    color=color,
                    label="probe",
                )
            )
        elif m.type == 0 and len(m.points) == 2:  # ARROW
            a, b = m.points
            ax_scene.annotate(
                "",
                xy=(b.x * 1e3, b.y * 1e3),
                xytext=(a.x * 1e3, a.y * 1e3),
                arrowprops={"arrowstyle": "->", "color": color, "lw": 2},
            )
        elif m.type == 9:  # TEXT_VIEW_FACING
            ax_scene.text(
                m.pose.position.x * 1e3, m.pose.position.y * 1e3, m.text, fontsize=9
            )
    ax_scene.set_aspect("equal")
    ax_scene.grid(True, alpha=0.3)
    ax_scene.set_title(
        "3D panel: /clf/scene, seen from above (mm, base frame clf_base)"
    )
    ax_scene.legend(loc="lower right", fontsize=8)

    ax_shape.plot(shape.x_mm, shape.y_mm)
    ax_shape.set_aspect("equal")
    ax_shape.set_title("Shape from strain (y mm against x mm)")

    t = [(lt - t0) / 1e9 for lt, _ in d["/clf/estimate"] if lt <= t_est]
    prob = [m.contact_probability for lt, m in d["/clf/estimate"] if lt <= t_est]
    ax_prob.plot(t, prob, label="probability")
    tt = [(lt - t0) / 1e9 for lt, _ in d["/sim/truth"] if lt <= t_est]
    ax_prob.plot(
        tt,
        [float(m.contact) for lt, m in d["/sim/truth"] if lt <= t_est],
        label="contact (virtual rig)",
    )
    ax_prob.set_ylim(-0.05, 1.05)
    ax_prob.set_title("Contact probability and contact")
    ax_prob.legend(fontsize=8)

    fe = [m.force_n for lt, m in d["/clf/estimate"] if lt <= t_est]
    ax_force.plot(t, fe, label="estimate")
    tg = [(lt - t0) / 1e9 for lt, _ in d["/gauge/force"] if lt <= t_est]
    ax_force.plot(
        tg, [m.force_n for lt, m in d["/gauge/force"] if lt <= t_est], label="gauge"
    )
    ax_force.plot(
        tt, [m.force_n for lt, m in d["/sim/truth"] if lt <= t_est], label="virtual rig"
    )
    ax_force.set_title("Force (N): estimate, gauge, virtual rig")
    ax_force.set_xlabel("s since the first estimate")
    ax_force.legend(fontsize=8)

    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"{args.out}: frame {strain.sequence}, estimated force {est.force_n:.3f} N")


if __name__ == "__main__":
    main()
