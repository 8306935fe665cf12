"""torch kernels of the ``backend="torch"`` path (internal; see :mod:`radar_repr_ros.dsp.backend`).

Only the parts where torch pays on this class of CPU run here: the FFTs (MKL, ~4x faster than
pocketfft single-threaded), the range-major layout change (ATen's blocked 2-D transpose) and the
batched covariance GEMM (one ``bmm`` instead of one BLAS call per range bin).  Inputs and outputs
are numpy arrays or torch tensors that share memory with them; nothing here changes torch's
thread settings.

Layouts: the range FFT is kept as torch computes it, ``(N, C, V, S)`` (fast time transformed in
place, S innermost).  The RD map runs the Doppler FFT straight on it (MKL reads the strided chirp
axis); Capon transposes it once to ``(N, S, C, V)``, the layout in which the per-bin snapshot
matrix ``(C, 2V)`` (real view, ``(v, re/im)`` interleaved) is a plain row-major matrix, and forms
the real 16x16 Gram matrix ``M = F^T F`` in float64 for all bins in one ``bmm``.  Every
covariance the Capon code needs (complex R, forward-backward R, the unitary-transformed real
R_fb) is a fixed linear function of ``M`` (see ``capon._gram16_map``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from radar_repr_ros.dsp.backend import _import_torch

__all__ = ["range_fft_cvs", "cvs_to_svc", "rd_from_cvs", "rd_from_svc", "gram16_from_cvs",
           "gram16_from_kvc"]


def _torch():
    torch = _import_torch()
    if torch is None:  # pragma: no cover - resolve_backend() checked already
        raise ValueError("backend='torch' requested but torch cannot be imported")
    return torch


_CONSTANTS: dict[tuple, object] = {}


def as_tensor_const(arr: np.ndarray, key: tuple):
    """torch copy of a small per-configuration numpy constant (window, weights), cached under
    ``key`` (which must determine ``arr``: e.g. ``("range_window", name, n)``)."""
    t = _CONSTANTS.get(key)
    if t is None:
        if len(_CONSTANTS) > 256:  # bounded: a handful of configurations in practice
            _CONSTANTS.clear()
        t = _torch().from_numpy(np.array(arr))  # own writable copy
        _CONSTANTS[key] = t
    return t


def _from_numpy(a: np.ndarray):
    """Zero-copy tensor view of ``a`` when torch accepts it (writable, non-negative strides),
    else a tensor of a copy (torch cannot wrap read-only or negatively strided arrays)."""
    torch = _torch()
    if not a.flags.writeable or any(s < 0 for s in a.strides):
        a = np.array(a)
    return torch.from_numpy(a)


def range_fft_cvs(x: np.ndarray, w_range: np.ndarray, key: tuple):
    """Windowed range FFT of ``x`` (N, C, V, S) complex64 -> torch complex64 (N, C, V, S)."""
    torch = _torch()
    if x.flags.writeable and all(s >= 0 for s in x.strides):
        xw = torch.from_numpy(x) * as_tensor_const(w_range, key)
    else:  # read-only input (e.g. a bag buffer): window it in numpy, which makes a new array
        with np.errstate(invalid="ignore", over="ignore"):
            xw = torch.from_numpy(x * w_range)
    return torch.fft.fft(xw, dim=-1)


def cvs_to_svc(y) -> np.ndarray:
    """torch (N, C, V, S) -> numpy complex64 (N, S, V, C), C-contiguous (the public layout)."""
    torch = _torch()
    n, c, v, s = y.shape
    out = np.empty((n, s, v, c), dtype=np.complex64)
    torch.from_numpy(out).copy_(y.permute(0, 3, 2, 1))
    return out


def rd_from_cvs(y, w_doppler: np.ndarray, key: tuple) -> np.ndarray:
    """RD map float32 (N, S, C) from the range FFT torch (N, C, V, S): Doppler FFT along the
    chirp axis with the slow-time weights (window, fftshift, 1/V), sum of |.| over antennas."""
    torch = _torch()
    w = as_tensor_const(w_doppler, key)
    z = torch.fft.fft(y * w[:, None, None], dim=1)
    # |.| in numpy: torch's complex abs is not vectorised on CPU (~10x slower here).
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.abs(z.numpy())  # keeps torch's (N, V, S, C) memory order
        rd = a.sum(axis=2)  # (N, C, S) logical
    return np.ascontiguousarray(rd.transpose(0, 2, 1))


def rd_from_svc(y: np.ndarray, w_doppler: np.ndarray, key: tuple) -> np.ndarray:
    """RD map float32 (..., S, C) from a range FFT numpy (..., S, V, C)."""
    torch = _torch()
    w = as_tensor_const(w_doppler, key)
    z = torch.fft.fft(_from_numpy(y) * w, dim=-1)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.abs(z.numpy()).sum(axis=-2)


Precondition = Callable[[np.ndarray], np.ndarray]


def _gram16(y128) -> np.ndarray:
    """torch complex128 (B, C, V) -> numpy float64 (B, (2V)^2): ``M = F^T F`` per bin, F the
    real view (C, 2V) of the bin's snapshots."""
    torch = _torch()
    b, c, v = y128.shape
    f = torch.view_as_real(y128).reshape(b, c, 2 * v)
    m = torch.bmm(f.mT, f)
    return m.numpy().reshape(b, 4 * v * v)


def _precondition_then_cast(ykcv: np.ndarray, precondition: Precondition):
    torch = _torch()
    y = np.asarray(precondition(ykcv))
    out = np.empty(y.shape, dtype=np.complex128)
    np.copyto(out, y)
    return torch.from_numpy(out)


def gram16_from_cvs(y, precondition: Precondition | None = None) -> np.ndarray:
    """16x16 Gram matrices of every range bin of the range FFT torch (N, C, V, S):
    numpy float64 (N*S, (2V)^2), rows in (frame, range bin) order."""
    torch = _torch()
    n, c, v, s = y.shape
    dtype = y.dtype if precondition is not None else torch.complex128
    yt = torch.empty((n, s, c * v), dtype=dtype)
    for i in range(n):  # 2-D (C*V, S) -> (S, C*V) transposes (with the float64 cast)
        yt[i].copy_(y[i].reshape(c * v, s).T)
    yt = yt.view(n * s, c, v)
    if precondition is not None:
        yt = _precondition_then_cast(yt.numpy(), precondition)
    return _gram16(yt)


def gram16_from_kvc(y: np.ndarray, precondition: Precondition | None = None) -> np.ndarray:
    """16x16 Gram matrices from a numpy range FFT (..., K, V, C): float64 (prod(...)*K, (2V)^2)."""
    torch = _torch()
    nv, nc = y.shape[-2], y.shape[-1]
    yb = y.reshape(-1, nv, nc).transpose(0, 2, 1)  # (B, C, V) view
    if precondition is not None:
        return _gram16(_precondition_then_cast(np.ascontiguousarray(yb), precondition))
    out = np.empty(yb.shape, dtype=np.complex128)
    np.copyto(out, yb)  # one transposing, widening copy (numpy's is the faster one here)
    return _gram16(torch.from_numpy(out))
