"""Compute backend selection for the FFT-heavy DSP functions.

Every public function of :mod:`radar_repr_ros.dsp.range_doppler` and
:mod:`radar_repr_ros.dsp.capon` takes ``backend: str = "auto"``:

* ``"numpy"``: numpy + ``scipy.fft`` (``workers=1``), the reference implementation;
* ``"torch"``: the FFTs, the layout change and the batched covariance GEMM run in torch (CPU);
  inputs and outputs stay numpy arrays (zero-copy ``torch.from_numpy`` / ``.numpy()``) and the
  small per-bin algebra (loading, 8x8 inverses, Capon quadratic form) is the same numpy code as
  the numpy backend, so both agree to float32 rounding;
* ``"auto"`` (default): ``"torch"`` when torch can be imported, else ``"numpy"``.

torch is imported lazily, on the first call that resolves to it, so ``import radar_repr_ros.dsp``
stays light.  The torch backend never changes torch's thread settings: it runs with whatever the
caller set (``torch.set_num_threads``; the benchmark sets 1).
"""
from __future__ import annotations

import threading
from typing import Any

__all__ = ["BACKENDS", "resolve_backend", "torch_available"]

BACKENDS = ("auto", "numpy", "torch")

_lock = threading.Lock()
_torch: Any = None
_torch_checked = False


def _import_torch():
    global _torch, _torch_checked
    if not _torch_checked:
        with _lock:
            if not _torch_checked:
                try:
                    import torch  # noqa: PLC0415 - lazy on purpose
                except Exception:  # ImportError, or a broken install
                    torch = None
                _torch = torch
                _torch_checked = True
    return _torch


def torch_available() -> bool:
    """True when torch can be imported (imports it on the first call)."""
    return _import_torch() is not None


def resolve_backend(backend: Any) -> str:
    """``"auto"`` / ``"numpy"`` / ``"torch"`` -> ``"numpy"`` or ``"torch"``.

    Raises ``ValueError`` for any other value, or for ``"torch"`` when torch is not installed.
    """
    if not isinstance(backend, str) or backend.lower() not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    b = backend.lower()
    if b == "numpy":
        return b
    if torch_available():
        return "torch"
    if b == "torch":
        raise ValueError("backend='torch' requested but torch cannot be imported")
    return "numpy"
