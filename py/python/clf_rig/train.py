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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import cnn, gb, preprocess, recipes, targets
from clf_rig.dataset import Dataset, id_order
from clf_rig.errors import DatasetError, ModelError
from clf_rig.preprocess import NormStats

NORM_FRAMES = ("all", "contact")
# the motor normalisation of motor_input=False: every position maps to |x| < 1e-6
MOTOR_OFF_STD_MM = 1.0e9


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
    # pretraining (:func:`pretrained`): the regressor is first trained on this dataset (e.g.
    # virtual-rig contacts at dense sites), then fine-tuned on the training rows at the recipe's
    # learning rate times ``finetune_lr_scale``; ``pretrain_epochs`` 0 takes ``cnn.epochs``
    pretrain: str | None = None
    pretrain_epochs: int = 0
    finetune_lr_scale: float = 0.3
    # the frames the paper recipe's per-gauge normalisation is fitted on: "all" training rows
    # (as Table IV was made) or the "contact" frames the regressor trains on (clf2 always uses
    # its contact frames)
    norm_frames: str = "all"
    # False: the regressor sees a constant motor input (its normalisation maps every position to
    # 0), so the motor position cannot identify a test id; the bundle format is unchanged
    motor_input: bool = True

    def __post_init__(self) -> None:
        if self.recipe not in recipes.RECIPES:
            raise ValueError(
                f"recipe must be one of {', '.join(recipes.RECIPES)}, got {self.recipe!r}"
            )
        if self.norm_frames not in NORM_FRAMES:
            raise ValueError(
                f"norm_frames must be one of {', '.join(NORM_FRAMES)}, got {self.norm_frames!r}"
            )
        if self.pretrain_epochs < 0:
            raise ValueError(f"pretrain_epochs must be >= 0, got {self.pretrain_epochs}")
        if not (np.isfinite(self.finetune_lr_scale) and self.finetune_lr_scale > 0):
            raise ValueError(f"finetune_lr_scale must be > 0, got {self.finetune_lr_scale}")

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
    init: cnn.CnnFilm | cnn.LocalNet | None = None
    cnn_cfg, clf2_cfg = config.cnn, config.clf2
    if config.pretrain is not None:
        init, stats = pretrained(config, prep.filled.shape[1])
        cnn_cfg = replace(cnn_cfg, learning_rate=cnn_cfg.learning_rate * config.finetune_lr_scale)
        clf2_cfg = replace(
            clf2_cfg, learning_rate=clf2_cfg.learning_rate * config.finetune_lr_scale
        )
    else:
        stats = fit_stats(config, filled, motor, c)
    xs, xm = cnn_input(np.ascontiguousarray(filled[c]), np.ascontiguousarray(motor[c]), stats)
    net = _fit_regressor(
        xs,
        xm,
        d.force_n[rows][c],
        d.location_mm[rows][c],
        stats,
        replace(config, cnn=cnn_cfg, clf2=clf2_cfg),
        gauge_pitch_mm(d),
        epochs,
        init,
    )
    return Cascade(
        clf,
        net,
        stats,
        config,
        sorted(set(map(str, groups)), key=id_order),
        int(rows.sum()),
        int(c.sum()),
    )


def fit_stats(
    config: TrainConfig,
    filled: NDArray[np.float32],
    motor_mm: NDArray[np.float64],
    contact: NDArray[np.bool_],
) -> NormStats:
    """The regressor's input normalisation from training rows (``contact``: its frames)."""
    if config.recipe == "clf2":
        stats = recipes.norm_stats(filled[contact], motor_mm[contact])
    elif config.norm_frames == "contact":
        stats = NormStats.fit(filled[contact], motor_mm[contact])
    else:
        stats = NormStats.fit(filled, motor_mm)
    if not config.motor_input:
        stats = replace(stats, motor_mean_mm=0.0, motor_std_mm=MOTOR_OFF_STD_MM)
    return stats


def _fit_regressor(
    xs: NDArray[np.float32],
    xm: NDArray[np.float32],
    force_n: NDArray[np.float64],
    location_mm: NDArray[np.float64],
    stats: NormStats,
    config: TrainConfig,
    pitch_mm: float,
    epochs: Any = None,
    init: cnn.CnnFilm | cnn.LocalNet | None = None,
) -> cnn.CnnFilm | cnn.LocalNet:
    """The recipe's regressor trained on normalised contact frames (from ``init`` if given)."""
    if config.recipe == "clf2":
        if init is not None and not isinstance(init, cnn.LocalNet):
            raise ModelError("a clf2 regressor fine-tunes a pretrained LocalNet only")
        return recipes.fit_local(
            xs,
            xm,
            force_n,
            location_mm,
            stats,
            config.cnn,
            config.clf2,
            config.regions,
            config.length_mm,
            pitch_mm,
            epochs,
            init=init,
        )
    if init is not None and not isinstance(init, cnn.CnnFilm):
        raise ModelError("a paper regressor fine-tunes a pretrained CnnFilm only")
    tau = targets.encode(force_n, location_mm, config.grid, config.sigma_mm)
    return cnn.fit(xs, xm, tau, config.cnn, epochs, init=init)


