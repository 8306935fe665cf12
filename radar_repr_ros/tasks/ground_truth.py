"""Ground truth for the four downstream tasks of the paper (section V-A), from MOCAP poses.

Pure numpy, no ROS: the offline evaluator (``radar-repr evaluate``) and the ROS evaluator node
call the same functions on plain arrays, so they give the same numbers on the same bag.

Inputs
------
* MOCAP poses of ``base_link`` in the ``mocap`` frame (~100 Hz): ``pose_stamps_ns`` int64 (N,),
  ``positions`` (N, 3) m, ``quats_xyzw`` (N, 4).
* Radar frame header stamps ``frame_stamps_ns`` int64 (F,).  A frame's stamp is the START of its
  first chirp; the pose is evaluated at ``stamp + time_offset_s``, by default
  ``config.active_frame_time_s / 2`` (the middle of the chirp burst, 13.8 ms for Table I).
* The scene description (dict as stored in the bag on ``/scene``, or a :class:`Scene`): radar
  mounting (``radar_link`` in ``base_link``), wall planes, ``task_walls`` and the ``target``.

Conventions
-----------
* Frames are REP 103 (x forward, y left, z up).  The radar boresight is the x axis of
  ``radar_link``; the radar origin is the ``radar_link`` origin, i.e. base pose o radar_mount.
* Orientation interpolation is true spherical linear interpolation (slerp) along the shortest
  arc (the second quaternion's sign is flipped when the dot product is negative); when the two
  quaternions are closer than ~1e-6 rad it falls back to a normalized lerp.
* Queries outside the pose stream, or inside a gap between consecutive pose samples longer than
  ``max_gap_s`` (50 ms by default), are INVALID: their values are NaN and their mask False.
  Nothing is extrapolated.  A query falling exactly on a pose sample is always valid.

Tasks (keys of :func:`ground_truth`'s result; each with a boolean ``<task>_valid`` mask)
--------------------------------------------------------------------------------------
* ``distance`` (i), m: perpendicular distance from the radar origin to the task wall the radar
  faces.  Candidates are the planes named in ``scene.task_walls`` (all planes with kind "wall"
  when the list is empty); per frame the chosen wall is the one whose normal is most opposite to
  the boresight (minimum ``normal . boresight``).  The value is ``plane.signed_distance(origin)``
  on the infinite plane: the foot of the perpendicular is NOT required to lie inside the wall
  rectangle (the paper measures "the distance to the wall" from MOCAP; scenario-2 walls are
  large).  The frame is invalid when the chosen wall is not in front of the radar
  (``-normal . boresight <= min_facing_cos``, default 0) or the radar is behind it
  (distance <= 0).  ``distance_along_boresight`` gives the ray length d / cos(angle) for
  reference (what a yawed radar would measure along its boresight).
* ``velocity`` (ii), m/s: the paper's central difference over the RADAR-FRAME time steps:
  ``(p[k+1] - p[k-1]) / (t[k+1] - t[k-1])`` of the interpolated radar origin, projected on the
  boresight at frame k (positive = moving forward along the boresight).  With
  ``velocity_mode="speed"`` the unsigned speed ``|p[k+1] - p[k-1]| / dt`` is returned instead.
  The first and last frames, and frames whose neighbours are invalid, are invalid.
* ``target_distance`` (iii), m: 3-D distance ``|reflector - radar origin|``.
* ``target_angle`` (iv), rad: azimuth ``atan2(y, x)`` of the reflector in ``radar_link``,
  positive to the LEFT (counter-clockwise about z, REP 103), matching
  ``RadarConfig.angle_bins_rad``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.geometry import slerp  # noqa: F401 (re-exported: tasks.ground_truth.slerp)
from radar_repr_ros.sim.scene import Scene, radar_poses

TASKS: tuple[str, ...] = ("distance", "velocity", "target_distance", "target_angle")
"""Task keys, in the paper's order (i)-(iv); shared by ground truth, baselines and metrics."""

TASK_UNITS: dict[str, str] = {
    "distance": "m",
    "velocity": "m/s",
    "target_distance": "m",
    "target_angle": "rad",
}

DEFAULT_MAX_GAP_S = 0.05


# --- pose interpolation --------------------------------------------------------------------


