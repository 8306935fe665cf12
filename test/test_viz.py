"""The live view's core without ROS or a network client: map images and where an estimate lands
on them (checked against bins derived by hand), rolling ground truth equal to the evaluator's,
scene boxes, the evaluator's figures, the shipped Foxglove layout, and the served content read
back from the view's own MCAP recording."""

import json
import math
import time

import numpy as np
import pytest

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.tasks.ground_truth import TASKS, ground_truth
from radar_repr_ros.tasks.metrics import ErrorStats, error_stats, parse_summary_text
from radar_repr_ros.viz import render
from radar_repr_ros.viz.scene3d import evaluator_metrics, scene_boxes
from radar_repr_ros.viz.truth import TruthTracker

CFG = RadarConfig()


# --- images ------------------------------------------------------------------------------------


def test_db_of_rd_amplitudes_and_ra_powers_by_hand():
    # float32 log10 is not correctly rounded everywhere: an AVX-512 libm gives 60.000004 for
    # log10(1e3) * 20, so compare to float32 precision, never exactly.
    rd = render.to_db(np.array([[10.0, 1000.0]]), "rd")
    ra = render.to_db(np.array([[100.0, 1e6]]), "ra")
    assert rd.dtype == np.float32 and ra.dtype == np.float32
    np.testing.assert_allclose(rd, [[20.0, 60.0]], rtol=1e-6, atol=0)
    np.testing.assert_allclose(ra, [[20.0, 60.0]], rtol=1e-6, atol=0)
    with pytest.raises(ValueError, match="map kind"):
        render.to_db(np.ones((2, 2)), "xy")


def test_a_map_image_puts_far_range_at_the_top_and_the_peak_in_the_brightest_colour():
    m = np.full((CFG.num_samples, CFG.num_chirps), 1.0, np.float32)
    k, j = 17, 70  # range bin, Doppler bin
    m[k, j] = 100.0  # 40 dB above the floor (20 log10 of an amplitude ratio of 100)
    rgb, top = render.map_image(m, "rd", dynamic_range_db=40.0)
    lut = render.colormap_lut()
    assert rgb.shape == (CFG.num_samples, CFG.num_chirps, 3) and rgb.dtype == np.uint8
    assert top == pytest.approx(40.0)
    row = CFG.num_samples - 1 - k  # range increases upward
    assert rgb[row, j].tolist() == lut[255].tolist()
    assert rgb[0, 0].tolist() == lut[0].tolist()  # 40 dB below the peak: the floor colour
    assert render.image_peak(m, "rd") == (row, j)
    half = m.copy()
    half[k, j] = 10.0  # 20 dB: the middle of a 40 dB scale
    assert render.map_image(half, "rd", dynamic_range_db=40.0)[0][row, j].tolist() == (
        lut[255].tolist()  # still the frame's own peak: the scale follows it
    )
    with pytest.raises(ValueError, match="dynamic_range_db"):
        render.map_image(m, "rd", dynamic_range_db=0.0)


