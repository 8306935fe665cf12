"""The ROS 2 node graph (rclpy, own Context, SingleThreadedExecutor): live equals offline, and
every fault ends in a log line plus a /diagnostics counter, never a crash.  Tiny bags, tiny
models."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers.graph import (
    adc_msg,
    assert_results_match,
    domain_ids,
    evaluate_offline,
    isolate_ros_domain,
    rd_spec,
    ros_context,
    simulate_bag,
)
from helpers.process import sigint_default

_DOMAINS = domain_ids(isolate_ros_domain() + 101)
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from radar_repr_ros import codec  # noqa: E402
from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.config import RadarConfig  # noqa: E402

FRAMES = 6
TIMEOUT = 120.0


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return simulate_bag(tmp_path_factory.mktemp("graph") / "wall", "wall", FRAMES, seed=2)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    from radar_repr_ros.models.testing import tiny_weights

    root = tmp_path_factory.mktemp("weights")
    tiny_weights(root, "rd")
    tiny_weights(root, "ra")
    return root


@pytest.fixture
def ctx():
    """A Context in a DDS domain of its own: nothing a previous test left behind (transient-local
    history of a node not yet collected) can reach this test's nodes."""
    with ros_context(next(_DOMAINS)) as context:
        yield context


def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


class Probe:
    """Test-side node: publishes what a test feeds, records what the nodes publish."""

    def __init__(self, ctx, executor, evaluation=True):
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = rclpy.create_node("probe", context=ctx)
        self.executor = executor
        executor.add_node(self.node)
        self.evaluation = evaluation
        self.received: dict[str, list] = {}
        self.diag: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, itf.TOPIC_DIAGNOSTICS, self._on_diag, 50)

    def _on_diag(self, msg):
        for st in msg.status:
            self.diag[st.name.rsplit("/", 1)[-1]] = {kv.key: kv.value for kv in st.values}

    def publisher(self, msg_type, topic):
        from radar_repr_ros.nodes._ros import topic_qos

        return self.node.create_publisher(
            msg_type, topic, topic_qos(topic, self.evaluation, role="publisher")
        )

    def record(self, msg_type, topic):
        from radar_repr_ros.nodes._ros import topic_qos

        self.received[topic] = []
        self.node.create_subscription(
            msg_type,
            topic,
            self.received[topic].append,
            topic_qos(topic, self.evaluation, role="subscriber"),
        )

    def wait(self, condition, timeout=TIMEOUT):
        """Spin until ``condition()`` holds (a future completes) or fail after ``timeout`` s."""
        future = rclpy.task.Future(executor=self.executor)

        def check():
            if not future.done() and condition():
                future.set_result(True)

        timer = self.node.create_timer(0.05, check)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        self.node.destroy_timer(timer)
        assert future.done(), "timed out waiting for the graph"

    def counter(self, node, key):
        return int(self.diag.get(node, {}).get(key, 0))


def _config_msg(cfg):
    from std_msgs.msg import String

    return String(data=cfg.to_json())


# --- live equals offline ----------------------------------------------------------------------


def _rd_spec(bag, weights, tmp_path):
    return rd_spec(bag, weights, tmp_path / "live", rate=0.0)


def _run_and_check_against_offline(graph, bag, weights, tmp_path):
    """Run ``graph`` to the end; every stage saw and processed every frame, and its report equals
    ``radar-repr evaluate`` on the same bag within 1e-6."""
    try:
        assert graph.run(TIMEOUT)
        stages = graph.evaluator.stage_counts()
    finally:
        graph.close()
    assert stages["replay_node"]["published"] == FRAMES
    for name in ("dsp_node", "encoder_node", "task_node", "baseline_node", "evaluator_node"):
        assert (stages[name]["seen"], stages[name]["processed"], stages[name]["dropped"]) == (
            FRAMES,
            FRAMES,
            0,
        ), name

    offline = evaluate_offline(bag, weights, tmp_path / "offline")
    live = json.loads((tmp_path / "live" / "results.json").read_text())
    assert_results_match(live, offline)
    assert (tmp_path / "live" / "fig6_distance.png").is_file()


@pytest.mark.ros
def test_live_graph_equals_offline_evaluate(bag, weights, ctx, tmp_path):
    from radar_repr_ros.nodes.graph import InProcessGraph

    graph = InProcessGraph(_rd_spec(bag, weights, tmp_path), context=ctx)
    _run_and_check_against_offline(graph, bag, weights, tmp_path)


