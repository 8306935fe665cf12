"""Range FFT and range-Doppler (RD) map, pure numpy + scipy.fft.

Conventions (``radar_repr_ros.config.radar_config``): the ADC cube is complex64
``(C, V, S)`` = (chirps per TX, virtual antenna ``v = tx*num_rx + rx``, fast-time samples) or a
batch ``(N, C, V, S)``.  The beat signal is ``exp(+2j*pi*f*t)``, so range bin ``k`` (no shift) is
at ``k * config.range_resolution_m`` and a receding target has positive Doppler.

Windows and scaling (documented once, used everywhere):

* range (fast time): periodic Hann (``scipy.signal.get_window("hann", S)``) by default;
* Doppler (slow time, per TX: the C chirps of one TX are uniformly spaced by
  ``config.same_tx_period_s``): periodic Hann by default;
* both windows are normalised to unit coherent gain (divided by their sum), so a complex tone
  of amplitude ``A`` ADC counts that falls on a bin centre gives ``|X| = A`` after the range FFT
  and after the 2-D FFT.  The RD map is therefore in ADC counts (amplitude).
* fftshift over Doppler is folded into the slow-time window as a ``(-1)**c`` modulation
  (exact for even C), so bin ``C//2`` is 0 m/s, matching ``config.doppler_bins_mps``.

Backends (``backend=`` keyword, :mod:`radar_repr_ros.dsp.backend`): ``"numpy"`` runs the FFTs
with ``scipy.fft`` and ``workers=1`` (one thread: the nodes run several per core); ``"torch"``
runs them with torch's MKL FFT (with the caller's torch thread setting); ``"auto"`` (default)
picks torch when it is importable.  Both give the same maps to float32 rounding.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.backend import resolve_backend
from radar_repr_ros.dsp.validation import ensure_finite_output, validate_cube

__all__ = ["window", "range_fft", "range_doppler_map", "range_doppler_from_range_fft",
           "DEFAULT_WINDOW"]

DEFAULT_WINDOW = "hann"


@lru_cache(maxsize=64)
def _window_cached(name: str, n: int) -> np.ndarray:
    if name in ("rect", "rectangular", "none", "boxcar"):
        w = np.ones(n)
    elif name in ("hann", "hanning"):
        # the periodic Hann in numpy: scipy.signal costs ~0.8 s to import, for one formula
        # (equal to get_window("hann", n) in float32 after normalisation, tested)
        w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    else:
        from scipy.signal import get_window  # noqa: PLC0415 - heavy, only for other windows
        try:
            w = get_window(name, n, fftbins=True)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"unknown window {name!r}: {exc}") from None
    w = np.asarray(w, dtype=np.float64)
    w = (w / w.sum()).astype(np.float32)
    w.setflags(write=False)
    return w


def window(name: str | None, n: int) -> np.ndarray:
    """Periodic window of length ``n`` normalised to unit sum (unit coherent gain), float32.

    ``name``: any ``scipy.signal.get_window`` name ("hann", "hamming", "blackman", ...) or
    ``None``/"rect" for no window.  Cached, read-only.
    """
    return _window_cached("rect" if name is None else str(name).lower(), int(n))


@lru_cache(maxsize=64)
def _doppler_weights(name: str, num_chirps: int, num_virtual: int) -> np.ndarray:
    """Slow-time weights: window * (-1)**c (fftshift) / V (mean over antennas), float32 (C,)."""
    w = window(name, num_chirps).astype(np.float64)
    if num_chirps % 2 == 0:
        w = w * (1.0 - 2.0 * (np.arange(num_chirps) % 2))
    out = (w / num_virtual).astype(np.float32)
    out.setflags(write=False)
    return out


def _sfft():
    """``scipy.fft``, imported on first use (0.2 s; the torch backend never needs it)."""
    import scipy.fft  # noqa: PLC0415
    return scipy.fft


def _window_key(name: str | None) -> str:
    return "rect" if name is None else str(name).lower()


def range_fft(cube: np.ndarray, config: RadarConfig, *, window_name: str | None = DEFAULT_WINDOW,
              backend: str = "auto") -> np.ndarray:
    """Windowed range FFT over fast time, in the range-major layout used by Doppler and Capon.

    Args:
        cube: complex ADC cube ``(C, V, S)`` or ``(N, C, V, S)`` (see module docstring).
        config: the radar configuration (shape check, axes).
        window_name: fast-time window (default periodic Hann, unit coherent gain).
        backend: "auto" (torch if importable), "numpy" or "torch".

    Returns:
        complex64 ``(S, V, C)`` or ``(N, S, V, C)``: (range bin ``k`` at
        ``k * config.range_resolution_m`` m, virtual antenna, chirp of the TX of that antenna).
        Range is the leading axis because every consumer processes range bins independently
        (Doppler FFT along the contiguous chirp axis, Capon covariance per range bin).
    """
    be = resolve_backend(backend)
    x, batched = validate_cube(cube, config)
    if be == "torch":
        from radar_repr_ros.dsp import _torch_backend as tb
        y = tb.cvs_to_svc(_range_fft_torch(x, window_name, config))
    else:
        y = _range_fft_unchecked(x, window(window_name, config.num_samples))
    return y if batched else y[0]


def _range_fft_torch(x: np.ndarray, window_name: str | None, config: RadarConfig):
    """torch complex64 (N, C, V, S): windowed range FFT in place along fast time (torch
    backend's internal layout, see ``_torch_backend``)."""
    from radar_repr_ros.dsp import _torch_backend as tb
    key = _window_key(window_name)
    return tb.range_fft_cvs(x, window(window_name, config.num_samples),
                            ("range_window", key, config.num_samples))


def _doppler_weights_for(doppler_window: str | None, config: RadarConfig
                         ) -> tuple[np.ndarray, tuple]:
    key = _window_key(doppler_window)
    return (_doppler_weights(key, config.num_chirps, config.num_virtual),
            ("doppler_weights", key, config.num_chirps, config.num_virtual))


def _range_fft_unchecked(x: np.ndarray, w_range: np.ndarray) -> np.ndarray:
    """(N, C, V, S) complex64 -> (N, S, V, C) complex64, windowed range FFT."""
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf input: reported by the caller
        xw = x * w_range  # new array, complex64
    # The FFT reads the transposed view and writes a C-contiguous (N, S, V, C) array: the
    # layout change is free, no separate transpose copy.
    y = _sfft().fft(xw.transpose(0, 3, 2, 1), axis=1, workers=1)
    if not y.flags.c_contiguous:  # pragma: no cover - scipy always returns C order here
        y = np.ascontiguousarray(y)
    return y


def range_doppler_from_range_fft(y: np.ndarray, config: RadarConfig, *,
                                 doppler_window: str | None = DEFAULT_WINDOW,
                                 backend: str = "auto") -> np.ndarray:
    """RD map from a range FFT ``(..., S, V, C)`` (as returned by :func:`range_fft`), float32
    ``(..., S, C)``; no validation (internal fast path shared with the detection chain)."""
    be = resolve_backend(backend)
    w, key = _doppler_weights_for(doppler_window, config)
    if be == "torch":
        from radar_repr_ros.dsp import _torch_backend as tb
        return tb.rd_from_svc(y, w, key)
    with np.errstate(invalid="ignore", over="ignore"):
        z = y * w
    z = _sfft().fft(z, axis=-1, workers=1, overwrite_x=True)
    return np.abs(z).sum(axis=-2)


def range_doppler_map(cube: np.ndarray, config: RadarConfig, *,
                      range_window: str | None = DEFAULT_WINDOW,
                      doppler_window: str | None = DEFAULT_WINDOW,
                      backend: str = "auto") -> np.ndarray:
    """Range-Doppler map: 2-D FFT (fast time, then slow time per TX), fftshift over Doppler, mean
    amplitude over the V virtual antennas.

    Args:
        cube: complex ADC cube ``(C, V, S)`` or ``(N, C, V, S)``.
        config: the radar configuration.
        range_window, doppler_window: window names (default periodic Hann, unit coherent gain).
        backend: "auto" (torch if importable), "numpy" or "torch".

    Returns:
        float32 ``(S, C)`` = (256 range bins, 128 Doppler bins), or ``(N, S, C)``.  Row ``k`` is
        at ``config.range_bins_m[k]`` m, column ``d`` at ``config.doppler_bins_mps[d]`` m/s
        (fftshifted, column C//2 = 0 m/s, positive = receding).  Values: mean over antennas of
        ``|X|`` in ADC counts (a tone of amplitude A on a bin centre gives A).
    """
    be = resolve_backend(backend)
    x, batched = validate_cube(cube, config, check_values=False)
    wd, key = _doppler_weights_for(doppler_window, config)
    if be == "torch":
        from radar_repr_ros.dsp import _torch_backend as tb
        out = tb.rd_from_cvs(_range_fft_torch(x, range_window, config), wd, key)
    else:
        out = _rd_blocked(x, window(range_window, config.num_samples), wd)
    ensure_finite_output(out, x if batched else x[0])
    return out if batched else out[0]


def _rd_blocked(x: np.ndarray, w_range: np.ndarray, w_doppler: np.ndarray) -> np.ndarray:
    """RD map computed one (frame, antenna) block at a time, (C, S) = 256 KiB: the window
    multiply, the 2-D FFT, |.| and the antenna accumulation stay in the L2 cache."""
    n, c, v, s = x.shape
    w2 = np.multiply.outer(w_doppler, w_range)  # (C, S) float32, includes 1/V and fftshift
    out = np.empty((n, s, c), dtype=np.float32)
    blk = np.empty((c, s), dtype=np.complex64)
    acc = np.empty((c, s), dtype=np.float32)
    mag = np.empty((c, s), dtype=np.float32)
    fft2 = _sfft().fft2
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf input: the caller reports it
        for i in range(n):
            for a in range(v):
                np.multiply(x[i, :, a, :], w2, out=blk)
                spec = fft2(blk, workers=1, overwrite_x=True)
                if a == 0:
                    np.abs(spec, out=acc)
                else:
                    np.abs(spec, out=mag)
                    acc += mag
            out[i] = acc.T
    return out
