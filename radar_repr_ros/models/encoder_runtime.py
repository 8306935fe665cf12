"""Encoders at inference time without torch: the part every runtime shares, and ONNX Runtime.

:class:`EncoderBase` is the encoder as a node and ``radar-repr evaluate`` see it: metadata,
ids, the radar-config check, the network input of a :class:`~radar_repr_ros.tasks.estimators.
FrameBatch` (:mod:`.inputs`), and the frame-by-frame loop.  A runtime supplies one primitive,
``_run(x) -> (mean, std)`` for one frame: torch in :class:`radar_repr_ros.models.inference.
Encoder` (the default, training's own network), ONNX Runtime in :class:`OnnxEncoder` (a
``radar-repr export-onnx`` file; about 200 MB less resident memory in the encoder node than
torch, and within ~1e-5 of it).

``load_onnx_encoder(kind, path, config=None) -> OnnxEncoder``.  Which runtime a node runs:
:mod:`.runtime_choice`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar_repr_ros.models.inputs import encoder_input, first_chirp_pair
from radar_repr_ros.models.paths import ROWS, check_kind
from radar_repr_ros.models.weights import (
    META_KEY,
    WeightsError,
    check_config,
    checked_config,
    parse_meta,
)
from radar_repr_ros.rows import MAP_INPUTS


class EncoderBase:
    """A frozen encoder: ``encode(batch) -> (mean, std)``, (N, latent) float32 numpy each.

    Ids (16 hex digits of :func:`~radar_repr_ros.models.weights.tensors_id`): ``stored_id``
    hashes the tensors as loaded; ``weights_id`` is the metadata's id; a float16 file
    (``stored_dtype``) also names ``rounded_from``, the id of the float32 encoder it was
    rounded from.  Subclasses implement :meth:`_run`."""

    def __init__(self, kind: str, meta: dict, path: str, stored_id: str) -> None:
        self.kind = kind
        self.meta = meta
        self.path = path
        self.latent = int(meta["latent"])
        self.params = meta["preprocessing"]
        self.config_hash = meta["config_hash"]
        self.weights_id = meta.get("weights_id", "")
        #: a float16 encoder: the id of the float32 encoder it was rounded from
        self.rounded_from = meta.get("rounded_from", "")
        self.stored_id = stored_id
        self.stored_dtype = meta.get("dtype", "float32")
        self._checked_configs: set[int] = set()

    @property
    def needs(self) -> frozenset[str]:
        return frozenset(MAP_INPUTS[self.kind]) or frozenset({"cubes"})

    @property
    def name(self) -> str:
        """The Table II row: the kind's, with "+FT" for a fine-tuned encoder (radar-repr
        finetune), which never stands in for the unsupervised row."""
        return ROWS[self.kind] + ("+FT" if self.meta.get("finetuned") else "")

    def inputs(self, batch) -> np.ndarray:
        """Network input of a FrameBatch, numpy (N, 1, R, C), (N, 2, R, C) or (N, 2, V, S)."""
        if id(batch.config) not in self._checked_configs:
            check_config(self.meta, batch.config, self.path)
            self._checked_configs.add(id(batch.config))
        batch.require(self.needs, self.name)
        if MAP_INPUTS[self.kind]:
            return encoder_input(self.kind, self.params, rd=batch.rd, ra=batch.ra)
        return encoder_input(self.kind, self.params, pair=first_chirp_pair(batch.cubes))

    def _run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and std (1, latent) of one frame's network input ``x`` (1, ...) float32."""
        raise NotImplementedError

    def encode_inputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and std (N, latent) float32 of network inputs (N, ...).

        Frame by frame on purpose: conv and GEMM kernels pick different blockings for different
        batch sizes, so a batch-16 pass differs from the live node's batch-1 pass by ~1e-5.
        One frame at a time keeps the offline ``evaluate`` bit-identical to the graph."""
        x = np.ascontiguousarray(x, np.float32)
        if len(x) == 0:
            empty = np.zeros((0, self.latent), np.float32)
            return empty, empty.copy()
        outs = [self._run(x[i : i + 1]) for i in range(len(x))]
        mean = np.concatenate([m for m, _ in outs]).astype(np.float32, copy=False)
        std = np.concatenate([s for _, s in outs]).astype(np.float32, copy=False)
        return mean, std

    def encode(self, batch) -> tuple[np.ndarray, np.ndarray]:
        return self.encode_inputs(self.inputs(batch))


class OnnxEncoder(EncoderBase):
    """An exported encoder run by ONNX Runtime on the CPU, ``threads`` intra-op threads."""

    def __init__(self, kind: str, session, meta: dict, path: str) -> None:
        super().__init__(kind, meta, path, stored_id=meta.get("weights_id", ""))
        self.session = session

    def _run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, std = self.session.run(["mean", "std"], {"input": x})
        return mean, std


def load_onnx_encoder(kind: str, path, config=None, threads: int = 1) -> OnnxEncoder:
    """An ONNX encoder written by ``radar-repr export-onnx`` (its metadata names the source
    weights, their radar config and preprocessing); WeightsError for a file that is missing,
    unreadable, of another kind, or without that metadata."""
    check_kind(kind)
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f"ONNX encoder {p} does not exist (radar-repr export-onnx {kind})")
    try:
        import onnxruntime as ort
    except ImportError:
        raise WeightsError("runtime onnx needs onnxruntime (pip install onnxruntime)") from None
    options = ort.SessionOptions()
    if threads > 0:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(str(p), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own error types
        raise WeightsError(f"ONNX encoder {p} cannot be loaded: {str(exc)[:200]}") from None
    raw = session.get_modelmeta().custom_metadata_map.get(META_KEY)
    what = "ONNX encoder"
    hint = "export it with radar-repr export-onnx"
    meta = parse_meta(raw, f"{what} {p}", kind=kind, part="encoder", missing_hint=hint)
    checked_config(meta, p, config, what)
    return OnnxEncoder(kind, session, meta, str(p))
