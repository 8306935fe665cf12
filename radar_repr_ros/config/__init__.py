"""Radar configuration (paper Table I) and its derived quantities."""

from radar_repr_ros.config.radar_config import (
    MAP_FIELDS,
    SPEED_OF_LIGHT,
    ConfigError,
    RadarConfig,
)

__all__ = ["MAP_FIELDS", "SPEED_OF_LIGHT", "ConfigError", "RadarConfig"]
