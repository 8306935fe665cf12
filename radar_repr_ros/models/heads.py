"""Downstream heads (paper section V): one MLP per task on the frozen encoder's latent mean.

* Network: 32 -> 128 -> 128 -> 1, LeakyReLU (OPEN: the paper gives "two layers of 128 hidden
  neurons", not the activation; LeakyReLU as in the VAEs).  Inputs are standardized with the
  training split's per-dimension mean / std, targets with their mean / std (both stored).
* Split: 4/6 train, 1/6 validation, 1/6 test, by contiguous time segments (``SEGMENT_FRAMES``
  frames = 5 s at 5 FPS), never by random frames (neighbouring frames are nearly identical, a
  frame split leaks).  Each bag is cut into segments; ``round(n_segments / 6)`` of them (at
  least one) are drawn as the test split with ``numpy.random.default_rng([seed, bag_index])``
  (:func:`contiguous_split`, the paper's split that ``radar-repr protocols`` scores), then as
  many of the others as the validation split with ``default_rng([seed, bag_index, 1])``
  (:func:`validation_split`).
* Training: Adam (lr 1e-3), MSE on standardized targets, mini-batches of 256, 500 epochs by
  default; the weights of the epoch with the lowest *validation* RMSE are kept (checked every 5
  epochs).  The test split plays no part in any choice: its RMSE is computed once, at the end.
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
VALIDATION_FRACTION = 1.0 / 6.0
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


def validation_split(
    frames_per_bag: Sequence[int],
    test: np.ndarray,
    seed: int = 0,
    segment_frames: int = SEGMENT_FRAMES,
    fraction: float = VALIDATION_FRACTION,
) -> np.ndarray:
    """Bool validation mask over the concatenated frames of the bags: per bag, ``round(n_segments
    * fraction)`` (at least one) of the segments with no ``test`` frame, drawn with
    ``default_rng([seed, bag_index, 1])``; none where fewer than two such segments remain (the
    training split keeps the last)."""
    test = np.asarray(test, bool)
    if test.shape != (int(sum(frames_per_bag)),):
        raise ValueError(
            f"test mask of {test.shape} for {sum(frames_per_bag)} frames in "
            f"{len(frames_per_bag)} bags"
        )
    masks, start = [], 0
    for b, n in enumerate(frames_per_bag):
        seg = np.arange(n) // segment_frames
        in_test = np.unique(seg[test[start : start + n]])
        free = np.setdiff1d(np.arange(max(1, math.ceil(n / segment_frames))), in_test)
        nval = max(1, int(round(len(np.unique(seg)) * fraction))) if len(free) >= 2 else 0
        nval = min(nval, len(free) - 1) if nval else 0
        rng = np.random.default_rng([int(seed), b, 1])
        val_segs = rng.choice(free, size=nval, replace=False) if nval else np.zeros(0, int)
        masks.append(np.isin(seg, val_segs))
        start += n
    return np.concatenate(masks) if masks else np.zeros(0, bool)


@dataclass
class FitResult:
    head: TaskHead
    train_rmse: float
    test_rmse: float  # the test split's, computed once after the fit (NaN without one)
    constant_test_rmse: float  # predicting the training mean: what a head must beat
    best_epoch: int  # chosen on the validation split (the last epoch without one)
    n_train: int
    n_test: int
    val_rmse: float = math.nan
    n_val: int = 0


def fit_head(
    z: np.ndarray,
    y: np.ndarray,
    val: np.ndarray,
    *,
    test: np.ndarray | None = None,
    epochs: int = 500,
    seed: int = 0,
    lr: float = 1e-3,
    batch_size: int = 256,
    eval_every: int = 5,
) -> FitResult:
    """Fit one :class:`TaskHead` on latents ``z`` (N, L) -> ``y`` (N,).

    ``val`` (bool, N): the frames the epoch is chosen on; ``test`` (bool, N, optional): frames
    left out of training and of every choice, scored once at the end.  The rest trains.  Without
    a validation frame the last epoch is kept; ValueError when there are validation frames but
    no evaluation on them gave a finite RMSE (nothing to choose, and the last state predicts
    NaN)."""
    z = np.asarray(z, np.float32)
    y = np.asarray(y, np.float64)
    val = np.asarray(val, bool)
    test = np.zeros_like(val) if test is None else np.asarray(test, bool)
    if test.shape != val.shape or (test & val).any():
        raise ValueError("the test and validation masks must be disjoint, one flag per frame")
    train = ~test & ~val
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
        if val.any() and (epoch % eval_every == 0 or epoch == epochs):
            score = rmse(val)
            if score < best[0]:  # a NaN score is never better
                best = (score, epoch, {k: v.clone() for k, v in head.state_dict().items()})
    if val.any() and best[2] is None:  # no finite score: no state is worth keeping
        raise ValueError(
            f"the head's validation RMSE was not finite at any evaluation (every {eval_every} "
            f"epochs of {epochs}): non-finite latents or targets, or training diverged"
        )
    if best[2] is not None:
        head.load_state_dict(best[2])
        best_epoch = best[1]
    else:  # no validation frame: nothing to choose on, the last epoch
        best_epoch = epochs
    const = float(np.sqrt(np.mean((y[test] - y_mean) ** 2))) if test.any() else math.nan
    return FitResult(
        head,
        rmse(train),
        rmse(test),
        const,
        best_epoch,
        int(train.sum()),
        int(test.sum()),
        val_rmse=rmse(val),
        n_val=int(val.sum()),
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
