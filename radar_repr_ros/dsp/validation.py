"""Input validation shared by every DSP entry point (one helper, one kind of error).

Every public DSP function accepts a single frame ``(C, V, S)`` or a batch ``(N, C, V, S)`` and
calls :func:`validate_cube` (or :func:`validate_map` for maps) first.  Problems raise
``ValueError`` with one clear sentence; nothing is silently reshaped or cast except
``complex128 -> complex64`` (the DSP core works in complex64/float32 throughout).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

T = TypeVar("T")

__all__ = [
    "validate_config",
    "validate_cube",
    "validate_map",
    "run_with_input_check",
    "check_finite",
    "ensure_finite_output",
]


def validate_config(config: Any) -> RadarConfig:
    """Return ``config`` if it is a :class:`RadarConfig`, else raise ``ValueError``."""
    if not isinstance(config, RadarConfig):
        raise ValueError(f"config must be a RadarConfig, got {type(config).__name__}")
    return config


def check_finite(array: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` if ``array`` holds NaN or Inf.

    Fast path: one SIMD sum over the float view (NaN/Inf propagate into the sum); only if the
    sum is not finite is the element-wise test run (the sum may overflow on huge finite input).
    """
    flat = (
        array.view(np.float32 if array.dtype in (np.complex64, np.float32) else np.float64)
        if array.dtype in (np.complex64, np.complex128, np.float32, np.float64)
        else array
    )
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(flat, axis=None)
    if np.isfinite(total):
        return
    bad = ~np.isfinite(array)
    count = int(np.count_nonzero(bad))
    if count:
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} contains {count} NaN/Inf value(s), the first at index {first}")


def validate_cube(
    cube: Any, config: Any, name: str = "cube", *, check_values: bool = True
) -> tuple[np.ndarray, bool]:
    """Validate an ADC cube against ``config``.

    Args:
        cube: complex array, ``(C, V, S)`` or ``(N, C, V, S)`` with ``(C, V, S) ==
            config.cube_shape`` = (chirps per TX, virtual antennas ``v = tx*num_rx + rx``,
            fast-time samples).
        config: the :class:`RadarConfig` the cube was recorded with.
        check_values: scan for NaN/Inf now (one pass over the cube).  The fast paths pass False and
            call :func:`check_finite` only when their (small) output is not finite: a NaN/Inf
            sample spreads through the FFTs into the output, so nothing is missed.

    Returns:
        ``(cube4, batched)``: a complex64 ``(N, C, V, S)`` array (a view when the input already
        is complex64, no copy) and whether the input had a batch axis.

    Raises:
        ValueError: not an ndarray, non-complex dtype, wrong number of axes, shape that does not
            match the config, empty batch, NaN/Inf, or ``config`` not a RadarConfig.
    """
    config = validate_config(config)
    if not isinstance(cube, np.ndarray):
        raise ValueError(f"{name} must be a numpy ndarray, got {type(cube).__name__}")
    if not np.iscomplexobj(cube):
        raise ValueError(f"{name} must be complex (complex64 I/Q), got dtype {cube.dtype}")
    if cube.ndim not in (3, 4):
        raise ValueError(
            f"{name} must have shape (C, V, S) or (N, C, V, S) = "
            f"{_shape_text(config.cube_shape)}, got {cube.ndim} axes {cube.shape}"
        )
    if tuple(cube.shape[-3:]) != config.cube_shape:
        raise ValueError(
            f"{name} shape {tuple(cube.shape)} does not match the radar config: expected (..., "
            f"{config.num_chirps}, {config.num_virtual}, {config.num_samples}) = (chirps per TX, "
            f"virtual antennas, samples)"
        )
    batched = cube.ndim == 4
    if batched and cube.shape[0] == 0:
        raise ValueError(f"{name} batch is empty (N = 0)")
    if cube.dtype != np.complex64:
        cube = cube.astype(np.complex64)
    if check_values:
        check_finite(cube, name)
    return (cube if batched else cube[None]), batched


def ensure_finite_output(output: np.ndarray, cube: np.ndarray, name: str = "cube") -> None:
    """Deferred NaN/Inf check (see ``validate_cube(check_values=False)``): if ``output`` is not
    finite, report the offending input sample; raise in any case."""
    if np.isfinite(np.add.reduce(output, axis=None)):
        return
    check_finite(cube, name)
    if not np.all(np.isfinite(output)):
        raise ValueError(f"{name} gives non-finite maps (values too large?)")


def validate_map(
    array: Any,
    expected_shape: tuple[int, int],
    name: str,
    allow_batch: bool = True,
    *,
    check_values: bool = True,
) -> tuple[np.ndarray, bool]:
    """Validate a real 2-D map (or a batch of maps) of shape ``expected_shape``.

    ``check_values=False`` skips the NaN/Inf scan (for a caller that checks the values in its
    own pass over the map and calls :func:`check_finite` when they are not finite).

    Returns ``(maps3, batched)`` with ``maps3`` float32 ``(N, rows, cols)``.
    """
    if not isinstance(array, np.ndarray):
        raise ValueError(f"{name} must be a numpy ndarray, got {type(array).__name__}")
    if np.iscomplexobj(array) or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise ValueError(f"{name} must be real-valued, got dtype {array.dtype}")
    ndims = (2, 3) if allow_batch else (2,)
    if array.ndim not in ndims or tuple(array.shape[-2:]) != tuple(expected_shape):
        want = f"{tuple(expected_shape)}" + (" or (N, ...)" if allow_batch else "")
        raise ValueError(f"{name} must have shape {want}, got {tuple(array.shape)}")
    batched = array.ndim == 3
    if batched and array.shape[0] == 0:
        raise ValueError(f"{name} batch is empty (N = 0)")
    array = np.asarray(array, dtype=np.float32)
    if check_values:
        check_finite(array, name)
    return (array if batched else array[None]), batched


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ")"


def run_with_input_check(cube: np.ndarray, compute: Callable[[], T]) -> T:
    """Run ``compute()`` with the deferred NaN/Inf check of the input ``cube``: a
    ``ValueError`` from a non-finite covariance is replaced by the precise message of the input
    check (which sample is NaN/Inf) when the input is at fault."""
    try:
        return compute()
    except ValueError:
        check_finite(cube, "cube")  # raises the precise message when the input holds NaN/Inf
        raise
