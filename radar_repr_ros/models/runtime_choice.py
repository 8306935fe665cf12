"""Which runtime runs an encoder: ``runtime: auto | torch | onnx`` of ``encoder_node``.

``choose_runtime`` decides from the parameters and the files at hand (never importing torch);
``load_runtime_encoder`` loads what it chose: an :class:`~.encoder_runtime.OnnxEncoder` or
torch's :class:`~.inference.Encoder`, both :class:`~.encoder_runtime.EncoderBase`.
"""

from __future__ import annotations

import importlib.util

from radar_repr_ros.models.encoder_runtime import EncoderBase, load_onnx_encoder
from radar_repr_ros.models.paths import check_kind, onnx_path, weights_path
from radar_repr_ros.models.weights import META_KEY, WeightsError

RUNTIMES = ("auto", "torch", "onnx")


def choose_runtime(
    runtime: str, kind: str, weights: str = "", device: str = "cpu"
) -> tuple[str, str, str]:
    """``(runtime, weights, why)``: the runtime that runs encoder ``kind`` and the file it reads.

    ``auto`` picks ONNX Runtime (no torch in the process, ~190 MB less memory, latents within
    ~1e-5 of torch's) when ``weights`` is a ``.onnx`` file, or when ``weights`` is '' (the
    shipped weights), ``device`` is the CPU, onnxruntime is installed and the shipped ONNX export
    of ``kind`` exists; otherwise torch (training's own network, bit-identical to
    ``radar-repr evaluate``).  ``onnx`` with ``weights`` '' reads the shipped export.  ``torch``
    with ``weights`` '' reads the shipped safetensors (returned as '').  ``why`` says why, for the
    node's log.  ValueError for an unknown runtime; the files themselves are checked by the
    loaders."""
    check_kind(kind)
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    shipped = onnx_path(kind)
    if runtime == "torch":
        return "torch", weights, "runtime: torch"
    if runtime == "onnx":
        if weights:
            return "onnx", weights, "runtime: onnx"
        if not shipped.is_file():
            raise WeightsError(
                f"runtime onnx: no shipped ONNX export of {kind}; give weights:=FILE.onnx "
                f"(radar-repr export-onnx {kind} --out FILE.onnx)"
            )
        return "onnx", str(shipped), "runtime: onnx, the shipped export"
    if weights.endswith(".onnx"):
        return "onnx", weights, "auto: weights is an ONNX file"
    if weights:
        return "torch", weights, "auto: weights is a torch (safetensors) file"
    if device != "cpu":
        return "torch", "", f"auto: device {device} runs torch"
    if not shipped.is_file():
        return "torch", "", f"auto: no shipped ONNX export of {kind}"
    if importlib.util.find_spec("onnxruntime") is None:
        return "torch", "", "auto: onnxruntime is not installed"
    return "onnx", str(shipped), "auto: the shipped ONNX export of the shipped weights"


def stored_weights_id(path) -> str:
    """The ``weights_id`` in a safetensors weights file's metadata, without reading its tensors
    ('' when the file or the id is missing)."""
    import json

    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="numpy") as f:
            return str(json.loads((f.metadata() or {}).get(META_KEY, "{}")).get("weights_id", ""))
    except Exception:  # noqa: BLE001 - an unreadable file has no id; its loader says why
        return ""


def load_runtime_encoder(
    runtime: str, kind: str, weights: str = "", *, device: str = "cpu", threads: int = 1
) -> tuple[EncoderBase, str, str]:
    """``(encoder, runtime, why)``: the encoder as :func:`choose_runtime` picks it.

    The shipped ONNX export must be of the shipped encoder (same ``weights_id``): a stale
    export is refused with ``runtime: onnx`` and, with ``auto``, replaced by torch (``why``
    says so).  WeightsError for missing or bad files."""
    chosen, source, why = choose_runtime(runtime, kind, weights, device)
    if chosen == "onnx":
        encoder = load_onnx_encoder(kind, source, threads=threads)
        shipped_id = stored_weights_id(weights_path(kind, "encoder")) if not weights else ""
        if weights or encoder.weights_id == shipped_id:
            return encoder, "onnx", why
        stale = (
            f"the shipped ONNX export {source} is of encoder {encoder.weights_id or '?'}, the "
            f"shipped weights are {shipped_id or '?'} (re-export: radar-repr export-onnx {kind} "
            f"--out {source} --overwrite)"
        )
        if runtime == "onnx":
            raise WeightsError(stale)
        chosen, why = "torch", f"auto: {stale}"
    from radar_repr_ros.models.inference import load_encoder

    return load_encoder(kind, weights or None, device=device), "torch", why
