"""The float64 reference of the DSP: range FFT, range-Doppler (RD) map and Capon range-azimuth
(RA) map in plain numpy + scipy.fft, covering every option.  It is the ground truth the fused
float32 engine is tested against, and the engine :class:`radar_repr_ros.dsp.RadarDSP` runs
where the fused one does not apply (other Capon options or Doppler windows, no numba).

Conventions (``radar_repr_ros.config.radar_config``): the ADC cube is complex64 ``(C, V, S)`` =
(chirps per TX, virtual antenna ``v = tx*num_rx + rx``, fast-time samples) or a batch
``(N, C, V, S)``.  The beat signal is ``exp(+2j*pi*f*t)``, so range bin ``k`` (no shift) is at
``k * config.range_resolution_m`` and a receding target has positive Doppler.  Windows: see
:mod:`radar_repr_ros.dsp.windows` (periodic, unit coherent gain: the RD map is in ADC counts).
The fftshift over Doppler is folded into the slow-time window as a ``(-1)**c`` modulation
(exact for even C), so bin ``C//2`` is 0 m/s, matching ``config.doppler_bins_mps``.

Capon / MVDR per range bin ``k``: snapshot ``m`` is the virtual vector ``[TX0 chirp m (4 RX),
TX1 chirp m (4 RX)]``, so the C chirps of each TX give C snapshots of the V-element vector::

    R_k = (1/C) sum_m y_k[m] y_k[m]^H                       (V x V)
    R_k <- (R_k + J conj(R_k) J) / 2                        forward-backward averaging
    R_k <- R_k + delta * (tr(R_k) / V) * I                  diagonal loading (robust Capon)
    P_k(theta) = 1 / (a(theta)^H R_k^-1 a(theta)),  a_v(theta) = exp(-1j*pi*v*sin(theta))

with ``theta`` on ``config.angle_bins_rad`` (``(j - A/2) * pi / A``, positive = left).  With FB
averaging on an even array, the unitary centro-symmetric transform ``Q`` turns ``R_fb`` into
the real matrix ``Re(Q^H R Q)``: one real Gram of the transformed snapshots.  Without FB the
complex covariance comes from one real GEMM on the float64 view.  The inverses are a
Gauss-Jordan sweep vectorised over all range bins, and ``a^H R^-1 a`` for all angles is one GEMM
with the cached steering products.

Precision: every step after the complex64 input runs in float64/complex128 (windows
included); the maps are rounded to float32 once, at the end.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.validation import (
    ensure_finite_output,
    run_with_input_check,
    validate_cube,
)
from radar_repr_ros.dsp.windows import DEFAULT_WINDOW, window, window_key

__all__ = [
    "DEFAULT_LOADING",
    "CAPON_OPTIONS",
    "range_fft",
    "range_doppler_from_range_fft",
    "range_doppler_map",
    "steering_matrix",
    "estimate_tx_doppler_phase",
    "capon_from_range_fft",
    "range_azimuth_map",
    "range_doppler_azimuth_maps",
    "fb_quadratic_form_weights",
    "check_loading",
    "check_capon_options",
]

#: Default diagonal loading, relative to tr(R)/V: caps the RA dynamic range near V/delta
#: (~29 dB) below a dominant source and keeps R well conditioned on noise-free simulations.
DEFAULT_LOADING = 1e-2

#: Capon options (those of :func:`range_azimuth_map`) with their defaults.
CAPON_OPTIONS: dict[str, Any] = {
    "forward_backward": True,
    "diagonal_loading": DEFAULT_LOADING,
    "doppler_compensation": False,
    "clutter_removal": False,
}


def check_loading(diagonal_loading: float) -> None:
    """Raise ``ValueError`` unless ``diagonal_loading`` is a finite number >= 0."""
    if not np.isfinite(diagonal_loading) or diagonal_loading < 0:
        raise ValueError(
            f"diagonal_loading must be a finite number >= 0, got {diagonal_loading!r}"
        )


def check_capon_options(options: dict[str, Any]) -> dict[str, Any]:
    """``options`` completed with the defaults of ``CAPON_OPTIONS``; ``TypeError`` for an
    unknown name, ``ValueError`` for a bad loading."""
    unknown = set(options) - set(CAPON_OPTIONS)
    if unknown:
        raise TypeError(
            f"unexpected Capon option(s) {sorted(unknown)}; known: {sorted(CAPON_OPTIONS)}"
        )
    full = {**CAPON_OPTIONS, **options}
    check_loading(full["diagonal_loading"])
    return full


# -- range FFT and RD map ----------------------------------------------------------------------
def _fft(x: np.ndarray, axis: int) -> np.ndarray:
    """``scipy.fft.fft`` with one worker, overwriting ``x``.  Imported on the first call:
    ``import radar_repr_ros.dsp`` stays light for the nodes (the fused engine with the torch
    backend never needs scipy.fft)."""
    import scipy.fft

    return scipy.fft.fft(x, axis=axis, workers=1, overwrite_x=True)


def _range_fft_checked(x: np.ndarray, range_window: str | None) -> np.ndarray:
    """(N, C, V, S) complex64 (validated) -> (N, S, V, C) complex128, windowed range FFT."""
    w = window(range_window, x.shape[-1], np.float64)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf input: reported by the caller
        xw = x.astype(np.complex128) * w
    # The FFT reads the transposed view and writes a C-contiguous (N, S, V, C) array: the
    # layout change costs no separate transpose copy.
    y = _fft(xw.transpose(0, 3, 2, 1), axis=1)
    return np.ascontiguousarray(y)


def range_fft(
    cube: np.ndarray, config: RadarConfig, *, window_name: str | None = DEFAULT_WINDOW
) -> np.ndarray:
    """Windowed range FFT over fast time, in the range-major layout of Doppler and Capon.

    Args:
        cube: complex ADC cube ``(C, V, S)`` or ``(N, C, V, S)``.
        config: the radar configuration (shape check, axes).
        window_name: fast-time window (default periodic Hann, unit coherent gain).

    Returns:
        complex128 ``(S, V, C)`` or ``(N, S, V, C)``: (range bin ``k`` at
        ``k * config.range_resolution_m`` m, virtual antenna, chirp of the TX of that antenna).
        Range leads because every consumer processes range bins independently.
    """
    x, batched = validate_cube(cube, config)
    y = _range_fft_checked(x, window_name)
    return y if batched else y[0]


@lru_cache(maxsize=64)
def _doppler_weights(name: str, num_chirps: int, num_virtual: int) -> np.ndarray:
    """Slow-time weights: window * (-1)**c (fftshift) / V (mean over antennas), float64 (C,)."""
    w = window(name, num_chirps, np.float64)
    if num_chirps % 2 == 0:
        w = w * (1.0 - 2.0 * (np.arange(num_chirps) % 2))
    out = w / num_virtual
    out.setflags(write=False)
    return out


def range_doppler_from_range_fft(
    y: np.ndarray, config: RadarConfig, *, doppler_window: str | None = DEFAULT_WINDOW
) -> np.ndarray:
    """RD map from a range FFT ``(..., S, V, C)`` (as :func:`range_fft` returns it), float32
    ``(..., S, C)``: Doppler FFT along the chirps with the slow-time weights, mean of ``|.|``
    over the antennas (computed in float64).  No validation."""
    w = _doppler_weights(window_key(doppler_window), config.num_chirps, config.num_virtual)
    with np.errstate(invalid="ignore", over="ignore"):
        z = _fft(y.astype(np.complex128, copy=False) * w, axis=-1)  # the product is new
        return np.abs(z).sum(axis=-2).astype(np.float32)


def range_doppler_map(
    cube: np.ndarray,
    config: RadarConfig,
    *,
    range_window: str | None = DEFAULT_WINDOW,
    doppler_window: str | None = DEFAULT_WINDOW,
) -> np.ndarray:
    """Range-Doppler map: 2-D FFT (fast time, then slow time per TX), fftshift over Doppler,
    mean amplitude over the V virtual antennas.

    Returns:
        float32 ``(S, C)`` = (range bins, Doppler bins), or ``(N, S, C)``.  Row ``k`` is at
        ``config.range_bins_m[k]`` m, column ``d`` at ``config.doppler_bins_mps[d]`` m/s
        (column C//2 = 0 m/s, positive = receding).  Values: mean over antennas of ``|X|`` in
        ADC counts (a tone of amplitude A on a bin centre gives A).
    """
    x, batched = validate_cube(cube, config, check_values=False)
    y = _range_fft_checked(x, range_window)
    out = range_doppler_from_range_fft(y, config, doppler_window=doppler_window)
    ensure_finite_output(out, x if batched else x[0])
    return out if batched else out[0]


# -- Capon ---------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _steering_cached(
    num_virtual: int, spacing_wavelengths: float, num_angles: int, dtype: str
) -> np.ndarray:
    n = num_angles
    theta = (np.arange(n) - n // 2) * (np.pi / n)  # == RadarConfig.angle_bins_rad
    v = np.arange(num_virtual)
    a = np.exp(-2j * np.pi * spacing_wavelengths * np.sin(theta)[:, None] * v[None, :])
    a = a.astype(dtype)
    a.setflags(write=False)
    return a


def _spacing_wavelengths(config: RadarConfig) -> float:
    return float(config.element_spacing_m / config.wavelength_m)


def steering_matrix(config: RadarConfig, dtype: Any = np.complex64) -> np.ndarray:
    """Steering matrix ``A[j, v] = exp(-2j*pi*(d/lambda)*v*sin(theta_j))``, shape
    ``(num_angle_bins, num_virtual)``, ``theta_j = config.angle_bins_rad[j]``, d = lambda/2.
    Cached per configuration, read-only."""
    return _steering_cached(
        config.num_virtual,
        _spacing_wavelengths(config),
        config.num_angle_bins,
        np.dtype(dtype).name,
    )


def estimate_tx_doppler_phase(y: np.ndarray) -> np.ndarray:
    """Dominant slow-time phase step per range bin, rad, from the lag-1 autocorrelation.

    Args:
        y: range FFT ``(..., K, V, C)``.

    Returns:
        float64 ``(..., K)``: ``phi_k = angle(sum_{v,m} y[m+1] conj(y[m]))``, the phase advance
        of the strongest Doppler component over one same-TX period (``2*pi*f_D*T_same``, in
        (-pi, pi]).  Receding targets give positive ``phi``.
    """
    r1 = np.einsum("...vc,...vc->...", y[..., 1:], y[..., :-1].conj())
    return np.angle(r1)


@lru_cache(maxsize=16)
def _fb_weights_cached(
    num_virtual: int, spacing_wavelengths: float, num_angles: int
) -> np.ndarray:
    h = num_virtual // 2
    theta = (np.arange(num_angles) - num_angles // 2) * (np.pi / num_angles)
    v = np.arange(h)
    arg = (
        2
        * np.pi
        * spacing_wavelengths
        * (v[None, :] - (num_virtual - 1) / 2)
        * np.sin(theta)[:, None]
    )
    b = np.concatenate([np.sqrt(2) * np.cos(arg), -np.sqrt(2) * np.sin(arg)], axis=1)  # (J, V)
    w = (b[:, :, None] * b[:, None, :]).reshape(num_angles, -1)
    w = np.ascontiguousarray(w.T)
    w.setflags(write=False)
    return w


def fb_quadratic_form_weights(config: RadarConfig) -> np.ndarray:
    """(V^2, A) float64, read-only: ``b_v b_w`` with ``b = Q^H a_c`` real, ``a_c`` the
    steering vector phase-referenced to the array centre (a unit-modulus factor that cancels
    in P), so that ``a^H R_fb^-1 a = vec(Re(Q^H R Q)^-1) @ w`` for every angle."""
    return _fb_weights_cached(
        config.num_virtual, _spacing_wavelengths(config), config.num_angle_bins
    )


@lru_cache(maxsize=16)
def _complex_weights_cached(
    num_virtual: int, spacing_wavelengths: float, num_angles: int
) -> np.ndarray:
    a = _steering_cached(num_virtual, spacing_wavelengths, num_angles, "complex128")
    b = a.conj()[:, :, None] * a[:, None, :]  # (J, v, w): conj(a_v) a_w
    # a^H M a = sum_vw Re(b) Re(M) - Im(b) Im(M), M interleaved (re, im) as float64
    w = np.stack([b.real, -b.imag], axis=-1).reshape(num_angles, num_virtual * num_virtual * 2)
    w = np.ascontiguousarray(w.T)  # (2 V^2, J)
    w.setflags(write=False)
    return w


def _fb_real_covariance(y: np.ndarray) -> np.ndarray:
    """``Q^H R_fb Q = Re(Q^H R Q)`` (real symmetric, (..., V, V) float64) for the unitary,
    centro-symmetric ``Q = [[I, jI], [J, -jJ]] / sqrt(2)`` (Huarng-Yeh / Linebarger):
    forward-backward averaging for free, and a real Gram of the transformed snapshots."""
    nv, nc = y.shape[-2], y.shape[-1]
    h = nv // 2
    y = y.astype(np.complex128, copy=False)
    top = y[..., :h, :]
    bot = y[..., nv - 1 : h - 1 : -1, :]  # J y_bottom: rows V-1 .. h
    zc = np.empty(y.shape, dtype=np.complex128)
    np.add(top, bot, out=zc[..., :h, :])  # sqrt(2) * (Q^H y)[:h]
    low = zc[..., h:, :]
    np.subtract(bot, top, out=low)
    low *= 1j  # sqrt(2) * (Q^H y)[h:]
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


def _inverse_sweep(m: np.ndarray) -> None:
    """In-place inverse of the matrices ``m[:, :, b]`` of a contiguous (n, n, B) array.

    Gauss-Jordan sweep without pivoting (safe for positive-definite input), vectorised over the
    batch on the last (contiguous) axis: n steps of a few element-wise ops, each over the whole
    batch, instead of one LAPACK call per 8x8 matrix.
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


def _capon_power(
    m: np.ndarray, lead: tuple[int, ...], weights: np.ndarray, loading: float, num_angles: int
) -> np.ndarray:
    """Capon power from covariances in batch-last layout ``m`` (V, V, B) (float64 for the real
    FB-transformed R, complex128 otherwise; overwritten), B = prod(lead): diagonal loading,
    empty bins, batched inverse, quadratic form with the cached ``weights``.  Returns float32
    ``(*lead, num_angles)``."""
    nv, b = m.shape[0], m.shape[-1]
    diag = m.reshape(nv * nv, b)[:: nv + 1]  # (V, B) view of the diagonals (m is contiguous)
    trace = diag.sum(axis=0).real  # (B,)
    if not np.all(np.isfinite(trace)):
        raise ValueError("cube contains NaN/Inf values (non-finite covariance)")
    if loading > 0:
        diag += loading * trace / nv
    # Empty range bins (all-zero data) have R = 0: invert the identity, report P = 0 there.
    empty = ~(trace > 0)
    any_empty = bool(np.any(empty))
    if any_empty:
        m[:, :, empty] = np.eye(nv)[:, :, None]
    _inverse_sweep(m)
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


def capon_from_range_fft(
    y: np.ndarray,
    config: RadarConfig,
    *,
    forward_backward: bool = True,
    diagonal_loading: float = DEFAULT_LOADING,
    doppler_compensation: bool = False,
    clutter_removal: bool = False,
) -> np.ndarray:
    """Capon spectrum from a range FFT ``(..., K, V, C)`` (any K, e.g. a subset of bins).

    No input validation (internal fast path); see :func:`range_azimuth_map` for the options.
    Returns float32 ``(..., K, num_angle_bins)``: ``P = 1 / (a^H R^-1 a)`` in (ADC counts)^2.
    """
    check_loading(diagonal_loading)
    nv = y.shape[-2]
    y = y.astype(np.complex128, copy=False)
    if clutter_removal:  # static clutter: subtract the slow-time mean of every (bin, antenna)
        y = y - y.mean(axis=-1, keepdims=True)
    if doppler_compensation and config.num_tx > 1:
        # TX t fires t * chirp_period after TX0 within a snapshot: its elements carry an extra
        # phase t * phi / num_tx of the dominant Doppler; remove it from the snapshots.
        phi = estimate_tx_doppler_phase(y)
        tx_of_v = np.arange(nv) // config.num_rx
        y = y * np.exp(-1j * phi[..., None] * (tx_of_v / config.num_tx))[..., None]
    spacing = _spacing_wavelengths(config)
    if forward_backward and nv % 2 == 0:
        cov = _fb_real_covariance(y)  # (..., K, V, V) float64, unitary-transformed R_fb
        weights = _fb_weights_cached(nv, spacing, config.num_angle_bins)
    else:
        cov = _complex_covariance(y)  # (..., K, V, V) complex128
        if forward_backward:
            cov = 0.5 * (cov + cov[..., ::-1, ::-1].conj())
        weights = _complex_weights_cached(nv, spacing, config.num_angle_bins)
    lead = cov.shape[:-2]
    m = np.ascontiguousarray(np.moveaxis(cov, (-2, -1), (0, 1))).reshape(nv, nv, -1)
    return _capon_power(m, lead, weights, diagonal_loading, config.num_angle_bins)


def range_azimuth_map(
    cube: np.ndarray,
    config: RadarConfig,
    *,
    range_window: str | None = DEFAULT_WINDOW,
    forward_backward: bool = True,
    diagonal_loading: float = DEFAULT_LOADING,
    doppler_compensation: bool = False,
    clutter_removal: bool = False,
) -> np.ndarray:
    """Range-azimuth map by Capon/MVDR beamforming per range bin.

    Args:
        cube: complex ADC cube ``(C, V, S)`` or ``(N, C, V, S)``.
        config: the radar configuration.
        range_window: fast-time window of the range FFT (default periodic Hann, unit gain).
        forward_backward: forward-backward averaging of R (default on; OpenRadar does it too).
        diagonal_loading: ``delta`` of ``R + delta * tr(R)/V * I`` (robust Capon, fixed
            loading); 0 disables it.
        doppler_compensation: remove, per range bin, the phase that the dominant Doppler adds
            between the TX slots of a snapshot (TX t is ``t * chirp_period_s`` later),
            estimated by :func:`estimate_tx_doppler_phase`.  Off by default (paper-style
            Capon); for moving platforms (2 m/s gives 0.7 rad on the TX1 half of the array).
            Valid for |v| < max_velocity.
        clutter_removal: subtract the slow-time mean per (range bin, antenna) before the
            covariance (static clutter removal); off by default.

    Returns:
        float32 ``(S, A)`` = (range bins, angle bins) or ``(N, S, A)``: Capon power
        ``1 / (a^H R^-1 a)`` in (ADC counts)^2; row ``k`` at ``config.range_bins_m[k]``, column
        ``j`` at ``config.angle_bins_rad[j]`` (positive = left, column A//2 = boresight).
    """
    options: dict[str, Any] = dict(
        forward_backward=forward_backward,
        diagonal_loading=diagonal_loading,
        doppler_compensation=doppler_compensation,
        clutter_removal=clutter_removal,
    )
    check_loading(diagonal_loading)
    x, batched = validate_cube(cube, config, check_values=False)
    x0 = x if batched else x[0]
    y = _range_fft_checked(x, range_window)
    p = run_with_input_check(x0, lambda: capon_from_range_fft(y, config, **options))
    ensure_finite_output(p, x0)  # huge finite input overflows the power to Inf: an error
    return p if batched else p[0]


def range_doppler_azimuth_maps(
    cube: np.ndarray,
    config: RadarConfig,
    *,
    range_window: str | None = DEFAULT_WINDOW,
    doppler_window: str | None = DEFAULT_WINDOW,
    **capon_options: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """RD and RA maps of the same cube sharing one range FFT.

    Returns ``(rd, ra)``: float32 ``(S, C)`` and ``(S, A)`` (or with a leading N), equal to
    :func:`range_doppler_map` and :func:`range_azimuth_map`.  ``capon_options`` are those of
    :func:`range_azimuth_map`.
    """
    options = check_capon_options(capon_options)
    x, batched = validate_cube(cube, config, check_values=False)
    x0 = x if batched else x[0]
    y = _range_fft_checked(x, range_window)
    rd = range_doppler_from_range_fft(y, config, doppler_window=doppler_window)
    ensure_finite_output(rd, x0)
    ra = run_with_input_check(x0, lambda: capon_from_range_fft(y, config, **options))
    ensure_finite_output(ra, x0)
    return (rd, ra) if batched else (rd[0], ra[0])
