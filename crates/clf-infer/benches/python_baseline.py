#!/usr/bin/env python3
"""The paper-style Python path on the same bundle and frame as the Rust cascade bench.

Nothing is retrained: the bundle's own files are loaded, so the figures compare the same
weights on any machine.

* ``gb.json`` becomes a scikit-learn ``GradientBoostingClassifier`` whose trees are the
  bundle's (``predict_proba`` is scikit-learn's own code);
* ``cnn_film.onnx`` runs two ways: its Conv and Gemm weights loaded into the paper's
  CNN-FiLM as a PyTorch module in eager mode (the exporter folds BatchNorm into the
  convolutions; the module keeps BatchNorm layers set to the identity so its work is the
  training module's), and the ONNX file itself in onnxruntime;
* preprocessing is numpy (linear NaN fill, segment means, normalisation).

Both paths are first checked against the bundle's ``golden.json`` within its tolerances
(probability and tau), then one contact frame is timed through each, batch 1, one thread.
Prints summary lines and one JSON line with the percentiles in µs. Run by
``cargo bench -p clf-infer --bench latency_distribution``, or alone:

    $VENV/bin/python crates/clf-infer/benches/python_baseline.py [--bundle DIR] [--iterations N]

``PaperPath`` is also used by the top-level headline bench (``benches/``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
FIXTURE_BUNDLE = HERE.parent / "tests" / "fixtures" / "bundle"


class BaselineError(Exception):
    """The bundle cannot be run by the Python path, or its outputs miss the golden values."""


# ------------------------------------------------------------------ scikit-learn from gb.json
def sklearn_classifier(doc: dict[str, Any]) -> Any:
    """A fitted ``GradientBoostingClassifier`` whose stages are the trees of ``gb.json``.

    A classifier with the same number of stages is fitted on four rows (to get scikit-learn's
    fitted state), then each stage's tree is replaced by the exported one and the prior is set
    to the exported initial log-odds."""
    from sklearn.ensemble import GradientBoostingClassifier
    from sklearn.tree._tree import Tree

    if doc.get("source") != "sklearn.ensemble.GradientBoostingClassifier":
        raise BaselineError(
            f"gb.json source {doc.get('source')!r}: only GradientBoostingClassifier"
        )
    if doc.get("link") != "logistic":
        raise BaselineError(f"gb.json link {doc.get('link')!r}: only logistic")
    d = int(doc["n_features"])
    trees = doc["trees"]
    x = np.zeros((4, d))
    x[2:, 0] = 1.0
    clf = GradientBoostingClassifier(
        n_estimators=len(trees), learning_rate=float(doc["scale"]), max_depth=1
    ).fit(x, [0, 0, 1, 1])
    p = 1.0 / (1.0 + math.exp(-float(doc["init_raw"])))
    clf.init_.class_prior_ = np.array([1.0 - p, p])
    template = clf.estimators_[0, 0].tree_.__getstate__()["nodes"].dtype
    for k, t in enumerate(trees):
        n = len(t["left"])
        nodes = np.zeros(n, dtype=template)
        nodes["left_child"] = t["left"]
        nodes["right_child"] = t["right"]
        leaf = [c == -1 for c in t["left"]]
        # scikit-learn marks leaves with feature and threshold -2 (TREE_UNDEFINED)
        nodes["feature"] = [-2 if lf else f for f, lf in zip(t["feature"], leaf)]
        nodes["threshold"] = [
            -2.0 if lf else (math.inf if v is None else v)
            for v, lf in zip(t["threshold"], leaf)
        ]
        nodes["n_node_samples"] = 1
        nodes["weighted_n_node_samples"] = 1.0
        depth = [0] * n
        for i in range(n):
            for c in (t["left"][i], t["right"][i]):
                if c != -1:
                    depth[c] = depth[i] + 1
        tree = Tree(d, np.array([1], dtype=np.intp), 1)
        tree.__setstate__(
            {
                "max_depth": max(depth),
                "node_count": n,
                "nodes": nodes,
                "values": np.array(t["value"], dtype=np.float64).reshape(n, 1, 1),
            }
        )
        clf.estimators_[k, 0].tree_ = tree
    return clf


# ------------------------------------------------------------------ torch from cnn_film.onnx
def _initializers(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Any]]:
    """(weight, bias) of every Conv and every Gemm node, in graph order, and the Gemm nodes."""
    import onnx
    from onnx import numpy_helper

    g = onnx.load(str(path)).graph
    init = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    convs, gemms, gemm_nodes = [], [], []
    for node in g.node:
        if node.op_type in ("Conv", "Gemm"):
            w, b = (init.get(name) for name in node.input[1:3])
            if w is None or b is None:
                raise BaselineError(
                    f"{node.op_type} {node.name}: weights are not initializers"
                )
            (convs if node.op_type == "Conv" else gemms).append((w, b))
            if node.op_type == "Gemm":
                gemm_nodes.append(node)
    for node in gemm_nodes:
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
        if attrs.get("transB", 0) != 1 or attrs.get("transA", 0) != 0:
            raise BaselineError(
                f"Gemm {node.name}: expected transA=0, transB=1 (nn.Linear)"
            )
    if len(convs) != 3 or len(gemms) != 5:
        raise BaselineError(
            f"expected the CNN-FiLM's 3 Conv and 5 Gemm nodes, found {len(convs)} and {len(gemms)}"
        )
    return convs + gemms, gemm_nodes


def torch_model(path: Path, gauge_count: int, regions: int) -> Any:
    """The paper's CNN-FiLM (Tables I-III) as a PyTorch module holding the ONNX weights."""
    import torch
    from torch import nn

    blocks = ((1, 16, 7, 3, 2), (16, 32, 7, 3, 2), (32, 64, 3, 1, 1))

    class CnnFilm(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            layers: list[nn.Module] = []
            n = gauge_count
            for cin, cout, k, p, dil in blocks:
                # BatchNorm with eps 0, unit variance, zero mean, unit weight: exactly the
                # identity, since the exporter folded the trained statistics into the Conv.
                layers += [
                    nn.Conv1d(cin, cout, k, padding=p, dilation=dil),
                    nn.BatchNorm1d(cout, eps=0.0),
                    nn.ReLU(),
                    nn.MaxPool1d(2),
                    nn.Dropout(0.1),
                ]
                n = (n + 2 * p - dil * (k - 1)) // 2
            self.features = nn.Sequential(*layers)
            self.film = nn.Sequential(nn.Linear(1, 128), nn.ReLU(), nn.Linear(128, 128))
            self.head = nn.Sequential(
                nn.Flatten(),
                nn.Linear(64 * n, 128),
                nn.ReLU(),
                nn.Linear(128, 64),
                nn.ReLU(),
                nn.Linear(64, regions),
            )

        def forward(self, strain: torch.Tensor, motor: torch.Tensor) -> torch.Tensor:
            x = self.features(strain)
            gb = self.film(motor)
            gamma, beta = gb[:, :64], gb[:, 64:]
            return self.head(gamma[:, :, None] * x + beta[:, :, None])

    model = CnnFilm()
    weights, _ = _initializers(path)
    layers = [model.features[0], model.features[5], model.features[10]]
    layers += [
        model.film[0],
        model.film[2],
        model.head[1],
        model.head[3],
        model.head[5],
    ]
    with torch.no_grad():
        for layer, (w, b) in zip(layers, weights, strict=True):
            if (
                tuple(layer.weight.shape) != w.shape
                or tuple(layer.bias.shape) != b.shape
            ):
                raise BaselineError(
                    f"{layer}: ONNX weight {w.shape} / bias {b.shape} do not fit the paper's "
                    f"CNN-FiLM ({tuple(layer.weight.shape)})"
                )
            layer.weight.copy_(torch.tensor(w))
            layer.bias.copy_(torch.tensor(b))
    model.eval()
    return model


# ------------------------------------------------------------------ the path
class PaperPath:
    """json-loaded bundle → numpy preprocessing → scikit-learn → torch eager or onnxruntime."""

    def __init__(self, bundle_dir: Path) -> None:
        import onnxruntime as ort
        import torch

        torch.set_num_threads(1)
        self.torch = torch
        self.dir = bundle_dir
        manifest = json.loads((bundle_dir / "bundle.json").read_text())
        pre = manifest["preprocessing"]
        self.first = int(pre["first_gauge"])
        self.n = int(pre["gauge_count"])
        self.dim = int(pre["gb_downsample_dim"])
        self.mean = np.array(pre["strain_mean"], dtype=np.float64)
        self.std = np.array(pre["strain_std"], dtype=np.float64)
        self.motor_mean = float(pre["motor_mean_mm"])
        self.motor_std = float(pre["motor_std_mm"])
        self.regions = int(manifest["regions"]["count"])
        self.length_mm = float(manifest["regions"]["length_mm"])
        self.threshold = float(manifest["classifier"]["threshold"])
        reg = manifest["regressor"]
        self.names = (reg["strain_input"], reg["motor_input"], reg["output"])
        gb_doc = json.loads((bundle_dir / manifest["classifier"]["file"]).read_text())
        self.gb = sklearn_classifier(gb_doc)
        onnx_path = bundle_dir / reg["file"]
        self.model = torch_model(onnx_path, self.n, self.regions)
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.ort = ort.InferenceSession(
            str(onnx_path), sess_options=so, providers=["CPUExecutionProvider"]
        )
        self.golden = json.loads((bundle_dir / manifest["golden"]["file"]).read_text())
        bounds = (np.arange(self.dim) * self.n) // self.dim
        self.bounds = bounds
        self.counts = np.diff(np.append(bounds, self.n)).astype(np.float64)
        self.idx = np.arange(self.n)

    def preprocess(self, frame: np.ndarray, motor_mm: float):
        """Window, linear NaN fill, segment means (f64), CNN input (f32), as numpy does it."""
        w = frame[self.first : self.first + self.n]
        ok = np.isfinite(w)
        filled = (
            w
            if ok.all()
            else np.interp(self.idx, self.idx[ok], w[ok]).astype(np.float32)
        )
        feats = np.add.reduceat(filled.astype(np.float64), self.bounds) / self.counts
        x = ((filled - self.mean) / self.std).astype(np.float32)
        m = np.float32((motor_mm - self.motor_mean) / self.motor_std)
        return feats, x, m

    def tau_torch(self, x: np.ndarray, m: np.float32) -> np.ndarray:
        with self.torch.inference_mode():
            out = self.model(
                self.torch.from_numpy(x)[None, None], self.torch.tensor([[m]])
            )[0]
        return out.numpy()

    def tau_ort(self, x: np.ndarray, m: np.float32) -> np.ndarray:
        s, mo, out = self.names
        return self.ort.run(
            [out], {s: x[None, None], mo: np.array([[m]], dtype=np.float32)}
        )[0][0]

    def estimate(
        self,
        frame: np.ndarray,
        motor_mm: float,
        tau: Callable[[np.ndarray, np.float32], Any],
    ) -> tuple[float, float | None, float | None]:
        """Probability, and on contact force (N) and location (mm, argmax region centre)."""
        feats, x, m = self.preprocess(frame, motor_mm)
        p = float(self.gb.predict_proba(feats[None, :])[0, 1])
        if p < self.threshold:
            return p, None, None
        t = tau(x, m)
        j = int(np.argmax(t))
        return p, float(t[j]), (j + 0.5) * self.length_mm / self.regions

    def golden_frame(self, case: dict[str, Any]) -> np.ndarray:
        """The golden case's windowed strain placed at ``first_gauge`` (leading gauges 0)."""
        w = np.array(
            [np.nan if v is None else v for v in case["strain"]], dtype=np.float32
        )
        return np.concatenate([np.zeros(self.first, dtype=np.float32), w])

    def check_golden(self) -> dict[str, float]:
        """Largest deviation from golden.json of each output; raises past its tolerance."""
        tol = self.golden["tolerance"]
        worst = {"probability": 0.0, "tau_torch": 0.0, "tau_onnxruntime": 0.0}
        for c in self.golden["cases"]:
            feats, x, m = self.preprocess(self.golden_frame(c), c["motor_mm"])
            exp = c["expected"]
            p = float(self.gb.predict_proba(feats[None, :])[0, 1])
            worst["probability"] = max(
                worst["probability"], abs(p - exp["contact_probability"])
            )
            want = np.array(exp["tau"])
            for key, f in (
                ("tau_torch", self.tau_torch),
                ("tau_onnxruntime", self.tau_ort),
            ):
                worst[key] = max(worst[key], float(np.max(np.abs(f(x, m) - want))))
        limits = {
            "probability": tol["probability"],
            "tau_torch": tol["tau"],
            "tau_onnxruntime": tol["tau"],
        }
        for key, v in worst.items():
            if not v <= limits[key]:
                raise BaselineError(
                    f"{self.dir}: {key} differs from golden.json by {v:.3e} "
                    f"(tolerance {limits[key]:.1e})"
                )
        return worst

    def contact_case(self) -> dict[str, Any]:
        """The first golden case the classifier calls contact with no NaN gauge (the Rust
        bench's frame)."""
        for c in self.golden["cases"]:
            if c["expected"]["contact"] and None not in c["strain"]:
                return c
        raise BaselineError(f"{self.dir}: golden.json has no contact case without NaN")


# ------------------------------------------------------------------ timing
class Switches:
    """Context switches of this thread (Linux schedstat), read outside the timed section, to
    separate samples during which the thread was descheduled (see latency_distribution.rs)."""

    def __init__(self) -> None:
        try:
            self.fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self.fd = None

    def __call__(self) -> int | None:
        return None if self.fd is None else int(os.pread(self.fd, 96, 0).split()[2])


def time_it(f: Callable[[], Any], iterations: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        f()
    sw = Switches()
    ns = np.empty(iterations)
    clean = []
    for i in range(iterations):
        c0 = sw()
        t = time.perf_counter_ns()
        f()
        ns[i] = time.perf_counter_ns() - t
        if c0 is not None and c0 == sw():
            clean.append(ns[i])
    us = ns / 1000.0
    cus = np.array(clean) / 1000.0
    r = {
        "iterations": iterations,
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
    return r


def show(name: str, r: dict[str, float]) -> None:
    print(
        f"{name + ' (all samples)':<40} n={r['iterations']:<5} mean {r['mean_us']:>7.1f} µs  "
        f"p50 {r['p50_us']:>7.1f}  p90 {r['p90_us']:>7.1f}  p99 {r['p99_us']:>7.1f}  "
        f"max {r['max_us']:>8.1f}"
    )
    if r["clean_samples"]:
        print(
            f"{name + ' (not descheduled)':<40} n={r['clean_samples']:<5} "
            f"p50 {r['clean_p50_us']:>7.1f}  p90 {r['clean_p90_us']:>7.1f}  "
            f"p99 {r['clean_p99_us']:>7.1f}"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path, default=FIXTURE_BUNDLE)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args()
    try:
        path = PaperPath(args.bundle)
        worst = path.check_golden()
        case = path.contact_case()
    except BaselineError as e:
        print(f"python baseline: {e}", file=sys.stderr)
        return 1
    print(
        "python: bundle weights loaded, golden.json max |Δ| "
        + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
    )
    frame = path.golden_frame(case)
    motor = float(case["motor_mm"])
    results = {}
    for key, name, tau in (
        ("torch", "python sklearn+torch eager, contact", path.tau_torch),
        ("onnxruntime", "python sklearn+onnxruntime, contact", path.tau_ort),
    ):
        if path.estimate(frame, motor, tau)[1] is None:
            print(
                f"python baseline: {case['name']} is not a contact frame",
                file=sys.stderr,
            )
            return 1
        r = time_it(
            lambda tau=tau: path.estimate(frame, motor, tau),
            args.iterations,
            args.warmup,
        )
        show(name, r)
        results[key] = r
    # The first path's figures stay at the top level (the paper's path: torch eager).
    out = dict(results["torch"])
    out["path"] = (
        "numpy + scikit-learn predict_proba + PyTorch eager (batch 1, 1 thread)"
    )
    out["onnxruntime"] = results["onnxruntime"]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
