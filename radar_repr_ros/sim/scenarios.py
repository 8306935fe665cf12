"""The paper's three recording scenarios (section III), deterministic by seed.

* ``aisles`` (scenario 1): flights through narrow aisles between metal shelves, dense clutter.
* ``wall`` (scenario 2): wall-to-wall flights in an open space with U-turns, forward speed up to
  ~1.5 m/s, slowly varying yaw misalignment and lateral drift.
* ``target`` (scenario 3): hovering at 0.5-4.5 m and +-45 deg around a corner reflector placed at
  the MOCAP origin.

And one bench recording that is not in the paper: ``calibration``, the drone on a stand (motors
off) with a machined corner reflector at the radar's boresight, 2-5 m away, in an absorber-lined
bay: what TI's ``compRangeBiasAndRxChanPhase`` procedure measures
(``radar-repr calibrate``).  Its range is recorded in the scene (``scene["calibration"]``).

Each builder returns a :class:`ScenarioSetup`: the scene (geometry stored in the bag), the
trajectory of ``base_link`` and the time of the first radar frame.  Pure numpy, no ROS.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.sim.scene import Plane, PointScatterer, RadarMount, Scene, trihedral_rcs_m2
from radar_repr_ros.sim.trajectory import (
    Trajectory,
    attitude_from_motion,
    min_jerk,
    ou_process,
    smooth,
)

if TYPE_CHECKING:  # annotation only; realism_profile is imported where it is used
    from radar_repr_ros.sim.realism import Realism

SCENARIOS = ("aisles", "wall", "target", "calibration")
#: the scenarios flown by the drone (the paper's three); ``calibration`` is a bench recording
FLIGHT_SCENARIOS = ("aisles", "wall", "target")
#: the bench scenario: no flight, so no mount, reflector or vibration errors (see FrameSimulator)
CALIBRATION_SCENARIO = "calibration"
CALIBRATION_RANGE_M = (2.0, 5.0)  # reflector range of a calibration bench, drawn per seed
CALIBRATION_REFLECTOR = "calibration_reflector"
TRAJ_RATE_HZ = 100.0
LEAD_IN_S = 1.0  # trajectory (and MOCAP) before the first frame
LEAD_OUT_S = 1.0


@dataclass
class ScenarioSetup:
    scene: Scene
    trajectory: Trajectory
    first_frame_time_s: float
    #: extra top-level fields of the bag's ``/scene`` JSON (the calibration bench's reflector)
    scene_extras: dict[str, Any] = field(default_factory=dict)


def build_scenario(
    name: str,
    num_frames: int,
    seed: int,
    config: RadarConfig | None = None,
    realism: Realism | str = "ideal",
) -> ScenarioSetup:
    """Scene + trajectory covering ``num_frames`` radar frames, deterministic by ``seed``.

    ``realism`` (``radar_repr_ros.sim.realism``) shapes the flight: under ``lab`` the wall
    scenario is flown by hand (yaw excursions of tens of degrees); ``ideal`` is unchanged."""
    from radar_repr_ros.sim.realism import realism_profile

    realism = realism_profile(realism)
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    if num_frames < 1:
        raise ValueError(f"--frames must be >= 1, got {num_frames}")
    config = config or RadarConfig()
    duration = LEAD_IN_S + num_frames * config.frame_period_s + LEAD_OUT_S
    rng = np.random.default_rng([seed, SCENARIOS.index(name)])
    if name == CALIBRATION_SCENARIO:
        scene, traj, extras = _calibration(rng, duration, seed, config)
        return ScenarioSetup(scene, traj, LEAD_IN_S, extras)
    builder = {"aisles": _aisles, "wall": _wall, "target": _target}[name]
    if name == "wall":
        scene, traj = _wall(rng, duration, seed, config, realism)
    else:
        scene, traj = builder(rng, duration, seed, config)
    return ScenarioSetup(scene, traj, LEAD_IN_S)


# --- geometry helpers -------------------------------------------------------------------------


def _room(
    x_half: float, y_half: float, height: float, floor_z: float = 0.0, material: str = "plaster"
) -> list[Plane]:
    """Four walls (normals pointing into the room), floor and ceiling."""
    zc = floor_z + height / 2
    return [
        Plane(
            "wall_x_pos",
            "wall",
            [x_half, 0, zc],
            [-1, 0, 0],
            [0, 1, 0],
            [y_half, height / 2],
            material,
        ),
        Plane(
            "wall_x_neg",
            "wall",
            [-x_half, 0, zc],
            [1, 0, 0],
            [0, 1, 0],
            [y_half, height / 2],
            material,
        ),
        Plane(
            "wall_y_pos",
            "wall",
            [0, y_half, zc],
            [0, -1, 0],
            [1, 0, 0],
            [x_half, height / 2],
            material,
        ),
        Plane(
            "wall_y_neg",
            "wall",
            [0, -y_half, zc],
            [0, 1, 0],
            [1, 0, 0],
            [x_half, height / 2],
            material,
        ),
        Plane("floor", "floor", [0, 0, floor_z], [0, 0, 1], [1, 0, 0], [x_half, y_half], "floor"),
        Plane(
            "ceiling",
            "ceiling",
            [0, 0, floor_z + height],
            [0, 0, -1],
            [1, 0, 0],
            [x_half, y_half],
            "ceiling",
        ),
    ]


def _clutter_points(
    rng: np.random.Generator,
    n: int,
    lo: np.ndarray,
    hi: np.ndarray,
    rcs_range: tuple[float, float],
    prefix: str,
) -> list[PointScatterer]:
    """Furniture-like clutter: isotropic points, log-uniform RCS."""
    pts = []
    for i in range(n):
        rcs = math.exp(rng.uniform(math.log(rcs_range[0]), math.log(rcs_range[1])))
        pts.append(PointScatterer(f"{prefix}{i}", "clutter", rng.uniform(lo, hi), rcs))
    return pts


def _pole(
    name: str, x: float, y: float, z0: float, z1: float, rcs_per_m: float, step: float = 0.25
):
    """A vertical metal pole (tripod, rack upright) as points along its height."""
    zs = np.arange(z0 + step / 2, z1, step)
    return [
        PointScatterer(f"{name}_{i}", "pole", [x, y, z], rcs_per_m * step)
        for i, z in enumerate(zs)
    ]


def _finish(
    times: np.ndarray,
    positions: np.ndarray,
    yaw: np.ndarray,
    rng: np.random.Generator,
    smooth_s: float = 0.3,
) -> Trajectory:
    dt = times[1] - times[0]
    positions = smooth(positions, dt, smooth_s)
    yaw = smooth(yaw, dt, smooth_s)
    euler = attitude_from_motion(times, positions, yaw)
    # small attitude jitter from the attitude controller
    euler[:, 0] += smooth(ou_process(rng, len(times), dt, math.radians(0.6), 0.5), dt, 0.1)
    euler[:, 1] += smooth(ou_process(rng, len(times), dt, math.radians(0.6), 0.5), dt, 0.1)
    return Trajectory(times, positions, euler)


# --- scenario 2: wall to wall -----------------------------------------------------------------


def _wall_scene(rng: np.random.Generator, seed: int, realism=None) -> Scene:
    """The open room: task walls at x = +-5 m, side-wall clutter, tripods, radiator and door."""
    x_half, y_half, height = 5.0, 4.0, 3.2
    planes = _room(
        x_half,
        y_half,
        height,
        material=(realism.wall_material if realism is not None else None) or "plaster",
    )
    points = []
    # furniture and lab equipment along the side walls (outliers for the peak picker)
    points += _clutter_points(
        rng, 10, np.array([-4.5, 2.8, 0.2]), np.array([4.5, 3.8, 1.8]), (0.02, 0.5), "side_a"
    )
    points += _clutter_points(
        rng, 10, np.array([-4.5, -3.8, 0.2]), np.array([4.5, -2.8, 1.8]), (0.02, 0.5), "side_b"
    )
    # MOCAP camera tripods in the corners, a metal door frame and a radiator on the end walls
    for i, (x, y) in enumerate([(4.6, 3.6), (-4.6, 3.6), (4.6, -3.6), (-4.6, -3.6)]):
        points += _pole(f"tripod{i}", x, y, 0.0, 2.2, 0.8)
    planes.append(
        Plane(
            "radiator",
            "clutter",
            [x_half - 0.08, rng.uniform(-2.5, 2.5), 0.6],
            [-1, 0, 0],
            [0, 1, 0],
            [0.5, 0.3],
            "metal",
        )
    )
    planes.append(
        Plane(
            "door",
            "clutter",
            [-x_half + 0.02, rng.uniform(-2.5, 2.5), 1.05],
            [1, 0, 0],
            [0, 1, 0],
            [0.45, 1.0],
            "metal",
        )
    )
    return Scene(
        "wall",
        seed,
        planes,
        points,
        RadarMount(),
        task_walls=["wall_x_pos", "wall_x_neg"],
        target=None,
    )


def _trapezoid(dist: float, v_max: float, accel: float, dt: float) -> np.ndarray:
    """Distance covered at each ``dt`` step of a trapezoidal speed profile over ``dist``
    (triangular when ``dist`` is too short to reach ``v_max``)."""
    t_acc = v_max / accel
    if accel * t_acc**2 > dist:
        t_acc = math.sqrt(dist / accel)
        v_max = accel * t_acc
    t_cruise = (dist - accel * t_acc**2) / v_max
    seg_t = np.arange(0, 2 * t_acc + t_cruise, dt)
    return np.where(
        seg_t < t_acc,
        0.5 * accel * seg_t**2,
        np.where(
            seg_t < t_acc + t_cruise,
            0.5 * accel * t_acc**2 + v_max * (seg_t - t_acc),
            dist - 0.5 * accel * np.maximum(2 * t_acc + t_cruise - seg_t, 0) ** 2,
        ),
    )


def _wall_flight(
    rng: np.random.Generator, times: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x, heading, leg)`` at ``times``: straight legs between the walls, each followed by a
    U-turn; ``leg`` is the index of the straight leg (the U-turn belongs to the next)."""
    x = np.empty_like(times)
    heading = np.empty_like(times)
    leg = np.zeros(len(times), int)
    # piecewise: hover -> accelerate -> cruise -> brake at the turn point -> U-turn (yaw 180 deg)
    pos, direction, t_i = -rng.uniform(2.8, 3.8), 1.0, 0
    while t_i < len(times):
        v_max = rng.uniform(0.8, 1.5)
        accel = rng.uniform(0.5, 0.9)
        target = direction * rng.uniform(2.8, 3.9)
        s = _trapezoid(abs(target - pos), v_max, accel, dt)
        yaw0 = 0.0 if direction > 0 else math.pi
        n = min(len(s), len(times) - t_i)
        x[t_i : t_i + n] = pos + direction * s[:n]
        heading[t_i : t_i + n] = yaw0
        t_i += n
        pos = target
        # U-turn: hover while yawing 180 deg in 2-3.5 s
        turn_t = np.arange(0, rng.uniform(2.0, 3.5), dt)
        n = min(len(turn_t), len(times) - t_i)
        x[t_i : t_i + n] = pos
        heading[t_i : t_i + n] = yaw0 + math.pi * min_jerk(turn_t[:n] / turn_t[-1])
        leg[t_i:] += 1
        t_i += n
        direction = -direction
    return x, np.unwrap(heading), leg


