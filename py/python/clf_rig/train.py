"""Training the cascade: the contact classifier and the CNN-FiLM, from one dataset.

``prepare`` runs the fold-independent preprocessing once (NaN fill and the segment means for every
candidate downsample dimension, all in Rust); ``fit_cascade`` trains both models on a subset of
rows (a cross-validation fold or everything); ``predict`` runs the trained cascade on rows.
The CNN is trained on the frames in contact (where the location is defined), the classifier on
every frame. Normalisation statistics come from the training rows only.
"""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import cnn, gb, preprocess, recipes, targets
from clf_rig.dataset import Dataset, id_order
from clf_rig.errors import DatasetError, ModelError
from clf_rig.preprocess import NormStats


@dataclass(frozen=True)
class TrainConfig:
    gb: gb.GbConfig = field(default_factory=gb.GbConfig)
    cnn: cnn.CnnConfig = field(default_factory=cnn.CnnConfig)
    regions: int = targets.PAPER_REGIONS
    length_mm: float = targets.PAPER_LENGTH_MM
    sigma_mm: float = 2.65
    threshold: float = 0.5
    max_nan_fraction: float = 0.2
    # the regressor's recipe (clf_rig.recipes): "paper" (Table IV) or "clf2"
    recipe: str = "paper"
    clf2: recipes.Clf2Config = field(default_factory=recipes.Clf2Config)

    def __post_init__(self) -> None:
        if self.recipe not in recipes.RECIPES:
            raise ValueError(
                f"recipe must be one of {', '.join(recipes.RECIPES)}, got {self.recipe!r}"
            )

    @property
    def grid(self) -> targets.RegionGrid:
        return targets.RegionGrid(self.regions, self.length_mm)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrainConfig:
        g = dict(d["gb"])
        g["dims"] = tuple(g["dims"])
        return cls(
            gb.GbConfig(**g),
            cnn.CnnConfig(**d["cnn"]),
            clf2=recipes.Clf2Config(**d.get("clf2", {})),
            **{k: v for k, v in d.items() if k not in ("gb", "cnn", "clf2")},
        )


@dataclass
class Prepared:
    """A dataset with the rows that preprocess, their filled strain and GB features per ``D``."""

    data: Dataset
    filled: NDArray[np.float32]
    features: dict[int, NDArray[np.float64]]
    dropped: int


CnnInput = Callable[
    [NDArray[np.float32], NDArray[np.float64], NormStats],
    tuple[NDArray[np.float32], NDArray[np.float32]],
]


def prepare(data: Dataset, config: TrainConfig) -> Prepared:
    """Fill NaN gauges and compute the segment means for each candidate ``D`` (Rust)."""
    filled, ok = preprocess.fill_nan(data.strain, config.max_nan_fraction)
    dropped = int((~ok).sum())
    if not ok.any():
        raise DatasetError("no frame of the dataset can be preprocessed (all too NaN)")
    kept = data.subset(ok) if dropped else data
    filled = np.ascontiguousarray(filled[ok])
    feats = {d: preprocess.gb_features(filled, d) for d in sorted(set(config.gb.dims))}
    return Prepared(kept, filled, feats, dropped)


