"""ROS 2 nodes of radar_repr_ros (rclpy): thin adapters around the pure core.

One module per node (``<name>_node.py``: ``replay_node``, ``dsp_node``, ``encoder_node``,
``task_node``, ``baseline_node``, ``evaluator_node``, ``viz_node``), each with one class and a
``main()`` installed as a console script into ``lib/radar_repr_ros`` (so ``ros2 run
radar_repr_ros <node>`` finds it); setup.py's ``NODES`` is the one list of them (a test checks
it against the modules here).  Shared rclpy
plumbing is in :mod:`._ros`; the logic that is not ROS (stamp ordering, frame joining, the live
evaluation) is in the pure modules :mod:`.core` and :mod:`.live_eval`, tested with plain pytest.
Importing this package imports nothing heavy: the rclpy helpers that code outside this package
may use (the benchmarks) are exported lazily below, so ``from radar_repr_ros.nodes import qos``
imports rclpy but ``import radar_repr_ros.nodes`` does not.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "EstimatePublishers": "radar_repr_ros.nodes._ros",
    "qos": "radar_repr_ros.nodes._ros",
    "stamp_ns": "radar_repr_ros.nodes._ros",
    "topic_qos": "radar_repr_ros.nodes._ros",
    "use_shm_profile": "radar_repr_ros.nodes._ros",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'radar_repr_ros.nodes' has no attribute {name!r}")
