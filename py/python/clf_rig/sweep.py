"""Hyper-parameter search over the recipe's options, scored by leave-one-test-id cross-validation.

The search runs on Ray Tune: each trial is one configuration of the recipe (learning rate,
epochs, target width ``sigma``, weight decay and dropout, the GB downsample candidates), drawn
from a search space by Tune's random search (seeded), and cross-validates it fold by fold in the
same order as ``cv``. After each fold it reports the running mean over the folds done, and the
ASHA scheduler stops the trials that trail the others at the same number of folds (the fidelity
is the number of folds, so a stopped trial has cost only the folds it ran). A trial that runs
all folds reports exactly the mean of the 16-fold table ``cv`` prints for the same options; the
best such trial is written as the ``cv``/``train`` options that reproduce it.

The prepared dataset goes to the object store once (``tune.with_parameters``); every trial asks
for as many CPUs as the torch thread count. Without a cluster address Ray is started on this
machine with ``--jobs`` CPUs. This module needs Ray Tune (``pip install './py[ray]'``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ray import tune

from clf_rig.dataset import Dataset
from clf_rig.errors import ClfError
from clf_rig.train import TrainConfig

#: The metrics a sweep can rank by, and which way is better.
MODES = {
    "roc_auc": "max",
    "recall": "max",
    "precision": "max",
    "force_mae_n": "min",
    "loc_mae_mm": "min",
}

#: Options a search space may set (the names of the ``cv`` options, dashes as underscores).
OPTIONS = ("lr", "epochs", "sigma_mm", "weight_decay", "dropout", "dims")

#: The default search space: around the paper's recipe (lr 1e-3, 60 epochs, sigma 2.65 mm,
#: dropout 0.1, no weight decay, D from 8 16 32 64). ``randint`` excludes its upper bound.
DEFAULT_SPACE: dict[str, dict[str, Any]] = {
    "lr": {"loguniform": [3e-4, 3e-3]},
    "epochs": {"randint": [10, 61]},
    "sigma_mm": {"uniform": [1.5, 4.0]},
    "weight_decay": {"choice": [0.0, 1e-5, 1e-4, 1e-3]},
    "dropout": {"uniform": [0.0, 0.3]},
    "dims": {"choice": [[8, 16, 32, 64], [16, 32], [32, 64], [16], [32]]},
}

_KINDS = ("loguniform", "uniform", "randint", "choice")
_BARS: dict[int, Any] = {}


def load_space(path: Path) -> dict[str, dict[str, Any]]:
    try:
        space = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ClfError(f"{path}: not a readable JSON search space ({e})") from None
    check_space(space)
    return space


def check_space(space: Mapping[str, Any]) -> None:
    """A search space maps options to one of ``{"loguniform"|"uniform"|"randint": [lo, hi]}``
    or ``{"choice": [values]}``; anything else is refused by name."""
    if not isinstance(space, Mapping) or not space:
        raise ClfError("the search space must be a non-empty JSON object")
    for k, v in space.items():
        if k not in OPTIONS:
            raise ClfError(f"search space: unknown option {k!r} (options: {', '.join(OPTIONS)})")
        if not isinstance(v, Mapping) or len(v) != 1 or next(iter(v)) not in _KINDS:
            raise ClfError(f"search space: {k} must be one of {{{'|'.join(_KINDS)}: ...}}")
        kind, arg = next(iter(v.items()))
        if kind == "choice":
            if not isinstance(arg, list) or not arg:
                raise ClfError(f"search space: {k}.choice must be a non-empty list")
        elif not (isinstance(arg, list) and len(arg) == 2 and arg[0] < arg[1]):
            raise ClfError(f"search space: {k}.{kind} must be [lo, hi] with lo < hi")
        if k == "dims":
            dims = arg if kind == "choice" else []
            if kind != "choice" or not all(
                isinstance(d, list) and d and all(isinstance(x, int) and x > 0 for x in d)
                for d in dims
            ):
                raise ClfError("search space: dims must be a choice of lists of positive ints")


def _tune_space(space: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in space.items():
        kind, arg = next(iter(v.items()))
        out[k] = tune.choice(arg) if kind == "choice" else getattr(tune, kind)(*arg)
    return out


def apply(base: TrainConfig, params: Mapping[str, Any]) -> TrainConfig:
    """``base`` with the options of one trial."""
    cnn = base.cnn
    gb = base.gb
    top: dict[str, Any] = {}
    for k, v in params.items():
        if k == "lr":
            cnn = dataclasses.replace(cnn, learning_rate=float(v))
        elif k == "epochs":
            cnn = dataclasses.replace(cnn, epochs=int(v))
        elif k == "weight_decay":
            cnn = dataclasses.replace(cnn, weight_decay=float(v))
        elif k == "dropout":
            cnn = dataclasses.replace(cnn, dropout=float(v))
        elif k == "dims":
            gb = dataclasses.replace(gb, dims=tuple(int(d) for d in v))
        elif k == "sigma_mm":
            top["sigma_mm"] = float(v)
        else:
            raise ClfError(f"unknown sweep option {k!r}")
    return dataclasses.replace(base, cnn=cnn, gb=gb, **top)


def _plain(v: Any) -> Any:
    """numpy scalars and tuples as JSON values."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if hasattr(v, "item"):
        return v.item()
    return v