def clean_pose_stream(
    pose_stamps_ns: Any, positions: Any, quats: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate shapes; drop non-finite or zero-norm samples; sort by stamp; drop duplicate
    stamps."""
    t = np.asarray(pose_stamps_ns)
    p = np.asarray(positions, float)
    q = np.asarray(quats, float)
    if t.ndim != 1:
        raise ValueError(f"pose_stamps_ns must be 1-D, got shape {t.shape}")
    if not (np.issubdtype(t.dtype, np.integer) or t.size == 0):
        raise ValueError(f"pose_stamps_ns must be integer nanoseconds, got dtype {t.dtype}")
    n = t.shape[0]
    if p.shape != (n, 3):
        raise ValueError(f"positions must have shape ({n}, 3), got {p.shape}")
    if q.shape != (n, 4):
        raise ValueError(f"quats_xyzw must have shape ({n}, 4), got {q.shape}")
    t = t.astype(np.int64)
    norms = np.linalg.norm(q, axis=1) if n else np.zeros(0)
    keep = np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1) & (norms > 1e-9)
    t, p, q = t[keep], p[keep], q[keep] / norms[keep, None]
    order = np.argsort(t, kind="stable")
    t, p, q = t[order], p[order], q[order]
    if t.size > 1:
        first = np.concatenate([[True], np.diff(t) > 0])
        t, p, q = t[first], p[first], q[first]
    return t, p, q


def _ns_vector(values: Any, name: str) -> np.ndarray:
    """``values`` as a 1-D int64 array of nanosecond stamps, or a ValueError naming ``name``."""
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or arr.size == 0):
        raise ValueError(f"{name} must be integer nanoseconds, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def interpolate_poses(
    pose_stamps_ns: Any,
    positions: Any,
    quats_xyzw: Any,
    query_ns: Any,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose at each query stamp: positions linearly, orientations by shortest-arc slerp.

    ``pose_stamps_ns`` int64 (N,), ``positions`` (N, 3), ``quats_xyzw`` (N, 4); ``query_ns``
    int64 (F,).  Pose samples with non-finite values or zero-norm quaternions are dropped; the
    stream is sorted by stamp and duplicate stamps keep their first sample.

    Returns ``(positions (F, 3), quats_xyzw (F, 4), valid (F,) bool)``.  A query is valid when it
    lies within [first, last] pose stamp and its two bracketing samples are at most
    ``max_gap_s`` apart (or it hits a sample exactly).  Invalid rows are NaN.
    """
    if not (max_gap_s > 0):
        raise ValueError(f"max_gap_s must be positive, got {max_gap_s!r}")
    t, p, q = clean_pose_stream(pose_stamps_ns, positions, quats_xyzw)
    tq = _ns_vector(query_ns, "query_ns")
    f = tq.shape[0]
    out_p = np.full((f, 3), np.nan)
    out_q = np.full((f, 4), np.nan)
    valid = np.zeros(f, bool)
    if t.size == 0 or f == 0:
        return out_p, out_q, valid
    if t.size == 1:
        hit = tq == t[0]
        out_p[hit], out_q[hit], valid[hit] = p[0], q[0], True
        return out_p, out_q, valid
    in_range = (tq >= t[0]) & (tq <= t[-1])
    i0 = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    i1 = i0 + 1
    span = t[i1] - t[i0]  # int64 ns, > 0 after de-duplication
    exact = (tq == t[i0]) | (tq == t[i1])
    valid = in_range & ((span <= round(max_gap_s * 1e9)) | exact)
    # Relative int64 arithmetic first: float64 of absolute epoch ns loses ~100 ns of precision.
    alpha = np.clip((tq - t[i0]).astype(float) / span.astype(float), 0.0, 1.0)
    pos = p[i0] + alpha[:, None] * (p[i1] - p[i0])
    quat = slerp(q[i0], q[i1], alpha)
    out_p[valid] = pos[valid]
    out_q[valid] = quat[valid]
    return out_p, out_q, valid


# --- ground truth --------------------------------------------------------------------------


def _as_scene(scene: Scene | Mapping[str, Any]) -> Scene:
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, Mapping):
        return Scene.from_dict(scene)
    raise ValueError(f"scene must be a Scene or a scene dict, got {type(scene).__name__}")


def task_wall_planes(scene: Scene | Mapping[str, Any]) -> list:
    """Candidate planes for the wall task: ``scene.task_walls`` by name, else every
    kind=="wall"."""
    scene = _as_scene(scene)
    if scene.task_walls:
        names = {p.name for p in scene.planes}
        missing = [w for w in scene.task_walls if w not in names]
        if missing:
            raise ValueError(
                f"task_walls name plane(s) absent from the scene: {', '.join(missing)}"
            )
        return [scene.plane(w) for w in scene.task_walls]
    return [p for p in scene.planes if p.kind == "wall"]


