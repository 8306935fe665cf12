"""The fused float32 engine of :class:`radar_repr_ros.dsp.RadarDSP`: one 2-D FFT and one
compiled pass per frame for the RD map and the Capon RA map.

Per frame ``(C, V, S)``:

1. the range window on the samples (one compiled pass into the owned ``(V, C, S)`` buffer,
   antennas outermost) and one 2-D FFT over samples and chirps of each antenna
   (:class:`radar_repr_ros.dsp.fused.fft.SpectrumFft`: MKL through torch, or scipy.fft); the
   spectrum is ``(V, C, S)``, range rows contiguous;
2. :func:`~radar_repr_ros.dsp.fused.kernels_maps.fused_rd_gram`, one pass over that
   spectrum, every inner loop along the range bins:

   * RD: the Doppler window applied *in the frequency domain* as a 3-tap circular stencil,
     exact for the periodic Hann ``(1 - cos(2 pi c / C)) / C`` (``X[d] - (X[d-1] + X[d+1]) /
     2``, times 1/C) and trivially for no window; |.|, the sum over antennas, the fftshift as
     an index shift;
   * Capon: the covariance from the range-windowed, *Doppler-un-windowed* spectrum, by
     Parseval ``sum_d Z_d Z_d^H = C sum_c y_c y_c^H`` (the covariance of the chirps, exactly in
     exact arithmetic), forward-backward averaged through the unitary transform as the real
     V x V Gram (float32 products, float64 running sum);

3. :func:`~radar_repr_ros.dsp.fused.kernels_capon.capon_inverse`: loading, Cholesky and the
   packed inverse in float64, vectorised over the range bins; the quadratic form of all
   angles through its 2V - 1 trigonometric terms (:func:`trig_factorisation`), float64
   because at a strong target's angle the terms cancel to ~1/SNR of their size; its
   reciprocal taken in float32.

The same math as :mod:`radar_repr_ros.dsp.reference` (which is the ground truth of the tests):
RD to float32 rounding, Capon within the tolerance ``test/test_dsp_engines.py`` holds it to.
A frame gives the same bytes alone or inside a batch.
"""

from __future__ import annotations

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.fused import kernels_capon, kernels_maps
from radar_repr_ros.dsp.fused.fft import SpectrumFft
from radar_repr_ros.dsp.fused.jit import STATUS_EMPTY, STATUS_NONFINITE, STATUS_OK, STATUS_SINGULAR
from radar_repr_ros.dsp.reference import fb_quadratic_form_weights
from radar_repr_ros.dsp.windows import WINDOW_STENCILS, window_key

__all__ = ["FusedEngine", "trig_factorisation"]


