"""numba decorators shared by the compiled kernels of the fused engine.

``fastmath`` is limited to re-association, FMA contraction and ignoring the sign of zero (no
finite-math assumption: a NaN/Inf in the input stays NaN/Inf in the output and is reported by
the caller).

Caching: ``cache=True`` when numba finds a writable cache directory (next to the package, or
``NUMBA_CACHE_DIR`` / the user cache); otherwise the kernels compile in every process (a
warning says so) instead of failing to import.

numba specifics that matter for speed, for every kernel module: an index such as ``x[m - 2]``
makes numba emit a negative-index check that stops SIMD, so shifted slices are used instead;
LLVM vectorises the *inner* loop, so reductions that should stay in registers loop over the
contiguous axis innermost.
"""

from __future__ import annotations

import warnings

import numba as nb

__all__ = [
    "kernel",
    "inline_kernel",
    "STATUS_OK",
    "STATUS_EMPTY",
    "STATUS_NONFINITE",
    "STATUS_SINGULAR",
]

FASTMATH_FLAGS = {"reassoc", "contract", "nsz"}


def _probe() -> int:  # pragma: no cover - only decorated, never called
    return 0


def _cache_works() -> bool:
    """numba raises at decoration time when ``cache=True`` finds no writable cache location
    (a read-only install without ``NUMBA_CACHE_DIR``): probe it once."""
    try:
        nb.njit(cache=True)(_probe)
        return True
    except Exception as exc:  # RuntimeError: "cannot cache function ...: no locator available"
        warnings.warn(
            f"radar_repr_ros: numba cannot cache the DSP kernels here ({exc}); they compile "
            f"in every process: set NUMBA_CACHE_DIR to a writable folder",
            RuntimeWarning,
            stacklevel=2,
        )
        return False


#: a compiled kernel, called from Python
kernel = nb.njit(
    cache=_cache_works(),
    nogil=True,
    fastmath=FASTMATH_FLAGS,
    error_model="numpy",
    boundscheck=False,
)
#: helpers called per row or per bin: inlined at numba's IR level, so that the reference
#: counts of the array views they take are pruned with the caller's (as separate functions
#: every view costs an NRT_incref/NRT_decref call pair)
inline_kernel = nb.njit(
    cache=False,
    nogil=True,
    fastmath=FASTMATH_FLAGS,
    error_model="numpy",
    boundscheck=False,
    inline="always",
)

#: per-bin status of :func:`radar_repr_ros.dsp.fused.kernels_capon.capon_inverse`
STATUS_OK, STATUS_EMPTY, STATUS_NONFINITE, STATUS_SINGULAR = 0, 1, 2, 3
