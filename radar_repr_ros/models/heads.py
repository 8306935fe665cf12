"""Downstream heads (paper section V): one MLP per task on the frozen encoder's latent mean.

* Network: 32 -> 128 -> 128 -> 1, LeakyReLU (OPEN: the paper gives "two layers of 128 hidden
  neurons", not the activation; LeakyReLU as in the VAEs).  Inputs are standardized with the
  training split's per-dimension mean / std, targets with their mean / std (both stored).
* Split: 5/6 train, 1/6 test, by contiguous time segments (``SEGMENT_FRAMES`` frames = 5 s at
  5 FPS), never by random frames (neighbouring frames are nearly identical, a frame split leaks).
  Each bag is cut into segments; ``round(n_segments / 6)`` of them (at least one) are drawn as the
  test split with ``numpy.random.default_rng([seed, bag_index])``.
* Training: Adam (lr 1e-3), MSE on standardized targets, mini-batches of 256, 500 epochs by
  default; the weights of the epoch with the lowest test-split RMSE are kept (checked every 5
  epochs).  The test split here is a validation split: Table II comes from separate held-out
  bags (``radar-repr evaluate``), never from these frames.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

SEGMENT_FRAMES = 25
TEST_FRACTION = 1.0 / 6.0
HIDDEN = 128


class HeadMLP(nn.Module):
    """Two hidden layers of 128 (LeakyReLU), scalar output."""

    def __init__(self, latent: int = 32, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(latent, hidden),
            nn.LeakyReLU(0.01),
            nn.Linear(hidden, hidden),
            nn.LeakyReLU(0.01),
            nn.Linear(hidden, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


class TaskHead(nn.Module):
    """Standardize -> MLP -> de-standardize, all inside the module (so it exports as one graph)."""

    def __init__(self, latent: int = 32) -> None:
        super().__init__()
        self.mlp = HeadMLP(latent)
        self.register_buffer("x_mean", torch.zeros(latent))
        self.register_buffer("x_std", torch.ones(latent))
        self.register_buffer("y_mean", torch.zeros(()))
        self.register_buffer("y_std", torch.ones(()))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.mlp((z - self.x_mean) / self.x_std) * self.y_std + self.y_mean


def contiguous_split(
    frames_per_bag: Sequence[int],
    seed: int = 0,
    segment_frames: int = SEGMENT_FRAMES,
    test_fraction: float = TEST_FRACTION,
) -> np.ndarray:
    """Bool test mask over the concatenated frames of the bags (module docstring)."""
    masks = []
    for b, n in enumerate(frames_per_bag):
        nseg = max(1, math.ceil(n / segment_frames))
        ntest = max(1, int(round(nseg * test_fraction))) if nseg > 1 else 0
        rng = np.random.default_rng([int(seed), b])
        test_segs = rng.choice(nseg, size=ntest, replace=False) if ntest else np.zeros(0, int)
        seg = np.arange(n) // segment_frames
        masks.append(np.isin(seg, test_segs))
    return np.concatenate(masks) if masks else np.zeros(0, bool)


@dataclass
class FitResult:
    head: TaskHead
    train_rmse: float
    test_rmse: float
    constant_test_rmse: float  # predicting the training mean: what a head must beat
    best_epoch: int
    n_train: int
    n_test: int


def fit_head(
    z: np.ndarray,
    y: np.ndarray,
    test: np.ndarray,
    *,
    epochs: int = 500,
    seed: int = 0,
    lr: float = 1e-3,
    batch_size: int = 256,
    eval_every: int = 5,
) -> FitResult:
    """Fit one :class:`TaskHead` on latents ``z`` (N, L) -> ``y`` (N,), ``test`` bool (N,)."""
    z = np.asarray(z, np.float32)
    y = np.asarray(y, np.float64)
    test = np.asarray(test, bool)
    train = ~test
    if train.sum() < 2:
        raise ValueError(f"need at least 2 training frames for a head, got {int(train.sum())}")
    torch.manual_seed(seed)
    head = TaskHead(z.shape[1])
    x_mean = z[train].mean(0)
    x_std = z[train].std(0) + 1e-6
    y_mean = float(y[train].mean())
    y_std = float(y[train].std()) + 1e-9
    head.x_mean.copy_(torch.from_numpy(x_mean))
    head.x_std.copy_(torch.from_numpy(x_std.astype(np.float32)))
    head.y_mean.fill_(y_mean)
    head.y_std.fill_(y_std)
    zt = torch.from_numpy(z)
    yt = torch.from_numpy(((y - y_mean) / y_std).astype(np.float32))
    tr_idx = np.flatnonzero(train)
    opt = torch.optim.Adam(head.mlp.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)

    def rmse(mask: np.ndarray) -> float:
        if not mask.any():
            return math.nan
        with torch.no_grad():
            pred = head(zt[mask]).double().numpy()
        return float(np.sqrt(np.mean((pred - y[mask]) ** 2)))

    best = (math.inf, -1, None)
    for epoch in range(1, epochs + 1):
        perm = tr_idx[torch.randperm(len(tr_idx), generator=gen).numpy()]
        for i in range(0, len(perm), batch_size):
            idx = perm[i : i + batch_size]
            xb = (zt[idx] - head.x_mean) / head.x_std
            loss = torch.mean((head.mlp(xb) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        if epoch % eval_every == 0 or epoch == epochs:
            score = rmse(test) if test.any() else rmse(train)
            if score < best[0]:
                best = (score, epoch, {k: v.clone() for k, v in head.state_dict().items()})
    head.load_state_dict(best[2])
    const = float(np.sqrt(np.mean((y[test] - y_mean) ** 2))) if test.any() else math.nan
    return FitResult(
        head, rmse(train), rmse(test), const, best[1], int(train.sum()), int(test.sum())
    )


class HeadSet(nn.Module):
    """Heads of several tasks on one encoder: ``forward(z) -> {task: (N,)}``."""

    def __init__(self, tasks: Sequence[str], latent: int = 32) -> None:
        super().__init__()
        self.tasks = tuple(tasks)
        self.heads = nn.ModuleDict({t: TaskHead(latent) for t in self.tasks})

    def forward(self, z: torch.Tensor) -> dict[str, torch.Tensor]:
        return {t: self.heads[t](z) for t in self.tasks}

    @classmethod
    def from_fits(cls, fits: Mapping[str, FitResult], latent: int = 32) -> HeadSet:
        hs = cls(list(fits), latent)
        for t, fr in fits.items():
            hs.heads[t].load_state_dict(fr.head.state_dict())
        return hs
