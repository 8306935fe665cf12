"""rosbag2 MCAP bag layer (rosbags only, no rclpy): writer, reader, message codec, HDF5 import.

Import the submodules directly (``from radar_repr_ros.bag.writer import RadarBagWriter``); this
package module imports nothing heavy itself.
"""

from .errors import BagError

__all__ = ["BagError"]
