"""recorder_node (issue 30 item 4): live radar topics -> a bag that RadarBagReader reads back
bit-exact, written atomically (nothing at ``out`` until it is complete), in-process (own
Context + SingleThreadedExecutor), plus one process run for Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.bags import CFG, MOUNT, SCENE
from helpers.graph import domain_ids, isolate_ros_domain, ros_context, spin_until
from helpers.process import sigint_default

from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.bag.writer import RadarBagWriter

pytestmark = pytest.mark.ros
_DOMAINS = domain_ids(isolate_ros_domain() + 91)
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.codec import adc_image_fields, fill_image  # noqa: E402

TIMEOUT = 10.0
T0 = 1_000_000_000
PERIOD = 200_000_000  # 5 Hz


def frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` int16 I/Q frames of :data:`CFG` over the whole int16 range."""
    rng = np.random.default_rng(seed)
    return [
        rng.integers(-32768, 32768, size=CFG.cube_shape + (2,), dtype=np.int16) for _ in range(n)
    ]


def poses(n: int, seed: int = 1):
    """``n`` poses at 50 Hz from T0 - 0.1 s: stamps (n,), positions (n, 3), unit quaternions."""
    rng = np.random.default_rng(seed)
    stamps = T0 - 100_000_000 + 20_000_000 * np.arange(n, dtype=np.int64)
    quats = rng.normal(size=(n, 4))
    return stamps, rng.normal(size=(n, 3)), quats / np.linalg.norm(quats, axis=1, keepdims=True)


