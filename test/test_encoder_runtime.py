"""encoder_node's ``runtime: auto``: the ONNX export of a shipped encoder, made once into the
user cache and run without torch, is the shipped encoder (same id, same latents); a float16
encoder exports float16 initializers exactly; ``auto`` falls back to torch, and says why,
wherever ONNX cannot serve."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from helpers.graph import isolate_ros_domain
from helpers.process import modules_loaded

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.models import WeightsError, load_encoder
from radar_repr_ros.models import runtime_choice as rt
from radar_repr_ros.models.export import onnx_max_error
from radar_repr_ros.models.paths import weights_path
from radar_repr_ros.models.testing import tiny_weights
from radar_repr_ros.rows import DEFAULT_KIND

TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)
# (tests marked slow: an export runs torch in a child process, ~5 s)


SHIPPED_ID = rt.stored_weights_id(weights_path(DEFAULT_KIND, "encoder"))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A user cache of this module's own (RADAR_REPR_CACHE), inherited by child processes."""
    root = tmp_path_factory.mktemp("user_cache")
    old = os.environ.get("RADAR_REPR_CACHE")
    os.environ["RADAR_REPR_CACHE"] = str(root)
    yield root
    if old is None:
        os.environ.pop("RADAR_REPR_CACHE")
    else:
        os.environ["RADAR_REPR_CACHE"] = old


@pytest.mark.slow
def test_the_shipped_encoder_is_exported_once_into_the_cache_and_is_that_encoder(cache):
    """The export is made on the first call, in a child process, under the encoder's id; the
    next call reads it as it is.  Its latents equal torch's to float32 kernel rounding."""
    path, why = rt.shipped_export(DEFAULT_KIND)
    name = f"{DEFAULT_KIND}_{SHIPPED_ID}.v{rt.CACHE_FORMAT}.onnx"
    assert path == cache / "onnx" / name and path.is_file()
    assert "exported once" in why
    stamp = path.stat().st_mtime_ns
    again, why = rt.shipped_export(DEFAULT_KIND)
    assert again == path and "cached export" in why and path.stat().st_mtime_ns == stamp
    enc = rt.load_onnx_encoder(DEFAULT_KIND, path)
    torch_enc = load_encoder(DEFAULT_KIND)
    assert enc.weights_id == torch_enc.weights_id == SHIPPED_ID
    assert enc.meta == torch_enc.meta  # config, preprocessing, training record: all carried
    err = onnx_max_error(torch_enc, path, np.random.default_rng(3), batch=4)
    assert err is not None and err < 1e-4, err
    # float16 initializers: about the size of the float16 safetensors, not twice it
    ratio = path.stat().st_size / weights_path(DEFAULT_KIND, "encoder").stat().st_size
    assert 0.9 < ratio < 1.2, ratio


@pytest.mark.slow
def test_a_float16_encoder_exports_float16_weights_exactly(tmp_path):
    """float16 initializers plus a Cast: half the file, and ONNX Runtime computes with the very
    float32 weights torch upcasts to (a rounding in the export would show here as ~1e-3)."""
    import onnx
    from onnx import TensorProto

    sizes, errors = {}, {}
    for fp16 in (False, True):
        d = tmp_path / ("fp16" if fp16 else "fp32")
        enc_path, _ = tiny_weights(d, "rd", TINY, fp16=fp16)
        out = d / "rd.onnx"
        assert main(["export-onnx", "rd", "--encoder", str(enc_path), "--out", str(out)]) == 0
        model = onnx.load(str(out))
        kinds = {i.data_type for i in model.graph.initializer}
        assert kinds == ({TensorProto.FLOAT16} if fp16 else {TensorProto.FLOAT}), kinds
        sizes[fp16] = out.stat().st_size
        errors[fp16] = onnx_max_error(load_encoder("rd", enc_path), out, np.random.default_rng(1))
    assert 0.45 < sizes[True] / sizes[False] < 0.6, sizes
    assert errors[True] < 1e-5 and errors[False] < 1e-5, errors


