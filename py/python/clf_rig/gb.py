"""The contact classifier: scikit-learn Gradient Boosting on segment-mean downsampled strain.

The downsample dimension ``D`` is tuned by inner cross-validation: for each candidate, the
training test ids are split into groups (``GroupKFold``, never splitting a test id) and the mean
held-out ROC-AUC decides; ties go to the smaller ``D``. The chosen model is refitted on all
training frames. ``to_json`` / ``TreeEnsemble`` write and evaluate ``gb.json``
(docs/bundle-format.md).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import metrics
from clf_rig.errors import ModelError, ShapeError

DEFAULT_DIMS = (8, 16, 32, 64)


@dataclass(frozen=True)
class GbConfig:
    dims: tuple[int, ...] = DEFAULT_DIMS
    inner_folds: int = 3
    n_estimators: int = 100
    learning_rate: float = 0.1
    max_depth: int = 3
    subsample: float = 1.0
    seed: int = 0
    # The inner cross-validation scores each candidate on every ``tune_stride``-th training frame
    # (consecutive 20 Hz frames are nearly identical, so this costs little information and
    # divides the tuning time by the stride); the chosen model is fitted on every frame.
    tune_stride: int = 3


@dataclass
class GbModel:
    dim: int
    classifier: Any  # sklearn.ensemble.GradientBoostingClassifier
    inner_auc: dict[int, float] = field(default_factory=dict)

    def predict_proba(self, features: NDArray[np.float64]) -> NDArray[np.float64]:
        if features.ndim != 2 or features.shape[1] != self.dim:
            raise ShapeError(f"features must be (n, {self.dim}), got {features.shape}")
        return self.classifier.predict_proba(features)[:, 1].astype(np.float64)


def _new(config: GbConfig) -> Any:
    from sklearn.ensemble import GradientBoostingClassifier

    return GradientBoostingClassifier(
        n_estimators=config.n_estimators,
        learning_rate=config.learning_rate,
        max_depth=config.max_depth,
        subsample=config.subsample,
        random_state=config.seed,
    )


def fit(
    features: Mapping[int, NDArray[np.float64]] | Callable[[int], NDArray[np.float64]],
    contact: NDArray[np.bool_],
    groups: NDArray[np.str_],
    config: GbConfig,
    progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None,
) -> GbModel:
    """Tune ``D`` by inner group cross-validation, then refit on every row.

    ``features[D]`` (or ``features(D)``) gives the ``[n, D]`` segment means of the training rows
    (from :func:`clf_rig.preprocess.gb_features`).
    """
    from sklearn.model_selection import GroupKFold

    get = features if callable(features) else features.__getitem__
    y = np.asarray(contact, dtype=bool)
    g = np.asarray(groups)
    if y.ndim != 1 or g.shape != y.shape:
        raise ShapeError(f"contact and groups must be 1-D of one length: {y.shape}, {g.shape}")
    if y.all() or not y.any():
        raise ModelError("the training rows hold a single class: cannot train the classifier")
    n_groups = len(np.unique(g))
    dims = tuple(sorted(set(config.dims)))
    scores: dict[int, float] = {}
    sub = np.arange(0, len(y), max(1, config.tune_stride))
    if len(dims) > 1 and n_groups >= 2 and len(np.unique(g[sub])) >= 2:
        ys, gs = y[sub], g[sub]
        splitter = GroupKFold(n_splits=max(2, min(config.inner_folds, len(np.unique(gs)))))
        splits = list(splitter.split(np.zeros(len(ys)), ys, gs))
        it: Iterable[int] = progress(dims) if progress else dims
        for d in it:
            x = _features(get, d, len(y))[sub]
            aucs = []
            for tr, va in splits:
                if ys[tr].all() or not ys[tr].any():
                    continue
                clf = _new(config).fit(x[tr], ys[tr])
                a = metrics.roc_auc(ys[va], clf.predict_proba(x[va])[:, 1])
                if np.isfinite(a):
                    aucs.append(a)
            scores[d] = float(np.mean(aucs)) if aucs else float("nan")
        finite = {d: s for d, s in scores.items() if np.isfinite(s)}
        best = max(finite, key=lambda d: (finite[d], -d)) if finite else dims[0]
    else:
        best = dims[0]
    clf = _new(config).fit(_features(get, best, len(y)), y)
    return GbModel(best, clf, scores)


def _features(get: Callable[[int], NDArray], d: int, n: int) -> NDArray[np.float64]:
    x = np.asarray(get(d))
    if x.shape != (n, d):
        raise ShapeError(f"features for D={d} must be ({n}, {d}), got {x.shape}")
    return x


# --- gb.json ----------------------------------------------------------------------------------


def to_json(model: GbModel) -> dict[str, Any]:
    """The ``gb.json`` document of a fitted binary ``GradientBoostingClassifier``."""
    import sklearn

    clf = model.classifier
    if list(clf.classes_) != [False, True] and list(clf.classes_) != [0, 1]:
        raise ModelError(f"only binary 0/1 classifiers are exported, classes {clf.classes_}")
    if clf.estimators_.shape[1] != 1:
        raise ModelError(f"expected one tree per stage, got {clf.estimators_.shape[1]}")
    prior = float(clf.init_.class_prior_[1])
    trees = []
    for est in clf.estimators_[:, 0]:
        t = est.tree_
        leaf = t.children_left == -1
        trees.append(
            {
                "left": [int(v) for v in t.children_left],
                "right": [int(v) for v in t.children_right],
                "feature": [-1 if lf else int(f) for f, lf in zip(t.feature, leaf)],
                "threshold": [0.0 if lf else float(v) for v, lf in zip(t.threshold, leaf)],
                "value": [float(v) for v in t.value[:, 0, 0]],
            }
        )
    return {
        "format": "clf-rig-trees",
        "format_version": 1,
        "source": "sklearn.ensemble.GradientBoostingClassifier",
        "sklearn_version": sklearn.__version__,
        "n_features": int(model.dim),
        "feature_dtype": "float32",
        "link": "logistic",
        "init_raw": float(np.log(prior / (1.0 - prior))),
        "scale": float(clf.learning_rate),
        "trees": trees,
    }


class TreeEnsemble:
    """Evaluates a ``gb.json`` document (the rule the Rust evaluator also follows)."""

    def __init__(self, doc: Mapping[str, Any]) -> None:
        if doc.get("format") != "clf-rig-trees" or doc.get("format_version") != 1:
            raise ModelError(
                f"not a clf-rig-trees v1 document: format {doc.get('format')!r}, "
                f"version {doc.get('format_version')!r}"
            )
        if doc.get("link") != "logistic":
            raise ModelError(f"unknown link {doc.get('link')!r}")
        self.n_features = int(doc["n_features"])
        self.f32 = doc["feature_dtype"] == "float32"
        self.init_raw = float(doc["init_raw"])
        self.scale = float(doc["scale"])
        self.trees = []
        for i, t in enumerate(doc["trees"]):
            arrs = tuple(
                np.asarray(t[k]) for k in ("left", "right", "feature", "threshold", "value")
            )
            if len({a.shape for a in arrs}) != 1:
                raise ModelError(f"tree {i}: node arrays differ in length")
            self.trees.append(arrs)

    @classmethod
    def load(cls, path: str) -> TreeEnsemble:
        with open(path, encoding="utf-8") as f:
            return cls(json.load(f))

    def raw(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ShapeError(f"features must be (n, {self.n_features}), got {x.shape}")
        if np.any(np.isnan(x)):
            raise ModelError("NaN feature: the trees were exported without missing-value rules")
        if self.f32:
            x = x.astype(np.float32).astype(np.float64)
        rows = np.arange(x.shape[0])
        raw = np.full(x.shape[0], self.init_raw)
        for left, right, feat, thr, val in self.trees:
            node = np.zeros(x.shape[0], dtype=np.int64)
            while True:
                inner = left[node] != -1
                if not inner.any():
                    break
                f = feat[node[inner]]
                go_left = x[rows[inner], f] <= thr[node[inner]]
                node[inner] = np.where(go_left, left[node[inner]], right[node[inner]])
            raw += self.scale * val[node]
        return raw

    def predict_proba(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return 1.0 / (1.0 + np.exp(-self.raw(x)))