@contextmanager
def rig(tmp_path, **params):
    """The recorder (``out`` = tmp_path/bag unless given) and a driver node publishing
    radar/config, radar/adc and /mocap/pose into it, spun by one executor."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos, topic_qos
    from radar_repr_ros.nodes.recorder_node import RecorderNode

    values = {"out": str(tmp_path / "bag"), **params}
    with ros_context(next(_DOMAINS)) as ctx:
        node = RecorderNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
        driver = rclpy.create_node("driver", context=ctx)
        pubs = SimpleNamespace(
            config=driver.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)),
            adc=driver.create_publisher(
                Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, False, role="publisher")
            ),
            pose=driver.create_publisher(
                PoseStamped, itf.TOPIC_POSE, topic_qos(itf.TOPIC_POSE, False, role="publisher")
            ),
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(driver)
        rig = SimpleNamespace(
            node=node, pubs=pubs, executor=executor, out=tmp_path / "bag", poses_sent=0
        )
        try:
            spin_until(
                executor,
                lambda: pubs.adc.get_subscription_count() and pubs.pose.get_subscription_count(),
                TIMEOUT,
            )
            yield rig
        finally:
            executor.remove_node(driver)
            driver.destroy_node()
            if node in executor.get_nodes():
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown(timeout_sec=1.0)


def send_config(rig, cfg=CFG) -> None:
    from std_msgs.msg import String

    rig.pubs.config.publish(String(data=cfg.to_json()))
    spin_until(rig.executor, lambda: rig.node.config.config is not None, TIMEOUT)


def adc(stamp: int, iq: np.ndarray, frame_id: str = CFG.frame_id):
    from sensor_msgs.msg import Image

    msg = fill_image(Image(), adc_image_fields(iq))
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), 10**9)
    return msg


def pose_msg(stamp: int, p, q):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = itf.MOCAP_FRAME_ID
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), 10**9)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
    (
        msg.pose.orientation.x,
        msg.pose.orientation.y,
        msg.pose.orientation.z,
        msg.pose.orientation.w,
    ) = map(float, q)
    return msg


def stream(rig, cubes, stamps, pose_data=None, frame_id=CFG.frame_id, expect=None) -> None:
    """Publish the poses and frames in stamp order (poses up to each frame first) and spin
    until the recorder has taken ``expect`` frames (default: all)."""
    ps, pp, pq = pose_data if pose_data is not None else (np.zeros(0, np.int64), (), ())

    def poses_in() -> int:
        return rig.node.diag.counters.get("poses_written", 0) + len(rig.node._poses)

    i = 0
    for stamp, cube in zip(stamps, cubes, strict=True):
        while i < len(ps) and ps[i] <= stamp:
            rig.pubs.pose.publish(pose_msg(ps[i], pp[i], pq[i]))
            i += 1
        spin_until(rig.executor, lambda i=i: poses_in() >= rig.poses_sent + i, TIMEOUT)
        seen = rig.node.diag.counters.get("seen", 0)
        rig.pubs.adc.publish(adc(stamp, cube, frame_id))
        spin_until(rig.executor, lambda s=seen: rig.node.diag.counters.get("seen", 0) > s, TIMEOUT)
    for k in range(i, len(ps)):
        rig.pubs.pose.publish(pose_msg(ps[k], pp[k], pq[k]))
    want = len(cubes) if expect is None else expect
    spin_until(
        rig.executor,
        lambda: poses_in() >= len(ps) + rig.poses_sent,
        TIMEOUT,
    )
    rig.poses_sent += len(ps)
    assert rig.node.frames_accepted == want, rig.node.diag.counters


def partials(tmp_path) -> list:
    return sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".partial"))


def test_recording_round_trips_bit_exact_and_appears_only_when_complete(tmp_path):
    """Frames (int16 over the whole range), stamps, poses, config, scene and mount come back
    from RadarBagReader exactly; ``out`` does not exist while recording, and destroying the node
    (main_loop's Ctrl-C path) finishes it."""
    scene_file = tmp_path / "scene.json"
    scene = dict(SCENE, radar_mount=MOUNT)
    scene_file.write_text(json.dumps(scene))
    cubes = frames(6)
    stamps = [T0 + k * PERIOD for k in range(6)]
    pose_data = poses(70)  # 0.9 s .. 2.28 s: some before the first frame, some after the last
    with rig(tmp_path, scene_file=str(scene_file)) as r:
        send_config(r)
        stream(r, cubes, stamps, pose_data)
        assert not r.out.exists() and len(partials(tmp_path)) == 1  # being written, hidden
        r.executor.remove_node(r.node)
        r.node.destroy_node()
    assert partials(tmp_path) == []
    with RadarBagReader(r.out) as bag:
        assert bag.config == CFG
        got = list(bag.iter_frames(complex_=False))
        assert [s for s, _ in got] == stamps
        for (_, iq), cube in zip(got, cubes, strict=True):
            np.testing.assert_array_equal(iq, cube)
            assert iq.dtype == np.int16
        np.testing.assert_array_equal(bag.frame_log_times(), stamps)
        ps, pp, pq = bag.read_poses()
        np.testing.assert_array_equal(ps, pose_data[0])
        np.testing.assert_array_equal(pp, pose_data[1])  # float64 through CDR: exact
        np.testing.assert_array_equal(pq, pose_data[2])
        assert bag.scene["name"] == SCENE["name"] and bag.scene["planes"] == SCENE["planes"]
        assert bag.radar_mount["parent"] == MOUNT["parent"]
        np.testing.assert_allclose(bag.radar_mount["translation"], MOUNT["translation"])
        assert bag.custom_data["radar_repr_ros.frames"] == "6"
        bag.check_frames()


def test_max_frames_finishes_the_bag_and_ends_the_node(tmp_path):
    cubes = frames(5)
    with rig(tmp_path, max_frames=3) as r:
        send_config(r)
        stream(r, cubes, [T0 + k * PERIOD for k in range(5)], expect=3)
        assert r.node.finished and r.node.exit_code == 0
        assert r.out.is_dir()  # renamed into place before the node is destroyed
    with RadarBagReader(r.out) as bag:
        assert bag.frame_count == 3
        for (_, iq), cube in zip(bag.iter_frames(complex_=False), cubes, strict=False):
            np.testing.assert_array_equal(iq, cube)


def test_max_duration_s_stops_at_the_first_frame_past_it(tmp_path):
    with rig(tmp_path, max_duration_s=0.5) as r:
        send_config(r)
        stream(r, frames(5), [T0 + k * PERIOD for k in range(5)], expect=3)  # 0, 0.2, 0.4 s
        assert r.node.finished
    with RadarBagReader(r.out) as bag:
        assert list(bag.frame_log_times()) == [T0, T0 + PERIOD, T0 + 2 * PERIOD]


def test_frames_out_of_order_duplicate_or_foreign_are_counted_not_recorded(tmp_path):
    cubes = frames(6)
    stamps = [T0, T0 + PERIOD, T0 + PERIOD, T0 + PERIOD // 2, T0 + 2 * PERIOD, T0 + 3 * PERIOD]
    with rig(tmp_path, frame_prefix="drone1/") as r:
        send_config(r)
        stream(r, cubes[:5], stamps[:5], frame_id="drone1/radar_link", expect=3)
        stream(r, cubes[5:], stamps[5:], frame_id="radar_link", expect=3)  # no prefix: foreign
        counters = dict(r.node.diag.counters)
        r.node.finish()
    assert counters["out_of_order"] == 1 and counters["foreign_frame"] == 1
    assert counters.get("conflict", 0) + counters.get("duplicate", 0) == 1
    with RadarBagReader(r.out) as bag:
        got = list(bag.iter_frames(complex_=False))
        assert [s for s, _ in got] == [T0, T0 + PERIOD, T0 + 2 * PERIOD]
        for (_, iq), k in zip(got, (0, 1, 4), strict=True):
            np.testing.assert_array_equal(iq, cubes[k])
        assert next(iter(bag.iter_raw([itf.TOPIC_ADC])))  # frame id stored without the prefix


def test_a_jump_back_in_time_is_not_recorded(tmp_path):
    """A jump back of more than the StampGate's reset (1 s: a looping replay, a restarted
    driver) would be admitted by the processing nodes; the bag keeps its order.  Before (no
    check of its own): 3 frames, the last one 5 s before the first."""
    cubes = frames(3)
    with rig(tmp_path) as r:
        send_config(r)
        stream(r, cubes, [T0 + 10 * PERIOD, T0 + 11 * PERIOD, T0 - 5 * 10**9], expect=2)
        assert r.node.diag.counters["out_of_order"] == 1
        r.node.finish()
    with RadarBagReader(r.out) as bag:
        assert list(bag.frame_log_times()) == [T0 + 10 * PERIOD, T0 + 11 * PERIOD]


def test_poses_delivered_after_their_frame_go_in_before_it(tmp_path):
    """The executor may hand a frame over before the poses stamped before it: the frame is held
    until the next one, so the poses still go in first (no late_poses).  Before (each frame
    written at once): late_poses 5."""
    stamps, pos, quat = poses(5)
    stamps = T0 - 50_000_000 + 10_000_000 * np.arange(5)  # 50 ms .. 10 ms before the frame
    with rig(tmp_path) as r:
        send_config(r)
        stream(r, frames(1), [T0])
        stream(r, [], [], (stamps, pos, quat), expect=1)  # delivered after the frame
        stream(r, frames(1, seed=5), [T0 + PERIOD], expect=2)
        counters = dict(r.node.diag.counters)
        r.node.finish()
    assert counters.get("late_poses", 0) == 0, counters
    with RadarBagReader(r.out) as bag:
        ps, pp, _ = bag.read_poses()
        np.testing.assert_array_equal(ps, stamps)
        np.testing.assert_array_equal(pp, pos)


def test_frames_before_the_config_are_held_then_recorded(tmp_path):
    cubes = frames(2)
    with rig(tmp_path) as r:
        stream(r, cubes, [T0, T0 + PERIOD], expect=0)
        send_config(r)
        assert r.node.frames_accepted == 2
        r.node.finish()
    with RadarBagReader(r.out) as bag:
        assert bag.frame_count == 2


def test_no_frame_no_bag(tmp_path):
    with rig(tmp_path) as r:
        send_config(r)
    assert not r.out.exists() and partials(tmp_path) == []


def test_existing_out_is_one_line_at_start_unless_overwrite(tmp_path):
    from radar_repr_ros.nodes.recorder_node import RecorderNode

    out = tmp_path / "bag"
    with RadarBagWriter(out, CFG) as w:
        w.write_frame(T0, frames(1)[0])
    with ros_context(next(_DOMAINS)) as ctx:
        with pytest.raises(SystemExit) as exc:
            RecorderNode(context=ctx, parameter_overrides=[Parameter("out", value=str(out))])
        text = str(exc.value)
        assert "\n" not in text and "exists" in text and str(out) in text, text
        other = tmp_path / "notabag"
        other.mkdir()
        (other / "x").write_text("keep")
        with pytest.raises(SystemExit, match="not a rosbag2 bag"):
            RecorderNode(
                context=ctx,
                parameter_overrides=[
                    Parameter("out", value=str(other)),
                    Parameter("overwrite", value=True),
                ],
            )
        assert (other / "x").read_text() == "keep"
        node = RecorderNode(
            context=ctx,
            parameter_overrides=[
                Parameter("out", value=str(out)),
                Parameter("overwrite", value=True),
            ],
        )
        node.destroy_node()  # no frame: the old bag stays as it was
    with RadarBagReader(out) as bag:
        assert bag.frame_count == 1


def test_ctrl_c_finishes_the_bag_of_a_node_process(tmp_path):
    """``python -m radar_repr_ros.nodes.recorder_node`` takes frames from this process, and one
    SIGINT ends it with exit 0 and a complete bag."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos, topic_qos

    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(CFG.to_json())
    out = tmp_path / "bag"
    domain = next(_DOMAINS)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.nodes.recorder_node",
            "--ros-args",
            "-p",
            f"out:={out}",
            "-p",
            f"config_file:={cfg_file}",
        ],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=sigint_default,
    )
    cubes = frames(4)
    try:
        from sensor_msgs.msg import Image

        with ros_context(domain) as ctx:
            driver = rclpy.create_node("driver", context=ctx)
            pub = driver.create_publisher(
                Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, False, role="publisher")
            )
            driver.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED))
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(driver)
            diags: list = []
            driver.create_subscription(
                DiagnosticArray, itf.TOPIC_DIAGNOSTICS, diags.append, qos(itf.DIAGNOSTICS)
            )

            def seen() -> int:
                values = [
                    int(v.value)
                    for d in diags
                    for st in d.status
                    if st.name.endswith("recorder_node")
                    for v in st.values
                    if v.key == "seen"
                ]
                return max(values, default=0)

            spin_until(executor, lambda: pub.get_subscription_count() > 0, 30.0)
            # the first frame again until the node has it: our side may see the subscription
            # before the node's side has matched our publisher (a copy that did arrive is a
            # duplicate, dropped); after it, reliable QoS delivers the rest
            for _ in range(20):
                pub.publish(adc(T0, cubes[0]))
                deadline = time.monotonic() + 1.5
                while not seen() and time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
                if seen():
                    break
            for k, cube in enumerate(cubes[1:], 1):
                pub.publish(adc(T0 + k * PERIOD, cube))
            # the node's partial bag holds them once its writer has opened; reliable QoS
            spin_until(executor, lambda: partials(tmp_path), TIMEOUT)
            for _ in range(20):
                executor.spin_once(timeout_sec=0.05)
            proc.send_signal(signal.SIGINT)
            log, _ = proc.communicate(timeout=20)
            executor.shutdown(timeout_sec=1.0)
            driver.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log
    assert "Traceback" not in log and "FATAL" not in log and "rosout" not in log, log
    assert partials(tmp_path) == []
    with RadarBagReader(out) as bag:
        got = list(bag.iter_frames(complex_=False))
        assert len(got) == 4, log
        for (_, iq), cube in zip(got, cubes, strict=True):
            np.testing.assert_array_equal(iq, cube)


def test_a_replayed_simulated_bag_records_bit_exact_and_trains(tmp_path, capsys):
    """replay_node -> recorder_node (the scene given as scene_file): frames, stamps, poses,
    config and mount equal the simulated bag's, and ``radar-repr train`` runs on the
    recording."""
    from helpers.cli import run_cli
    from helpers.graph import simulate_bag

    from radar_repr_ros.config.radar_config import RadarConfig
    from radar_repr_ros.nodes.recorder_node import RecorderNode
    from radar_repr_ros.nodes.replay_node import ReplayNode

    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(RadarConfig(num_chirps=16, num_samples=64).to_json())
    src = simulate_bag(tmp_path / "src", "wall", 10, 3, "--config", cfg_file)
    with RadarBagReader(src) as bag:
        (tmp_path / "scene.json").write_text(json.dumps(bag.scene))
    out = tmp_path / "rec"
    with ros_context(next(_DOMAINS)) as ctx:
        values = {"out": str(out), "scene_file": str(tmp_path / "scene.json")}
        rec = RecorderNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
        values = {"bags": [str(src)], "rate": 2.0, "min_config_subscribers": 1}
        rep = ReplayNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(rec)
        executor.add_node(rep)
        spin_until(executor, lambda: rep.finished and rec.frames_accepted == 10, 30.0)
        for _ in range(10):  # the last poses
            executor.spin_once(timeout_sec=0.02)
        rec.finish()
        executor.shutdown(timeout_sec=1.0)
        rep.destroy_node()
        rec.destroy_node()
    with RadarBagReader(src) as a, RadarBagReader(out) as b:
        assert b.config == a.config and b.radar_mount == a.radar_mount
        fa, fb = list(a.iter_frames(complex_=False)), list(b.iter_frames(complex_=False))
        assert [s for s, _ in fb] == [s for s, _ in fa]
        for (_, x), (_, y) in zip(fa, fb, strict=True):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(a.read_poses(), b.read_poses(), strict=True):
            np.testing.assert_array_equal(x, y)
    rc, _, err = run_cli(
        capsys,
        "train",
        "rd",
        out,
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--out",
        tmp_path / "train",
        "--quiet",
        "--threads",
        "1",
    )
    assert rc == 0, err
    assert (tmp_path / "train" / "rd_encoder.safetensors").is_file()
