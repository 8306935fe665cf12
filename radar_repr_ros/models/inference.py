"""Loading weights for inference: :class:`Encoder`, :class:`Heads`, :class:`LearnedEstimator`.

The encoder node needs only :func:`load_encoder` (FrameBatch -> latent mean / std), the task node
only :func:`load_heads` (latent mean -> task estimates); ``radar-repr evaluate`` chains both as a
:class:`LearnedEstimator`.  Every load validates kind, part, tensor names/shapes and (when a
config is given, and again per batch) the radar-config hash, raising :class:`WeightsError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from radar_repr_ros.models.inputs import encoder_input, first_chirp_pair
from radar_repr_ros.models.paths import ROWS, check_kind, weights_path
from radar_repr_ros.models.weights import (
    WeightsError,
    check_config,
    config_hash,
    load_state,
    read_weights,
    tensors_id,
)
from radar_repr_ros.rows import MAP_INPUTS

__all__ = [
    "Encoder",
    "Heads",
    "LearnedEstimator",
    "check_heads_match",
    "load_encoder",
    "load_heads",
    "load_vae",
    "tensors_id",
    "resolve_device",
]


def resolve_device(device: str = "auto") -> torch.device:
    """ "auto" -> CUDA when available, else CPU; otherwise ``torch.device(device)``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except RuntimeError as exc:
        raise ValueError(f"bad device {device!r}: {exc}") from None


def config_from_meta(meta: dict, path) -> object:
    from radar_repr_ros.config import RadarConfig

    try:
        return RadarConfig.from_dict(meta["config"])
    except (KeyError, ValueError, TypeError) as exc:
        raise WeightsError(
            f"weights file {path} has no usable radar config in its metadata ({exc})"
        ) from None


