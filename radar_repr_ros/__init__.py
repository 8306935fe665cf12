"""radar_repr_ros: learned FMCW radar representations for indoor drones (ROS 2 Jazzy).

The core sub-packages (config, sim, bag, dsp, tasks, models) never import rclpy; the ROS 2
adapters live in ``radar_repr_ros.nodes``.
"""

__version__ = "0.1.0"
