"""The nodes' pure core (no rclpy): codec helpers, stamp gate, joiner, pacing, flow control,
the live evaluation against hand-derived numbers, and the topic contract."""

import array
import json
import math

import numpy as np
import pytest

from radar_repr_ros import codec
from radar_repr_ros import interfaces as itf
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.nodes.core import Counters, FlowControl, Pacer, StampGate, StampJoiner
from radar_repr_ros.nodes.live_eval import LiveEvaluation


class Msg:
    """Duck-typed Image / Range / Twist / Point message (what rclpy and rosbags both expose)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_latent_round_trip_is_a_view_of_the_message_bytes():
    mean = np.arange(32, dtype=np.float32) - 7.5
    std = np.full(32, 0.25, np.float32)
    msg = codec.fill_image(Msg(), codec.latent_image_fields(mean, std))
    assert (msg.height, msg.width, msg.encoding, msg.step) == (2, 32, "32FC1", 128)
    assert isinstance(msg.data, array.array) and len(msg.data) == 256  # what rclpy's setter wants
    m, s = codec.decode_latent(msg)
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(s, std)
    assert np.shares_memory(m, np.frombuffer(msg.data, np.uint8))  # no copy, no Python list
    with pytest.raises(codec.CodecError, match="expected 2 x 32"):
        codec.decode_latent(
            codec.fill_image(Msg(), codec.latent_image_fields(mean[:16], std[:16]))
        )
    with pytest.raises(codec.CodecError, match="3 rows"):
        codec.decode_latent(codec.fill_image(Msg(), codec.map_image_fields(np.zeros((3, 32)))))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(encoding="mono16"), "encoding 'mono16'"),
        (dict(height=7), "needs 1024 x 256"),
        (dict(data=b""), "data has 0 bytes"),
        (dict(data=b"\0" * 100), "data has 100 bytes"),
    ],
)
def test_adc_from_msg_rejects_bad_frames_with_codec_error(kw, match):
    cfg = RadarConfig()
    c, v, s = cfg.cube_shape
    fields = dict(
        height=c * v,
        width=s,
        encoding="16SC2",
        step=s * 4,
        is_bigendian=0,
        data=bytes(c * v * s * 4),
    )
    fields.update(kw)
    with pytest.raises(codec.CodecError, match=match):
        codec.adc_from_msg(Msg(**fields), cfg)
    assert issubclass(codec.CodecError, ValueError)


def test_adc_from_msg_decodes_iq_in_place():
    cfg = RadarConfig()
    iq = np.random.default_rng(0).integers(-2000, 2000, cfg.cube_shape + (2,), dtype=np.int16)
    msg = codec.fill_image(Msg(), codec.adc_image_fields(iq))
    out = codec.adc_from_msg(msg, cfg)
    np.testing.assert_array_equal(out, iq)
    assert np.shares_memory(out, np.frombuffer(msg.data, np.uint8))


def test_estimate_messages_carry_si_values():
    rng = Msg(range=0.0, min_range=0.0, max_range=0.0)
    codec.fill_estimate("distance", rng, 2.5, max_range_m=18.7)
    assert (rng.range, rng.max_range) == (2.5, 18.7)
    twist = Msg(twist=Msg(linear=Msg(x=0.0)))
    assert (
        codec.estimate_from_msg("velocity", codec.fill_estimate("velocity", twist, -1.25)) == -1.25
    )
    point = Msg(point=Msg(x=0.0, y=0.0, z=0.0))
    codec.fill_estimate("target_angle", point, math.radians(30))
    assert (point.point.x, point.point.y) == pytest.approx(
        (math.sqrt(3) / 2, 0.5)
    )  # unit bearing, left positive
    assert codec.estimate_from_msg("target_angle", point) == pytest.approx(
        math.radians(30), abs=1e-15
    )
    codec.fill_estimate("target_angle", point, float("nan"))
    assert math.isnan(codec.estimate_from_msg("target_angle", point))


def test_pointcloud_fields_describe_the_structured_array():
    from radar_repr_ros.dsp.cfar import POINTCLOUD_DTYPE

    pts = np.zeros(3, POINTCLOUD_DTYPE)
    pts["x"] = [1, 2, 3]
    f = codec.pointcloud_fields(pts)
    assert f["fields"][:2] == [("x", 0, 7, 1), ("y", 4, 7, 1)] and f["point_step"] == 20
    assert (f["width"], f["row_step"], f["data"].size) == (3, 60, 60)


def test_stamp_gate_orders_frames_and_resets_on_a_new_bag():
    gate = StampGate(reset_jump_ns=1_000_000_000)
    assert [gate.check(t) for t in (100, 200, 200, 150, 300)] == [
        "ok",
        "ok",
        "duplicate",
        "out_of_order",
        "ok",
    ]
    assert gate.check(300 - 2_000_000_000 + 10**10) == "ok"
    assert gate.check(5) == "reset" and gate.check(6) == "ok"


def test_stamp_gate_resets_on_a_jump_back_of_exactly_reset_jump_ns():
    """The boundary of ``last - stamp >= reset_jump_ns``: a jump back by exactly the threshold is
    a reset (admitted, the order starts again from it), one nanosecond less is out of order."""
    jump = 1_000_000_000
    last = 5 * jump
    on_boundary = StampGate(reset_jump_ns=jump)
    assert on_boundary.check(last) == "ok"
    assert on_boundary.check(last - jump) == "reset"
    assert on_boundary.last == last - jump and on_boundary.check(last - jump + 1) == "ok"

    just_inside = StampGate(reset_jump_ns=jump)
    assert just_inside.check(last) == "ok"
    assert just_inside.check(last - jump + 1) == "out_of_order"
    assert just_inside.last == last  # not admitted: the order still runs from ``last``
    assert just_inside.check(last - jump) == "reset"


def test_stamp_gate_counts_the_frames_a_gap_says_never_arrived():
    """At 5 Hz (200 ms): a frame 3 periods after the last means 2 missing; jitter (1.4 periods)
    is no loss; a gap beyond ``max_gap_frames`` is a pause or a new recording, not a loss."""
    ms = 1_000_000
    gate = StampGate(frame_period_ns=200 * ms, max_gap_frames=50)
    for t in (0, 200, 400, 1000, 1280, 1480):
        assert gate.check(t * ms) == "ok"
    assert gate.missed == 2  # 600 and 800 never came; 1280 is 1.4 periods after 1000
    assert gate.check((1480 + 51 * 200) * ms) == "ok" and gate.missed == 2 + 50  # at the edge
    assert gate.check((1480 + 51 * 200 + 52 * 200) * ms) == "ok" and gate.missed == 52
    assert StampGate().check(10**10) == "ok"  # no period: nothing counted
    plain = StampGate()
    plain.check(0), plain.check(10**10)
    assert plain.missed == 0


def test_stamp_joiner_pairs_rd_and_ra_and_evicts_orphans():
    j = StampJoiner(("rd", "ra"), max_pending=2)
    assert j.add("rd", 1, "a") is None
    assert j.add("ra", 1, "b") == {"rd": "a", "ra": "b"}
    for t in (2, 3, 4):
        j.add("rd", t, t)
    assert j.evicted == 1 and j.pending == 2
    assert j.add("ra", 2, "x") is None  # 2 was evicted: it is a new orphan now
    with pytest.raises(ValueError):
        j.add("latent", 1, None)


def test_pacer_and_flow_control():
    p = Pacer(2.0)
    p.start(bag_ns=1_000, wall_ns=0)
    assert p.due(1_000 + 200_000_000, 100_000_000) and not p.due(1_000 + 200_000_002, 100_000_000)
    assert Pacer(0).due(10**18, 0)
    # the replay arms its timer for the next message's due time: 1 ms of bag time at rate 2 is
    # 0.5 ms of wall time; a message already due waits 0
    assert p.wait_ns(1_000 + 201_000_000, 100_000_000) == 500_000
    assert p.wait_ns(1_000 + 100_000_000, 100_000_000) == 0
    assert Pacer(0).wait_ns(10**18, 0) == 0
    f = FlowControl(max_lag=2, max_pose_lag=3)
    f.new_bag(0)
    f.published = 2
    assert not f.may_publish(True) and f.may_publish(False)
    f.progress(0, complete=1)
    assert f.may_publish(True) and not f.drained()
    f.progress(1, complete=2, done=True)  # another bag's progress does not count
    assert not f.drained()
    f.progress(0, complete=2, done=True, poses=0)
    f.poses_published = 3
    assert f.drained() and not f.may_publish(True, frame=False)


def test_counters_separate_flow_from_faults():
    c = Counters()
    c.add("seen", 5)
    c.add("processed", 3)
    c.add("bad_adc", 2)
    assert c.faults() == 2 and c.dropped() == 2
    assert c.summary() == {"seen": 5, "processed": 3, "dropped": 2, "bad_adc": 2}


def _wall_scene():
    from radar_repr_ros.sim.scene import Plane, Scene

    wall = Plane(
        name="front",
        kind="wall",
        center=[5.0, 0.0, 1.5],
        normal=[-1.0, 0.0, 0.0],
        u_axis=[0.0, 1.0, 0.0],
        half_extent=[5.0, 2.0],
    )
    scene = Scene(name="t", seed=0, planes=[wall], task_walls=["front"])
    scene.radar_mount.translation = np.zeros(3)
    return scene.to_dict()


def test_live_evaluation_matches_hand_derived_errors_and_excludes_pose_gaps():
    """Radar at x = 1 + t (m) facing a wall at x = 5: distance 4 - t.  Estimates are truth + 0.1,
    so RMSE = median = 0.1 and IQR = 0; a frame in a 300 ms MOCAP gap is excluded and counted."""
    cfg = RadarConfig()
    live = LiveEvaluation(["radar"], tasks=("distance", "velocity"))
    live.start_bag(0, "bag", frames=5, scene=_wall_scene(), config=cfg)
    off = cfg.active_frame_time_s / 2
    pose_t = np.arange(0, 1.2, 0.01)
    pose_t = pose_t[
        (pose_t < 0.555) | (pose_t > 0.695)
    ]  # a 150 ms gap covers the frame at 0.6 s only
    for t in pose_t:
        live.add_pose(int(round(t * 1e9)), (1.0 + t, 0.0, 1.5), (0, 0, 0, 1))
    frames = [0.0, 0.2, 0.4, 0.6, 0.8]
    for t in frames:
        stamp = int(round(t * 1e9))
        assert live.add_estimate("radar", "distance", stamp, 4.0 - (t + off) + 0.1) == "new_frame"
        assert live.add_estimate("radar", "velocity", stamp, 1.0) == "complete"
    assert live.add_estimate("radar", "velocity", 0, 1.0) == "duplicate"
    live.end_bag(0, frames=5, poses=len(pose_t))
    assert live.bag_done(live.bags[0])
    ev, gaps = live.evaluation(live.bags[0])
    assert gaps == 1 and not ev.valid["distance"][3]
    st = live.results()["radar"]["distance"]
    assert (
        st.count == 4
        and st.rmse == pytest.approx(0.1, abs=1e-9)
        and st.iqr == pytest.approx(0, abs=1e-9)
    )
    # velocity: central difference over frames k-1, k+1; frames 0 and 4 lack a neighbour,
    # frames 2 and 4 have the gapped frame 3 as one: only frame 1 remains, with the true 1 m/s
    assert live.results()["radar"]["velocity"].count == 1
    assert live.results()["radar"]["velocity"].rmse == pytest.approx(0.0, abs=1e-9)


def test_live_evaluation_re_evaluates_only_a_bag_that_received_something():
    """The running metrics once re-evaluated every bag every second, so the live evaluator's
    CPU grew with the run.  A bag's evaluation is now cached until it receives a pose, an
    estimate, a scene or a config; the numbers stay those of a fresh evaluation."""
    cfg = RadarConfig()
    live = LiveEvaluation(["radar"], tasks=("distance",))
    for index in (0, 1):
        live.start_bag(index, f"bag{index}", frames=2, scene=_wall_scene(), config=cfg)
        for t in np.arange(0, 1.0, 0.01):
            live.add_pose(int(round(t * 1e9)), (1.0 + t, 0.0, 1.5), (0, 0, 0, 1))
        live.add_estimate("radar", "distance", 200_000_000, 3.0)
    first, _ = live.evaluation(live.bags[0])
    evs, _ = live.evaluations()
    assert evs[0] is first  # nothing new in bag 0: the cached evaluation
    live.add_estimate("radar", "distance", 400_000_000, 2.5)  # bag 1 is the current one
    again, _ = live.evaluations()
    assert again[0] is first and again[1] is not evs[1]
    assert np.count_nonzero(np.isfinite(again[1].estimates["radar"]["distance"])) == 2
    fresh = LiveEvaluation(["radar"], tasks=("distance",))._evaluate(live.bags[1])[0]
    np.testing.assert_array_equal(
        fresh.estimates["radar"]["distance"], again[1].estimates["radar"]["distance"]
    )
    np.testing.assert_array_equal(fresh.truth["distance"], again[1].truth["distance"])


def test_data_after_a_finished_bag_waits_for_the_next_bag():
    live = LiveEvaluation(["radar"], tasks=("distance",))
    live.start_bag(0, "a", frames=1, scene=_wall_scene())
    live.add_estimate("radar", "distance", 10, 1.0)
    live.end_bag(0, frames=1, poses=0)
    live.add_pose(5, (0, 0, 0), (0, 0, 0, 1))  # arrives before bag 1's start event
    live.add_estimate("radar", "distance", 10, 2.0)  # same stamp, next bag: not a duplicate
    live.start_bag(1, "b", frames=1, scene=_wall_scene())
    assert [len(b.poses) for b in live.bags] == [0, 1]
    assert live.bags[1].estimates == {10: {("radar", "distance"): 2.0}}


def test_topic_contract():
    assert itf.estimate_topic("distance", itf.BASELINE_PREFIX) == "/radar/baseline/wall_distance"
    assert itf.TOPIC_TYPES["/radar/target_bearing"] == itf.TYPE_POINT
    assert itf.stream_qos(itf.TOPIC_RD, evaluation=False, role="subscriber") == itf.SENSOR_DATA
    ev = itf.stream_qos(itf.TOPIC_RD, evaluation=True, role="publisher")
    assert ev.reliability == "reliable" and ev.transient_local and ev.depth >= 20
    assert itf.stream_qos(itf.TOPIC_CONFIG, evaluation=False, role="publisher").transient_local
    with pytest.raises(ValueError):
        itf.estimate_topic("altitude")


def test_playlist_skips_unreadable_bags_and_never_loops_over_nothing(tmp_path):
    from radar_repr_ros.cli.main import main as cli
    from radar_repr_ros.nodes.playlist import BagPlaylist

    good = tmp_path / "good"
    assert (
        cli(
            [
                "simulate",
                "--scenario",
                "target",
                "--frames",
                "2",
                "--seed",
                "1",
                "--out",
                str(good),
                "--quiet",
            ]
        )
        == 0
    )
    skipped = []
    pl = BagPlaylist(
        [str(tmp_path / "missing"), str(good), ""],
        latched=[itf.TOPIC_CONFIG, itf.TOPIC_TF_STATIC],
        on_skip=lambda path, exc: skipped.append(path),
    )
    assert pl.next_bag() is not None and skipped == [str(tmp_path / "missing")]
    info = pl.describe()
    # the skipped bag has no play number: the evaluator sees bag 0 first, at list position 1
    assert (info["index"], info["bag_index"], info["frames"]) == (0, 1, 2)
    assert info["path"] == str(good) and info["scene"]["target"]
    assert [t for t, _ in pl.latched_messages()] == [itf.TOPIC_CONFIG, itf.TOPIC_TF_STATIC]
    stream = list(pl.stream())
    times = [t for _, t, _ in stream]
    assert times == sorted(times) and sum(topic == itf.TOPIC_ADC for topic, _, _ in stream) == 2
    assert pl.next_bag() is None
    looping = BagPlaylist([str(tmp_path / "missing")], loop=True)
    assert looping.next_bag() is None  # a whole round failed: stop instead of spinning

    # a loop over one bag: each round is a new play, so the evaluator's progress on the round
    # before is not taken as an over-claim on this one (it was, on every message, at 100 Hz)
    loop = BagPlaylist([str(good)], loop=True)
    flow = FlowControl(max_lag=20)
    for round_ in range(3):
        assert loop.next_bag() is not None
        assert (loop.describe()["index"], loop.index) == (round_, 0)
        flow.new_bag(loop.play)
        flow.published, flow.poses_published = 1, 10
        old = json.dumps({"bag": round_ - 1, "complete": 2, "poses": 40})
        flow.progress_json(old)  # the previous round's count, arriving late
        flow.progress_json(json.dumps({"bag": round_, "complete": 1, "poses": 10}))
    assert flow.overclaims == 0 and flow.complete == 1


def test_graph_bench_plot_writes_a_png(tmp_path):
    from radar_repr_ros.bench.graph_bench import plot

    row = {"p50_ms": 20.0, "p99_ms": 40.0, "all_ms": [10.0, 20.0, 40.0]}
    res = {
        "latency": {k: row for k in ("maps", "latent", "learned", "baseline")},
        "bytes_per_frame": {"/radar/adc": 1048632, "/radar/latent": 312},
    }
    path = plot(res, tmp_path / "g.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_health_levels_follow_the_input_and_recent_faults():
    """WARN while waiting (naming the topic), OK while frames arrive, WARN for 10 s after a
    fault (not forever), ERROR once the input is quiet for 5 s; the rate is frames seen per
    second over the window."""
    from radar_repr_ros.nodes.core import LEVEL_ERROR, LEVEL_OK, LEVEL_WARN, Counters, Health

    c = Counters()
    h = Health(100.0, inputs=("/radar/adc",))
    level, text, rate = h.update(100.5, c)
    assert level == LEVEL_WARN and "waiting for input on /radar/adc" in text and rate == 0.0
    for k in range(1, 21):  # 5 Hz for 4 s
        c.add("seen")
        c.add("processed")
        level, text, rate = h.update(100.5 + 0.2 * k, c)
        assert level == LEVEL_OK, (k, text)
    assert rate == pytest.approx(20 / 4.5)  # since the start (t = 100), under a full window
    c.add("bad_adc")  # one fault at t = 104.5
    assert h.update(104.6, c)[0] == LEVEL_WARN
    for k in range(1, 60):  # frames keep coming at 5 Hz; the fault ages out of the window
        c.add("seen")
        level, text, rate = h.update(104.6 + 0.2 * k, c)
    assert level == LEVEL_OK and rate == pytest.approx(5.0, rel=0.05)
    # no input for 5 s after the last frame (t = 116.4): ERROR, with how long
    level, text, _ = h.update(116.4 + 5.0, c)
    assert level == LEVEL_ERROR and text == "no input for 5 s"
    # a node without inputs (the replay) is never ERROR for silence
    quiet = Health(0.0)
    assert quiet.update(100.0, Counters())[0] == LEVEL_OK


def _play_wall_bag(live, index: int, frames: int = 20, poses_per_frame: int = 20) -> None:
    """One replayed wall bag: radar at x = 1 + t facing x = 5, 100 Hz poses, estimates of the
    truth + 0.1 m for every frame."""
    cfg = RadarConfig()
    t0 = index * 100.0
    n_poses = frames * poses_per_frame
    live.start_bag(index, "loop", frames=frames, scene=_wall_scene(), config=cfg, poses=n_poses)
    for k in range(n_poses):
        t = k * 0.01
        live.add_pose(int(round((t0 + t) * 1e9)), (1.0 + t, 0.0, 1.5), (0, 0, 0, 1))
    off = cfg.active_frame_time_s / 2
    stamps = [int(round((t0 + 0.2 * f) * 1e9)) for f in range(frames)]
    for f, stamp in enumerate(stamps):
        live.add_estimate("radar", "distance", stamp, 4.0 - (0.2 * f + off) + 0.1)
    live.end_bag(index, frames=frames, poses=n_poses, stamps=stamps)


def _grown_per_bag(live, rounds: int = 20) -> float:
    """Bytes the evaluator keeps per further bag played."""
    import tracemalloc

    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for index in range(len(live.bags), len(live.bags) + rounds):
            _play_wall_bag(live, index)
        return (tracemalloc.get_traced_memory()[0] - before) / rounds
    finally:
        tracemalloc.stop()


def test_a_done_bag_is_frozen_so_a_looping_replay_does_not_grow_the_evaluator(monkeypatch):
    """`loop: true` for hours: each bag played used to keep its poses and per-frame dicts
    (~0.7 MB per 100-frame demo bag).  A done bag is evaluated once and only that is kept; its
    numbers are those of the bag kept whole, and data after it still waits for the next bag."""
    live = LiveEvaluation(["radar"], tasks=("distance",))
    _play_wall_bag(live, 0)
    bag = live.bags[0]
    assert bag.frozen is not None and bag.poses == [] and bag.estimates == {}
    assert bag.pose_count == 400 and live.bag_done(bag)
    off = RadarConfig().active_frame_time_s / 2
    kept = live.estimates_of(bag)  # packed, and given back as they came
    assert sorted(kept) == [int(round(0.2 * f * 1e9)) for f in range(20)]
    assert kept[int(round(0.2e9))][("radar", "distance")] == 4.0 - (0.2 + off) + 0.1
    frozen_per_bag = _grown_per_bag(live)
    assert live.results()["radar"]["distance"].count == 21 * 20
    assert live.results()["radar"]["distance"].rmse == pytest.approx(0.1, abs=1e-9)

    whole = LiveEvaluation(["radar"], tasks=("distance",))
    monkeypatch.setattr(whole, "_freeze_if_done", lambda bag: None)  # the old behaviour
    _play_wall_bag(whole, 0)
    assert whole.bags[0].frozen is None and len(whole.bags[0].poses) == 400
    kept, _ = whole.evaluation(whole.bags[0])
    got, _ = live.evaluation(bag)
    for field in ("truth", "valid"):
        np.testing.assert_array_equal(
            getattr(got, field)["distance"], getattr(kept, field)["distance"]
        )
    np.testing.assert_array_equal(
        got.estimates["radar"]["distance"], kept.estimates["radar"]["distance"]
    )
    whole_per_bag = _grown_per_bag(whole)
    # measured: ~10 kB against ~130 kB for these 20-frame bags
    assert frozen_per_bag < 30_000 and frozen_per_bag < whole_per_bag / 4, (
        frozen_per_bag,
        whole_per_bag,
    )
    assert live.results()["radar"]["distance"].rmse == whole.results()["radar"]["distance"].rmse
