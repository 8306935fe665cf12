"""ROS 2 conventions a user relies on (REP 2003 QoS, validated parameters, Range fields, exit
codes, a second Ctrl-C): each case is what a user of the nodes does, run against the real nodes
in a Context of their own."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers.graph import (
    adc_msg,
    domain_ids,
    isolate_ros_domain,
    ros_context,
    ros_parameters,
    spin_until_future,
)
from helpers.process import sigint_default

_DOMAINS = domain_ids(isolate_ros_domain() + 157)
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402

from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.config import RadarConfig  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 60.0
FRAMES = 3


@pytest.fixture
def ctx():
    with ros_context(next(_DOMAINS)) as context:
        yield context


_params = ros_parameters


def _spin_until(executor, node, condition, timeout=TIMEOUT):
    spin_until_future(executor, node, condition, timeout)


def test_stream_qos_follows_rep_2003():
    live_pub = itf.stream_qos(itf.TOPIC_LATENT, False, role="publisher")
    live_sub = itf.stream_qos(itf.TOPIC_LATENT, False, role="subscriber")
    assert (live_pub.reliability, live_pub.durability) == ("reliable", "volatile")
    assert live_pub.depth <= 10
    assert live_sub == itf.SENSOR_DATA
    assert itf.stream_qos(itf.TOPIC_ADC, False, role="subscriber").reliability == "reliable"
    adc_be = itf.stream_qos(itf.TOPIC_ADC, False, role="subscriber", adc_qos="sensor_data")
    assert adc_be == itf.SENSOR_DATA
    # evaluation mode keeps its lossless profile on both sides
    for role in itf.ROLES:
        ev = itf.stream_qos(itf.TOPIC_RD, True, role=role)
        assert ev.reliability == "reliable" and ev.transient_local and ev.depth >= 20
    with pytest.raises(ValueError, match="role"):
        itf.stream_qos(itf.TOPIC_RD, False, role="both")
    with pytest.raises(ValueError, match="adc_qos"):
        itf.stream_qos(itf.TOPIC_ADC, False, role="subscriber", adc_qos="fast")


def test_every_live_stream_reaches_default_and_sensor_data_subscribers(ctx, weights):
    """A user subscribes the way most users do (``create_subscription(T, topic, cb, 10)``:
    reliable, depth 10) and the REP 2003 way (``qos_profile_sensor_data``) to every stream the
    live graph publishes: both receive every frame.  (Before, the live publishers were best
    effort: the default subscriber got nothing and both sides logged an incompatible QoS.)
    The driver is best effort, as a REP 2003 sensor driver is: dsp_node reads it with
    ``adc_qos: sensor_data``."""
    from geometry_msgs.msg import PointStamped, TwistStamped
    from sensor_msgs.msg import Image, PointCloud2, Range
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.baseline_node import BaselineNode
    from radar_repr_ros.nodes.dsp_node import DspNode
    from radar_repr_ros.nodes.encoder_node import EncoderNode
    from radar_repr_ros.nodes.task_node import TaskNode

    cfg = RadarConfig()
    ex = SingleThreadedExecutor(context=ctx)
    live = dict(evaluation=False)
    nodes = [
        DspNode(
            context=ctx,
            parameter_overrides=_params(
                **live, backend="numpy", detections=True, adc_qos="sensor_data"
            ),
        ),
        EncoderNode(
            context=ctx,
            parameter_overrides=_params(
                **live, model="rd", weights=str(weights / "rd_encoder.safetensors")
            ),
        ),
        TaskNode(
            context=ctx,
            parameter_overrides=_params(
                **live, model="rd", weights=str(weights / "rd_heads.safetensors")
            ),
        ),
        BaselineNode(context=ctx, parameter_overrides=_params(**live)),
    ]
    for node in nodes:
        ex.add_node(node)
    user = rclpy.create_node("user", context=ctx)
    ex.add_node(user)
    types = {
        itf.TOPIC_RD: Image,
        itf.TOPIC_RA: Image,
        itf.TOPIC_DETECTIONS: PointCloud2,
        itf.TOPIC_LATENT: Image,
    }
    est_types = {itf.TYPE_RANGE: Range, itf.TYPE_TWIST: TwistStamped, itf.TYPE_POINT: PointStamped}
    for prefix in (itf.LEARNED_PREFIX, itf.BASELINE_PREFIX):
        for task, (_, msg_type) in itf.ESTIMATE_TOPICS.items():
            types[itf.estimate_topic(task, prefix)] = est_types[msg_type]
    got: dict[tuple[str, str], list] = {}
    for topic, msg_type in types.items():
        for kind, profile in (("default", 10), ("sensor_data", qos_profile_sensor_data)):
            got[topic, kind] = []
            user.create_subscription(msg_type, topic, got[topic, kind].append, profile)
    user.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
        String(data=cfg.to_json())
    )
    adc = user.create_publisher(Image, itf.TOPIC_ADC, qos_profile_sensor_data)
    _spin_until(ex, user, lambda: nodes[0].dsp is not None and nodes[1].config.config is not None)
    _spin_until(
        ex,
        user,
        lambda: (
            all(
                user.count_publishers(t) >= 1 for t in types
            )  # the graph's publishers are discovered by the user
            and nodes[0].count_publishers(itf.TOPIC_ADC) >= 1
        ),
    )
    time.sleep(0.5)  # let the reader matches settle (DDS discovery of 28 readers)
    for k in range(FRAMES):
        adc.publish(adc_msg(cfg, (k + 1) * 10**9, seed=k))
        # 5 Hz, like the radar: best effort has no retransmission to catch up with a burst
        _spin_until(ex, user, lambda k=k: all(len(got[t, "default"]) > k for t in types))
    missing = {key: len(v) for key, v in got.items() if len(v) != FRAMES}
    assert not missing, f"streams that did not deliver {FRAMES} frames: {missing}"
    # the estimates' Range fields: the radar's limits, not ultrasound defaults
    rng = got[itf.estimate_topic("distance", itf.BASELINE_PREFIX), "default"][0]
    assert rng.radiation_type == itf.RANGE_RADIATION_TYPE == Range.INFRARED
    assert rng.min_range == pytest.approx(0.3)  # the baseline's range gate
    assert rng.max_range == pytest.approx(cfg.max_range_m)
    assert rng.field_of_view == pytest.approx(np.pi)  # the whole angle grid, +-90 deg
    learned = got[itf.estimate_topic("distance"), "sensor_data"][0]
    assert learned.max_range == pytest.approx(cfg.max_range_m) and learned.min_range > 0
    for node in nodes:
        node.destroy_node()


def test_a_bad_adc_qos_stops_the_node_with_one_fatal_line_and_exit_1(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.nodes.dsp_node",
            "--ros-args",
            "-p",
            "adc_qos:=fast",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 1, proc.stderr
    assert "FATAL" in proc.stderr and "adc_qos='fast' is not one of reliable, sensor_data" in (
        proc.stderr
    )
    assert "Traceback" not in proc.stderr


def test_replay_with_no_playable_bag_exits_non_zero(tmp_path):
    """A missing bag, or no bag at all: an ERROR line and exit 1 (it was a WARN and exit 0).
    ``bags:=[]`` (an untyped empty list, which rcl leaves unset) was a
    ParameterUninitializedException traceback (issue 34 row 18)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    for bags in ([str(tmp_path / "no_such_bag")], None, []):
        cmd = [sys.executable, "-m", "radar_repr_ros.nodes.replay_node"]
        if bags is not None:
            cmd += ["--ros-args", "-p", f"bags:={bags!r}".replace("'", '"')]
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path
        )
        assert proc.returncode == 1, (bags, proc.stderr)
        assert "ERROR" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("module", ["dsp_node", "baseline_node", "evaluator_node"])
