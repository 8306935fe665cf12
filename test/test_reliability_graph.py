"""Reliability of the node graph (issue 16): no silent mixing of runs, no forged input accepted
unflagged, no hang on a mismatch, no orphan processes or leftovers.  Each test reproduces one
case of the outside review and fails on the code before the fix, for the reason given."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import assert_one_line_error, run_cli
from helpers.graph import (
    adc_msg,
    domain_ids,
    isolate_ros_domain,
    rd_spec,
    ros_context,
    simulate_bag,
    spin_until,
)
from helpers.process import sigint_default

_DOMAINS = domain_ids(isolate_ros_domain() * 7 + 131)
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from radar_repr_ros import codec  # noqa: E402
from radar_repr_ros import interfaces as itf  # noqa: E402

FRAMES = 6
TIMEOUT = 120.0


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    for name, scenario, seed in (("W", "wall", 5), ("T", "target", 6)):
        simulate_bag(root / name, scenario, FRAMES, seed)
    return root


@pytest.fixture
def ctx():
    with ros_context(next(_DOMAINS)) as context:
        yield context


def _spin_until(executor, condition, timeout=TIMEOUT):
    spin_until(executor, condition, timeout)


def _frame_stamps(bag) -> list[int]:
    from radar_repr_ros.bag.reader import RadarBagReader

    with RadarBagReader(bag) as r:
        return [int(stamp) for stamp, _iq in r.iter_frames(complex_=False)]


# --- case 2: two runs on one host -------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.compile
def test_two_pipelines_at_once_each_report_their_own_bag(bags, tmp_path):
    """Both runs inherit the same ROS_DOMAIN_ID; before the fix both used it, interleaved each
    other's frames and B's results.json named W's bag."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    procs = {
        name: subprocess.Popen(
            [
                sys.executable,
                "-m",
                "radar_repr_ros.cli.main",
                "pipeline",
                str(bags / name),
                "--model",
                "none",
                "--report",
                str(tmp_path / name),
                "--quiet",
                "--timeout",
                "120",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name in ("W", "T")
    }
    outs = {name: p.communicate(timeout=180) for name, p in procs.items()}
    for name, scenario in (("W", "wall"), ("T", "target")):
        assert procs[name].returncode == 0, outs[name]
        payload = json.loads((tmp_path / name / "results.json").read_text())
        assert [b["path"] for b in payload["bags"]] == [str(bags / name)], payload["bags"]
        assert [b["scenario"] for b in payload["bags"]] == [scenario]
        assert [b["frames"] for b in payload["bags"]] == [FRAMES]
        assert payload["integrity_faults"] == {}


def test_private_domains_are_distinct_while_held():
    from radar_repr_ros.nodes.domain import reserve_domain

    a = reserve_domain(start=7)
    b = reserve_domain(start=7)  # the same first choice: taken, so the next id
    try:
        assert a.domain_id != b.domain_id
        assert 1 <= a.domain_id <= 101 and 1 <= b.domain_id <= 101
    finally:
        a.release()
        b.release()
    c = reserve_domain(start=7)  # released: free again
    assert c.domain_id == a.domain_id
    c.release()


def test_the_test_helpers_take_their_domains_through_the_pipelines_lock():
    """Issue 34 row 23: the helpers picked ``10 + pid % 90`` unlocked, inside the ids that
    pipelines reserve, so a concurrent ``radar-repr pipeline`` could be given a test's domain."""
    from radar_repr_ros.nodes.domain import AUTO_DOMAIN_IDS, reserve_domain

    session = isolate_ros_domain()
    assert os.environ["ROS_DOMAIN_ID"] == str(session) and session in AUTO_DOMAIN_IDS
    pipeline = reserve_domain(start=AUTO_DOMAIN_IDS.index(session))  # starts its search there
    try:
        assert pipeline.domain_id != session  # the test session's id is held
        ids = domain_ids(AUTO_DOMAIN_IDS.index(pipeline.domain_id))  # starts at the held one
        handed = [next(ids) for _ in range(6)]
        assert pipeline.domain_id not in handed and session not in handed
        assert len(set(handed)) == 6
        # the last ids handed out are still held: a pipeline cannot be given them
        other = reserve_domain(start=AUTO_DOMAIN_IDS.index(handed[-1]))
        assert other.domain_id not in handed[-4:]
        other.release()
    finally:
        pipeline.release()


@pytest.mark.ros
def test_an_explicit_domain_that_carries_the_topics_is_refused(bags, weights, tmp_path):
    """--domain-id N joins N; a run already publishing there must stop the start, not mix."""
    from sensor_msgs.msg import Image

    from radar_repr_ros.nodes.graph import GraphError, InProcessGraph

    domain = next(_DOMAINS)
    other = rclpy.Context()
    rclpy.init(context=other, domain_id=domain)
    node = rclpy.create_node("other_run", context=other)
    node.create_publisher(Image, itf.TOPIC_ADC, 2)
    try:
        with pytest.raises(GraphError, match=f"domain {domain} already carries /radar/adc"):
            InProcessGraph(
                rd_spec(bags / "W", weights, tmp_path / "r", domain_id=domain, check_domain=True)
            )
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=other)