def test_a_target_at_2_m_lands_on_range_bin_round_2_over_dr():
    k = round(2.0 / CFG.range_resolution_m)
    x, y = render.rd_pixel(k * CFG.range_resolution_m, 0.0, CFG)
    assert math.floor(y) == CFG.num_samples - 1 - k
    assert x == CFG.num_chirps // 2 + 0.5  # zero Doppler: the centre column after fftshift
    # flying forward at v, a static wall approaches: radial velocity -v, bins left of centre
    v = 3 * CFG.velocity_resolution_mps
    assert render.rd_pixel(2.0, v, CFG)[0] == pytest.approx(CFG.num_chirps // 2 - 3 + 0.5)


@pytest.mark.parametrize("seed", range(5))
def test_the_mark_of_a_bin_centre_value_lies_on_that_bins_brightest_pixel(seed):
    """The pixel mapping and the image orientation agree: a map whose peak is at (range bin k,
    Doppler bin j) or (k, angle bin a) has its brightest pixel exactly where the estimate of
    that bin is drawn."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(3, CFG.num_samples - 3))
    j = int(rng.integers(0, CFG.num_chirps))
    a = int(rng.integers(0, CFG.num_angle_bins))
    rd = rng.random((CFG.num_samples, CFG.num_chirps)).astype(np.float32)
    rd[k, j] = 50.0
    forward = -CFG.doppler_bins_mps[j]  # the radial velocity of bin j is -forward
    x, y = render.rd_pixel(CFG.range_bins_m[k], forward, CFG)
    assert (math.floor(y), math.floor(x)) == render.image_peak(rd, "rd")
    ra = rng.random((CFG.num_samples, CFG.num_angle_bins)).astype(np.float32)
    ra[k, a] = 50.0
    x, y = render.ra_pixel(CFG.range_bins_m[k], CFG.angle_bins_rad[a], CFG)
    assert (math.floor(y), math.floor(x)) == render.image_peak(ra, "ra")
    # left of the drone (positive azimuth) is left on the image
    assert render.ra_pixel(2.0, 0.5, CFG)[0] < render.ra_pixel(2.0, -0.5, CFG)[0]


# --- rolling ground truth ----------------------------------------------------------------------


def _straight_flight(n_frames: int = 8, start_x: float = 1.0):
    """Poses at 100 Hz of a drone flying +x at 0.5 m/s with a slow yaw, frames at 5 Hz, and a
    scene with a wall ahead and a reflector."""
    from radar_repr_ros.geometry import euler_to_quat

    t0 = 1_000_000_000_000
    pose_ns = t0 + np.arange(0, 100 * (n_frames + 1) // 5 + 20) * 10_000_000
    t = (pose_ns - t0) / 1e9
    pos = np.stack([start_x + 0.5 * t, 0.1 * t, np.full_like(t, 1.2)], axis=1)
    quat = euler_to_quat(np.zeros_like(t), np.zeros_like(t), 0.05 * t)
    frames = t0 + 50_000_000 + np.arange(n_frames) * 200_000_000
    scene = {
        "name": "t",
        "seed": 0,
        "planes": [
            {
                "name": "front",
                "kind": "wall",
                "center": [9.0, 0.0, 1.5],
                "normal": [-1, 0, 0],
                "u_axis": [0, 1, 0],
                "half_extent": [4.0, 1.5],
            },
        ],
        "points": [
            {"name": "cr", "kind": "reflector", "position": [4.0, 1.0, 1.2], "rcs_m2": 5.0}
        ],
        "radar_mount": {"translation": [0.12, 0.0, -0.04], "rotation_xyzw": [0, 0, 0, 1]},
        "task_walls": ["front"],
        "target": "cr",
    }
    return pose_ns, pos, quat, frames, scene


def test_rolling_truth_equals_the_evaluators_ground_truth_over_the_whole_flight():
    pose_ns, pos, quat, frames, scene = _straight_flight()
    tracker = TruthTracker()
    tracker.scene, tracker.config = scene, CFG
    got = {}
    pi = 0
    for f in frames:  # interleaved as they arrive: poses up to the frame, then the frame
        while pi < len(pose_ns) and pose_ns[pi] <= f:
            assert tracker.add_pose(pose_ns[pi], pos[pi], quat[pi])
            pi += 1
        tracker.add_frame(f)
        got.update(tracker.ready())
    while pi < len(pose_ns):
        tracker.add_pose(pose_ns[pi], pos[pi], quat[pi])
        pi += 1
    got.update(tracker.ready())
    gt = ground_truth(pose_ns, pos, quat, frames, scene, CFG)
    assert sorted(got) == [int(s) for s in frames[:-1]]  # the last frame has no next one
    for i, stamp in enumerate(frames[:-1]):
        for task in TASKS:
            want = gt[task][i] if gt[f"{task}_valid"][i] else None
            have = got[int(stamp)][task]
            assert (have is None) == (want is None), (i, task)
            if want is not None:
                assert have == pytest.approx(want, abs=1e-9), (i, task)
    assert got[int(frames[0])]["velocity"] is None  # no frame before the first
    assert got[int(frames[3])]["velocity"] == pytest.approx(0.5, abs=0.02)  # 0.5 m/s along x
    # the wall at x = 9: radar origin x = 1.12 + 0.5 t at the frame's mid-burst
    t_mid = (frames[2] - pose_ns[0]) / 1e9 + CFG.active_frame_time_s / 2
    assert got[int(frames[2])]["distance"] == pytest.approx(9.0 - (1.12 + 0.5 * t_mid), abs=0.01)


def test_rolling_truth_refuses_bad_poses_and_starts_over_when_time_jumps_back():
    pose_ns, pos, quat, frames, scene = _straight_flight()
    tracker = TruthTracker()
    tracker.scene, tracker.config = scene, CFG
    assert not tracker.add_pose(pose_ns[0], [np.nan, 0, 0], quat[0])
    assert not tracker.add_pose(pose_ns[0], pos[0], [0, 0, 0, 2.0])
    assert tracker.add_pose(pose_ns[1], pos[1], quat[1])
    assert not tracker.add_pose(pose_ns[0], pos[0], quat[0])  # out of order, just behind
    assert tracker.add_pose(pose_ns[1] - 5_000_000_000, pos[0], quat[0])  # a new bag: reset
    assert tracker.resets == 1 and len(tracker.poses) == 1
    assert TruthTracker().ready() == []  # nothing known: nothing handed out


# --- scene and figures -------------------------------------------------------------------------


def test_scene_boxes_lie_in_their_planes_and_mark_the_task_wall_and_target():
    from radar_repr_ros.geometry import quat_to_matrix

    *_, scene = _straight_flight()
    boxes = {b.name: b for b in scene_boxes(scene)}
    wall = boxes["front"]
    rot = quat_to_matrix(np.array(wall.quat_xyzw))
    assert rot @ np.array([0, 0, 1.0]) == pytest.approx([-1.0, 0, 0])  # box z = the normal
    assert rot @ np.array([1.0, 0, 0]) == pytest.approx([0, 1.0, 0])  # box x = the u axis
    assert wall.size == pytest.approx((8.0, 3.0, 0.05)) and wall.center == (9.0, 0.0, 1.5)
    assert wall.is_task and boxes["cr"].kind == "reflector" and boxes["cr"].is_task
    with pytest.raises(ValueError):
        scene_boxes({"name": "broken"})


def test_the_evaluators_summary_text_reads_back_and_other_keys_are_skipped():
    st = error_stats(np.array([0.1, -0.2, 0.3, 0.05]), np.zeros(4))
    assert isinstance(st, ErrorStats)
    back = parse_summary_text(st.summary_text())
    assert back["n"] == 4 and back["rmse"] == pytest.approx(st.rmse, rel=1e-3)
    values = {
        "RD+RAVAE/distance": st.summary_text(),
        "radar/velocity": "n=0 rmse=nan median=nan iqr=nan",
        "seen": "12",
        "latency_p50_ms": "3.1",
        "broken/task": "rmse=1",
    }
    table = evaluator_metrics(values)
    assert set(table) == {"RD+RAVAE", "radar"}
    assert table["RD+RAVAE"]["distance"]["iqr"] == pytest.approx(st.iqr, rel=1e-3)
    assert math.isnan(table["radar"]["velocity"]["rmse"])
    with pytest.raises(ValueError, match="not a metrics summary"):
        parse_summary_text("n=3")


def test_serving_beyond_loopback_must_be_asked_for():
    from radar_repr_ros.viz.view import check_host

    assert check_host("127.0.0.1", False) == "127.0.0.1"
    with pytest.raises(ValueError, match="allow_remote"):
        check_host("0.0.0.0", False)
    assert check_host("0.0.0.0", True) == "0.0.0.0"


def test_pointcloud_decode_inverts_the_encode_and_refuses_a_field_outside_the_point():
    from types import SimpleNamespace

    from radar_repr_ros.codec import CodecError, pointcloud_fields, pointcloud_from_msg
    from radar_repr_ros.dsp.cfar import POINTCLOUD_DTYPE

    pts = np.zeros(3, POINTCLOUD_DTYPE)
    pts["x"], pts["snr"] = [1.0, 2.0, 3.0], [10.0, 11.0, 12.0]
    f = pointcloud_fields(pts)
    fields = [SimpleNamespace(name=n, offset=o, datatype=d, count=c) for n, o, d, c in f["fields"]]
    msg = SimpleNamespace(**{**f, "fields": fields, "data": f["data"].tobytes()})
    back = pointcloud_from_msg(msg)
    assert back["x"].tolist() == [1.0, 2.0, 3.0] and back["snr"].tolist() == [10.0, 11.0, 12.0]
    fields[0].offset = f["point_step"]
    with pytest.raises(CodecError, match="outside"):
        pointcloud_from_msg(msg)
    fields[0].offset = 0
    msg.data = msg.data[:-1]
    with pytest.raises(CodecError, match="bytes"):
        pointcloud_from_msg(msg)


# --- the layout --------------------------------------------------------------------------------


def test_the_shipped_layout_is_the_generated_one_and_names_only_served_or_recorded_topics():
    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.viz.layout import LAYOUT_FILE, layout_json, layout_topics
    from radar_repr_ros.viz.view import served_topics

    assert LAYOUT_FILE.read_text() == layout_json(), "run python -m radar_repr_ros.viz.layout"
    topics = layout_topics(json.loads(LAYOUT_FILE.read_text()))
    assert topics - set(served_topics()) <= set(itf.BAG_TOPIC_SPECS)  # else: the bag's own
    for needed in ("/viz/range_doppler", "/viz/range_azimuth", "/viz/scene", "/viz/latent"):
        assert needed in topics
    assert {f"/viz/{m}/{t}" for m in ("learned", "classical", "truth") for t in TASKS} <= topics


# --- what the view serves, read back from its MCAP recording -----------------------------------


def test_the_view_records_what_it_serves_images_equal_to_the_rendered_maps(tmp_path):
    from radar_repr_ros.viz.recording import read_view
    from radar_repr_ros.viz.view import RadarView

    *_, scene = _straight_flight()
    rng = np.random.default_rng(3)
    rd = rng.random((CFG.num_samples, CFG.num_chirps)).astype(np.float32)
    rd[40, 60] = 30.0
    path = tmp_path / "view.mcap"
    view = RadarView(port=0, mcap_path=str(path))
    try:
        view.set_config(CFG)
        view.set_scene(scene)
        view.add_map("rd", 5_000_000_000, rd)
        view.add_estimate("learned", "distance", 5_000_000_000, 2.0)
        view.add_estimate("learned", "velocity", 5_000_000_000, float("nan"))
    finally:
        view.close()
    seen = read_view(path)
    assert "/viz/range_doppler" in seen and "/viz/scene" in seen
    log_time, image = seen["/viz/range_doppler"][0]
    assert type(image).DESCRIPTOR.full_name == "foxglove.RawImage" and log_time == 5_000_000_000
    assert (image.width, image.height, image.encoding) == (CFG.num_chirps, CFG.num_samples, "rgb8")
    assert image.frame_id == "radar_link" and image.timestamp.seconds == 5
    assert image.data == render.map_image(rd, "rd")[0].tobytes()
    raw = seen["/viz/range_doppler/raw"][0][1]
    assert raw.data == rd.tobytes()  # the DSP's floats, unchanged
    values = [m for _t, m in seen["/viz/learned/velocity"]]
    assert values == [{"value": None, "row": "learned"}]  # NaN travels as null


def test_the_view_core_imports_neither_rclpy_nor_torch():
    """Pure core, thin node: the view's modules run without ROS, and the view process never pays
    torch's ~190 MB."""
    from helpers.process import modules_loaded

    code = "import radar_repr_ros.viz.view, radar_repr_ros.viz.layout, radar_repr_ros.viz.truth"
    assert modules_loaded(code, ("rclpy", "torch")) == []


@pytest.mark.parametrize("rate_hz, images", [(1.0, 1), (0.0, 5)])
def test_a_fast_replay_renders_at_most_the_image_rate_and_counts_what_it_skipped(
    tmp_path, rate_hz, images
):
    from radar_repr_ros.viz.recording import read_view
    from radar_repr_ros.viz.view import RadarView

    path = tmp_path / "view.mcap"
    view = RadarView(port=0, mcap_path=str(path), max_image_rate_hz=rate_hz)
    try:
        for k in range(5):  # five frames within far less than a second
            view.add_map("rd", 10**9 + k * 200_000_000, np.ones((8, 4), np.float32))
    finally:
        view.close()
    served = read_view(path, {"/viz/range_doppler"})["/viz/range_doppler"]
    assert len(served) == images and served[0][0] == 10**9
    assert view.counts.get("rd_images_skipped", 0) == 5 - images


@pytest.mark.ros
def test_a_view_port_in_use_stops_the_pipeline_with_one_error_line(tmp_path, capsys):
    """The view's bind error is the node's one-line start error; the in-process graph turns a
    node's start error into the CLI's ``radar-repr: error:`` line and exit 2, not exit 1."""
    import socket

    from helpers.cli import assert_one_line_error, run_cli
    from helpers.graph import simulate_bag

    bag = simulate_bag(tmp_path / "wall", "wall", 3, 1)
    capsys.readouterr()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc, _out, err = run_cli(
            capsys,
            "pipeline",
            str(bag),
            "--model",
            "none",
            "--view",
            "--port",
            str(port),
            "--quiet",
        )
    assert_one_line_error(rc, err, "viz_node: cannot serve", str(port))


def test_forged_stamps_vectors_and_scenes_are_counted_by_the_view_never_raised():
    """What the graph counts (a Range stamped sec = -1, a /scene whose mount translation has 2
    elements...) the view counts too, while a client watches every channel: an OverflowError or
    IndexError out of the SDK's types used to escape into the node's callback."""
    from helpers.foxglove import subscribe_all

    from radar_repr_ros.viz.view import RadarView, served_topics

    pose_ns, pos, quat, frames, scene = _straight_flight()
    faults = []
    view = RadarView(port=0, on_fault=lambda key, text: faults.append(key))
    client = subscribe_all(view.port, len(served_topics()))
    try:
        deadline = time.monotonic() + 10.0  # the subscription travels through the front
        while not view.tf.has_sinks() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert view.tf.has_sinks()
        view.set_config(CFG)
        view.set_scene(scene)
        for k in range(3):  # a good flight first: the forged values below come on top of it
            view.add_pose(pose_ns[k], pos[k], quat[k])
            view.add_map("rd", frames[k], np.ones((8, 4), np.float32))
            view.add_estimate("learned", "distance", frames[k], 2.0)
        negative = -1_000_000_000 + 5  # builtin_interfaces/Time sec = -1, nanosec = 5
        points = np.zeros(1, dtype=[(n, "<f4") for n in ("x", "y", "z", "velocity", "snr")])
        view.add_estimate("learned", "distance", negative, 1.0)  # the forged Range
        view.add_pose(negative, pos[0], quat[0])
        view.add_map("ra", negative, np.ones((8, 4), np.float32))
        view.add_detections(negative, points)
        view.add_latent(negative, np.zeros(32), np.ones(32))
        view.add_estimate("classical", "velocity", 2**80, 0.5)  # beyond any Foxglove time
        view.add_pose(frames[3], pos[3][:2], quat[3])
        view.add_pose(frames[3], (math.nan, 0.0, 0.0), quat[3])
        view.add_map("rd", frames[3], np.ones(8, np.float32))
        for mount in (
            {"translation": [0.1, 0.0], "rotation_xyzw": [0, 0, 0, 1]},
            {"translation": [0.1, 0.0, 0.0], "rotation_xyzw": [0, 0, math.nan, 1]},
        ):
            with pytest.raises(ValueError, match="radar_mount"):
                view.set_scene({**scene, "radar_mount": mount})
        with pytest.raises(ValueError, match="'nowhere' is not"):
            view.set_scene({**scene, "target": "nowhere"})
        view.tick(scene_period_s=0.0)  # the scene kept is the good one: served again, no error
    finally:
        client.close()
        view.close()
    assert view.counts["bad_stamps"] == 6 and faults.count("bad_stamps") == 6
    assert view.counts["bad_poses"] == 2 and view.counts["bad_maps"] == 1
    assert view.scene["radar_mount"]["translation"] == scene["radar_mount"]["translation"]


@pytest.mark.ros
def test_viz_node_counts_a_forged_range_and_a_forged_scene_while_a_client_watches():
    """Issue 34 row 6 through the node's own subscription callbacks: a Range stamped sec = -1
    (an OverflowError out of the SDK before) and a /scene whose mount translation has 2
    elements (an IndexError before) are faults on /diagnostics, and the node keeps serving."""
    from helpers.foxglove import subscribe_all
    from helpers.graph import domain_ids, isolate_ros_domain, ros_context
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Range
    from std_msgs.msg import String

    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.nodes.viz_node import VizNode
    from radar_repr_ros.viz.view import served_topics

    _pose_ns, _pos, _quat, frames, scene = _straight_flight()
    with ros_context(next(domain_ids(isolate_ros_domain() + 211))) as ctx:
        node = VizNode(context=ctx, parameter_overrides=[Parameter("port", value=0)])
        client = subscribe_all(node.view.port, len(served_topics()))
        try:
            deadline = time.monotonic() + 10.0  # the subscription travels through the front
            while not node.view.tf.has_sinks() and time.monotonic() < deadline:
                time.sleep(0.01)
            node._reconcile()  # watched: the node subscribes to the graph's streams
            callbacks = {s.topic_name: s.callback for s in node.subscriptions}
            name = node.resolve_topic_name
            range_topic = name(itf.node_topic(itf.estimate_topic("distance", itf.LEARNED_PREFIX)))
            scene_topic = name(itf.node_topic(itf.TOPIC_SCENE))
            callbacks[scene_topic](String(data=json.dumps(scene)))  # a good scene first
            forged = Range(range=2.0)
            forged.header.stamp.sec, forged.header.stamp.nanosec = -1, 5
            callbacks[range_topic](forged)
            mount = {"translation": [0.12, 0.0], "rotation_xyzw": [0, 0, 0, 1]}
            callbacks[scene_topic](String(data=json.dumps({**scene, "radar_mount": mount})))
            good = Range(range=2.0)
            good.header.stamp.sec = int(frames[0] // 10**9)
            callbacks[range_topic](good)
            node.view.tick(scene_period_s=0.0)  # the good scene is served again, no error
            counters = node.diag.counters
            assert counters["bad_stamps"] == 1 and counters["bad_scene"] == 1
            assert counters.get("view_errors", 0) == 0  # each was recognised, not just caught
            assert node.view.scene["radar_mount"]["translation"] == [0.12, 0.0, -0.04]
        finally:
            client.close()
            node.destroy_node()
