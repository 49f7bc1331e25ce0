"""The generalisation study: every recipe on several virtual robots, not one.

A **data set** of the study is a virtual rig (rig-sim batch mode): a *family* of physical
parameters (the calibrated defaults, or some pushed outside them, :data:`FAMILIES`) and a *rig
seed* (one robot of that family: registration, tare pattern, jig set-ups, spreads). For each
data set the study runs leave-one-test-id cross-validation of each recipe; for each cross pair
it trains each recipe on every frame of one data set and scores it on every frame of another,
without refitting anything (cross-robot). The scores are the paper's five metrics, means over
the held-out test ids, plus the refined localisation MAE.

The work is a list of independent tasks (:class:`DatasetTask`, :class:`FoldTask`,
:class:`CrossTask`), each run by a plain top-level function (:func:`make_dataset`,
:func:`run_fold`, :func:`run_cross`) on arguments that pickle, so any executor that maps a
function over a list can run a study (``mapper``: serial, or ``Executor.map`` of
:mod:`clf_rig.executor`: local processes or a Ray cluster).
Within a fold the contact classifier is fitted once and shared by every recipe (it does not
depend on the recipe).

``python -m clf_rig study --out reports/study`` writes ``table.md``, ``study.png`` (recipe x data
set x metric), ``results.json`` (every fold of every run) and ``command.txt``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig.dataset import PAPER_TEST_IDS, Dataset, id_order
from clf_rig.errors import ClfError, DatasetError, SimulationError

# Virtual-rig families: overrides of rig_sim::RigParams (dotted names) away from the calibrated
# defaults (crates/rig-sim/README.md). The local contact terms first: the calibrated rig's
# localisation rests on them, and a real fiber's local response is unknown.
FAMILIES: dict[str, dict[str, Any]] = {
    "calibrated": {},
    # bending alone: the strain only changes slope at the contact
    "bending-only": {"fiber.imprint_ue_per_n": 0.0, "fiber.contact_share": 0.0},
    "local-half": {"fiber.imprint_ue_per_n": 6000.0, "fiber.contact_share": 0.05},
    "local-double": {"fiber.imprint_ue_per_n": 24000.0, "fiber.contact_share": 0.2},
    "stiff-rod": {"rod.ei_eff_nm2": 2.0e-3, "rod.notch_ratio": 0.6},
    # a robot this soft bends its tip past a probe at 160 mm before the gauge reads the stop
    # force (the contact rolls over the tip): its rig puts the last jig site at 155 mm
    "soft-rod": {
        "rod.ei_eff_nm2": 6.0e-4,
        "rod.notch_ratio": 0.15,
        "probe.jig_locations_mm": [20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 155.0],
    },
    "tendon": {"tendon.stiffness_n_per_mm": 2.0, "tendon.friction": 0.25},
    "pickup": {
        "fiber.delta_mm": 0.12,
        "fiber.registration_sigma_mm": 2.5,
        "fiber.compression_transfer": 0.7,
    },
    "probe": {"probe.radius_mm": 3.5, "probe.contact_angle_deg": 20.0, "probe.friction": 0.3},
    "gauge": {"gauge.noise_n": 0.005, "gauge.filter_exponent": 10},
}

DEFAULT_DATASETS = (
    "calibrated:1",
    "calibrated:2",
    "calibrated:3",
    "bending-only:1",
    "local-half:1",
    "local-double:1",
    "stiff-rod:1",
    "soft-rod:1",
    "tendon:1",
    "pickup:1",
    "probe:1",
    "gauge:1",
)

METRICS = (
    "roc_auc",
    "recall",
    "precision",
    "force_mae_n",
    "loc_mae_mm",
    "loc_refined_mae_mm",
    "loc_firm_mae_mm",
)
# the true force from which a contact counts as firm for ``loc_firm_mae_mm``: the frames just
# past the contact threshold carry almost no location signal when the strain only bends, and
# they weigh heavily in the paper's mean (a contact that dwells at a light force)
FIRM_FORCE_N = 0.02


@dataclass(frozen=True)
class DatasetSpec:
    """One virtual robot: a family of parameters and a rig seed."""

    family: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.family}-s{self.seed}"

    @classmethod
    def parse(cls, text: str) -> DatasetSpec:
        """``family:seed`` with a family of :data:`FAMILIES`."""
        fam, _, seed = text.partition(":")
        if fam not in FAMILIES:
            raise ClfError(f"unknown study family {fam!r} (known: {', '.join(FAMILIES)})")
        try:
            s = int(seed) if seed else 1
        except ValueError:
            raise ClfError(f"{text!r}: the rig seed after ':' must be an integer") from None
        return cls(fam, s, dict(FAMILIES[fam]))


@dataclass(frozen=True)
class PretrainSpec:
    """A pretraining set: contacts at sites every ``step_mm`` on one virtual robot, or on
    several (their data sets concatenated: a net pretrained on robots whose physics differs
    cannot lean on what only one of them has)."""

    specs: tuple[DatasetSpec, ...]
    step_mm: float = 5.0
    repetitions: int = 1

    def __post_init__(self) -> None:
        if not self.specs:
            raise ClfError("a pretraining set needs at least one virtual robot")
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            raise ClfError(f"a pretraining robot is named twice: {names}")

    @property
    def name(self) -> str:
        robots = "+".join(s.name for s in self.specs)
        return f"dense-{robots}-{self.step_mm:g}mm-{self.repetitions}rep"

    def part_name(self, spec: DatasetSpec) -> str:
        return f"dense-{spec.name}-{self.step_mm:g}mm-{self.repetitions}rep"


@dataclass(frozen=True)
class DatasetTask:
    spec: DatasetSpec
    test_ids: tuple[str, ...]
    repetitions: int
    rate_hz: float
    path: str
    dense_step_mm: float | None = None  # dense sites (a pretraining set) instead of the jig's


@dataclass(frozen=True)
class FoldTask:
    """Hold out ``held_out`` of the data set at ``path``; train every recipe on the rest."""

    dataset: str
    path: str
    held_out: str
    configs: dict[str, dict[str, Any]]  # recipe label -> TrainConfig.to_json()


@dataclass(frozen=True)
class CrossTask:
    """Train on every frame at ``train_path``; score on every frame of each of ``tests``."""

    train: str
    train_path: str
    tests: tuple[tuple[str, str], ...]  # (name, path)
    configs: dict[str, dict[str, Any]]


Cols = dict[str, NDArray]


class StudyDataError(SimulationError):
    """A data set of the study cannot be simulated: which virtual robot (``dataset``,
    ``family``, ``seed``, ``overrides``), which run (``test_id`` and ``repetition``, ``None``
    when the failure is not one run's) and why (``reason``, the virtual rig's own error)."""

    def __init__(
        self,
        spec: DatasetSpec,
        test_id: str | None,
        repetition: int | None,
        reason: str,
    ) -> None:
        self.dataset = spec.name
        self.family = spec.family
        self.seed = spec.seed
        self.overrides = dict(spec.overrides)
        self.test_id = test_id
        self.repetition = repetition
        self.reason = reason
        run = "" if test_id is None else f"test id {test_id}"
        if test_id is not None and repetition is not None:
            run += f" repetition {repetition}"
        where = f"{run} cannot be simulated" if run else "cannot be simulated"
        super().__init__(
            f"study data set {spec.name} (family {spec.family!r}, rig seed {spec.seed}, "
            f"overrides {json.dumps(self.overrides, sort_keys=True)}): {where}: {reason}"
        )

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across the executor's processes
        spec = DatasetSpec(self.family, self.seed, self.overrides)
        return (type(self), (spec, self.test_id, self.repetition, self.reason))


def _study_data_error(spec: DatasetSpec, e: SimulationError) -> StudyDataError:
    """The virtual rig's error ``e`` with the robot it happened on (and the run, which the
    native error carries as ``test_id`` and ``repetition`` attributes)."""
    test_id = getattr(e, "test_id", None)
    rep = getattr(e, "repetition", None)
    reason = str(e)
    prefix = f"test {test_id} repetition {rep}: "
    if test_id is not None and reason.startswith(prefix):
        reason = reason[len(prefix) :]
    return StudyDataError(spec, test_id, rep, reason)


def make_dataset(task: DatasetTask) -> str:
    """Simulate the data set of ``task`` (unless its file exists); returns its path.

    A data set the virtual rig cannot simulate raises :class:`StudyDataError`, naming the
    family, the rig seed, the test id and repetition, and the reason; no file is written.
    """
    from clf_rig import sources

    p = Path(task.path)
    if p.exists():
        return str(p)
    params = sources.rig_params(task.spec.overrides)
    try:
        if task.dense_step_mm is not None:
            d = sources.simulate_dense(
                task.dense_step_mm, task.repetitions, task.spec.seed, task.rate_hz, params
            )
        else:
            d = sources.simulate(
                list(task.test_ids), task.repetitions, task.spec.seed, task.rate_hz, params
            )
    except SimulationError as e:
        raise _study_data_error(task.spec, e) from e
    d.meta["study_family"] = task.spec.family
    d.meta["study_overrides"] = task.spec.overrides
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.stem + ".tmp.npz")
    d.save(tmp)
    tmp.replace(p)
    return str(p)


def mixture(parts: Sequence[str], path: Path) -> str:
    """One data set of several (a pretraining set over several robots, runs kept apart:
    :meth:`Dataset.concat_runs`); one part is itself."""
    if len(parts) == 1:
        return str(parts[0])
    if path.exists():
        return str(path)
    mixed = Dataset.concat_runs([Dataset.load(p) for p in parts])
    mixed.meta["study_mixture"] = [str(p) for p in parts]
    tmp = path.with_name(path.stem + ".tmp.npz")
    mixed.save(tmp)
    tmp.replace(path)
    return str(path)


_PREPARED: dict[tuple[str, float], Any] = {}


def _prepared(path: str, config: Any) -> Any:
    """The prepared data set at ``path`` (cached per process: folds of one data set share it)."""
    from clf_rig import train

    key = (path, config.max_nan_fraction, tuple(sorted(set(config.gb.dims))))
    if key not in _PREPARED:
        _PREPARED.clear()  # one data set at a time per worker
        _PREPARED[key] = train.prepare(Dataset.load(path), config)
    return _PREPARED[key]


def _configs(configs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    from clf_rig.train import TrainConfig

    return {k: TrainConfig.from_json(v) for k, v in configs.items()}


def _classifiers(prep: Any, rows: NDArray[np.bool_], cfgs: dict[str, Any]) -> dict[str, Any]:
    """One classifier per distinct GB configuration, shared by the recipes that use it."""
    from clf_rig import train

    fitted: dict[str, Any] = {}
    out = {}
    for label, cfg in cfgs.items():
        key = json.dumps(asdict(cfg.gb), sort_keys=True) + str(cfg.max_nan_fraction)
        if key not in fitted:
            fitted[key] = train.fit_classifier(prep, rows, cfg)
        out[label] = fitted[key]
    return out


def _predict_cols(cascade: Any, prep: Any, rows: NDArray[np.bool_]) -> Cols:
    from clf_rig import targets, train

    pred = train.predict(cascade, prep, rows)
    dec = targets.decode(pred.tau, cascade.config.grid)
    d = prep.data
    return {
        "test_id": d.test_id[rows],
        "contact": d.contact[rows],
        "probability": pred.contact_probability,
        "force_true_n": d.force_n[rows],
        "force_pred_n": dec.force_n,
        "loc_true_mm": d.location_mm[rows],
        "loc_pred_mm": dec.location_mm,
        "loc_refined_mm": dec.refined_location_mm,
    }


def run_fold(task: FoldTask) -> dict[str, Cols]:
    """One held-out test id of one data set, every recipe: ``{recipe: predictions}``."""
    from clf_rig import train

    cfgs = _configs(task.configs)
    first = next(iter(cfgs.values()))
    prep = _prepared(task.path, first)
    test = prep.data.test_id == task.held_out
    if not test.any():
        raise DatasetError(f"{task.dataset}: no frame of test id {task.held_out}")
    clfs = _classifiers(prep, ~test, cfgs)
    out = {}
    for label, cfg in cfgs.items():
        casc = train.fit_cascade(prep, ~test, cfg, classifier=clfs[label])
        out[label] = _predict_cols(casc, prep, test)
    return out


def run_cross(task: CrossTask) -> dict[str, dict[str, Cols]]:
    """Train every recipe on one data set, score on others: ``{recipe: {test set: preds}}``."""
    from clf_rig import train

    cfgs = _configs(task.configs)
    first = next(iter(cfgs.values()))
    prep = _prepared(task.train_path, first)
    rows = np.ones(len(prep.data), bool)
    clfs = _classifiers(prep, rows, cfgs)
    cascades = {
        label: train.fit_cascade(prep, rows, cfg, classifier=clfs[label])
        for label, cfg in cfgs.items()
    }
    out: dict[str, dict[str, Cols]] = {label: {} for label in cfgs}
    for name, path in task.tests:
        tp = train.prepare(Dataset.load(path), first)
        every = np.ones(len(tp.data), bool)
        for label, casc in cascades.items():
            out[label][name] = _predict_cols(casc, tp, every)
    return out


Mapper = Callable[[Callable[[Any], Any], Sequence[Any]], Iterable[Any]]


def serial_map(fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterable[Any]:
    return map(fn, items)


def score(cols: Cols, threshold: float) -> dict[str, Any]:
    """Per test id and mean of the paper's metrics (and the refined localisation MAE)."""
    from clf_rig import cv, metrics

    ids = sorted({str(t) for t in cols["test_id"]}, key=id_order)
    res = cv.from_predictions(ids, cols, {t: 0 for t in ids}, {}, threshold)
    per = {t: res.per_fold[t].as_dict() for t in ids}
    firm = np.asarray(cols["force_true_n"], dtype=np.float64) >= FIRM_FORCE_N
    for t in ids:
        c = (cols["test_id"] == t) & cols["contact"]
        per[t]["loc_refined_mae_mm"] = metrics.mae(
            cols["loc_true_mm"][c], cols["loc_refined_mm"][c]
        )
        f = c & firm
        per[t]["loc_firm_mae_mm"] = metrics.mae(cols["loc_true_mm"][f], cols["loc_pred_mm"][f])
    mean = dict(res.mean)
    for k in ("loc_refined_mae_mm", "loc_firm_mae_mm"):
        vals = np.array([per[t][k] for t in ids], dtype=np.float64)
        mean[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    return {"mean": mean, "per_test_id": per}


@dataclass
class StudyResult:
    rows: list[dict[str, Any]]  # recipe, kind (cv | cross), dataset, mean, per_test_id
    datasets: list[str]
    recipes: list[str]
    settings: dict[str, Any]
    timings_s: dict[str, float]


def run_study(
    specs: Sequence[DatasetSpec],
    configs: dict[str, Any],
    data_dir: str | Path,
    test_ids: Sequence[str] = PAPER_TEST_IDS,
    hold_out: Sequence[str] | None = None,
    repetitions: int = 3,
    rate_hz: float = 20.0,
    cross_train: Sequence[str] | None = None,
    pretrain: PretrainSpec | None = None,
    pretrain_recipes: Sequence[str] | None = None,
    task_cache: str | Path | None = None,
    mapper: Mapper = serial_map,
    log: Callable[[str], None] = lambda s: None,
) -> StudyResult:
    """Simulate the data sets, cross-validate every recipe on each, score the cross pairs.

    ``configs`` maps a recipe label to its :class:`clf_rig.train.TrainConfig`. ``hold_out``
    restricts the CV to those folds (default: every test id). ``cross_train`` names the data
    sets trained on for the cross-robot scores (each then scored on every other data set; default
    the first data set; empty: none). ``pretrain`` adds, for each recipe, the same recipe
    pretrained on that robot's dense sites and fine-tuned (label ``<recipe>+pretrain``);
    ``pretrain_recipes`` limits that to some recipes. ``task_cache`` keeps each finished fold
    and cross task there (by its content), so that a study stopped part-way, or run again with
    fewer data sets or folds, reuses what was done.
    """
    t0 = time.perf_counter()
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ClfError(f"a data set is named twice: {names}")
    if not configs:
        raise ClfError("the study needs at least one recipe")
    folds = list(hold_out) if hold_out else list(test_ids)
    if not set(folds) <= set(test_ids):
        raise ClfError(f"held-out ids {sorted(set(folds) - set(test_ids))} are not simulated")
    cross = list(names[:1] if cross_train is None else cross_train)
    if not set(cross) <= set(names):
        raise ClfError(f"cross-train data sets {sorted(set(cross) - set(names))} not in the study")
    ddir = Path(data_dir)
    tag = f"{len(test_ids)}ids-{repetitions}rep-{rate_hz:g}hz"
    dtasks = [
        DatasetTask(s, tuple(test_ids), repetitions, rate_hz, str(ddir / f"{s.name}-{tag}.npz"))
        for s in specs
    ]
    if pretrain is not None:
        dtasks += [
            DatasetTask(
                spec,
                tuple(PAPER_TEST_IDS),
                pretrain.repetitions,
                rate_hz,
                str(ddir / f"{pretrain.part_name(spec)}-{rate_hz:g}hz.npz"),
                pretrain.step_mm,
            )
            for spec in pretrain.specs
        ]
    made = list(mapper(make_dataset, dtasks))
    paths = dict(zip(names, made))
    if pretrain is not None:
        pre_path = mixture(made[len(specs) :], ddir / f"{pretrain.name}-{rate_hz:g}hz.npz")
        pick = set(configs if pretrain_recipes is None else pretrain_recipes)
        if not pick <= set(configs):
            raise ClfError(f"pretrain recipes {sorted(pick - set(configs))} are not in the study")
        configs = dict(configs) | {
            f"{k}+pretrain": replace(c, pretrain=pre_path) for k, c in configs.items() if k in pick
        }
        pre = [c.to_json() for k, c in configs.items() if k.endswith("+pretrain")]
        for _ in mapper(_pretrain_task, pre):  # once per recipe, cached for every fold
            pass
    t1 = time.perf_counter()
    log(f"{len(paths)} data sets ready ({t1 - t0:.0f} s)")
    cj = {k: c.to_json() for k, c in configs.items()}
    ftasks = [FoldTask(n, paths[n], t, cj) for n in names for t in folds]
    ctasks = [
        CrossTask(tr, paths[tr], tuple((n, paths[n]) for n in names if n != tr), cj)
        for tr in cross
        if len(names) > 1
    ]
    results: list[Any] = []
    # the cross pairs first: a study stopped part-way (task_cache) has them and whole data sets
    tasks: list[Any] = [*ctasks, *ftasks]
    if task_cache is not None:
        tasks = [(t, str(task_cache)) for t in tasks]
    run = _run_any if task_cache is None else _run_cached
    for done, r in enumerate(mapper(run, tasks), start=1):
        results.append(r)
        log(f"task {done}/{len(ftasks) + len(ctasks)} done ({time.perf_counter() - t1:.0f} s)")
    t2 = time.perf_counter()
    cross_out, fold_out = results[: len(ctasks)], results[len(ctasks) :]
    threshold = {k: c.threshold for k, c in configs.items()}
    rows: list[dict[str, Any]] = []
    for label in configs:
        for n in names:
            parts = [r[label] for t, r in zip(ftasks, fold_out) if t.dataset == n]
            cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            rows.append(
                {"recipe": label, "kind": "cv", "dataset": n} | score(cols, threshold[label])
            )
        for t, r in zip(ctasks, cross_out):
            for n, cols in r[label].items():
                rows.append(
                    {"recipe": label, "kind": "cross", "dataset": f"{t.train} -> {n}"}
                    | score(cols, threshold[label])
                )
    settings = {
        "datasets": [asdict(s) | {"name": s.name} for s in specs],
        "test_ids": list(test_ids),
        "hold_out": folds,
        "repetitions": repetitions,
        "rate_hz": rate_hz,
        "cross_train": cross,
        "pretrain": None if pretrain is None else asdict(pretrain) | {"name": pretrain.name},
        "configs": cj,
    }
    timings = {"datasets_s": t1 - t0, "training_s": t2 - t1, "total_s": time.perf_counter() - t0}
    return StudyResult(rows, names, list(configs), settings, timings)


def _pretrain_task(config: dict[str, Any]) -> str:
    """Pretrain one recipe's regressor (cached on disk for every later fold)."""
    from clf_rig import train

    cfg = train.TrainConfig.from_json(config)
    train.pretrained(cfg, Dataset.load(str(cfg.pretrain)).gauge_count)
    return str(cfg.pretrain)


def _task_key(task: FoldTask | CrossTask) -> str:
    import hashlib

    doc: dict[str, Any] = {"kind": type(task).__name__, **asdict(task)}
    # a data set simulated again at the same path (another build of the rig) is another task
    files = [task.path] if isinstance(task, FoldTask) else [task.train_path]
    if isinstance(task, CrossTask):
        files += [p for _, p in task.tests]
    doc["files"] = [(f, os.stat(f).st_size, os.stat(f).st_mtime_ns) for f in files]
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]


