"""Capon / MVDR range-azimuth (RA) map, batched numpy.

For every range bin ``k`` the 8-element virtual-array covariance is estimated from the chirps:
snapshot ``m`` is the virtual vector ``[TX0 chirp m (4 RX), TX1 chirp m (4 RX)]``, so the
``C = 128`` chirps of each TX give 128 snapshots of the 8-element vector (the two TX slots of a
snapshot are ``config.chirp_period_s`` apart, see ``doppler_compensation``).

    R_k = (1/C) sum_m y_k[m] y_k[m]^H                       (V x V)
    R_k <- (R_k + J conj(R_k) J) / 2                        forward-backward averaging
    R_k <- R_k + delta * (tr(R_k) / V) * I                  diagonal loading (robust Capon)
    P_k(theta) = 1 / (a(theta)^H R_k^-1 a(theta)),  a_v(theta) = exp(-1j*pi*v*sin(theta))

with ``theta`` on ``config.angle_bins_rad`` (128 bins, ``(j - 64) * pi / 128``, positive =
left) and the element phase of the config conventions (spacing lambda/2).

Implementation (all range bins and frames at once, no Python loop over bins): the range FFT
is produced directly in the ``(S, V, C)`` layout (no transpose copy).  With FB averaging (the
default, even V) the unitary centro-symmetric transform ``Q`` turns ``R_fb`` into the real
matrix ``Re(Q^H R Q)``, i.e. one batched float64 Gram matmul of the transformed snapshots
(FB averaging for free, float64 accuracy at high dynamic range, real arithmetic after it);
without FB a complex128 covariance comes from one real GEMM on the float64 view.  Loading is
element-wise, the 8x8 inverses are a Gauss-Jordan sweep vectorised over all range bins (8
steps of element-wise ops instead of 256 LAPACK calls), and ``a^H R^-1 a`` for all 128 angles
is one real GEMM of the flattened inverses with the cached steering outer products.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.range_doppler import (DEFAULT_WINDOW, _range_fft_unchecked,
                                              range_doppler_from_range_fft, window)
from radar_repr_ros.dsp.validation import check_finite, ensure_finite_output, validate_cube

__all__ = ["steering_matrix", "range_azimuth_map", "capon_from_range_fft",
           "range_doppler_azimuth_maps", "estimate_tx_doppler_phase", "DEFAULT_LOADING"]

#: Default diagonal loading, relative to tr(R)/V: caps the RA dynamic range near V/delta
#: (~29 dB) below a dominant source and keeps R well conditioned on noise-free simulations.
DEFAULT_LOADING = 1e-2


@lru_cache(maxsize=16)
def _steering_cached(num_virtual: int, spacing_wavelengths: float, num_angles: int,
                     dtype: str) -> np.ndarray:
    n = num_angles
    theta = (np.arange(n) - n // 2) * (np.pi / n)  # == RadarConfig.angle_bins_rad
    v = np.arange(num_virtual)
    a = np.exp(-2j * np.pi * spacing_wavelengths * np.sin(theta)[:, None] * v[None, :])
    a = a.astype(dtype)
    a.setflags(write=False)
    return a


def steering_matrix(config: RadarConfig, dtype=np.complex64) -> np.ndarray:
    """Steering matrix ``A[j, v] = exp(-2j*pi*(d/lambda)*v*sin(theta_j))``, shape
    ``(num_angle_bins, num_virtual)``, ``theta_j = config.angle_bins_rad[j]``, d = lambda/2.
    Cached per configuration, read-only."""
    spacing = config.element_spacing_m / config.wavelength_m
    return _steering_cached(config.num_virtual, float(spacing), config.num_angle_bins,
                            np.dtype(dtype).name)


def estimate_tx_doppler_phase(y: np.ndarray) -> np.ndarray:
    """Dominant slow-time phase step per range bin, rad, from the lag-1 autocorrelation.

    Args:
        y: range FFT ``(..., K, V, C)``.

    Returns:
        float64 ``(..., K)``: ``phi_k = angle(sum_{v,m} y[m+1] conj(y[m]))``, the phase advance of
        the strongest Doppler component over one same-TX period (``2*pi*f_D*T_same``, in
        (-pi, pi]).  Receding targets give positive ``phi``.
    """
    r1 = np.einsum("...vc,...vc->...", y[..., 1:], y[..., :-1].conj())
    return np.angle(r1)


def capon_from_range_fft(y: np.ndarray, config: RadarConfig, *, forward_backward: bool = True,
                         diagonal_loading: float = DEFAULT_LOADING,
                         doppler_compensation: bool = False,
                         clutter_removal: bool = False) -> np.ndarray:
    """Capon spectrum from a range FFT ``(..., K, V, C)`` (any K, e.g. a subset of bins).

    No input validation (internal fast path); see :func:`range_azimuth_map` for the options.
    Returns float32 ``(..., K, num_angle_bins)``: ``P = 1 / (a^H R^-1 a)`` in (ADC counts)^2.
    """
    if not np.isfinite(diagonal_loading) or diagonal_loading < 0:
        raise ValueError(f"diagonal_loading must be a finite number >= 0, got {diagonal_loading!r}")
    nv, nc = y.shape[-2], y.shape[-1]
    if clutter_removal:  # static clutter: subtract the slow-time mean of every (bin, antenna)
        y = y - y.mean(axis=-1, keepdims=True)
    if doppler_compensation and config.num_tx > 1:
        # TX t fires t * chirp_period after TX0 within a snapshot: its elements carry an extra
        # phase t * phi / num_tx of the dominant Doppler; remove it from the snapshots.
        phi = estimate_tx_doppler_phase(y)
        tx_of_v = np.arange(nv) // config.num_rx
        d = np.exp(-1j * phi[..., None] * (tx_of_v / config.num_tx)).astype(np.complex64)
        y = y * d[..., None]
    if forward_backward and nv % 2 == 0:
        cov = _fb_real_covariance(y)  # (..., K, V, V) float64, unitary-transformed R_fb
        weights = _qf_weights_real(config)
    else:
        cov = _complex_covariance(y)  # (..., K, V, V) complex128
        if forward_backward:
            cov = 0.5 * (cov + cov[..., ::-1, ::-1].conj())
        weights = _qf_weights_complex(config)
    trace = np.einsum("...ii->...", cov).real
    if not np.all(np.isfinite(trace)):
        raise ValueError("cube contains NaN/Inf values (non-finite covariance)")
    if diagonal_loading > 0:
        idx = np.arange(nv)
        cov[..., idx, idx] += (diagonal_loading * trace / nv)[..., None]
    # Empty range bins (all-zero data) have R = 0: invert the identity, report P = 0 there.
    empty = ~(trace > 0)
    if np.any(empty):
        cov[empty] = np.eye(nv)
    rinv = _inverse_batch_last(cov)  # (V, V, ...K)
    feats = np.ascontiguousarray(rinv.reshape(nv * nv, -1).T)  # (K, V^2)
    if np.iscomplexobj(feats):
        feats = feats.view(np.float64)  # (re, im) interleaved
    denom = (feats @ weights).reshape(*cov.shape[:-2], config.num_angle_bins)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.reciprocal(denom).astype(np.float32)
    bad = ~(denom > 0)  # rank-deficient R with loading 0 (noise-free data): not invertible
    if np.any(bad & ~empty[..., None]):
        raise ValueError("covariance is singular (noise-free data?): use diagonal_loading > 0")
    if np.any(empty):
        p[empty] = 0.0
    return p


def _fb_real_covariance(y: np.ndarray) -> np.ndarray:
    """``Q^H R_fb Q = Re(Q^H R Q)`` (real symmetric) for the unitary, centro-symmetric
    ``Q = [[I, jI], [J, -jJ]] / sqrt(2)`` (Huarng-Yeh / Linebarger): forward-backward averaging
    for free, and a real float64 Gram matrix of the transformed snapshots (accurate at high
    dynamic range, unlike a complex64 covariance)."""
    nv, nc = y.shape[-2], y.shape[-1]
    h = nv // 2
    top = y[..., :h, :]
    bot = y[..., nv - 1:h - 1:-1, :]  # J y_bottom: rows V-1 .. h
    zc = np.empty(y.shape, dtype=np.complex64)
    np.add(top, bot, out=zc[..., :h, :])  # sqrt(2) * (Q^H y)[:h]
    low = zc[..., h:, :]
    np.subtract(bot, top, out=low)
    low *= np.complex64(1j)  # sqrt(2) * (Q^H y)[h:]
    zc = zc.astype(np.complex128)  # float64 Gram: accurate at high dynamic range
    z = zc.view(np.float64)  # (..., V, 2C): (re, im) interleaved; Re(zz^H) = z z^T
    gram = np.matmul(z, z.swapaxes(-1, -2))
    gram *= 0.5 / nc
    return gram


def _complex_covariance(y: np.ndarray) -> np.ndarray:
    """``R = y y^H / C`` in complex128 via one real GEMM per bin on the float64 view:
    ``[F; F'] F^T`` with F = (re, im) interleaved rows of y and F' those of ``-1j*y``."""
    nv, nc = y.shape[-2], y.shape[-1]
    f = y.astype(np.complex128).view(np.float64)  # (..., V, 2C)
    fs = np.empty_like(f)
    fs[..., 0::2] = f[..., 1::2]
    fs[..., 1::2] = -f[..., 0::2]
    both = np.concatenate([f, fs], axis=-2)  # (..., 2V, 2C)
    g = np.matmul(both, f.swapaxes(-1, -2))  # (..., 2V, V): [Re R; Im R]
    cov = np.empty(y.shape[:-1] + (nv,), dtype=np.complex128)
    cov.real = g[..., :nv, :]
    cov.imag = g[..., nv:, :]
    cov *= 1.0 / nc
    return cov


def _qf_weights_real(config: RadarConfig) -> np.ndarray:
    spacing = config.element_spacing_m / config.wavelength_m
    return _qf_weights_real_cached(config.num_virtual, float(spacing), config.num_angle_bins)


@lru_cache(maxsize=16)
def _qf_weights_real_cached(num_virtual: int, spacing_wavelengths: float, num_angles: int
                            ) -> np.ndarray:
    """(V^2, J) float64: ``b_v b_w`` with ``b = Q^H a_c`` real, ``a_c`` the steering vector
    phase-referenced to the array centre (a unit-modulus factor that cancels in P)."""
    h = num_virtual // 2
    theta = (np.arange(num_angles) - num_angles // 2) * (np.pi / num_angles)
    v = np.arange(h)
    arg = 2 * np.pi * spacing_wavelengths * (v[None, :] - (num_virtual - 1) / 2) * np.sin(theta)[:, None]
    b = np.concatenate([np.sqrt(2) * np.cos(arg), -np.sqrt(2) * np.sin(arg)], axis=1)  # (J, V)
    w = (b[:, :, None] * b[:, None, :]).reshape(num_angles, -1)
    w = np.ascontiguousarray(w.T)
    w.setflags(write=False)
    return w


def _qf_weights_complex(config: RadarConfig) -> np.ndarray:
    spacing = config.element_spacing_m / config.wavelength_m
    return _qf_weights_cached(config.num_virtual, float(spacing), config.num_angle_bins)


def _inverse_batch_last(cov: np.ndarray) -> np.ndarray:
    """Inverse of a batch of Hermitian (or real symmetric) positive-definite matrices
    ``(..., n, n)``.

    Gauss-Jordan sweep without pivoting (safe for positive-definite input), vectorised over the
    batch, which is moved to the last (contiguous) axis: n steps of a few element-wise ops, each
    over the whole batch (LAPACK per 8x8 matrix costs ~4 us of call overhead each).
    Returns ``(n, n, ...)`` (batch last), float64 or complex128.
    """
    n = cov.shape[-1]
    m = np.ascontiguousarray(np.moveaxis(cov, (-2, -1), (0, 1)))
    tmp = np.empty_like(m)
    for p in range(n):
        piv = 1.0 / m[p, p]
        row = m[p] * piv
        col = m[:, p].copy()
        np.multiply(col[:, None], row[None, :], out=tmp)
        m -= tmp
        m[p, :] = row
        np.multiply(col, -piv, out=m[:, p])
        m[p, p] = piv
    return m


@lru_cache(maxsize=16)
def _qf_weights_cached(num_virtual: int, spacing_wavelengths: float, num_angles: int
                       ) -> np.ndarray:
    a = _steering_cached(num_virtual, spacing_wavelengths, num_angles, "complex128")
    b = a.conj()[:, :, None] * a[:, None, :]  # (J, v, w): conj(a_v) a_w
    # a^H M a = sum_vw Re(b) Re(M) - Im(b) Im(M), M interleaved (re, im) as float64
    w = np.stack([b.real, -b.imag], axis=-1).reshape(num_angles, num_virtual * num_virtual * 2)
    w = np.ascontiguousarray(w.T)  # (2 V^2, J)
    w.setflags(write=False)
    return w


def range_azimuth_map(cube: np.ndarray, config: RadarConfig, *,
                      range_window: str | None = DEFAULT_WINDOW, forward_backward: bool = True,
                      diagonal_loading: float = DEFAULT_LOADING,
                      doppler_compensation: bool = False,
                      clutter_removal: bool = False) -> np.ndarray:
    """Range-azimuth map by Capon/MVDR beamforming per range bin.

    Args:
        cube: complex ADC cube ``(C, V, S)`` or ``(N, C, V, S)``.
        config: the radar configuration.
        range_window: fast-time window of the range FFT (default periodic Hann, unit gain).
        forward_backward: forward-backward averaging of R (default on; OpenRadar does it too).
        diagonal_loading: ``delta`` of ``R + delta * tr(R)/V * I`` (robust Capon, Li-Stoica
            style fixed loading); 0 disables it.
        doppler_compensation: remove, per range bin, the phase that the dominant Doppler adds
            between the TX slots of a snapshot (TX t is ``t * chirp_period_s`` later), estimated
            by :func:`estimate_tx_doppler_phase`.  Off by default (paper-style Capon); turn it on
            for moving platforms: 2 m/s gives 0.7 rad on the TX1 half of the array.  Valid for
            |v| < max_velocity (the phase step is halved unambiguously within (-pi/2, pi/2]).
        clutter_removal: subtract the slow-time mean per (range bin, antenna) before the
            covariance (static clutter removal); off by default.

    Returns:
        float32 ``(S, A)`` = (256 range bins, 128 angle bins) or ``(N, S, A)``: Capon power
        ``1 / (a^H R^-1 a)`` in (ADC counts)^2; row ``k`` at ``config.range_bins_m[k]``, column
        ``j`` at ``config.angle_bins_rad[j]`` (positive = left, column A//2 = boresight).
    """
    x, batched = validate_cube(cube, config, check_values=False)
    y = _range_fft_unchecked(x, window(range_window, config.num_samples))
    p = _capon_checked(x if batched else x[0], y, config, forward_backward=forward_backward,
                       diagonal_loading=diagonal_loading,
                       doppler_compensation=doppler_compensation,
                       clutter_removal=clutter_removal)
    return p if batched else p[0]


def _capon_checked(x: np.ndarray, y: np.ndarray, config: RadarConfig, **options) -> np.ndarray:
    """Capon with the deferred NaN/Inf check of the input cube ``x`` (see validation)."""
    try:
        return capon_from_range_fft(y, config, **options)
    except ValueError:
        check_finite(x, "cube")  # raises the precise message when the input holds NaN/Inf
        raise


def range_doppler_azimuth_maps(cube: np.ndarray, config: RadarConfig, *,
                               range_window: str | None = DEFAULT_WINDOW,
                               doppler_window: str | None = DEFAULT_WINDOW,
                               **capon_options) -> tuple[np.ndarray, np.ndarray]:
    """RD and RA maps of the same cube sharing one range FFT (the live node's path).

    Returns ``(rd, ra)``: float32 ``(S, C)`` and ``(S, A)`` (or with a leading N), identical to
    :func:`range_doppler_map` (to float32 rounding) and :func:`range_azimuth_map`.
    ``capon_options`` are those of :func:`range_azimuth_map`.
    """
    x, batched = validate_cube(cube, config, check_values=False)
    y = _range_fft_unchecked(x, window(range_window, config.num_samples))
    rd = range_doppler_from_range_fft(y, config, doppler_window=doppler_window)
    ensure_finite_output(rd, x if batched else x[0])
    ra = _capon_checked(x if batched else x[0], y, config, **capon_options)
    return (rd, ra) if batched else (rd[0], ra[0])
