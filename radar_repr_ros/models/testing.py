"""Helpers for tests (ours and the nodes'): weights files without any training.

    from radar_repr_ros.models.testing import tiny_weights
    enc_path, heads_path = tiny_weights(tmp_path, "rd")              # Table I config
    enc_path, heads_path = tiny_weights(tmp_path, "rd", config=cfg)  # any RadarConfig

The encoder is the paper's architecture with seeded random weights; the heads cover ``tasks``
(default all four).  Both files are valid in every respect (kind, shapes, config hash, encoder
id), so ``load_encoder(kind, enc_path)`` / ``load_heads(kind, heads_path)`` accept them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from radar_repr_ros.tasks.ground_truth import TASKS


def tiny_weights(
    tmpdir,
    kind: str,
    config=None,
    tasks: Sequence[str] = TASKS,
    seed: int = 0,
    fp16: bool = False,
    architecture: dict | None = None,
) -> tuple[Path, Path]:
    """Write ``<tmpdir>/<kind>_encoder.safetensors`` and ``<kind>_heads.safetensors``; return both
    paths.  ``architecture``: network options (default the paper's)."""
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.models.heads import HeadSet
    from radar_repr_ros.models.inference import tensors_id
    from radar_repr_ros.models.inputs import default_params
    from radar_repr_ros.models.networks import LATENT, build_encoder, check_architecture
    from radar_repr_ros.models.paths import weights_path
    from radar_repr_ros.models.weights import config_hash, save_weights

    cfg = config if config is not None else RadarConfig()
    torch.manual_seed(seed)
    arch = check_architecture(kind, architecture)
    enc = build_encoder(kind, cfg, architecture=arch)
    tensors = enc.state_dict()
    meta = {
        "kind": kind,
        "part": "encoder",
        "latent": LATENT,
        "architecture": arch,
        "config": cfg.to_dict(),
        "config_hash": config_hash(cfg),
        "preprocessing": default_params(kind, cfg),
        "code_revision": "test",
        "training": {"note": "untrained test weights (tiny_weights)"},
        "weights_id": tensors_id(tensors),
    }
    enc_path = save_weights(weights_path(kind, "encoder", tmpdir), tensors, meta, fp16=fp16)
    heads = HeadSet(list(tasks), LATENT)
    heads_meta = {
        "kind": kind,
        "part": "heads",
        "latent": LATENT,
        "tasks": list(tasks),
        "encoder_id": meta["weights_id"],
        "config_hash": meta["config_hash"],
        "code_revision": "test",
    }
    heads_path = save_weights(
        weights_path(kind, "heads", tmpdir), heads.state_dict(), heads_meta, fp16=fp16
    )
    return enc_path, heads_path
