"""Parameters a running node takes (issue 32 item 5): ``pfa``, ``cfar_method`` and
``detections`` of dsp_node and ``rate`` of replay_node are set on the running node and change
what it does from the next frame on; a bad value is refused with its reason, and a parameter
that needs a restart is refused and says so in its descriptor."""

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

_DOMAINS = domain_ids(isolate_ros_domain() + 131)
rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.config import RadarConfig  # noqa: E402
from radar_repr_ros.nodes._ros import qos, topic_qos  # noqa: E402
from radar_repr_ros.nodes.core import Pacer  # noqa: E402

TIMEOUT = 120.0  # the machine is shared: generous, and never a sleep


@pytest.fixture
def ctx():
    with ros_context(next(_DOMAINS)) as context:
        yield context


_params = ros_parameters


def _spin_until(executor, node, condition, timeout=TIMEOUT):
    spin_until_future(executor, node, condition, timeout, period_s=0.01)


def _set_by_service(executor, client, name, value):
    """``ros2 param set``: one SetParameters request through the node's parameter service."""
    assert client.wait_for_service(timeout_sec=TIMEOUT)
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
    assert future.done(), f"no answer to setting {name}"
    return future.result().results[0]


def test_pacer_keeps_bag_time_continuous_when_the_rate_changes():
    pacer = Pacer(1.0)
    pacer.start(0, 0)
    # 100 ms of wall time at rate 1: bag time 100 ms; from there at rate 4
    pacer.set_rate(4.0, next_bag_ns=200_000_000, wall_ns=100_000_000)
    assert pacer.wait_ns(200_000_000, 100_000_000) == 25_000_000  # 100 ms of bag / 4
    assert pacer.wait_ns(600_000_000, 100_000_000) == 125_000_000
    # as fast as allowed: everything due; back to a rate, the next message is due now
    pacer.set_rate(0.0, next_bag_ns=600_000_000, wall_ns=110_000_000)
    assert pacer.wait_ns(10**12, 110_000_000) == 0
    pacer.set_rate(2.0, next_bag_ns=600_000_000, wall_ns=120_000_000)
    assert pacer.wait_ns(600_000_000, 120_000_000) == 0
    assert pacer.wait_ns(800_000_000, 120_000_000) == 100_000_000