def _hand_flown_yaw(
    yaw_err: np.ndarray, leg: np.ndarray, seed: int, realism, dt: float
) -> np.ndarray:
    """``yaw_err`` plus a hand-flown pilot's yaw: each leg held at an offset of tens of degrees
    from the perpendicular (re-aimed at each U-turn, blended over ~1 s), a wander on top."""
    # a separate stream, so the ideal flight is unchanged
    hrng = np.random.default_rng([seed, 1, 55])
    n_legs = leg.max() + 1
    offsets = np.radians(
        hrng.uniform(realism.leg_yaw_offset_min_deg, realism.leg_yaw_offset_deg, n_legs)
    )
    offsets *= hrng.choice([-1.0, 1.0], n_legs)
    wander = ou_process(
        hrng, len(leg), dt, math.radians(realism.yaw_wander_deg), realism.yaw_wander_tau_s
    )
    return yaw_err + smooth(offsets[leg], dt, 0.5) + wander


def _wall(rng: np.random.Generator, duration: float, seed: int, config: RadarConfig, realism=None):
    scene = _wall_scene(rng, seed, realism)
    dt = 1.0 / TRAJ_RATE_HZ
    times = np.arange(0.0, duration + dt, dt)
    x, heading, leg = _wall_flight(rng, times, dt)
    yaw_err = ou_process(rng, len(times), dt, math.radians(6.0), 4.0)
    if realism is not None and (realism.leg_yaw_offset_deg or realism.yaw_wander_deg):
        yaw_err = _hand_flown_yaw(yaw_err, leg, seed, realism, dt)
    y = ou_process(rng, len(times), dt, 0.3, 6.0) + rng.uniform(-0.5, 0.5)
    z = 1.4 + ou_process(rng, len(times), dt, 0.05, 3.0)
    traj = _finish(times, np.stack([x, y, z], 1), heading + yaw_err, rng)
    return scene, traj


