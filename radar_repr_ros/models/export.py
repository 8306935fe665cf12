"""ONNX export of the encoders (for TensorRT on a Jetson) and the encoder benchmark.

The exported graph takes the network input of its kind (``(N, 1, R, C)`` scaled map or
``(N, 2, V, S)`` chirp features, float32; preprocessing stays in :mod:`.inputs`, numpy) and returns
``mean`` and ``std`` (N, 32).  The batch axis is dynamic.  Exported with the TorchScript-based
exporter (``dynamo=False``, opset 17), which handles these plain conv / linear graphs.  A float16
encoder (the shipped ones) is written with float16 initializers and a Cast to float32 in front
of them: the file is half the size, and ONNX Runtime folds the casts at load, so it computes in
float32 with exactly the weights torch computes with.
"""

from __future__ import annotations

import functools
import os
import time
from pathlib import Path

import numpy as np
import torch

from radar_repr_ros.models.inference import config_from_meta, load_encoder
from radar_repr_ros.models.inputs import encoder_input, first_chirp_pair, shapes_for
from radar_repr_ros.models.paths import KINDS, weights_path
from radar_repr_ros.rows import MAP_INPUTS


def export_onnx(
    encoder, out_path: str | os.PathLike, opset: int = 17, *, overwrite: bool = False
) -> Path:
    """Write ``encoder`` (an :class:`~radar_repr_ros.models.inference.Encoder`) to ONNX.

    ``out_path`` must end in .onnx and, unless ``overwrite``, not exist; the graph is exported to a
    temporary sibling and renamed into place, so a failed export leaves no partial file."""
    from radar_repr_ros.outputs import atomic_output, check_output_file

    out = check_output_file(out_path, ".onnx", overwrite=overwrite)
    cfg = config_from_meta(encoder.meta, encoder.path)
    shape = shapes_for(encoder.kind, cfg)["input"]
    net = encoder.net.to("cpu").eval()
    dummy = torch.zeros((1,) + tuple(shape))
    with atomic_output(out) as tmp:
        torch.onnx.export(
            net,
            (dummy,),
            str(tmp),
            input_names=["input"],
            output_names=["mean", "std"],
            dynamic_axes={"input": {0: "batch"}, "mean": {0: "batch"}, "std": {0: "batch"}},
            opset_version=opset,
            dynamo=False,
        )
        _add_metadata(tmp, encoder.meta, float16=encoder.stored_dtype == "float16")
    return out


def _add_metadata(path, meta: dict, *, float16: bool = False) -> None:
    """Store the encoder's metadata (kind, radar config, preprocessing, weights id) in the ONNX
    file, under the key the safetensors files use: ``encoder_node`` with ``runtime: onnx``
    checks the radar config and preprocesses from it (:mod:`.encoder_runtime`); and the export
    record (the weights id and the digest of the final graph, :data:`.encoder_runtime.
    EXPORT_KEY`), which the load checks.  ``float16``: store the initializers that are float16
    values as float16 (:func:`_store_float16`)."""
    import json

    import onnx

    from radar_repr_ros.models.encoder_runtime import EXPORT_KEY, export_record
    from radar_repr_ros.models.weights import META_KEY

    model = onnx.load(str(path))
    if float16:
        _store_float16(model)
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta, sort_keys=True, default=str)
    entry = model.metadata_props.add()
    entry.key, entry.value = EXPORT_KEY, export_record(model, str(meta.get("weights_id", "")))
    onnx.save(model, str(path))


