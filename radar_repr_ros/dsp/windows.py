"""Window functions of the DSP, defined once for both engines.

Both windows (range: fast time; Doppler: slow time per TX) are periodic and normalised to unit
coherent gain (divided by their sum), so a complex tone of amplitude ``A`` ADC counts that
falls on a bin centre gives ``|X| = A`` after the range FFT and after the 2-D FFT: the RD map
is in ADC counts (amplitude).  The fused engine takes the float32 coefficients, the
reference the float64 ones.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["DEFAULT_WINDOW", "WINDOW_STENCILS", "window", "window_key"]

DEFAULT_WINDOW = "hann"

#: windows whose spectrum is the 3-tap circular stencil ``X[k] + w1 (X[k-1] + X[k+1])``
#: (times 1/N; periodic, unit sum): window key -> w1.  The fused engine applies the Doppler
#: window this way, in the frequency domain.
WINDOW_STENCILS = {
    "hann": -0.5,
    "hanning": -0.5,
    "rect": 0.0,
    "rectangular": 0.0,
    "none": 0.0,
    "boxcar": 0.0,
}


def window_key(name: str | None) -> str:
    """Canonical lower-case window name; ``None`` means no window (``"rect"``)."""
    return "rect" if name is None else str(name).lower()


@lru_cache(maxsize=64)
def _window_cached(name: str, n: int) -> np.ndarray:
    if name in ("rect", "rectangular", "none", "boxcar"):
        w = np.ones(n)
    elif name in ("hann", "hanning"):
        # the periodic Hann in numpy: scipy.signal is slow to import, for one formula (equal
        # to get_window("hann", n) in float32 after normalisation, tested)
        w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    else:
        from scipy.signal import get_window  # heavy: only for the other windows

        try:
            w = get_window(name, n, fftbins=True)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"unknown window {name!r}: {exc}") from None
    w = np.asarray(w, dtype=np.float64)
    return w / w.sum()


@lru_cache(maxsize=128)
def _window_as(name: str, n: int, dtype: str) -> np.ndarray:
    w = _window_cached(name, n).astype(dtype)
    w.setflags(write=False)
    return w


def window(name: str | None, n: int, dtype: type = np.float32) -> np.ndarray:
    """Periodic window of length ``n`` normalised to unit sum (unit coherent gain).

    ``name``: any ``scipy.signal.get_window`` name ("hann", "hamming", "blackman", ...) or
    ``None``/"rect" for no window.  ``dtype``: float32 (the fused engine's, default) or
    float64 (the reference's: normalised in float64, never rounded).  Cached, read-only.
    Raises ``ValueError`` for an unknown name.
    """
    return _window_as(window_key(name), int(n), np.dtype(dtype).name)


def noise_gain(n: int, window_name: str | None = DEFAULT_WINDOW) -> float:
    """Amplitude gain of the unit-sum window of length ``n`` on white noise,
    ``sqrt(sum w^2)`` (a tone keeps gain 1): thermal noise of standard deviation sigma leaves
    the FFT with sigma times this."""
    w = window(window_name, n, np.float64)
    return float(np.sqrt(np.sum(w**2)))