def _trial(params: dict[str, Any], prep: Any, base: TrainConfig, metric: str) -> None:
    """One Tune trial: the folds in ``cv`` order, the running means reported after each."""
    from clf_rig import cv, preprocess

    cfg = apply(base, params)
    ids = [f[0] for f in cv.folds(prep.data.test_id)]
    done: dict[str, Any] = {}
    worst = math.inf if MODES[metric] == "min" else -math.inf
    for k, t in enumerate(ids, 1):
        done[t] = cv._fold_task((prep, cfg, preprocess.cnn_input), t)
        mean = cv._result(list(done), done, cfg).mean
        score = float(mean[metric])
        tune.report(
            {
                "folds": k,
                "score": score if math.isfinite(score) else worst,
                **{f"mean_{m}": float(mean[m]) for m in MODES},
            }
        )


@dataclass
class Trial:
    params: dict[str, Any]
    folds: int
    means: dict[str, float]
    error: str | None


@dataclass
class SweepResult:
    metric: str
    mode: str
    n_folds: int
    trials: list[Trial]
    best: Trial
    best_config: TrainConfig
    seconds: float

    def save(self, folder: Path, command: str, best_options: list[str]) -> None:
        import shlex

        folder.mkdir(parents=True, exist_ok=True)
        doc = {
            "format": "clf-rig-sweep",
            "format_version": 1,
            "command": command,
            "metric": self.metric,
            "mode": self.mode,
            "folds": self.n_folds,
            "seconds": self.seconds,
            "best": {
                "params": self.best.params,
                "means": self.best.means,
                "options": best_options,
                "config": self.best_config.to_json(),
            },
            "trials": [dataclasses.asdict(t) for t in self.trials],
        }
        (folder / "sweep.json").write_text(json.dumps(_finite(doc), indent=1), encoding="utf-8")
        (folder / "best_options.txt").write_text(shlex.join(best_options) + "\n", encoding="utf-8")

    def summary(self, data: str, options: list[str]) -> str:
        import shlex

        done = sum(1 for t in self.trials if t.folds == self.n_folds)
        stopped = sum(1 for t in self.trials if t.error is None and t.folds < self.n_folds)
        failed = sum(1 for t in self.trials if t.error is not None)
        m = self.best.means
        return (
            f"{len(self.trials)} trials in {self.seconds:.0f} s: {done} ran all {self.n_folds} "
            f"folds, {stopped} stopped early by ASHA, {failed} failed\n"
            f"best {self.metric} {m[self.metric]:.4g} (ROC-AUC {m['roc_auc']:.3f}, recall "
            f"{m['recall']:.3f}, precision {m['precision']:.3f}, force MAE "
            f"{m['force_mae_n']:.4f} N, loc. MAE {m['loc_mae_mm']:.2f} mm) with\n"
            f"python -m clf_rig cv {data} {shlex.join(options)} --out DIR"
        )


