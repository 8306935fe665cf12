"""Loading weights for inference: :class:`Encoder`, :class:`Heads`, :class:`LearnedEstimator`.

The encoder node needs only :func:`load_encoder` (FrameBatch -> latent mean / std), the task node
only :func:`load_heads` (latent mean -> task estimates; numpy, no torch:
:mod:`radar_repr_ros.models.head_runtime`, re-exported here); ``radar-repr evaluate`` chains
both as a :class:`LearnedEstimator`.  Every load validates kind, part, tensor names/shapes and
(when a config is given, and again per batch) the radar-config hash, raising
:class:`WeightsError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from radar_repr_ros.models.encoder_runtime import EncoderBase
from radar_repr_ros.models.head_runtime import Heads, load_heads
from radar_repr_ros.models.paths import check_kind, weights_path
from radar_repr_ros.models.weights import (
    WeightsError,
    check_config,
    checked_config,
    config_from_meta,
    load_state,
    read_weights,
    tensors_id,
)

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
    """ "auto" -> CUDA when available, else CPU; otherwise ``torch.device(device)``, checked to
    be usable here: ValueError (one sentence) for a CUDA device that this torch build or this
    machine lacks (torch itself raises an AssertionError on the first tensor moved there)."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        chosen = torch.device(device)
    except RuntimeError as exc:
        raise ValueError(f"bad device {device!r}: {exc}") from None
    if chosen.type == "cuda":
        if not torch.backends.cuda.is_built():
            raise ValueError(
                f"device {device!r}: no CUDA in this torch build (torch {torch.__version__}); "
                "use device cpu or auto"
            )
        count = torch.cuda.device_count()
        if count == 0:
            raise ValueError(f"device {device!r}: this torch has CUDA but sees no CUDA device")
        if chosen.index is not None and chosen.index >= count:
            raise ValueError(f"device {device!r}: this machine has {count} CUDA device(s)")
    return chosen


class Encoder(EncoderBase):
    """A frozen encoder run by torch (training's own network): ``encode(batch) -> (mean,
    std)``, (N, 32) float32 numpy each; ids and checks as :class:`EncoderBase` says.
    ``stored_id`` defaults to the hash of the network's tensors; :func:`load_encoder` checks
    that it equals the metadata's ``weights_id``."""

    def __init__(
        self,
        kind: str,
        net: torch.nn.Module,
        meta: dict,
        device: torch.device,
        path: str,
        stored_id: str = "",
    ) -> None:
        self.net = net.eval().to(device)
        self.device = device
        super().__init__(kind, meta, path, stored_id or tensors_id(self.net.state_dict()))

    @torch.no_grad()
    def _run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, std = self.net(torch.from_numpy(x).to(self.device))
        return mean.cpu().numpy(), std.cpu().numpy()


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


def stored_architecture(kind: str, meta: dict, path) -> dict:
    """The network options a weights file records (none recorded: the paper's networks)."""
    from radar_repr_ros.models.networks import check_architecture

    try:
        return check_architecture(kind, meta.get("architecture"))
    except (TypeError, ValueError) as exc:
        raise WeightsError(
            f"weights file {path}: its architecture metadata is unusable ({exc})"
        ) from None


def load_encoder(kind: str, path=None, config=None, device: str = "cpu") -> Encoder:
    """Encoder of ``kind`` from ``path`` (None: the shipped default).  ``config`` (optional) must
    match the training config's hash."""
    from radar_repr_ros.models.networks import build_encoder

    check_kind(kind)
    p = _path(kind, "encoder", path)
    tensors, meta = read_weights(p, kind=kind, part="encoder")
    cfg = checked_config(meta, p, config)
    net = build_encoder(kind, cfg, int(meta.get("latent", 32)), stored_architecture(kind, meta, p))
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


def load_vae(kind: str, path, config=None, device: str = "cpu"):
    """Full VAE (encoder + decoders) from a ``vae`` file; returns ``(model, meta)``."""
    from radar_repr_ros.models.networks import build_vae

    check_kind(kind)
    tensors, meta = read_weights(path, kind=kind, part="vae")
    cfg = config_from_meta(meta, path)
    if config is not None:
        check_config(meta, config, path)
    net = build_vae(kind, cfg, int(meta.get("latent", 32)), stored_architecture(kind, meta, path))
    load_state(net, tensors, path)
    return net.to(resolve_device(device)).eval(), meta
