"""The cross-validation report: the paper's Table IV layout with a mean row, ``report.json`` and
the paper's figures (per-test bars of ROC-AUC, precision and recall; violin plots of force and
localisation absolute errors; ROC curves) as PNG files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clf_rig import metrics
from clf_rig.cv import CvResult

# Table IV of the paper: ROC-AUC, recall, precision, force MAE (N), localisation MAE (mm).
PAPER_TABLE_IV: dict[str, tuple[float, float, float, float, float]] = {
    "cv1": (0.995, 0.943, 0.957, 0.013, 2.936),
    "cv2": (0.996, 0.989, 0.913, 0.008, 0.494),
    "cv3": (0.963, 0.692, 1.000, 0.017, 0.646),
    "cv4": (0.983, 0.824, 0.913, 0.008, 6.477),
    "cv5": (0.990, 0.745, 1.000, 0.009, 0.497),
    "cv6": (0.927, 0.570, 0.880, 0.014, 0.728),
    "cv7": (0.999, 0.966, 0.977, 0.006, 1.298),
    "cv8": (0.994, 0.903, 1.000, 0.011, 0.767),
    "cc1": (0.901, 0.576, 0.625, 0.012, 2.557),
    "cc2": (0.988, 0.989, 0.817, 0.012, 2.767),
    "cc3": (0.929, 0.560, 1.000, 0.019, 0.594),
    "cc4": (0.988, 1.000, 0.730, 0.006, 3.969),
    "cc5": (0.745, 0.546, 1.000, 0.011, 2.827),
    "cc6": (0.935, 0.645, 1.000, 0.014, 2.416),
    "cc7": (0.925, 0.718, 0.782, 0.006, 0.988),
    "cc8": (0.871, 0.489, 0.568, 0.009, 2.832),
}


# The means the paper states in its text (section V). Its localisation figure differs from the
# unweighted mean of its own table rows (2.050 mm); both are shown.
PAPER_STATED_MEAN = {"roc_auc": 0.946, "force_mae_n": 0.011, "loc_mae_mm": 2.112}


def paper_mean(test_ids: list[str] | None = None) -> dict[str, float]:
    """Unweighted mean of the paper's Table IV rows: all 16, or those of ``test_ids`` (ids the
    paper does not have are left out; NaN if none is left)."""
    ids = list(PAPER_TABLE_IV) if test_ids is None else [t for t in test_ids if t in PAPER_TABLE_IV]
    if not ids:
        return dict.fromkeys(metrics.METRIC_KEYS, float("nan"))
    rows = np.array([PAPER_TABLE_IV[t] for t in ids])
    return dict(zip(metrics.METRIC_KEYS, (float(v) for v in rows.mean(axis=0))))


DECIMALS = (3, 3, 3, 3, 3)
HEADERS = ("ROC-AUC", "Recall", "Precision", "Force MAE (N)", "Localization MAE (mm)")


def _fmt(v: float, d: int) -> str:
    return "–" if not np.isfinite(v) else f"{v:.{d}f}"


def table_markdown(result: CvResult, with_paper: bool = True) -> str:
    """Table IV layout (cv rows, rule, cc rows, then the mean), ours and (beside) the paper's."""
    head = ["Label", *HEADERS]
    if with_paper:
        head = ["Label"] + [x for h in HEADERS for x in (h, f"paper {h}")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(label: str, ours: dict[str, float], paper: tuple[float, ...] | None) -> str:
        cells = [label]
        for i, k in enumerate(metrics.METRIC_KEYS):
            cells.append(_fmt(ours[k], DECIMALS[i]))
            if with_paper:
                cells.append(_fmt(paper[i], DECIMALS[i]) if paper is not None else "–")
        return "| " + " | ".join(cells) + " |"

    prev_kind = None
    for t in result.test_ids:
        kind = t[:2]
        if prev_kind is not None and kind != prev_kind:
            lines.append("| " + " | ".join([""] * len(head)) + " |")
        prev_kind = kind
        f = result.per_fold[t].as_dict()
        lines.append(row(t, f, PAPER_TABLE_IV.get(t)))
    # the paper's mean over the same test ids as ours (all 16 in a full run)
    pm = paper_mean(result.test_ids)
    lines.append(
        row(
            "**mean**",
            result.mean,
            tuple(pm[k] for k in metrics.METRIC_KEYS) if with_paper else None,
        )
    )
    return "\n".join(lines) + "\n"


def write(result: CvResult, folder: str | Path) -> list[Path]:
    """``report.json``, ``cv_predictions.npz``, ``table.md`` and the figures into ``folder``."""
    p = Path(folder)
    result.save(p)
    (p / "table.md").write_text(
        "Leave-one-test-id cross-validation (ours beside the paper's Table IV; the paper's mean "
        f"is the unweighted mean of its rows for the same {len(result.test_ids)} test ids). "
        "Classification metrics at threshold "
        f"{result.config['threshold']}; force and localisation MAE over frames in true contact; "
        "'–' = undefined (e.g. no contact frame).\n\n"
        + table_markdown(result)
        + "\nThe paper's text states mean ROC-AUC "
        + f"{PAPER_STATED_MEAN['roc_auc']}, force MAE {PAPER_STATED_MEAN['force_mae_n']} N and "
        + f"localisation MAE {PAPER_STATED_MEAN['loc_mae_mm']} mm; the mean of its table rows "
        + "is the paper column of the mean row.\n",
        encoding="utf-8",
    )
    return [p / "report.json", p / "table.md", *figures(result, p)]


def figures(result: CvResult, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    ids = result.test_ids
    x = np.arange(len(ids))

    # Per-test bars (paper Fig. "contact classification").
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(ids) + 2), 3.6))
    wdt = 0.27
    for i, (k, lab) in enumerate(
        (("roc_auc", "ROC-AUC"), ("precision", "Precision"), ("recall", "Recall"))
    ):
        vals = [getattr(result.per_fold[t], k) for t in ids]
        ax.bar(x + (i - 1) * wdt, np.nan_to_num(vals, nan=0.0), wdt, label=lab)
    ax.set_xticks(x, ids)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("score")
    ax.set_title("Contact classification per held-out test id")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.append(folder / "classification_bars.png")
    fig.savefig(out[-1], dpi=150)
    plt.close(fig)

    # Violin plots of absolute errors over frames in contact (paper Fig. "error summary").
    c = result.contact
    ferr = np.abs(result.force_true_n[c] - result.force_pred_n[c])
    lerr = np.abs(result.loc_true_mm[c] - result.loc_pred_mm[c])
    fig, axes = plt.subplots(1, 2, figsize=(7, 3.6))
    for ax, err, lab in (
        (axes[0], ferr, "Force absolute error (N)"),
        (axes[1], lerr, "Localization absolute error (mm)"),
    ):
        if err.size >= 2:
            ax.violinplot(err, showmedians=True)
            ax.axhline(float(err.mean()), color="k", lw=1, ls="--", label=f"MAE {err.mean():.3g}")
            ax.legend(fontsize=8)
        ax.set_ylabel(lab)
        ax.set_xticks([])
    fig.suptitle("Cross-run absolute errors (frames in contact)")
    fig.tight_layout()
    out.append(folder / "error_violins.png")
    fig.savefig(out[-1], dpi=150)
    plt.close(fig)

    # ROC curves per held-out test id.
    fig, ax = plt.subplots(figsize=(5, 5))
    for t in ids:
        m = result.test_id == t
        fpr, tpr = metrics.roc_curve(result.contact[m], result.probability[m])
        if np.isfinite(fpr[0]):
            ax.plot(fpr, tpr, lw=1, label=f"{t} ({result.per_fold[t].roc_auc:.3f})")
    ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
    ax.set_xlabel("False positive rate")
    ax.set_ylabel("True positive rate")
    ax.set_title("ROC per held-out test id")
    ax.legend(fontsize=6, ncol=2, loc="lower right")
    fig.tight_layout()
    out.append(folder / "roc_curves.png")
    fig.savefig(out[-1], dpi=150)
    plt.close(fig)
    return out