# --- scenario 3: corner reflector -------------------------------------------------------------


def _target_scene(rng: np.random.Generator, seed: int, config: RadarConfig) -> Scene:
    """The corner reflector on its stand at the MOCAP origin, lab clutter and MOCAP tripods."""
    floor_z = -1.3  # the reflector stands on a 1.3 m pole; MOCAP origin at its phase centre
    planes = _room(7.0, 6.0, 3.4, floor_z=floor_z)
    # An aluminium-foil pyramid, 10 cm edges: its faces are neither flat nor at exactly 90 deg,
    # so it is taken 5 dB below the ideal trihedral (4 pi a^4 / 3 lambda^2 = 28.8 m^2).
    edge, foil_efficiency = 0.10, 10 ** (-5 / 10)
    reflector = PointScatterer(
        "corner_reflector",
        "corner_reflector",
        [0.0, 0.0, 0.0],
        foil_efficiency * trihedral_rcs_m2(edge, config.wavelength_m),
        axis=[1, 0, 0],
        beam_exponent=4.0,
    )
    points = [reflector] + _pole("stand", 0.0, 0.0, floor_z, -0.1, 0.05)
    # lab furniture and equipment around the open space, MOCAP tripods at the edges
    points += _clutter_points(
        rng,
        20,
        np.array([-6.5, -5.5, floor_z + 0.2]),
        np.array([6.5, 5.5, floor_z + 2.0]),
        (0.02, 0.6),
        "lab",
    )
    for i, (x, y) in enumerate([(6.5, 5.5), (-6.5, 5.5), (6.5, -5.5), (-6.5, -5.5), (6.5, 0.0)]):
        points += _pole(f"tripod{i}", x, y, floor_z, floor_z + 2.2, 0.8)
    return Scene(
        "target", seed, planes, points, RadarMount(), task_walls=[], target="corner_reflector"
    )


