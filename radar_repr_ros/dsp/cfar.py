"""2-D CFAR detectors on the range-Doppler map and the detection list.

Detectors work on a **power** map (square-law: ``map**2`` of the amplitude RD map, or any
power map) of shape ``(rows, cols)`` = (range bins, Doppler bins), or a batch ``(N, rows, cols)``.
Noise model: the power of a noise-only cell is Gamma distributed with ``num_looks`` looks
(``num_looks = 1``: exponential, the square-law detector of one complex Gaussian; the square of
the RD map, a mean of ``V`` Rayleigh amplitudes, behaves like ``~V`` looks).

* CA-CFAR: threshold ``alpha/N * sum(training cells)``.  For exponential noise
  ``alpha = N (Pfa**(-1/N) - 1)``; for ``L`` looks the cell/training-sum ratio is Beta
  distributed and ``alpha`` comes from ``scipy.special.betaincinv`` (reduces to the former at
  L = 1).  Training sums: separable float32 sliding sums by power-of-two doubling over
  disjoint rectangles of the ring (a few vectorised passes over the map, no cancellation).
* OS-CFAR: threshold ``alpha * (k-th smallest training cell)`` via ``scipy.ndimage.rank_filter``
  with the ring footprint; ``alpha`` solved numerically from the order-statistic Pfa.

Edges: the Doppler axis is circular (wrap), the range axis is truncated (CA counts only the
training cells inside the map, with ``alpha`` for that count; OS reflects at the range edges).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.fused import numba_available
from radar_repr_ros.dsp.reference import (
    capon_from_range_fft,
    check_capon_options,
    range_doppler_from_range_fft,
    range_fft,
)
from radar_repr_ros.dsp.validation import (
    check_finite,
    validate_config,
    validate_map,
)
from radar_repr_ros.dsp.windows import DEFAULT_WINDOW

__all__ = [
    "ca_cfar_alpha",
    "os_cfar_alpha",
    "ca_cfar_2d",
    "os_cfar_2d",
    "CfarResult",
    "DETECTION_DTYPE",
    "POINTCLOUD_DTYPE",
    "detections_from_mask",
    "detect",
    "detect_from_maps",
    "detections_to_pointcloud_fields",
]

#: Detection list record.  Angles from the Capon spectrum at the detection's range bin.
DETECTION_DTYPE = np.dtype(
    [
        ("frame", np.int32),  # index in the batch (0 for a single frame)
        ("range_bin", np.int32),
        ("doppler_bin", np.int32),
        ("angle_bin", np.int32),  # -1 when no angle was estimated
        ("range_m", np.float32),
        ("radial_velocity_mps", np.float32),  # positive = receding
        ("angle_rad", np.float32),  # azimuth, positive = left (NaN when not estimated)
        ("snr_db", np.float32),  # cell power over the CFAR noise estimate
        ("power", np.float32),  # cell power (input map units)
    ]
)

#: PointCloud2-ready fields in radar_link (REP 103): x forward, y left, z up.
POINTCLOUD_DTYPE = np.dtype(
    [
        ("x", np.float32),
        ("y", np.float32),
        ("z", np.float32),
        ("velocity", np.float32),
        ("snr", np.float32),
    ]
)


class CfarResult(tuple):
    """``(mask, threshold, noise)``: bool detections, the threshold and the noise estimate, all
    of the input's shape (float32 power units)."""

    __slots__ = ()

    def __new__(cls, mask, threshold, noise):
        return super().__new__(cls, (mask, threshold, noise))

    mask = property(lambda self: self[0])
    threshold = property(lambda self: self[1])
    noise = property(lambda self: self[2])


def _check_window(guard: tuple[int, int], train: tuple[int, int]) -> tuple[tuple[int, int], ...]:
    try:
        g = (int(guard[0]), int(guard[1]))
        t = (int(train[0]), int(train[1]))
    except (TypeError, ValueError, IndexError):
        raise ValueError(
            f"guard and train must be (range, doppler) integer pairs, got {guard!r}, {train!r}"
        ) from None
    if min(g) < 0 or min(t) < 0 or (t[0] == 0 and t[1] == 0):
        raise ValueError(
            f"guard cells must be >= 0 and training cells >= 0, not both zero; "
            f"got guard={g}, train={t}"
        )
    return g, t