@pytest.mark.ros
def test_rd_ra_graph_joins_both_maps_and_equals_offline(bag, ctx, tmp_path):
    """The rd_ra encoder reads the RD and the RA map of each frame, joined by stamp: every frame
    becomes one latent, and the live RD+RAVAE row equals offline evaluate within 1e-6."""
    from radar_repr_ros.cli.main import main as cli
    from radar_repr_ros.models.testing import tiny_weights
    from radar_repr_ros.nodes.graph import GraphSpec, InProcessGraph

    weights = tmp_path / "w"
    enc, heads = tiny_weights(weights, "rd_ra")
    spec = GraphSpec(
        bags=[str(bag)],
        model="rd_ra",
        encoder_weights=str(enc),
        heads_weights=str(heads),
        report_dir=str(tmp_path / "live"),
    )
    graph = InProcessGraph(spec, context=ctx)
    try:
        assert graph.run(TIMEOUT)
        stages = graph.evaluator.stage_counts()
    finally:
        graph.close()
    enc_stage = stages["encoder_node"]
    assert (enc_stage["seen"], enc_stage["processed"], enc_stage.get("unpaired", 0)) == (
        FRAMES,
        FRAMES,
        0,
    )
    argv = ["evaluate", str(bag), "--methods", "radar,RD+RAVAE", "--weights-dir", str(weights)]
    assert cli([*argv, "--out", str(tmp_path / "offline"), "--quiet"]) == 0
    offline = json.loads((tmp_path / "offline" / "results.json").read_text())
    live = json.loads((tmp_path / "live" / "results.json").read_text())
    assert "RD+RAVAE" in live["results"]
    assert_results_match(live, offline)


@pytest.mark.ros
@pytest.mark.compile
def test_process_graph_loses_no_frame_and_equals_offline(bag, weights, tmp_path, monkeypatch):
    """One process per node (``radar-repr pipeline --processes``): the replay starts only after
    every stage has subscribed, so a slow-starting node process cannot miss the first frames."""
    from radar_repr_ros.nodes.graph import ProcessGraph

    monkeypatch.setenv("ROS_DOMAIN_ID", str(next(_DOMAINS)))
    (tmp_path / "logs").mkdir()
    graph = ProcessGraph(_rd_spec(bag, weights, tmp_path), log_dir=tmp_path / "logs")
    _run_and_check_against_offline(graph, bag, weights, tmp_path)
    # a log folder the caller gave is the caller's: kept, one log per node process
    assert graph.finished and not graph.own_log_dir
    assert (tmp_path / "logs" / "dsp_node.log").is_file()
    assert (tmp_path / "logs" / "replay_node.log").is_file()


def test_own_node_logs_go_only_after_a_clean_complete_run():
    """``radar-repr pipeline --processes`` without a log folder: its temporary folder is removed
    after a complete run whose node processes all exited 0, kept otherwise (errors name it)."""
    from types import SimpleNamespace

    from radar_repr_ros.nodes.graph import remove_logs

    clean = dict(own_log_dir=True, finished=True, exit_codes={"dsp_node": 0, "replay_node": 0})
    assert remove_logs(SimpleNamespace(**clean))
    assert not remove_logs(SimpleNamespace(**{**clean, "own_log_dir": False}))  # the caller's
    assert not remove_logs(SimpleNamespace(**{**clean, "finished": False}))  # timed out
    assert not remove_logs(
        SimpleNamespace(**{**clean, "exit_codes": {"dsp_node": 0, "replay_node": -11}})
    )
    assert not remove_logs(SimpleNamespace(own_log_dir=True, finished=True))  # never stopped


# --- faults --------------------------------------------------------------------------------------


