"""The scene as 3-D boxes for a viewer, and the evaluator's figures out of ``/diagnostics``.

Pure numpy (no rclpy, no foxglove): plain tuples and dicts that :mod:`radar_repr_ros.viz.view`
turns into Foxglove messages.  Frames: everything here is in ``mocap`` (the scene's world frame,
REP 103), as the ``/scene`` description gives it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import rotation_matrix_to_quat_xyzw
from ..sim.scene import Scene
from ..tasks.metrics import parse_summary_text

WALL_THICKNESS_M = 0.05  #: the planes are drawn as boxes this thick, centred on the plane
REFLECTOR_SIZE_M = 0.15  #: the corner reflector's cube edge in the view


@dataclass(frozen=True)
class Box:
    """One box in ``mocap``: ``center`` (3,) m, ``quat_xyzw`` (4,), ``size`` (3,) m along its own
    x (the plane's u axis), y (v) and z (normal)."""

    name: str
    kind: str  # "wall", "floor", ..., or "reflector"
    center: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    size: tuple[float, float, float]
    is_task: bool  # a task wall or the task's target


def scene_boxes(scene: dict) -> list[Box]:
    """Every plane of ``scene`` (the ``/scene`` dict) as a thin box, then every point scatterer
    as a small cube; ``is_task`` marks the task walls and the target (ValueError for a scene
    that does not parse)."""
    sc = Scene.from_dict(scene)
    task_walls = set(sc.task_walls or [p.name for p in sc.planes if p.kind == "wall"])
    boxes = []
    for plane in sc.planes:
        rot = np.stack([plane.u_axis, plane.v_axis, plane.normal], axis=1)  # columns: box axes
        q = rotation_matrix_to_quat_xyzw(rot[None])[0]
        size = (2 * plane.half_extent[0], 2 * plane.half_extent[1], WALL_THICKNESS_M)
        boxes.append(
            Box(
                plane.name,
                plane.kind,
                _xyz(plane.center),
                (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                (float(size[0]), float(size[1]), float(size[2])),
                plane.name in task_walls,
            )
        )
    for point in sc.points:
        boxes.append(
            Box(
                point.name,
                "reflector" if point.name == sc.target else point.kind,
                _xyz(point.position),
                (0.0, 0.0, 0.0, 1.0),
                (REFLECTOR_SIZE_M,) * 3,
                point.name == sc.target,
            )
        )
    return boxes


def _xyz(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def evaluator_metrics(values: dict[str, str]) -> dict[str, dict[str, dict[str, float]]]:
    """``{row: {task: {"n", "rmse", "median", "iqr"}}}`` from the key/values of the evaluator's
    ``/diagnostics`` status (keys ``"<row>/<task>"``, values
    :meth:`~radar_repr_ros.tasks.metrics.ErrorStats.summary_text`); other keys are skipped."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for key, text in values.items():
        row, _, task = key.rpartition("/")
        if not row:
            continue
        try:
            out.setdefault(row, {})[task] = parse_summary_text(text)
        except ValueError:
            continue
    return {row: tasks for row, tasks in out.items() if tasks}