def _run_cached(item: tuple[FoldTask | CrossTask, str]) -> Any:
    """:func:`_run_any` with its result kept under the cache folder (by the task's content)."""
    import pickle

    task, folder = item
    path = Path(folder) / f"{_task_key(task)}.pkl"
    if path.exists():
        with open(path, "rb") as f:
            return pickle.load(f)  # written by this function, never a download
    out = _run_any(task)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(out, f)
    tmp.replace(path)
    return out


def _run_any(task: FoldTask | CrossTask) -> Any:
    return run_fold(task) if isinstance(task, FoldTask) else run_cross(task)


# --- report -----------------------------------------------------------------------------------

_HEAD = {
    "roc_auc": "ROC-AUC",
    "recall": "recall",
    "precision": "precision",
    "force_mae_n": "force MAE (N)",
    "loc_mae_mm": "loc. MAE (mm)",
    "loc_refined_mae_mm": "refined loc. (mm)",
    "loc_firm_mae_mm": f"loc., F >= {FIRM_FORCE_N:g} N (mm)",
}


def _fmt(k: str, v: float) -> str:
    if not np.isfinite(v):
        return "–"
    if k == "force_mae_n":
        return f"{v:.4f}"
    if k.startswith("loc"):
        return f"{v:.2f}"
    return f"{v:.3f}"


