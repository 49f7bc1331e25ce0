"""Check the virtual rig's difficulty against the paper's contact-classification figures.

Reads batch-mode frames (JSON lines from `examples/batch_dump.rs`), builds the cascade's own
features through the clf_rig package (the Rust preprocessing of `clf-infer` that the bundles
run: linear NaN fill, segment-mean downsample; a frame the cascade would refuse, more than
`--max-nan-fraction` NaN gauges, is dropped as it would be from a training set), labels contact
as gauge force >= 0.01 N, trains scikit-learn's GradientBoostingClassifier with leave-one-test-id
cross-validation and prints ROC-AUC, precision and recall (clf_rig.metrics) per held-out test id
and their mean. Needs the clf_rig package with its native module (`make python-ext`).

    cargo run -p rig-sim --release --example batch_dump -- --seed 1 --out /tmp/frames.jsonl
    $VENV/bin/python crates/rig-sim/calibration/check.py /tmp/frames.jsonl

Paper (Table): mean ROC-AUC 0.946 (cv 0.981, cc 0.910), recall 0.76, precision 0.88.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from clf_rig import metrics, preprocess
from sklearn.ensemble import GradientBoostingClassifier

PAPER_AUC = {
    "cv1": 0.995,
    "cv2": 0.996,
    "cv3": 0.963,
    "cv4": 0.983,
    "cv5": 0.990,
    "cv6": 0.927,
    "cv7": 0.999,
    "cv8": 0.994,
    "cc1": 0.901,
    "cc2": 0.988,
    "cc3": 0.929,
    "cc4": 0.988,
    "cc5": 0.745,
    "cc6": 0.935,
    "cc7": 0.925,
    "cc8": 0.871,
}


def load(path: str):
    strain, force, tests = [], [], []
    with open(path) as f:
        for line in f:
            r = json.loads(line)
            strain.append([np.nan if v is None else v for v in r["strain_ue"]])
            force.append(r["gauge_force_n"])
            tests.append(r["test_id"])
    return np.asarray(strain, dtype=np.float32), np.asarray(force), np.asarray(tests)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("frames", help="JSON lines from batch_dump")
    ap.add_argument(
        "--dim", type=int, default=32, help="downsample dimension (default 32)"
    )
    ap.add_argument(
        "--threshold", type=float, default=0.01, help="contact label threshold, N"
    )
    ap.add_argument("--estimators", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--subsample",
        type=int,
        default=1,
        help="train on every k-th frame (speed; default 1 = all)",
    )
    ap.add_argument("--json", help="also write the per-test figures here")
    ap.add_argument(
        "--max-nan-fraction",
        type=float,
        default=0.2,
        help="frames with more NaN gauges are dropped (the bundles' default, 0.2)",
    )
    args = ap.parse_args()

    strain, force, tests = load(args.frames)
    filled, ok = preprocess.fill_nan(strain, args.max_nan_fraction)
    if not ok.all():
        print(
            f"{int((~ok).sum())} frames dropped (more than {args.max_nan_fraction:.0%} NaN)"
        )
    x = preprocess.gb_features(np.ascontiguousarray(filled[ok]), args.dim)
    force, tests = force[ok], tests[ok]
    y = (force >= args.threshold).astype(int)
    ids = sorted(set(tests), key=lambda t: (t[:2] != "cv", int(t[2:])))
    print(
        f"{len(y)} frames, {y.mean():.3f} in contact, {len(ids)} test ids, features {x.shape[1]}"
    )
    rows = {}
    for tid in ids:
        test = tests == tid
        clf = GradientBoostingClassifier(
            n_estimators=args.estimators, random_state=args.seed
        )
        train = np.flatnonzero(~test)[:: args.subsample]
        clf.fit(x[train], y[train])
        p = clf.predict_proba(x[test])[:, 1]
        yt = y[test]
        auc = metrics.roc_auc(yt, p)
        pred = (p >= 0.5).astype(int)
        rows[tid] = {
            "auc": auc,
            "precision": metrics.precision(yt, pred),
            "recall": metrics.recall(yt, pred),
            "n": len(yt),
            "positives": int(yt.sum()),
        }
        r = rows[tid]
        print(
            f"{tid:4s} AUC {auc:.3f} (paper {PAPER_AUC.get(tid, float('nan')):.3f})  "
            f"precision {r['precision']:.3f}  recall {r['recall']:.3f}  n {r['n']}  pos {r['positives']}"
        )
        sys.stdout.flush()
    for group in ("cv", "cc", ""):
        sel = [r for t, r in rows.items() if t.startswith(group)]
        name = group or "all"
        print(
            f"mean {name:3s}: AUC {np.nanmean([r['auc'] for r in sel]):.3f}  "
            f"precision {np.nanmean([r['precision'] for r in sel]):.3f}  "
            f"recall {np.nanmean([r['recall'] for r in sel]):.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
