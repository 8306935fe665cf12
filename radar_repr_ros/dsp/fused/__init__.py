"""The compiled float32 engine (numba kernels + one 2-D FFT per frame) behind
:class:`radar_repr_ros.dsp.RadarDSP`.  Importing this package does not import numba: the
kernels load on the first :func:`numba_available` or engine use."""

from __future__ import annotations

import warnings
from typing import Any

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.windows import WINDOW_STENCILS, window_key

__all__ = ["numba_available", "fused_applies", "FLOAT32_MIN_LOADING"]

#: Smallest diagonal loading the float32 engine computes: the loaded covariance then has a
#: condition number <= V / delta + 1, well inside what its float32 Gram products resolve.
FLOAT32_MIN_LOADING = 1e-3

_numba_ok: bool | None = None


def numba_available() -> bool:
    """True when the compiled kernels import (numba installed and working)."""
    global _numba_ok
    if _numba_ok is None:
        try:
            from radar_repr_ros.dsp.fused import kernels_capon, kernels_cfar, kernels_maps

            del kernels_capon, kernels_cfar, kernels_maps
            _numba_ok = True
        except ImportError:  # numba not installed: the documented fallback, silently
            _numba_ok = False
        except Exception as exc:  # installed but broken (llvmlite, CPU): say why, then fall back
            warnings.warn(
                f"radar_repr_ros: the compiled DSP kernels do not load ({exc}); using the "
                f"float64 reference engine and the numpy CFAR",
                RuntimeWarning,
                stacklevel=2,
            )
            _numba_ok = False
    return _numba_ok


def fused_applies(
    config: RadarConfig, capon_options: dict[str, Any], doppler_window: str | None
) -> bool:
    """True when the fused engine computes these maps: forward-backward Capon on an even
    array, no Doppler compensation or clutter removal, loading >= ``FLOAT32_MIN_LOADING``,
    an even number of chirps >= 4, a Doppler window with a 3-tap spectrum (Hann or none;
    any range window) and numba importable."""
    return (
        bool(capon_options.get("forward_backward", True))
        and config.num_virtual % 2 == 0
        and not capon_options.get("doppler_compensation", False)
        and not capon_options.get("clutter_removal", False)
        and float(capon_options.get("diagonal_loading", 1e-2)) >= FLOAT32_MIN_LOADING
        and config.num_chirps % 2 == 0
        and config.num_chirps >= 4
        and window_key(doppler_window) in WINDOW_STENCILS
        and numba_available()
    )