def table_markdown(res: StudyResult) -> str:
    """One row per (data set, recipe): CV rows first, then the cross-robot rows."""
    lines = [
        "| run | data set | recipe | " + " | ".join(_HEAD[k] for k in METRICS) + " |",
        "|---|---|---|" + "---|" * len(METRICS),
    ]
    for kind in ("cv", "cross"):
        keys = []
        for r in res.rows:
            if r["kind"] == kind and r["dataset"] not in keys:
                keys.append(r["dataset"])
        for ds in keys:
            for r in res.rows:
                if r["kind"] == kind and r["dataset"] == ds:
                    m = r["mean"]
                    cells = " | ".join(_fmt(k, m[k]) for k in METRICS)
                    lines.append(f"| {kind} | {ds} | {r['recipe']} | {cells} |")
    return "\n".join(lines)


def figure(res: StudyResult, path: str | Path) -> Path:
    """Recipe x data set x metric: one panel per metric, bars per recipe."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: list[tuple[str, str]] = []
    for r in res.rows:
        key = (r["kind"], r["dataset"])
        if key not in runs:
            runs.append(key)
    labels = [ds if kind == "cv" else f"x {ds}" for kind, ds in runs]
    fig, axes = plt.subplots(
        len(METRICS), 1, figsize=(max(8, 0.55 * len(runs) + 2), 2.2 * len(METRICS))
    )
    width = 0.8 / max(1, len(res.recipes))
    x = np.arange(len(runs))
    for ax, k in zip(axes, METRICS):
        for i, rec in enumerate(res.recipes):
            vals = []
            for kind, ds in runs:
                m = [
                    r["mean"][k]
                    for r in res.rows
                    if (r["kind"], r["dataset"], r["recipe"]) == (kind, ds, rec)
                ]
                vals.append(m[0] if m else np.nan)
            ax.bar(x + (i - (len(res.recipes) - 1) / 2) * width, vals, width, label=rec)
        ax.set_ylabel(_HEAD[k], fontsize=8)
        ax.set_xticks(x)
        ax.set_xticklabels(labels if k == METRICS[-1] else [], rotation=60, ha="right", fontsize=7)
        ax.grid(axis="y", alpha=0.3)
        if k in ("roc_auc", "recall", "precision"):
            lo = min([r["mean"][k] for r in res.rows if np.isfinite(r["mean"][k])], default=0.0)
            ax.set_ylim(max(0.0, lo - 0.05), 1.0)
    axes[0].legend(fontsize=8, ncol=len(res.recipes))
    axes[0].set_title(
        "Generalisation study: CV on each virtual robot, and cross-robot (x train -> test)",
        fontsize=9,
    )
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def write(res: StudyResult, out: str | Path, command: str) -> list[Path]:
    """``table.md``, ``study.png``, ``results.json`` and ``command.txt`` under ``out``."""
    from clf_rig.cv import _finite

    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    t = res.timings_s
    s = res.settings
    cfg0 = next(iter(s["configs"].values()))
    head = [
        "# Generalisation study",
        "",
        f"Made by `{command}` in {t['total_s'] / 60:.1f} min wall "
        f"(data sets {t['datasets_s']:.0f} s, "
        f"training and scoring {t['training_s'] / 60:.1f} min).",
        "",
        f"Data sets: {', '.join(res.datasets)} ({len(s['test_ids'])} test ids x "
        f"{s['repetitions']} repetitions at {s['rate_hz']:g} Hz, rig-sim batch mode; families "
        "in `clf_rig.study.FAMILIES`). CV folds held out: "
        f"{', '.join(s['hold_out'])}. "
        f"Cross-robot: trained on {', '.join(s['cross_train']) or '–'}, "
        f"scored on every other data set. Recipes: {', '.join(res.recipes)}; "
        f"{cfg0['cnn']['epochs']} epochs, GB dims {cfg0['gb']['dims']}, "
        f"{cfg0['gb']['n_estimators']} trees.",
        "",
        "Means over the held-out test ids (the paper's five metrics; refined loc.: the parabola "
        "readout of the same output).",
        "",
        "",
    ]
    files = [o / "table.md", o / "results.json", o / "command.txt"]
    (o / "table.md").write_text("\n".join(head) + table_markdown(res) + "\n", encoding="utf-8")
    (o / "results.json").write_text(
        json.dumps(
            _finite(
                {
                    "rows": res.rows,
                    "datasets": res.datasets,
                    "recipes": res.recipes,
                    "settings": res.settings,
                    "timings_s": res.timings_s,
                }
            ),
            indent=1,
        ),
        encoding="utf-8",
    )
    (o / "command.txt").write_text(command + "\n", encoding="utf-8")
    files.append(figure(res, o / "study.png"))
    return files


def parse_variant(text: str, base: Any) -> tuple[str, Any]:
    """``LABEL=RECIPE[:FIELD=VALUE,...]`` -> ``(label, TrainConfig)``: ``base`` with the recipe
    and the fields set (``cnn.epochs=36``, ``clf2.flip=true``, ``norm_frames="contact"``)."""
    from clf_rig.recipes import RECIPES

    label, eq, rest = text.partition("=")
    recipe, _, changes = rest.partition(":")
    if not eq or not label.strip() or recipe not in RECIPES:
        raise ClfError(
            f"a study variant is LABEL=RECIPE[:FIELD=VALUE,...] with RECIPE one of "
            f"{', '.join(RECIPES)}, got {text!r}"
        )
    d = replace(base, recipe=recipe).to_json()
    for item in filter(None, changes.split(",")):
        name, eq, value = item.partition("=")
        if not eq:
            raise ClfError(f"variant {label}: {item!r} is not FIELD=VALUE")
        try:
            v = json.loads(value)
        except ValueError:
            raise ClfError(f"variant {label}: {value!r} is not a JSON value") from None
        node = d
        parts = name.strip().split(".")
        for key in parts[:-1]:
            if not isinstance(node.get(key), dict):
                raise ClfError(f"variant {label}: unknown field {name!r}")
            node = node[key]
        if parts[-1] not in node or isinstance(node[parts[-1]], dict):
            raise ClfError(f"variant {label}: unknown field {name!r}")
        node[parts[-1]] = v
    from clf_rig.train import TrainConfig

    try:
        return label.strip(), TrainConfig.from_json(d)
    except (TypeError, ValueError) as e:
        raise ClfError(f"variant {label}: {e}") from None


def recipe_configs(base: Any, recipes: Sequence[str]) -> dict[str, Any]:
    """One :class:`clf_rig.train.TrainConfig` per recipe from shared options."""
    return {r: replace(base, recipe=r) for r in recipes}
