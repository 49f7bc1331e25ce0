"""Leave-one-test-id cross-validation (paper section IV).

For each test id present, every frame of that id is held out and the cascade is trained on the
frames of all other ids (the classifier's downsample dimension is tuned by inner cross-validation
over those training ids only). The held-out frames are scored with the paper's metrics:
ROC-AUC, recall and precision on every frame, force and localisation MAE on the frames in true
contact.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import metrics, preprocess, targets
from clf_rig.dataset import id_order
from clf_rig.errors import ClfError, DatasetError
from clf_rig.executor import Executor, LocalExecutor, TaskFailed
from clf_rig.train import CnnInput, Prepared, TrainConfig, fit_cascade, predict


def folds(test_id: NDArray[np.str_]) -> Iterator[tuple[str, NDArray[np.bool_], NDArray[np.bool_]]]:
    """``(held_out_id, train_rows, test_rows)`` for each test id present, in the paper's order."""
    ids = sorted({str(t) for t in test_id}, key=id_order)
    if len(ids) < 2:
        raise DatasetError(f"leave-one-test-id CV needs >= 2 test ids, got {ids}")
    for t in ids:
        test = test_id == t
        yield t, ~test, test


@dataclass
class CvResult:
    test_ids: list[str]
    per_fold: dict[str, metrics.FoldMetrics]
    mean: dict[str, float]
    # per-frame predictions of every fold, concatenated in fold order
    test_id: NDArray[np.str_]
    contact: NDArray[np.bool_]
    probability: NDArray[np.float64]
    force_true_n: NDArray[np.float64]
    force_pred_n: NDArray[np.float64]
    loc_true_mm: NDArray[np.float64]
    loc_pred_mm: NDArray[np.float64]
    loc_refined_mm: NDArray[np.float64]
    chosen_dim: dict[str, int]
    config: dict[str, Any]

    def report_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            t: self.per_fold[t].as_dict() | {"gb_downsample_dim": self.chosen_dim[t]}
            for t in self.test_ids
        }
        out["mean"] = dict(self.mean)
        return out

    def save(self, folder: str | Path) -> None:
        p = Path(folder)
        p.mkdir(parents=True, exist_ok=True)
        (p / "report.json").write_text(
            json.dumps(_finite(self.report_json()), indent=1), encoding="utf-8"
        )
        np.savez_compressed(
            p / "cv_predictions.npz",
            test_id=self.test_id,
            contact=self.contact,
            probability=self.probability,
            force_true_n=self.force_true_n,
            force_pred_n=self.force_pred_n,
            loc_true_mm=self.loc_true_mm,
            loc_pred_mm=self.loc_pred_mm,
            loc_refined_mm=self.loc_refined_mm,
            meta=np.array(
                json.dumps(
                    {
                        "test_ids": self.test_ids,
                        "chosen_dim": self.chosen_dim,
                        "config": self.config,
                    }
                )
            ),
        )

    @classmethod
    def load(cls, folder: str | Path) -> CvResult:
        p = Path(folder)
        with np.load(p / "cv_predictions.npz", allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            cols = {k: z[k] for k in z.files if k != "meta"}
        return from_predictions(
            meta["test_ids"], cols, meta["chosen_dim"], meta["config"], meta["config"]["threshold"]
        )


def _finite(obj: Any) -> Any:
    """JSON has no NaN: undefined metrics are written as null."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def from_predictions(
    test_ids: list[str],
    cols: dict[str, NDArray],
    chosen_dim: dict[str, int],
    config: dict[str, Any],
    threshold: float,
) -> CvResult:
    per_fold = {}
    contact_rows = cols["contact"]
    for t in test_ids:
        m = cols["test_id"] == t
        c = m & contact_rows
        per_fold[t] = metrics.fold_metrics(
            cols["contact"][m],
            cols["probability"][m],
            threshold,
            cols["force_true_n"][c],
            cols["force_pred_n"][c],
            cols["loc_true_mm"][c],
            cols["loc_pred_mm"][c],
        )
    return CvResult(
        test_ids,
        per_fold,
        metrics.mean_metrics(list(per_fold.values())),
        chosen_dim=chosen_dim,
        config=config,
        **cols,
    )


def _fold(
    prep: Prepared,
    config: TrainConfig,
    cnn_input: CnnInput,
    t: str,
    train_rows: NDArray[np.bool_],
    test_rows: NDArray[np.bool_],
) -> tuple[str, int, dict[str, NDArray]]:
    """Train on ``train_rows``, predict ``test_rows``: one fold (runs in a worker process too)."""
    d = prep.data
    if np.any(d.test_id[train_rows] == t):  # pragma: no cover - guarded by construction
        raise AssertionError(f"test id {t} leaked into its own training fold")
    cascade = fit_cascade(prep, train_rows, config, cnn_input)
    pred = predict(cascade, prep, test_rows, cnn_input)
    dec = targets.decode(pred.tau, config.grid)
    cols = {
        "test_id": d.test_id[test_rows],
        "contact": d.contact[test_rows],
        "probability": pred.contact_probability,
        "force_true_n": d.force_n[test_rows],
        "force_pred_n": dec.force_n,
        "loc_true_mm": d.location_mm[test_rows],
        "loc_pred_mm": dec.location_mm,
        "loc_refined_mm": dec.refined_location_mm,
    }
    return t, cascade.classifier.dim, cols


def _fold_task(
    shared: tuple[Prepared, TrainConfig, CnnInput], t: str
) -> tuple[int, dict[str, NDArray]]:
    """One fold as an executor task: ``shared`` is sent once per worker (or object store)."""
    prep, config, cnn_input = shared
    test = prep.data.test_id == t
    _, dim, cols = _fold(prep, config, cnn_input, t, ~test, test)
    return dim, cols


class FoldsFailed(ClfError):
    """Some folds failed for good: ``failures`` names them (fold -> error) and ``partial`` is the
    cross-validation of the folds that finished (None if none did)."""

    def __init__(self, failures: dict[str, str], partial: CvResult | None) -> None:
        self.failures = dict(failures)
        self.partial = partial
        done = 0 if partial is None else len(partial.test_ids)
        detail = "; ".join(f"{t}: {e}" for t, e in failures.items())
        super().__init__(
            f"{len(failures)} of {len(failures) + done} folds failed ({detail}); "
            f"the other {done} finished"
        )


def _result(
    ids: list[str], results: dict[str, tuple[int, dict[str, NDArray]]], config: TrainConfig
) -> CvResult:
    chosen = {t: results[t][0] for t in ids}
    cols = {k: np.concatenate([results[t][1][k] for t in ids]) for k in results[ids[0]][1]}
    return from_predictions(ids, cols, chosen, config.to_json(), config.threshold)


def cross_validate(
    prep: Prepared,
    config: TrainConfig,
    cnn_input: CnnInput = preprocess.cnn_input,
    progress: Callable[[Any], Any] | None = None,
    jobs: int = 1,
    executor: Executor | None = None,
    hold_out: Sequence[str] | None = None,
) -> CvResult:
    """Leave-one-test-id cross-validation of the cascade on a prepared dataset.

    The folds run on ``executor`` (:mod:`clf_rig.executor`: local processes or a Ray cluster);
    without one, ``jobs`` local processes (1: this process). Each fold is seeded as in a serial
    run, so the result is the same wherever it runs. ``progress`` wraps the stream of finished
    folds. A fold that fails does not stop the others: :class:`FoldsFailed` names it and carries
    the result of the rest. ``hold_out`` runs only the folds of those test ids (each still
    trained on every other id): a quicker, partial measurement.
    """
    ids = [f[0] for f in folds(prep.data.test_id)]
    if hold_out:
        missing = sorted(set(hold_out) - set(ids))
        if missing:
            raise DatasetError(f"held-out test ids not in the dataset: {', '.join(missing)}")
        ids = [t for t in ids if t in set(hold_out)]
    ex = executor if executor is not None else LocalExecutor(jobs)
    try:
        results = ex.run(
            _fold_task, (prep, config, cnn_input), [(t, t) for t in ids], "fold", progress
        )
    except TaskFailed as e:
        done = [t for t in ids if t in e.results]
        raise FoldsFailed(e.failures, _result(done, e.results, config) if done else None) from None
    return _result(ids, results, config)