def frame_eval_stamps_ns(frame_stamps_ns: Any, time_offset_s: float) -> np.ndarray:
    """Stamps at which poses are evaluated: header stamp (first chirp start) + offset, int64 ns."""
    stamps = _ns_vector(frame_stamps_ns, "frame_stamps_ns")
    if stamps.size > 1 and np.any(np.diff(stamps) <= 0):
        raise ValueError("frame_stamps_ns must be strictly increasing (sort the frames first)")
    if not np.isfinite(time_offset_s):
        raise ValueError(f"time_offset_s must be finite, got {time_offset_s!r}")
    return stamps + np.int64(round(time_offset_s * 1e9))


def ground_truth(
    pose_stamps_ns: Any,
    positions: Any,
    quats_xyzw: Any,
    frame_stamps_ns: Any,
    scene: Scene | Mapping[str, Any],
    config: RadarConfig | None = None,
    time_offset_s: float | None = None,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    velocity_mode: str = "boresight",
    min_facing_cos: float = 0.0,
) -> dict[str, Any]:
    """Ground truth of the four tasks at every radar frame (see the module docstring).

    Parameters: MOCAP poses of ``base_link`` in ``mocap`` (``pose_stamps_ns`` int64 (N,),
    ``positions`` (N, 3) m, ``quats_xyzw`` (N, 4)); radar header stamps ``frame_stamps_ns``
    int64 (F,), strictly increasing; ``scene`` (dict or :class:`Scene`); ``config`` (default
    Table I) sets the default ``time_offset_s = config.active_frame_time_s / 2``;
    ``velocity_mode`` "boresight" (signed, default) or "speed" (unsigned).

    Returns a dict of arrays, all of length F:

    * ``distance``, ``velocity``, ``target_distance``, ``target_angle`` (float, NaN where
      invalid) and ``distance_valid``, ``velocity_valid``, ``target_distance_valid``,
      ``target_angle_valid`` (bool);
    * ``stamps_ns`` (header stamps), ``eval_stamps_ns`` (stamp + offset), ``pose_valid``;
    * ``radar_origin`` (F, 3) m and ``radar_rotation`` (F, 3, 3) (radar_link -> mocap);
    * ``wall_index`` int (F,) into ``wall_names`` (-1 where none), ``distance_along_boresight``;
    * ``target_in_radar`` (F, 3): reflector position in ``radar_link``, m;
    * ``wall_names`` (list of str) and ``time_offset_s`` (float), for the record.
    """
    if velocity_mode not in ("boresight", "speed"):
        raise ValueError(f"velocity_mode must be 'boresight' or 'speed', got {velocity_mode!r}")
    scene = _as_scene(scene)
    config = RadarConfig() if config is None else config
    if time_offset_s is None:
        time_offset_s = config.active_frame_time_s / 2.0
    stamps = np.asarray(frame_stamps_ns)
    eval_ns = frame_eval_stamps_ns(stamps, float(time_offset_s))
    base_p, base_q, pose_valid = interpolate_poses(
        pose_stamps_ns, positions, quats_xyzw, eval_ns, max_gap_s=max_gap_s
    )
    origin, rot = _radar_frames(base_p, base_q, pose_valid, scene.radar_mount)
    boresight = rot[:, :, 0]  # x axis of radar_link in mocap, (F, 3)
    walls = task_wall_planes(scene)
    return {
        "stamps_ns": stamps.astype(np.int64),
        "eval_stamps_ns": eval_ns,
        "pose_valid": pose_valid,
        "radar_origin": origin,
        "radar_rotation": rot,
        "time_offset_s": float(time_offset_s),
        "wall_names": [w.name for w in walls],
        **_wall_distance(walls, origin, boresight, pose_valid, min_facing_cos),
        **_forward_velocity(origin, boresight, pose_valid, eval_ns, velocity_mode),
        **_target_geometry(scene, origin, rot, pose_valid),
    }


def _radar_frames(
    base_p: np.ndarray, base_q: np.ndarray, pose_valid: np.ndarray, mount
) -> tuple[np.ndarray, np.ndarray]:
    """``radar_link`` in ``mocap`` from the interpolated ``base_link`` poses (F, 3) m, (F, 4)
    xyzw: origins (F, 3) m and rotations (F, 3, 3) (radar_link -> mocap), NaN where the pose is
    invalid."""
    # identity in the invalid rows first, so that the composition raises no NaN warnings
    fill_q = np.where(pose_valid[:, None], base_q, np.array([0.0, 0.0, 0.0, 1.0]))
    fill_p = np.where(pose_valid[:, None], base_p, 0.0)
    origin, rot = (
        radar_poses(fill_p, fill_q, mount)
        if len(pose_valid)
        else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    )
    origin = np.where(pose_valid[:, None], origin, np.nan)
    rot = np.where(pose_valid[:, None, None], rot, np.nan)
    return origin, rot