def trig_factorisation(
    w_packed: np.ndarray, config: RadarConfig
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Factor the quadratic-form weights ``w_packed`` (P, A) as ``map @ basis``.

    On a uniform linear array, ``a(theta)^H R^-1 a(theta)`` depends on R^-1 only through its
    2V - 1 diagonal sums: it is the trigonometric polynomial ``r_0 + 2 sum_k (Re r_k cos k psi
    - Im r_k sin k psi)``, ``psi = 2 pi (d / lambda) sin theta``, k = 1 .. V - 1.  So ``w_packed
    = map @ basis`` with the basis ``(1, cos k psi, sin k psi)`` (2V - 1, A) and a sparse map
    (P, 2V - 1) of small integers (the 36 x 15 of the 8-element array has 68 entries of +-1,
    +-2): the angle GEMM shrinks from P = 36 to 15 inner terms, in float64 as before.  The map
    is solved for by least squares over the angles (at least 2V - 1 of them), rounded to the
    integers, and used only when it reproduces ``w_packed`` to 1e-12 (it does for a ULA;
    otherwise ``(None, None)``: the one GEMM).
    """
    v = config.num_virtual
    psi = (
        2
        * np.pi
        * (config.element_spacing_m / config.wavelength_m)
        * np.sin(config.angle_bins_rad)
    )
    k = np.arange(1, v)[:, None]
    basis = np.concatenate([np.ones((1, psi.size)), np.cos(k * psi), np.sin(k * psi)])
    if basis.shape[0] >= w_packed.shape[0] or basis.shape[0] > psi.size:
        return None, None  # no fewer terms (nothing to gain), or fewer angles than terms
    sol = np.linalg.lstsq(basis.T, w_packed.T, rcond=None)[0].T  # (P, 2V - 1)
    qf_map = np.round(sol)  # the exact map is integer: anything else is not this structure
    if np.abs(qf_map @ basis - w_packed).max() > 1e-12 * np.abs(w_packed).max():
        return None, None
    return np.ascontiguousarray(qf_map), np.ascontiguousarray(basis)


class FusedEngine:
    """RD (float32 ``(N, S, C)``) and Capon RA (float32 ``(N, S, A)``) of complex64 cubes
    ``(N, C, V, S)``, frame by frame, the frame-sized buffers owned and reused.  Not
    thread-safe: one engine per thread (a :class:`~radar_repr_ros.dsp.RadarDSP` holds one).

    Args:
        config: radar configuration (even C >= 4, even V: see ``fused_applies``).
        w_range: range window (S,), unit sum.
        doppler_window: name of a window with a 3-tap spectrum (``WINDOW_STENCILS``).
        diagonal_loading: ``delta`` of ``R + delta * tr(R) / V * I``.
        backend: FFT backend, ``"torch"`` or ``"numpy"`` (resolved).
    """

    def __init__(
        self,
        config: RadarConfig,
        w_range: np.ndarray,
        doppler_window: str | None,
        diagonal_loading: float,
        *,
        backend: str,
    ) -> None:
        self.config = config
        c, v, s = config.cube_shape
        self.shape = (c, v, s)
        self.loading = float(diagonal_loading)
        self.w_range = np.ascontiguousarray(w_range, dtype=np.float32)  # unit sum
        self.w_doppler = np.float32(WINDOW_STENCILS[window_key(doppler_window)])
        self.fft = SpectrumFft((v, c, s), backend)
        # gs = 2**-round(log2 C), exact: the kernel multiplies the RD values and the Gram rows
        # by it before squaring, which takes the Doppler FFT's gain back out (so float32 does
        # not overflow inside the reference's input range); undone here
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
        a = config.num_angle_bins
        self.num_angles = a
        self.denom = np.empty((s, a), dtype=np.float64)
        w = np.asarray(fb_quadratic_form_weights(config)).reshape(v, v, a)
        # q(theta) = sum_{i <= j} (2 - [i == j]) R^-1_ij b_i b_j: (P, A), used as packed^T @ w
        self.w_packed = np.ascontiguousarray(w[iu, ju] * np.where(iu != ju, 2.0, 1.0)[:, None])
        self.qf_map, self.qf_basis = trig_factorisation(self.w_packed, config)
        if self.qf_map is not None:  # its nonzeros, for the kernel; coefficients (T, S)
            nz_p, nz_t = np.nonzero(self.qf_map)
            self.qf_nonzeros = (
                nz_p.astype(np.int64),
                nz_t.astype(np.int64),
                np.ascontiguousarray(self.qf_map[nz_p, nz_t]),
            )
            self.qf_coef = np.empty((self.qf_map.shape[1], s), dtype=np.float64)

    # -- one frame ---------------------------------------------------------------------------
    def _spectrum(self, cube: np.ndarray) -> np.ndarray:
        """Range-windowed 2-D spectrum of one cube (C, V, S) as the float32 view (V, C, 2 S).
        The window pass writes the antennas outermost, (V, C, S) (whole rows move, nothing is
        transposed), so the FFT is V contiguous 2-D transforms and returns that layout."""
        kernels_maps.window_samples(cube, self.w_range, self.fft.windowed)
        return self.fft.transform()

    def _maps_frame(
        self, cube: np.ndarray, rd_out: np.ndarray, do_rd: bool, do_gram: bool
    ) -> None:
        kernels_maps.fused_rd_gram(
            self._spectrum(cube),
            self.w_doppler,
            self.gs,
            self.shape[0] // 2,
            self.rd_scale,
            rd_out,
            self.gram,
            do_rd,
            do_gram,
            self.u,
            self.acc,
            self.rdt,
            self.pair_a,
            self.pair_b,
        )

    def _power(self, gram: np.ndarray, scale: float, out: np.ndarray) -> None:
        """Capon power into ``out`` (B, A) float32 from packed raw Grams ``gram`` (P, B)
        (overwritten)."""
        b = gram.shape[1]
        packed, status, denom = self.packed[:, :b], self.status[:b], self.denom[:b]
        worst = kernels_capon.capon_inverse(
            gram, self.shape[1], scale, self.loading, packed, status
        )
        flagged = worst != STATUS_OK
        if flagged:  # the reference's errors (the caller reports NaN/Inf input first)
            if np.any(status == STATUS_NONFINITE):
                raise ValueError(
                    "cube gives a non-finite covariance (values too large, or NaN/Inf)"
                )
            if np.any(status == STATUS_SINGULAR):
                raise ValueError(
                    "covariance is singular (noise-free data?): use diagonal_loading > 0"
                )
        if self.qf_basis is not None:  # (P, B) -> (2V - 1, B) sparse, then (B, 2V - 1) @ basis
            coef = self.qf_coef[:, :b]
            kernels_capon.trig_coefficients(packed, *self.qf_nonzeros, coef)
            np.matmul(coef.T, self.qf_basis, out=denom)
        else:  # (B, P) @ (P, A): one dgemm
            np.matmul(packed.T, self.w_packed, out=denom)
        kernels_capon.reciprocal_f32(denom, out)  # 1 / float32(q): <= 1.2e-7 relative
        if flagged:  # all-zero range bins (identity written): P = 0, as the reference
            out[status == STATUS_EMPTY] = 0.0

    # -- batches -----------------------------------------------------------------------------
    def compute(
        self, cubes: np.ndarray, rd_out: np.ndarray | None, capon: bool
    ) -> np.ndarray | None:
        """``cubes`` complex64 ``(N, C, V, S)`` (validated).  Writes the RD maps into
        ``rd_out`` ``(N, S, C)`` float32 (skipped when None) and returns the Capon power
        ``(N, S, A)`` float32 when ``capon`` (else None)."""
        n = cubes.shape[0]
        s = self.shape[2]
        ra = np.empty((n, s, self.num_angles), dtype=np.float32) if capon else None
        with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf: reported by the caller
            for i in range(n):
                rd_i = self.rd_row if rd_out is None else rd_out[i]
                self._maps_frame(cubes[i], rd_i, rd_out is not None, capon)
                if ra is not None:
                    self._power(self.gram, self.gram_scale, ra[i])
        return ra

    def capon_from_range_fft(self, y: np.ndarray) -> np.ndarray:
        """Capon power from a range FFT ``(..., K, V, C)`` (the layout of
        :func:`radar_repr_ros.dsp.range_fft`), cast to complex64 -> float32 ``(..., K, A)``,
        in blocks of S bins."""
        c, v, s = self.shape
        lead = y.shape[:-2]
        yb = np.ascontiguousarray(y.reshape(-1, v, c), dtype=np.complex64)
        b = yb.shape[0]
        out = np.empty((b, self.num_angles), dtype=np.float32)
        with np.errstate(invalid="ignore", over="ignore"):
            for j in range(0, b, s):
                blk = yb[j : j + s]
                g = self.gram[:, : blk.shape[0]]
                kernels_capon.gram_from_kvc(blk, g)
                self._power(g, 0.5 / c, out[j : j + s])
        return out.reshape(*lead, self.num_angles)
