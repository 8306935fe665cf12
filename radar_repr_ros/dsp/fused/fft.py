"""FFT primitives of the fused engine: one 2-D FFT per antenna of a range-windowed frame.

The engine's math is written once (:mod:`radar_repr_ros.dsp.fused.engine`); a backend only
supplies the buffer the range window is written into and the 2-D FFT of that buffer:

* ``"torch"``: MKL through ``torch.fft.fft2`` (the default where torch imports: the faster
  FFT on x86, see ``radar-repr bench dsp``);
* ``"numpy"``: ``scipy.fft.fft2`` (pocketfft, one worker): no torch import.

torch is imported lazily, on the first :func:`resolve_fft_backend` that needs it, and its
thread settings are never changed here.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

__all__ = ["FFT_BACKENDS", "resolve_fft_backend", "load_torch", "SpectrumFft"]

FFT_BACKENDS = ("auto", "numpy", "torch")

_torch_lock = threading.Lock()
_torch_module: Any = None
_torch_checked = False


def load_torch() -> Any:
    """The torch module, or None when it cannot be imported (imported once, thread-safe)."""
    global _torch_module, _torch_checked
    if not _torch_checked:
        with _torch_lock:
            if not _torch_checked:
                try:
                    import torch  # lazy on purpose: a numpy-backend process never loads it

                    _torch_module = torch
                except Exception:  # ImportError, or a broken install
                    _torch_module = None
                _torch_checked = True
    return _torch_module


def resolve_fft_backend(backend: Any) -> str:
    """``"auto"`` / ``"numpy"`` / ``"torch"`` -> ``"numpy"`` or ``"torch"``.

    Raises ``ValueError`` for any other value, or for ``"torch"`` when torch does not import.
    """
    if not isinstance(backend, str) or backend.lower() not in FFT_BACKENDS:
        raise ValueError(f"backend must be one of {FFT_BACKENDS}, got {backend!r}")
    name = backend.lower()
    if name == "numpy":
        return name
    if load_torch() is not None:
        return "torch"
    if name == "torch":
        raise ValueError("backend='torch' requested but torch cannot be imported")
    return "numpy"


class SpectrumFft:
    """Owns the complex64 ``(V, C, S)`` buffer that the range window writes into
    (:attr:`windowed`) and computes its 2-D FFT over (chirps, samples) for every antenna,
    returned as the float32 view ``(V, C, 2 S)`` of a C-contiguous spectrum.

    Args:
        shape: ``(V, C, S)``.
        backend: ``"torch"`` or ``"numpy"`` (resolved, see :func:`resolve_fft_backend`).
    """

    def __init__(self, shape: tuple[int, int, int], backend: str) -> None:
        self.backend = backend
        if backend == "torch":
            self._torch = load_torch()
            self._windowed_t = self._torch.empty(shape, dtype=self._torch.complex64)
            self.windowed = self._windowed_t.numpy()  # shares memory with the tensor
        elif backend == "numpy":
            import scipy.fft

            self._scipy_fft = scipy.fft
            self.windowed = np.empty(shape, dtype=np.complex64)
        else:
            raise ValueError(f"FFT backend must be 'torch' or 'numpy', got {backend!r}")

    def transform(self) -> np.ndarray:
        """2-D FFT of :attr:`windowed` over axes (1, 2); float32 view ``(V, C, 2 S)``."""
        if self.backend == "numpy":
            z = self._scipy_fft.fft2(self.windowed, axes=(1, 2), workers=1, overwrite_x=True)
            return z.view(np.float32)
        zt = self._torch.fft.fft2(self._windowed_t, dim=(1, 2))
        if not zt.is_contiguous():  # pragma: no cover - other MKL/torch layouts
            zt = zt.contiguous()
        return zt.numpy().view(np.float32)
