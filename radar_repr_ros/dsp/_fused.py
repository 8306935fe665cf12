"""Fused RD + Capon RA path of :class:`radar_repr_ros.dsp.RadarDSP`: one MKL 2-D FFT and one
compiled pass per frame (:mod:`radar_repr_ros.dsp._kernels`, numba).

Per frame ``(C, V, S)``:

1. the range window on the samples (one compiled pass into an owned ``(V, C, S)`` buffer,
   antennas outermost) and one 2-D FFT over samples and chirps of each antenna: MKL through
   torch (``backend="torch"``) or scipy.fft (``backend="numpy"``, no torch import, ~2.5x
   slower FFT); the spectrum is ``(V, C, S)``, range rows contiguous;
2. ``fused_rd_gram``, one pass over that spectrum, every inner loop along the range bins:

   * RD: the Doppler window applied *in the frequency domain* as a 3-tap circular stencil,
     exact for the periodic Hann ``(1 - cos(2 pi c / C)) / C`` (``X[d] - (X[d-1] + X[d+1]) /
     2``, times 1/C) and trivially for no window; |.|, the sum over antennas, the fftshift as
     an index shift;
   * Capon: the covariance from the range-windowed, *Doppler-un-windowed* spectrum, by
     Parseval ``sum_d Z_d Z_d^H = C sum_c y_c y_c^H`` (the covariance of the chirps, exactly in
     exact arithmetic), forward-backward averaged through the unitary transform as the real
     8 x 8 Gram (float32 products, float64 running sum);

3. ``capon_inverse``: loading, Cholesky and the packed inverse in float64, vectorised over the
   range bins; the quadratic form of all 128 angles through its 2V - 1 trigonometric terms
   (``_trig_factorisation``: the packed inverse mapped to 15 coefficients by
   ``trig_coefficients``, then one 15-term float64 GEMM; the one 36-term GEMM with the packed
   steering products where the array is no ULA), float64 because at a strong target's angle
   the terms cancel to ~1/SNR of their size (3e-6 at 55 dB); its reciprocal taken in float32
   (``reciprocal_f32``).

Which configurations: those of the float32 torch pipeline (FB on an even array, no Doppler
compensation or clutter removal, loading >= ``FLOAT32_MIN_LOADING``) with a Hann or no
Doppler window (any range window) and numba importable; otherwise :class:`RadarDSP` uses
:mod:`radar_repr_ros.dsp._pipeline` (torch backend) or the module functions.
Numbers: RD to float32 rounding of the float64 maps (<= 2e-7 of the peak, measured 1.1e-7);
Capon against the exact all-float64 Capon power (``test/test_dsp_processor.py``): <= 1.5e-5
on the test scenes, 9.6e-5 next to a 55 dB target, the same 9.6e-5 as the "float64" module
path (its range FFT is complex64) and the torch engine: what a complex64 FFT of that frame
allows.  A frame gives the same bytes alone or inside a batch.
"""
from __future__ import annotations

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

__all__ = ["FusedMapsPipeline", "fused_applies", "numba_available", "WINDOW_STENCILS"]

#: windows whose spectrum is the 3-tap circular stencil ``X[k] + w1 (X[k-1] + X[k+1])``
#: (times 1/N; the package's windows are periodic with unit sum): window key -> w1.
WINDOW_STENCILS = {"hann": -0.5, "hanning": -0.5, "rect": 0.0, "rectangular": 0.0,
                   "none": 0.0, "boxcar": 0.0}

_numba_ok: bool | None = None


def numba_available() -> bool:
    """True when the compiled kernels import (numba installed and working)."""
    global _numba_ok
    if _numba_ok is None:
        try:
            from radar_repr_ros.dsp import _kernels  # noqa: F401
            _numba_ok = True
        except ImportError:  # numba not installed: the documented fallback, silently
            _numba_ok = False
        except Exception as exc:  # installed but broken (llvmlite, CPU): say why, then fall back
            import warnings
            warnings.warn(f"radar_repr_ros: the compiled DSP kernels do not load ({exc}); "
                          f"using the torch engine and the numpy CFAR", RuntimeWarning,
                          stacklevel=2)
            _numba_ok = False
    return _numba_ok


