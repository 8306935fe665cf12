"""VAE training (paper section IV-D): MSE likelihood, KL to N(0, I), GECO, Adam lr 1e-4.

``radar-repr train KIND BAG...`` (unsupervised, on ``aisles`` bags, as in the paper):

* data: :mod:`radar_repr_ros.models.cache` (DSP once per bag, memmaps), a ``DataLoader``; a 1/6
  validation split of contiguous 5 s segments
  (:func:`radar_repr_ros.models.heads.contiguous_split`) drives early stopping and the choice of
  the kept epoch;
* GECO (:mod:`.geco`): ``kappa = kappa_fraction x`` the per-pixel variance of the training
  targets (the MSE of predicting the mean map), i.e. a reconstruction ``1/kappa_fraction`` times
  better than the mean map;
* every step: loss, reconstruction MSE, KL, lambda, frames/s to ``metrics.csv``; every epoch the
  validation MSE, a checkpoint (``checkpoint.pt``: model, optimizer, GECO, RNG, epoch; written to a
  temporary sibling and renamed, so an interrupt never leaves half a checkpoint) and the PNG
  curves; ``--resume`` continues from the checkpoint, which is read with ``weights_only=True``
  (tensors, containers, numbers and strings only: a file holding any other object is refused,
  never unpickled, so a planted checkpoint cannot run code);
* ``--out`` holding a previous run (:func:`previous_run_files`) is refused unless ``--resume``
  continues it or ``--overwrite`` replaces it (its files are then removed before the first write);
* DDP: under ``torchrun`` (``WORLD_SIZE`` > 1) the model is wrapped in ``DistributedDataParallel``
  (gloo on CPU, nccl on CUDA), the loader uses a ``DistributedSampler`` and the GECO constraint
  is all-reduced, so every rank holds identical weights and lambda; rank 0 writes the files.

Outputs in ``--out``: ``<kind>_vae.safetensors`` (encoder + decoders),
``<kind>_encoder.safetensors`` (what inference loads), ``metrics.csv``, ``metrics.json``,
``curves.png``, ``checkpoint.pt``.

:func:`train_vae` runs the steps below in order, as torchvision's reference scripts do:
:func:`start_processes`, :func:`build_training_data`, :func:`build_model`, :func:`resume_state`,
:func:`training_loader`, then per epoch :func:`train_one_epoch`, :func:`validate_epoch` and
:func:`save_checkpoint`, and at the end :func:`run_summary` and :func:`write_final_outputs`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from radar_repr_ros.models.geco import GECO
from radar_repr_ros.models.networks import (
    LATENT,
    build_vae,
    check_architecture,
    kl_per_dim,
    shapes_for,
)
from radar_repr_ros.models.paths import KINDS, check_kind
from radar_repr_ros.models.weights import (
    code_revision,
    config_hash,
    exception_reason,
    save_weights,
)
from radar_repr_ros.outputs import atomic_output
from radar_repr_ros.plotting import new_figure, save_figure
from radar_repr_ros.rows import MAP_INPUTS

if TYPE_CHECKING:
    from radar_repr_ros.config import RadarConfig

ACTIVE_KL_NATS = 0.01


class CacheDataset(Dataset):
    """Frames of cache entries -> ``(input (C, H, W) float32, {target: (1, R, C) float32})``."""

    def __init__(
        self, entries: Sequence, kind: str, params: dict, index: np.ndarray | None = None
    ) -> None:
        self.entries = list(entries)
        self.kind = kind
        self.params = params
        self.targets = list(shapes_for(kind, _cfg(self.entries[0]))["targets"])
        offsets = np.cumsum([0] + [len(e) for e in self.entries])
        self.offsets = offsets
        self.index = np.arange(offsets[-1]) if index is None else np.asarray(index)

    def __len__(self) -> int:
        return len(self.index)

    def locate(self, i: int):
        g = int(self.index[i])
        b = int(np.searchsorted(self.offsets, g, side="right") - 1)
        return self.entries[b], g - int(self.offsets[b])

    def __getitem__(self, i: int):
        from radar_repr_ros.models.inputs import chirp_input

        e, k = self.locate(i)
        maps = {
            "rd": lambda: np.asarray(e.rd[k], np.float32)[None],
            "ra": lambda: np.asarray(e.ra[k], np.float32)[None],
        }
        targets = {t: torch.from_numpy(maps[t]()) for t in self.targets}
        if MAP_INPUTS[self.kind]:  # the maps are both input and targets
            x = torch.cat([targets[name] for name in MAP_INPUTS[self.kind]])
        else:
            x = torch.from_numpy(
                chirp_input(np.asarray(e.pair[k : k + 1]), self.kind, self.params)[0]
            )
        return x, targets


def _cfg(entry):
    from radar_repr_ros.config import RadarConfig

    return RadarConfig.from_dict(entry.meta["config"])


@dataclass
class TrainOptions:
    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-4
    seed: int = 0
    device: str = "auto"
    kappa_fraction: float = 0.25
    #: > 0: the reconstruction error of a cell weighs 1 + peak_weight x its excess over its range
    #: row's median (:func:`peak_weights`); 0: the paper's plain MSE
    peak_weight: float = 0.0
    #: network options (:func:`~radar_repr_ros.models.networks.check_architecture`); None: the
    #: paper's networks
    architecture: dict | None = None
    geco_speed: float = 0.01
    max_minutes: float | None = None
    patience: int = 10
    resume: bool = False
    overwrite: bool = False  # replace a previous run in the output folder
    num_threads: int | None = None
    max_steps: int | None = None  # tests: stop after this many optimizer steps
    progress: bool = True
    training_note: dict = field(default_factory=dict)


def _dist():
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)
    if world > 1:
        return dist, dist.get_rank(), dist.get_world_size()
    return None, 0, 1


def _target_stats(
    ds: CacheDataset, max_frames: int = 256, peak_weight: float = 0.0
) -> dict[str, tuple[float, float]]:
    """Per target: (mean value, the error of predicting the mean map) over (up to)
    ``max_frames`` train frames; the error is the mean per-pixel variance, weighted as the loss
    weighs it (:func:`recon_error` with ``peak_weight``)."""
    rng = np.random.default_rng(0)
    idx = rng.choice(len(ds), size=min(len(ds), max_frames), replace=False)
    out = {}
    for t in ds.targets:
        stack = torch.from_numpy(np.stack([ds[int(i)][1][t].numpy() for i in idx]))
        mean_map = stack.mean(0, keepdim=True).expand_as(stack)
        err = recon_error(mean_map, stack, peak_weight).mean()
        out[t] = (float(stack.mean()), float(err))
    return out


def init_output_bias(model, stats: dict[str, tuple[float, float]]) -> None:
    """OPEN (initialisation): each decoder's last bias starts at the mean target value (RD, linear
    output) or its logit (RA, sigmoid output), so step 0 already predicts the mean level instead of
    0 or 0.5; with the short CPU budget this saves the first few hundred steps."""
    for t, dec in model.decoders.items():
        m = min(max(stats[t][0], 1e-4), 1 - 1e-4)
        with torch.no_grad():
            dec.convs[-1].bias.fill_(math.log(m / (1 - m)) if dec.sigmoid_output else m)


def peak_weights(target: torch.Tensor, peak_weight: float) -> torch.Tensor:
    """Per-cell weights of the reconstruction error of maps ``target`` (N, 1, R, C) in (0, 1):
    ``1 + peak_weight x max(0, target - median of its range row)``, normalised to mean 1 per
    map, so the loss keeps its scale.

    Why: a corner reflector is a 5 x 9 cell peak (0.14 % of a map) on top of its own range ridge.
    The ridge sets the row median, so only what stands above its row counts extra: a plain MSE
    loses ~1e-4 per cell by dropping the peak, below any reachable tolerance, and the
    reconstruction (and with it the latent) drops it."""
    row_median = target.median(dim=-1, keepdim=True).values
    w = 1.0 + peak_weight * torch.relu(target - row_median)
    return w / w.mean(dim=(1, 2, 3), keepdim=True)


def recon_error(recon: torch.Tensor, target: torch.Tensor, peak_weight: float) -> torch.Tensor:
    """Per-map reconstruction error (N,): the MSE, weighted by :func:`peak_weights` when
    ``peak_weight`` > 0."""
    err = (recon - target) ** 2
    if peak_weight > 0:
        err = err * peak_weights(target, peak_weight)
    return err.mean(dim=(1, 2, 3))


def _step_loss(model, x, targets, geco: GECO, device, peak_weight: float = 0.0):
    recon, mean, std = model(x.to(device).contiguous(memory_format=torch.channels_last))
    errs = [recon_error(recon[t], targets[t].to(device), peak_weight).mean() for t in targets]
    mse = torch.stack(errs).mean()
    n_pixels = sum(int(np.prod(targets[t].shape[1:])) for t in targets)
    kl = kl_per_dim(mean, std).sum(1).mean()
    return geco.loss(kl, mse, n_pixels), mse, kl


@torch.no_grad()
def evaluate_vae(
    model, ds: CacheDataset, device, batch_size: int = 32, peak_weight: float = 0.0
) -> dict:
    """Reconstruction MSE (posterior mean, per target and overall), the training objective's
    reconstruction error (``objective_mean``: weighted by ``peak_weight``, = ``mse_mean`` at
    0), KL per latent dim, active fraction."""
    model.eval()
    sums = {t: 0.0 for t in ds.targets}
    weighted = {t: 0.0 for t in ds.targets}
    kl_sum = torch.zeros(LATENT, dtype=torch.float64)
    n = 0
    for x, targets in DataLoader(ds, batch_size=batch_size, shuffle=False):
        recon, mean, std = model(x.to(device), sample=False)
        for t in targets:
            target = targets[t].to(device)
            sums[t] += float(recon_error(recon[t], target, 0.0).sum())
            weighted[t] += float(recon_error(recon[t], target, peak_weight).sum())
        kl_sum += kl_per_dim(mean, std).double().sum(0).cpu()
        n += x.shape[0]
    kl = (kl_sum / max(n, 1)).numpy()
    mse = {t: s / max(n, 1) for t, s in sums.items()}
    return {
        "frames": n,
        "mse": mse,
        "mse_mean": float(np.mean(list(mse.values()))),
        "objective_mean": float(np.mean([s / max(n, 1) for s in weighted.values()])),
        "kl_per_dim": kl.tolist(),
        "active_fraction": float(np.mean(kl > ACTIVE_KL_NATS)),
    }


def plot_curves(rows: list[dict], path: Path) -> None:
    """``curves.png``: loss, reconstruction MSE (with the validation MSE), KL and lambda per
    step of the metrics ``rows``."""
    if not rows:
        return
    step = np.array([r["step"] for r in rows], float)
    fig = new_figure(10, 6)
    for i, (key, label, log) in enumerate(
        (
            ("loss", "GECO loss", False),
            ("mse", "reconstruction MSE", True),
            ("kl", "KL [nats]", False),
            ("lambda", "GECO lambda", True),
        )
    ):
        ax = fig.add_subplot(2, 2, i + 1)
        ax.plot(step, [r[key] for r in rows], lw=0.8)
        if key == "mse":
            val = [(r["step"], r["val_mse"]) for r in rows if r.get("val_mse") not in (None, "")]
            if val:
                ax.plot(*zip(*val, strict=True), "o-", ms=3, label="validation")
                ax.legend(fontsize=8)
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(label)
        ax.grid(True, alpha=0.3)
    save_figure(fig, str(path))


CHECKPOINT_NAME = "checkpoint.pt"
#: What :func:`train_vae` writes into its output folder (any kind): the marks of a previous run.
RUN_FILES = (
    CHECKPOINT_NAME,
    "metrics.csv",
    "metrics.json",
    "curves.png",
    *(f"{k}_{part}.safetensors" for k in KINDS for part in ("encoder", "vae")),
)
#: checkpoint key -> the type its value must have (``best_state`` may also be None).
CHECKPOINT_TYPES = {
    "model": dict,
    "optim": dict,
    "geco": dict,
    "epoch": int,
    "step": int,
    "best": (int, float),
    "stale": int,
    "best_state": dict,
    "rng": torch.Tensor,
    "rows": list,
    "kind": str,
}


def previous_run_files(out: Path) -> list[Path]:
    """The files of :data:`RUN_FILES` that exist in ``out`` (an earlier training run's outputs)."""
    return [out / name for name in RUN_FILES if os.path.lexists(out / name)]


def check_output_folder(out: Path, *, resume: bool, overwrite: bool) -> list[Path]:
    """The previous run's files in ``out``; ValueError when ``out`` is a file, or holds a previous
    run that neither ``resume`` (continue it) nor ``overwrite`` (replace it) allows."""
    if resume and overwrite:
        raise ValueError(
            "--resume continues the run in --out and --overwrite replaces it: pass only one"
        )
    if os.path.lexists(out) and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    previous = previous_run_files(out)
    if previous and not (resume or overwrite):
        names = ", ".join(p.name for p in previous[:3]) + (", ..." if len(previous) > 3 else "")
        raise ValueError(
            f"--out {out} holds a previous training run ({names}); pass --resume to continue it"
            " or --overwrite to replace it"
        )
    return previous


def _load_failure(exc: Exception) -> str:
    """A few words on why ``torch.load(..., weights_only=True)`` refused or failed."""
    text = str(exc)
    refused = re.search(r"GLOBAL (\S+)", text)
    if refused:
        return (
            f"it refers to {refused.group(1)}, not a tensor, container or number: loading it"
            " could run code"
        )
    unsupported = re.search(r"WeightsUnpickler error:\s*(.+)", text)
    if unsupported:
        return f"not a torch checkpoint: {unsupported.group(1).strip().lower()}"
    if isinstance(exc, EOFError):
        return "the file ends early"
    return exception_reason(exc).split(". ")[0]


def _checkpoint_problem(ck, kind: str) -> str:
    """What is wrong with the structure of a loaded checkpoint ("" when nothing)."""
    if not isinstance(ck, dict):
        return f"it holds a {type(ck).__name__}, not a dict"
    missing = [k for k in CHECKPOINT_TYPES if k not in ck]
    if missing:
        return f"keys {', '.join(missing)} are missing"
    for key, types in CHECKPOINT_TYPES.items():
        if key == "best_state" and ck[key] is None:
            continue
        if not isinstance(ck[key], types) or isinstance(ck[key], bool):
            return f"{key!r} is a {type(ck[key]).__name__}"
    if ck["kind"] != kind:
        return f"it is a checkpoint of kind {ck['kind']!r}, not {kind!r}"
    for key in ("model", "best_state"):
        if ck[key] is not None and not all(isinstance(v, torch.Tensor) for v in ck[key].values()):
            return f"{key!r} holds values that are not tensors"
    if not all(isinstance(r, dict) for r in ck["rows"]):
        return "'rows' holds entries that are not dicts"
    if ck["epoch"] < 0 or ck["step"] < 0 or ck["stale"] < 0:
        return "epoch, step or stale is negative"
    return ""


def read_checkpoint(path: Path, kind: str) -> dict:
    """The training state in ``path``, loaded with ``weights_only=True`` (no object in the file is
    constructed beyond tensors, dicts, lists, tuples, numbers and strings, so none can run code).
    ValueError naming the file when it cannot be loaded so, or lacks a key of
    :data:`CHECKPOINT_TYPES`, or is of another kind."""
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols on foreign files
            warnings.simplefilter("ignore")
            ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises UnpicklingError, RuntimeError, EOFError, OSError...
        raise ValueError(
            f"checkpoint {path} was refused ({_load_failure(exc)}); delete it or train without"
            " --resume"
        ) from None
    problem = _checkpoint_problem(ck, kind)
    if problem:
        raise ValueError(f"checkpoint {path} is not a usable training checkpoint ({problem})")
    return ck


def restore_checkpoint(ck: dict, path: Path, model, optim) -> GECO:
    """Load a :func:`read_checkpoint` state into ``model`` and ``optim`` and the torch RNG; returns
    its GECO.  ValueError naming the file when a tensor name or shape does not fit the model."""
    try:
        model.load_state_dict(ck["model"])
        optim.load_state_dict(ck["optim"])
        geco = GECO.from_state(ck["geco"])
        torch.set_rng_state(ck["rng"])
        if ck["best_state"] is not None:
            expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
            if {k: tuple(v.shape) for k, v in ck["best_state"].items()} != expected:
                raise ValueError("its best_state does not match the model's tensors")
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ValueError(
            f"checkpoint {path} does not fit this model ({exception_reason(exc)})"
        ) from None
    return geco


# --- the steps of a training run ------------------------------------------------------------


@dataclass
class Processes:
    """This process of the run: ``torch.distributed`` (None unless ``torchrun`` started
    ``WORLD_SIZE`` > 1 processes), its rank, the world size and its device."""

    dist: Any
    rank: int
    world: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        """Rank 0, the one that writes the files."""
        return self.rank == 0

    def barrier(self) -> None:
        if self.dist is not None:
            self.dist.barrier()


@dataclass
class TrainingData:
    """The cache entries of the training bags, their radar config, the preprocessing of the
    input kind and the contiguous train / validation split of their frames."""

    entries: list
    cfg: RadarConfig
    params: dict
    train: CacheDataset
    val: CacheDataset


@dataclass
class TrainState:
    """Where training stands; with the model, optimizer and torch RNG it is the checkpoint."""

    geco: GECO
    epoch: int = 0  # epochs completed
    step: int = 0  # optimizer steps taken
    best: float = math.inf  # best validation MSE so far
    best_state: dict | None = None  # the model's tensors at that epoch
    stale: int = 0  # epochs since the validation MSE last improved
    rows: list[dict] = field(default_factory=list)  # one metrics row per step


@dataclass
class _Clock:
    """The run's wall clock and the time and frames (all ranks) spent in optimizer steps."""

    t0: float = field(default_factory=time.perf_counter)
    train_time: float = 0.0  # s
    frames_seen: int = 0

    def minutes(self) -> float:
        return (time.perf_counter() - self.t0) / 60


METRICS_FIELDS = ["step", "epoch", "loss", "mse", "kl", "lambda", "frames_per_s", "val_mse"]


def _configure_torch(num_threads: int | None) -> None:
    """``--threads`` (when given) and flush-to-zero of denormal floats for this process."""
    if num_threads:
        torch.set_num_threads(int(num_threads))
    # tiny activations late in training must not hit the slow denormal path
    torch.set_flush_denormal(True)


def _checkpoint_to_resume(ckpt_path: Path, kind: str) -> dict:
    """The checkpoint ``--resume`` continues; ValueError when there is none or it is unusable."""
    if not ckpt_path.is_file():
        raise ValueError(f"--resume: no checkpoint at {ckpt_path}")
    return read_checkpoint(ckpt_path, kind)


def _remove_files(paths: Sequence[Path]) -> None:
    """Remove the files of the run ``--overwrite`` replaces, before anything is written: a crash
    before the first checkpoint must not leave the old run's files."""
    for path in paths:
        path.unlink()


def start_processes(device_name: str) -> Processes:
    """Join the process group under ``torchrun`` (after every rank has checked ``--out``, so
    none writes into it before) and pick this rank's device."""
    from radar_repr_ros.models.inference import resolve_device

    dist, rank, world = _dist()
    if dist is not None:
        dist.barrier()  # every rank has checked --out before rank 0 writes into it
    device = resolve_device(device_name)
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    return Processes(dist, rank, world, device)


def build_training_data(
    kind: str, bags: Sequence[str], cache_dir: str | None, seed: int, procs: Processes
) -> TrainingData:
    """Cache entries of ``bags`` (rank 0 builds the missing ones, the others wait and open
    them), which must share one radar config, split 5/6 train, 1/6 validation."""
    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.heads import contiguous_split
    from radar_repr_ros.models.inputs import default_params

    if procs.is_main:
        entries = [build_cache(b, cache_dir) for b in bags]
    procs.barrier()
    if not procs.is_main:
        entries = [build_cache(b, cache_dir) for b in bags]
    cfg = _cfg(entries[0])
    hashes = {e.meta["config_hash"] for e in entries}
    if len(hashes) != 1:
        raise ValueError(
            f"training bags have different radar configs ({sorted(hashes)}); train on one config"
        )
    params = default_params(kind, cfg)
    val_mask = contiguous_split([len(e) for e in entries], seed=seed)
    train_ds = CacheDataset(entries, kind, params, np.flatnonzero(~val_mask))
    val_ds = CacheDataset(entries, kind, params, np.flatnonzero(val_mask))
    if len(train_ds) == 0:
        raise ValueError("no training frames")
    if len(val_ds) == 0 and procs.is_main:
        warnings.warn(no_validation_note(len(train_ds)), stacklevel=2)
    return TrainingData(entries, cfg, params, train_ds, val_ds)


def no_validation_note(train_frames: int) -> str:
    """What a run without validation frames does instead, in one sentence."""
    from radar_repr_ros.models.heads import SEGMENT_FRAMES

    return (
        f"no validation frames: the {train_frames} frames leave no {SEGMENT_FRAMES}-frame "
        f"validation segment (a bag needs more than {SEGMENT_FRAMES} frames); no early "
        "stopping, the last epoch is kept"
    )


def build_model(kind: str, data: TrainingData, opts: TrainOptions, device):
    """(VAE seeded by ``opts.seed``, its Adam optimizer, GECO): the decoders' output biases
    start at the mean targets, kappa is ``kappa_fraction x`` their mean per-pixel variance."""
    torch.manual_seed(opts.seed)
    # channels_last: see MapDecoder
    model = (
        build_vae(kind, data.cfg, architecture=opts.architecture)
        .to(device)
        .to(memory_format=torch.channels_last)
    )
    optim = torch.optim.Adam(model.parameters(), lr=opts.lr)
    stats = _target_stats(data.train, peak_weight=opts.peak_weight)
    init_output_bias(model, stats)
    # kappa: kappa_fraction x the MSE of predicting the mean map (mean per-pixel variance)
    kappa = opts.kappa_fraction * float(np.mean([v for _m, v in stats.values()])) + 1e-8
    return model, optim, GECO(kappa=kappa, speed=opts.geco_speed)


def resume_state(ck: dict, ckpt_path: Path, model, optim) -> TrainState:
    """Load the checkpoint ``ck`` (:func:`read_checkpoint`) into ``model``, ``optim`` and the
    torch RNG; returns the training state it holds."""
    geco = restore_checkpoint(ck, ckpt_path, model, optim)
    return TrainState(
        geco=geco,
        epoch=ck["epoch"],
        step=ck["step"],
        best=float(ck["best"]),
        best_state=ck["best_state"],
        stale=ck["stale"],
        rows=ck["rows"],
    )


def _distributed(model, procs: Processes):
    """``model`` wrapped in ``DistributedDataParallel`` under ``torchrun``, else itself."""
    if procs.dist is None:
        return model
    from torch.nn.parallel import DistributedDataParallel

    device = procs.device
    return DistributedDataParallel(
        model, device_ids=[device.index] if device.type == "cuda" else None
    )


def training_loader(train_ds: CacheDataset, opts: TrainOptions, procs: Processes):
    """(shuffled ``DataLoader`` of ``train_ds``, its ``DistributedSampler`` or None): seeded by
    ``opts.seed``; the last partial batch is dropped unless it is the only one."""
    from torch.utils.data.distributed import DistributedSampler

    sampler = (
        DistributedSampler(
            train_ds, num_replicas=procs.world, rank=procs.rank, seed=opts.seed, shuffle=True
        )
        if procs.dist is not None
        else None
    )
    gen = torch.Generator().manual_seed(opts.seed)
    loader = DataLoader(
        train_ds,
        batch_size=opts.batch_size,
        shuffle=sampler is None,
        sampler=sampler,
        drop_last=len(train_ds) > opts.batch_size * procs.world,
        generator=gen if sampler is None else None,
    )
    return loader, sampler


def _start_metrics_csv(csv_path: Path, resume: bool) -> None:
    """Write the header of ``metrics.csv`` (a resumed run appends to the existing file)."""
    if not (resume and csv_path.is_file()):
        with open(csv_path, "w", newline="") as f:
            csv.DictWriter(f, fieldnames=METRICS_FIELDS).writeheader()


def _append_metrics_row(csv_path: Path, row: dict) -> None:
    with open(csv_path, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=METRICS_FIELDS).writerow(row)


def _epoch_bar(kind: str, opts: TrainOptions, start_epoch: int, procs: Processes):
    from tqdm import tqdm

    return tqdm(
        total=opts.epochs,
        initial=start_epoch,
        desc=f"train {kind}",
        unit="epoch",
        disable=not opts.progress or not procs.is_main,
    )


def _mean_over_ranks(value: torch.Tensor, procs: Processes) -> torch.Tensor:
    """``value`` averaged over the ranks (in place), so every rank's GECO sees the same."""
    if procs.dist is not None:
        procs.dist.all_reduce(value)
        value /= procs.world
    return value


def train_one_epoch(
    net,
    loader: DataLoader,
    optim,
    state: TrainState,
    epoch: int,
    opts: TrainOptions,
    procs: Processes,
    clock: _Clock,
    csv_path: Path,
    bar,
) -> bool:
    """One pass over ``loader``: an optimizer step and a GECO update per batch, each logged as
    a row of ``state.rows`` (and of ``metrics.csv`` on rank 0).  Stops early at
    ``opts.max_steps`` (returns True) or at the time budget (returns False, like a full
    epoch: the caller validates, checkpoints and stops)."""
    net.train()
    for x, targets in loader:
        ts = time.perf_counter()
        loss, mse, kl = _step_loss(
            net, x, targets, state.geco, procs.device, peak_weight=opts.peak_weight
        )
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        m = _mean_over_ranks(mse.detach().clone(), procs)
        state.geco.update(float(m))
        state.step += 1
        dt = time.perf_counter() - ts
        clock.train_time += dt
        clock.frames_seen += x.shape[0] * procs.world
        row = {
            "step": state.step,
            "epoch": epoch + 1,
            "loss": float(loss.detach()),
            "mse": float(m),
            "kl": float(kl.detach()),
            "lambda": state.geco.lam,
            "frames_per_s": x.shape[0] * procs.world / dt,
            "val_mse": "",
        }
        state.rows.append(row)
        if procs.is_main:
            _append_metrics_row(csv_path, row)
            bar.set_postfix(
                mse=f"{float(m):.2e}", kl=f"{float(kl.detach()):.1f}", lam=f"{state.geco.lam:.2g}"
            )
        if opts.max_steps and state.step >= opts.max_steps:
            return True
        if opts.max_minutes is not None and clock.minutes() >= opts.max_minutes:
            break  # mid-epoch: validate, checkpoint and stop in the caller
    return False


def validate_epoch(
    model, val_ds: CacheDataset, state: TrainState, device, peak_weight: float = 0.0
) -> float | None:
    """Validation reconstruction error, as the training objective weighs it, at the end of an
    epoch, recorded in the epoch's last row; keeps the best model's tensors.  None without
    validation frames: nothing is recorded, the run keeps its last epoch (a training error
    in the validation column would pass for one)."""
    if not len(val_ds):
        return None
    val = evaluate_vae(model, val_ds, device, peak_weight=peak_weight)["objective_mean"]
    model.train()
    state.rows[-1]["val_mse"] = val
    if val < state.best:
        state.best, state.stale = val, 0
        state.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    else:
        state.stale += 1
    return val


def save_checkpoint(path: Path, model, optim, state: TrainState, kind: str) -> None:
    """Write the training state (keys of :data:`CHECKPOINT_TYPES`) to a temporary sibling of
    ``path`` and rename it, so an interrupt never leaves half a checkpoint."""
    with atomic_output(path) as tmp:
        torch.save(
            {
                "model": model.state_dict(),
                "optim": optim.state_dict(),
                "geco": state.geco.state_dict(),
                "epoch": state.epoch,
                "step": state.step,
                "best": state.best,
                "stale": state.stale,
                "best_state": state.best_state,
                "rng": torch.get_rng_state(),
                "rows": state.rows,
                "kind": kind,
            },
            tmp,
        )


def _stop_reason(
    hit_max_steps: bool, state: TrainState, elapsed_min: float, opts: TrainOptions
) -> str:
    """Why training stops after this epoch ("" to go on)."""
    if hit_max_steps:
        return "max_steps"
    if state.stale >= opts.patience:
        return f"early stop: validation MSE did not improve for {opts.patience} epochs"
    if opts.max_minutes is not None and elapsed_min >= opts.max_minutes:
        return f"time budget of {opts.max_minutes} min"
    return ""


def _rank_state_ids(model, procs: Processes) -> list:
    """:func:`tensors_id` of the model on every rank (they must all hold the same weights)."""
    from radar_repr_ros.models.inference import tensors_id

    if procs.dist is None:
        return [tensors_id(model.state_dict())]
    state_ids = [None] * procs.world
    procs.dist.all_gather_object(state_ids, tensors_id(model.state_dict()))
    return state_ids


def held_out_report_bags(bags: Sequence, report_bags: Sequence) -> list:
    """The ``report_bags`` that are held out: ValueError naming both paths when a recording
    repeats within ``bags`` or within ``report_bags`` (:mod:`radar_repr_ros.bag.identity`); a
    report bag that is a training recording is left out, with a warning, since its figures
    would not be held out."""
    from radar_repr_ros.bag.identity import repeated_recordings, same_recording_message

    training, report = "training bag", "report bag"
    overlap = set()
    for role, path, earlier_role, earlier_path in repeated_recordings(
        {training: bags, report: report_bags}
    ):
        if (role, earlier_role) != (report, training):
            raise ValueError(same_recording_message(role, path, earlier_role, earlier_path))
        warnings.warn(
            f"--report-bags {path} is the same recording as training bag {earlier_path}: left "
            "out of the held-out report",
            stacklevel=2,
        )
        overlap.add(path)
    return [b for b in report_bags if str(b) not in overlap]


def heldout_report(model, kind: str, params: dict, report_bags, cache_dir, device) -> dict:
    """:func:`evaluate_vae` on ``report_bags`` (none: an empty dict)."""
    from radar_repr_ros.models.cache import build_cache

    if not report_bags:
        return {}
    rep_entries = [build_cache(b, cache_dir) for b in report_bags]
    report = evaluate_vae(model, CacheDataset(rep_entries, kind, params), device)
    report["bags"] = [str(b) for b in report_bags]
    return report


def _weights_metadata(
    kind: str, data: TrainingData, opts: TrainOptions, geco: GECO, summary: dict
) -> dict:
    """What the weight files record: kind, config, preprocessing, code and training data."""
    recipes = sorted({json.dumps(e.meta.get("generator"), sort_keys=True) for e in data.entries})
    return {
        "kind": kind,
        "latent": LATENT,
        "architecture": check_architecture(kind, opts.architecture),
        "config": data.cfg.to_dict(),
        "config_hash": config_hash(data.cfg),
        "preprocessing": data.params,
        "code_revision": code_revision(),
        "training": {
            "bags": [Path(e.meta["bag"]).name for e in data.entries],
            "scenarios": sorted({e.meta["scenario"] for e in data.entries}),
            "frames": sum(len(e) for e in data.entries),
            "generators": [json.loads(r) for r in recipes],
            "seed": opts.seed,
            "lr": opts.lr,
            "peak_weight": opts.peak_weight,
            "kappa_fraction": opts.kappa_fraction,
            "batch_size": opts.batch_size,
            "geco": geco.state_dict(),
            "summary": {k: v for k, v in summary.items() if k != "heldout"},
            **opts.training_note,
        },
    }


def export_weights(out: Path, kind: str, model, meta: dict) -> None:
    """``<kind>_encoder.safetensors`` (what inference loads) and ``<kind>_vae.safetensors``
    (encoder + decoders), both naming the encoder's tensors id."""
    from radar_repr_ros.models.inference import tensors_id

    enc_tensors = {k: v for k, v in model.encoder.state_dict().items()}
    meta_enc = {**meta, "part": "encoder", "weights_id": tensors_id(enc_tensors)}
    save_weights(out / f"{kind}_encoder.safetensors", enc_tensors, meta_enc)
    save_weights(
        out / f"{kind}_vae.safetensors",
        model.state_dict(),
        {**meta, "part": "vae", "weights_id": meta_enc["weights_id"]},
    )


def run_summary(
    kind: str,
    data: TrainingData,
    state: TrainState,
    procs: Processes,
    clock: _Clock,
    epochs_run: int,
    stop_reason: str,
    state_ids: list,
) -> dict:
    """What ``metrics.json`` records of the run (rank 0 adds ``heldout``)."""
    return {
        "kind": kind,
        "epochs_run": epochs_run,
        "steps": state.step,
        "stop_reason": stop_reason,
        # None without validation frames: no figure may pass for a validation MSE
        "best_val_mse": state.best if len(data.val) else None,
        "kappa": state.geco.kappa,
        "final_lambda": state.geco.lam,
        "train_frames": len(data.train),
        "val_frames": len(data.val),
        "world_size": procs.world,
        "train_frames_per_s": (
            clock.frames_seen / clock.train_time if clock.train_time > 0 else None
        ),
        "wall_minutes": clock.minutes(),
        "threads": torch.get_num_threads(),
        "device": str(procs.device),
        "rank_state_ids": state_ids,
    }


def write_final_outputs(
    out: Path,
    kind: str,
    model,
    data: TrainingData,
    opts: TrainOptions,
    state: TrainState,
    summary: dict,
) -> None:
    """Rank 0, at the end: the weight files, ``metrics.json`` and the final ``curves.png``."""
    from radar_repr_ros.tasks.evaluate import json_safe

    export_weights(out, kind, model, _weights_metadata(kind, data, opts, state.geco, summary))
    (out / "metrics.json").write_text(json.dumps(json_safe(summary), indent=1))
    plot_curves(state.rows, out / "curves.png")


def train_vae(
    kind: str,
    bags: Sequence[str],
    out_dir: str | os.PathLike,
    opts: TrainOptions,
    cache_dir: str | None = None,
    report_bags: Sequence[str] = (),
) -> dict:
    """Train the VAE of ``kind`` on ``bags``; returns the summary written to ``metrics.json``."""
    check_kind(kind)
    _configure_torch(opts.num_threads)
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT_NAME
    previous = check_output_folder(out, resume=opts.resume, overwrite=opts.overwrite)
    ck = _checkpoint_to_resume(ckpt_path, kind) if opts.resume else None
    report_bags = held_out_report_bags(bags, report_bags)  # before any work or write
    procs = start_processes(opts.device)
    if procs.is_main:
        out.mkdir(parents=True, exist_ok=True)
    data = build_training_data(kind, bags, cache_dir, opts.seed, procs)
    model, optim, geco = build_model(kind, data, opts, procs.device)
    state = resume_state(ck, ckpt_path, model, optim) if ck is not None else TrainState(geco)
    if ck is None and procs.is_main and opts.overwrite:
        _remove_files(previous)
    net = _distributed(model, procs)
    loader, sampler = training_loader(data.train, opts, procs)
    csv_path = out / "metrics.csv"
    if procs.is_main:
        _start_metrics_csv(csv_path, opts.resume)
    clock = _Clock()
    bar = _epoch_bar(kind, opts, state.epoch, procs)
    epoch, stop_reason = state.epoch, "epochs"
    for epoch in range(state.epoch, opts.epochs):
        if sampler is not None:
            sampler.set_epoch(epoch)
        hit_max_steps = train_one_epoch(
            net, loader, optim, state, epoch, opts, procs, clock, csv_path, bar
        )
        val = validate_epoch(model, data.val, state, procs.device, opts.peak_weight)
        state.epoch = epoch + 1
        elapsed_min = clock.minutes()
        if procs.is_main:
            save_checkpoint(ckpt_path, model, optim, state, kind)
            plot_curves(state.rows, out / "curves.png")
        bar.update(1)
        bar.set_postfix(val="-" if val is None else f"{val:.2e}", lam=f"{state.geco.lam:.2g}")
        stop = _stop_reason(hit_max_steps, state, elapsed_min, opts)
        if stop:
            stop_reason = stop
            break
    bar.close()
    if state.best_state is not None:
        model.load_state_dict(state.best_state)  # the kept epoch
    state_ids = _rank_state_ids(model, procs)
    summary = run_summary(kind, data, state, procs, clock, epoch + 1, stop_reason, state_ids)
    if procs.is_main:
        summary["heldout"] = heldout_report(
            model, kind, data.params, report_bags, cache_dir, procs.device
        )
        write_final_outputs(out, kind, model, data, opts, state, summary)
    procs.barrier()
    return summary