# --- cases 3 and 4: forged input is flagged ---------------------------------------------------


def _forge(kind, bag, cfg):
    """(message type, topic, messages) of one forgery."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image

    stamps = _frame_stamps(bag)
    if kind == "pose":  # 100 poses at (5, 5, 1) stamped inside the bag
        msgs = []
        for k in range(100):
            m = PoseStamped()
            m.header.frame_id = itf.MOCAP_FRAME_ID
            t = stamps[0] + k * (stamps[-1] - stamps[0]) // 100
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 10**9)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = 5.0, 5.0, 1.0
            m.pose.orientation.w = 1.0
            msgs.append(m)
        return PoseStamped, itf.TOPIC_POSE, msgs
    if kind == "adc":  # one extra frame at 2^31 s
        return Image, itf.TOPIC_ADC, [adc_msg(cfg, 2**31 * 10**9)]
    if kind == "latent":  # a well-formed latent with the stamp of every real frame
        msgs = []
        for s in stamps:
            m = codec.fill_image(
                Image(),
                codec.latent_image_fields(np.full(32, 3.0, np.float32), np.ones(32, np.float32)),
            )
            m.header.frame_id = itf.RADAR_FRAME_ID
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(s, 10**9)
            msgs.append(m)
        return Image, itf.TOPIC_LATENT, msgs
    raise AssertionError(kind)


@pytest.mark.ros
@pytest.mark.parametrize(
    "kind, stage_keys",
    [
        ("pose", {"evaluator_node/extra_poses", "evaluator_node/pose_order"}),
        ("adc", {"evaluator_node/unexpected_stamp"}),
        ("latent", {"task_node/conflict"}),
    ],
)
def test_forged_input_makes_the_run_not_complete(bags, weights, ctx, tmp_path, kind, stage_keys):
    """Before the fix each forgery gave exit 0, "complete": forged poses moved the velocity
    RMSE, a forged latent replaced the real one (the real one dropped as a "duplicate"), and an
    ADC frame at 2^31 s made results.json list 7 frames of a 6-frame bag."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes._ros import topic_qos
    from radar_repr_ros.nodes.graph import GraphError, InProcessGraph

    bag = bags / ("T" if kind != "adc" else "W")
    with RadarBagReader(bag) as r:
        cfg = r.config
    graph = InProcessGraph(rd_spec(bag, weights, tmp_path / "live", rate=1.0), context=ctx)
    forger = rclpy.create_node("forger", context=ctx)
    graph.executor.add_node(forger)
    msg_type, topic, msgs = _forge(kind, bag, cfg)
    pub = forger.create_publisher(msg_type, topic, topic_qos(topic, True, role="publisher"))
    sent = []

    def inject():  # once the graph runs; a latent forgery before the real latents
        live = graph.evaluator.live
        started = live.bags and live.bags[-1].path == str(bag)
        if not sent and (started or kind == "latent") and pub.get_subscription_count():
            for m in msgs:
                pub.publish(m)
            sent.append(len(msgs))

    forger.create_timer(0.05, inject)
    try:
        try:  # forged poses can hold the real ones out (they go back): the run then stalls, named
            graph.run(TIMEOUT, stall_s=5.0)
        except GraphError as exc:
            assert "foreign or forged input" in str(exc)
        graph.evaluator.finish(partial=True)  # what radar-repr pipeline does on a GraphError
        faults = graph.evaluator.integrity_faults()
    finally:
        graph.close()
    assert sent, "the forgery was never sent"
    assert stage_keys & faults.keys(), faults
    assert faults.get("evaluator_node/foreign_publishers", 0) >= 1, faults
    payload = json.loads((tmp_path / "live" / "results.json").read_text())
    assert payload["partial"] is True and payload["integrity_faults"] == faults
    assert [b["frames"] for b in payload["bags"]] == [
        FRAMES
    ]  # the 2^31 s frame is not a frame of the bag


