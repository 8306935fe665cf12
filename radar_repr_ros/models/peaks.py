"""Does a VAE keep the corner reflector?  Reconstruction peak figures on target frames.

For each frame of a target bag: the cell of the largest value of the scaled RA map beyond the
range gate (what the classical estimator reads), and the same for the VAE's reconstruction of
it from the posterior mean.  A frame is a *hit* when the two cells lie within ``range_tol``
range bins and ``angle_tol`` angle bins of each other.  Also: the input and the reconstruction
at the input's peak cell, and the map's median (the floor), so a peak that is "found" only
because the reconstruction is flat shows up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# the one 1-range-bin / 2-angle-bin test, shared with the heads' visibility rule
from radar_repr_ros.tasks.visibility import cells_within


@dataclass
class PeakFigures:
    frames: int
    hit_rate: float  #: share of frames whose reconstruction's peak lands near the input's
    peak_input: float  #: median over frames of the input at its peak cell (0..1 scale)
    peak_recon: float  #: median of the reconstruction at that cell
    floor: float  #: median over frames of the input map's median

    def as_dict(self) -> dict:
        return self.__dict__.copy()


def peak_cells(maps: np.ndarray, first_bin: int) -> np.ndarray:
    """(N, 2) (range bin, angle bin) of the largest value of each map (N, R, A) at range bins
    >= ``first_bin``."""
    sub = maps[:, first_bin:, :]
    flat = sub.reshape(len(sub), -1).argmax(1)
    r, a = np.unravel_index(flat, sub.shape[1:])
    return np.stack([r + first_bin, a], axis=1)


def keypoint_cells(latents: np.ndarray, keypoints: int, map_shape: tuple[int, int]) -> np.ndarray:
    """(N, 2) fractional (range bin, angle bin) of the first keypoint of latent means (N, L)
    from an encoder with ``keypoints`` keypoints (the last 2K means, each normalised so that
    bin ``i`` of ``n`` is ``-1 + 2 i / (n - 1)``: radar_repr_ros.models.networks)."""
    z = np.asarray(latents, np.float64)
    r_bins, a_bins = map_shape
    start = z.shape[1] - 2 * keypoints
    first = z[:, start : start + 2]
    return (first + 1) / 2 * (np.array([r_bins, a_bins]) - 1)


def peak_figures(
    inputs: np.ndarray,
    recons: np.ndarray,
    first_bin: int,
    range_tol: int = 1,
    angle_tol: int = 2,
) -> PeakFigures:
    """:class:`PeakFigures` of scaled maps ``inputs`` and their reconstructions ``recons``
    (both (N, R, A) in 0..1)."""
    if inputs.shape != recons.shape or inputs.ndim != 3:
        raise ValueError(f"inputs {inputs.shape} and reconstructions {recons.shape} differ")
    pi, pr = peak_cells(inputs, first_bin), peak_cells(recons, first_bin)
    hit = cells_within(pr, pi, range_tol, angle_tol)
    idx = np.arange(len(inputs))
    return PeakFigures(
        frames=len(inputs),
        hit_rate=float(hit.mean()) if len(hit) else float("nan"),
        peak_input=float(np.median(inputs[idx, pi[:, 0], pi[:, 1]])),
        peak_recon=float(np.median(recons[idx, pi[:, 0], pi[:, 1]])),
        floor=float(np.median(np.median(inputs.reshape(len(inputs), -1), axis=1))),
    )
