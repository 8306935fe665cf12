"""Ground truth of the four tasks on hand-built trajectories (values derived by hand)."""

import math

import numpy as np
import pytest

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.sim.scene import (
    Plane,
    PointScatterer,
    RadarMount,
    Scene,
    euler_to_quat,
    quat_to_matrix,
)
from radar_repr_ros.tasks.ground_truth import ground_truth, interpolate_poses, slerp

T0 = 1_700_000_000_000_000_000  # an epoch-like stamp, ns: float64 of it would lose ~100 ns
MS = 1_000_000
CFG = RadarConfig()
HALF_BURST_S = 128 * 2 * 108e-6 / 2  # 13.824 ms: middle of the chirp burst (Table I)


def make_scene(mount=None, task_walls=("east", "west"), target="reflector", walls=None):
    walls = (
        walls
        if walls is not None
        else [
            Plane("east", "wall", [5, 0, 1.5], [-1, 0, 0], [0, 1, 0], [5, 1.5]),
            Plane("west", "wall", [-5, 0, 1.5], [1, 0, 0], [0, 1, 0], [5, 1.5]),
        ]
    )
    planes = walls + [
        Plane("floor", "floor", [0, 0, 0], [0, 0, 1], [1, 0, 0], [6, 6], material="floor")
    ]
    scene = Scene(
        "test",
        0,
        planes=planes,
        points=[PointScatterer("reflector", "corner_reflector", [0, 0, 0], 10.0)],
        radar_mount=mount or RadarMount(),
        task_walls=list(task_walls),
        target=target,
    )
    return scene.to_dict()  # exercise the bag path (dict -> Scene.from_dict)


def pose_stream(func, duration_s=3.0, rate_hz=100.0):
    """Poses sampled at rate_hz from func(t) -> (position (3,), yaw rad)."""
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    stamps = T0 + np.round(t * 1e9).astype(np.int64)
    pos, yaw = zip(*(func(ti) for ti in t), strict=True)
    quats = euler_to_quat(np.zeros(len(t)), np.zeros(len(t)), np.array(yaw))
    return stamps, np.array(pos, float), quats


def static(position, yaw):
    return pose_stream(lambda t: (position, yaw), duration_s=1.0)


FRAMES = T0 + 100 * MS + 200 * MS * np.arange(14)  # 5 FPS, 0.1 .. 2.7 s


# --- interpolation -------------------------------------------------------------------------


def test_linear_position_and_slerp_orientation():
    stamps = np.array([T0, T0 + 10 * MS], np.int64)
    pos = np.array([[0.0, 0, 0], [1.0, 2.0, -4.0]])
    quats = euler_to_quat(np.zeros(2), np.zeros(2), np.radians([0.0, 90.0]))
    p, q, ok = interpolate_poses(stamps, pos, quats, np.array([T0 + 2_500_000], np.int64))
    assert ok.all()
    np.testing.assert_allclose(p[0], [0.25, 0.5, -1.0], atol=1e-12)
    # slerp at a quarter: yaw 22.5 deg exactly (a normalized lerp would give 21.6 deg).
    half = math.radians(22.5) / 2
    np.testing.assert_allclose(q[0], [0, 0, math.sin(half), math.cos(half)], atol=1e-12)
    # the same rotation with the second quaternion's sign flipped: shortest arc, same result.
    _p, q2, _ok = interpolate_poses(
        stamps, pos, quats * np.array([[1], [-1]]), np.array([T0 + 2_500_000], np.int64)
    )
    assert abs(float(q2[0] @ q[0])) == pytest.approx(1.0, abs=1e-12)


def test_slerp_endpoints_and_identical_quaternions():
    q0 = euler_to_quat(0.1, -0.2, 0.3)
    q1 = euler_to_quat(-0.4, 0.5, 2.0)
    np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(np.abs(slerp(q0, q1, 1.0) @ q1), 1.0, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q0, 0.3), q0, atol=1e-12)  # small-angle fallback, no NaN
    # constant angular rate: the rotation angle from q0 grows linearly with alpha.
    total = 2 * math.acos(abs(float(q0 @ q1)))
    for a in (0.2, 0.7):
        qa = slerp(q0, q1, a)
        assert 2 * math.acos(min(1.0, abs(float(q0 @ qa)))) == pytest.approx(a * total, abs=1e-9)


