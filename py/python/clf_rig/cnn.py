"""The CNN-FiLM force-distribution regressor (paper section III-B, Tables I-III) and its training.

Input strain ``[B, 1, 263]`` passes three blocks ``Conv1d -> BatchNorm1d -> ReLU -> MaxPool1d(2)
-> Dropout`` with (1->16, k7, p3, d2), (16->32, k7, p3, d2), (32->64, k3, p1, d1): lengths
263 -> 257 -> 128 -> 122 -> 61 -> 61 -> 30. A FiLM generator
``Linear(1->128) ReLU Linear(128->128)`` maps the motor position to gamma and beta (64 each),
applied per channel. The head flattens (64 x 30) and applies
``Linear(1920->128) ReLU Linear(128->64) ReLU Linear(64->R)``.

Training: MSE between the output and the Gaussian-encoded force distribution, Adam, fixed seeds,
CPU. Forces are a few hundredths of a newton, so training works on ``tau / force_scale_n`` and the
scale is folded into the last layer's weights afterwards: the trained module maps inputs straight
to ``tau`` in newtons with exactly the architecture above.

:class:`LocalNet` is the regressor of the ``clf2`` recipe (:mod:`clf_rig.recipes`): the same
inputs and output (one ONNX interface, one bundle format), built so that what it learns at one
place along the fiber applies at every other.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from clf_rig.errors import ShapeError


def conv_out_len(n: int, kernel: int, padding: int, dilation: int) -> int:
    return n + 2 * padding - dilation * (kernel - 1)


class CnnFilm(nn.Module):
    """CNN-FiLM of the paper. ``forward(strain [B,1,G], motor [B,1]) -> tau [B,R]``."""

    BLOCKS = ((1, 16, 7, 3, 2), (16, 32, 7, 3, 2), (32, 64, 3, 1, 1))

    def __init__(self, gauge_count: int = 263, regions: int = 64, dropout: float = 0.1) -> None:
        super().__init__()
        self.gauge_count = gauge_count
        self.regions = regions
        layers: list[nn.Module] = []
        n = gauge_count
        for cin, cout, k, p, d in self.BLOCKS:
            layers += [
                nn.Conv1d(cin, cout, kernel_size=k, padding=p, dilation=d),
                nn.BatchNorm1d(cout),
                nn.ReLU(),
                nn.MaxPool1d(2),
                nn.Dropout(dropout),
            ]
            n = conv_out_len(n, k, p, d) // 2
        if n < 1:
            raise ShapeError(f"gauge count {gauge_count} is too short for the convolution blocks")
        self.features = nn.Sequential(*layers)
        self.channels = self.BLOCKS[-1][1]
        self.feature_len = n
        self.film = nn.Sequential(nn.Linear(1, 128), nn.ReLU(), nn.Linear(128, 2 * self.channels))
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(self.channels * n, 128),
            nn.ReLU(),
            nn.Linear(128, 64),
            nn.ReLU(),
            nn.Linear(64, regions),
        )

    def forward(self, strain: torch.Tensor, motor: torch.Tensor) -> torch.Tensor:
        x = self.features(strain)
        gb = self.film(motor)
        gamma = gb[:, : self.channels]
        beta = gb[:, self.channels :]
        x = gamma[:, :, None] * x + beta[:, :, None]
        return self.head(x)

    @torch.no_grad()
    def scale_output(self, factor: float) -> None:
        """Multiply the output by ``factor`` by scaling the last layer's weight and bias."""
        last = self.head[-1]
        assert isinstance(last, nn.Linear)
        last.weight.mul_(factor)
        last.bias.mul_(factor)