def test_dsp_node_takes_pfa_cfar_method_and_detections_while_running(ctx):
    """Each set goes through the node's parameter service (as ``ros2 param set`` does) and
    changes the next frame's detections: the cloud equals RadarDSP.detect with the new pfa /
    method on the same frame; ``detections: false`` destroys the /radar/detections publisher
    and ``true`` brings it back.  (Before: every set refused, "read-only".)"""
    from sensor_msgs.msg import Image, PointCloud2
    from std_msgs.msg import String

    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.nodes.dsp_node import DspNode

    cfg = RadarConfig()
    node = DspNode(
        context=ctx,
        parameter_overrides=_params(backend="numpy", evaluation=True, detections=True, pfa=1e-6),
    )
    user = rclpy.create_node("user", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (node, user):
        ex.add_node(n)
    clouds, maps = [], []
    user.create_subscription(
        PointCloud2,
        itf.TOPIC_DETECTIONS,
        clouds.append,
        topic_qos(itf.TOPIC_DETECTIONS, True, role="subscriber"),
    )
    user.create_subscription(
        Image, itf.TOPIC_RD, maps.append, topic_qos(itf.TOPIC_RD, True, role="subscriber")
    )
    pub_cfg = user.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED))
    pub_adc = user.create_publisher(
        Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, True, role="publisher")
    )
    client = user.create_client(SetParameters, "/dsp_node/set_parameters")
    pub_cfg.publish(String(data=cfg.to_json()))
    frame = adc_msg(cfg, 0, seed=3)
    from radar_repr_ros.codec import adc_from_msg, int16_iq_to_complex

    cube = int16_iq_to_complex(adc_from_msg(frame, cfg))
    dsp = RadarDSP(cfg, backend="numpy")
    rd, ra = dsp.maps(cube)
    period_ns = round(cfg.frame_period_s * 1e9)
    sent = [0]

    def next_cloud(cloud=True):
        """Send the same frame at the next stamp; wait for its RD map and (``cloud``) its
        detections; the last cloud received, or None."""
        frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(sent[0] * period_ns, 10**9)
        sent[0] += 1
        had = len(clouds)
        pub_adc.publish(frame)
        _spin_until(ex, user, lambda: len(maps) == sent[0] and len(clouds) > had - (not cloud))
        return clouds[-1] if clouds else None

    def expected(method, pfa):
        return len(dsp.detect(cube, method=method, pfa=pfa, rd_map=rd, ra_map=ra))

    try:
        _spin_until(ex, user, lambda: pub_adc.get_subscription_count() > 0)
        strict = next_cloud()
        assert strict.width == expected("ca", 1e-6)
        result = _set_by_service(ex, client, "pfa", 0.05)
        assert result.successful, result.reason
        loose = next_cloud()
        assert loose.width == expected("ca", 0.05) and loose.width > strict.width
        result = _set_by_service(ex, client, "cfar_method", "os")
        assert result.successful, result.reason
        assert expected("os", 0.05) != expected("ca", 0.05)  # the method shows in the count
        assert next_cloud().width == expected("os", 0.05)
        assert (node.pfa, node.cfar_method) == (0.05, "os")

        result = _set_by_service(ex, client, "detections", False)
        assert result.successful, result.reason
        _spin_until(ex, user, lambda: user.count_publishers(itf.TOPIC_DETECTIONS) == 0)
        clouds.clear()
        assert next_cloud(cloud=False) is None  # the map came; no publisher, no cloud
        result = _set_by_service(ex, client, "detections", True)
        assert result.successful, result.reason
        _spin_until(ex, user, lambda: user.count_publishers(itf.TOPIC_DETECTIONS) == 1)
        _spin_until(ex, user, lambda: node.pub_det.get_subscription_count() > 0)
        cloud = next_cloud()
        assert cloud is not None and cloud.width == expected("os", 0.05)
    finally:
        ex.shutdown()
        for n in (node, user):
            n.destroy_node()


def test_bad_and_read_only_sets_are_refused_with_their_reason(ctx):
    """A value the start would refuse is refused at run time with the same reason, and changes
    nothing; a parameter read once at start is refused as read-only and its descriptor says to
    restart the node."""
    from radar_repr_ros.nodes._ros import READ_ONLY_NOTE, RUN_TIME_NOTE
    from radar_repr_ros.nodes.dsp_node import DspNode

    node = DspNode(context=ctx, parameter_overrides=_params(backend="numpy"))
    try:
        for name, value, words in (
            ("pfa", 1.0, "pfa=1.0 must be strictly between 0.0 and 1.0"),  # the open end
            ("pfa", 5.0, "out of range"),  # rclpy's own range check comes first
            ("cfar_method", "xx", "cfar_method='xx' is not one of ca, os"),
            ("detections", "yes", "Wrong parameter type"),
            ("backend", "torch", "read-only"),
            ("calibration_file", "/x.json", "read-only"),
        ):
            (result,) = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and words in result.reason, (name, result.reason)
        assert (node.pfa, node.cfar_method, node.pub_det) == (1e-4, "ca", None)
        assert node.get_parameter("pfa").value == 1e-4
        described = node.describe_parameter("backend")
        assert described.read_only and described.description.endswith(f"({READ_ONLY_NOTE})")
        assert "restart the node" in READ_ONLY_NOTE
        for name in ("pfa", "cfar_method", "detections"):
            described = node.describe_parameter(name)
            assert not described.read_only and RUN_TIME_NOTE in described.description, name
        # one bad value in an atomic set: nothing of it is applied
        result = node.set_parameters_atomically(_params(pfa=0.01, cfar_method="zz"))
        assert not result.successful and node.pfa == 1e-4
    finally:
        node.destroy_node()