class Encoder:
    """A frozen encoder: ``encode(batch) -> (mean, std)``, (N, 32) float32 numpy each.

    Ids (16 hex digits of :func:`tensors_id`): ``stored_id`` hashes the tensors of the file as
    loaded (widened to float32); ``weights_id`` is the metadata's id, which
    :func:`load_encoder` checks to equal ``stored_id``; a float16 file (``stored_dtype``; its
    values are checked to be float16 values) also names ``rounded_from``, the id of the float32
    encoder it was rounded from (declared by ``save_weights(fp16=True)``, which the file alone
    cannot prove)."""

    def __init__(
        self,
        kind: str,
        net: torch.nn.Module,
        meta: dict,
        device: torch.device,
        path: str,
        stored_id: str = "",
    ) -> None:
        self.kind = kind
        self.net = net.eval().to(device)
        self.meta = meta
        self.device = device
        self.path = path
        self.latent = int(meta["latent"])
        self.params = meta["preprocessing"]
        self.config_hash = meta["config_hash"]
        self.weights_id = meta.get("weights_id", "")
        #: a float16 encoder: the id of the float32 encoder it was rounded from
        self.rounded_from = meta.get("rounded_from", "")
        self.stored_id = stored_id or tensors_id(self.net.state_dict())
        self.stored_dtype = meta.get("dtype", "float32")
        self._checked_configs: set[int] = set()

    @property
    def needs(self) -> frozenset[str]:
        return frozenset(MAP_INPUTS[self.kind]) or frozenset({"cubes"})

    @property
    def name(self) -> str:
        return ROWS[self.kind]

    def inputs(self, batch) -> np.ndarray:
        """Network input of a FrameBatch, numpy (N, 1, R, C) or (N, 2, V, S)."""
        if id(batch.config) not in self._checked_configs:
            check_config(self.meta, batch.config, self.path)
            self._checked_configs.add(id(batch.config))
        if MAP_INPUTS[self.kind]:
            batch.require(self.needs, self.name)
            return encoder_input(self.kind, self.params, rd=batch.rd, ra=batch.ra)
        batch.require(self.needs, self.name)
        return encoder_input(self.kind, self.params, pair=first_chirp_pair(batch.cubes))

    @torch.no_grad()
    def encode_inputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and std (N, latent) float32 of network inputs (N, ...).

        Frame by frame on purpose: conv and GEMM kernels pick different blockings for different
        batch sizes, so a batch-16 pass differs from the live node's batch-1 pass by ~1e-5.
        One frame at a time keeps the offline ``evaluate`` bit-identical to the graph."""
        xt = torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device)
        if len(xt) == 0:
            empty = np.zeros((0, self.latent), np.float32)
            return empty, empty.copy()
        outs = [self.net(xt[i : i + 1]) for i in range(len(xt))]
        mean = torch.cat([m for m, _ in outs]).cpu().numpy()
        std = torch.cat([s for _, s in outs]).cpu().numpy()
        return mean, std

    def encode(self, batch) -> tuple[np.ndarray, np.ndarray]:
        return self.encode_inputs(self.inputs(batch))


class Heads:
    """Fitted task heads: ``predict(mean (N, 32)) -> {task: (N,) float64}``."""

    def __init__(self, kind: str, net, meta: dict, path: str) -> None:
        self.kind = kind
        self.net = net.eval()
        self.meta = meta
        self.path = path
        self.tasks = tuple(meta["tasks"])
        self.encoder_id = meta.get("encoder_id", "")

    @torch.no_grad()
    def predict(self, mean: np.ndarray) -> dict[str, np.ndarray]:
        z = torch.from_numpy(np.ascontiguousarray(mean, np.float32))
        if z.ndim != 2 or z.shape[1] != int(self.meta["latent"]):
            raise ValueError(
                f"heads need latents of shape (N, {self.meta['latent']}), got {tuple(z.shape)}"
            )
        # one latent at a time, as the task node sees them (batch-size independent numbers)
        rows = [self.net(z[i : i + 1]) for i in range(len(z))]
        return {
            t: (torch.cat([r[t] for r in rows]) if rows else z.new_zeros(0)).double().numpy()
            for t in self.tasks
        }


def check_heads_match(encoder: Encoder, heads: Heads) -> None:
    """WeightsError unless ``heads`` were fitted on ``encoder``: the same kind, and the heads'
    ``encoder_id`` is the hash of the encoder's stored tensors (``stored_id``) or, for a float16
    encoder, the id of the float32 encoder it was rounded from (``rounded_from``: the shipped
    set, whose heads were fitted on the float32 encoder).  Heads without an ``encoder_id``
    pass."""
    if encoder.kind != heads.kind:
        raise WeightsError(
            f"heads {heads.path} are for kind {heads.kind!r}, the encoder is {encoder.kind!r}"
        )
    if not heads.encoder_id:
        return
    fp16 = encoder.stored_dtype == "float16"
    if heads.encoder_id == encoder.stored_id or (
        fp16 and encoder.rounded_from and heads.encoder_id == encoder.rounded_from
    ):
        return
    lineage = (
        f", rounded to float16 from {encoder.rounded_from or 'an unrecorded encoder'}"
        if fp16
        else ""
    )
    raise WeightsError(
        f"heads {heads.path} were fitted on encoder {heads.encoder_id}, not on "
        f"{encoder.path} (stored tensors {encoder.stored_id}{lineage})"
    )


class LearnedEstimator:
    """Encoder + heads as a :class:`radar_repr_ros.tasks.estimators.Estimator` (row "RDVAE"
    etc.)."""

    def __init__(self, encoder: Encoder, heads: Heads) -> None:
        check_heads_match(encoder, heads)
        self.encoder = encoder
        self.heads = heads
        self.name = encoder.name
        self.needs = encoder.needs

    def estimate(self, batch) -> dict[str, np.ndarray]:
        mean, _std = self.encoder.encode(batch)
        return self.heads.predict(mean)


def _path(kind: str, part: str, path) -> Path:
    return Path(path) if path is not None else weights_path(kind, part)


def load_encoder(kind: str, path=None, config=None, device: str = "cpu") -> Encoder:
    """Encoder of ``kind`` from ``path`` (None: the shipped default).  ``config`` (optional) must
    match the training config's hash."""
    from radar_repr_ros.models.networks import build_encoder

    check_kind(kind)
    p = _path(kind, "encoder", path)
    tensors, meta = read_weights(p, kind=kind, part="encoder")
    cfg = config_from_meta(meta, p)
    if meta.get("config_hash") != config_hash(cfg):
        raise WeightsError(f"weights file {p}: metadata config does not match its config_hash")
    if config is not None:
        check_config(meta, config, p)
    net = build_encoder(kind, cfg, int(meta.get("latent", 32)))
    load_state(net, tensors, p)
    stored_id = tensors_id(tensors)
    if meta.get("dtype") == "float16" and not all(
        torch.equal(t, t.half().float()) for t in tensors.values() if t.is_floating_point()
    ):
        raise WeightsError(
            f"weights file {p}: its metadata says float16 but its tensors are not float16 values"
        )
    if meta.get("weights_id") not in (None, "", stored_id):
        raise WeightsError(
            f"weights file {p}: its tensors hash to {stored_id}, its metadata claims weights_id "
            f"{meta['weights_id']} (edited or corrupt)"
        )
    return Encoder(kind, net, meta, resolve_device(device), str(p), stored_id)


def load_heads(kind: str, path=None) -> Heads:
    """Task heads of ``kind`` from ``path`` (None: the shipped default)."""
    from radar_repr_ros.models.heads import HeadSet

    check_kind(kind)
    p = _path(kind, "heads", path)
    tensors, meta = read_weights(p, kind=kind, part="heads")
    tasks = meta.get("tasks")
    if not isinstance(tasks, list) or not tasks:
        raise WeightsError(f"weights file {p} lists no tasks")
    net = HeadSet(tasks, int(meta.get("latent", 32)))
    load_state(net, tensors, p)
    return Heads(kind, net, meta, str(p))


def load_vae(kind: str, path, config=None, device: str = "cpu"):
    """Full VAE (encoder + decoders) from a ``vae`` file; returns ``(model, meta)``."""
    from radar_repr_ros.models.networks import build_vae

    check_kind(kind)
    tensors, meta = read_weights(path, kind=kind, part="vae")
    cfg = config_from_meta(meta, path)
    if config is not None:
        check_config(meta, config, path)
    net = build_vae(kind, cfg, int(meta.get("latent", 32)))
    load_state(net, tensors, path)
    return net.to(resolve_device(device)).eval(), meta