class _Residual(nn.Module):
    """``x + ReLU(BN(conv(x)))``: a dilated convolution that keeps its input."""

    def __init__(self, channels: int, kernel: int, dilation: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(
            channels, channels, kernel, padding=dilation * (kernel - 1) // 2, dilation=dilation
        )
        self.bn = nn.BatchNorm1d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + torch.relu(self.bn(self.conv(x)))


class LocalNet(nn.Module):
    """The ``clf2`` regressor. ``forward(strain [B,1,G], motor [B,1]) -> tau [B,R]``.

    - A fixed first layer stacks the strain and its first and second differences along the
      fiber (a contact changes the strain's slope at the contact point).
    - Convolutions only, no fully connected layer over positions: every output position is the
      same function of the strain around it (translation equivariant), so a contact at a place
      no training contact was at gives the response one that was would give. Two poolings bring
      the positions to 2.6 mm (about one region); dilated residual convolutions (dilation 2, 4,
      8) then widen the view to about +-75 mm, so that a contact is found from the bend of the
      whole section before it (with bending alone the slope change at the point is tiny at low
      force, while the moment the contact takes off the proximal section is large). The motor
      position modulates the last features by FiLM.
    - Two 1x1 heads per position: a location logit and a force. They are averaged into the
      regions with fixed triangular weights; ``p = softmax(logits)`` over regions; the force is
      ``F = |sum_r p_r f_r|`` (read where the contact is); and ``tau = F p / max(p)``. So
      ``max(tau) = F`` and ``argmax(tau) = argmax(p)``: the force does not shrink when the
      location is uncertain, and the bundle's readout (max, argmax, parabola) is unchanged.
    """

    def __init__(
        self,
        gauge_count: int = 263,
        regions: int = 64,
        dropout: float = 0.1,
        length_mm: float = 170.0,
        pitch_mm: float = 0.65,
        channels: int = 24,
        dilations: tuple[int, ...] = (2, 4, 8),
    ) -> None:
        super().__init__()
        if gauge_count < 16:
            raise ShapeError(f"gauge count {gauge_count} is too short for LocalNet")
        self.gauge_count = gauge_count
        self.regions = regions
        diff = torch.zeros(3, 1, 3)
        diff[0, 0, 1] = 1.0
        diff[1, 0, 1], diff[1, 0, 2] = -1.0, 1.0  # forward difference
        diff[2, 0, 0], diff[2, 0, 1], diff[2, 0, 2] = 1.0, -2.0, 1.0
        self.register_buffer("diff", diff)
        c = channels
        self.features = nn.Sequential(
            nn.Conv1d(3, 16, 7, padding=3),
            nn.BatchNorm1d(16),
            nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Conv1d(16, 16, 5, padding=2),
            nn.BatchNorm1d(16),
            nn.ReLU(),
            nn.Conv1d(16, c, 5, padding=4, dilation=2),
            nn.BatchNorm1d(c),
            nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Dropout(dropout),
            *[_Residual(c, 5, d) for d in dilations],
        )
        self.channels = c
        self.film = nn.Sequential(nn.Linear(1, 32), nn.ReLU(), nn.Linear(32, 2 * c))
        self.head = nn.Conv1d(c, 2, 1)
        n = gauge_count // 2 // 2
        # position k of the pooled features covers gauges 4k..4k+3: centre (4k + 2) * pitch
        pos = (4.0 * np.arange(n) + 2.0) * pitch_mm
        w = length_mm / regions
        centres = (np.arange(regions) + 0.5) * w
        hat = np.clip(1.0 - np.abs(centres[:, None] - pos[None, :]) / w, 0.0, None)
        empty = hat.sum(axis=1) == 0
        if np.any(empty):  # a region beyond the fiber: take the nearest position
            near = np.argmin(np.abs(centres[empty, None] - pos[None, :]), axis=1)
            hat[np.flatnonzero(empty), near] = 1.0
        hat /= hat.sum(axis=1, keepdims=True)
        self.register_buffer("to_regions", torch.from_numpy(hat.T.astype(np.float32)))

    @torch.no_grad()
    def scale_inputs(self, strain: torch.Tensor) -> None:
        """Scale the three fixed input channels to unit RMS over ``strain`` (training inputs),
        so the differences, a hundred times smaller than the strain, weigh as much."""
        x = nn.functional.conv1d(strain, self.diff, padding=1)
        rms = torch.sqrt(torch.mean(x * x, dim=(0, 2))).clamp_min(1e-6)
        self.diff.div_(rms[:, None, None])

    def _heads(
        self, strain: torch.Tensor, motor: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.features(nn.functional.conv1d(strain, self.diff, padding=1))
        gb = self.film(motor)
        x = gb[:, : self.channels, None] * x + gb[:, self.channels :, None]
        h = torch.matmul(self.head(x), self.to_regions)  # [B, 2, R]
        p = torch.softmax(h[:, 0, :], dim=1)
        return h[:, 0, :], torch.sum(p * h[:, 1, :], dim=1)

    def forward(self, strain: torch.Tensor, motor: torch.Tensor) -> torch.Tensor:
        logits, force = self._heads(strain, motor)
        p = torch.softmax(logits, dim=1)
        return torch.abs(force)[:, None] * p / torch.amax(p, dim=1, keepdim=True)

    def logits_and_force(
        self, strain: torch.Tensor, motor: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The location logits over regions and the (signed) force (training)."""
        return self._heads(strain, motor)

    @torch.no_grad()
    def scale_output(self, factor: float) -> None:
        """Multiply the force (and so ``tau``) by ``factor``."""
        self.head.weight[1].mul_(factor)
        self.head.bias[1].mul_(factor)


@dataclass(frozen=True)
class CnnConfig:
    epochs: int = 60
    batch_size: int = 64
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    dropout: float = 0.1
    force_scale_n: float = 0.1
    seed: int = 0

    # train on every n-th frame in contact (consecutive 20 Hz frames are nearly alike: a quicker
    # fit for a study; 1 = every frame)
    frame_stride: int = 1

    # torch threads; 1 is fastest on a shared 2-core machine (2 threads ran 10x slower under
    # load); 0 leaves torch's default.
    threads: int = 1


def set_seed(seed: int) -> None:
    torch.manual_seed(seed)


class _PairMax(torch.autograd.Function):
    """``MaxPool1d(2)`` with the same values and the same gradient, for training on CPU.

    To backpropagate, torch's pooling keeps the index of each maximum, and its CPU kernel that
    does so costs about 20 times the one that does not (1.7 ms against 0.08 ms for a batch of
    64 x 16 x 257). Here the forward pass is the pooling without indices plus a mask of where the
    odd element won (strictly greater: a tie goes to the first element, as in torch's pooling),
    and the backward pass writes the gradient into the even and odd elements through the mask.
    With the stride equal to the kernel no input feeds two outputs, so the gradient is the same
    bit for bit.
    """

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        y = nn.functional.max_pool1d(x, 2)
        n = 2 * y.shape[-1]
        ctx.save_for_backward(torch.gt(x[..., 1:n:2], x[..., 0:n:2]))
        ctx.length = x.shape[-1]
        return y

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        (odd,) = ctx.saved_tensors
        n = 2 * g.shape[-1]
        gx = g.new_empty((*g.shape[:-1], ctx.length))
        g_odd = g * odd
        gx[..., 1:n:2] = g_odd
        gx[..., 0:n:2] = g - g_odd
        gx[..., n:] = 0.0  # an odd length's last element, which no output reads
        return gx


def _pair_max(x: torch.Tensor) -> torch.Tensor:
    if torch.is_grad_enabled() and x.requires_grad:
        return _PairMax.apply(x)  # type: ignore[no-any-return]
    return nn.functional.max_pool1d(x, 2)


def _is_pair_pool(m: nn.Module) -> bool:
    def one(v: object) -> object:
        return v[0] if isinstance(v, tuple) and len(v) == 1 else v

    return (
        type(m) is nn.MaxPool1d
        and one(m.kernel_size) == 2
        and one(m.stride) in (2, None)
        and one(m.padding) == 0
        and one(m.dilation) == 1
        and not m.ceil_mode
        and not m.return_indices
    )


_previous_loop = False


@contextmanager
def previous_loop() -> Iterator[None]:
    """Inside, :func:`fit` and :func:`clf_rig.recipes.fit_local` train as they did before the
    speedups of :func:`speed_up_training` and :data:`optimizer_options`: the same weights,
    slower (``py/scripts/time_training.py`` times both; the tests compare them)."""
    global _previous_loop
    before = _previous_loop
    _previous_loop = True
    try:
        yield
    finally:
        _previous_loop = before


def optimizer_options() -> dict[str, Any]:
    """Options of the training loops' Adam / AdamW: one multi-tensor step over the parameters
    (``foreach``) instead of a Python loop over them; the same update, a third of the time."""
    return {} if _previous_loop else {"foreach": True}


def _identity(x: torch.Tensor) -> torch.Tensor:
    return x


def _relu_pair_max(x: torch.Tensor) -> torch.Tensor:
    return torch.relu(_pair_max(x))


def speed_up_training(model: nn.Module) -> Callable[[], None]:
    """Make ``model``'s ``MaxPool1d(2)`` layers train through :class:`_PairMax`; returns the
    function that undoes it (call it once training is over).

    A ``ReLU`` followed by such a pool in an ``nn.Sequential`` becomes the pool followed by the
    ReLU, on half the values: ``max(relu(a), relu(b)) == relu(max(a, b))`` exactly, and the
    gradient is the same (it reaches the larger input where that is positive, nothing
    otherwise; a tie goes to the first either way). Values and gradients are unchanged, bit for
    bit; without gradients the layers pool as before. The module tree, its state dict and its
    export are unchanged.
    """
    if _previous_loop:
        return lambda: None
    uses: dict[int, int] = {}
    for _, m in model.named_modules(remove_duplicate=False):
        uses[id(m)] = uses.get(id(m), 0) + 1
    patched: dict[int, tuple[nn.Module, Callable[[torch.Tensor], torch.Tensor]]] = {}
    for seq in model.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        layers = list(seq)
        for a, b in zip(layers, layers[1:], strict=False):
            if (
                type(a) is nn.ReLU
                and not a.inplace
                and _is_pair_pool(b)
                and uses[id(a)] == uses[id(b)] == 1
            ):
                patched[id(a)] = (a, _identity)
                patched[id(b)] = (b, _relu_pair_max)
    for m in model.modules():
        if _is_pair_pool(m) and id(m) not in patched:
            patched[id(m)] = (m, _pair_max)
    for m, forward in patched.values():
        m.forward = forward  # an instance attribute: nn.Module.__call__ calls it

    def restore() -> None:
        for m, _ in patched.values():
            if "forward" in m.__dict__:
                del m.forward

    return restore


def _check(x_strain: NDArray, x_motor: NDArray, tau: NDArray | None = None) -> None:
    if x_strain.dtype != np.float32 or x_motor.dtype != np.float32:
        raise TypeError(
            f"CNN inputs must be float32 (from clf_rig.preprocess.cnn_input), got "
            f"{x_strain.dtype} and {x_motor.dtype}"
        )
    n = x_strain.shape[0]
    if x_strain.ndim != 3 or x_strain.shape[1] != 1 or x_motor.shape != (n, 1):
        raise ShapeError(
            f"CNN inputs must be strain (n, 1, G) and motor (n, 1), got {x_strain.shape} and "
            f"{x_motor.shape}"
        )
    if tau is not None and (tau.ndim != 2 or tau.shape[0] != n):
        raise ShapeError(f"tau must be ({n}, R), got {tau.shape}")


def fit(
    x_strain: NDArray[np.float32],
    x_motor: NDArray[np.float32],
    tau: NDArray[np.float64],
    config: CnnConfig,
    progress: Iterable[int] | None = None,
    init: CnnFilm | None = None,
) -> CnnFilm:
    """Train a CNN-FiLM on normalised inputs and Gaussian targets ``tau`` (N). CPU, seeded.

    ``init`` continues from a trained net (fine-tuning after pretraining) instead of a new one.
    """
    _check(x_strain, x_motor, tau)
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    set_seed(config.seed)
    if init is None:
        model = CnnFilm(x_strain.shape[2], tau.shape[1], config.dropout)
    else:
        if (init.gauge_count, init.regions) != (x_strain.shape[2], tau.shape[1]):
            raise ShapeError(
                f"the pretrained net has {init.gauge_count} gauges and {init.regions} regions, "
                f"the data {x_strain.shape[2]} and {tau.shape[1]}"
            )
        model = init
        model.scale_output(1.0 / config.force_scale_n)
    xs = torch.from_numpy(np.ascontiguousarray(x_strain))
    xm = torch.from_numpy(np.ascontiguousarray(x_motor))
    y = torch.from_numpy(np.ascontiguousarray(tau / config.force_scale_n, dtype=np.float32))
    opt = torch.optim.Adam(
        model.parameters(),
        lr=config.learning_rate,
        weight_decay=config.weight_decay,
        **optimizer_options(),
    )
    loss_fn = nn.MSELoss()
    gen = torch.Generator().manual_seed(config.seed)
    n = xs.shape[0]
    # BatchNorm needs more than one value per channel: drop a last batch of one.
    epochs = progress if progress is not None else range(config.epochs)
    model.train()
    restore = speed_up_training(model)
    for _ in epochs:
        perm = torch.randperm(n, generator=gen)
        for start in range(0, n, config.batch_size):
            idx = perm[start : start + config.batch_size]
            if idx.numel() < 2:
                continue
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(model(xs[idx], xm[idx]), y[idx])
            loss.backward()
            opt.step()
    restore()
    model.eval()
    model.scale_output(config.force_scale_n)
    return model


@torch.no_grad()
def predict(
    model: CnnFilm,
    x_strain: NDArray[np.float32],
    x_motor: NDArray[np.float32],
    batch_size: int = 1024,
) -> NDArray[np.float64]:
    """``tau`` ``[n, R]`` in N (eval mode)."""
    _check(x_strain, x_motor)
    model.eval()
    out = []
    for start in range(0, x_strain.shape[0], batch_size):
        xs = torch.from_numpy(np.ascontiguousarray(x_strain[start : start + batch_size]))
        xm = torch.from_numpy(np.ascontiguousarray(x_motor[start : start + batch_size]))
        out.append(model(xs, xm).numpy().astype(np.float64))
    if not out:
        return np.zeros((0, model.regions))
    return np.concatenate(out)