def _wall_distance(
    walls: list,
    origin: np.ndarray,
    boresight: np.ndarray,
    pose_valid: np.ndarray,
    min_facing_cos: float,
) -> dict[str, np.ndarray]:
    """Task (i): perpendicular distance (F,) m from each radar origin (F, 3) m to the task wall
    whose normal is most opposite to the boresight (F, 3); also its validity, the chosen wall's
    index (-1 where none) and the ray length along the boresight."""
    f = len(pose_valid)
    dist = np.full(f, np.nan)
    along = np.full(f, np.nan)
    wall_index = np.full(f, -1, dtype=int)
    dist_valid = np.zeros(f, bool)
    if walls and f:
        normals = np.stack([w.normal for w in walls])  # (W, 3)
        facing = np.where(pose_valid[:, None], boresight, 0.0) @ normals.T  # (F, W): n . b
        idx = np.argmin(facing, axis=1)
        cos_face = -facing[np.arange(f), idx]
        signed = np.stack(
            [w.signed_distance(np.where(pose_valid[:, None], origin, 0.0)) for w in walls], axis=1
        )[np.arange(f), idx]
        dist_valid = pose_valid & (cos_face > min_facing_cos) & (signed > 0)
        wall_index = np.where(dist_valid, idx, -1)
        dist = np.where(dist_valid, signed, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            along = np.where(dist_valid, signed / np.where(dist_valid, cos_face, 1.0), np.nan)
    return {
        "distance": dist,
        "distance_valid": dist_valid,
        "wall_index": wall_index,
        "distance_along_boresight": along,
    }


def _forward_velocity(
    origin: np.ndarray,
    boresight: np.ndarray,
    pose_valid: np.ndarray,
    eval_ns: np.ndarray,
    velocity_mode: str,
) -> dict[str, np.ndarray]:
    """Task (ii): central difference of the radar origin (F, 3) m over frames k-1, k+1 at the
    evaluation stamps (F,) int64 ns, m/s, projected on the boresight of frame k (or its norm
    for ``velocity_mode="speed"``); the first and last frames are invalid."""
    f = len(pose_valid)
    vel = np.full(f, np.nan)
    vel_valid = np.zeros(f, bool)
    if f >= 3:
        ok = pose_valid[:-2] & pose_valid[1:-1] & pose_valid[2:]
        dt = (eval_ns[2:] - eval_ns[:-2]).astype(float) * 1e-9
        disp = np.where(ok[:, None], origin[2:] - origin[:-2], 0.0)
        vvec = disp / dt[:, None]
        if velocity_mode == "boresight":
            v = np.sum(vvec * np.where(ok[:, None], boresight[1:-1], 0.0), axis=1)
        else:
            v = np.linalg.norm(vvec, axis=1)
        vel[1:-1] = np.where(ok, v, np.nan)
        vel_valid[1:-1] = ok
    return {"velocity": vel, "velocity_valid": vel_valid}


def _target_geometry(
    scene: Scene, origin: np.ndarray, rot: np.ndarray, pose_valid: np.ndarray
) -> dict[str, np.ndarray]:
    """Tasks (iii), (iv): distance (F,) m and azimuth (F,) rad of the scene's corner reflector
    from each radar origin (F, 3) m, and its position (F, 3) m in ``radar_link`` (rotations
    (F, 3, 3), radar_link -> mocap); all invalid when the scene has no target."""
    f = len(pose_valid)
    tdist = np.full(f, np.nan)
    tang = np.full(f, np.nan)
    t_radar = np.full((f, 3), np.nan)
    t_valid = np.zeros(f, bool)
    if scene.target is not None:
        try:
            target = scene.point(scene.target).position
        except KeyError:
            raise ValueError(
                f"scene target {scene.target!r} is not a point of the scene"
            ) from None
        if f:
            rel = np.where(pose_valid[:, None], target - origin, 0.0)
            rot_t = np.swapaxes(np.where(pose_valid[:, None, None], rot, 0.0), -1, -2)
            local = np.einsum("fij,fj->fi", rot_t, rel)  # R^T (target - origin)
            t_valid = pose_valid.copy()
            tdist = np.where(t_valid, np.linalg.norm(rel, axis=1), np.nan)
            tang = np.where(t_valid, np.arctan2(local[:, 1], local[:, 0]), np.nan)
            t_radar = np.where(t_valid[:, None], local, np.nan)
    return {
        "target_distance": tdist,
        "target_distance_valid": t_valid.copy(),
        "target_angle": tang,
        "target_angle_valid": t_valid.copy(),
        "target_in_radar": t_radar,
    }
