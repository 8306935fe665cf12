"""Learned radar representations (paper section IV): one VAE per model kind (Table II rows
RDVAE, RAVAE, CVAE, CVAE+FFT, and ours RD+RAVAE, the default: :mod:`radar_repr_ros.rows`),
GECO training, downstream heads and weight I/O.  torch, no rclpy.

Public API (imported lazily, so ``import radar_repr_ros.models.paths`` does not load torch)::

    from radar_repr_ros.models import load_encoder, load_heads, LearnedEstimator, WeightsError
    enc = load_encoder("rd", path=None, config=cfg)   # None -> shipped default
    mean, std = enc.encode(batch)                      # FrameBatch -> (N, 32) float32 each
    heads = load_heads("rd")
    heads.predict(mean)                                # {task: (N,) float64}
    check_heads_match(enc, heads)                      # WeightsError: heads of another encoder
    LearnedEstimator(enc, heads)                       # an Estimator, row "RDVAE" (same check)
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "WeightsError": "radar_repr_ros.models.weights",
    "save_weights": "radar_repr_ros.models.weights",
    "read_weights": "radar_repr_ros.models.weights",
    "config_hash": "radar_repr_ros.models.weights",
    "load_encoder": "radar_repr_ros.models.inference",
    "load_heads": "radar_repr_ros.models.head_runtime",
    "load_vae": "radar_repr_ros.models.inference",
    "Encoder": "radar_repr_ros.models.inference",
    "Heads": "radar_repr_ros.models.head_runtime",
    "LearnedEstimator": "radar_repr_ros.models.inference",
    "check_heads_match": "radar_repr_ros.models.inference",
    "build_vae": "radar_repr_ros.models.networks",
    "KINDS": "radar_repr_ros.models.paths",
    "ROWS": "radar_repr_ros.models.paths",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'radar_repr_ros.models' has no attribute {name!r}")
