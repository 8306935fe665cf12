"""Namespaces: every node opens its topics relative, so ``-r __ns:=/drone1`` moves a whole graph
under /drone1; parameter files keyed ``/**/<node>`` apply in any namespace; the replay's
``frame_prefix`` rewrites the frame ids of the 1 MiB ADC frames without decoding them; and two
graphs in two namespaces of one DDS domain each evaluate their own bag, exactly as offline."""

import json

import numpy as np
import pytest
from helpers.graph import (
    assert_results_match,
    domain_ids,
    evaluate_offline,
    isolate_ros_domain,
    rd_spec,
    ros_context,
    simulate_bag,
    spin_until,
)

from radar_repr_ros import interfaces as itf
from radar_repr_ros.nodes.playlist import (
    cdr_header_frame_id,
    cdr_header_stamp_ns,
    with_header_frame_id,
)

_DOMAINS = domain_ids(isolate_ros_domain() + 61)


# --- names (pure) -------------------------------------------------------------------------------


def test_nodes_open_contract_topics_relative_and_the_shared_ones_absolute():
    assert itf.node_topic(itf.TOPIC_ADC) == "radar/adc"
    assert itf.node_topic(itf.estimate_topic("distance", itf.BASELINE_PREFIX)) == (
        "radar/baseline/wall_distance"
    )
    for shared in (itf.TOPIC_CLOCK, itf.TOPIC_TF_STATIC, itf.TOPIC_DIAGNOSTICS):
        assert itf.node_topic(shared) == shared
    assert itf.resolve_topic(itf.TOPIC_LATENT, "/drone1") == "/drone1/radar/latent"
    assert itf.resolve_topic(itf.TOPIC_LATENT, "/") == "/radar/latent"  # as bags record it
    assert itf.resolve_topic(itf.TOPIC_CLOCK, "/drone1") == "/clock"
    assert itf.resolve_topic(itf.TOPIC_POSE, "fleet/drone_2/") == "/fleet/drone_2/mocap/pose"


@pytest.mark.parametrize("bad", ["/2drone", "drone-1", "/drone 1", "dr\u00f6ne"])
def test_a_namespace_ros_refuses_is_refused_with_one_sentence(bad):
    with pytest.raises(ValueError, match="namespace"):
        itf.normalize_namespace(bad)


def test_frame_prefix_applies_to_the_drones_frames_not_to_the_shared_world():
    assert itf.frame("radar_link", "drone1/") == "drone1/radar_link"
    assert itf.frame("base_link", "") == "base_link"
    assert itf.frame(itf.MOCAP_FRAME_ID, "drone1/") == itf.MOCAP_FRAME_ID


# --- the ADC header rewritten in place ----------------------------------------------------------


