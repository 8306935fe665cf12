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

``backend="torch"`` (the default ``"auto"`` when torch is importable, see
:mod:`radar_repr_ros.dsp.backend`): the range FFT runs in torch, the range FFT is transposed
once to ``(S, C, V)`` and the real 16x16 Gram matrix ``M = sum_c u_c u_c^T`` of the real
snapshots ``u = (Re y_0, Im y_0, ...)`` is one float64 ``bmm`` over all bins; the covariance
above (FB-transformed real, or complex) is a fixed linear map of ``M``, applied as one GEMM.
Loading, inverse and quadratic form are the same numpy code for both backends.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.backend import resolve_backend
from radar_repr_ros.dsp.range_doppler import (DEFAULT_WINDOW, _doppler_weights_for,
                                              _range_fft_torch, _range_fft_unchecked,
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
                         clutter_removal: bool = False, backend: str = "auto") -> np.ndarray:
    """Capon spectrum from a range FFT ``(..., K, V, C)`` (any K, e.g. a subset of bins).

    No input validation (internal fast path); see :func:`range_azimuth_map` for the options.
    Returns float32 ``(..., K, num_angle_bins)``: ``P = 1 / (a^H R^-1 a)`` in (ADC counts)^2.
    """
    _check_loading(diagonal_loading)
    be = resolve_backend(backend)
    nv, nc = y.shape[-2], y.shape[-1]
    if be == "torch":
        from radar_repr_ros.dsp import _torch_backend as tb
        pre = _kcv_precondition(config, doppler_compensation, clutter_removal)
        gram = tb.gram16_from_kvc(y, pre)
        return _capon_from_gram16(gram, y.shape[:-2], nv, nc, config,
                                  forward_backward=forward_backward,
                                  diagonal_loading=diagonal_loading)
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
    lead = cov.shape[:-2]
    m = np.ascontiguousarray(np.moveaxis(cov, (-2, -1), (0, 1))).reshape(nv, nv, -1)
    return _capon_power(m, lead, weights, diagonal_loading, config.num_angle_bins)


def _check_loading(diagonal_loading: float) -> None:
    if not np.isfinite(diagonal_loading) or diagonal_loading < 0:
        raise ValueError(f"diagonal_loading must be a finite number >= 0, got {diagonal_loading!r}")