def _hover_point(rng: np.random.Generator, mount_x: float) -> tuple[np.ndarray, float]:
    """``(base_link position, yaw)`` of a hover 0.5-4.5 m from the reflector, within +-40 deg of
    its axis, with the reflector within +-45 deg of the boresight."""
    r = rng.uniform(0.5, 4.5)
    beta = rng.uniform(-math.radians(40), math.radians(40))  # position bearing from the reflector
    alpha = rng.uniform(-math.radians(45), math.radians(45))  # reflector azimuth seen by the radar
    radar = np.array(
        [r * math.cos(beta), r * math.sin(beta), rng.uniform(-0.3, 0.3)]
    )  # hand-flown height
    yaw_ = beta + math.pi - alpha
    # place base_link so that the radar origin (mount offset along body x) is at ``radar``
    base = radar - mount_x * np.array([math.cos(yaw_), math.sin(yaw_), 0.0])
    return base, yaw_


def _hover_flight(
    rng: np.random.Generator, times: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(positions, yaw)`` at ``times``: dwell 4-8 s at a hover point, move to the next (min
    jerk, ~0.5 m/s, at least 1.5 s), and so on."""
    pos = np.empty((len(times), 3))
    yaw = np.empty(len(times))
    mount_x = RadarMount().translation[0]
    cur, cur_yaw = _hover_point(rng, mount_x)
    t_i = 0
    while t_i < len(times):
        dwell = np.arange(0, rng.uniform(4.0, 8.0), dt)
        n = min(len(dwell), len(times) - t_i)
        pos[t_i : t_i + n] = cur
        yaw[t_i : t_i + n] = cur_yaw
        t_i += n
        nxt, nxt_yaw = _hover_point(rng, mount_x)
        nxt_yaw = cur_yaw + (nxt_yaw - cur_yaw + math.pi) % (2 * math.pi) - math.pi
        move_t = max(1.5, np.linalg.norm(nxt - cur) / 0.5)
        tt = np.arange(0, move_t, dt)
        n = min(len(tt), len(times) - t_i)
        u = min_jerk(tt[:n] / move_t)
        pos[t_i : t_i + n] = cur + u[:, None] * (nxt - cur)
        yaw[t_i : t_i + n] = cur_yaw + u * (nxt_yaw - cur_yaw)
        t_i += n
        cur, cur_yaw = nxt, nxt_yaw
    return pos, yaw


def _target(rng: np.random.Generator, duration: float, seed: int, config: RadarConfig):
    scene = _target_scene(rng, seed, config)
    dt = 1.0 / TRAJ_RATE_HZ
    times = np.arange(0.0, duration + dt, dt)
    pos, yaw = _hover_flight(rng, times, dt)
    pos += np.stack([ou_process(rng, len(times), dt, 0.02, 1.5) for _ in range(3)], 1)
    yaw += ou_process(rng, len(times), dt, math.radians(1.5), 1.5)
    traj = _finish(times, pos, yaw, rng, smooth_s=0.2)
    return scene, traj


# --- scenario 1: aisles -----------------------------------------------------------------------

SHELF_LEN, SHELF_DEPTH, SHELF_H = 9.0, 0.6, 2.4  # a shelf row: length, depth, height (m)


def _shelf_row(
    rng: np.random.Generator, i: int, yc: float
) -> tuple[list[Plane], list[PointScatterer]]:
    """Shelf row ``i`` centred at y = ``yc``: cardboard faces, metal boards, uprights, goods."""
    shelf_len, shelf_depth, shelf_h = SHELF_LEN, SHELF_DEPTH, SHELF_H
    planes, points = [], []
    for side in (-1, 1):  # both long faces of the shelf row, facing the aisles
        planes.append(
            Plane(
                f"shelf{i}_face{side:+d}",
                "shelf",
                [0.0, yc + side * shelf_depth / 2, shelf_h / 2],
                [0, side, 0],
                [1, 0, 0],
                [shelf_len / 2, shelf_h / 2],
                "cardboard",
            )
        )
    for level, zl in enumerate((0.1, 0.9, 1.7, 2.4)):  # metal shelf boards
        planes.append(
            Plane(
                f"shelf{i}_board{level}",
                "shelf",
                [0.0, yc, zl],
                [0, 0, 1],
                [1, 0, 0],
                [shelf_len / 2, shelf_depth / 2],
                "metal",
                two_sided=True,
            )
        )
    for j, xu in enumerate(np.arange(-shelf_len / 2, shelf_len / 2 + 0.01, 1.5)):  # uprights
        for side in (-1, 1):
            points += _pole(
                f"upright{i}_{j}_{side:+d}", xu, yc + side * shelf_depth / 2, 0.0, shelf_h, 1.5
            )
    # boxes and goods sticking out of the shelves
    points += _clutter_points(
        rng,
        25,
        np.array([-shelf_len / 2, yc - shelf_depth / 2 - 0.1, 0.2]),
        np.array([shelf_len / 2, yc + shelf_depth / 2 + 0.1, shelf_h]),
        (0.01, 0.3),
        f"goods{i}_",
    )
    return planes, points


def _aisles_scene(rng: np.random.Generator, seed: int) -> tuple[Scene, np.ndarray]:
    """``(scene, y of the shelf rows)``: a concrete hall with three shelf rows, aisles of
    1.4-1.8 m between their faces."""
    x_half, y_half, height = 7.0, 5.0, 4.0
    planes = _room(x_half, y_half, height, material="concrete")
    points = []
    aisle_w = rng.uniform(1.4, 1.8)
    rows_y = np.array([-1.0, 0.0, 1.0]) * (SHELF_DEPTH + aisle_w)  # aisle_w between the faces
    for i, yc in enumerate(rows_y):
        row_planes, row_points = _shelf_row(rng, i, yc)
        planes += row_planes
        points += row_points
    scene = Scene("aisles", seed, planes, points, RadarMount(), task_walls=[], target=None)
    return scene, rows_y


def _loop_xy(
    rng: np.random.Generator, loop: np.ndarray, times: np.ndarray, dt: float
) -> np.ndarray:
    """Positions (N, 2) along the closed polyline ``loop`` at a wandering 0.6-1.1 m/s speed,
    from a random start."""
    seg = np.diff(loop, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    speed = 0.6 + 0.5 * smooth(np.abs(ou_process(rng, len(times), dt, 1.0, 5.0)), dt, 1.0)
    arc = np.cumsum(speed) * dt + rng.uniform(0, seg_len.sum())
    arc = np.mod(arc, seg_len.sum())
    cum = np.concatenate([[0], np.cumsum(seg_len)])
    idx = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(seg) - 1)
    frac = (arc - cum[idx]) / seg_len[idx]
    return loop[idx] + frac[:, None] * seg[idx]


def _aisles(rng: np.random.Generator, duration: float, seed: int, config: RadarConfig):
    scene, rows_y = _aisles_scene(rng, seed)
    # lawn-mower loop: along aisle A (+x), across the end, back along aisle B (-x), across
    aisles_y = (rows_y[:-1] + rows_y[1:]) / 2
    end_x = SHELF_LEN / 2 + 0.9
    loop = np.array(
        [
            [-end_x, aisles_y[0]],
            [end_x, aisles_y[0]],
            [end_x, aisles_y[1]],
            [-end_x, aisles_y[1]],
            [-end_x, aisles_y[0]],
        ]
    )
    dt = 1.0 / TRAJ_RATE_HZ
    times = np.arange(0.0, duration + dt, dt)
    xy = _loop_xy(rng, loop, times, dt)
    # heading follows the path (unwrap the loop's turns), smoothed so that corners become turns
    vel = np.gradient(smooth(xy, dt, 0.8), axis=0)
    yaw = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0])) + ou_process(
        rng, len(times), dt, math.radians(4), 3.0
    )
    xy += np.stack([ou_process(rng, len(times), dt, 0.12, 4.0) for _ in range(2)], 1)
    z = 1.3 + ou_process(rng, len(times), dt, 0.08, 3.0)
    traj = _finish(times, np.column_stack([xy, z]), smooth(yaw, dt, 0.5), rng, smooth_s=0.4)
    return scene, traj


# --- bench: array calibration -----------------------------------------------------------------


def _calibration(rng: np.random.Generator, duration: float, seed: int, config: RadarConfig):
    """The drone on a stand 1.2 m above the floor, yaw 0, and a machined trihedral (10 cm
    edges, its phase centre surveyed) on the radar's boresight at a range drawn from
    :data:`CALIBRATION_RANGE_M`, in a bay whose walls are 8 m away and lined with absorber.

    Returns ``(scene, trajectory, scene_extras)``; ``scene_extras["calibration"]`` records the
    reflector's name and its range from the radar origin (m), which ``radar-repr calibrate``
    reads."""
    floor_z = 0.0
    mount = RadarMount()
    base = np.array([0.0, 0.0, floor_z + 1.2])
    radar_origin = base + mount.rotation @ np.zeros(3) + mount.translation  # yaw 0, level
    boresight = mount.rotation @ np.array([1.0, 0.0, 0.0])
    range_m = float(rng.uniform(*CALIBRATION_RANGE_M))
    apex = radar_origin + range_m * boresight
    planes = [
        dataclasses.replace(plane, material="absorber")
        for plane in _room(8.0 + range_m, 8.0, 4.0, floor_z=floor_z)
    ]
    reflector = PointScatterer(
        CALIBRATION_REFLECTOR,
        "corner_reflector",
        apex.tolist(),
        trihedral_rcs_m2(0.10, config.wavelength_m),
        axis=(-boresight).tolist(),
        beam_exponent=4.0,
    )
    # a thin plastic tripod under it: weak, at the reflector's range and azimuth
    points = [reflector] + _pole("stand", apex[0], apex[1], floor_z, apex[2] - 0.1, 0.002)
    scene = Scene(CALIBRATION_SCENARIO, seed, planes, points, mount, task_walls=[], target=None)
    dt = 1.0 / TRAJ_RATE_HZ
    times = np.arange(0.0, duration + dt, dt)
    positions = np.repeat(base[None], len(times), 0)
    traj = Trajectory(times, positions, np.zeros((len(times), 3)))
    extras = {
        "calibration": {
            "reflector": CALIBRATION_REFLECTOR,
            "range_m": range_m,
            "azimuth_rad": 0.0,
            "note": "machined trihedral at the radar boresight; range from the radar origin "
            "to its phase centre (the apex), surveyed",
        }
    }
    return scene, traj, extras