def test_live_evaluation_refuses_bad_repeated_and_extra_poses():
    from radar_repr_ros.nodes.live_eval import LiveEvaluation

    live = LiveEvaluation(["radar"])
    live.start_bag(0, "b", 3, poses=3)
    q = (0.0, 0.0, 0.0, 1.0)
    assert live.add_pose(10, (0, 0, 1), q) == "ok"
    assert live.add_pose(10, (0, 0, 1), q) == "pose_order"  # repeats
    assert live.add_pose(9, (0, 0, 1), q) == "pose_order"  # goes back
    assert live.add_pose(11, (np.nan, 0, 1), q) == "bad_pose"
    assert live.add_pose(11, (0, 0, 1), (0.0, 0.0, 0.0, 2.0)) == "bad_pose"
    assert live.add_pose(11, (0, 0, 1), q) == "ok"
    assert live.add_pose(12, (0, 0, 1), q) == "ok"
    assert live.add_pose(13, (5, 5, 1), q) == "extra_poses"  # the bag announced 3
    assert len(live.bags[0].poses) == 3


def test_a_second_estimate_with_another_value_is_a_conflict_not_first_wins():
    from radar_repr_ros.nodes.live_eval import LiveEvaluation

    live = LiveEvaluation(["radar"], tasks=["distance"])
    live.start_bag(0, "b", 2)
    assert live.add_estimate("radar", "distance", 100, 2.0) == "complete"
    assert live.add_estimate("radar", "distance", 100, 2.0) == "duplicate"
    assert live.add_estimate("radar", "distance", 100, 2.5) == "conflict"
    assert live.add_estimate("radar", "distance", 100, float("nan")) == "conflict"
    assert live.bags[0].estimates[100][("radar", "distance")] == 2.0
    # the replay's bag_end names the real stamps: a frame at any other stamp leaves the bag
    assert live.add_estimate("radar", "distance", 2**31 * 10**9, 1.0) == "complete"
    assert live.end_bag(0, 2, stamps=[100, 200]) == 1
    assert sorted(live.bags[0].estimates) == [100] and live.bags[0].complete == 1
    assert live.add_estimate("radar", "distance", 300, 1.0) == "unexpected"
    assert live.add_estimate("radar", "distance", 200, 1.0) == "complete"


def test_stamp_gate_tells_a_duplicate_from_a_conflict():
    from radar_repr_ros.nodes.core import StampGate

    gate = StampGate()
    assert gate.check(5, b"abc") == "ok"
    assert gate.check(5, b"abc") == "duplicate"
    assert gate.check(5, b"abd") == "conflict"
    assert gate.check(6, b"x") == "ok"


def test_progress_claiming_more_than_was_published_is_clamped_and_counted():
    from radar_repr_ros.nodes.core import FlowControl

    flow = FlowControl(20)
    flow.new_bag(0)
    flow.published, flow.poses_published = 3, 30
    assert flow.progress_json('{"bag": 0, "complete": 99, "ready": true}') is True
    assert (flow.complete, flow.overclaims) == (3, 1)  # clamped to what was published, and counted
    assert flow.progress_json('{"bag": 0, "complete": 3, "poses": 30, "ready": true}') is True
    assert flow.overclaims == 1


# --- case 5, 6, 12: the pipeline checks what evaluate checks, before any node starts ----------


def test_pipeline_refuses_heads_fitted_on_another_encoder(bags, tmp_path, capsys):
    from radar_repr_ros.models.testing import tiny_weights

    tiny_weights(tmp_path / "a", "rd", seed=1)
    tiny_weights(tmp_path / "b", "rd", seed=2)
    (tmp_path / "a" / "rd_heads.safetensors").write_bytes(
        (tmp_path / "b" / "rd_heads.safetensors").read_bytes()
    )
    for mode in ([], ["--processes"]):
        rc, _out, err = run_cli(
            capsys,
            "pipeline",
            bags / "W",
            "--model",
            "rd",
            "--weights-dir",
            tmp_path / "a",
            "--quiet",
            "--timeout",
            "60",
            *mode,
        )
        assert_one_line_error(rc, err, "were fitted on encoder")