def test_replay_rate_set_while_playing_paces_the_next_frames(ctx, tmp_path):
    """``rate`` 1 -> 5 on a playing replay: the frames after the change come 5 times as fast
    (bag time over wall time of their arrivals, within 40 %), the ones before at 1.  A bad rate
    is refused with its reason; ``bags`` is read-only.  (Before: refused, "read-only".)"""
    from sensor_msgs.msg import Image

    from radar_repr_ros.nodes.replay_node import ReplayNode
    from radar_repr_ros.sim.generate import simulate_bag

    bag = tmp_path / "wall"
    simulate_bag("wall", 16, 0, bag)
    node = ReplayNode(
        context=ctx,
        # evaluation: the replay waits for our subscription, and none of the frames is lost
        parameter_overrides=_params(
            bags=[str(bag)], rate=1.0, batch_ms=0.0, evaluation=True, wait_for_evaluator=False
        ),
    )
    user = rclpy.create_node("user", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (node, user):
        ex.add_node(n)
    arrivals = []  # (wall s, bag s) of each frame

    def arrived(msg):
        arrivals.append((time.monotonic(), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))

    user.create_subscription(
        Image, itf.TOPIC_ADC, arrived, topic_qos(itf.TOPIC_ADC, True, role="subscriber")
    )
    try:
        for value, words in ((-1.0, "out of range"), (float("nan"), "out of range")):
            (result,) = node.set_parameters([Parameter("rate", value=value)])
            assert not result.successful and words in result.reason, result.reason
        (result,) = node.set_parameters([Parameter("bags", value=["/elsewhere"])])
        assert not result.successful and "read-only" in result.reason
        _spin_until(ex, user, lambda: len(arrivals) >= 4)
        (result,) = node.set_parameters([Parameter("rate", value=5.0)])
        assert result.successful, result.reason
        changed = len(arrivals)
        _spin_until(ex, user, lambda: node.finished and len(arrivals) == 16)
    finally:
        ex.shutdown()
        for n in (node, user):
            n.destroy_node()

    def speed(part):
        (w0, b0), (w1, b1) = part[0], part[-1]
        return (b1 - b0) / (w1 - w0)

    before, after = speed(arrivals[:changed]), speed(arrivals[changed + 1 :])
    print(f"replay speed before {before:.2f}, after {after:.2f}")
    assert 0.6 < before < 1.4, arrivals
    assert 3.0 < after < 7.0, arrivals


# --- config_file: a driver that publishes only radar/adc (issue 32 item 7) ---------------------
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
TI_CFG = ROOT / "configs" / "iwr1443_table1.cfg"


class _DspGraph:
    """dsp_node (``overrides``) and a user node that publishes ADC frames (and, when asked,
    /radar/config) and collects the RD and RA maps, all in one executor."""

    def __init__(self, ctx, **overrides):
        from sensor_msgs.msg import Image
        from std_msgs.msg import String

        from radar_repr_ros.nodes.dsp_node import DspNode

        self.node = DspNode(
            context=ctx, parameter_overrides=_params(backend="numpy", evaluation=True, **overrides)
        )
        self.user = rclpy.create_node("user", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in (self.node, self.user):
            self.ex.add_node(n)
        self.maps = {itf.TOPIC_RD: [], itf.TOPIC_RA: []}
        for topic, got in self.maps.items():
            self.user.create_subscription(
                Image, topic, got.append, topic_qos(topic, True, role="subscriber")
            )
        self.pub_cfg = self.user.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED))
        self.pub_adc = self.user.create_publisher(
            Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, True, role="publisher")
        )
        self.sent = 0

    def frame(self, cfg, seed):
        """Send one random frame of ``cfg``; returns its (RD, RA) maps as received."""
        from radar_repr_ros.codec import map_from_msg

        _spin_until(self.ex, self.user, lambda: self.pub_adc.get_subscription_count() > 0)
        self.pub_adc.publish(adc_msg(cfg, self.sent * round(cfg.frame_period_s * 1e9), seed))
        self.sent += 1
        _spin_until(
            self.ex, self.user, lambda: all(len(m) == self.sent for m in self.maps.values())
        )
        return tuple(map_from_msg(self.maps[t][-1]) for t in (itf.TOPIC_RD, itf.TOPIC_RA))

    def close(self):
        self.ex.shutdown()
        for n in (self.node, self.user):
            n.destroy_node()


