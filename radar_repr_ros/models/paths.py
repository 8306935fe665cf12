"""Where weights live (torch-free, so ``radar-repr evaluate --help`` stays light).

Shipped defaults are package data in ``radar_repr_ros/weights/``: for each model kind
``<kind>_encoder.safetensors`` (encoder weights + JSON metadata in the safetensors header) and
``<kind>_heads.safetensors`` (the downstream MLP heads fitted on that encoder's latent means).
Their ONNX exports are made on demand (:mod:`radar_repr_ros.models.runtime_choice`).
"""

from __future__ import annotations

from pathlib import Path

# Model kinds (Table II order) and their row names live in radar_repr_ros.rows, a module that
# tasks can import without importing models; re-exported here.
from radar_repr_ros.rows import KINDS, ROWS

__all__ = [
    "KINDS",
    "ROWS",
    "PARTS",
    "SHIPPED_DIR",
    "check_kind",
    "weights_path",
    "available_kinds",
]

PARTS: tuple[str, ...] = ("encoder", "heads", "vae")

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "weights"


def check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown model kind {kind!r}; choose one of {', '.join(KINDS)}")
    return kind


def weights_path(kind: str, part: str, weights_dir: str | Path | None = None) -> Path:
    """``<weights_dir or shipped>/<kind>_<part>.safetensors``; ``part`` "encoder", "heads" or
    "vae"."""
    check_kind(kind)
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    return Path(weights_dir or SHIPPED_DIR) / f"{kind}_{part}.safetensors"


def available_kinds(weights_dir: str | Path | None = None) -> list[str]:
    """Kinds with both an encoder and a heads file in ``weights_dir`` (default: shipped)."""
    return [
        k
        for k in KINDS
        if weights_path(k, "encoder", weights_dir).is_file()
        and weights_path(k, "heads", weights_dir).is_file()
    ]