def _image_cdr(frame_id: str, little_endian: bool) -> tuple[bytes, object]:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Image, Header, Time = (
        store.types[t]
        for t in ("sensor_msgs/msg/Image", "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    )
    data = np.random.default_rng(1).integers(0, 256, 4 * 6 * 4, dtype=np.uint8)
    msg = Image(
        header=Header(stamp=Time(sec=12, nanosec=345_000_000), frame_id=frame_id),
        height=4,
        width=6,
        encoding="16SC2",
        is_bigendian=0,
        step=24,
        data=data,
    )
    raw = store.serialize_cdr(msg, "sensor_msgs/msg/Image", little_endian=little_endian)
    return bytes(raw), store


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("prefix", ["", "d/", "dr/", "dro/", "drone1/", "fleet/drone_12/"])
def test_with_header_frame_id_gives_the_message_a_decoder_reads_back(prefix, little_endian):
    """Every string length mod 4 (the padding after the frame id changes with it), both byte
    orders; decoded by rosbags, not by our own reader."""
    raw, store = _image_cdr("radar_link", little_endian)
    out = with_header_frame_id(raw, prefix + "radar_link")
    before = store.deserialize_cdr(raw, "sensor_msgs/msg/Image")
    after = store.deserialize_cdr(out, "sensor_msgs/msg/Image")
    assert after.header.frame_id == prefix + "radar_link" == cdr_header_frame_id(out)
    assert cdr_header_stamp_ns(out) == 12_345_000_000
    for field in ("height", "width", "encoding", "is_bigendian", "step"):
        assert getattr(after, field) == getattr(before, field), field
    assert np.array_equal(after.data, before.data)
    # the bytes grow by the prefix, rounded with the padding to a multiple of 4 at most
    assert 0 <= len(out) - len(raw) - len(prefix) < 4 or len(prefix) == 0


def test_with_header_frame_id_refuses_a_truncated_message():
    raw, _ = _image_cdr("radar_link", True)
    with pytest.raises(ValueError, match="overruns"):
        with_header_frame_id(raw[:18], "drone1/radar_link")


# --- parameter files in a namespace -------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.parametrize("key,applies", [("/**/dsp_node", True), ("dsp_node", False)])
def test_a_params_file_keyed_for_any_namespace_applies_under_one(tmp_path, key, applies):
    """The shipped files are keyed ``/**/dsp_node``: under ``__ns:=/drone1`` the value holds.
    The old key ``dsp_node`` matches only the root namespace: the mutant shows the test fails
    when the key is wrong (the value stays the default)."""
    import yaml

    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    from radar_repr_ros.nodes.dsp_node import DspNode

    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({key: {"ros__parameters": {"pfa": 0.002}}}))
    ctx = Context()
    rclpy.init(
        context=ctx,
        domain_id=next(_DOMAINS),
        args=["--ros-args", "-r", "__ns:=/drone1", "--params-file", str(path)],
    )
    try:
        node = DspNode(context=ctx)
        try:
            assert node.get_fully_qualified_name() == "/drone1/dsp_node"
            assert node.get_parameter("pfa").value == (0.002 if applies else 1e-4)
            names = {pub.topic_name for pub in node.publishers}
            assert "/drone1/radar/range_doppler" in names and "/diagnostics" in names
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# --- two drones in one domain -------------------------------------------------------------------

FRAMES = 6


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    from radar_repr_ros.models.testing import tiny_weights

    root = tmp_path_factory.mktemp("weights")
    tiny_weights(root, "rd")
    return root


@pytest.mark.ros
def test_two_graphs_in_two_namespaces_of_one_domain_each_equal_offline(tmp_path, weights):
    """Before: every topic was absolute and both encoders ate each other's maps.  Now the two
    graphs share one DDS domain (and /diagnostics, /clock) but nothing else: each evaluator's
    report equals offline ``evaluate`` on its own bag, no foreign publisher or stray frame is
    counted, and every graph topic lives under its namespace."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from radar_repr_ros.nodes._ros import topic_qos
    from radar_repr_ros.nodes.graph import InProcessGraph

    domain = next(_DOMAINS)
    runs = {}
    for ns, seed in (("/drone1", 2), ("/drone2", 7)):
        bag = simulate_bag(tmp_path / f"wall{seed}", "wall", FRAMES, seed=seed)
        spec = rd_spec(bag, weights, tmp_path / ns.strip("/"), rate=0.0)
        spec.namespace, spec.domain_id = ns, domain
        spec.extra = {"replay_node": {"frame_prefix": ns.strip("/") + "/"}}
        runs[ns] = (bag, spec)

    graphs = {}
    try:
        for ns, (_, spec) in runs.items():
            graphs[ns] = InProcessGraph(spec)
        with ros_context(domain) as ctx:
            probe_exec = SingleThreadedExecutor(context=ctx)
            probe = rclpy.create_node("namespace_probe", context=ctx)
            map_frames = {ns: set() for ns in runs}
            for ns in runs:
                probe.create_subscription(
                    Image,
                    itf.resolve_topic(itf.TOPIC_RD, ns),
                    lambda m, ns=ns: map_frames[ns].add(m.header.frame_id),
                    topic_qos(itf.TOPIC_RD, True, role="subscriber"),
                )
            probe_exec.add_node(probe)
            deadline = time.monotonic() + 120.0
            topics = set()
            while not all(g.evaluator.finished for g in graphs.values()):
                assert time.monotonic() < deadline, "the two graphs did not finish"
                for g in graphs.values():
                    g.executor.spin_once(timeout_sec=0.01)
                probe_exec.spin_once(timeout_sec=0.0)
                topics |= {t for t, _ in probe.get_topic_names_and_types()}
            spin_until(probe_exec, lambda: all(map_frames.values()), 10.0)
            probe.destroy_node()
            probe_exec.shutdown()
        faults = {ns: g.evaluator.integrity_faults() for ns, g in graphs.items()}
        stages = {ns: g.evaluator.stage_counts() for ns, g in graphs.items()}
    finally:
        for g in graphs.values():
            g.close()

    shared = {"/rosout", "/parameter_events", *itf.GLOBAL_TOPICS}
    ours = topics - shared
    assert ours, "the probe saw no topic"
    for ns in runs:
        assert itf.resolve_topic(itf.TOPIC_LATENT, ns) in ours
    stray = sorted(t for t in ours if not t.startswith(("/drone1/", "/drone2/")))
    assert stray == [], stray  # no graph topic outside its namespace
    for ns, (bag, _) in runs.items():
        # the replay's frame_prefix reached the maps (dsp_node keeps the ADC header)
        assert map_frames[ns] == {ns.strip("/") + "/radar_link"}, map_frames
        assert faults[ns] == {}, (ns, faults[ns])
        # each evaluator counts only its own stages (the other graph reports on /diagnostics too)
        assert stages[ns]["encoder_node"]["processed"] == FRAMES, (ns, stages[ns])
        offline = evaluate_offline(bag, weights, tmp_path / f"offline{ns.strip('/')}")
        live = json.loads((tmp_path / ns.strip("/") / "results.json").read_text())
        assert_results_match(live, offline)