@pytest.mark.slow
@pytest.mark.parametrize(
    "runtime,kind,weights,device,chosen,why",
    [
        ("auto", DEFAULT_KIND, "", "cpu", "onnx", "export of the shipped weights"),
        ("auto", DEFAULT_KIND, "", "cuda", "torch", "device cuda runs torch"),
        ("auto", DEFAULT_KIND, "my.safetensors", "cpu", "torch", "a torch (safetensors) file"),
        ("auto", "rd", "my.onnx", "cpu", "onnx", "an ONNX file"),
        ("torch", DEFAULT_KIND, "", "cpu", "torch", "runtime: torch"),
        ("onnx", DEFAULT_KIND, "", "cpu", "onnx", "export of the shipped weights"),
    ],
)
def test_auto_picks_onnx_only_where_it_serves(cache, runtime, kind, weights, device, chosen, why):
    got, source, reason = rt.choose_runtime(runtime, kind, weights, device)
    assert got == chosen and why in reason, reason
    if chosen == "onnx" and not weights:
        assert source == str(rt.onnx_cache_path(kind, SHIPPED_ID))
    else:
        assert source == weights


def test_without_onnxruntime_or_an_export_auto_runs_torch_and_onnx_says_why(monkeypatch):
    real = rt.importlib.util.find_spec
    monkeypatch.setattr(
        rt.importlib.util, "find_spec", lambda n: None if n == "onnxruntime" else real(n)
    )
    assert rt.choose_runtime("auto", DEFAULT_KIND)[::2] == (
        "torch",
        "auto: onnxruntime is not installed",
    )
    monkeypatch.setattr(rt, "stored_weights_id", lambda path: "")  # no export can be named
    with pytest.raises(WeightsError, match="has no readable weights id; give weights:=FILE"):
        rt.choose_runtime("onnx", "rd")
    with pytest.raises(ValueError, match="runtime must be one of auto, torch, onnx"):
        rt.choose_runtime("tflite", "rd")


@pytest.mark.slow
def test_a_foreign_or_damaged_export_in_the_cache_is_refused_or_replaced_by_torch(cache, tmp_path):
    """A file at the shipped encoder's cache path that is not its export: ``onnx`` refuses it,
    naming both ids and the remedy; ``auto`` runs the shipped weights on torch instead."""
    path, _ = rt.shipped_export(DEFAULT_KIND)
    good = path.read_bytes()
    try:
        other, _ = tiny_weights(tmp_path, DEFAULT_KIND, seed=7)
        foreign = tmp_path / "foreign.onnx"
        cmd = ["export-onnx", DEFAULT_KIND, "--encoder", str(other), "--out", str(foreign)]
        assert main(cmd) == 0
        for content, match in (
            (foreign.read_bytes(), r"is of encoder \w+, \S+ is of encoder \w+"),
            (b"not an onnx file", "cannot be loaded"),
        ):
            path.write_bytes(content)
            with pytest.raises(WeightsError, match=match):
                rt.load_runtime_encoder("onnx", DEFAULT_KIND)
            enc, chosen, why = rt.load_runtime_encoder("auto", DEFAULT_KIND)
            assert chosen == "torch" and f"remove {path}" in why
            assert why.startswith(rt.REFUSED)
            assert enc.weights_id == SHIPPED_ID
    finally:
        path.write_bytes(good)


@pytest.mark.ros
def test_the_default_encoder_node_runs_without_torch(tmp_path, monkeypatch):
    """``ros2 run radar_repr_ros encoder_node`` with its defaults, first start on a fresh
    machine: it exports the shipped encoder (a child process), runs it on ONNX Runtime, and
    torch (~190 MB of RSS) never enters its own process."""
    isolate_ros_domain()
    monkeypatch.setenv("RADAR_REPR_CACHE", str(tmp_path))
    code = (
        "import json, rclpy; ctx = rclpy.Context(); rclpy.init(context=ctx); "
        "from radar_repr_ros.nodes.encoder_node import EncoderNode; "
        "n = EncoderNode(context=ctx); "
        "print(json.dumps([n.runtime, n.encoder.weights_id])); "
        "n.destroy_node(); rclpy.try_shutdown(context=ctx)"
    )
    assert modules_loaded(code) == []
    # and the node says which runtime it chose, in its log
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    runtime, weights_id = json.loads(run.stdout.strip().splitlines()[-1])
    assert runtime == "onnx"
    assert weights_id == rt.stored_weights_id(weights_path(DEFAULT_KIND, "encoder"))
    assert "on onnx (auto: the cached export of the shipped weights" in run.stderr


