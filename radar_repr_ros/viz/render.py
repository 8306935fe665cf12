"""Map images for a viewer: dB, a colour map, and where an estimate lands on the image.

Pure numpy (no rclpy, no foxglove).  The viewer shows a map the way the paper's figures do:

* **rows**: range, increasing *upward* (image row 0 is the farthest range bin, the bottom row
  is bin 0, at 0 m);
* **columns**: the RD map's fftshifted Doppler bins left to right (negative = approaching on
  the left, ``config.doppler_bins_mps``); the RA map's angle bins *mirrored*, so that the left
  of the image is the left of the drone (positive azimuth, REP 103) as seen from behind the
  radar.

Pixel coordinates follow Foxglove's ``ImageAnnotations``: ``(x, y)`` in pixels from the top-left
corner of the image, pixel ``(row i, column j)`` covering ``[j, j + 1) x [i, i + 1)``; a value
that falls on bin ``k`` lands on the bin's centre, ``k + 0.5``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: the map kinds: the RD map holds mean amplitudes (counts, 20 log10 to dB), the RA map Capon
#: powers (counts^2, 10 log10)
MAP_KINDS = ("rd", "ra")
DB_FACTOR = {"rd": 20.0, "ra": 10.0}
DEFAULT_DYNAMIC_RANGE_DB = 40.0
_TINY = 1e-12  # the floor under log10: an all-zero map renders black, not -inf


def to_db(values: np.ndarray, kind: str) -> np.ndarray:
    """dB of a map (float32, same shape): ``20 log10`` of RD amplitudes, ``10 log10`` of RA
    powers."""
    if kind not in MAP_KINDS:
        raise ValueError(f"map kind must be one of {MAP_KINDS}, got {kind!r}")
    m = np.asarray(values, dtype=np.float32)
    return (DB_FACTOR[kind] * np.log10(np.maximum(m, _TINY))).astype(np.float32)


def oriented(values: np.ndarray, kind: str) -> np.ndarray:
    """The map ``(range bins, columns)`` turned into image order (module docstring): a view."""
    m = np.asarray(values)
    return m[::-1, ::-1] if kind == "ra" else m[::-1, :]


@lru_cache(maxsize=4)
def colormap_lut(name: str = "viridis") -> np.ndarray:
    """(256, 3) uint8 RGB table of a matplotlib colour map (loaded once; matplotlib's colormap
    registry, not pyplot)."""
    from matplotlib import colormaps

    rgba = colormaps[name](np.linspace(0.0, 1.0, 256))
    return np.ascontiguousarray(np.round(rgba[:, :3] * 255.0).astype(np.uint8))


def map_image(
    values: np.ndarray,
    kind: str,
    *,
    dynamic_range_db: float = DEFAULT_DYNAMIC_RANGE_DB,
    colormap: str = "viridis",
) -> tuple[np.ndarray, float]:
    """An RGB image (H, W, 3) uint8 of one map, in image order, and its top in dB.

    The colour scale runs from ``top - dynamic_range_db`` (darkest) to ``top`` (brightest),
    ``top`` being the frame's own maximum in dB: the peak is always the brightest colour, and
    values below the floor are clipped to it."""
    if not dynamic_range_db > 0:
        raise ValueError(f"dynamic_range_db must be > 0, got {dynamic_range_db}")
    db = oriented(to_db(values, kind), kind)
    finite = db[np.isfinite(db)]
    top = float(finite.max()) if finite.size else 0.0
    level = (db - (top - dynamic_range_db)) * (255.0 / dynamic_range_db)
    index = np.clip(np.nan_to_num(level, nan=0.0), 0.0, 255.0).astype(np.uint8)
    return colormap_lut(colormap)[index], top


def range_to_y(range_m: float, range_resolution_m: float, num_range_bins: int) -> float:
    """Image y (pixels from the top) of a range, m: bin ``r / dR`` counted up from the bottom."""
    return float(num_range_bins - 0.5 - range_m / range_resolution_m)


def rd_pixel(range_m: float, forward_velocity_mps: float, config) -> tuple[float, float]:
    """``(x, y)`` on the RD image of a wall at ``range_m`` seen while flying forward at
    ``forward_velocity_mps``: a static wall ahead approaches, radial velocity ``-v``
    (the inverse of :func:`radar_repr_ros.tasks.baselines.forward_velocity`)."""
    column = -forward_velocity_mps / config.velocity_resolution_mps + config.num_chirps // 2
    y = range_to_y(range_m, config.range_resolution_m, config.num_samples)
    return float(column + 0.5), y


def ra_pixel(range_m: float, azimuth_rad: float, config) -> tuple[float, float]:
    """``(x, y)`` on the RA image of a target at ``range_m`` and azimuth ``azimuth_rad``
    (positive left): angle bin ``a / (pi / N) + N / 2`` (``config.angle_bins_rad``), mirrored."""
    n = config.num_angle_bins
    column = azimuth_rad / (np.pi / n) + n // 2
    y = range_to_y(range_m, config.range_resolution_m, config.num_samples)
    return float(n - 1 - column + 0.5), y


def image_peak(values: np.ndarray, kind: str) -> tuple[int, int]:
    """``(row, column)`` on the image of the map's largest cell (where the brightest pixel is)."""
    img = oriented(np.asarray(values), kind)
    i, j = np.unravel_index(int(np.argmax(img)), img.shape)
    return int(i), int(j)
