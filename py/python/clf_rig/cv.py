"""Leave-one-test-id cross-validation (paper section IV).

For each test id present, every frame of that id is held out and the cascade is trained on the
frames of all other ids (the classifier's downsample dimension is tuned by inner cross-validation
over those training ids only). The held-out frames are scored with the paper's metrics:
ROC-AUC, recall and precision on every frame, force and localisation MAE on the frames in true
contact.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import metrics, preprocess, targets
from clf_rig.dataset import id_order
from clf_rig.errors import DatasetError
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


_WORKER: dict[str, Any] = {}


def _init_worker(prep: Prepared, config: TrainConfig, cnn_input: CnnInput) -> None:
    _WORKER.update(prep=prep, config=config, cnn_input=cnn_input)


def _worker_fold(t: str) -> tuple[str, int, dict[str, NDArray]]:
    prep = _WORKER["prep"]
    test = prep.data.test_id == t
    return _fold(prep, _WORKER["config"], _WORKER["cnn_input"], t, ~test, test)


def cross_validate(
    prep: Prepared,
    config: TrainConfig,
    cnn_input: CnnInput = preprocess.cnn_input,
    progress: Callable[[Any], Any] | None = None,
    jobs: int = 1,
) -> CvResult:
    """Leave-one-test-id cross-validation of the cascade on a prepared dataset.

    ``jobs > 1`` trains that many folds at once in worker processes (each seeded as in a serial
    run, so the result is the same).
    """
    fold_list = list(folds(prep.data.test_id))
    ids = [f[0] for f in fold_list]
    results: dict[str, tuple[int, dict[str, NDArray]]] = {}
    if jobs <= 1:
        it = progress(fold_list) if progress else fold_list
        for t, train_rows, test_rows in it:
            _, dim, cols = _fold(prep, config, cnn_input, t, train_rows, test_rows)
            results[t] = (dim, cols)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=mp.get_context("spawn"),
            initializer=_init_worker,
            initargs=(prep, config, cnn_input),
        ) as pool:
            futs = [pool.submit(_worker_fold, t) for t in ids]
            done = as_completed(futs)
            for f in progress(done) if progress else done:
                t, dim, cols = f.result()
                results[t] = (dim, cols)
    chosen = {t: results[t][0] for t in ids}
    cols = {k: np.concatenate([results[t][1][k] for t in ids]) for k in results[ids[0]][1]}
    return from_predictions(ids, cols, chosen, config.to_json(), config.threshold)