def test_gaps_and_out_of_range_are_invalid_never_extrapolated():
    t_ms = np.concatenate([np.arange(0, 101, 10), np.arange(200, 301, 10)])
    stamps = T0 + t_ms * MS
    pos = np.column_stack([t_ms * 1e-3, np.zeros_like(t_ms), np.zeros_like(t_ms)]).astype(float)
    quats = np.tile([0.0, 0, 0, 1], (len(t_ms), 1))
    q_ms = np.array([-1e-6, 0, 95, 100, 150, 200, 205, 300, 300 + 1e-6])
    query = T0 + np.round(q_ms * MS).astype(np.int64)
    p, q, ok = interpolate_poses(stamps, pos, quats, query)
    np.testing.assert_array_equal(ok, [False, True, True, True, False, True, True, True, False])
    np.testing.assert_allclose(p[ok, 0], [0.0, 0.095, 0.100, 0.200, 0.205, 0.300], atol=1e-12)
    assert np.isnan(p[~ok]).all() and np.isnan(q[~ok]).all()
    # a looser gap limit bridges the 100 ms hole (linear in between).
    p2, _q, ok2 = interpolate_poses(stamps, pos, quats, query, max_gap_s=0.15)
    assert ok2[4] and p2[4, 0] == pytest.approx(0.150)


def test_unsorted_duplicate_and_nan_samples():
    stamps = T0 + np.array([20, 0, 10, 10, 30]) * MS
    pos = np.array([[2.0, 0, 0], [0, 0, 0], [1, 0, 0], [9, 9, 9], [np.nan, 0, 0]])
    quats = np.tile([0.0, 0, 0, 1], (5, 1))
    p, _q, ok = interpolate_poses(stamps, pos, quats, T0 + np.array([5, 15, 25]) * MS)
    # sorted, duplicate stamp keeps its first sample (after sorting: [1,0,0]), NaN sample dropped
    np.testing.assert_array_equal(ok, [True, True, False])
    np.testing.assert_allclose(p[:2, 0], [0.5, 1.5])


def test_interpolation_input_validation():
    stamps = np.array([T0, T0 + MS])
    with pytest.raises(ValueError):
        interpolate_poses(stamps, np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (2, 1)), stamps)
    with pytest.raises(ValueError):
        interpolate_poses(
            stamps.astype(float), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)), stamps
        )
    with pytest.raises(ValueError):
        interpolate_poses(
            stamps, np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)), stamps, max_gap_s=0
        )


# --- (i) distance and (ii) forward velocity --------------------------------------------------


def test_straight_flight_towards_wall():
    # base_link at x = 0.5 + 1.2 t, z = 1, yaw 0; radar mount 0.12 m ahead, 0.04 m below.
    stamps, pos, quats = pose_stream(lambda t: ([0.5 + 1.2 * t, 0.0, 1.0], 0.0))
    gt = ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG)
    assert gt["time_offset_s"] == pytest.approx(HALF_BURST_S)
    t_eval = 0.1 + 0.2 * np.arange(14) + HALF_BURST_S
    expected = 5.0 - (0.5 + 1.2 * t_eval + 0.12)
    assert gt["distance_valid"].all()
    np.testing.assert_allclose(gt["distance"], expected, atol=1e-9)
    # frame 3 by hand: t = 0.7 + 0.013824 s, base x = 1.3565888, radar x = 1.4765888
    assert gt["distance"][3] == pytest.approx(3.5234112, abs=1e-9)
    np.testing.assert_array_equal(gt["wall_index"], 0)
    np.testing.assert_allclose(gt["radar_origin"][:, 2], 0.96)
    # velocity: central difference, first and last frames invalid
    assert not gt["velocity_valid"][0] and not gt["velocity_valid"][-1]
    assert gt["velocity_valid"][1:-1].all()
    np.testing.assert_allclose(gt["velocity"][1:-1], 1.2, atol=1e-9)
    assert np.isnan(gt["velocity"][[0, -1]]).all()
    # the offset is a parameter: at the header stamp the drone is 13.824 ms * 1.2 m/s further away
    gt0 = ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG, time_offset_s=0.0)
    np.testing.assert_allclose(gt0["distance"] - gt["distance"], 1.2 * HALF_BURST_S, atol=1e-9)


