"""Encoders at inference time without torch: the part every runtime shares, and ONNX Runtime.

:class:`EncoderBase` is the encoder as a node and ``radar-repr evaluate`` see it: metadata,
ids, the radar-config check, the network input of a :class:`~radar_repr_ros.tasks.estimators.
FrameBatch` (:mod:`.inputs`), and the frame-by-frame loop.  A runtime supplies one primitive,
``_run(x) -> (mean, std)`` for one frame: torch in :class:`radar_repr_ros.models.inference.
Encoder` (the default, training's own network), ONNX Runtime in :class:`OnnxEncoder` (a
``radar-repr export-onnx`` file; about 190 MB less resident memory in the encoder node than
torch, and within ~1e-5 of it).

``load_onnx_encoder(kind, path, config=None) -> OnnxEncoder``.  Which runtime a node runs:
:mod:`.runtime_choice`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from radar_repr_ros.models.inputs import encoder_input, first_chirp_pair
from radar_repr_ros.models.paths import ROWS, check_kind
from radar_repr_ros.models.weights import (
    META_KEY,
    WeightsError,
    check_config,
    checked_config,
    exception_reason,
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


#: ONNX metadata key of the export record, ``{"weights_id": ..., "graph_sha256": ...}``: the
#: source encoder's id and :func:`graph_digest` of the graph as exported (``export_onnx``)
EXPORT_KEY = "radar_repr_export"
#: The name of a float16 initializer: its float32 name (that of the network's tensor, which the
#: Cast in front of it outputs) plus this suffix (``export._store_float16``)
FLOAT16_SUFFIX = "__float16"


def graph_digest(model) -> str:
    """SHA-256 (64 hex digits) of an ONNX model's graph: the graph serialized without its
    initializers (nodes, attributes, constants, inputs, outputs), then each initializer in the
    order of their names, as name, dtype, shape and value bytes.  The model's metadata is not
    hashed: the export stores the digest there (:data:`EXPORT_KEY`)."""
    import hashlib

    from onnx import GraphProto, numpy_helper

    h = hashlib.sha256()
    skeleton = GraphProto()
    skeleton.CopyFrom(model.graph)
    del skeleton.initializer[:]
    h.update(skeleton.SerializeToString(deterministic=True))
    for init in sorted(model.graph.initializer, key=lambda i: i.name):
        values = np.ascontiguousarray(numpy_helper.to_array(init))
        h.update(f"{init.name}\0{values.dtype.str}\0{values.shape}\0".encode())
        h.update(values.tobytes())
    return h.hexdigest()


def export_record(model, weights_id: str) -> str:
    """The JSON text of the export record (:data:`EXPORT_KEY`) of ``model`` as it is now."""
    return json.dumps({"weights_id": weights_id, "graph_sha256": graph_digest(model)})


def load_onnx_encoder(
    kind: str, path, config=None, threads: int = 1, *, reference=None
) -> OnnxEncoder:
    """An ONNX encoder written by ``radar-repr export-onnx`` (its metadata names the source
    weights, their radar config and preprocessing); WeightsError for a file that is missing,
    not a regular file, unreadable, of another kind, without that metadata, whose graph does
    not take and give what an encoder of ``kind`` does (:func:`check_signature`), or whose
    graph differs from the digest its export recorded (:data:`EXPORT_KEY`; files exported
    before the record existed have none and pass).

    ``reference``: a safetensors encoder file (the shipped weights) that the file must be the
    export of: the export record is then required, the ids must agree and every initializer
    must equal that file's tensor exactly (:func:`check_initializers`).  The file is read once
    and every check and ONNX Runtime see the same bytes."""
    check_kind(kind)
    p = Path(path)
    if not p.exists():
        raise WeightsError(f"ONNX encoder {p} does not exist (radar-repr export-onnx {kind})")
    if not p.is_file():
        raise WeightsError(f"ONNX encoder {p} is not an ONNX file (not a regular file)")
    try:
        import onnx
        import onnxruntime as ort
    except ImportError:
        raise WeightsError(
            "runtime onnx needs onnx and onnxruntime (pip install onnx onnxruntime)"
        ) from None
    what = "ONNX encoder"
    data = p.read_bytes()
    try:
        model = onnx.load_from_string(data)
    except Exception as exc:  # noqa: BLE001 - protobuf raises its own error types
        raise WeightsError(
            f"{what} {p} cannot be loaded: not an ONNX file ({exception_reason(exc)[:200]})"
        ) from None
    props = {entry.key: entry.value for entry in model.metadata_props}
    hint = "export it with radar-repr export-onnx"
    meta = parse_meta(
        props.get(META_KEY), f"{what} {p}", kind=kind, part="encoder", missing_hint=hint
    )
    cfg = checked_config(meta, p, config, what)
    _check_export_record(model, props.get(EXPORT_KEY), meta, p, required=reference is not None)
    if reference is not None:
        check_initializers(model, meta, reference, p)
    del model  # ONNX Runtime parses the bytes itself
    options = ort.SessionOptions()
    if threads > 0:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own error types
        raise WeightsError(f"{what} {p} cannot be loaded: {str(exc)[:200]}") from None
    check_signature(session, kind, cfg, int(meta["latent"]), p)
    return OnnxEncoder(kind, session, meta, str(p))


def _check_export_record(model, raw: str | None, meta: dict, path, *, required: bool) -> None:
    """WeightsError unless the export record ``raw`` names the metadata's encoder and the graph
    still hashes to its digest (an edit that kept the metadata: zeroed weights, a replaced
    graph); no record passes unless ``required``."""
    where = f"ONNX encoder {path}"
    if raw is None:
        if required:
            raise WeightsError(
                f"{where} has no export record ('{EXPORT_KEY}' metadata): not written by "
                "this version's radar-repr export-onnx"
            )
        return
    from radar_repr_ros.jsonio import JSONInputError, load_json

    try:
        record = load_json(raw, "export record", max_bytes=64 * 1024)
        weights_id, digest = str(record["weights_id"]), str(record["graph_sha256"])
    except (JSONInputError, KeyError) as exc:
        raise WeightsError(f"{where} has an unreadable export record ({exc})") from None
    if weights_id != meta.get("weights_id", ""):
        raise WeightsError(
            f"{where}: its export record is of encoder {weights_id or '?'}, its metadata of "
            f"{meta.get('weights_id') or '?'}"
        )
    if any(init.data_location == init.EXTERNAL for init in model.graph.initializer):
        raise WeightsError(f"{where} keeps tensors outside the file: not an encoder export")
    found = graph_digest(model)
    if found != digest:
        raise WeightsError(
            f"{where}: its graph and weights hash to {found[:16]}, its export recorded "
            f"{digest[:16]} (edited after the export, or damaged)"
        )


def check_initializers(model, meta: dict, reference, path) -> None:
    """WeightsError unless ``model`` (an ONNX encoder, metadata ``meta``) is the export of the
    safetensors encoder ``reference``: the same ``weights_id``, and initializers that are its
    tensors, one each, exactly.

    How the names map: the TorchScript exporter names each initializer after the network's
    ``state_dict`` entry and folds nothing into these networks' weights (no normalization
    layers, no transposed copies: a Linear is a Gemm with ``transB``), and the float16 export
    renames a float16 initializer with :data:`FLOAT16_SUFFIX`.  So the comparison is by name
    and exact (float16 widens to float32 without rounding), over numpy arrays read from the
    safetensors file: no torch, milliseconds for the shipped encoders.  An exporter that
    renamed or folded tensors would fail this check, and ``auto`` would run torch, saying
    why: a safe failure, never a wrong acceptance."""
    from onnx import TensorProto, numpy_helper

    from radar_repr_ros.models.weights import read_weights

    where = f"ONNX encoder {path}"
    tensors, ref_meta = read_weights(
        reference, kind=meta.get("kind"), part="encoder", framework="numpy"
    )
    ref_id = ref_meta.get("weights_id", "")
    if meta.get("weights_id", "") != ref_id:
        raise WeightsError(
            f"{where} is of encoder {meta.get('weights_id') or '?'}, {reference} is of "
            f"encoder {ref_id or '?'}"
        )
    seen: set[str] = set()
    for init in model.graph.initializer:
        half = init.data_type == TensorProto.FLOAT16
        name = init.name.removesuffix(FLOAT16_SUFFIX) if half else init.name
        if name not in tensors or name in seen or half != (name != init.name):
            raise WeightsError(f"{where}: initializer {init.name} is not a tensor of {reference}")
        seen.add(name)
        values = numpy_helper.to_array(init)
        want = tensors[name]
        if init.data_type not in (TensorProto.FLOAT, TensorProto.FLOAT16) or not (
            values.shape == want.shape and np.array_equal(values.astype(np.float32), want)
        ):
            raise WeightsError(f"{where}: tensor {name} differs from that of {reference}")
    missing = sorted(set(tensors) - seen)
    if missing:
        raise WeightsError(f"{where} lacks tensors {missing[:3]} of {reference}")


def check_signature(session, kind: str, config, latent: int, path) -> None:
    """WeightsError unless the ONNX Runtime ``session`` takes and gives what an encoder of
    ``kind`` does for ``config``: one float32 input ``input`` (batch, network input shape:
    :func:`~.inputs.shapes_for`) and float32 outputs ``mean`` and ``std`` (batch, ``latent``);
    the batch axis may be named (dynamic) or 1."""
    from radar_repr_ros.models.inputs import shapes_for

    expected = {
        "input": {"input": tuple(shapes_for(kind, config)["input"])},
        "output": {"mean": (latent,), "std": (latent,)},
    }
    for what, args in (("input", session.get_inputs()), ("output", session.get_outputs())):
        found = {a.name: a for a in args}
        want = expected[what]
        if sorted(found) != sorted(want):
            raise WeightsError(
                f"ONNX encoder {path} has {what}s {sorted(found)}, a {kind} encoder has "
                f"{sorted(want)}"
            )
        for name, dims in want.items():
            shape = list(found[name].shape or [])
            batch_ok = bool(shape) and (shape[0] == 1 or not isinstance(shape[0], int))
            if found[name].type != "tensor(float)" or not (batch_ok and shape[1:] == list(dims)):
                raise WeightsError(
                    f"ONNX encoder {path}: {what} {name} is {found[name].type} {shape}, a {kind} "
                    f"encoder's is tensor(float) [batch, {', '.join(map(str, dims))}]"
                )
