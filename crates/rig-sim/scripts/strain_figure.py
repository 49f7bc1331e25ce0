"""Documentation figure: strain along arc length as the contact force grows (one cv and one cc
run), next to the rod shape and the probe.

    cargo run -p rig-sim --release --example figure_data -- cv6 cc6 > /tmp/profiles.json
    /work/.venv-dev/bin/python crates/rig-sim/scripts/strain_figure.py /tmp/profiles.json \
        docs/rig-sim-strain-profiles.png
"""

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402


def main(src: str, dst: str) -> None:
    data = json.load(open(src))
    fig, axes = plt.subplots(len(data), 2, figsize=(13, 4.6 * len(data)), gridspec_kw={"width_ratios": [1.7, 1]})
    axes = np.atleast_2d(axes)
    cmap = plt.get_cmap("viridis")
    for row, run in zip(axes, data):
        ax_e, ax_s = row
        s = np.asarray(run["gauge_centres_mm"])
        recs = run["records"]
        for k, r in enumerate(recs):
            c = cmap(k / max(1, len(recs) - 1))
            label = f"F = {r['force_n'] * 1e3:5.1f} mN" + (f", s_c = {r['s_c_mm']:.1f} mm" if r["s_c_mm"] else " (free)")
            ax_e.plot(s, r["strain_ue"], color=c, lw=1.6, label=label)
            ax_s.plot(r["x_mm"], r["y_mm"], color=c, lw=1.4)
            if r["s_c_mm"]:
                ax_e.axvline(r["s_c_mm"], color=c, lw=0.6, ls=":")
        last = recs[-1]
        noisy = np.array([np.nan if v is None else v for v in last["noisy_ue"]], dtype=float)
        ax_e.plot(s, noisy, color="0.55", lw=0.5, alpha=0.8, label="as measured (noise) at the last level")
        ax_e.axvline(run["design_s_mm"], color="red", lw=0.8, ls="--", label=f"jig location {run['design_s_mm']:.0f} mm")
        ax_e.set_xlabel("arc length s (mm)")
        ax_e.set_ylabel("fiber strain (µε)")
        ax_e.set_title(f"{run['test_id']}: strain profile as the contact force grows")
        ax_e.legend(fontsize=7, loc="best")
        ax_e.grid(alpha=0.3)
        pc = run["probe_centre_mm"]
        ax_s.add_patch(Circle(pc, run["probe_radius_mm"], color="red", alpha=0.6, label="probe"))
        ax_s.add_patch(Circle(pc, run["probe_radius_mm"] + run["body_radius_mm"], fill=False, ls=":", color="red", lw=0.8,
                              label="contact distance r + r_p"))
        ax_s.set_aspect("equal")
        ax_s.set_xlabel("x (mm)")
        ax_s.set_ylabel("y (mm)")
        ax_s.set_title(f"{run['test_id']}: centreline and probe")
        ax_s.grid(alpha=0.3)
        ax_s.legend(fontsize=7, loc="best")
    fig.suptitle("rig-sim: quasi-static rod in contact with the gauge probe (default parameters, seed 1)")
    fig.tight_layout()
    fig.savefig(dst, dpi=130)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