def _capon_power(m: np.ndarray, lead: tuple, weights: np.ndarray, diagonal_loading: float,
                 num_angles: int, sweep=None) -> np.ndarray:
    """Capon power from covariances in batch-last layout ``m`` (V, V, B) (float64 for the real
    FB-transformed R, complex128 otherwise; overwritten), B = prod(lead): diagonal loading,
    empty bins, batched inverse, quadratic form with the cached steering ``weights``.
    Shared by both backends (``sweep``: an in-place inverse with the signature of
    :func:`_inverse_sweep`, default that one).  Returns float32 ``(*lead, num_angles)``."""
    nv, b = m.shape[0], m.shape[-1]
    diag = m.reshape(nv * nv, b)[::nv + 1]  # (V, B) view of the diagonals (m is contiguous)
    trace = diag.sum(axis=0).real  # (B,)
    if not np.all(np.isfinite(trace)):
        raise ValueError("cube contains NaN/Inf values (non-finite covariance)")
    if diagonal_loading > 0:
        diag += diagonal_loading * trace / nv
    # Empty range bins (all-zero data) have R = 0: invert the identity, report P = 0 there.
    empty = ~(trace > 0)
    any_empty = bool(np.any(empty))
    if any_empty:
        m[:, :, empty] = np.eye(nv)[:, :, None]
    (sweep or _inverse_sweep)(m)  # in place, (V, V, B)
    if np.iscomplexobj(m):
        feats = np.ascontiguousarray(m.reshape(nv * nv, b).T).view(np.float64)  # (re, im)
    else:
        feats = m.reshape(nv * nv, b).T  # (B, V^2) transposed view: BLAS reads it as is
    denom = (feats @ weights).reshape(*lead, num_angles)
    p = np.empty(denom.shape, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.reciprocal(denom, out=p, casting="same_kind")  # float64 1/x, rounded once
    empty = empty.reshape(lead)
    if not denom.min() > 0:  # one reduction in the common case; NaN lands here too
        bad = ~(denom > 0)  # rank-deficient R with loading 0 (noise-free data): not invertible
        if np.any(bad & ~empty[..., None]):
            raise ValueError("covariance is singular (noise-free data?): use diagonal_loading > 0")
    if any_empty:
        p[empty] = 0.0
    return p


def _kcv_precondition(config: RadarConfig, doppler_compensation: bool, clutter_removal: bool):
    """The snapshot options of :func:`capon_from_range_fft` for the torch backend's (B, C, V)
    layout (numpy, complex64), or None when both are off."""
    if not clutter_removal and not (doppler_compensation and config.num_tx > 1):
        return None

    def pre(y: np.ndarray) -> np.ndarray:
        if clutter_removal:
            y = y - y.mean(axis=-2, keepdims=True)
        if doppler_compensation and config.num_tx > 1:
            r1 = np.einsum("...cv,...cv->...", y[..., 1:, :], y[..., :-1, :].conj())
            phi = np.angle(r1)
            tx_of_v = np.arange(y.shape[-1]) // config.num_rx
            d = np.exp(-1j * phi[..., None] * (tx_of_v / config.num_tx)).astype(np.complex64)
            y = y * d[..., None, :]
        return y
    return pre


def _capon_from_gram16(gram: np.ndarray, lead: tuple, nv: int, nc: int, config: RadarConfig, *,
                       forward_backward: bool, diagonal_loading: float) -> np.ndarray:
    """Capon power from the real 16x16 snapshot Gram matrices (torch backend), ``gram`` float64
    (B, (2V)^2): the covariance the numpy backend builds (real FB-transformed, or complex) is a
    fixed linear map of them, applied as one GEMM that also yields the batch-last layout."""
    real = forward_backward and nv % 2 == 0
    kmat, upper = _gram16_map(nv, nc, bool(forward_backward))
    g = kmat @ gram[:, upper].T  # (V^2, B) real, or (2 V^2, B) = [Re R; Im R]
    if real:
        m = g.reshape(nv, nv, -1)
        weights = _qf_weights_real(config)
    else:
        m = np.empty((nv, nv, g.shape[1]), dtype=np.complex128)
        m.real = g[:nv * nv].reshape(nv, nv, -1)
        m.imag = g[nv * nv:].reshape(nv, nv, -1)
        weights = _qf_weights_complex(config)
    return _capon_power(m, tuple(lead), weights, diagonal_loading, config.num_angle_bins)


@lru_cache(maxsize=16)
def _gram16_map(nv: int, nc: int, forward_backward: bool) -> np.ndarray:
    """Linear map from ``M = sum_c u_c u_c^T`` (u = (Re y_0, Im y_0, Re y_1, ...), the real
    snapshot, (2V)^2 entries) to the covariance of :func:`capon_from_range_fft`:

    * FB, even V: ``Re(Q^H R Q)`` (V^2 rows), the real matrix of :func:`_fb_real_covariance`;
    * otherwise ``[Re R; Im R]`` (2 V^2 rows) of ``R = Y Y^H / C``, forward-backward averaged
      when requested.

    ``M`` is symmetric: returns ``(kmat, upper)``, the map restricted to the upper-triangle
    entries ``upper`` of the flattened ``M`` (their mirrored columns folded in), ~half the GEMM.
    """
    n2 = 2 * nv
    if forward_backward and nv % 2 == 0:
        h = nv // 2
        qh = np.zeros((nv, nv), dtype=np.complex128)  # rows: (Q^H y) * sqrt(2)
        for v in range(h):
            qh[v, v] = qh[v, nv - 1 - v] = 1.0
            qh[h + v, nv - 1 - v], qh[h + v, v] = 1j, -1j
        tr = np.zeros((n2, nv))
        ti = np.zeros((n2, nv))
        tr[0::2], tr[1::2] = qh.real.T, -qh.imag.T  # Re(Q^H y) = tr^T u
        ti[0::2], ti[1::2] = qh.imag.T, qh.real.T  # Im(Q^H y) = ti^T u
        k = (np.einsum("ia,jb->abij", tr, tr) + np.einsum("ia,jb->abij", ti, ti)) * (0.5 / nc)
        k = k.reshape(nv * nv, n2 * n2)
    else:
        k = np.zeros((2, nv, nv, n2, n2))
        for v in range(nv):
            for w in range(nv):
                k[0, v, w, 2 * v, 2 * w] += 1.0  # Re R = yr yr^T + yi yi^T
                k[0, v, w, 2 * v + 1, 2 * w + 1] += 1.0
                k[1, v, w, 2 * v + 1, 2 * w] += 1.0  # Im R = yi yr^T - yr yi^T
                k[1, v, w, 2 * v, 2 * w + 1] -= 1.0
        k /= nc
        if forward_backward:  # R_fb = (R + J conj(R) J) / 2
            k = 0.5 * (k + np.stack([k[0, ::-1, ::-1], -k[1, ::-1, ::-1]]))
        k = k.reshape(2 * nv * nv, n2 * n2)
    iu, ju = np.triu_indices(n2)
    upper = iu * n2 + ju
    k = k[:, upper] + np.where(iu != ju, 1.0, 0.0) * k[:, ju * n2 + iu]
    k = np.ascontiguousarray(k)
    k.setflags(write=False)
    upper.setflags(write=False)
    return k, upper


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
    ``(..., n, n)``; returns ``(n, n, ...)`` (batch last), float64 or complex128.
    See :func:`_inverse_sweep`."""
    m = np.ascontiguousarray(np.moveaxis(cov, (-2, -1), (0, 1)))
    _inverse_sweep(m.reshape(m.shape[0], m.shape[1], -1))
    return m


def _inverse_sweep(m: np.ndarray) -> None:
    """In-place inverse of the matrices ``m[:, :, b]`` of a contiguous (n, n, B) array.

    Gauss-Jordan sweep without pivoting (safe for positive-definite input), vectorised over the
    batch on the last (contiguous) axis: n steps of a few element-wise ops, each over the whole
    batch (LAPACK per 8x8 matrix costs ~4 us of call overhead each).
    """
    n = m.shape[0]
    tmp = np.empty_like(m)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # singular: caller
        for p in range(n):
            piv = 1.0 / m[p, p]
            row = m[p] * piv
            col = m[:, p].copy()
            np.multiply(col[:, None], row[None, :], out=tmp)
            m -= tmp
            m[p, :] = row
            np.multiply(col, -piv, out=m[:, p])
            m[p, p] = piv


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
                      clutter_removal: bool = False, backend: str = "auto") -> np.ndarray:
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
        backend: "auto" (torch if importable), "numpy" or "torch" (same result to float32
            rounding, see :mod:`radar_repr_ros.dsp.backend`).

    Returns:
        float32 ``(S, A)`` = (256 range bins, 128 angle bins) or ``(N, S, A)``: Capon power
        ``1 / (a^H R^-1 a)`` in (ADC counts)^2; row ``k`` at ``config.range_bins_m[k]``, column
        ``j`` at ``config.angle_bins_rad[j]`` (positive = left, column A//2 = boresight).
    """
    options = dict(forward_backward=forward_backward, diagonal_loading=diagonal_loading,
                   doppler_compensation=doppler_compensation, clutter_removal=clutter_removal)
    _check_loading(diagonal_loading)
    be = resolve_backend(backend)
    x, batched = validate_cube(cube, config, check_values=False)
    x0 = x if batched else x[0]
    if be == "torch":
        y = _range_fft_torch(x, range_window, config)
        p = _checked(x0, lambda: _capon_torch_cvs(y, config, **options))
    else:
        y = _range_fft_unchecked(x, window(range_window, config.num_samples))
        p = _checked(x0, lambda: capon_from_range_fft(y, config, backend="numpy", **options))
    ensure_finite_output(p, x0)  # huge finite input overflows Capon power to Inf: an error, like RD
    return p if batched else p[0]


def _capon_torch_cvs(y, config: RadarConfig, *, forward_backward: bool = True,
                     diagonal_loading: float = DEFAULT_LOADING,
                     doppler_compensation: bool = False,
                     clutter_removal: bool = False) -> np.ndarray:
    """Capon from the torch backend's range FFT (N, C, V, S) -> float32 (N, S, A)."""
    from radar_repr_ros.dsp import _torch_backend as tb
    _check_loading(diagonal_loading)
    n, nc, nv, ns = y.shape
    pre = _kcv_precondition(config, doppler_compensation, clutter_removal)
    gram = tb.gram16_from_cvs(y, pre)
    return _capon_from_gram16(gram, (n, ns), nv, nc, config, forward_backward=forward_backward,
                              diagonal_loading=diagonal_loading)


def _checked(x: np.ndarray, compute):
    """Run ``compute()`` with the deferred NaN/Inf check of the input cube ``x``: a ValueError
    from a non-finite covariance is replaced by the precise message of the input check."""
    try:
        return compute()
    except ValueError:
        check_finite(x, "cube")  # raises the precise message when the input holds NaN/Inf
        raise


def range_doppler_azimuth_maps(cube: np.ndarray, config: RadarConfig, *,
                               range_window: str | None = DEFAULT_WINDOW,
                               doppler_window: str | None = DEFAULT_WINDOW,
                               backend: str = "auto",
                               **capon_options) -> tuple[np.ndarray, np.ndarray]:
    """RD and RA maps of the same cube sharing one range FFT (the live node's path).

    Returns ``(rd, ra)``: float32 ``(S, C)`` and ``(S, A)`` (or with a leading N), identical to
    :func:`range_doppler_map` (to float32 rounding) and :func:`range_azimuth_map`.
    ``capon_options`` are those of :func:`range_azimuth_map`; ``backend`` as there.
    """
    unknown = set(capon_options) - {"forward_backward", "diagonal_loading",
                                    "doppler_compensation", "clutter_removal"}
    if unknown:
        raise TypeError(f"unexpected keyword argument(s) {sorted(unknown)}")
    _check_loading(capon_options.get("diagonal_loading", DEFAULT_LOADING))
    be = resolve_backend(backend)
    x, batched = validate_cube(cube, config, check_values=False)
    x0 = x if batched else x[0]
    if be == "torch":
        from radar_repr_ros.dsp import _torch_backend as tb
        y = _range_fft_torch(x, range_window, config)
        wd, key = _doppler_weights_for(doppler_window, config)
        rd = tb.rd_from_cvs(y, wd, key)
        ensure_finite_output(rd, x0)
        ra = _checked(x0, lambda: _capon_torch_cvs(y, config, **capon_options))
    else:
        y = _range_fft_unchecked(x, window(range_window, config.num_samples))
        rd = range_doppler_from_range_fft(y, config, doppler_window=doppler_window,
                                          backend="numpy")
        ensure_finite_output(rd, x0)
        ra = _checked(x0, lambda: capon_from_range_fft(y, config, backend="numpy",
                                                       **capon_options))
    ensure_finite_output(ra, x0)  # huge finite input overflows Capon power to Inf: an error, like RD
    return (rd, ra) if batched else (rd[0], ra[0])
