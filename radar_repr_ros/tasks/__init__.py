"""Downstream tasks of the paper (section V): ground truth from MOCAP, error metrics (Table II)
and the classical radar-processing baselines.  Pure numpy, no rclpy.

Task keys, shared by every module: ``distance`` (i, m), ``velocity`` (ii, m/s), ``target_distance``
(iii, m), ``target_angle`` (iv, rad, positive left).  Figures live in :mod:`.report` (imports
matplotlib lazily, so it is not imported here).
"""

from radar_repr_ros.tasks.baselines import classical_baselines
from radar_repr_ros.tasks.ground_truth import TASK_UNITS, TASKS, ground_truth, interpolate_poses
from radar_repr_ros.tasks.metrics import (
    ErrorStats,
    error_stats,
    evaluate_methods,
    table2,
    table2_markdown,
)

__all__ = [
    "TASKS",
    "TASK_UNITS",
    "ground_truth",
    "interpolate_poses",
    "classical_baselines",
    "ErrorStats",
    "error_stats",
    "evaluate_methods",
    "table2",
    "table2_markdown",
]