def test_pipeline_on_a_bag_without_radar_frames_is_one_line(tmp_path, capsys):
    from radar_repr_ros.bag.writer import RadarBagWriter
    from radar_repr_ros.config import RadarConfig

    bag = tmp_path / "empty"
    with RadarBagWriter(bag, RadarConfig(), {"name": "wall"}) as w:
        w.write_poses([1000], [[0.0, 0.0, 1.0]], [[0.0, 0.0, 0.0, 1.0]])
    rc, _out, err = run_cli(
        capsys, "pipeline", bag, "--model", "none", "--quiet", "--timeout", "60"
    )
    assert_one_line_error(rc, err, "has no radar frames", str(bag))


def _bag_of_128_samples(tmp_path):
    bag, cfg = tmp_path / "s128", tmp_path / "s128.json"
    cfg.write_text('{"num_samples": 128}')
    return simulate_bag(bag, "wall", 2, 3, "--config", cfg)


def test_pipeline_on_a_bag_of_another_config_than_the_weights_is_one_line(tmp_path, capsys):
    bag = _bag_of_128_samples(tmp_path)
    started = time.monotonic()
    rc, _out, err = run_cli(capsys, "pipeline", bag, "--quiet", "--timeout", "60")
    assert_one_line_error(rc, err, "radar config")
    assert (
        time.monotonic() - started < 30
    )  # before the fix: every frame dropped, wait for --timeout


def test_pipeline_refuses_bags_of_two_configs(bags, tmp_path, capsys):
    bag = _bag_of_128_samples(tmp_path)
    rc, _out, err = run_cli(capsys, "pipeline", bags / "W", bag, "--model", "none", "--quiet")
    assert_one_line_error(rc, err, "different radar configs")


# --- cases 10, 11, 12: no hang ------------------------------------------------------------------


@pytest.mark.ros
def test_a_malformed_latent_ahead_does_not_take_the_next_good_latents_place(weights, ctx):
    """task_node checked the order before validating: a bad latent stamped 0.3 s ahead made it
    drop the next good latent as out_of_order (and the pipeline waited for --timeout)."""
    from sensor_msgs.msg import Image

    from radar_repr_ros.nodes._ros import topic_qos
    from radar_repr_ros.nodes.task_node import TaskNode

    ex = SingleThreadedExecutor(context=ctx)
    node = TaskNode(
        context=ctx,
        parameter_overrides=[
            Parameter("evaluation", value=True),
            Parameter("model", value="rd"),
            Parameter("weights", value=str(weights / "rd_heads.safetensors")),
        ],
    )
    probe = rclpy.create_node("probe", context=ctx)
    for n in (node, probe):
        ex.add_node(n)
    from sensor_msgs.msg import Range

    got = []
    probe.create_subscription(
        Range,
        itf.estimate_topic("distance"),
        got.append,
        topic_qos(itf.estimate_topic("distance"), True, role="subscriber"),
    )
    pub = probe.create_publisher(
        Image, itf.TOPIC_LATENT, topic_qos(itf.TOPIC_LATENT, True, role="publisher")
    )
    try:
        _spin_until(ex, lambda: pub.get_subscription_count() > 0)
        bad = codec.fill_image(
            Image(), codec.latent_image_fields(np.zeros(32, np.float32), np.ones(32, np.float32))
        )
        bad.encoding = "8UC1"
        bad.header.stamp.sec, bad.header.stamp.nanosec = 1, 300_000_000
        good = codec.fill_image(
            Image(), codec.latent_image_fields(np.zeros(32, np.float32), np.ones(32, np.float32))
        )
        good.header.stamp.sec = 1
        pub.publish(bad)
        pub.publish(good)
        _spin_until(ex, lambda: got and node.diag.counters["bad_latent"] == 1, timeout=30)
        assert got[0].header.stamp.sec == 1 and got[0].header.stamp.nanosec == 0
        assert node.diag.counters["out_of_order"] == 0
    finally:
        node.destroy_node()
        probe.destroy_node()
        ex.shutdown()