def _check_pfa(pfa: float) -> float:
    if not (isinstance(pfa, (int, float, np.floating)) and 0 < float(pfa) < 1):
        raise ValueError(f"pfa must be in (0, 1), got {pfa!r}")
    return float(pfa)


def _check_looks(num_looks: float) -> float:
    if not (
        isinstance(num_looks, (int, float, np.integer, np.floating))
        and math.isfinite(float(num_looks))
        and float(num_looks) > 0
    ):
        raise ValueError(f"num_looks must be a positive number, got {num_looks!r}")
    return float(num_looks)


def ca_cfar_alpha(num_train: int | np.ndarray, pfa: float, num_looks: float = 1.0) -> np.ndarray:
    """CA-CFAR multiplier ``alpha`` (threshold = alpha * mean of the training cells).

    ``L = 1``: ``alpha = N (Pfa**(-1/N) - 1)``.  General L: ``X / (X + Z) ~ Beta(L, N L)`` for the
    cell X and training sum Z, so ``Pfa = I_{1/(1+t)}(N L, L)`` with ``t = alpha / N``.
    """
    pfa = _check_pfa(pfa)
    looks = _check_looks(num_looks)
    n = np.asarray(num_train, dtype=np.float64)
    if looks == 1.0:
        return n * np.expm1(-np.log(pfa) / n)
    from scipy import special  # scipy submodules load on first use

    xq = special.betaincinv(n * looks, looks, pfa)
    return n * (1.0 / xq - 1.0)


@lru_cache(maxsize=64)
def os_cfar_alpha(num_train: int, rank: int, pfa: float, num_looks: float = 1.0) -> float:
    """OS-CFAR multiplier ``alpha`` (threshold = alpha * k-th smallest of N training cells).

    ``L = 1``: ``Pfa = prod_{i=0}^{k-1} (N-i) / (N-i+alpha)`` (Rohling), solved by root
    finding.  General L: ``Pfa = E[Q(L, alpha Y_(k))]`` integrated numerically over the density
    of the k-th order statistic of N Gamma(L) cells.
    """
    from scipy import special  # scipy submodules load on first use
    from scipy.integrate import quad
    from scipy.optimize import brentq

    pfa = _check_pfa(pfa)
    looks = _check_looks(num_looks)
    n, k = int(num_train), int(rank)
    if not 1 <= k <= n:
        raise ValueError(f"OS-CFAR rank must be in [1, {n}], got {k}")
    if looks == 1.0:
        i = np.arange(k)

        def f(la):
            return float(np.sum(np.log(n - i) - np.log(n - i + math.exp(la)))) - math.log(pfa)
    else:
        logc = math.lgamma(n + 1) - math.lgamma(k) - math.lgamma(n - k + 1)

        def density(y):
            cdf = special.gammainc(looks, y)
            return math.exp(
                logc
                + (k - 1) * math.log(max(cdf, 1e-300))
                + (n - k) * math.log(max(1 - cdf, 1e-300))
                + (looks - 1) * math.log(max(y, 1e-300))
                - y
                - math.lgamma(looks)
            )

        hi = special.gammaincinv(looks, 1 - 1e-12)

        def f(la):
            a = math.exp(la)
            val, _ = quad(lambda y: special.gammaincc(looks, a * y) * density(y), 0, hi, limit=200)
            return math.log(max(val, 1e-300)) - math.log(pfa)

    return float(math.exp(brentq(f, math.log(1e-6), math.log(1e6), xtol=1e-10)))


def _pad_doppler(power: np.ndarray, width: int) -> np.ndarray:
    if width == 0:
        return power
    return np.pad(power, ((0, 0), (0, 0), (width, width)), mode="wrap")


