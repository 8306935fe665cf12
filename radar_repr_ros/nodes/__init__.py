"""ROS 2 nodes of radar_repr_ros (rclpy): thin adapters around the pure core.

One module per node (``replay_node``, ``dsp_node``, ``encoder_node``, ``task_node``,
``baseline_node``, ``evaluator_node``), each with one class and a ``main()`` installed as a console
script into ``lib/radar_repr_ros`` (so ``ros2 run radar_repr_ros <node>`` finds it).  Shared rclpy
plumbing is in :mod:`._ros`; the logic that is not ROS (stamp ordering, frame joining, the live
evaluation) is in the pure modules :mod:`.core` and :mod:`.live_eval`, tested with plain pytest.
Importing this package imports nothing heavy.
"""
NODES = ("replay_node", "dsp_node", "encoder_node", "task_node", "baseline_node", "evaluator_node")
