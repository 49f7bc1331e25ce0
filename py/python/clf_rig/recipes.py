"""Training recipes of the force-distribution regressor: ``paper`` and ``clf2``.

``paper`` is the paper's method as :mod:`clf_rig.cnn` implements it (per-gauge z-scored strain,
the CNN-FiLM of Tables I-III, MSE on Gaussian targets): ``--recipe paper`` reproduces Table IV.

``clf2`` is built to hold on a robot it was not tuned on (the generalisation study,
``python -m clf_rig study``, measures it against ``paper``):

- **normalisation**: one scale for the whole fiber (the RMS strain of the training contact
  frames), no per-gauge mean. A per-gauge z-score divides each gauge by how much it moved in
  training, which differs from robot to robot and from site to site, and subtracting a mean
  profile leaves the bend of the training sites in every input; one scale keeps the strain's shape.
- **regressor**: :class:`clf_rig.cnn.LocalNet` (strain and its first two differences along the
  fiber, convolutions only, per-position location logits and forces, ``tau = F p / max p``).
- **loss**: cross-entropy of the location over the regions against the Gaussian target
  normalised to a distribution, plus the squared force error (in units of ``force_scale_n``).
- **augmentation**, drawn per frame each epoch: the whole strain profile shifted along the fiber
  by up to ``shift_gauges`` with the label shifted with it (gauge-to-arc-length registration),
  a smooth offset (tare residual, re-tare, thermal), white noise (interrogator), and the motor
  position jittered (take-up, onset bend: the motor position must not identify a test id).
  A gain (fiber pickup, stiffness) is available but off: on a single held-out fold it made the
  force read low (bias -0.012 N against -0.007 N without) for no gain in localisation.
- **schedule**: AdamW with weight decay, cosine learning rate over the epochs.

Both recipes export to the same bundle format (docs/bundle-format.md, version 1): the bundle's
normalisation holds the single scale in every gauge's ``strain_std`` and 0 in ``strain_mean``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from clf_rig.errors import ShapeError
from clf_rig.preprocess import NormStats

if TYPE_CHECKING:  # torch is imported where a net is trained, not by the CLI's parser
    import torch

    from clf_rig import cnn

RECIPES = ("paper", "clf2")


@dataclass(frozen=True)
class Clf2Config:
    """Options of the ``clf2`` regressor (its epochs, batch size, seed and threads are the
    :class:`clf_rig.cnn.CnnConfig`'s)."""

    learning_rate: float = 3e-3
    weight_decay: float = 1e-3
    channels: int = 24
    # location target width of the cross-entropy, mm (one region of the paper's grid)
    sigma_mm: float = 2.65
    force_weight: float = 10.0
    shift_gauges: int = 4
    gain: float = 0.0  # gain drawn log-uniform in [1/(1+g), 1+g] (0: off; it blurs the force)
    offset_ue: float = 20.0  # smooth offset: constant and end-to-end ramp, each N(0, offset)
    noise_ue: float = 4.0
    motor_jitter_mm: float = 0.5
    flip: bool = False  # also show each frame with the strain's sign flipped (cv <-> cc mirror)


def norm_stats(filled: NDArray[np.float32], motor_mm: NDArray[np.float64]) -> NormStats:
    """One strain scale for every gauge (RMS of ``filled``), mean 0; motor mean and std."""
    x = np.asarray(filled, dtype=np.float64)
    m = np.asarray(motor_mm, dtype=np.float64)
    if x.ndim != 2 or m.shape != (x.shape[0],) or x.shape[0] < 2:
        raise ShapeError(
            f"norm_stats needs filled strain (n >= 2, gauges) and motor (n,), got {x.shape} and "
            f"{m.shape}"
        )
    rms = float(np.sqrt(np.mean(x * x)))
    g = x.shape[1]
    msd = float(m.std())
    return NormStats(
        np.zeros(g),
        np.full(g, rms if rms > 1e-6 else 1.0),
        float(m.mean()),
        msd if msd > 1e-9 else 1.0,
    )


def location_targets(
    location_mm: torch.Tensor, centres_mm: torch.Tensor, sigma_mm: float
) -> torch.Tensor:
    """Gaussian over the region centres, normalised to sum 1 per row."""
    import torch

    d = centres_mm[None, :] - location_mm[:, None]
    q = torch.exp(-(d * d) / (2.0 * sigma_mm * sigma_mm))
    return q / q.sum(dim=1, keepdim=True).clamp_min(1e-12)


def _augment(
    xs: torch.Tensor,
    xm: torch.Tensor,
    loc: torch.Tensor,
    opt: Clf2Config,
    strain_scale: float,
    motor_scale: float,
    pitch_mm: float,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    import torch

    b, _, g = xs.shape
    x = xs
    if opt.shift_gauges > 0:
        k = torch.randint(-opt.shift_gauges, opt.shift_gauges + 1, (b,), generator=gen)
        idx = (torch.arange(g)[None, :] - k[:, None]).clamp(0, g - 1)
        x = torch.gather(x, 2, idx[:, None, :])
        loc = loc + k.to(loc.dtype) * pitch_mm
    if opt.gain > 0:
        lg = np.log1p(opt.gain)
        gain = torch.exp((torch.rand(b, generator=gen) * 2.0 - 1.0) * lg)
        x = x * gain[:, None, None]
    if opt.flip:
        sign = torch.where(torch.rand(b, generator=gen) < 0.5, -1.0, 1.0)
        x = x * sign[:, None, None]
    if opt.offset_ue > 0:
        u = torch.linspace(-1.0, 1.0, g)
        a = torch.randn(b, 2, generator=gen) * (opt.offset_ue / strain_scale)
        x = x + (a[:, :1] + a[:, 1:] * u[None, :])[:, None, :]
    if opt.noise_ue > 0:
        x = x + torch.randn(x.shape, generator=gen) * (opt.noise_ue / strain_scale)
    m = xm
    if opt.motor_jitter_mm > 0:
        m = m + torch.randn(m.shape, generator=gen) * (opt.motor_jitter_mm / motor_scale)
    return x, m, loc


def fit_local(
    x_strain: NDArray[np.float32],
    x_motor: NDArray[np.float32],
    force_n: NDArray[np.float64],
    location_mm: NDArray[np.float64],
    stats: NormStats,
    config: cnn.CnnConfig,
    opt: Clf2Config,
    regions: int,
    length_mm: float,
    pitch_mm: float,
    progress: Iterable[int] | None = None,
    init: cnn.LocalNet | None = None,
) -> cnn.LocalNet:
    """Train a :class:`clf_rig.cnn.LocalNet` on normalised contact frames (``clf2``).

    ``init`` continues from a trained net (fine-tuning after pretraining) instead of a new one.
    """
    import torch
    from torch import nn

    from clf_rig import cnn

    n = x_strain.shape[0]
    if x_strain.ndim != 3 or x_strain.shape[1] != 1 or x_motor.shape != (n, 1):
        raise ShapeError(f"inputs must be (n, 1, G) and (n, 1), got {x_strain.shape}")
    if force_n.shape != (n,) or location_mm.shape != (n,):
        raise ShapeError("force_n and location_mm must have one value per frame")
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    cnn.set_seed(config.seed)
    xs = torch.from_numpy(np.ascontiguousarray(x_strain))
    xm = torch.from_numpy(np.ascontiguousarray(x_motor))
    if init is None:
        model = cnn.LocalNet(
            x_strain.shape[2], regions, config.dropout, length_mm, pitch_mm, opt.channels
        )
        model.scale_inputs(xs[:: max(1, n // 2048)])
    else:
        model = init
        model.scale_output(1.0 / config.force_scale_n)
    y_force = torch.from_numpy((force_n / config.force_scale_n).astype(np.float32))
    y_loc = torch.from_numpy(location_mm.astype(np.float32))
    centres = torch.from_numpy(
        ((np.arange(regions) + 0.5) * length_mm / regions).astype(np.float32)
    )
    strain_scale = float(stats.strain_std[0])
    motor_scale = float(stats.motor_std_mm)
    params = model.parameters()
    optim = torch.optim.AdamW(
        params, lr=opt.learning_rate, weight_decay=opt.weight_decay, **cnn.optimizer_options()
    )
    steps = max(1, config.epochs * ((n + config.batch_size - 1) // config.batch_size))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, steps)
    gen = torch.Generator().manual_seed(config.seed)
    epochs = progress if progress is not None else range(config.epochs)
    model.train()
    restore = cnn.speed_up_training(model)
    for _ in epochs:
        perm = torch.randperm(n, generator=gen)
        for start in range(0, n, config.batch_size):
            idx = perm[start : start + config.batch_size]
            if idx.numel() < 2:
                continue
            x, m, loc = _augment(
                xs[idx], xm[idx], y_loc[idx], opt, strain_scale, motor_scale, pitch_mm, gen
            )
            logits, force = model.logits_and_force(x, m)
            q = location_targets(loc, centres, opt.sigma_mm)
            ce = -(q * torch.log_softmax(logits, dim=1)).sum(dim=1).mean()
            fl = nn.functional.mse_loss(force, y_force[idx])
            optim.zero_grad(set_to_none=True)
            (ce + opt.force_weight * fl).backward()
            optim.step()
            sched.step()
    restore()
    model.eval()
    model.scale_output(config.force_scale_n)
    return model