def test_float16_storage_leaves_initializers_that_are_graph_inputs_alone():
    """An initializer listed among the graph's inputs may be overridden by the caller; a Cast
    would define its name twice (ONNX Runtime: "Duplicate definition of name")."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    from radar_repr_ros.models.export import _store_float16

    w = numpy_helper.from_array(np.ones((2, 2), np.float32), "w")
    b = numpy_helper.from_array(np.ones((1, 2), np.float32), "b")
    graph = helper.make_graph(
        [
            helper.make_node("MatMul", ["x", "w"], ["xw"]),
            helper.make_node("Add", ["xw", "b"], ["y"]),
        ],
        "g",
        [
            helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 2]),
            helper.make_tensor_value_info("w", TensorProto.FLOAT, [2, 2]),
        ],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2])],
        initializer=[w, b],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    assert _store_float16(model) == 1  # b only
    onnx.checker.check_model(model)
    kinds = {i.name: i.data_type for i in model.graph.initializer}
    assert kinds == {"w": TensorProto.FLOAT, "b__float16": TensorProto.FLOAT16}
    import onnxruntime as ort

    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    (y,) = sess.run(None, {"x": np.ones((1, 2), np.float32)})
    assert y.tolist() == [[3.0, 3.0]]


def _zero_first_layer(data: bytes, record: str) -> bytes:
    """An edit of an export that keeps its metadata: the first initializer zeroed (one layer's
    weights).  ``record``: "kept" (the export record as it was), "rewritten" (recomputed for
    the edited graph, as a forger would) or "removed"."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load_from_string(data)
    init = model.graph.initializer[0]
    init.CopyFrom(numpy_helper.from_array(np.zeros_like(numpy_helper.to_array(init)), init.name))
    from radar_repr_ros.models import encoder_runtime

    key = getattr(encoder_runtime, "EXPORT_KEY", "radar_repr_export")  # (absent before row 8)
    props = {p.key: p for p in model.metadata_props}
    if record == "rewritten":
        wid = json.loads(props[rt.META_KEY].value)["weights_id"]
        props[key].value = encoder_runtime.export_record(model, wid)
    elif record == "removed":
        kept = [p for p in model.metadata_props if p.key != key]
        del model.metadata_props[:]
        model.metadata_props.extend(kept)
    return model.SerializeToString()


@pytest.mark.slow
@pytest.mark.parametrize(
    "record,words",
    [
        ("kept", "its graph and weights hash to"),
        ("rewritten", "differs from that of"),
        ("removed", "has no export record"),
    ],
)
def test_a_cached_export_with_a_zeroed_layer_and_its_metadata_kept_is_refused(
    cache, record, words
):
    """Issue 34 row 8: a real export of the shipped encoder with one layer's weights zeroed and
    its metadata kept, planted in the cache, was "the cached export of the shipped weights"
    (the ids agree) and ran: live distance RMSE 0.11 -> 1.24 m.  Now its graph must hash to
    the digest recorded at export and its initializers must be the shipped tensors: ``onnx``
    refuses it, ``auto`` runs the shipped weights on torch and says why.  Before: "DID NOT
    RAISE" for each case."""
    path, _ = rt.shipped_export(DEFAULT_KIND)
    good = path.read_bytes()
    try:
        path.write_bytes(_zero_first_layer(good, record))
        with pytest.raises(WeightsError, match=words):
            rt.load_runtime_encoder("onnx", DEFAULT_KIND)
        enc, chosen, why = rt.load_runtime_encoder("auto", DEFAULT_KIND)
        assert chosen == "torch" and why.startswith(rt.REFUSED) and words in why, why
        assert enc.weights_id == SHIPPED_ID and "\n" not in why
    finally:
        path.write_bytes(good)
    enc, chosen, why = rt.load_runtime_encoder("onnx", DEFAULT_KIND)  # the real one still is
    assert chosen == "onnx" and enc.weights_id == SHIPPED_ID


def _identity_model(meta: dict, shape, outputs):
    """An ONNX model that copies its input to ``outputs`` (Identity), carrying ``meta``."""
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", *shape])
    nodes = [helper.make_node("Identity", ["input"], [name]) for name in outputs]
    outs = [
        helper.make_tensor_value_info(n, TensorProto.FLOAT, ["batch", *shape]) for n in outputs
    ]
    model = helper.make_model(
        helper.make_graph(nodes, "identity", [inp], outs),
        opset_imports=[helper.make_opsetid("", 17)],
    )
    entry = model.metadata_props.add()
    entry.key, entry.value = rt.META_KEY, json.dumps(meta)
    return model.SerializeToString()