@dataclass
class Cascade:
    classifier: gb.GbModel
    regressor: cnn.CnnFilm | cnn.LocalNet
    stats: NormStats
    config: TrainConfig
    test_ids: list[str]
    n_train_frames: int
    n_train_contact: int

    def save(self, folder: str | Path) -> None:
        import torch

        p = Path(folder)
        p.mkdir(parents=True, exist_ok=True)
        with open(p / "classifier.pkl", "wb") as f:
            pickle.dump(self.classifier, f)
        torch.save(self.regressor.state_dict(), p / "cnn_film.pt")
        meta = {
            "format": "clf-rig-trained",
            "format_version": 1,
            "config": self.config.to_json(),
            "stats": self.stats.to_json(),
            "test_ids": self.test_ids,
            "gauge_count": self.regressor.gauge_count,
            "n_train_frames": self.n_train_frames,
            "n_train_contact": self.n_train_contact,
        }
        (p / "cascade.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")

    @classmethod
    def load(cls, folder: str | Path) -> Cascade:
        import torch

        p = Path(folder)
        try:
            meta = json.loads((p / "cascade.json").read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ModelError(f"{p}: no cascade.json (not a folder written by train)") from None
        if meta.get("format") != "clf-rig-trained":
            raise ModelError(f"{p / 'cascade.json'}: format {meta.get('format')!r}")
        config = TrainConfig.from_json(meta["config"])
        s = meta["stats"]
        stats = NormStats(
            np.asarray(s["strain_mean"]),
            np.asarray(s["strain_std"]),
            float(s["motor_mean_mm"]),
            float(s["motor_std_mm"]),
        )
        with open(p / "classifier.pkl", "rb") as f:
            clf = pickle.load(f)  # our own training output, never a download
        net = regressor_for(config, int(meta["gauge_count"]))
        net.load_state_dict(torch.load(p / "cnn_film.pt", weights_only=True))
        net.eval()
        return cls(
            clf,
            net,
            stats,
            config,
            list(meta["test_ids"]),
            int(meta["n_train_frames"]),
            int(meta["n_train_contact"]),
        )


def regressor_for(config: TrainConfig, gauge_count: int) -> cnn.CnnFilm | cnn.LocalNet:
    """An untrained regressor of the config's recipe (to load trained weights into)."""
    if config.recipe == "clf2":
        return cnn.LocalNet(
            gauge_count,
            config.regions,
            config.cnn.dropout,
            config.length_mm,
            channels=config.clf2.channels,
        )
    return cnn.CnnFilm(gauge_count, config.regions, config.cnn.dropout)


def gauge_pitch_mm(data: Dataset) -> float:
    """The dataset's gauge pitch (its metadata), else the ODiSI's 0.65 mm."""
    p = data.meta.get("gauge_pitch_mm")
    return float(p) if isinstance(p, (int, float)) and p > 0 else 0.65


def fit_classifier(prep: Prepared, rows: NDArray[np.bool_], config: TrainConfig) -> gb.GbModel:
    """The contact classifier of the cascade, on ``rows`` (the same for every recipe)."""
    rows = np.asarray(rows, dtype=bool)
    d = prep.data
    feats = {k: v[rows] for k, v in prep.features.items()}
    return gb.fit(feats, d.contact[rows], d.test_id[rows], config.gb)


def fit_cascade(
    prep: Prepared,
    rows: NDArray[np.bool_],
    config: TrainConfig,
    cnn_input: CnnInput = preprocess.cnn_input,
    progress: Callable[[int], Any] | None = None,
    classifier: gb.GbModel | None = None,
) -> Cascade:
    """Train the classifier and the regressor on ``rows`` of ``prep``.

    ``classifier`` reuses one already fitted on the same rows with the same ``config.gb`` (the
    study fits it once per fold for every recipe).
    """
    rows = np.asarray(rows, dtype=bool)
    d = prep.data
    y = d.contact[rows]
    groups = d.test_id[rows]
    clf = classifier if classifier is not None else fit_classifier(prep, rows, config)
    filled = prep.filled[rows]
    motor = d.motor_mm[rows]
    c = y & np.isfinite(d.location_mm[rows])
    if config.cnn.frame_stride > 1:
        keep = np.zeros_like(c)
        keep[np.flatnonzero(c)[:: config.cnn.frame_stride]] = True
        c = keep
    if c.sum() < 2:
        raise ModelError(f"only {int(c.sum())} training frames in contact: cannot train the CNN")
    epochs = progress(config.cnn.epochs) if progress else None
    if config.recipe == "clf2":
        stats = recipes.norm_stats(filled[c], motor[c])
        xs, xm = cnn_input(np.ascontiguousarray(filled[c]), np.ascontiguousarray(motor[c]), stats)
        net: cnn.CnnFilm | cnn.LocalNet = recipes.fit_local(
            xs,
            xm,
            d.force_n[rows][c],
            d.location_mm[rows][c],
            stats,
            config.cnn,
            config.clf2,
            config.regions,
            config.length_mm,
            gauge_pitch_mm(d),
            epochs,
        )
    else:
        stats = NormStats.fit(filled, motor)
        xs, xm = cnn_input(np.ascontiguousarray(filled[c]), np.ascontiguousarray(motor[c]), stats)
        tau = targets.encode(
            d.force_n[rows][c], d.location_mm[rows][c], config.grid, config.sigma_mm
        )
        net = cnn.fit(xs, xm, tau, config.cnn, epochs)
    return Cascade(
        clf,
        net,
        stats,
        config,
        sorted(set(map(str, groups)), key=id_order),
        int(rows.sum()),
        int(c.sum()),
    )


@dataclass
class Predictions:
    contact_probability: NDArray[np.float64]
    tau: NDArray[np.float64]


def predict(
    cascade: Cascade,
    prep: Prepared,
    rows: NDArray[np.bool_],
    cnn_input: CnnInput = preprocess.cnn_input,
) -> Predictions:
    """Contact probability for every row and ``tau`` for every row (the CNN is run on all rows
    so that the evaluation can pick the frames it scores)."""
    rows = np.asarray(rows, dtype=bool)
    prob = cascade.classifier.predict_proba(prep.features[cascade.classifier.dim][rows])
    xs, xm = cnn_input(
        np.ascontiguousarray(prep.filled[rows]),
        np.ascontiguousarray(prep.data.motor_mm[rows]),
        cascade.stats,
    )
    tau = cnn.predict(cascade.regressor, xs, xm)
    return Predictions(prob, tau)
