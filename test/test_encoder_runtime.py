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
    assert path == cache / "onnx" / f"{DEFAULT_KIND}_{SHIPPED_ID}.onnx" and path.is_file()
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
            (foreign.read_bytes(), r"is of encoder \w+, the shipped weights are \w+"),
            (b"not an onnx file", "cannot be loaded"),
        ):
            path.write_bytes(content)
            with pytest.raises(WeightsError, match=match):
                rt.load_runtime_encoder("onnx", DEFAULT_KIND)
            enc, chosen, why = rt.load_runtime_encoder("auto", DEFAULT_KIND)
            assert chosen == "torch" and f"remove {path}" in why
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