def _finite(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


class _Progress(tune.Callback):
    """Advances the trials bar of the sweep as trials end."""

    def __init__(self, key: int, metric: str) -> None:
        self.key = key
        self.metric = metric

    def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        r = trial.last_result or {}
        b = _BARS.get(self.key)
        if b is not None:
            b.set_postfix_str(
                f"last: {r.get('folds', 0)} folds, {self.metric} "
                f"{r.get('mean_' + self.metric, math.nan):.4g}"
            )
            b.update(1)

    def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        b = _BARS.get(self.key)
        if b is not None:
            b.update(1)


def _dims_of(space: Mapping[str, Any], base: TrainConfig) -> tuple[int, ...]:
    dims = set(base.gb.dims)
    if "dims" in space:
        for d in space["dims"]["choice"]:
            dims.update(int(x) for x in d)
    return tuple(sorted(dims))


def run(
    data: Dataset,
    base: TrainConfig,
    space: Mapping[str, Any],
    trials: int,
    metric: str = "loc_mae_mm",
    address: str | None = None,
    local_cpus: int = 1,
    grace_folds: int | None = None,
    out: Path | None = None,
    storage: str | None = None,
) -> SweepResult:
    """Search ``trials`` configurations of ``space`` around ``base``; see the module's doc."""
    import time

    from clf_rig import cv, executor, train

    if metric not in MODES:
        raise ClfError(f"unknown metric {metric!r} (one of {', '.join(MODES)})")
    if trials < 1:
        raise ClfError(f"--trials must be >= 1, got {trials}")
    check_space(space)
    mode = MODES[metric]
    # features for every candidate D of the space, computed once for all trials
    prep = train.prepare(
        data, dataclasses.replace(base, gb=dataclasses.replace(base.gb, dims=_dims_of(space, base)))
    )
    n_folds = len(list(cv.folds(prep.data.test_id)))
    grace = grace_folds if grace_folds is not None else max(1, n_folds // 4)
    if not 1 <= grace <= n_folds:
        raise ClfError(f"--grace-folds must be in 1..{n_folds}, got {grace}")
    cpus = executor.cpus_for_threads(base.cnn.threads)
    ex = executor.RayExecutor(
        address or "local",
        cpus_per_task=cpus,
        init_kwargs=None if address else {"num_cpus": max(1, local_cpus)},
    )
    t0 = time.perf_counter()
    try:
        print(f"sweep on {ex.describe()}", file=sys.stderr)
        results = _fit(prep, base, space, trials, metric, mode, grace, n_folds, cpus, out, storage)
    finally:
        ex.close()
    seconds = time.perf_counter() - t0
    trial_list = []
    for r in results:
        m = r.metrics or {}
        trial_list.append(
            Trial(
                params={k: _plain(v) for k, v in (r.config or {}).items()},
                folds=int(m.get("folds", 0)),
                means={k: float(m.get(f"mean_{k}", math.nan)) for k in MODES},
                error=None if r.error is None else f"{type(r.error).__name__}: {r.error}",
            )
        )
    complete = [t for t in trial_list if t.error is None and t.folds == n_folds]
    if not complete:
        errors = "; ".join(t.error for t in trial_list if t.error) or "none ran all folds"
        raise ClfError(f"no trial completed all {n_folds} folds ({errors})")
    sign = 1.0 if mode == "min" else -1.0

    def key(t: Trial) -> float:
        v = t.means[metric]
        return sign * v if math.isfinite(v) else math.inf

    best = min(complete, key=key)
    return SweepResult(metric, mode, n_folds, trial_list, best, apply(base, best.params), seconds)


def _fit(
    prep: Any,
    base: TrainConfig,
    space: Mapping[str, Any],
    trials: int,
    metric: str,
    mode: str,
    grace: int,
    n_folds: int,
    cpus: int,
    out: Path | None,
    storage: str | None,
) -> Any:
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.basic_variant import BasicVariantGenerator
    from tqdm import tqdm

    bar = tqdm(total=trials, desc="trials", file=sys.stderr)
    # Tune pickles its callbacks: the callback finds the bar (which holds a stream) by key
    key = id(bar)
    _BARS[key] = bar

    path = storage or str((out or Path(".")).resolve() / "tune")
    trainable = tune.with_resources(
        tune.with_parameters(_trial, prep=prep, base=base, metric=metric), {"cpu": cpus}
    )
    tuner = tune.Tuner(
        trainable,
        param_space=_tune_space(space),
        tune_config=tune.TuneConfig(
            metric="score",
            mode=mode,
            num_samples=trials,
            reuse_actors=True,  # one worker process per CPU, not one per trial
            scheduler=ASHAScheduler(
                time_attr="folds", max_t=n_folds, grace_period=grace, reduction_factor=2
            ),
            search_alg=BasicVariantGenerator(random_state=base.gb.seed),
        ),
        run_config=tune.RunConfig(
            name="sweep",
            storage_path=path,
            verbose=0,
            callbacks=[_Progress(key, metric)],
            failure_config=tune.FailureConfig(max_failures=2),
        ),
    )
    try:
        return tuner.fit()
    finally:
        _BARS.pop(key, None)
        bar.close()
