"""Evaluation figures: ground truth vs estimates over time (paper Fig. 6 / 7) and error histograms.

Figures come from :mod:`radar_repr_ros.plotting` (matplotlib's object API on the Agg canvas, no
pyplot state, matplotlib imported lazily), so this is safe inside a ROS node or a test process.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from radar_repr_ros.plotting import new_figure, save_figure


def _check_series(name: str, values: Any, n: int) -> np.ndarray:
    arr = np.asarray(values, float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _bin_edges(err: np.ndarray, bins: int, clip: float | None) -> np.ndarray:
    """Histogram edges that also work for a (near-)constant error, where numpy's auto range
    fails."""
    if clip is not None:
        return np.linspace(-clip, clip, bins + 1)
    lo, hi = float(err.min()), float(err.max())
    if hi - lo <= 1e-9 * max(1.0, abs(lo), abs(hi)):
        centre = 0.5 * (lo + hi)
        half = max(1e-3, 0.05 * abs(centre))
        lo, hi = centre - half, centre + half
    return np.linspace(lo, hi, bins + 1)


def plot_task_traces(
    times: Any,
    truth: Any,
    estimates: Mapping[str, Any],
    path_png: str,
    title: str = "",
    unit: str = "",
    mask: Any = None,
    quantity: str = "",
) -> str:
    """Ground truth (black) and each method's estimate over time, one PNG.

    The y axis is labelled ``quantity [unit]`` (``quantity`` defaults to ``title``).

    ``times`` (F,) s (e.g. frame stamps relative to the first), ``truth`` (F,), ``estimates``
    ``{method: (F,)}``; ``mask`` (bool (F,)) hides frames without valid ground truth (NaN values
    are not drawn either, so gaps stay visible).  Returns ``path_png``.
    """
    t = np.asarray(times, float)
    if t.ndim != 1:
        raise ValueError(f"times must be 1-D, got shape {t.shape}")
    n = t.shape[0]
    gt = _check_series("truth", truth, n)
    keep = np.ones(n, bool) if mask is None else np.asarray(mask, bool)
    if keep.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {keep.shape}")
    fig = new_figure(9.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, np.where(keep, gt, np.nan), color="black", lw=2.0, label="ground truth")
    for name, est in estimates.items():
        e = _check_series(f"estimate {name!r}", est, n)
        ax.plot(t, np.where(keep, e, np.nan), lw=1.0, marker=".", ms=3, label=str(name))
    ax.set_xlabel("time [s]")
    label = quantity or title
    ax.set_ylabel(f"{label} [{unit}]" if unit else label)
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path_png)


def plot_error_histograms(
    truth: Any,
    estimates: Mapping[str, Any],
    path_png: str,
    title: str = "",
    unit: str = "",
    mask: Any = None,
    bins: int = 50,
    clip: float | None = None,
) -> str:
    """Histogram of the signed error ``estimate - truth`` per method, one panel each, one PNG.

    ``mask`` selects frames (valid ground truth / test split); NaN estimates (misses) are left
    out and counted in the panel title.  ``clip`` (task unit) limits the x range to
    ``[-clip, clip]`` with the outliers piled in the end bins.  Returns ``path_png``.
    """
    if not (isinstance(bins, (int, np.integer)) and bins > 0):
        raise ValueError(f"bins must be a positive integer, got {bins!r}")
    if clip is not None and not (clip > 0 and np.isfinite(clip)):
        raise ValueError(f"clip must be a positive finite number, got {clip!r}")
    gt = np.asarray(truth, float)
    if gt.ndim != 1:
        raise ValueError(f"truth must be 1-D, got shape {gt.shape}")
    n = gt.shape[0]
    keep = np.isfinite(gt) if mask is None else (np.asarray(mask, bool) & np.isfinite(gt))
    if keep.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {keep.shape}")
    names = list(estimates)
    fig = new_figure(4.0 * max(1, len(names)), 3.2)
    for i, name in enumerate(names):
        e = _check_series(f"estimate {name!r}", estimates[name], n)
        ok = keep & np.isfinite(e)
        err = e[ok] - gt[ok]
        misses = int(np.count_nonzero(keep & ~np.isfinite(e)))
        if clip is not None:
            err = np.clip(err, -clip, clip)
        ax = fig.add_subplot(1, max(1, len(names)), i + 1)
        if err.size:
            ax.hist(err, bins=_bin_edges(err, bins, clip).tolist(), color="tab:blue", alpha=0.8)
            ax.axvline(float(np.median(err)), color="tab:red", lw=1.0, label="median")
        ax.axvline(0.0, color="black", lw=0.8)
        ax.set_title(f"{name} (n={err.size}, misses={misses})", fontsize=9)
        ax.set_xlabel(f"error [{unit}]" if unit else "error")
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path_png)


def plot_maps(rd: Any, ra: Any, config, path_png: str, title: str = "") -> str:
    """One frame's RD and Capon RA maps in dB (paper Fig. 1 c/d), axes in m, m/s and degrees."""
    rd_db = 20 * np.log10(np.maximum(np.asarray(rd, float), 1e-6))
    ra_db = 10 * np.log10(np.maximum(np.asarray(ra, float), 1e-12))
    r = config.range_bins_m
    v = config.doppler_bins_mps
    a = np.degrees(config.angle_bins_rad)
    fig = new_figure(10, 4.2)
    for ax, img, x, xlabel, name in (
        (fig.add_subplot(1, 2, 1), rd_db, v, "radial velocity [m/s]", "range-Doppler [dB]"),
        (
            fig.add_subplot(1, 2, 2),
            ra_db,
            a,
            "azimuth [deg] (+ = left)",
            "range-azimuth, Capon [dB]",
        ),
    ):
        lo = np.percentile(img, 50)
        im = ax.imshow(
            img,
            origin="lower",
            aspect="auto",
            extent=(x[0], x[-1], r[0], r[-1]),
            vmin=lo,
            vmax=img.max(),
            cmap="viridis",
        )
        ax.set_xlabel(xlabel)
        ax.set_ylabel("range [m]")
        ax.set_title(name)
        fig.colorbar(im, ax=ax)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path_png)
