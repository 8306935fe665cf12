"""Opt-in glibc malloc tuning for the DSP hot loop.

Each frame allocates a few MiB of temporaries (windowed cube, range FFT, covariance inputs).
glibc serves blocks above ``M_MMAP_THRESHOLD`` with fresh ``mmap`` pages and trims freed heap
above ``M_TRIM_THRESHOLD``, so every frame page-faults those MiB in again, which costs more
per Capon frame than the arithmetic (compare ``radar-repr bench dsp --no-malloc-tuning``).
:func:`tune_malloc` raises both thresholds (process-wide) so the blocks are reused.  It is
never called on import: the bench and a long-running DSP node opt in.  No-op (returns False)
where glibc's ``mallopt`` is missing.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["tune_malloc"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def tune_malloc(mmap_threshold: int = 64 << 20, trim_threshold: int = 256 << 20) -> bool:
    """Serve blocks up to ``mmap_threshold`` bytes from the heap and keep up to
    ``trim_threshold`` bytes of freed heap.  Returns True when glibc accepted both settings."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold)) == 1
    ok = (mallopt(_M_TRIM_THRESHOLD, int(trim_threshold)) == 1) and ok
    return bool(ok)
