"""This machine's measured limits for the DSP benchmark: FFT, GEMM and element-wise
throughput measured hot in the benchmark's own process, and each stage's textbook lower bound
at those rates (see :mod:`radar_repr_ros.bench.dsp_bench` for the bounds' arithmetic)."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

__all__ = ["fft_flops", "limit_kernels", "measure_limits", "lower_bounds"]


def fft_flops(n: int, batch: int) -> float:
    """Conventional complex FFT flop count ``5 n log2 n`` per transform."""
    return 5.0 * n * math.log2(n) * batch


def _aligned(shape: tuple[int, ...], align: int = 64) -> np.ndarray:
    """An uninitialised float32 array whose data start on an ``align``-byte boundary."""
    n = int(np.prod(shape))
    raw = np.empty(n + align // 4, dtype=np.float32)
    skip = (-raw.ctypes.data % align) // 4
    return raw[skip : skip + n].reshape(shape)


def limit_kernels(config: RadarConfig) -> dict[str, tuple[Callable[[], Any], float]]:
    """The kernels the limits are measured with: rate key -> (call, flops or element operations
    per call): FFT (MKL via torch, and scipy), GEMM (sgemm 256^3: torch, numpy) and a float32
    add over one map."""
    import scipy.fft as sfft

    c, v, s = config.cube_shape
    rng = np.random.default_rng(1)
    a_r = (rng.standard_normal((c * v, s)) + 1j * rng.standard_normal((c * v, s))).astype(
        np.complex64
    )
    a_d = (rng.standard_normal((s * v, c)) + 1j * rng.standard_normal((s * v, c))).astype(
        np.complex64
    )
    g = rng.standard_normal((256, 256)).astype(np.float32)
    # 64-byte aligned: numpy's 16-byte alignment halves the add's rate (split cache-line
    # loads; measured 4.1-4.7 against 8.2 Gop/s), and the bound is the machine's best
    m1, m2, m3 = (_aligned((s, c)) for _ in range(3))
    m1[:] = rng.standard_normal((s, c))
    m2[:] = rng.standard_normal((s, c))
    fns: dict[str, tuple[Callable[[], Any], float]] = {}
    try:
        import torch

        tr, td, tg = torch.from_numpy(a_r), torch.from_numpy(a_d), torch.from_numpy(g)
        fns["fft_range_torch"] = (lambda: torch.fft.fft(tr, dim=-1), fft_flops(s, c * v))
        fns["fft_doppler_torch"] = (lambda: torch.fft.fft(td, dim=-1), fft_flops(c, s * v))
        fns["gemm_torch"] = (lambda: torch.mm(tg, tg), 2.0 * 256**3)
    except ImportError:  # pragma: no cover - torch is a core dependency
        pass
    fns["fft_range_scipy"] = (lambda: sfft.fft(a_r, axis=-1, workers=1), fft_flops(s, c * v))
    fns["fft_doppler_scipy"] = (lambda: sfft.fft(a_d, axis=-1, workers=1), fft_flops(c, s * v))
    fns["gemm_numpy"] = (lambda: g @ g, 2.0 * 256**3)
    fns["elementwise"] = (lambda: np.add(m1, m2, out=m3), float(s * c))
    return fns


def measure_limits(
    config: RadarConfig, blocks: int, fns: dict[str, tuple[Callable[[], Any], float]] | None = None
) -> dict[str, Any]:
    """FFT, GEMM and element-wise throughput of :func:`limit_kernels` (15 calls back to back,
    median), best block of ``blocks`` blocks, in this process."""
    fns = fns or limit_kernels(config)
    rates: dict[str, list[float]] = {k: [] for k in fns}
    for fn, _ in fns.values():
        fn()
    for _ in range(blocks):
        for key, (fn, work) in fns.items():
            ts = []
            for _ in range(15):
                t0 = time.thread_time()
                fn()
                ts.append(time.thread_time() - t0)
            rates[key].append(work / max(statistics.median(ts), 1e-9))
    best = {k: max(v) for k, v in rates.items()}

    def pick(prefix: str) -> tuple[float, str]:
        cands = {k: r for k, r in best.items() if k.startswith(prefix)}
        key = max(cands, key=cands.get)
        return cands[key], key.rsplit("_", 1)[-1]

    fft_r, fft_r_by = pick("fft_range")
    fft_d, fft_d_by = pick("fft_doppler")
    gemm, gemm_by = pick("gemm")
    return {
        "fft_range_gflops": fft_r / 1e9,
        "fft_range_by": fft_r_by,
        "fft_doppler_gflops": fft_d / 1e9,
        "fft_doppler_by": fft_d_by,
        "gemm_gflops": gemm / 1e9,
        "gemm_by": gemm_by,
        "elementwise_gops": best["elementwise"] / 1e9,
        "all_gflops_blocks": {k: [r / 1e9 for r in v] for k, v in rates.items()},
    }


def lower_bounds(config: RadarConfig, lim: dict[str, Any]) -> dict[str, float]:
    """Seconds per frame of each stage at the measured rates (module docstring)."""
    c, v, s = config.cube_shape
    a = config.num_angle_bins
    t_range = fft_flops(s, c * v) / (lim["fft_range_gflops"] * 1e9)
    t_dopp = fft_flops(c, s * v) / (lim["fft_doppler_gflops"] * 1e9)
    capon_flops = s * (2 * v * v * 2 * c + 2 * v**3 + 2 * v * v * a)
    t_capon = capon_flops / (lim["gemm_gflops"] * 1e9)
    t_cfar = 11.0 * s * c / (lim["elementwise_gops"] * 1e9)
    return {
        "rd": t_range + t_dopp,
        "capon": t_capon,
        "ra": t_range + t_capon,
        "rd_ra": t_range + t_dopp + t_capon,
        "cfar": t_cfar,
    }
