"""Which runtime runs an encoder: ``runtime: auto | torch | onnx`` of ``encoder_node``.

``choose_runtime`` decides from the parameters and the files at hand (never importing torch);
``load_runtime_encoder`` loads what it chose: an :class:`~.encoder_runtime.OnnxEncoder` or
torch's :class:`~.inference.Encoder`, both :class:`~.encoder_runtime.EncoderBase`.

The ONNX export of a shipped encoder is not shipped (the weights stay under their size budget);
:func:`shipped_export` writes it once into the user cache (``$RADAR_REPR_CACHE``, default
``~/.cache/radar_repr_ros``, under ``onnx/<kind>_<weights_id>.onnx``), from a child process
running ``radar-repr export-onnx``, so that the node's own process never imports torch.  The
file name carries the encoder's id: new shipped weights get a new export, never a stale one.
The cache is checked at every load, not trusted (:func:`load_runtime_encoder`): a file is the
shipped encoder's export only if its initializers are the shipped tensors, exactly.

What torch costs a process, the figure the docstrings quote: ~190 MB of resident memory
(VmRSS after ``import torch`` minus before, in a fresh Python that has imported numpy; torch 2.13
CPU build: +193 MB).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

from radar_repr_ros.models.cache import default_cache_dir
from radar_repr_ros.models.encoder_runtime import EncoderBase, load_onnx_encoder
from radar_repr_ros.models.paths import check_kind, weights_path
from radar_repr_ros.models.weights import META_KEY, WeightsError

RUNTIMES = ("auto", "torch", "onnx")
#: seconds an export may take (torch's import and the export: ~5 s here)
EXPORT_TIMEOUT_S = 300.0


#: The version of the cached exports' layout, in their file names: 2 carries the export record
#: (``encoder_runtime.EXPORT_KEY``), which the load requires; a cache of an older version is
#: then exported again once, beside the old file, rather than refused at every start.
CACHE_FORMAT = 2


def onnx_cache_path(kind: str, weights_id: str) -> Path:
    """Where the ONNX export of encoder ``weights_id`` of ``kind`` lives in the user cache."""
    name = f"{check_kind(kind)}_{weights_id}.v{CACHE_FORMAT}.onnx"
    return default_cache_dir() / "onnx" / name


def shipped_export(kind: str, *, timeout_s: float = EXPORT_TIMEOUT_S) -> tuple[Path | None, str]:
    """``(path, why)``: the ONNX export of the shipped ``kind`` encoder, exported into the user
    cache first when missing (a child process: torch never enters this one); ``(None, why
    not)`` when there is none and it cannot be made."""
    wid = stored_weights_id(weights_path(kind, "encoder"))
    if not wid:
        return None, f"the shipped {kind} encoder has no readable weights id"
    path = onnx_cache_path(kind, wid)
    if path.is_file():
        return path, f"the cached export of the shipped weights, {path}"
    cmd = [sys.executable, "-m", "radar_repr_ros.cli.main", "export-onnx", kind]
    cmd += ["--out", str(path)]
    run, failure = None, None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # cwd: the cache, not ours: `python -m` puts the working directory first on sys.path,
        # and a source checkout there would export its own encoder under the shipped one's id
        run = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout_s, cwd=path.parent
        )
    except (OSError, subprocess.SubprocessError) as exc:
        failure = exc
    # a file in place counts whatever the child's fate: renamed before a timeout stopped the
    # child's own check, or exported first by another process (and this child refused)
    if path.is_file():
        return path, f"the shipped weights, exported once to {path}"
    if run is None:
        return None, f"cannot export the shipped {kind} encoder to {path}: {failure}"
    last = (run.stderr.strip().splitlines() or ["no message"])[-1]
    return None, (
        f"exporting the shipped {kind} encoder to {path} failed (exit {run.returncode}): "
        f"{last[:200]}"
    )


def choose_runtime(
    runtime: str, kind: str, weights: str = "", device: str = "cpu"
) -> tuple[str, str, str]:
    """``(runtime, weights, why)``: the runtime that runs encoder ``kind`` and the file it reads.

    ``auto`` picks ONNX Runtime (no torch in the process, ~190 MB less memory, latents within
    ~1e-5 of torch's) when ``weights`` is a ``.onnx`` file, or when ``weights`` is '' (the
    shipped weights), ``device`` is the CPU and onnxruntime is installed: then it reads the
    shipped encoder's export (:func:`shipped_export`, made on the first start).  Otherwise
    torch (training's own network, bit-identical to ``radar-repr evaluate``).  ``onnx`` with
    ``weights`` '' reads the shipped export too.  ``torch`` with ``weights`` '' reads the
    shipped safetensors (returned as '').  ``why`` says why, for the node's log.  ValueError
    for an unknown runtime, WeightsError when ``onnx`` has no file to read."""
    check_kind(kind)
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if runtime == "torch":
        return "torch", weights, "runtime: torch"
    if runtime == "onnx":
        if weights:
            return "onnx", weights, "runtime: onnx"
        path, why = shipped_export(kind)
        if path is None:
            raise WeightsError(
                f"runtime onnx: {why}; give weights:=FILE.onnx (radar-repr export-onnx {kind} "
                "--out FILE.onnx)"
            )
        return "onnx", str(path), f"runtime: onnx, {why}"
    if weights.endswith(".onnx"):
        return "onnx", weights, "auto: weights is an ONNX file"
    if weights:
        return "torch", weights, "auto: weights is a torch (safetensors) file"
    if device != "cpu":
        return "torch", "", f"auto: device {device} runs torch"
    for module in ("onnxruntime", "onnx"):  # onnx: the load's checks read the graph
        if importlib.util.find_spec(module) is None:
            return "torch", "", f"auto: {module} is not installed"
    path, why = shipped_export(kind)
    if path is None:
        return "torch", "", f"auto: {why}"
    return "onnx", str(path), f"auto: {why}"


def stored_weights_id(path) -> str:
    """The ``weights_id`` in a safetensors weights file's metadata, without reading its tensors
    ('' when the file or the id is missing)."""
    from safetensors import safe_open

    from ..jsonio import load_json

    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = load_json((f.metadata() or {}).get(META_KEY, "{}"), f"{path} metadata")
            return str(meta.get("weights_id", ""))
    except Exception:  # noqa: BLE001 - an unreadable file has no id; its loader says why
        return ""


#: ``why`` of ``auto`` running torch because the cached export was refused (the node warns)
REFUSED = "auto: refused the cached export: "


def load_runtime_encoder(
    runtime: str, kind: str, weights: str = "", *, device: str = "cpu", threads: int = 1
) -> tuple[EncoderBase, str, str]:
    """``(encoder, runtime, why)``: the encoder as :func:`choose_runtime` picks it.

    The export read for the shipped weights must be the export of the shipped encoder, exactly:
    its initializers equal the shipped safetensors' tensors and its graph hashes to the digest
    its export recorded (:func:`~.encoder_runtime.load_onnx_encoder` with ``reference``), and
    its inputs and outputs are the kind's.  A file that is not is refused with ``runtime: onnx``
    (WeightsError) and, with ``auto``, replaced by torch on the shipped safetensors (``why``
    starts with :data:`REFUSED` and says why).  WeightsError for missing or bad files."""
    chosen, source, why = choose_runtime(runtime, kind, weights, device)
    if chosen == "onnx" and weights:
        return load_onnx_encoder(kind, source, threads=threads), "onnx", why
    if chosen == "onnx":  # the export of the shipped weights, from the user cache
        try:
            encoder = load_onnx_encoder(
                kind, source, threads=threads, reference=weights_path(kind, "encoder")
            )
            return encoder, "onnx", why
        except WeightsError as exc:  # a damaged, stale or planted cache file
            problem = f"{exc} (remove {source}: the next start exports it again)"
        if runtime == "onnx":
            raise WeightsError(problem)
        why = REFUSED + problem
    from radar_repr_ros.models.inference import load_encoder

    return load_encoder(kind, weights or None, device=device), "torch", why