@pytest.mark.ros
def test_dsp_node_drops_bad_duplicate_and_out_of_order_frames(ctx):
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.dsp_node import DspNode

    cfg = RadarConfig()
    ex = SingleThreadedExecutor(context=ctx)
    node = DspNode(context=ctx, parameter_overrides=_params(evaluation=True, backend="numpy"))
    ex.add_node(node)
    probe = Probe(ctx, ex)
    probe.record(Image, itf.TOPIC_RD)
    adc = probe.publisher(Image, itf.TOPIC_ADC)
    probe.node.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
        _config_msg(cfg)
    )
    probe.wait(lambda: node.dsp is not None)
    s = 10**9
    frames = [
        adc_msg(cfg, s),
        adc_msg(cfg, s),
        adc_msg(cfg, s - 1000),  # ok, duplicate, older
        adc_msg(cfg, 2 * s, encoding="mono16"),
        adc_msg(cfg, 2 * s, height=7),  # encoding, dims
        adc_msg(cfg, 2 * s, data=b""),
        adc_msg(cfg, 2 * s, data=b"\0" * 1000),  # empty, size
        adc_msg(cfg, 3 * s, seed=1),
    ]  # ok
    for f in frames:
        adc.publish(f)
    probe.wait(lambda: probe.counter("dsp_node", "seen") == len(frames))
    assert [
        codec.sec_nsec_to_stamp(m.header.stamp.sec, m.header.stamp.nanosec)
        for m in probe.received[itf.TOPIC_RD]
    ] == [s, 3 * s]
    assert all(m.header.frame_id == cfg.frame_id for m in probe.received[itf.TOPIC_RD])
    assert (
        probe.counter("dsp_node", "bad_adc"),
        probe.counter("dsp_node", "duplicate"),
        probe.counter("dsp_node", "out_of_order"),
        probe.counter("dsp_node", "processed"),
    ) == (4, 1, 1, 2)
    rd = codec.map_from_msg(probe.received[itf.TOPIC_RD][0], (cfg.num_samples, cfg.num_chirps))
    from radar_repr_ros.dsp import RadarDSP

    want, _ = RadarDSP(cfg, backend="numpy").maps(
        codec.int16_iq_to_complex(codec.adc_from_msg(frames[0], cfg))
    )
    np.testing.assert_array_equal(rd, want)  # the node's map is the core's map, bit for bit
    node.destroy_node()


@pytest.mark.ros
def test_nan_maps_are_dropped_by_the_baseline_and_encoder_nodes(ctx, weights):
    from sensor_msgs.msg import Image, Range
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.baseline_node import BaselineNode
    from radar_repr_ros.nodes.encoder_node import EncoderNode

    cfg = RadarConfig()
    ex = SingleThreadedExecutor(context=ctx)
    nodes = [
        BaselineNode(context=ctx, parameter_overrides=_params(evaluation=True)),
        EncoderNode(
            context=ctx,
            parameter_overrides=_params(
                evaluation=True, model="rd", weights=str(weights / "rd_encoder.safetensors")
            ),
        ),
    ]
    for n in nodes:
        ex.add_node(n)
    probe = Probe(ctx, ex)
    probe.record(Range, itf.estimate_topic("distance", itf.BASELINE_PREFIX))
    probe.record(Image, itf.TOPIC_LATENT)
    probe.node.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
        _config_msg(cfg)
    )
    rd_pub, ra_pub = probe.publisher(Image, itf.TOPIC_RD), probe.publisher(Image, itf.TOPIC_RA)
    probe.wait(lambda: all(n.config.config is not None for n in nodes))
    rng = np.random.default_rng(0)
    rd = rng.random((cfg.num_samples, cfg.num_chirps), dtype=np.float32)
    ra = rng.random((cfg.num_samples, cfg.num_angle_bins), dtype=np.float32)
    bad = rd.copy()
    bad[3, 4] = np.nan
    for k, r in ((1, bad), (2, rd)):
        for pub, arr in ((rd_pub, r), (ra_pub, ra)):
            msg = codec.fill_image(Image(), codec.map_image_fields(arr))
            msg.header.stamp.sec, msg.header.frame_id = k, "radar_link"
            pub.publish(msg)
    probe.wait(
        lambda: (
            probe.received[itf.TOPIC_LATENT]
            and probe.received["/radar/baseline/wall_distance"]
            and probe.counter("baseline_node", "nan_map")
            and probe.counter("encoder_node", "bad_input")
        )
    )
    assert [m.header.stamp.sec for m in probe.received[itf.TOPIC_LATENT]] == [2]
    assert [m.header.stamp.sec for m in probe.received["/radar/baseline/wall_distance"]] == [2]
    mean, std = codec.decode_latent(probe.received[itf.TOPIC_LATENT][0])
    assert mean.shape == (32,) and np.all(std > 0)
    for n in nodes:
        n.destroy_node()


@pytest.mark.ros
def test_bad_weights_stop_the_encoder_with_one_line_and_exit_1(tmp_path, weights, ctx):
    from radar_repr_ros.nodes.encoder_node import EncoderNode
    from radar_repr_ros.nodes.task_node import TaskNode

    corrupt = tmp_path / "rd_encoder.safetensors"
    corrupt.write_bytes(os.urandom(256))
    for path, match in (
        (corrupt, "cannot load the 'rd' encoder"),
        (weights / "ra_encoder.safetensors", "cannot load the 'rd' encoder"),
    ):  # kind mismatch
        with pytest.raises(SystemExit, match=match):
            EncoderNode(context=ctx, parameter_overrides=_params(model="rd", weights=str(path)))
    with pytest.raises(SystemExit, match="cannot load the 'rd' heads"):
        TaskNode(
            context=ctx,
            parameter_overrides=_params(model="rd", weights=str(tmp_path / "missing.safetensors")),
        )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.nodes.encoder_node",
            "--ros-args",
            "-p",
            f"weights:={tmp_path / 'missing.safetensors'}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    # the default model, rd_ra, names itself in the one line
    assert "cannot load the 'rd_ra' encoder" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.ros