@pytest.mark.ros
def test_a_second_different_config_is_refused_not_mixed(ctx):
    """A second valid /radar/config (slope halved) used to replace the first: the baseline row
    switched to it silently and the encoder dropped every later frame."""
    from std_msgs.msg import String

    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.dsp_node import DspNode

    ex = SingleThreadedExecutor(context=ctx)
    node = DspNode(
        context=ctx,
        parameter_overrides=[
            Parameter("evaluation", value=True),
            Parameter("backend", value="numpy"),
        ],
    )
    probe = rclpy.create_node("probe", context=ctx)
    for n in (node, probe):
        ex.add_node(n)
    first = RadarConfig(num_chirps=8, num_samples=32)
    second = first.replace(slope_hz_per_s=first.slope_hz_per_s / 2)
    pub = probe.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED))
    try:
        pub.publish(String(data=first.to_json()))
        _spin_until(ex, lambda: node.dsp is not None, timeout=60)
        pub.publish(String(data=second.to_json()))
        _spin_until(ex, lambda: node.diag.counters["config_changed"] == 1, timeout=30)
        assert node.dsp.config == first and node.config.config == first
    finally:
        node.destroy_node()
        probe.destroy_node()
        ex.shutdown()


@pytest.mark.ros
def test_a_stage_that_drops_every_frame_stops_the_run_naming_it(
    bags, weights, ctx, tmp_path, monkeypatch
):
    """The pipeline waited for --timeout (1800 s) when a stage dropped every frame; now it ends
    once nothing moved for the stall time while every node is alive, and names the stage."""
    from radar_repr_ros.models import WeightsError
    from radar_repr_ros.models.inference import Encoder
    from radar_repr_ros.nodes.graph import GraphError, InProcessGraph

    def refuse(self, batch):
        raise WeightsError("test: every frame refused")

    monkeypatch.setattr(Encoder, "encode", refuse)
    graph = InProcessGraph(rd_spec(bags / "W", weights, tmp_path / "live"), context=ctx)
    started = time.monotonic()
    try:
        with pytest.raises(
            GraphError, match=r"stalled.*encoder_node processed 0 of 6 frames \(config_mismatch 6"
        ):
            graph.run(TIMEOUT, stall_s=3.0)
    finally:
        graph.close()
    assert time.monotonic() - started < 60


def test_stall_watch_waits_for_every_stage_to_report_after_the_last_change():
    from radar_repr_ros.nodes.core import StallWatch, stalled_stage

    w = StallWatch(5.0)
    assert not w.update(None, 0.0, 0.0)  # not started
    assert not w.update(("a",), 1.0, 0.5)  # changed at t = 1
    assert not w.update(("a",), 7.0, 0.9)  # 6 s, but a stage has not reported since (busy)
    assert w.update(("a",), 7.0, 1.5)  # every stage reported after t = 1: stalled
    assert not w.update(("b",), 8.0, 7.5)  # moved again
    stages = {
        "replay_node": {"published": 6},
        "dsp_node": {"processed": 6},
        "encoder_node": {"processed": 2, "out_of_order": 4},
        "task_node": {"processed": 2},
    }
    assert stalled_stage(stages, "rd") == "encoder_node processed 2 of 6 frames (out_of_order 4)"


# --- case 8: no spurious MOCAP-gap warning ------------------------------------------------------


def test_frames_past_the_last_pose_received_are_no_gap_while_the_bag_arrives(bags):
    """The in-process run logged "N more frame(s) inside a MOCAP gap" on clean bags: the replay
    held the poses back, and the running check counted the frames after the last pose so far."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes.live_eval import LiveEvaluation

    with RadarBagReader(bags / "W") as r:
        scene, cfg = r.scene, r.config
        pose_ns, positions, quats = r.read_poses()
        stamps = [int(stamp) for stamp, _iq in r.iter_frames(complex_=False)]
    live = LiveEvaluation(["radar"])
    live.start_bag(0, "W", len(stamps), scene=scene, config=cfg, poses=len(pose_ns))
    half = len(pose_ns) // 2  # the replay has sent half the poses, the frames came through already
    for t, p, q in zip(pose_ns[:half], positions[:half], quats[:half], strict=True):
        assert live.add_pose(int(t), p, q) == "ok"
    for s in stamps:
        for task in live.tasks:
            live.add_estimate("radar", task, s, 1.0)
    assert live.evaluations(settled_gaps=True)[1] == 0
    assert live.evaluations()[1] > 0  # what the final report would count if the poses never came


# --- case 9: SIGTERM -----------------------------------------------------------------------------


def _signal_mid_bag(args, sig, env=None):
    """Start ``radar-repr pipeline args`` (slow replay), send ``sig`` once the live table shows a
    frame evaluated; returns (exit status, stderr)."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.cli.main",
            "pipeline",
            *map(str, args),
            "--rate",
            "0.1",
            "--every",
            "0.5",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
    )
    try:
        for line in proc.stderr:
            words = line.split()
            if line.startswith("[pipeline]") and words[1].isdigit() and int(words[1]) >= 1:
                break
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


