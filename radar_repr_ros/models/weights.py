"""Weight files: safetensors tensors + JSON metadata in the safetensors header.

One file per part (``encoder``, ``heads``, ``vae``).  The header's ``__metadata__`` holds one key,
``radar_repr``, a JSON object::

    {"format": 1, "kind": "rd", "part": "encoder", "latent": 32,
     "config_hash": "…16 hex…", "config": {RadarConfig fields},
     "preprocessing": {"rd_scaling": {...}, "ra_scaling": {...}, "chirp": {...}},
     "training": {bags, frames, seeds, simulator recipe and physics version, epochs, …},
     "code_revision": "git rev-parse HEAD (+dirty)", "dtype": "float32" | "float16", ...}

Reading validates the metadata (kind, part, format) and, in :func:`load_state`, every tensor's
name and shape against the freshly built module; a mismatch raises :class:`WeightsError` (a
ValueError, so the CLI prints one line).  Tensors may be stored as float16 and are widened to
float32 on load.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from radar_repr_ros.jsonio import JSONInputError, load_json
from radar_repr_ros.outputs import atomic_output

FORMAT = 1
META_KEY = "radar_repr"


class WeightsError(ValueError):
    """A weights file that cannot be used: unreadable, wrong kind/part, shape or config
    mismatch."""


def exception_reason(exc: BaseException) -> str:
    """The first line of an exception's message (its type name when the message is empty), for
    the parenthesis of a one-line error."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def config_hash(config) -> str:
    """16 hex digits of SHA-256 over the config's sorted JSON (every field that shapes the
    data)."""
    text = json.dumps(config.to_dict(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def code_revision() -> str:
    """``git rev-parse HEAD`` of the source tree (``+dirty`` with local changes), or "unknown"."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def tensors_id(tensors) -> str:
    """16 hex digits identifying a set of tensors (heads record the id of their encoder)."""
    import torch

    h = hashlib.sha256()
    for name in sorted(tensors):
        h.update(name.encode())
        h.update(tensors[name].detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def save_weights(
    path: str | os.PathLike,
    tensors: Mapping[str, Any],
    meta: Mapping[str, Any],
    *,
    fp16: bool = False,
) -> Path:
    """Write ``tensors`` (name -> torch tensor) and ``meta`` atomically (temp file + rename).

    ``fp16``: floating tensors are stored as float16; the metadata's ``weights_id`` then
    becomes the hash of the stored (rounded) tensors, and the id it had (the float32 source,
    on which heads were fitted) moves to ``rounded_from``: every ``weights_id`` is a true hash
    of its file's tensors."""
    import torch
    from safetensors.torch import save_file

    path = Path(path)
    out = {}
    for name, t in tensors.items():
        t = t.detach().to("cpu").contiguous()
        if fp16 and t.is_floating_point():
            t = t.to(torch.float16)
        out[name] = t
    full = dict(meta)
    full.setdefault("format", FORMAT)
    full["dtype"] = "float16" if fp16 else "float32"
    if fp16 and "weights_id" in full:
        full.setdefault("rounded_from", full["weights_id"])  # kept when re-saving a float16 file
        full["weights_id"] = tensors_id(out)
    with atomic_output(path) as tmp:
        save_file(
            out, str(tmp), metadata={META_KEY: json.dumps(full, sort_keys=True, default=str)}
        )
    return path


def read_weights(
    path: str | os.PathLike,
    *,
    kind: str | None = None,
    part: str | None = None,
    framework: str = "pt",
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(tensors as float32 torch tensors, metadata)`` of a weights file, checked for
    kind/part; ``framework="numpy"``: float32 numpy arrays, and torch is not imported (the
    task node's heads, :mod:`radar_repr_ros.models.head_runtime`)."""
    from safetensors import safe_open

    if framework not in ("pt", "numpy"):
        raise ValueError(f"framework must be 'pt' or 'numpy', got {framework!r}")
    path = Path(path)
    if not path.exists():
        raise WeightsError(f"weights file {path} does not exist")
    if not path.is_file():  # /dev/null, a FIFO, a directory: never opened (a FIFO would block)
        raise WeightsError(
            f"weights file {path} is not a safetensors weights file (not a regular file)"
        )
    try:
        with safe_open(str(path), framework=framework) as f:
            raw_meta = (f.metadata() or {}).get(META_KEY)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (
        Exception
    ) as exc:  # safetensors raises its own error types for truncated / corrupt files
        raise WeightsError(
            f"weights file {path} is not a readable safetensors weights file "
            f"({exception_reason(exc)})"
        ) from None
    meta = parse_meta(raw_meta, f"weights file {path}", kind=kind, part=part)
    if framework == "numpy":
        import numpy as np

        arrays = {
            k: (v.astype(np.float32) if np.issubdtype(v.dtype, np.floating) else v)
            for k, v in tensors.items()
        }
        return arrays, meta
    import torch

    tensors = {
        k: (v.to(torch.float32) if v.is_floating_point() else v) for k, v in tensors.items()
    }
    return tensors, meta


def parse_meta(
    raw: str | None,
    what: str,
    *,
    kind: str | None = None,
    part: str | None = None,
    missing_hint: str = "not a radar_repr_ros weights file",
) -> dict[str, Any]:
    """The metadata dict of a weights file (``what``: "weights file PATH", "ONNX encoder
    PATH"), checked for format, kind and part; WeightsError naming ``what`` otherwise
    (``missing_hint`` ends the message for a file without any)."""
    if raw is None:
        raise WeightsError(f"{what} has no '{META_KEY}' metadata: {missing_hint}")
    try:
        meta = load_json(raw, f"{what} metadata", expect=None)
    except JSONInputError as exc:
        raise WeightsError(str(exc)) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise WeightsError(
            f"{what} has metadata format "
            f"{meta.get('format') if isinstance(meta, dict) else '?'}, "
            f"this code reads format {FORMAT}"
        )
    if kind is not None and meta.get("kind") != kind:
        raise WeightsError(f"{what} holds kind {meta.get('kind')!r}, expected {kind!r}")
    if part is not None and meta.get("part") != part:
        raise WeightsError(f"{what} holds part {meta.get('part')!r}, expected {part!r}")
    return meta


def check_names(expected, found, path: str | os.PathLike, what: str = "the network") -> None:
    """WeightsError unless the stored tensor names ``found`` are exactly ``expected``."""
    missing = sorted(set(expected) - set(found))
    extra = sorted(set(found) - set(expected))
    if missing or extra:
        raise WeightsError(
            f"weights file {path} does not match {what}: missing {missing[:3]}, "
            f"unexpected {extra[:3]}"
        )


def load_state(module, tensors: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Load ``tensors`` into ``module``, requiring exactly its parameter names and shapes."""
    expected = module.state_dict()
    check_names(expected, tensors, path)
    for name, t in expected.items():
        if tuple(tensors[name].shape) != tuple(t.shape):
            raise WeightsError(
                f"weights file {path}: tensor {name} has shape {tuple(tensors[name].shape)}, "
                f"the network needs {tuple(t.shape)}"
            )
    module.load_state_dict(dict(tensors), strict=True)


def config_from_meta(meta: Mapping[str, Any], path, what: str = "weights file") -> Any:
    """The RadarConfig a weights file was trained for (WeightsError when its metadata has none
    that parses; ``what`` names the kind of file in the message)."""
    from radar_repr_ros.config import RadarConfig

    try:
        return RadarConfig.from_dict(meta["config"])
    except (KeyError, ValueError, TypeError) as exc:
        raise WeightsError(
            f"{what} {path} has no usable radar config in its metadata ({exc})"
        ) from None


def checked_config(meta: Mapping[str, Any], path, config=None, what: str = "weights file") -> Any:
    """An encoder's RadarConfig from its metadata, checked to hash to the metadata's
    ``config_hash`` and, when ``config`` is given, to be that config (the safetensors and the
    ONNX encoders alike)."""
    cfg = config_from_meta(meta, path, what)
    if meta.get("config_hash") != config_hash(cfg):
        raise WeightsError(f"{what} {path}: metadata config does not match its config_hash")
    if config is not None:
        check_config(meta, config, path)
    return cfg


_WARNED_CONFIGS: set[tuple[str, str]] = set()  # (weights file, data config hash) warned once


def _field_changes(trained, config, names) -> str:
    return ", ".join(f"{n} {getattr(trained, n)!r} -> {getattr(config, n)!r}" for n in names)


def check_config(meta: Mapping[str, Any], config, path: str | os.PathLike) -> None:
    """WeightsError when the weights were trained for a radar configuration whose maps differ
    from the data's (a field of :data:`radar_repr_ros.config.MAP_FIELDS`); a difference in the
    other fields (noise figure, TX power, temperature...) is one warning per file and config."""
    from radar_repr_ros.config import MAP_FIELDS

    want = config_hash(config)
    have = meta.get("config_hash")
    if have == want:
        return
    try:
        trained = config_from_meta(meta, path)
    except WeightsError:
        raise WeightsError(
            f"weights file {path} was trained for radar config {have}, the data has config "
            f"{want} (and the file's metadata holds no radar config to compare)"
        ) from None
    names = [f.name for f in dataclasses.fields(trained) if f.name != "extra"]
    changed = [n for n in names if getattr(trained, n) != getattr(config, n)]
    maps = [n for n in changed if n in MAP_FIELDS]
    if maps:
        raise WeightsError(
            f"weights file {path} was trained for radar config {have}, the data has config "
            f"{want}: the maps differ ({_field_changes(trained, config, maps)})"
        )
    key = (str(path), want)
    if key not in _WARNED_CONFIGS:
        _WARNED_CONFIGS.add(key)
        others = _field_changes(trained, config, changed) if changed else "extra"
        warnings.warn(
            f"weights file {path} was trained for radar config {have}; the data's config "
            f"{want} differs only where the maps' axes do not ({others}): the weights run, "
            "their figures may shift",
            stacklevel=2,
        )
