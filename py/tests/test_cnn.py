"""CNN-FiLM: the architecture of SEAMS/Tables I-III, training smoke, ONNX export vs PyTorch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from clf_rig import cnn, export, targets
from clf_rig.errors import ShapeError


def test_layer_lengths_and_sizes() -> None:
    m = cnn.CnnFilm()
    assert m.feature_len == 30
    convs = [x for x in m.features if isinstance(x, torch.nn.Conv1d)]
    assert [
        (c.in_channels, c.out_channels, c.kernel_size[0], c.padding[0], c.dilation[0])
        for c in convs
    ] == [(1, 16, 7, 3, 2), (16, 32, 7, 3, 2), (32, 64, 3, 1, 1)]
    lengths = []
    x = torch.zeros(2, 1, 263)
    for layer in m.features:
        x = layer(x)
        if isinstance(layer, (torch.nn.Conv1d, torch.nn.MaxPool1d)):
            lengths.append(x.shape[-1])
    assert lengths == [257, 128, 122, 61, 61, 30]
    lin = [x for x in m.head if isinstance(x, torch.nn.Linear)]
    assert [(f.in_features, f.out_features) for f in lin] == [(1920, 128), (128, 64), (64, 64)]
    film = [x for x in m.film if isinstance(x, torch.nn.Linear)]
    assert [(f.in_features, f.out_features) for f in film] == [(1, 128), (128, 128)]
    assert m(torch.zeros(3, 1, 263), torch.zeros(3, 1)).shape == (3, 64)


def test_film_modulates_with_motor() -> None:
    torch.manual_seed(0)
    m = cnn.CnnFilm().eval()
    x = torch.randn(1, 1, 263)
    assert not torch.allclose(m(x, torch.zeros(1, 1)), m(x, torch.ones(1, 1)))


def _toy(n: int = 96, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    grid = targets.RegionGrid()
    loc = rng.uniform(20, 150, n)
    force = rng.uniform(0.01, 0.1, n)
    s = np.arange(263) * 0.65
    xs = (force[:, None] * 30 * np.exp(-((s - loc[:, None]) ** 2) / 100)).astype(np.float32)
    xs = (xs + rng.normal(0, 0.05, xs.shape)).astype(np.float32)[:, None, :]
    xm = rng.normal(size=(n, 1)).astype(np.float32)
    return xs, xm, targets.encode(force, loc, grid, 2.65)


def test_training_reduces_the_loss_and_is_seeded() -> None:
    xs, xm, tau = _toy()
    cfg = cnn.CnnConfig(epochs=8, batch_size=16, seed=1)
    torch.manual_seed(123)
    before = cnn.CnnFilm()
    before.eval()
    base = np.mean((cnn.predict(before, xs, xm) - tau) ** 2)
    m1 = cnn.fit(xs, xm, tau, cfg)
    m2 = cnn.fit(xs, xm, tau, cfg)
    p1 = cnn.predict(m1, xs, xm)
    np.testing.assert_array_equal(p1, cnn.predict(m2, xs, xm))
    mse = np.mean((p1 - tau) ** 2)
    assert mse < 0.5 * base
    assert mse < np.mean(tau**2)  # better than predicting zero


def test_scale_folding_is_exact_in_function() -> None:
    torch.manual_seed(0)
    m = cnn.CnnFilm().eval()
    x, mm = torch.randn(2, 1, 263), torch.randn(2, 1)
    ref = m(x, mm) * 0.1
    m.scale_output(0.1)
    torch.testing.assert_close(m(x, mm), ref, rtol=1e-5, atol=1e-7)


def test_input_checks() -> None:
    m = cnn.CnnFilm()
    with pytest.raises(TypeError, match="float32"):
        cnn.predict(m, np.zeros((1, 1, 263)), np.zeros((1, 1), np.float32))
    with pytest.raises(ShapeError):
        cnn.predict(m, np.zeros((1, 263), np.float32), np.zeros((1, 1), np.float32))
    with pytest.raises(ShapeError):
        cnn.CnnFilm(gauge_count=20)


def test_onnx_matches_pytorch(tmp_path) -> None:
    xs, xm, tau = _toy(32)
    m = cnn.fit(xs, xm, tau, cnn.CnnConfig(epochs=1, batch_size=16))
    p = tmp_path / "cnn_film.onnx"
    export.export_onnx(m, 263, p)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cnn_film.onnx"]  # no external data
    import onnx

    g = onnx.load(str(p))
    dims = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in list(g.graph.input) + list(g.graph.output)
    }
    assert dims == {"strain": [1, 1, 263], "motor": [1, 1], "tau": [1, 64]}
    assert len(g.graph.value_info) == 0
    assert export.onnx_max_abs_diff(m, p, xs[:8], xm[:8]) <= 1e-5