def _expected_maps(cfg, seed):
    from radar_repr_ros.codec import adc_from_msg, int16_iq_to_complex
    from radar_repr_ros.dsp import RadarDSP

    cube = int16_iq_to_complex(adc_from_msg(adc_msg(cfg, 0, seed), cfg))
    return RadarDSP(cfg, backend="numpy").maps(cube)


def _small_config():
    """A config other than the default (64 chirps), so that the file is seen to be used."""
    return RadarConfig().replace(num_chirps=64)


@pytest.mark.parametrize("kind", ["json", "ti_cfg"])
def test_dsp_node_with_config_file_and_no_config_topic_processes_frames(ctx, tmp_path, kind):
    """A driver publishes only radar/adc: with ``config_file`` (a RadarConfig JSON of 64 chirps,
    or the shipped TI .cfg) the node takes frames of that config, and its maps equal RadarDSP's
    on the same frame.  (Before: no config_file parameter; the frames were held for a
    /radar/config that never came.)"""
    if kind == "json":
        cfg = _small_config()
        path = tmp_path / "radar.json"
        path.write_text(cfg.to_json())
    else:
        from radar_repr_ros.nodes._ros import load_config_file

        path, cfg = TI_CFG, load_config_file(str(TI_CFG))
    graph = _DspGraph(ctx, config_file=str(path))
    try:
        assert graph.node.config.config == cfg
        rd, ra = graph.frame(cfg, seed=5)
    finally:
        graph.close()
    want_rd, want_ra = _expected_maps(cfg, seed=5)
    assert rd.shape == want_rd.shape == (cfg.num_samples, cfg.num_chirps)
    np.testing.assert_allclose(rd, want_rd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ra, want_ra, rtol=1e-5, atol=1e-6)
    assert graph.node.diag.counters["processed"] == 1


def test_config_file_wins_over_a_different_config_topic(ctx, tmp_path):
    """Both present and disagreeing: the file wins (the node may have processed frames with it,
    and configs must never mix), the topic's config is refused as ``config_conflict`` with an
    error, and frames of the file's config go on; the same config on the topic is no fault."""
    cfg = _small_config()
    path = tmp_path / "radar.json"
    path.write_text(cfg.to_json())
    graph = _DspGraph(ctx, config_file=str(path))
    from std_msgs.msg import String

    try:
        graph.frame(cfg, seed=1)
        graph.pub_cfg.publish(String(data=cfg.to_json()))  # the same config: taken silently
        graph.frame(cfg, seed=2)
        graph.pub_cfg.publish(String(data=RadarConfig().to_json()))  # 128 chirps
        counters = graph.node.diag.counters
        _spin_until(graph.ex, graph.user, lambda: counters["config_conflict"] == 1)
        rd, _ = graph.frame(cfg, seed=3)
        assert graph.node.config.config == cfg and rd.shape[1] == 64
        assert counters["config_changed"] == 0 and counters["processed"] == 3
    finally:
        graph.close()


@pytest.mark.parametrize(
    "name,text,words",
    [
        ("missing.json", None, "No such file"),
        ("radar.json", "{not json", "not valid JSON"),
        ("radar.yaml", "num_chirps: -3\n", "num_chirps"),
        ("radar.cfg", "sensorStop\nprofileCfg 0 77\n", "profileCfg"),
    ],
)
def test_a_bad_config_file_stops_the_node_with_one_line(ctx, tmp_path, name, text, words):
    from radar_repr_ros.nodes.dsp_node import DspNode
    from radar_repr_ros.nodes.encoder_node import EncoderNode

    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    for cls in (DspNode, EncoderNode):
        with pytest.raises(SystemExit) as exc:
            cls(context=ctx, parameter_overrides=_params(config_file=str(path)))
        message = str(exc.value)
        assert "\n" not in message and "config_file=" in message, message
        assert str(path) in message and words in message, message
