"""Radar configuration (paper Table I) and its derived quantities."""

from radar_repr_ros.config.radar_config import SPEED_OF_LIGHT, ConfigError, RadarConfig

__all__ = ["SPEED_OF_LIGHT", "ConfigError", "RadarConfig"]
