"""The paper's classical radar-processing baselines (section V-A), on RD / RA maps.  Pure numpy.

Maps are real, float (float32 on the wire), shape ``(..., R, C)`` with ``R = config.num_samples``
range bins (bin k at ``k * range_resolution_m``) and ``C = config.num_chirps`` fftshifted
Doppler bins (RD, ``config.doppler_bins_mps``, positive = receding) or
``C = config.num_angle_bins`` azimuth bins (RA, ``config.angle_bins_rad``, positive = left).
Batched: ``(N, R, C)`` maps give ``(N,)`` estimates; a single ``(R, C)`` map gives a 0-d array.

* (i) distance to wall: range of the highest peak of the RA map;
* (ii) forward velocity: ``-(radial velocity)`` of the highest peak of the RD map.  A static wall
  ahead approaches the drone at its forward speed, so its radial velocity is negative;
* (iii) target distance: range of the highest RA peak within the target window (0-5 m);
* (iv) target angle: azimuth bin of that same peak.

Range gate: every search ignores range bins below ``min_range_m`` (default 0.3 m), which hold the
TX-RX self-leakage, the DC / IF high-pass residue and the propeller returns, and (for the target
window, and optionally for the others) bins beyond ``max_range_m``.  A bin is kept when
``min_range_m <= range_bins_m[k] <= max_range_m``.  The same gate is used by all four.

The peak is the arg-max of the gated map (first occurrence on ties), so its location does not
depend on whether the map is linear or in dB.  A gated map with no finite contrast (constant) has
no peak: its estimate is NaN (a miss).  ``subbin=True`` (default OFF; the paper uses the bin
centre) refines the estimated coordinate by a 3-point parabola on the map values around the
peak, clipped to +-0.5 bin (skipped at the window edges); this one IS scale dependent (apply it
to dB maps for a Gaussian-like peak fit).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

DEFAULT_MIN_RANGE_M = 0.3
TARGET_MAX_RANGE_M = 5.0


def _check_maps(maps: Any, config: RadarConfig, kind: str) -> np.ndarray:
    arr = np.asarray(maps)
    if np.iscomplexobj(arr):
        raise ValueError(
            f"{kind} maps must be real (magnitude or dB), got complex dtype {arr.dtype}"
        )
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{kind} maps must be numeric, got dtype {arr.dtype}")
    cols = config.num_chirps if kind == "RD" else config.num_angle_bins
    expected = (config.num_samples, cols)
    if arr.ndim not in (2, 3) or arr.shape[-2:] != expected:
        raise ValueError(
            f"{kind} maps must have shape (N, {expected[0]}, {expected[1]}) or"
            f" ({expected[0]}, {expected[1]}) for this RadarConfig (range bins x"
            f" {'Doppler' if kind == 'RD' else 'angle'} bins), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{kind} maps contain {bad} non-finite value(s) (NaN/inf)")
    return arr


def range_gate(
    config: RadarConfig, min_range_m: float = DEFAULT_MIN_RANGE_M, max_range_m: float | None = None
) -> np.ndarray:
    """Bool mask over the range bins (num_samples,): ``min_range_m <= r <= max_range_m``.

    With complex I/Q sampling the bins just below ``max_range_m`` of the config hold the
    negative beat frequencies, where the DC / TX-RX leakage main lobe wraps round (and the
    propellers' micro-Doppler folds). So the gate is symmetric about DC: it also drops the top
    bins within ``min_range_m`` of the end of the range axis (bin ``N - k`` is frequency
    ``-k``)."""
    if not (np.isfinite(min_range_m) and min_range_m >= 0):
        raise ValueError(f"min_range_m must be a finite number >= 0, got {min_range_m!r}")
    if max_range_m is not None and not (max_range_m > min_range_m):
        raise ValueError(
            f"max_range_m ({max_range_m!r}) must exceed min_range_m ({min_range_m!r})"
        )
    r = config.range_bins_m
    gate = r >= min_range_m
    # bin N - k is the beat frequency -k: mirror the near-range gate onto the top of the axis
    gate &= (len(r) * config.range_resolution_m - r) >= min_range_m
    if max_range_m is not None:
        gate &= r <= max_range_m
    if not gate.any():
        raise ValueError(
            f"range gate [{min_range_m}, {max_range_m}] m keeps no range bin"
            f" (bins span 0..{r[-1]:.2f} m)"
        )
    return gate


def _parabolic_offset(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Vertex offset (bins, in [-0.5, 0.5]) of the parabola through three samples."""
    denom = left - 2.0 * centre + right
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(denom < 0, 0.5 * (left - right) / np.where(denom < 0, denom, -1.0), 0.0)
    return np.clip(delta, -0.5, 0.5)


def peak_bins(
    maps: Any,
    config: RadarConfig,
    kind: str,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float | None = None,
    subbin: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Highest gated peak of each map.

    ``kind`` "RD" or "RA".  Returns ``(range_pos, col_pos, found)``, each of shape
    ``maps.shape[:-2]``: the (possibly fractional with ``subbin``) range-bin and column-bin
    coordinates of the peak, as floats, and a bool "a peak exists" (False for a constant gated map;
    the coordinates are NaN there).
    """
    if kind not in ("RD", "RA"):
        raise ValueError(f"kind must be 'RD' or 'RA', got {kind!r}")
    arr = _check_maps(maps, config, kind)
    gate = range_gate(config, min_range_m, max_range_m)
    lead = arr.shape[:-2]
    a = arr.reshape((-1,) + arr.shape[-2:])  # native dtype: no copy of a large batch
    lo, hi = int(np.argmax(gate)), int(len(gate) - np.argmax(gate[::-1]))  # contiguous gate
    sub = a[:, lo:hi, :]
    n, nr, nc = sub.shape
    flat = sub.reshape(n, -1)
    idx = np.argmax(flat, axis=1)
    found = flat.max(axis=1) > flat.min(axis=1)
    ri, ci = np.divmod(idx, nc)
    rpos = (ri + lo).astype(float)
    cpos = ci.astype(float)
    if subbin:
        b = np.arange(n)
        centre = sub[b, ri, ci].astype(float)
        r_ok = (ri > 0) & (ri < nr - 1)
        rl = sub[b, np.clip(ri - 1, 0, nr - 1), ci].astype(float)
        rr = sub[b, np.clip(ri + 1, 0, nr - 1), ci].astype(float)
        rpos = rpos + np.where(r_ok, _parabolic_offset(rl, centre, rr), 0.0)
        c_ok = (ci > 0) & (ci < nc - 1)
        cl = sub[b, ri, np.clip(ci - 1, 0, nc - 1)].astype(float)
        cr = sub[b, ri, np.clip(ci + 1, 0, nc - 1)].astype(float)
        cpos = cpos + np.where(c_ok, _parabolic_offset(cl, centre, cr), 0.0)
    rpos = np.where(found, rpos, np.nan)
    cpos = np.where(found, cpos, np.nan)
    return rpos.reshape(lead), cpos.reshape(lead), found.reshape(lead)


def _bins_to_value(pos: np.ndarray, step: float, centre_bin: float) -> np.ndarray:
    """Uniform axis value of (fractional) bin positions: (pos - centre_bin) * step."""
    return (pos - centre_bin) * step


def wall_distance(
    ra_maps: Any,
    config: RadarConfig,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float | None = None,
    subbin: bool = False,
) -> np.ndarray:
    """(i) Range (m) of the highest gated peak of each RA map: ``range_bin *
    range_resolution_m``."""
    rpos, _c, _f = peak_bins(ra_maps, config, "RA", min_range_m, max_range_m, subbin)
    return _bins_to_value(rpos, config.range_resolution_m, 0.0)


def forward_velocity(
    rd_maps: Any,
    config: RadarConfig,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float | None = None,
    subbin: bool = False,
) -> np.ndarray:
    """(ii) Forward velocity (m/s) = -(radial velocity of the highest gated RD peak).

    Doppler bin j has radial velocity ``(j - num_chirps // 2) * velocity_resolution_mps``
    (``config.doppler_bins_mps``); e.g. a peak at bin 64 + 10 gives ``-10 * dv``.
    """
    _r, cpos, _f = peak_bins(rd_maps, config, "RD", min_range_m, max_range_m, subbin)
    radial = _bins_to_value(cpos, config.velocity_resolution_mps, config.num_chirps // 2)
    return -radial


def target_peak(
    ra_maps: Any,
    config: RadarConfig,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float = TARGET_MAX_RANGE_M,
    subbin: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """(iii) + (iv): range (m) and azimuth (rad, positive left) of the highest RA peak in
    ``[min_range_m, max_range_m]`` (0.3-5 m by default)."""
    rpos, cpos, _f = peak_bins(ra_maps, config, "RA", min_range_m, max_range_m, subbin)
    dist = _bins_to_value(rpos, config.range_resolution_m, 0.0)
    angle = _bins_to_value(cpos, np.pi / config.num_angle_bins, config.num_angle_bins // 2)
    return dist, angle


def target_distance(
    ra_maps: Any,
    config: RadarConfig,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float = TARGET_MAX_RANGE_M,
    subbin: bool = False,
) -> np.ndarray:
    """(iii) Range (m) of the highest RA peak within the target window."""
    return target_peak(ra_maps, config, min_range_m, max_range_m, subbin)[0]


def target_angle(
    ra_maps: Any,
    config: RadarConfig,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    max_range_m: float = TARGET_MAX_RANGE_M,
    subbin: bool = False,
) -> np.ndarray:
    """(iv) Azimuth (rad, ``config.angle_bins_rad``, positive left) of that same peak."""
    return target_peak(ra_maps, config, min_range_m, max_range_m, subbin)[1]


def classical_baselines(
    config: RadarConfig,
    rd_maps: Any = None,
    ra_maps: Any = None,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    target_max_range_m: float = TARGET_MAX_RANGE_M,
    subbin: bool = False,
) -> dict[str, np.ndarray]:
    """All four baselines at once, keyed like the ground truth (``distance``, ``velocity``,
    ``target_distance``, ``target_angle``); tasks whose map is not given are left out."""
    out: dict[str, np.ndarray] = {}
    if ra_maps is not None:
        out["distance"] = wall_distance(ra_maps, config, min_range_m, None, subbin)
        out["target_distance"], out["target_angle"] = target_peak(
            ra_maps, config, min_range_m, target_max_range_m, subbin
        )
    if rd_maps is not None:
        out["velocity"] = forward_velocity(rd_maps, config, min_range_m, None, subbin)
    return out
