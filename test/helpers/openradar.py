"""OpenRadar's Capon (``mmwave.dsp.angle_estimation.aoa_capon``) as a reference.

The ``openradar`` fixture (in ``conftest.py``) applies the ``np.complex`` shim and returns
:func:`openradar_capon` for the default config; tests that call it carry
:data:`OPENRADAR_MATRIX`.  (Copied from ``test_dsp_capon.py``.)
"""

from __future__ import annotations

import numpy as np
import pytest

# OpenRadar's aoa_capon builds np.matrix objects: numpy warns on each; not ours, ignore only that.
OPENRADAR_MATRIX = pytest.mark.filterwarnings(
    "ignore:the matrix subclass is not the recommended way:PendingDeprecationWarning"
)


def openradar_capon(cfg):
    """``capon(y)``: OpenRadar's Capon spectrum of our range FFT ``y`` (S, V, C), per range bin,
    on our angle grid (checked against ``cfg.angle_bins_rad`` and our steering matrix).

    Needs the ``np.complex`` shim (removed in numpy 1.24) while it runs; skips the test when
    OpenRadar is not installed."""
    from radar_repr_ros.dsp import steering_matrix

    ae = pytest.importorskip("mmwave.dsp.angle_estimation")
    # OpenRadar grid: -90 deg + k * 180/128 deg, k = 0..128; its first 128 angles are ours
    # ((j - 64) * pi / 128), and its steering exp(-1j*pi*v*sin(theta)) is our convention.
    _, steer = ae.gen_steering_vec(90, 180.0 / cfg.num_angle_bins, cfg.num_virtual)
    steer = steer[: cfg.num_angle_bins]
    grid = np.deg2rad(-90 + np.arange(cfg.num_angle_bins) * 180.0 / cfg.num_angle_bins)
    np.testing.assert_allclose(grid, cfg.angle_bins_rad, atol=1e-12)
    np.testing.assert_allclose(steer, steering_matrix(cfg), atol=1e-6)

    def capon(y):  # y: our range FFT (S, V, C); OpenRadar wants (V, chirps) per range bin
        return np.stack(
            [
                ae.aoa_capon(
                    y[k].astype(np.complex128), steer.astype(np.complex128), magnitude=True
                )[0]
                for k in range(y.shape[0])
            ]
        )

    return capon