def test_velocity_over_uneven_frame_steps_uses_stamps():
    # a dropped frame: stamps 0.1, 0.3, 0.7 s; x = 2 t^2 -> central difference is exact for the
    # mean slope: (x(0.7+o) - x(0.1+o)) / 0.6 = 2 (0.7+o + 0.1+o)
    stamps, pos, quats = pose_stream(
        lambda t: ([2.0 * t * t, 0.0, 1.0], 0.0), duration_s=1.0, rate_hz=1000
    )
    frames = T0 + np.array([100, 300, 700]) * MS
    gt = ground_truth(stamps, pos, quats, frames, make_scene(), CFG, time_offset_s=0.0)
    assert gt["velocity"][1] == pytest.approx(2.0 * (0.7 + 0.1), rel=1e-5)


def test_yawed_drone_perpendicular_distance():
    yaw = math.radians(20.0)
    stamps, pos, quats = static([1.0, 0.0, 1.0], yaw)
    frames = T0 + np.array([200, 400, 600]) * MS
    gt = ground_truth(stamps, pos, quats, frames, make_scene(), CFG)
    radar_x = 1.0 + 0.12 * math.cos(yaw)
    d = 5.0 - radar_x  # perpendicular: 3.887237...
    np.testing.assert_allclose(gt["distance"], d, atol=1e-12)
    np.testing.assert_allclose(gt["distance_along_boresight"], d / math.cos(yaw), atol=1e-12)
    assert abs(gt["distance"][0] - d / math.cos(yaw)) > 0.2  # we return the perpendicular one
    np.testing.assert_allclose(gt["velocity"][1], 0.0, atol=1e-12)


def test_u_turn_switches_to_the_faced_wall():
    stamps, pos, quats = static([1.0, 0.0, 1.0], math.pi)
    gt = ground_truth(stamps, pos, quats, T0 + np.array([300]) * MS, make_scene(), CFG)
    # facing -x: radar 0.12 m behind the base in x -> x = 0.88, west wall at x = -5
    assert gt["wall_index"][0] == 1 and gt["wall_names"][1] == "west"
    assert gt["distance"][0] == pytest.approx(5.88, abs=1e-12)
    # only the east wall listed: it is behind the radar -> invalid, not a negative/rear distance
    gt_e = ground_truth(
        stamps, pos, quats, T0 + np.array([300]) * MS, make_scene(task_walls=("east",)), CFG
    )
    assert not gt_e["distance_valid"][0] and np.isnan(gt_e["distance"][0])


def test_rotated_mount_uses_radar_boresight_and_default_walls():
    # radar mounted looking left (+y); base flies +y at 1 m/s with yaw 0; north wall at y = 4.
    mount = RadarMount(
        translation=[0.12, 0.0, -0.04], rotation_xyzw=euler_to_quat(0.0, 0.0, math.pi / 2)
    )
    walls = [
        Plane("east", "wall", [5, 0, 1.5], [-1, 0, 0], [0, 1, 0], [5, 1.5]),
        Plane("north", "wall", [0, 4, 1.5], [0, -1, 0], [1, 0, 0], [5, 1.5]),
    ]
    stamps, pos, quats = pose_stream(lambda t: ([0.0, -1.0 + t, 1.0], 0.0))
    gt = ground_truth(
        stamps, pos, quats, FRAMES, make_scene(mount, task_walls=(), walls=walls), CFG
    )
    t_eval = 0.1 + 0.2 * np.arange(14) + HALF_BURST_S
    np.testing.assert_array_equal(gt["wall_index"], 1)
    np.testing.assert_allclose(gt["distance"], 4.0 - (-1.0 + t_eval), atol=1e-9)
    np.testing.assert_allclose(gt["velocity"][1:-1], 1.0, atol=1e-9)
    np.testing.assert_allclose(gt["radar_rotation"][0] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_backwards_flight_signed_and_speed_modes():
    stamps, pos, quats = pose_stream(lambda t: ([3.0 - 1.2 * t, 0.0, 1.0], 0.0))
    gt = ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG)
    np.testing.assert_allclose(gt["velocity"][1:-1], -1.2, atol=1e-9)
    gs = ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG, velocity_mode="speed")
    np.testing.assert_allclose(gs["velocity"][1:-1], 1.2, atol=1e-9)
    with pytest.raises(ValueError):
        ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG, velocity_mode="radial")