def fused_applies(config: RadarConfig, options: dict, doppler_window: str | None) -> bool:
    """True when :class:`FusedMapsPipeline` computes these maps (see the module docstring; the
    range window is applied on the samples, so any one does)."""
    from radar_repr_ros.dsp._pipeline import fast_path_applies
    from radar_repr_ros.dsp.range_doppler import _window_key
    return (fast_path_applies(config, options) and config.num_chirps % 2 == 0
            and config.num_chirps >= 4 and _window_key(doppler_window) in WINDOW_STENCILS
            and numba_available())


def _trig_factorisation(w_packed: np.ndarray, config: RadarConfig
                        ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Factor the quadratic-form weights ``w_packed`` (P, A) as ``map @ basis``.

    On a uniform linear array, ``a(theta)^H R^-1 a(theta)`` depends on R^-1 only through its
    2V - 1 diagonal sums: it is the trigonometric polynomial ``r_0 + 2 sum_k (Re r_k cos k psi
    - Im r_k sin k psi)``, ``psi = 2 pi (d / lambda) sin theta``, k = 1 .. V - 1.  So ``w_packed
    = map @ basis`` with the basis ``(1, cos k psi, sin k psi)`` (2V - 1, A) and a sparse map
    (P, 2V - 1) of small integers (the 36 x 15 of the 8-element array has 68 entries of +-1,
    +-2): the 128-angle GEMM shrinks from P = 36 to 15 inner terms (2.3x faster), in float64
    as before.  The map is solved for by least squares over the angles (at least 2V - 1 of
    them), rounded to the integers, and used only when it reproduces ``w_packed`` to 1e-12
    (it does for a ULA; otherwise ``(None, None)``: the one GEMM).
    """
    v = config.num_virtual
    psi = 2 * np.pi * (config.element_spacing_m / config.wavelength_m) * np.sin(
        config.angle_bins_rad)
    k = np.arange(1, v)[:, None]
    basis = np.concatenate([np.ones((1, psi.size)), np.cos(k * psi), np.sin(k * psi)])
    if basis.shape[0] >= w_packed.shape[0] or basis.shape[0] > psi.size:
        return None, None  # no fewer terms (nothing to gain), or fewer angles than terms
    sol = np.linalg.lstsq(basis.T, w_packed.T, rcond=None)[0].T  # (P, 2V - 1)
    qf_map = np.round(sol)  # the exact map is integer: anything else is not this structure
    if np.abs(qf_map @ basis - w_packed).max() > 1e-12 * np.abs(w_packed).max():
        return None, None
    return np.ascontiguousarray(qf_map), np.ascontiguousarray(basis)


class FusedMapsPipeline:
    """RD (float32 ``(N, S, C)``) and Capon RA (float32 ``(N, S, A)``) of complex64 cubes
    ``(N, C, V, S)``, frame by frame, the frame-sized buffers owned and reused (torch's FFT
    output is one 2 MiB allocation per frame, which the tuned allocator recycles; the inverse
    allocates its small per-bin arrays).  Not thread-safe: one pipeline per thread (a
    :class:`RadarDSP` holds one)."""

    def __init__(self, config: RadarConfig, w_range: np.ndarray, doppler_window: str | None,
                 diagonal_loading: float, *, backend: str = "torch") -> None:
        from radar_repr_ros.dsp import _kernels
        from radar_repr_ros.dsp.capon import _qf_weights_real
        from radar_repr_ros.dsp.range_doppler import _window_key
        self.k = _kernels
        if backend == "torch":  # MKL's FFT: ~2.5x faster than pocketfft here
            from radar_repr_ros.dsp import _torch_backend as tb
            self.torch = tb._torch()
        else:  # scipy.fft (pocketfft), one thread: no torch import
            import scipy.fft
            self.torch = None
            self.sfft = scipy.fft
        self.config = config
        c, v, s = config.cube_shape
        self.shape = (c, v, s)
        self.loading = float(diagonal_loading)
        self.w_range = np.ascontiguousarray(w_range, dtype=np.float32)  # unit sum
        self.w_doppler = np.float32(WINDOW_STENCILS[_window_key(doppler_window)])
        # gs = 2**-round(log2 C), exact: the kernel multiplies the RD values and the Gram rows
        # by it before squaring, which takes the Doppler FFT's gain back out (float32 then
        # overflows at the torch engine's input range, not ~100x below it); undone here
        self.gs = np.float32(2.0 ** -round(np.log2(c)))
        # RD: the Doppler window's 1/C (its stencil is un-normalised), the mean over antennas
        self.rd_scale = 1.0 / (c * v) / float(self.gs)
        # Capon: R = G_time * 0.5 / C and G_freq = C * G_time (Parseval)
        self.gram_scale = 0.5 / (c * c) / float(self.gs) ** 2
        npair = v * (v + 1) // 2
        self.gram = np.empty((npair, s), dtype=np.float64)  # packed, one bin per column
        self.packed = np.empty((npair, s), dtype=np.float64)
        self.status = np.empty(s, dtype=np.int8)
        self.rd_row = np.empty((s, c), dtype=np.float32)
        self.u = np.empty((4, v, 2 * s), dtype=np.float32)
        self.acc = np.empty((npair, 2 * s), dtype=np.float64)
        self.rdt = np.empty((c, s), dtype=np.float32)
        iu, ju = np.triu_indices(v)
        self.pair_a = iu.astype(np.int64)
        self.pair_b = ju.astype(np.int64)
        if self.torch is not None:
            self.windowed_t = self.torch.empty((v, c, s), dtype=self.torch.complex64)
            self.windowed = self.windowed_t.numpy()
        else:
            self.windowed = np.empty((v, c, s), dtype=np.complex64)
        a = config.num_angle_bins
        self.num_angles = a
        self.denom = np.empty((s, a), dtype=np.float64)
        w = np.asarray(_qf_weights_real(config)).reshape(v, v, a)
        # q(theta) = sum_{i <= j} (2 - [i == j]) R^-1_ij b_i b_j: (P, A), used as packed^T @ w
        self.w_packed = np.ascontiguousarray(w[iu, ju] * np.where(iu != ju, 2.0, 1.0)[:, None])
        self.qf_map, self.qf_basis = _trig_factorisation(self.w_packed, config)
        if self.qf_map is not None:  # its nonzeros, for the kernel; coefficients (T, S)
            nz_p, nz_t = np.nonzero(self.qf_map)
            self.qf_nonzeros = (nz_p.astype(np.int64), nz_t.astype(np.int64),
                                np.ascontiguousarray(self.qf_map[nz_p, nz_t]))
            self.qf_coef = np.empty((self.qf_map.shape[1], s), dtype=np.float64)

    # -- one frame ---------------------------------------------------------------------------
    def _spectrum(self, xi: np.ndarray) -> np.ndarray:
        """Range-windowed 2-D spectrum of one cube (C, V, S) as the float32 view (V, C, 2 S) of
        the FFT output.  The window pass writes the antennas outermost, (V, C, S) (whole rows
        move, nothing is transposed), so the FFT is 8 contiguous 2-D transforms (MKL: 6 %
        faster than over axes 0 and 2 of (C, V, S)) and returns that layout."""
        self.k.window_samples(xi, self.w_range, self.windowed)
        if self.torch is None:  # pocketfft, one thread
            z = self.sfft.fft2(self.windowed, axes=(1, 2), workers=1, overwrite_x=True)
            return z.view(np.float32)
        z = self.torch.fft.fft2(self.windowed_t, dim=(1, 2))
        if not z.is_contiguous():  # pragma: no cover - other MKL/torch layouts
            z = z.contiguous()
        return z.numpy().view(np.float32)

    def _maps_frame(self, xi: np.ndarray, rd_out: np.ndarray, do_rd: bool, do_gram: bool
                    ) -> None:
        c = self.shape[0]
        self.k.fused_rd_gram(self._spectrum(xi), self.w_doppler, self.gs, c // 2, self.rd_scale,
                             rd_out, self.gram, do_rd, do_gram, self.u, self.acc, self.rdt,
                             self.pair_a, self.pair_b)

    def _power(self, gram: np.ndarray, scale: float, out: np.ndarray) -> None:
        """Capon power into ``out`` (B, A) float32 from packed raw Grams ``gram`` (P, B)
        (overwritten)."""
        k = self.k
        b = gram.shape[1]
        packed, status, denom = self.packed[:, :b], self.status[:b], self.denom[:b]
        flagged = k.capon_inverse(gram, self.shape[1], scale, self.loading, packed,
                                  status) != k.STATUS_OK
        if flagged:  # same errors as capon._capon_power
            if np.any(status == k.STATUS_NONFINITE):  # the caller reports NaN/Inf input first
                raise ValueError("cube gives a non-finite covariance (values too large, or "
                                 "NaN/Inf)")
            if np.any(status == k.STATUS_SINGULAR):
                raise ValueError("covariance is singular (noise-free data?): use "
                                 "diagonal_loading > 0")
        if self.qf_map is not None:  # (P, B) -> (2V - 1, B) sparse, then (B, 2V - 1) @ basis
            coef = self.qf_coef[:, :b]
            k.trig_coefficients(packed, *self.qf_nonzeros, coef)
            np.matmul(coef.T, self.qf_basis, out=denom)
        else:  # (B, P) @ (P, A): one dgemm
            np.matmul(packed.T, self.w_packed, out=denom)
        k.reciprocal_f32(denom, out)  # 1 / float32(q): <= 1.2e-7 relative, float32 SIMD
        if flagged:  # all-zero range bins (identity written): P = 0, as the reference
            out[status == k.STATUS_EMPTY] = 0.0

    def compute(self, x: np.ndarray, rd_out: np.ndarray | None, capon: bool) -> np.ndarray | None:
        """``x`` complex64 ``(N, C, V, S)`` (validated).  Writes the RD maps into ``rd_out``
        ``(N, S, C)`` float32 (skipped when None) and returns the Capon power ``(N, S, A)``
        float32 when ``capon``."""
        n = x.shape[0]
        c, v, s = self.shape
        ra = np.empty((n, s, self.num_angles), dtype=np.float32) if capon else None
        do_rd = rd_out is not None
        with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf: reported by the caller
            for i in range(n):
                self._maps_frame(x[i], rd_out[i] if do_rd else self.rd_row, do_rd, capon)
                if capon:
                    self._power(self.gram, self.gram_scale, ra[i])
        return ra

    def run(self, x: np.ndarray, rd_out: np.ndarray | None) -> np.ndarray:
        return self.compute(x, rd_out, capon=True)

    def capon_from_range_fft(self, y: np.ndarray) -> np.ndarray:
        """Capon power from a range FFT ``(..., K, V, C)`` complex64 (the public layout of
        ``range_fft``) -> float32 ``(..., K, A)``, in blocks of S bins."""
        c, v, s = self.shape
        lead = y.shape[:-2]
        yb = np.ascontiguousarray(y.reshape(-1, v, c), dtype=np.complex64)
        b = yb.shape[0]
        out = np.empty((b, self.num_angles), dtype=np.float32)
        with np.errstate(invalid="ignore", over="ignore"):
            for j in range(0, b, s):
                blk = yb[j:j + s]
                g = self.gram[:, :blk.shape[0]]
                self.k.gram_from_kvc(blk, g)
                self._power(g, 0.5 / c, out[j:j + s])
        return out.reshape(*lead, self.num_angles)