def test_late_subscriber_gets_every_frame_in_evaluation_mode(bag, ctx):
    from sensor_msgs.msg import Image

    from radar_repr_ros.nodes.dsp_node import DspNode
    from radar_repr_ros.nodes.replay_node import ReplayNode

    ex = SingleThreadedExecutor(context=ctx)
    replay = ReplayNode(
        context=ctx, parameter_overrides=_params(bags=[str(bag)], evaluation=True, rate=0.0)
    )
    ex.add_node(replay)
    probe = Probe(ctx, ex)
    for _ in range(40):  # no subscriber yet: the replay must hold every frame back
        ex.spin_once(timeout_sec=0.01)
    assert replay.state == "waiting" and replay.frames_total == 0
    probe.record(Image, itf.TOPIC_RD)
    dsp = DspNode(
        context=ctx, parameter_overrides=_params(evaluation=True)
    )  # starts late, needs the latched config
    ex.add_node(dsp)
    probe.wait(lambda: len(probe.received[itf.TOPIC_RD]) == FRAMES and replay.finished)
    stamps = [
        codec.sec_nsec_to_stamp(m.header.stamp.sec, m.header.stamp.nanosec)
        for m in probe.received[itf.TOPIC_RD]
    ]
    from radar_repr_ros.bag.reader import RadarBagReader

    with RadarBagReader(bag) as r:
        assert stamps == [
            s for s, _ in r.iter_frames(complex_=False)
        ]  # frame k's stamp on frame k's map
    dsp.destroy_node()
    replay.destroy_node()


@pytest.mark.ros
@pytest.mark.compile
def test_sigint_mid_bag_writes_a_partial_report(bag, tmp_path):
    report = tmp_path / "partial"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.cli.main",
            "pipeline",
            str(bag),
            "--model",
            "none",
            "--rate",
            "0.1",
            "--every",
            "0.5",
            "--report",
            str(report),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
    )
    try:
        seen = False
        for line in (
            proc.stderr
        ):  # the live table ticks every 0.5 s, a frame comes every 2 s: interrupt mid-bag
            words = line.split()
            if line.startswith("[pipeline]") and words[1].isdigit() and int(words[1]) >= 1:
                seen = True
                break
        assert seen, "the pipeline ended without printing a live table"
        proc.send_signal(signal.SIGINT)
        out, _err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    payload = json.loads((report / "results.json").read_text())
    assert payload["partial"] is True
    assert 1 <= payload["stages"]["evaluator_node"]["processed"] < FRAMES
    assert (report / "table2.txt").read_text().startswith("PARTIAL")
    assert "partial" in out


def test_bytes_per_frame_match_the_cdr_layout(bag):
    """CDR by hand: 4 (encapsulation) + header (stamp 8, frame_id 'radar_link': 4 + 11) + pad 1 +
    height 4 + width 4 + encoding (4 + 6) + is_bigendian 1 + pad 1 + step 4 + data (4 + n):
    an ADC frame is 1 MiB + 56 bytes, a latent 256 + 56, a map 131072 + 56."""
    from radar_repr_ros.bench.graph_bench import message_bytes

    sizes = message_bytes(bag)
    assert sizes[itf.TOPIC_ADC] == 1_048_576 + 56
    assert sizes[itf.TOPIC_RD] == sizes[itf.TOPIC_RA] == 256 * 128 * 4 + 56
    assert sizes[itf.TOPIC_LATENT] == 2 * 32 * 4 + 56
    assert (
        sizes[itf.estimate_topic("distance")] < 64
    )  # the radio-link argument: tens of bytes per estimate


def test_is_external_shutdown_tells_rclpys_shutdown_from_other_errors():
    """``radar-repr pipeline`` ends a run shut down from outside as an interrupt; it asks
    nodes/graph.py, so that the CLI itself never imports rclpy (test_architecture.py)."""
    from rclpy.executors import ExternalShutdownException

    from radar_repr_ros.nodes.graph import is_external_shutdown

    assert is_external_shutdown(ExternalShutdownException())
    assert not is_external_shutdown(KeyboardInterrupt())
    assert not is_external_shutdown(RuntimeError("context is not valid"))