def test_frames_outside_pose_stream_are_invalid():
    stamps, pos, quats = pose_stream(lambda t: ([0.5 + 1.2 * t, 0.0, 1.0], 0.0), duration_s=1.0)
    gt = ground_truth(stamps, pos, quats, FRAMES, make_scene(), CFG)
    # poses cover 0..1 s: frames at 0.1..0.9 s (+13.8 ms) valid, 1.1 s onwards invalid
    np.testing.assert_array_equal(gt["pose_valid"], np.arange(14) < 5)
    np.testing.assert_array_equal(gt["distance_valid"], np.arange(14) < 5)
    np.testing.assert_array_equal(gt["velocity_valid"], (np.arange(14) >= 1) & (np.arange(14) < 4))
    assert np.isnan(gt["distance"][5:]).all() and np.isnan(gt["target_angle"][5:]).all()


# --- (iii) target distance and (iv) target angle --------------------------------------------


def base_for_radar_at(radar_xyz, yaw, mount=None):
    mount = mount or RadarMount()
    r = quat_to_matrix(euler_to_quat(0.0, 0.0, yaw))
    return np.asarray(radar_xyz, float) - r @ mount.translation


@pytest.mark.parametrize(
    "radar_xyz, dist, angle",
    [
        (
            [2.0, 2.0, 0.0],
            math.sqrt(8.0),
            math.pi / 4,
        ),  # facing -x, reflector on its left (-y side)
        ([2.0, -2.0, 0.0], math.sqrt(8.0), -math.pi / 4),  # reflector to the right: negative angle
        ([2.0, 0.0, 1.0], math.sqrt(5.0), 0.0),  # straight ahead, 1 m above: slant range
        ([2.0 * math.sqrt(3.0), -2.0, 0.0], 4.0, -math.pi / 6),  # 30 deg right, 4 m
        ([2.0, -2.0 * math.sqrt(3.0), 0.0], 4.0, -math.pi / 3),  # 60 deg right, 4 m
    ],
)
def test_target_distance_and_azimuth(radar_xyz, dist, angle):
    base = base_for_radar_at(radar_xyz, math.pi)
    stamps, pos, quats = static(base, math.pi)
    gt = ground_truth(stamps, pos, quats, T0 + np.array([500]) * MS, make_scene(), CFG)
    np.testing.assert_allclose(gt["radar_origin"][0], radar_xyz, atol=1e-12)
    assert gt["target_distance_valid"][0] and gt["target_angle_valid"][0]
    assert gt["target_distance"][0] == pytest.approx(dist, abs=1e-12)
    assert gt["target_angle"][0] == pytest.approx(angle, abs=1e-12)


def test_no_target_and_no_walls_give_invalid_tasks():
    stamps, pos, quats = static([1.0, 0.0, 1.0], 0.0)
    gt = ground_truth(
        stamps,
        pos,
        quats,
        T0 + np.array([300]) * MS,
        make_scene(task_walls=(), walls=[], target=None),
        CFG,
    )
    assert gt["pose_valid"][0]
    for task in ("distance", "target_distance", "target_angle"):
        assert not gt[task + "_valid"].any() and np.isnan(gt[task]).all()


def test_ground_truth_input_validation():
    stamps, pos, quats = static([1.0, 0.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        ground_truth(stamps, pos, quats, T0 + np.array([300, 200]) * MS, make_scene(), CFG)
    with pytest.raises(ValueError, match="task_walls"):
        ground_truth(
            stamps, pos, quats, T0 + np.array([300]) * MS, make_scene(task_walls=("nope",)), CFG
        )
    with pytest.raises(ValueError, match="target"):
        ground_truth(
            stamps, pos, quats, T0 + np.array([300]) * MS, make_scene(target="ghost"), CFG
        )
    with pytest.raises(ValueError):
        ground_truth(stamps, pos, quats, T0 + np.array([300]) * MS, {"name": "broken"}, CFG)
