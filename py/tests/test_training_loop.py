"""The regressors' training loops: the same seed gives the same weights, and the loop's speedups
(cnn.speed_up_training, cnn.optimizer_options) give the weights the previous loop gave, bit for
bit. Tiny synthetic data made here (a Gaussian bump at a random place scaled by the force)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from clf_rig import cnn, recipes, targets
from clf_rig.preprocess import NormStats

GAUGES = 263


def _toy(n: int = 80, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    loc = rng.uniform(20, 150, n)
    force = rng.uniform(0.01, 0.1, n)
    s = np.arange(GAUGES) * 0.65
    xs = force[:, None] * 30 * np.exp(-((s - loc[:, None]) ** 2) / 100)
    xs = (xs + rng.normal(0, 0.05, xs.shape)).astype(np.float32)[:, None, :]
    xm = rng.normal(size=(n, 1)).astype(np.float32)
    return xs, xm, force, loc


def _state(m: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in m.state_dict().items()}


def _assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("shape", [(4, 3, 10), (2, 5, 9), (3, 1, 2)])
def test_pair_max_pools_and_backpropagates_as_max_pool(shape: tuple[int, ...]) -> None:
    torch.manual_seed(0)
    x = torch.relu(torch.randn(*shape))  # zeros after the ReLU: ties
    x[..., 1] = x[..., 0]  # a tie of equal positive values too
    a = x.clone().requires_grad_()
    b = x.clone().requires_grad_()
    ya = nn.functional.max_pool1d(a, 2)
    yb = cnn._PairMax.apply(b)
    g = torch.randn_like(ya)
    ya.backward(g)
    yb.backward(g)
    assert torch.equal(ya, yb)
    assert torch.equal(a.grad, b.grad)


def test_speed_up_training_swaps_only_pair_pools_and_restores_them() -> None:
    relu = nn.ReLU()
    net = nn.Sequential(
        nn.MaxPool1d(2),
        nn.MaxPool1d(3),
        nn.MaxPool1d(2, ceil_mode=True),
        nn.ReLU(),
        nn.MaxPool1d(2),  # this ReLU and pool swap places
        relu,
        nn.MaxPool1d(2),
        relu,  # a shared ReLU stays where it is
    )
    x = torch.randn(2, 3, 96, requires_grad=True)
    before = net(x)
    g = torch.randn_like(before)
    before.backward(g)
    grad, x.grad = x.grad.clone(), None
    restore = cnn.speed_up_training(net)
    assert [("forward" in m.__dict__) for m in net] == [
        True,
        False,
        False,
        True,
        True,
        False,
        True,
        False,
    ]
    after = net(x)
    after.backward(g)
    assert torch.equal(before, after)
    assert torch.equal(grad, x.grad)
    with torch.no_grad():  # without gradients it pools as before
        y = torch.randn(2, 3, 12)
        assert torch.equal(net[0](y), nn.functional.max_pool1d(y, 2))
    restore()
    assert not any("forward" in m.__dict__ for m in net)
    with cnn.previous_loop():
        cnn.speed_up_training(net)
        assert not any("forward" in m.__dict__ for m in net)
        assert cnn.optimizer_options() == {}
    assert cnn.optimizer_options() == {"foreach": True}


def _fit_paper() -> dict[str, torch.Tensor]:
    xs, xm, force, loc = _toy()
    tau = targets.encode(force, loc, targets.RegionGrid(), 2.65)
    # 80 frames in batches of 16 and a last batch of 1 (dropped) from 81
    xs, xm = np.concatenate([xs, xs[:1]]), np.concatenate([xm, xm[:1]])
    tau = np.concatenate([tau, tau[:1]])
    net = cnn.fit(xs, xm, tau, cnn.CnnConfig(epochs=2, batch_size=16, seed=3))
    assert not any("forward" in m.__dict__ for m in net.modules())
    return _state(net)


def _fit_clf2() -> dict[str, torch.Tensor]:
    xs, xm, force, loc = _toy(seed=1)
    stats = NormStats(np.zeros(GAUGES), np.full(GAUGES, 1.0), 0.0, 1.0)
    net = recipes.fit_local(
        xs,
        xm,
        force,
        loc,
        stats,
        cnn.CnnConfig(epochs=2, batch_size=16, seed=3),
        recipes.Clf2Config(),
        64,
        170.0,
        0.65,
    )
    return _state(net)


@pytest.mark.parametrize("fit", [_fit_paper, _fit_clf2], ids=["paper", "clf2"])
def test_same_seed_same_weights_and_the_previous_loop_agrees(fit) -> None:
    torch.set_num_threads(1)
    first = fit()
    _assert_same(first, fit())
    with cnn.previous_loop():
        previous = fit()
    _assert_same(first, previous)