@lru_cache(maxsize=32)
def _ca_counts_alpha(
    rows: int,
    cols: int,
    guard: tuple[int, int],
    train: tuple[int, int],
    pfa: float,
    num_looks: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Training-cell count per range row (Doppler wraps) and alpha per row, float64 (rows,)."""
    (g0, g1), (t0, t1) = guard, train
    o0, o1 = g0 + t0, g1 + t1
    k = np.arange(rows)

    def inside(half):
        return np.minimum(k + half, rows - 1) - np.maximum(k - half, 0) + 1

    counts = inside(o0) * (2 * o1 + 1) - inside(g0) * (2 * g1 + 1)
    if np.any(counts <= 0):
        raise ValueError("CFAR window has no training cell inside the map")
    alpha = ca_cfar_alpha(counts, pfa, num_looks)
    counts = counts.astype(np.float64)
    counts.setflags(write=False)
    alpha.setflags(write=False)
    return counts, alpha


def _padded(x: np.ndarray, axis: int, w: int, wrap: bool) -> np.ndarray:
    """``x`` padded by ``w`` on both sides of ``axis``: circular (``wrap``) or zeros
    (``np.pad`` costs ~30 us of Python per call; ``w <= x.shape[axis]`` for wrap)."""
    n = x.shape[axis]
    shape = list(x.shape)
    shape[axis] = n + 2 * w
    xp = np.empty(shape, dtype=x.dtype)
    _sl(xp, axis, w, n)[...] = x
    if w:
        if wrap:
            _sl(xp, axis, 0, w)[...] = _sl(x, axis, n - w, w)
            _sl(xp, axis, n + w, w)[...] = _sl(x, axis, 0, w)
        else:
            _sl(xp, axis, 0, w)[...] = 0
            _sl(xp, axis, n + w, w)[...] = 0
    return xp


def _sl(a: np.ndarray, axis: int, start: int, length: int) -> np.ndarray:
    idx = [slice(None)] * a.ndim
    idx[axis] = slice(start, start + length)
    return a[tuple(idx)]


class _WindowSums:
    """Sliding sums ``S_W[j] = sum(xp[j:j + W])`` along ``axis`` of ``xp`` for any width W,
    by doubling: power-of-two sums ``P_k = P_{k-1} + P_{k-1}`` (shifted by ``2**(k-1)``) are
    built once and shared, and a width is the sum of the ``P_k`` of its binary digits
    (13 = 8 + 4 + 1).  A few vectorised additions per width, where a cumulative sum is a
    sequential (unvectorised) pass in numpy and a difference of large running
    totals (cancellation)."""

    def __init__(self, xp: np.ndarray, axis: int) -> None:
        self.axis = axis
        self.pows = [xp]
        self.total = xp.shape[axis]

    def _pow(self, k: int) -> np.ndarray:
        while len(self.pows) <= k:
            j = len(self.pows)
            m = self.total - (1 << j) + 1
            prev = self.pows[-1]
            self.pows.append(_sl(prev, self.axis, 0, m) + _sl(prev, self.axis, 1 << (j - 1), m))
        return self.pows[k]

    def __call__(self, width: int, start: int, length: int) -> np.ndarray:
        """``S_width[start:start + length]`` (a new array)."""
        acc, offset = None, start
        for k in reversed(range(width.bit_length())):
            if width >> k & 1:
                term = _sl(self._pow(k), self.axis, offset, length)
                acc = term.copy() if acc is None else np.add(acc, term, out=acc)
                offset += 1 << k
        if acc is None:
            raise ValueError("window width must be >= 1")
        return acc


def _ca_ring_sums(p: np.ndarray, guard: tuple[int, int], train: tuple[int, int]) -> np.ndarray:
    """Sum of the CA-CFAR training ring around every cell of ``p`` (N, rows, cols) float32:
    Doppler circular, range truncated (zero outside).  The ring is split into disjoint
    rectangles, (top + bottom) = the training rows over the full outer Doppler width, and
    (left + right) = the guard rows over the training columns, so that only non-negative
    terms are ever added: float32 is exact to ~1e-7 relative even next to a 60 dB target
    (outer box minus guard box would cancel there)."""
    (g0, g1), (t0, t1) = guard, train
    o0, o1 = g0 + t0, g1 + t1
    n, rows, cols = p.shape
    ring = None
    dop = _WindowSums(_padded(p, 2, o1, wrap=True), 2)  # padded column d + o1 = column d
    if t0:  # top + bottom: outer-width Doppler sums, then two t0-row windows
        outer = dop(2 * o1 + 1, 0, cols)
        rng = _WindowSums(_padded(outer, 1, o0, wrap=False), 1)  # padded row k + o0 = row k
        ring = rng(t0, 0, rows)  # rows k - o0 .. k - g0 - 1
        ring += rng(t0, o0 + g0 + 1, rows)  # rows k + g0 + 1 .. k + o0
    if t1:  # left + right: t1-column windows, then the 2 g0 + 1 guard rows
        side = dop(t1, 0, cols)  # columns d - o1 .. d - g1 - 1
        side += dop(t1, o1 + g1 + 1, cols)  # columns d + g1 + 1 .. d + o1
        lr = _WindowSums(_padded(side, 1, g0, wrap=False), 1)(2 * g0 + 1, 0, rows)
        ring = lr if ring is None else np.add(ring, lr, out=ring)
    if ring is None:  # pragma: no cover - _check_window rejects t0 == t1 == 0
        raise ValueError("CFAR window has no training cells")
    return ring


def _ca_kernel() -> Any:
    """The compiled CA-CFAR kernel
    (:func:`radar_repr_ros.dsp.fused.kernels_cfar.ca_cfar_kernel`), or None without numba
    (then the numpy sliding sums below give the same numbers to float32 rounding: both add
    only non-negative terms)."""
    if not numba_available():
        return None
    from radar_repr_ros.dsp.fused.kernels_cfar import ca_cfar_kernel  # loads numba

    return ca_cfar_kernel


@lru_cache(maxsize=32)
def _ca_row_factors32(
    rows: int,
    cols: int,
    guard: tuple[int, int],
    train: tuple[int, int],
    pfa: float,
    num_looks: float,
) -> tuple[np.ndarray, np.ndarray]:
    """float32 (rows,) 1 / training-cell count and alpha of :func:`_ca_counts_alpha`, as the
    compiled kernel takes them."""
    counts, alpha = _ca_counts_alpha(rows, cols, guard, train, pfa, num_looks)
    return (1.0 / counts).astype(np.float32), alpha.astype(np.float32)


def _ca_numpy(
    p: np.ndarray,
    guard: tuple[int, int],
    train: tuple[int, int],
    counts: np.ndarray,
    alpha: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mask, threshold, noise)`` of power maps ``p`` (N, rows, cols) with numpy's sliding
    sums (the path without numba)."""
    noise = _ca_ring_sums(p, guard, train)
    noise *= (1.0 / counts).astype(np.float32)[None, :, None]
    thr = noise * alpha.astype(np.float32)[None, :, None]
    return p > thr, thr, noise


def ca_cfar_2d(
    power: np.ndarray,
    *,
    guard: tuple[int, int] = (2, 2),
    train: tuple[int, int] = (4, 4),
    pfa: float = 1e-4,
    num_looks: float = 1.0,
    engine: str = "auto",
) -> CfarResult:
    """2-D cell-averaging CFAR on a power map.

    Args:
        power: float ``(rows, cols)`` or ``(N, rows, cols)`` = (range, Doppler) power, >= 0.
        guard: guard cells on each side of the cell under test, (range, Doppler).
        train: training cells beyond the guard cells on each side, (range, Doppler).
        pfa: design probability of false alarm per cell (noise-only, independent cells).
        num_looks: Gamma shape of the noise power (1 = exponential/square-law).
        engine: "auto" (the compiled kernel where numba imports), "compiled" (ValueError
            without numba) or "numpy" (the sliding sums, the reference).

    Returns:
        :class:`CfarResult` ``(mask, threshold, noise)`` of the input's shape.

    The training sum covers disjoint rectangles of the ring with non-negative float32 terms
    only (no cancellation next to a strong target): in one compiled pass per map with numba
    (:mod:`radar_repr_ros.dsp.fused.kernels_cfar`), else by numpy's separable sliding sums
    (:func:`_ca_ring_sums`, O(log width) per cell); both agree to float32 rounding.
    """
    g, t = _check_window(guard, train)
    if engine not in ("auto", "compiled", "numpy"):
        raise ValueError(f"engine must be 'auto', 'compiled' or 'numpy', got {engine!r}")
    kernel = None if engine == "numpy" else _ca_kernel()
    if engine == "compiled" and kernel is None:
        raise ValueError("engine='compiled' needs numba, which does not import here")
    # the compiled kernel checks the values in its own (single) pass over the map
    p, batched = _as_power(power, check_values=kernel is None)
    n, rows, cols = p.shape
    o1 = g[1] + t[1]
    if 2 * o1 + 1 > cols:
        raise ValueError(f"CFAR Doppler window {2 * o1 + 1} is wider than the map ({cols})")
    if kernel is not None:  # compiled: one pass per map, the ring of row sums in L1
        inv_counts, alpha32 = _ca_row_factors32(rows, cols, g, t, float(pfa), float(num_looks))
        noise = np.empty_like(p)
        thr = np.empty_like(p)
        mask = np.empty(p.shape, dtype=bool)
        for i in range(n):
            total, negatives = kernel(
                p[i], g[0], g[1], t[0], t[1], inv_counts, alpha32, thr[i], noise[i], mask[i]
            )
            if not (np.isfinite(total) and negatives == 0):
                _check_power_values(p)  # raises the precise message
    else:
        counts, alpha = _ca_counts_alpha(rows, cols, g, t, float(pfa), float(num_looks))
        mask, thr, noise = _ca_numpy(p, g, t, counts, alpha)
    res = CfarResult(mask, thr, noise)
    return res if batched else CfarResult(*(a[0] for a in res))


def os_cfar_2d(
    power: np.ndarray,
    *,
    guard: tuple[int, int] = (2, 2),
    train: tuple[int, int] = (3, 3),
    rank_fraction: float = 0.75,
    pfa: float = 1e-4,
    num_looks: float = 1.0,
) -> CfarResult:
    """2-D ordered-statistic CFAR on a power map (same arguments as :func:`ca_cfar_2d`).

    ``rank_fraction``: the noise estimate is the ``k = round(rank_fraction * N)``-th smallest of
    the N training cells (k >= 1); robust to interfering targets in the training ring.
    """
    g, t = _check_window(guard, train)
    if not 0 < float(rank_fraction) <= 1:
        raise ValueError(f"rank_fraction must be in (0, 1], got {rank_fraction!r}")
    p, batched = _as_power(power)
    n, rows, cols = p.shape
    o0, o1 = g[0] + t[0], g[1] + t[1]
    if 2 * o1 + 1 > cols or 2 * o0 + 1 > rows:
        raise ValueError("CFAR window is larger than the map")
    foot = np.ones((2 * o0 + 1, 2 * o1 + 1), dtype=bool)
    foot[t[0] : t[0] + 2 * g[0] + 1, t[1] : t[1] + 2 * g[1] + 1] = False
    num_train = int(foot.sum())
    k = max(1, min(num_train, int(round(rank_fraction * num_train))))
    alpha = os_cfar_alpha(num_train, k, float(pfa), float(num_looks))
    from scipy import ndimage  # scipy submodules load on first use

    pd = _pad_doppler(p, o1)
    noise = np.empty_like(p)
    for i in range(n):  # rank_filter has no batch axis
        noise[i] = ndimage.rank_filter(pd[i], rank=k - 1, footprint=foot, mode="reflect")[
            :, o1 : o1 + cols
        ]
    thr = noise * np.float32(alpha)
    mask = p > thr
    res = CfarResult(mask, thr, noise)
    return res if batched else CfarResult(*(a[0] for a in res))


def _as_power(power: np.ndarray, check_values: bool = True) -> tuple[np.ndarray, bool]:
    if not isinstance(power, np.ndarray) or power.ndim not in (2, 3):
        shape = getattr(power, "shape", None)
        raise ValueError(
            f"power map must be a (rows, cols) or (N, rows, cols) ndarray, got "
            f"{type(power).__name__} with shape {shape}"
        )
    p, batched = validate_map(power, power.shape[-2:], "power map", check_values=False)
    if check_values:
        _check_power_values(p)
    return p, batched


def _check_power_values(p: np.ndarray) -> None:
    """NaN/Inf, then negative values: one clear ValueError each."""
    check_finite(p, "power map")
    if np.any(p < 0):
        raise ValueError("power map must be non-negative (square the amplitude map first)")


def detections_from_mask(
    mask: np.ndarray,
    power: np.ndarray,
    noise: np.ndarray,
    config: RadarConfig,
    *,
    ra_map: np.ndarray | None = None,
    local_max: bool = True,
) -> np.ndarray:
    """Detection list (``DETECTION_DTYPE``) from a CFAR mask on a (batch of) RD power map(s).

    Args:
        mask, power, noise: ``(rows, cols)`` or ``(N, rows, cols)`` range x Doppler arrays.
        config: gives the range/Doppler/angle axes.
        ra_map: optional Capon RA map ``(rows, A)`` or ``(N, rows, A)``; the angle of a
            detection is the argmax of its range row.  Without it angles are NaN / bin -1.
        local_max: keep only cells that are the maximum of their 3x3 neighbourhood (one
            detection per peak instead of the whole main lobe).
    """
    config = validate_config(config)
    m = np.asarray(mask, dtype=bool)
    p = np.asarray(power, dtype=np.float32)
    z = np.asarray(noise, dtype=np.float32)
    if m.ndim == 2:
        m, p, z = m[None], p[None], z[None]
    if local_max:
        from scipy import ndimage  # scipy submodules load on first use

        peak = ndimage.maximum_filter(p, size=(1, 3, 3), mode=("nearest", "nearest", "wrap"))
        m = m & (p >= peak)
    f, r, d = np.nonzero(m)
    out = np.zeros(f.size, dtype=DETECTION_DTYPE)
    out["frame"], out["range_bin"], out["doppler_bin"] = f, r, d
    out["range_m"] = config.range_bins_m[r]
    out["radial_velocity_mps"] = config.doppler_bins_mps[d]
    pw = p[f, r, d]
    out["power"] = pw
    with np.errstate(divide="ignore", invalid="ignore"):
        out["snr_db"] = 10.0 * np.log10(pw / np.maximum(z[f, r, d], np.finfo(np.float32).tiny))
    out["angle_bin"] = -1
    out["angle_rad"] = np.nan
    if ra_map is not None and f.size:
        ra = np.asarray(ra_map)
        if ra.ndim == 2:
            ra = ra[None]
        if ra.shape[0] != m.shape[0] or ra.shape[1] != m.shape[1]:
            raise ValueError(
                f"ra_map shape {np.shape(ra_map)} does not match the RD map "
                f"{np.shape(mask)} (same frames and range bins required)"
            )
        j = np.argmax(ra[f, r], axis=-1)
        out["angle_bin"] = j
        out["angle_rad"] = config.angle_bins_rad[j]
    return out


def _cfar_on_rd(
    rd: np.ndarray,
    config: RadarConfig,
    *,
    method: str,
    guard: tuple[int, int],
    train: tuple[int, int] | None,
    pfa: float,
    local_max: bool,
    rank_fraction: float,
) -> np.ndarray:
    """CFAR detections (angles not set) of RD amplitude maps ``rd`` (N, S, C) float32."""
    power = rd.astype(np.float32) ** 2
    looks = float(config.num_virtual)
    if method == "ca":
        res = ca_cfar_2d(power, guard=guard, train=train or (4, 4), pfa=pfa, num_looks=looks)
    elif method == "os":
        res = os_cfar_2d(
            power,
            guard=guard,
            train=train or (3, 3),
            pfa=pfa,
            num_looks=looks,
            rank_fraction=rank_fraction,
        )
    else:
        raise ValueError(f"method must be 'ca' or 'os', got {method!r}")
    return detections_from_mask(res.mask, power, res.noise, config, local_max=local_max)


def _set_angles(det: np.ndarray, capon_rows: np.ndarray, config: RadarConfig) -> None:
    """Angle of each detection = argmax of its Capon row ``capon_rows`` (D, A)."""
    j = np.argmax(capon_rows, axis=-1)
    det["angle_bin"] = j
    det["angle_rad"] = config.angle_bins_rad[j]


def detect_from_maps(
    rd_map: np.ndarray,
    config: RadarConfig,
    *,
    ra_map: np.ndarray | None = None,
    method: str = "ca",
    guard: tuple[int, int] = (2, 2),
    train: tuple[int, int] | None = None,
    pfa: float = 1e-4,
    local_max: bool = True,
    rank_fraction: float = 0.75,
) -> np.ndarray:
    """Detection list (``DETECTION_DTYPE``) from maps already computed.

    Args:
        rd_map: RD amplitude map ``(S, C)`` or ``(N, S, C)`` (as ``RadarDSP.maps`` gives it).
        config: gives the axes.
        ra_map: Capon RA map ``(S, A)`` or ``(N, S, A)`` of the same frames: a detection's
            angle is the argmax of its range row.  Without it angles are NaN / bin -1.
        method, guard, train, pfa, local_max, rank_fraction: as :func:`detect`.

    RD power = ``rd_map**2`` with ``num_looks = V``; CFAR; 3x3 local-maximum grouping
    (Doppler circular).
    """
    config = validate_config(config)
    rd, _ = validate_map(rd_map, (config.num_samples, config.num_chirps), "rd_map")
    det = _cfar_on_rd(
        rd,
        config,
        method=method,
        guard=guard,
        train=train,
        pfa=pfa,
        local_max=local_max,
        rank_fraction=rank_fraction,
    )
    if ra_map is not None:
        ra, _ = validate_map(ra_map, (config.num_samples, config.num_angle_bins), "ra_map")
        if ra.shape[0] != rd.shape[0]:
            raise ValueError("ra_map batch size does not match rd_map")
        if det.size:
            _set_angles(det, ra[det["frame"], det["range_bin"]], config)
    return det


def detect(
    cube: np.ndarray,
    config: RadarConfig,
    *,
    method: str = "ca",
    guard: tuple[int, int] = (2, 2),
    train: tuple[int, int] | None = None,
    pfa: float = 1e-4,
    local_max: bool = True,
    ra_map: np.ndarray | None = None,
    rank_fraction: float = 0.75,
    range_window: str | None = DEFAULT_WINDOW,
    doppler_window: str | None = DEFAULT_WINDOW,
    **capon_options: Any,
) -> np.ndarray:
    """Full detection chain of a cube ``(C, V, S)`` or ``(N, C, V, S)`` on the float64
    reference maps (:mod:`radar_repr_ros.dsp.reference`).

    RD power = (RD map)**2 with ``num_looks = V``; CFAR (``method`` "ca" or "os");
    3x3 local-maximum grouping; angle = argmax of the Capon spectrum at the detection's range
    bin (computed only for the detected range bins unless ``ra_map`` is given).
    Returns a ``DETECTION_DTYPE`` array (field ``frame`` = batch index).
    :meth:`radar_repr_ros.dsp.RadarDSP.detect` runs the same chain on its engine's maps.
    """
    options = check_capon_options(capon_options)
    y = range_fft(cube, config, window_name=range_window)
    if y.ndim == 3:
        y = y[None]
    rd = range_doppler_from_range_fft(y, config, doppler_window=doppler_window)
    det = detect_from_maps(
        rd,
        config,
        ra_map=ra_map,
        method=method,
        guard=guard,
        train=train,
        pfa=pfa,
        local_max=local_max,
        rank_fraction=rank_fraction,
    )
    if ra_map is None and det.size:  # Capon only at the detected range bins
        pairs, inv = np.unique(
            np.stack([det["frame"], det["range_bin"]], 1), axis=0, return_inverse=True
        )
        spec = capon_from_range_fft(y[pairs[:, 0], pairs[:, 1]], config, **options)
        _set_angles(det, spec[np.ravel(inv)], config)
    return det


def detections_to_pointcloud_fields(detections: np.ndarray) -> np.ndarray:
    """PointCloud2-ready float32 structured array (``POINTCLOUD_DTYPE``) in radar_link:
    ``x = r cos(theta)``, ``y = r sin(theta)``, ``z = 0``, ``velocity`` = radial velocity (m/s,
    positive = receding), ``snr`` in dB.  Detections without an angle are placed on boresight.
    """
    det = np.asarray(detections)
    if det.dtype.names is None or not {
        "range_m",
        "angle_rad",
        "radial_velocity_mps",
        "snr_db",
    } <= set(det.dtype.names):
        raise ValueError("detections must be a DETECTION_DTYPE structured array")
    theta = np.nan_to_num(det["angle_rad"].astype(np.float64), nan=0.0)
    r = det["range_m"].astype(np.float64)
    out = np.zeros(det.shape, dtype=POINTCLOUD_DTYPE)
    out["x"] = r * np.cos(theta)
    out["y"] = r * np.sin(theta)
    out["velocity"] = det["radial_velocity_mps"]
    out["snr"] = det["snr_db"]
    return out
