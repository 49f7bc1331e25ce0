"""``cli.cv_options``: the shipped model's cross-validation settings, which ``make reproduce``
(scripts/reproduce.sh) applies to its own dataset."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from clf_rig import cli
from clf_rig.errors import ClfError

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("bundle", ["paper", "default"])
def test_the_shipped_models_command(bundle: str) -> None:
    text = (REPO / "models" / bundle / "report" / "command.txt").read_text(encoding="utf-8")
    opts = cli.cv_options(text)
    assert "--out" not in opts
    assert "--jobs" not in opts
    # the dataset is dropped; a pretraining set is an option and stays with its flag
    npz = [i for i, o in enumerate(opts) if o.endswith(".npz")]
    assert all(i > 0 and opts[i - 1] == "--pretrain" for i in npz)
    # what is left parses as the options of a cv of another dataset
    a = cli.parser().parse_args(["cv", "other.npz", "--out", "r", *opts])
    assert a.data == Path("other.npz")
    assert a.recipe == ("paper" if bundle == "paper" else "clf2")


def test_dataset_out_and_jobs_are_dropped_wherever_they_are() -> None:
    cmd = (
        "python -m clf_rig cv --epochs 30 'my data.npz' --jobs=4 --out=reports/x "
        "--dims 8 16 --jobs 3 --seed 1\n"
    )
    assert cli.cv_options(cmd) == ["--epochs", "30", "--dims", "8", "16", "--seed", "1"]
    assert cli.cv_options("python -m clf_rig cv d.npz --out r") == []
    # where the folds ran is not a setting either
    cmd = "python -m clf_rig cv d.npz --ray auto --epochs 3 --ray=ray://h:10001 --out r"
    assert cli.cv_options(cmd) == ["--epochs", "3"]


def test_config_options_give_the_same_configuration() -> None:
    cmd = (
        "python -m clf_rig cv d.npz --out r --dims 16 32 --epochs 7 --lr 0.002 --tune-stride 5 "
        "--weight-decay 1e-4 --dropout 0.2 --sigma-mm 3.1 --seed 4 --trees 50"
    )
    a = cli.parser().parse_args(shlex.split(cmd)[3:])
    cfg = cli._config(a)
    assert cfg.gb.tune_stride == 5
    assert cfg.cnn.weight_decay == 1e-4
    assert cfg.cnn.dropout == 0.2
    again = cli.parser().parse_args(["cv", "d.npz", "--out", "r", *cli.config_options(cfg)])
    assert cli._config(again) == cfg


@pytest.mark.parametrize(
    "cmd",
    [
        "",
        "python -m clf_rig train d.npz --out t",
        "python -m clf_rig cv d.npz --out r --epochs many",
        "python -m clf_rig cv d.npz --out r --no-such-option",
    ],
)
def test_refused(cmd: str) -> None:
    with pytest.raises(ClfError):
        cli.cv_options(cmd)