def _pretrain_key(config: TrainConfig) -> str:
    """What a pretrained regressor depends on: the pretraining file's bytes and the options."""
    import hashlib

    assert config.pretrain is not None
    h = hashlib.sha256()
    try:
        with open(config.pretrain, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        raise DatasetError(
            f"{config.pretrain}: cannot read the pretraining dataset ({e})"
        ) from None
    opts = {
        "recipe": config.recipe,
        "cnn": asdict(config.cnn),
        "clf2": asdict(config.clf2),
        "regions": config.regions,
        "length_mm": config.length_mm,
        "sigma_mm": config.sigma_mm,
        "max_nan_fraction": config.max_nan_fraction,
        "pretrain_epochs": config.pretrain_epochs,
    }
    h.update(json.dumps(opts, sort_keys=True).encode())
    return h.hexdigest()[:24]


def _pretrain_dir() -> Path:
    import os

    root = os.environ.get("CLF_RIG_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "clf-rig"
    return base / "pretrained"


_PRETRAINED: dict[str, tuple[dict[str, Any], NormStats]] = {}


def pretrained(
    config: TrainConfig, gauge_count: int
) -> tuple[cnn.CnnFilm | cnn.LocalNet, NormStats]:
    """The regressor pretrained on ``config.pretrain`` and its input normalisation.

    Pretraining does not depend on the fold: it runs once per pretraining file and options and
    is cached (in this process and under ``$CLF_RIG_CACHE/pretrained``, default
    ``~/.cache/clf-rig``; a file lock keeps two processes from training it twice). Each call
    returns a fresh copy to fine-tune. The normalisation is the pretraining set's (fitted as the
    recipe fits it on training rows), kept for fine-tuning: the pretrained first layers expect it.
    """
    import fcntl

    import torch

    key = _pretrain_key(config)
    if key not in _PRETRAINED:
        folder = _pretrain_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{key}.pt"
        with open(folder / f"{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not path.exists():
                net, stats = _pretrain(config)
                tmp = path.with_suffix(".tmp")
                torch.save({"state": net.state_dict(), "stats": stats.to_json()}, tmp)
                tmp.replace(path)
        saved = torch.load(path, weights_only=True)
        s = saved["stats"]
        _PRETRAINED[key] = (
            saved["state"],
            NormStats(
                np.asarray(s["strain_mean"]),
                np.asarray(s["strain_std"]),
                float(s["motor_mean_mm"]),
                float(s["motor_std_mm"]),
            ),
        )
    state, stats = _PRETRAINED[key]
    if stats.strain_mean.shape != (gauge_count,):
        raise DatasetError(
            f"{config.pretrain}: pretrained on {stats.strain_mean.shape[0]} gauges, the training "
            f"data has {gauge_count}"
        )
    net = regressor_for(config, gauge_count)
    net.load_state_dict(state)
    return net, stats


def _pretrain(config: TrainConfig) -> tuple[cnn.CnnFilm | cnn.LocalNet, NormStats]:
    assert config.pretrain is not None
    d = Dataset.load(config.pretrain)
    filled, ok = preprocess.fill_nan(d.strain, config.max_nan_fraction)
    if not ok.any():
        raise DatasetError(f"{config.pretrain}: no frame can be preprocessed (all too NaN)")
    filled = np.ascontiguousarray(filled[ok])
    d = d.subset(ok)
    c = d.contact & np.isfinite(d.location_mm)
    if config.cnn.frame_stride > 1:
        keep = np.zeros_like(c)
        keep[np.flatnonzero(c)[:: config.cnn.frame_stride]] = True
        c = keep
    if c.sum() < 2:
        raise DatasetError(f"{config.pretrain}: fewer than 2 frames in contact to pretrain on")
    stats = fit_stats(config, filled, d.motor_mm, c)
    xs, xm = preprocess.cnn_input(
        np.ascontiguousarray(filled[c]), np.ascontiguousarray(d.motor_mm[c]), stats
    )
    epochs = config.pretrain_epochs or config.cnn.epochs
    cfg = replace(config, cnn=replace(config.cnn, epochs=epochs))
    net = _fit_regressor(xs, xm, d.force_n[c], d.location_mm[c], stats, cfg, gauge_pitch_mm(d))
    return net, stats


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