@pytest.mark.ros
@pytest.mark.compile
def test_sigterm_exits_143_terminated(bags, tmp_path):
    """cmd_pipeline re-raised KeyboardInterrupt and lost the Terminated subclass: exit 130,
    "interrupted"."""
    rc, err = _signal_mid_bag(
        [bags / "W", "--model", "none", "--report", tmp_path / "r"], signal.SIGTERM
    )
    assert rc == 143, err
    assert "radar-repr: terminated" in err and "interrupted" not in err
    assert json.loads((tmp_path / "r" / "results.json").read_text())["partial"] is True


# --- cases 13, 14, 15: nothing left behind -------------------------------------------------------


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.ros
@pytest.mark.compile
def test_kill_9_of_the_pipeline_takes_its_node_processes_along(bags, tmp_path):
    """Before the fix dsp, baseline and the other node processes ran on for good (about 1.2 GB)."""
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.cli.main",
            "pipeline",
            str(bags / "W"),
            "--model",
            "none",
            "--processes",
            "--rate",
            "0.05",
            "--quiet",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 90
        while len(_children(proc.pid)) < 3:  # dsp, baseline, replay
            assert time.monotonic() < deadline and proc.poll() is None, (
                "the node processes never started"
            )
            time.sleep(0.2)
        kids = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 30
        while any(_alive(k) for k in kids):
            assert time.monotonic() < deadline, (
                f"orphaned node processes: {[k for k in kids if _alive(k)]}"
            )
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.ros
@pytest.mark.compile
def test_sigint_of_pipeline_processes_leaves_no_log_folder(bags, tmp_path):
    """$TMPDIR/radar_graph_* was kept after SIGINT, and no message named it."""
    rc, err = _signal_mid_bag(
        [bags / "W", "--model", "none", "--processes"],
        signal.SIGINT,
        env=dict(os.environ, TMPDIR=str(tmp_path)),
    )
    assert rc == 130, err
    left = list(tmp_path.glob("radar_graph_*"))
    assert not left or f"node logs kept in {left[0]}" in err, (left, err)
    assert not left, err


def test_dead_participants_segments_are_removed_live_ones_kept(tmp_path):
    """Measured with the Jazzy wheels: a participant killed with -9 leaves fastrtps_<id> (its
    segment) and its _el lock file in /dev/shm, and the next participant does not reclaim them."""
    import fcntl

    from radar_repr_ros.nodes.shm import remove_dead_segments

    for name in ("fastrtps_00000000000000aa", "fastrtps_00000000000000bb", "fastrtps_port7000"):
        (tmp_path / name).write_bytes(b"x" * 16)
        (tmp_path / f"{name}_el").write_bytes(b"")
    old = time.time() - 60
    for p in tmp_path.iterdir():
        os.utime(p, (old, old))
    live = open(tmp_path / "fastrtps_00000000000000bb_el", "rb")
    fcntl.flock(live, fcntl.LOCK_SH)  # a live participant holds its lock
    try:
        assert (
            remove_dead_segments(since=old + 30, shm_dir=tmp_path) == []
        )  # older than this run: not ours
        removed = remove_dead_segments(since=old - 1, shm_dir=tmp_path)
    finally:
        live.close()
    assert [p.name for p in removed] == ["fastrtps_00000000000000aa"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fastrtps_00000000000000bb",
        "fastrtps_00000000000000bb_el",
        "fastrtps_port7000",
        "fastrtps_port7000_el",
    ]