def _store_float16(model) -> int:
    """Rewrite, in place, each float32 initializer whose values are all float16 values as a
    float16 initializer plus a ``Cast`` back to float32 under the original name; returns how
    many.  Exact: a float16 value converts to float32 without rounding.  Initializers the
    exporter folded from several weights (not float16 values) stay float32."""
    from onnx import TensorProto, helper, numpy_helper

    from radar_repr_ros.models.encoder_runtime import FLOAT16_SUFFIX

    graph = model.graph
    inputs = {i.name for i in graph.input}  # an initializer a caller may override: left as is
    casts = []
    for init in graph.initializer:
        if init.data_type != TensorProto.FLOAT or init.name in inputs:
            continue
        values = numpy_helper.to_array(init)
        half = values.astype(np.float16)
        if not np.array_equal(half.astype(np.float32), values):
            continue
        name, stored = init.name, init.name + FLOAT16_SUFFIX
        init.CopyFrom(numpy_helper.from_array(half, stored))
        casts.append(
            helper.make_node("Cast", [stored], [name], to=TensorProto.FLOAT, name=f"{name}__cast")
        )
    nodes = casts + list(graph.node)  # the casts first: the graph stays topologically sorted
    del graph.node[:]
    graph.node.extend(nodes)
    return len(casts)


def _chirp_input(kind: str, params: dict, cube: np.ndarray) -> np.ndarray:
    """The network input of a chirp kind from an ADC cube (preprocessing timed as a whole)."""
    return encoder_input(kind, params, pair=first_chirp_pair(cube))


def bench_encoders(
    kinds=KINDS, weights_dir=None, repeats: int = 50, threads: int = 1
) -> list[dict]:
    """Median ms per frame at batch 1 on ``threads`` threads: network alone and with
    preprocessing."""
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.models.testing import tiny_weights

    torch.set_num_threads(threads)
    rows = []
    rng = np.random.default_rng(0)
    tmp = None
    for kind in kinds:
        path = weights_path(kind, "encoder", weights_dir)
        source = str(path)
        if not path.is_file():  # time the architecture with random weights
            import tempfile

            tmp = tmp or tempfile.mkdtemp(prefix="radar_bench_")
            path = tiny_weights(tmp, kind, RadarConfig())[0]
            source = "random init (no weights shipped)"
        enc = load_encoder(kind, path)
        cfg = RadarConfig.from_dict(enc.meta["config"])
        if MAP_INPUTS[kind]:
            rd = rng.rayleigh(30.0, (1, cfg.num_samples, cfg.num_chirps))
            ra = rng.rayleigh(30.0, (1, cfg.num_samples, cfg.num_angle_bins))
            prep = functools.partial(encoder_input, kind, enc.params, rd=rd, ra=ra)
        else:
            cube = (
                rng.normal(0, 30, (1,) + cfg.cube_shape)
                + 1j * rng.normal(0, 30, (1,) + cfg.cube_shape)
            ).astype(np.complex64)
            prep = functools.partial(_chirp_input, kind, enc.params, cube)
        x = prep()
        for _ in range(5):
            enc.encode_inputs(x)
        t_net, t_all = [], []
        for _ in range(repeats):
            t = time.perf_counter()
            enc.encode_inputs(x)
            t_net.append(time.perf_counter() - t)
            t = time.perf_counter()
            enc.encode_inputs(prep())
            t_all.append(time.perf_counter() - t)
        rows.append(
            {
                "kind": kind,
                "weights": source,
                "threads": threads,
                "net_ms": 1e3 * float(np.median(t_net)),
                "with_preprocessing_ms": 1e3 * float(np.median(t_all)),
                "goal_ms": 3.0 if MAP_INPUTS[kind] else 20.0,
                "params": sum(p.numel() for p in enc.net.parameters()),
            }
        )
    return rows


def onnx_max_error(encoder, onnx_path, rng: np.random.Generator, batch: int = 2) -> float | None:
    """Max abs difference of mean and std, onnxruntime vs torch, on random inputs in the input
    range."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    shape = shapes_for(encoder.kind, config_from_meta(encoder.meta, encoder.path))["input"]
    x = rng.uniform(
        -1 if encoder.kind.startswith("chirp") else 0, 1, (batch,) + tuple(shape)
    ).astype(np.float32)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    mean, std = sess.run(["mean", "std"], {"input": x})
    tm, ts = encoder.encode_inputs(x)
    return float(max(np.abs(mean - tm).max(), np.abs(std - ts).max()))
