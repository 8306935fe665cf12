"""Which target labels can the radar see?  A training-frame rule for the target heads.

MOCAP labels the corner reflector in every frame, but the radar does not always see it: the
reflector's response falls off as cos^4 of the angle off its axis, the antenna's as the beam
pattern, and at large azimuths a floor or wall echo outshines it.  A head fitted on such a frame
learns to answer from whatever else distinguishes that recording, which does not carry over to
new recordings.  So the target heads learn only from frames where the map shows the reflector
where MOCAP puts it:

    the classical row's RA peak (the highest cell of the RA map between ``min_range_m`` and
    ``max_range_m``, :func:`radar_repr_ros.tasks.baselines.peak_bins`) lies within
    ``range_tol`` range bins and ``angle_tol`` angle bins of the labelled cell
    ``(round(d / dR), A / 2 + round(theta * A / pi))``.

The rule reads the maps and the labels only, never a model, so every row's heads learn from the
same frames.  It is a training rule: every protocol still scores every frame with ground truth.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M, TARGET_MAX_RANGE_M, peak_bins

#: tasks whose heads learn from visible frames only
TARGET_TASKS: tuple[str, ...] = ("target_distance", "target_angle")
#: tolerances, chosen on pilot bags (docs/representation.md): with 1 range bin and 2 angle
#: bins only 38 % of the head-fitting frames pass, the peak sitting a bin or two off the label
RANGE_TOL_BINS = 2
ANGLE_TOL_BINS = 3


def cells_within(
    cells: np.ndarray, reference: np.ndarray, range_tol: int = 1, angle_tol: int = 2
) -> np.ndarray:
    """(N,) bool: each (range bin, angle bin) of ``cells`` (N, 2) lies within ``range_tol``
    range bins and ``angle_tol`` angle bins of the same row of ``reference`` (N, 2); False
    where either holds a NaN."""
    d = np.abs(np.asarray(cells, np.float64) - np.asarray(reference, np.float64))
    return (d[:, 0] <= range_tol) & (d[:, 1] <= angle_tol)


def labelled_cells(
    distance_m: np.ndarray, angle_rad: np.ndarray, config: RadarConfig
) -> np.ndarray:
    """(N, 2) float (range bin, angle bin) of labels (N,) in m and rad (positive left); NaN
    where a label is NaN.  Bin conventions of the classical row: range ``k * dR``, angle
    ``(a - A/2) * pi / A``."""
    a_bins = config.num_angle_bins
    r = np.round(np.asarray(distance_m, np.float64) / config.range_resolution_m)
    a = a_bins // 2 + np.round(np.asarray(angle_rad, np.float64) * a_bins / math.pi)
    return np.stack([r, a], axis=-1)


def target_visible(
    ra_maps: Any,
    distance_m: np.ndarray,
    angle_rad: np.ndarray,
    config: RadarConfig,
    *,
    range_tol: int = RANGE_TOL_BINS,
    angle_tol: int = ANGLE_TOL_BINS,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float = TARGET_MAX_RANGE_M,
) -> np.ndarray:
    """(N,) bool: the RA map (N, S, A) (raw or scaled: the peak does not move under a monotonic
    scaling) shows its gated peak within the tolerances of the labelled target cell.  False
    where a label is NaN or the gated map is constant."""
    maps = np.asarray(ra_maps)
    rpos, cpos, found = peak_bins(maps, config, "RA", min_range_m, max_range_m, subbin=False)
    cells = labelled_cells(distance_m, angle_rad, config)
    ok = np.isfinite(cells).all(axis=-1) & np.asarray(found, bool)
    return ok & cells_within(np.stack([rpos, cpos], axis=-1), cells, range_tol, angle_tol)
