"""``python -m clf_rig dataset|train|cv|report|export|upgrade``: the training workflow from a shell.

Each subcommand is a thin wrapper over the API functions of the same name; logs and progress go
to stderr, tables to stdout; a clf-rig error exits with status 2 and its message.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from clf_rig.dataset import PAPER_TEST_IDS
from clf_rig.errors import ClfError
from clf_rig.recipes import RECIPES


def _command(argv: Sequence[str]) -> str:
    return "python -m clf_rig " + " ".join(shlex.quote(a) for a in argv)


def _config(a: argparse.Namespace) -> Any:
    from clf_rig.cnn import CnnConfig
    from clf_rig.gb import GbConfig
    from clf_rig.train import TrainConfig

    return TrainConfig(
        gb=GbConfig(
            dims=tuple(a.dims),
            inner_folds=a.inner_folds,
            n_estimators=a.trees,
            seed=a.seed,
            tune_stride=a.tune_stride,
        ),
        cnn=CnnConfig(
            epochs=a.epochs,
            batch_size=a.batch_size,
            learning_rate=a.lr,
            weight_decay=a.weight_decay,
            dropout=a.dropout,
            seed=a.seed,
            threads=a.threads,
            frame_stride=a.cnn_stride,
        ),
        sigma_mm=a.sigma_mm,
        threshold=a.threshold,
        max_nan_fraction=a.max_nan_fraction,
        recipe=a.recipe,
        pretrain=None if a.pretrain is None else str(a.pretrain),
        pretrain_epochs=a.pretrain_epochs,
        finetune_lr_scale=a.finetune_lr_scale,
        norm_frames=a.norm_frames,
        motor_input=a.motor_input,
    )


def _train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", type=Path, help="dataset .npz (from `dataset`)")
    p.add_argument(
        "--recipe",
        choices=RECIPES,
        default="paper",
        help="regressor recipe: the paper's CNN-FiLM (Table IV) or clf2 (clf_rig.recipes)",
    )
    p.add_argument("--test-ids", nargs="+", help="use only these test ids (default: all)")
    _fit_args(p)


def _fit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--dims",
        type=int,
        nargs="+",
        default=[8, 16, 32, 64],
        help="candidate GB downsample dimensions, tuned by inner CV",
    )
    p.add_argument("--inner-folds", type=int, default=3)
    p.add_argument(
        "--tune-stride",
        type=int,
        default=3,
        help="inner CV scores every n-th training frame (final fit: all frames)",
    )
    p.add_argument("--trees", type=int, default=100, help="boosting stages")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument(
        "--cnn-stride",
        type=int,
        default=1,
        help="train the regressor on every n-th frame in contact (quicker; 1: every frame)",
    )
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=0.0, help="Adam weight decay (CNN)")
    p.add_argument("--dropout", type=float, default=0.1, help="dropout of the CNN blocks")
    p.add_argument("--sigma-mm", type=float, default=2.65)
    p.add_argument("--threshold", type=float, default=0.5)
    p.add_argument("--max-nan-fraction", type=float, default=0.2)
    p.add_argument("--threads", type=int, default=1, help="torch threads (0: torch default)")
    p.add_argument("--jobs", type=int, default=1, help="cv folds trained at once (processes)")
    p.add_argument(
        "--pretrain",
        type=Path,
        default=None,
        metavar="SIM.npz",
        help="pretrain the regressor on this dataset (e.g. `dataset --simulate --dense-sites 5`), "
        "then fine-tune it on the training rows; pretrained once and cached",
    )
    p.add_argument(
        "--pretrain-epochs", type=int, default=0, help="epochs of pretraining (0: --epochs)"
    )
    p.add_argument(
        "--norm-frames",
        choices=("all", "contact"),
        default="all",
        help="paper recipe: fit the per-gauge normalisation on all training frames (Table IV) "
        "or on the frames in contact the CNN trains on",
    )
    p.add_argument(
        "--no-motor-input",
        dest="motor_input",
        action="store_false",
        help="the regressor sees a constant motor input (the motor position cannot "
        "identify a test id)",
    )
    p.add_argument(
        "--finetune-lr-scale",
        type=float,
        default=0.3,
        help="with --pretrain: the fine-tuning learning rate is the recipe's times this",
    )


def _ray_arg(
    p: argparse.ArgumentParser, what: str, without: str = "local processes (--jobs)"
) -> None:
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help=f"run the {what} as tasks on a Ray cluster: `auto` (the cluster this machine "
        "belongs to), `ray://HOST:10001`, `HOST:PORT`, or `local` (start Ray here); needs "
        f"pip install './py[ray]'. Without it: {without}",
    )


def config_options(cfg: Any) -> list[str]:
    """The ``cv``/``train`` options that give the training configuration ``cfg`` (a
    :class:`clf_rig.train.TrainConfig` whose fields the command line can set)."""
    from dataclasses import fields

    from clf_rig.cnn import CnnConfig
    from clf_rig.gb import GbConfig
    from clf_rig.recipes import Clf2Config
    from clf_rig.train import TrainConfig

    fixed = [
        ("gb", cfg.gb, GbConfig(), ("learning_rate", "max_depth", "subsample")),
        ("cnn", cfg.cnn, CnnConfig(), ("force_scale_n",)),
        ("", cfg, TrainConfig(), ("regions", "length_mm")),
        ("clf2", cfg.clf2, Clf2Config(), tuple(f.name for f in fields(Clf2Config))),
    ]
    for prefix, got, default, keys in fixed:
        for k in keys:
            if getattr(got, k) != getattr(default, k):
                name = f"{prefix}.{k}" if prefix else k
                raise ClfError(f"{name} = {getattr(got, k)} has no command-line option")
    if cfg.gb.seed != cfg.cnn.seed:
        raise ClfError(f"one --seed sets both models: gb {cfg.gb.seed}, cnn {cfg.cnn.seed}")
    opts = [
        "--seed",
        str(cfg.gb.seed),
        "--dims",
        *(str(d) for d in cfg.gb.dims),
        "--inner-folds",
        str(cfg.gb.inner_folds),
        "--tune-stride",
        str(cfg.gb.tune_stride),
        "--trees",
        str(cfg.gb.n_estimators),
        "--epochs",
        str(cfg.cnn.epochs),
        "--batch-size",
        str(cfg.cnn.batch_size),
        "--lr",
        repr(float(cfg.cnn.learning_rate)),
        "--weight-decay",
        repr(float(cfg.cnn.weight_decay)),
        "--dropout",
        repr(float(cfg.cnn.dropout)),
        "--sigma-mm",
        repr(float(cfg.sigma_mm)),
        "--threshold",
        repr(float(cfg.threshold)),
        "--max-nan-fraction",
        repr(float(cfg.max_nan_fraction)),
        "--threads",
        str(cfg.cnn.threads),
        "--recipe",
        cfg.recipe,
        "--cnn-stride",
        str(cfg.cnn.frame_stride),
    ]
    opts += ["--norm-frames", cfg.norm_frames]
    if not cfg.motor_input:
        opts.append("--no-motor-input")
    if cfg.pretrain is not None:
        opts += [
            "--pretrain",
            cfg.pretrain,
            "--pretrain-epochs",
            str(cfg.pretrain_epochs),
            "--finetune-lr-scale",
            repr(float(cfg.finetune_lr_scale)),
        ]
    return opts


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m clf_rig", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("dataset", help="build a dataset .npz from recordings or the virtual rig")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--recordings", nargs="+", type=Path, help="MCAP recordings")
    src.add_argument("--simulate", action="store_true", help="virtual rig batch mode")
    p.add_argument("--test-ids", nargs="+", default=list(PAPER_TEST_IDS))
    p.add_argument("--repetitions", type=int, default=3)
    p.add_argument(
        "--seed",
        type=int,
        nargs="+",
        default=[0],
        help="the virtual rig's seed (its robot: registration, tare, jig set-ups); with "
        "several (--simulate), one robot per seed (and per family), runs kept apart",
    )
    p.add_argument("--rate-hz", type=float, default=20.0)
    p.add_argument(
        "--sim-params",
        type=Path,
        default=None,
        help="JSON file of virtual-rig parameters (rig_sim::RigParams)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="GROUP.FIELD=VALUE",
        help="with --simulate: override one virtual-rig parameter (repeatable; value as JSON), "
        "e.g. --set fiber.imprint_ue_per_n=0",
    )
    p.add_argument(
        "--families",
        nargs="+",
        default=None,
        metavar="FAMILY",
        help="with --simulate: one data set of several virtual robots, each a family of "
        "clf_rig.study.FAMILIES (e.g. calibrated bending-only local-double; --set applies to "
        "each), runs kept apart: a pretraining set that does not lean on one robot's physics",
    )
    p.add_argument(
        "--labels",
        choices=("truth", "mocap"),
        default="truth",
        help="contact locations of --recordings: the virtual rig's /sim/truth, or the "
        "motion-capture markers (/mocap/markers) as the mocap crate labels them",
    )
    p.add_argument(
        "--mocap-config",
        type=Path,
        default=None,
        help="with --labels mocap: JSON file of a mocap::LabelConfig (rig geometry, tolerances, "
        "fit; default: the virtual rig's)",
    )
    p.add_argument(
        "--probe-calibration",
        type=Path,
        default=None,
        help="with --labels mocap: JSON file of a mocap::ProbeCalibration (mount_layout_mm, "
        "probe_centre_mm; default: the virtual rig's)",
    )
    p.add_argument(
        "--dense-sites",
        type=float,
        default=None,
        metavar="STEP_MM",
        help="with --simulate: contacts at sites every STEP_MM along the robot (10 to 160 mm, "
        "both sides, in groups of 8 jig locations) instead of the 8 jig sites: a pretraining "
        "set for cv/train --pretrain (--test-ids does not apply)",
    )
    _ray_arg(p, "virtual-rig runs (one task per test id)")
    p.add_argument("--jobs", type=int, default=1, help="--simulate: test ids run at once")
    p.add_argument("--out", type=Path, required=True)

    p = sub.add_parser("train", help="train the cascade on every frame of a dataset")
    _train_args(p)
    p.add_argument("--out", type=Path, required=True, help="folder for the trained cascade")

    p = sub.add_parser("cv", help="leave-one-test-id cross-validation with report and figures")
    _train_args(p)
    _ray_arg(p, "folds")
    p.add_argument(
        "--hold-out",
        nargs="+",
        default=None,
        help="run only the folds of these test ids (each trained on all other ids)",
    )
    p.add_argument("--out", type=Path, required=True, help="report folder")

    p = sub.add_parser(
        "study",
        help="generalisation study: CV and cross-robot scores of each recipe on several virtual "
        "robots (clf_rig.study)",
    )
    p.add_argument(
        "--datasets",
        nargs="+",
        default=None,
        metavar="FAMILY:SEED",
        help="virtual robots: a family of clf_rig.study.FAMILIES and a rig seed (default: "
        "the calibrated rig with seeds 1, 2, 3 and every other family with seed 1)",
    )
    p.add_argument("--recipes", nargs="+", choices=RECIPES, default=list(RECIPES))
    p.add_argument("--test-ids", nargs="+", default=list(PAPER_TEST_IDS), help="test ids simulated")
    p.add_argument(
        "--hold-out",
        nargs="+",
        default=None,
        help="CV folds run (default: every test id); fewer folds, a quicker partial study",
    )
    p.add_argument("--repetitions", type=int, default=3)
    p.add_argument("--rate-hz", type=float, default=20.0)
    p.add_argument(
        "--cross-train",
        nargs="*",
        default=None,
        help="data sets (by name, e.g. calibrated-s1) trained on for the cross-robot scores, "
        "each scored on every other data set (default: the first; none: no cross scores)",
    )
    p.add_argument(
        "--data-dir",
        type=Path,
        default=Path("data/study"),
        help="where the simulated data sets are written (and reused when present); finished "
        "folds and cross pairs are kept under DIR/tasks, so a study stopped part-way resumes",
    )
    p.add_argument(
        "--pretrain-sim",
        nargs="+",
        default=None,
        metavar="FAMILY:SEED",
        help="also score each recipe pretrained on these virtual robots' dense sites (one "
        "robot, or several pooled) and fine-tuned on each data set's training ids (rows "
        "`<recipe>+pretrain`)",
    )
    p.add_argument(
        "--pretrain-step-mm", type=float, default=5.0, help="site spacing of --pretrain-sim"
    )
    p.add_argument(
        "--pretrain-recipes",
        nargs="+",
        choices=RECIPES,
        default=None,
        help="the recipes scored with --pretrain-sim too (default: every one of --recipes)",
    )
    p.add_argument(
        "--variant",
        dest="variants",
        action="append",
        default=[],
        metavar="LABEL=RECIPE[:FIELD=VALUE,...]",
        help="one more row per data set: a recipe with training options changed (fields of "
        "TrainConfig, dotted for its parts, values as JSON), e.g. "
        'paper-contact-norm=paper:norm_frames="contact" or clf2-flip=clf2:clf2.flip=true '
        "(repeatable)",
    )
    p.add_argument(
        "--pretrain-repetitions", type=int, default=1, help="repetitions per site of --pretrain-sim"
    )
    _fit_args(p)
    _ray_arg(p, "study's tasks (data sets, folds, cross pairs)")
    p.add_argument("--out", type=Path, required=True, help="report folder")

    p = sub.add_parser(
        "sweep",
        help="hyper-parameter search scored by leave-one-test-id CV (Ray Tune, ASHA); writes "
        "the best options",
    )
    _train_args(p)
    _ray_arg(p, "trials", "Ray started here with --jobs CPUs")
    p.add_argument("--trials", type=int, default=20, help="configurations tried")
    p.add_argument(
        "--metric",
        default="loc_mae_mm",
        choices=("roc_auc", "recall", "precision", "force_mae_n", "loc_mae_mm"),
        help="the mean over folds that ranks trials (MAE: lower is better, else higher)",
    )
    p.add_argument(
        "--space",
        type=Path,
        default=None,
        help='JSON search space (option -> {"loguniform"|"uniform"|"randint": [lo, hi]} '
        'or {"choice": [...]}); default: clf_rig.sweep.DEFAULT_SPACE',
    )
    p.add_argument(
        "--grace-folds",
        type=int,
        default=None,
        help="ASHA: folds every trial runs before it can be stopped (default: a quarter)",
    )
    p.add_argument(
        "--storage",
        default=None,
        help="Ray Tune storage (a path shared by the nodes or a URI; default OUT/tune)",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for sweep.json, best options")

    p = sub.add_parser("report", help="rewrite table and figures of a cv folder; print table")
    p.add_argument("folder", type=Path)

    p = sub.add_parser("export", help="write a model bundle from a trained cascade")
    p.add_argument("trained", type=Path, help="folder written by `train`")
    p.add_argument("data", type=Path, help="dataset the golden cases are drawn from")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--name", default=None)
    p.add_argument("--report", type=Path, default=None, help="cv folder to include")
    p.add_argument("--golden", type=int, default=8, help="number of golden cases")
    p.add_argument(
        "--command",
        default=None,
        help="the command line to record in the bundle (default: this export)",
    )

    p = sub.add_parser(
        "upgrade", help="upgrade a version-1 model bundle to version 2 (every file hashed)"
    )
    p.add_argument("folder", type=Path, help="the bundle folder (rewritten in place)")
    return ap


def cv_options(command: str) -> list[str]:
    """The options of a recorded ``python -m clf_rig cv DATA --out DIR ...`` command line (as in
    a report's ``command.txt``) without its dataset, ``--out``, ``--jobs`` and ``--ray``: the
    settings to cross-validate another dataset the same way (``make reproduce`` uses the shipped
    model's)."""
    lines = command.strip().splitlines()
    words = shlex.split(lines[0]) if lines else []
    if words[:4] != ["python", "-m", "clf_rig", "cv"]:
        raise ClfError(f"not a `python -m clf_rig cv` command line: {command.strip()[:80]!r}")
    args = words[4:]
    try:
        data = str(parser().parse_args(["cv", *args]).data)
    except SystemExit:  # argparse has printed why
        raise ClfError(f"the cv options do not parse: {shlex.join(args)}") from None
    keep: list[str] = []
    skip = False
    for w in args:
        if skip:
            skip = False
        elif w in ("--out", "--jobs", "--ray"):
            skip = True
        elif not (w.startswith(("--out=", "--jobs=", "--ray=")) or w == data):
            keep.append(w)
    return keep


def _bar(desc: str, total: int) -> Any:
    from tqdm import tqdm

    return lambda it: tqdm(it, desc=desc, total=total, file=sys.stderr)


def _executor(ray: str | None, jobs: int, threads: int) -> Any:
    from clf_rig import executor

    ex = executor.make(ray, jobs, threads)
    print(f"running on {ex.describe()}", file=sys.stderr)
    return ex


def _write_partial(e: Any, out: Path, command: str) -> None:
    """A cv whose folds partly failed: the results of the folds that finished
    (``report.json``, ``cv_predictions.npz``, ``table.md``; `report DIR` draws the figures) and
    the failures, so that nothing computed is lost."""
    import json

    from clf_rig import report

    out.mkdir(parents=True, exist_ok=True)
    (out / "failed_folds.json").write_text(json.dumps(e.failures, indent=1), encoding="utf-8")
    (out / "command.txt").write_text(command + "\n", encoding="utf-8")
    if e.partial is not None:
        e.partial.save(out)
        (out / "table.md").write_text(report.table_markdown(e.partial), encoding="utf-8")
    print(
        f"the {0 if e.partial is None else len(e.partial.test_ids)} folds that finished are "
        f"in {out}; failures in {out / 'failed_folds.json'}",
        file=sys.stderr,
    )


def _json_file(path: Path | None) -> Any:
    import json

    from clf_rig.errors import DatasetError

    if path is None:
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: not a readable JSON file ({e})") from None


def _load(a: argparse.Namespace) -> Any:
    import numpy as np

    from clf_rig.dataset import Dataset

    d = Dataset.load(a.data)
    if a.test_ids:
        d = d.subset(np.isin(d.test_id, a.test_ids))
    return d


def _study(a: argparse.Namespace, argv: list[str]) -> int:
    from clf_rig import study

    names = a.datasets or list(study.DEFAULT_DATASETS)
    specs = [study.DatasetSpec.parse(n) for n in names]
    if a.pretrain is not None:
        raise ClfError("study: pretrain on a virtual robot with --pretrain-sim FAMILY:SEED")
    base = _config(argparse.Namespace(**{**vars(a), "recipe": "paper"}))
    pre = None
    if a.pretrain_sim is not None:
        pre = study.PretrainSpec(
            tuple(study.DatasetSpec.parse(x) for x in a.pretrain_sim),
            a.pretrain_step_mm,
            a.pretrain_repetitions,
        )
    configs = study.recipe_configs(base, a.recipes)
    for v in a.variants:
        label, cfg = study.parse_variant(v, base)
        if label in configs:
            raise ClfError(f"study: the row label {label!r} is used twice")
        configs[label] = cfg
    with _executor(a.ray, a.jobs, base.cnn.threads) as ex:
        res = study.run_study(
            specs,
            configs,
            a.data_dir,
            test_ids=a.test_ids,
            hold_out=a.hold_out,
            repetitions=a.repetitions,
            rate_hz=a.rate_hz,
            cross_train=a.cross_train,
            pretrain=pre,
            pretrain_recipes=a.pretrain_recipes,
            task_cache=a.data_dir / "tasks",
            mapper=lambda fn, items: ex.map(fn, items, "study task"),
            log=lambda s: print(s, file=sys.stderr),
        )
    study.write(res, a.out, _command(argv))
    print(study.table_markdown(res))
    print(f"study: {res.timings_s['total_s'] / 60:.1f} min wall -> {a.out}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    a = parser().parse_args(argv)
    try:
        return _run(a, argv)
    except ClfError as e:
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2


def _simulate(a: argparse.Namespace, seed: int, params: str | None) -> Any:
    """One virtual robot's data set for `dataset --simulate` (jig sites or dense sites), in
    this process or on the executor of --ray / --jobs."""
    from clf_rig import sources

    def run(**on: Any) -> Any:
        if a.dense_sites is not None:
            return sources.simulate_dense(
                a.dense_sites, a.repetitions, seed, a.rate_hz, params, **on
            )
        return sources.simulate(a.test_ids, a.repetitions, seed, a.rate_hz, params, **on)

    if a.ray is None and a.jobs == 1:
        return run()
    with _executor(a.ray, a.jobs, 1) as ex:
        progress = (
            {} if a.dense_sites is not None else {"progress": _bar("test ids", len(a.test_ids))}
        )
        return run(executor=ex, **progress)


def _run(a: argparse.Namespace, argv: list[str]) -> int:
    from tqdm import tqdm

    if a.cmd == "dataset":
        from clf_rig import sources

        if a.simulate and (a.labels != "truth" or a.mocap_config or a.probe_calibration):
            raise ClfError("--labels, --mocap-config and --probe-calibration need --recordings")
        if not a.simulate and (a.ray is not None or a.jobs != 1):
            raise ClfError("--ray and --jobs apply to --simulate")
        if a.overrides and not a.simulate:
            raise ClfError("--set overrides virtual-rig parameters: it needs --simulate")
        if a.dense_sites is not None and not a.simulate:
            raise ClfError("--dense-sites needs --simulate")
        if a.families and not a.simulate:
            raise ClfError("--families needs --simulate")
        if a.simulate:
            from clf_rig.dataset import Dataset
            from clf_rig.study import FAMILIES

            unknown = sorted(set(a.families or ()) - set(FAMILIES))
            if unknown:
                raise ClfError(
                    f"unknown virtual-rig families {', '.join(unknown)} (known: "
                    f"{', '.join(FAMILIES)})"
                )
            base = a.sim_params.read_text(encoding="utf-8") if a.sim_params else None
            user = dict(map(sources.parse_override, a.overrides))
            if len(set(a.seed)) != len(a.seed):
                raise ClfError(f"--seed names a virtual robot twice: {a.seed}")
            parts = []
            # seed by seed, each seed's families in order (the order of the study's
            # --pretrain-sim FAMILY:SEED list), so that both build the same pool
            for seed in a.seed:
                for fam in a.families or [None]:
                    overrides = {**(FAMILIES[fam] if fam else {}), **user}
                    part = _simulate(a, seed, sources.rig_params(overrides, base))
                    if fam:
                        part.meta["study_family"] = fam
                        part.meta["study_overrides"] = overrides
                    parts.append(part)
            d = parts[0] if len(parts) == 1 else Dataset.concat_runs(parts)
            if a.families and len(a.families) > 1:
                d.meta["families"] = list(a.families)
            if len(a.seed) > 1:
                d.meta["seeds"] = list(a.seed)
        else:
            d = sources.from_recordings(
                a.recordings,
                a.rate_hz,
                labels=a.labels,
                mocap_config=_json_file(a.mocap_config),
                calibration=_json_file(a.probe_calibration),
            )
        d.meta["command"] = _command(argv)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        d.save(a.out)
        print(
            f"{len(d)} frames, {int(d.contact.sum())} in contact, test ids "
            f"{' '.join(d.test_ids)} -> {a.out}",
            file=sys.stderr,
        )
        return 0

    if a.cmd == "sweep":
        from clf_rig import executor

        executor._import_ray()  # a clear error without the ray extra
        from clf_rig import sweep

        cfg = _config(a)
        d = _load(a)
        space = sweep.load_space(a.space) if a.space else sweep.DEFAULT_SPACE
        res = sweep.run(
            d,
            cfg,
            space,
            trials=a.trials,
            metric=a.metric,
            address=a.ray,
            local_cpus=a.jobs,
            grace_folds=a.grace_folds,
            out=a.out,
            storage=a.storage,
        )
        opts = config_options(res.best_config)
        if a.test_ids:
            opts += ["--test-ids", *a.test_ids]
        res.save(a.out, _command(argv), opts)
        print(res.summary(shlex.quote(str(a.data)), opts))
        return 0

    if a.cmd in ("train", "cv"):
        from clf_rig import train

        cfg = _config(a)
        d = _load(a)
        prep = train.prepare(d, cfg)
        if prep.dropped:
            print(
                f"{prep.dropped} frames dropped (more than {cfg.max_nan_fraction:.0%} NaN gauges)",
                file=sys.stderr,
            )
        if cfg.pretrain is not None:  # once, before any fold (cached for every fold)
            import time

            t0 = time.perf_counter()
            train.pretrained(cfg, prep.filled.shape[1])
            print(
                f"regressor pretrained on {cfg.pretrain} ({time.perf_counter() - t0:.0f} s)",
                file=sys.stderr,
            )
        if a.cmd == "train":
            import numpy as np

            casc = train.fit_cascade(
                prep,
                np.ones(len(prep.data), bool),
                cfg,
                progress=lambda n: tqdm(range(n), desc="CNN-FiLM epochs", file=sys.stderr),
            )
            casc.save(a.out)
            (a.out / "command.txt").write_text(_command(argv) + "\n", encoding="utf-8")
            print(
                f"trained on {casc.n_train_frames} frames (D = {casc.classifier.dim}) -> {a.out}",
                file=sys.stderr,
            )
            return 0
        from clf_rig import cv, report

        with _executor(a.ray, a.jobs, cfg.cnn.threads) as ex:
            try:
                res = cv.cross_validate(
                    prep,
                    cfg,
                    executor=ex,
                    progress=_bar("folds", len(a.hold_out or prep.data.test_ids)),
                    hold_out=a.hold_out,
                )
            except cv.FoldsFailed as e:
                _write_partial(e, a.out, _command(argv))
                raise
        report.write(res, a.out)
        (a.out / "command.txt").write_text(_command(argv) + "\n", encoding="utf-8")
        print(report.table_markdown(res))
        return 0

    if a.cmd == "study":
        return _study(a, argv)

    if a.cmd == "report":
        from clf_rig import cv, report

        res = cv.CvResult.load(a.folder)
        report.write(res, a.folder)
        print(report.table_markdown(res))
        return 0

    if a.cmd == "export":
        import json

        from clf_rig import export
        from clf_rig.dataset import Dataset
        from clf_rig.train import Cascade

        casc = Cascade.load(a.trained)
        d = Dataset.load(a.data)
        cmd = a.command
        if cmd is None:
            cf = a.trained / "command.txt"
            cmd = cf.read_text(encoding="utf-8").strip() + "\n" if cf.exists() else ""
            cmd += _command(argv)
        cv_mean = None
        if a.report is not None:
            cv_mean = json.loads((a.report / "report.json").read_text(encoding="utf-8"))["mean"]
        path = export.export_bundle(
            casc,
            d,
            a.out,
            a.name or a.out.name,
            cmd,
            cv_mean=cv_mean,
            report_dir=a.report,
            golden_count=a.golden,
        )
        print(f"bundle -> {path.parent}", file=sys.stderr)
        return 0

    if a.cmd == "upgrade":
        from clf_rig import export

        path = export.upgrade_bundle(a.folder)
        print(f"bundle upgraded -> {path.parent}", file=sys.stderr)
        return 0
    raise AssertionError(a.cmd)  # pragma: no cover - argparse restricts cmd