@pytest.mark.parametrize(
    "outputs,words",
    [
        (["mean"], r"has outputs \['mean'\], a rd encoder has \['mean', 'std'\]"),
        (["mean", "std"], r"output mean is tensor\(float\) \['batch', 1, 32, 16\]"),
    ],
)
def test_an_identity_model_with_copied_metadata_is_refused_at_load(tmp_path, outputs, words):
    """Issue 34 row 9: an Identity model carrying an encoder's metadata was accepted at start,
    then a ValueError traceback on the first frame.  The graph's inputs and outputs are now
    checked at load against what the encoder of that kind and config takes and gives.
    Before: "DID NOT RAISE"."""
    from radar_repr_ros.models.weights import read_weights

    shape = (1, TINY.num_samples, TINY.num_chirps)  # the rd encoder's input
    enc_path, _ = tiny_weights(tmp_path, "rd", TINY)
    _, meta = read_weights(enc_path, kind="rd", part="encoder", framework="numpy")
    fake = tmp_path / "identity.onnx"
    fake.write_bytes(_identity_model(meta, shape, outputs))
    with pytest.raises(WeightsError, match=words) as exc:
        rt.load_onnx_encoder("rd", fake)
    assert str(fake) in str(exc.value) and "\n" not in str(exc.value)
    # the real export of the same weights passes the same check
    real = tmp_path / "rd.onnx"
    assert main(["export-onnx", "rd", "--encoder", str(enc_path), "--out", str(real)]) == 0
    enc = rt.load_onnx_encoder("rd", real)
    mean, std = enc.encode_inputs(np.zeros((1, *shape), np.float32))
    assert mean.shape == std.shape == (1, int(meta["latent"]))


@pytest.mark.ros
def test_the_node_warns_once_for_a_refused_cache_file_and_onnx_is_fatal(cache, tmp_path):
    """Issue 34 row 8, at the node: with the planted file in the cache, ``runtime auto`` starts
    on torch with one WARN line saying why, ``runtime onnx`` is one FATAL line and exit 1."""
    import subprocess
    import sys

    path, _ = rt.shipped_export(DEFAULT_KIND)
    good = path.read_bytes()
    env = dict(os.environ, ROS_DOMAIN_ID=str(isolate_ros_domain()))
    code = (
        "import rclpy; ctx = rclpy.Context(); rclpy.init(context=ctx); "
        "from radar_repr_ros.nodes.encoder_node import EncoderNode; "
        "n = EncoderNode(context=ctx); print('RUNTIME', n.runtime); "
        "n.destroy_node(); rclpy.try_shutdown(context=ctx)"
    )
    try:
        path.write_bytes(_zero_first_layer(good, "kept"))
        auto = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
        )
        assert auto.returncode == 0 and "RUNTIME torch" in auto.stdout, auto.stderr
        warnings = [line for line in auto.stderr.splitlines() if "WARN" in line]
        assert len(warnings) == 1 and "refused the cached export" in warnings[0], auto.stderr
        assert f"remove {path}" in warnings[0]
        fatal = subprocess.run(
            [sys.executable, "-m", "radar_repr_ros.nodes.encoder_node", "--ros-args"]
            + ["-p", "runtime:=onnx"],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
            cwd=tmp_path,
        )
    finally:
        path.write_bytes(good)
    assert fatal.returncode == 1 and "Traceback" not in fatal.stderr, fatal.stderr
    lines = [line for line in fatal.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "FATAL" in lines[0] and "hash to" in lines[0], fatal.stderr


def test_a_cuda_device_that_this_torch_lacks_is_one_sentence_and_auto_is_the_cpu(monkeypatch):
    """Issue 34 row 19: ``device cuda`` on a CPU-only torch was an AssertionError traceback on
    the first tensor moved there (before: "DID NOT RAISE" here).  ``auto`` keeps falling back
    to the CPU."""
    import torch

    from radar_repr_ros.models.inference import resolve_device

    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: False)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for device in ("cuda", "cuda:0"):
        with pytest.raises(ValueError, match="no CUDA in this torch build"):
            resolve_device(device)
    assert resolve_device("auto").type == "cpu" and resolve_device("cpu").type == "cpu"
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match="has 1 CUDA device"):
        resolve_device("cuda:3")