def test_a_second_sigint_during_shutdown_gives_no_traceback(module, tmp_path):
    """``ros2 launch`` sends SIGINT, then another one: the node shuts down cleanly, exit 0."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", f"radar_repr_ros.nodes.{module}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
        preexec_fn=sigint_default,
    )
    try:
        time.sleep(3.0)  # started and spinning (a slow start only makes the test weaker)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert proc.returncode == 0, err


#: one above the threads cap (4 per usable CPU): on the old code it was accepted (issue 34 row 20)
_THREADS_OVER = 4 * len(os.sched_getaffinity(0)) + 1
_THREADS_TEXT = rf"threads={_THREADS_OVER} must be between 0 and {_THREADS_OVER - 1} \(0 = "

BAD_PARAMETERS = [
    ("replay_node", "ReplayNode", "rate", -2.0, "rate"),
    ("replay_node", "ReplayNode", "rate", 2, "rate"),  # an int for a double: a type error
    ("replay_node", "ReplayNode", "max_lag_frames", 0, "max_lag_frames"),
    ("replay_node", "ReplayNode", "wait_timeout_s", 0.0, "strictly between"),
    ("replay_node", "ReplayNode", "batch_ms", -1.0, "batch_ms"),
    # issue 34 row 22: "must be >= 0.0" for a value that is >= 0 but above the open end
    ("replay_node", "ReplayNode", "rate", 1e308, r"rate=1e\+308 must be between 0 and 1e\+300"),
    ("dsp_node", "DspNode", "backend", "cuda_magic", "not one of auto, numpy, torch"),
    ("dsp_node", "DspNode", "cfar_method", "xyz", "not one of ca, os"),
    ("dsp_node", "DspNode", "pfa", -3.0, "pfa"),
    ("dsp_node", "DspNode", "pfa", 5.0, "pfa"),
    ("dsp_node", "DspNode", "pfa", 0.0, "strictly between"),
    ("dsp_node", "DspNode", "threads", -1, "threads"),
    ("dsp_node", "DspNode", "threads", _THREADS_OVER, _THREADS_TEXT),
    ("encoder_node", "EncoderNode", "threads", _THREADS_OVER, _THREADS_TEXT),
    ("task_node", "TaskNode", "threads", _THREADS_OVER, _THREADS_TEXT),
    ("encoder_node", "EncoderNode", "model", "bogus", "not one of rd, ra, chirp, chirp_fft"),
    ("encoder_node", "EncoderNode", "input", "maps", "not one of auto, adc"),
    ("encoder_node", "EncoderNode", "device", "tpu", "not one of cpu, cuda, auto"),
    ("encoder_node", "EncoderNode", "runtime", "tflite", "not one of auto, torch, onnx"),
    ("task_node", "TaskNode", "model", "bogus", "not one of"),
    ("baseline_node", "BaselineNode", "min_range_m", -1.0, "min_range_m"),
    ("baseline_node", "BaselineNode", "target_max_range_m", 0.2, "must exceed the range gate"),
    ("evaluator_node", "EvaluatorNode", "learned", "XVAE", "not one of , RDVAE"),
    ("viz_node", "VizNode", "host", "0.0.0.0", "not a loopback address: set allow_remote"),
    ("viz_node", "VizNode", "port", 70000, "port"),
    ("viz_node", "VizNode", "dynamic_range_db", 0.0, "dynamic_range_db"),
    ("viz_node", "VizNode", "frame_prefix", "/drone1", "must be letters"),
    ("viz_node", "VizNode", "max_clients", 0, "max_clients"),
]


@pytest.mark.parametrize(
    "module,cls,name,value,match", BAD_PARAMETERS, ids=[f"{c[2]}={c[3]!r}" for c in BAD_PARAMETERS]
)
def test_a_bad_parameter_stops_the_node_at_start_with_one_line(
    ctx, module, cls, name, value, match
):
    """Checked in the constructor (not when the first config or frame arrives): ``main_loop``
    turns the SystemExit into one FATAL line and exit 1 (see the adc_qos test)."""
    import importlib

    node_class = getattr(importlib.import_module(f"radar_repr_ros.nodes.{module}"), cls)
    with pytest.raises(SystemExit, match=match) as exc:
        node_class(context=ctx, parameter_overrides=_params(**{name: value}))
    assert str(exc.value).startswith(f"{module}: parameter {name}") or "must exceed" in str(
        exc.value
    )
    assert "\n" not in str(exc.value)


def test_an_onnx_encoder_without_its_file_stops_the_node_with_one_line(ctx, tmp_path, monkeypatch):
    from radar_repr_ros.models import runtime_choice
    from radar_repr_ros.nodes.encoder_node import EncoderNode

    monkeypatch.setattr(runtime_choice, "stored_weights_id", lambda path: "")  # no export
    with pytest.raises(SystemExit, match="has no readable weights id; give weights") as exc:
        EncoderNode(context=ctx, parameter_overrides=_params(runtime="onnx", model="rd"))
    assert "\n" not in str(exc.value)
    with pytest.raises(SystemExit, match="does not exist"):
        EncoderNode(
            context=ctx,
            parameter_overrides=_params(runtime="onnx", weights=str(tmp_path / "x.onnx")),
        )


def test_weights_that_are_not_a_regular_file_say_so(ctx, tmp_path):
    """Issue 34 row 22: ``weights:=/dev/null`` said "does not exist"; it exists, it is not a
    weights file.  Before: "Regex pattern did not match"."""
    from radar_repr_ros.nodes.encoder_node import EncoderNode
    from radar_repr_ros.nodes.task_node import TaskNode

    for node_class, weights, runtime in (
        (EncoderNode, "/dev/null", "torch"),
        (EncoderNode, str(tmp_path), "auto"),
        (TaskNode, "/dev/null", None),
    ):
        overrides = {"weights": weights} | ({"runtime": runtime} if runtime else {})
        with pytest.raises(SystemExit, match="not a regular file") as exc:
            node_class(context=ctx, parameter_overrides=_params(**overrides))
        assert "does not exist" not in str(exc.value) and "\n" not in str(exc.value)


def test_a_cuda_device_this_torch_lacks_stops_the_encoder_node_with_one_line(ctx, monkeypatch):
    """Issue 34 row 19: ``device:=cuda`` on a CPU-only torch was an AssertionError traceback
    ("Torch not compiled with CUDA enabled"); now one line.  Before: AssertionError."""
    import torch

    from radar_repr_ros.nodes.encoder_node import EncoderNode

    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: False)
    for runtime in ("auto", "torch"):
        with pytest.raises(SystemExit, match="no CUDA in this torch build") as exc:
            EncoderNode(context=ctx, parameter_overrides=_params(device="cuda", runtime=runtime))
        assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "args,words",
    [
        (["threads:=100000", "runtime:=torch"], "threads=100000 must be between 0 and"),
        (["device:=cuda"], "no CUDA in this torch build"),
    ],
)
def test_the_encoder_node_started_as_the_issue_did_is_one_fatal_line(args, words, tmp_path):
    """Issue 34 rows 19 and 20 as reported: ``encoder_node -p device:=cuda`` on a CPU-only
    torch (AssertionError traceback) and ``-p threads:=100000 -p runtime:=torch`` (ImportError
    / UnsupportedTypeSupport traceback once torch's pool had taken the address space)."""
    import torch

    if "device:=cuda" in args and torch.backends.cuda.is_built():
        pytest.skip("this torch has CUDA")
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    cmd = [sys.executable, "-m", "radar_repr_ros.nodes.encoder_node", "--ros-args"]
    for arg in args:
        cmd += ["-p", arg]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert "FATAL" in lines[0] and words in lines[0], proc.stderr


def test_parameters_set_at_run_time_are_refused_not_ignored(ctx):
    """``ros2 param set /dsp_node backend torch`` used to answer successful=True and change
    nothing: a parameter read once at start is read-only, and the set is refused, visibly (the
    run-time ones, pfa and friends: test_nodes_params.py)."""
    from radar_repr_ros.nodes.dsp_node import DspNode

    node = DspNode(context=ctx, parameter_overrides=_params(backend="numpy"))
    try:
        for name, value in (("backend", "torch"), ("evaluation", True), ("adc_qos", "x")):
            (result,) = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and "read-only" in result.reason, (name, result)
        assert node.get_parameter("backend").value == "numpy" and node.backend == "numpy"
        described = node.describe_parameter("pfa")
        assert described.floating_point_range[0].to_value == 1.0
        assert "restart the node" in node.describe_parameter("backend").description
    finally:
        node.destroy_node()


def test_dsp_kernels_load_in_the_constructor_not_in_a_callback(tmp_path):
    """The warm-up (9.7 s on a first start in the issue) blocked the executor in the config
    callback.  Now the kernels load before spinning: in a fresh process, right after the
    constructor and before any config arrived, numba's dispatchers hold compiled code."""
    code = (
        "import rclpy\n"
        "from radar_repr_ros.nodes.dsp_node import DspNode\n"
        "from radar_repr_ros.dsp.fused import kernels_maps as k\n"
        "rclpy.init()\n"
        "assert not k.fused_rd_gram.signatures\n"
        "node = DspNode()\n"
        "assert node.dsp is None  # no config yet\n"
        "print('signatures', len(k.fused_rd_gram.signatures))\n"
        "node.destroy_node(); rclpy.try_shutdown()\n"
    )
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "signatures 1" in out.stdout or "signatures 2" in out.stdout, out.stdout
    assert "DSP kernels ready in" in out.stderr


def test_diagnostics_name_the_node_the_radar_and_the_input_it_waits_for(ctx):
    """dsp_node on /diagnostics: named after its fully qualified name, hardware_id the radar,
    WARN "waiting for input on /radar/adc" before the first frame, then OK with the input rate
    and the processing latency; the baseline (downstream, no sensor) has no hardware_id."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.baseline_node import BaselineNode
    from radar_repr_ros.nodes.dsp_node import DspNode

    cfg = RadarConfig()
    ex = SingleThreadedExecutor(context=ctx)
    dsp = DspNode(context=ctx, parameter_overrides=_params(backend="numpy", evaluation=True))
    baseline = BaselineNode(context=ctx, parameter_overrides=_params(evaluation=True))
    user = rclpy.create_node("user", context=ctx)
    for node in (dsp, baseline, user):
        ex.add_node(node)
    last: dict[str, DiagnosticStatus] = {}

    def on_diag(msg):
        for st in msg.status:
            last[st.name] = st

    user.create_subscription(DiagnosticArray, itf.TOPIC_DIAGNOSTICS, on_diag, 50)
    _spin_until(ex, user, lambda: "radar_repr_ros/dsp_node" in last)
    st = last["radar_repr_ros/dsp_node"]
    assert st.hardware_id == "radar" and st.level == DiagnosticStatus.WARN
    assert st.message == "waiting for input on /radar/adc"
    user.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
        String(data=cfg.to_json())
    )
    _spin_until(ex, user, lambda: dsp.dsp is not None)
    from radar_repr_ros.nodes._ros import topic_qos

    adc = user.create_publisher(
        Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, True, role="publisher")
    )
    period_ns = round(cfg.frame_period_s * 1e9)  # 200 ms at 5 Hz
    for k in range(3):
        adc.publish(adc_msg(cfg, (k + 1) * period_ns, seed=k))
    _spin_until(ex, user, lambda: dsp.diag.counters["processed"] == 3)
    assert dsp.diag.counters["missed_frames"] == 0
    dsp.diag.publish()
    _spin_until(
        ex,
        user,
        lambda: last["radar_repr_ros/dsp_node"].level == DiagnosticStatus.OK,
    )
    values = {kv.key: kv.value for kv in last["radar_repr_ros/dsp_node"].values}
    assert values["processed"] == "3" and float(values["input_rate_hz"]) > 0
    assert 0 < float(values["latency_p50_ms"]) <= float(values["latency_p99_ms"])
    _spin_until(ex, user, lambda: "radar_repr_ros/baseline_node" in last)
    assert last["radar_repr_ros/baseline_node"].hardware_id == ""
    # frames that never arrived (here: 3 of them; in the issue, ~50 lost while the warm-up held
    # the executor) are counted from the stamp gap, not lost silently
    adc.publish(adc_msg(cfg, 7 * period_ns, seed=9))
    _spin_until(ex, user, lambda: dsp.diag.counters["processed"] == 4)
    assert dsp.diag.counters["missed_frames"] == 3
    for node in (dsp, baseline):
        node.destroy_node()


def test_node_processes_spin_the_executor_they_are_told(monkeypatch):
    """``RADAR_REPR_EXECUTOR``: events (the default: rclpy's EventsExecutor, C++ dispatch),
    single (the SingleThreadedExecutor), anything else stops the node with one line."""
    from rclpy.executors import SingleThreadedExecutor

    from radar_repr_ros.nodes._ros import make_executor

    monkeypatch.delenv("RADAR_REPR_EXECUTOR", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(next(_DOMAINS)))
    rclpy.init()
    try:
        ex = make_executor()  # the default
        assert type(ex).__name__ == "EventsExecutor"  # a pybind11 class behind a factory
        ex.shutdown()
        monkeypatch.setenv("RADAR_REPR_EXECUTOR", "single")
        ex = make_executor()
        assert type(ex) is SingleThreadedExecutor
        ex.shutdown()
        monkeypatch.setenv("RADAR_REPR_EXECUTOR", "fast")
        with pytest.raises(SystemExit, match="not one of single, events"):
            make_executor()
    finally:
        rclpy.try_shutdown()


def test_a_frame_that_beats_the_latched_config_is_held_and_processed_not_dropped(ctx):
    """The "unexplained" EventsExecutor flake: the transient-local history of /radar/adc and the
    latched /radar/config arrive in no set order, and an event-driven executor often hands the
    frame over first; the nodes used to drop it (``no_config``), and the installed encoder_node
    of test_ros2_run_layout then never published its latent.  Called in that order here
    (callbacks directly, no executor): the frame waits for the config, then goes through."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros import codec
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.nodes.dsp_node import DspNode

    cfg = RadarConfig()
    node = DspNode(context=ctx, parameter_overrides=_params(backend="numpy"))
    try:
        iq = np.random.default_rng(0).integers(-300, 300, cfg.cube_shape + (2,), dtype=np.int16)
        frames = []
        for k in range(3):
            msg = codec.fill_image(Image(), codec.adc_image_fields(iq))
            msg.header.stamp.sec = 7 + k
            frames.append(msg)
        published = []
        node.pub_rd.publish = published.append  # what the node sends, in order
        for msg in frames[:2]:
            node._on_adc(msg)  # before the config: held
        counters = node.diag.counters
        assert published == [] and counters["held_for_config"] == 2 and not counters["no_config"]
        node.config._cb(String(data=cfg.to_json()))  # the latched config arrives second
        node._on_adc(frames[2])
        assert [m.header.stamp.sec for m in published] == [7, 8, 9]
        assert counters["processed"] == 3 and counters["seen"] == 3 and not counters["no_config"]
    finally:
        node.destroy_node()


def test_a_config_that_never_comes_keeps_only_the_last_frames_and_counts_the_rest():
    from radar_repr_ros.nodes.core import Backlog

    backlog = Backlog(2)
    assert [backlog.hold(k) for k in range(4)] == [0, 0, 1, 1]
    assert backlog.dropped == 2 and backlog.release() == [2, 3] and backlog.release() == []