@pytest.mark.ros
def test_use_sim_time_follows_the_replay_clock(bag, ctx):
    """With use_sim_time the nodes' clocks are bag time from /clock; the graph still finishes
    (its housekeeping timers run on the steady clock, not on a clock that stops with the
    replay)."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes.graph import GraphSpec, InProcessGraph

    sim = {"use_sim_time": True}
    spec = GraphSpec(
        bags=[str(bag)],
        model=None,
        extra={"dsp_node": sim, "baseline_node": sim, "evaluator_node": sim},
    )
    graph = InProcessGraph(spec, context=ctx)
    try:
        assert graph.run(TIMEOUT)
        now_ns = graph.evaluator.get_clock().now().nanoseconds
        assert graph.evaluator.stage_counts()["baseline_node"]["processed"] == FRAMES
    finally:
        graph.close()
    with RadarBagReader(bag) as r:
        assert (
            r.start_ns <= now_ns <= r.end_ns + 1
        )  # bag time, not wall time (wall time is decades later)


@pytest.mark.ros
def test_evaluator_node_process_writes_a_partial_report_on_sigint(tmp_path, ctx):
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos

    report = tmp_path / "ev"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ctx.get_domain_id()))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.nodes.evaluator_node",
            "--ros-args",
            "-p",
            f"report_dir:={report}",
        ],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=sigint_default,
    )
    try:
        ex = SingleThreadedExecutor(context=ctx)
        probe = Probe(ctx, ex)
        progress = []
        probe.node.create_subscription(
            String, itf.TOPIC_EVAL_PROGRESS, progress.append, qos(itf.EVENTS)
        )
        probe.wait(lambda: len(progress) >= 2)  # its 1 s timer runs: the node is spinning
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "Traceback" not in err, err[-2000:]
    assert json.loads((report / "results.json").read_text())["partial"] is True


@pytest.mark.ros
def test_evaluator_excludes_and_counts_a_frame_in_a_mocap_gap(ctx):
    """Radar at x = 1 + t facing a wall at x = 5; poses stop for 150 ms around the frame at
    0.6 s."""
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import EstimatePublishers, qos
    from radar_repr_ros.nodes.evaluator_node import EvaluatorNode
    from radar_repr_ros.sim.scene import Plane, Scene

    wall = Plane(
        name="front",
        kind="wall",
        center=[5.0, 0.0, 1.5],
        normal=[-1.0, 0.0, 0.0],
        u_axis=[0.0, 1.0, 0.0],
        half_extent=[5.0, 2.0],
    )
    scene = Scene(name="gap", seed=0, planes=[wall], task_walls=["front"])
    scene.radar_mount.translation = np.zeros(3)
    cfg = RadarConfig()
    ex = SingleThreadedExecutor(context=ctx)
    node = EvaluatorNode(context=ctx, parameter_overrides=_params(evaluation=True, learned=""))
    ex.add_node(node)
    probe = Probe(ctx, ex)
    events = probe.node.create_publisher(String, itf.TOPIC_REPLAY_EVENTS, qos(itf.EVENTS))
    poses = probe.publisher(PoseStamped, itf.TOPIC_POSE)
    out = EstimatePublishers(probe.node, itf.BASELINE_PREFIX, evaluation=True)
    probe.wait(lambda: probe.node.count_subscribers(itf.TOPIC_POSE) > 0)
    pose_t = [t for t in np.arange(0, 1.2, 0.01) if t < 0.555 or t > 0.695]
    events.publish(
        String(
            data=json.dumps(
                {
                    "event": "bag_start",
                    "index": 0,
                    "path": "gap",
                    "frames": 5,
                    "poses": len(pose_t),
                    "scene": scene.to_dict(),
                    "config": cfg.to_json(),
                }
            )
        )
    )
    for t in pose_t:
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(t * 1e9)), 10**9)
        msg.pose.position.x, msg.pose.position.z, msg.pose.orientation.w = 1.0 + t, 1.5, 1.0
        poses.publish(msg)
    from std_msgs.msg import Header

    for k in range(5):
        header = Header(frame_id="radar_link")
        header.stamp.sec, header.stamp.nanosec = divmod(k * 200_000_000, 10**9)
        out.publish(header, {"distance": np.array([4.0 - 0.2 * k]), "velocity": np.array([1.0])})
    events.publish(
        String(
            data=json.dumps({"event": "bag_end", "index": 0, "frames": 5, "poses": len(pose_t)})
        )
    )
    probe.wait(
        lambda: (
            probe.counter("evaluator_node", "pose_gap_frames") == 1
            and node.live.bag_done(node.live.bags[0])
        )
    )
    st = node.live.results()["radar"]["distance"]
    assert st.count == 4  # 5 frames, the one in the gap excluded
    node.destroy_node()
