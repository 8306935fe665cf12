"""RD map: plain-numpy reference, point-target placement, batching, shared path."""
import math

import numpy as np
import pytest

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import (range_doppler_azimuth_maps, range_doppler_map, range_fft,
                                window)

CFG = RadarConfig()
BACKENDS = ["numpy", "torch"]  # conftest-free: torch is a core dependency of the package


def point_cube(cfg, targets, noise=0.0, seed=0):
    """Independent synthesis: A exp(j(2 pi fb t + 2 pi fD t_chirp - pi v sin(theta)))."""
    c, nv, s = cfg.cube_shape
    t = np.arange(s) / cfg.sample_rate_hz
    tx = np.arange(nv) // cfg.num_rx
    m = np.arange(c)
    t_slow = (m[:, None] * cfg.num_tx + tx[None, :]) * (cfg.idle_time_s + cfg.ramp_end_time_s)
    cube = np.zeros((c, nv, s), complex)
    for r, v, th, a in targets:
        fb = 2 * cfg.slope_hz_per_s * r / 299_792_458.0
        fd = 2 * v / cfg.wavelength_m
        slow = np.exp(1j * (2 * np.pi * fd * t_slow - np.pi * np.arange(nv)[None, :] * math.sin(th)))
        cube += a * slow[:, :, None] * np.exp(2j * np.pi * fb * t)[None, None, :]
    if noise:
        rng = np.random.default_rng(seed)
        cube += noise * (rng.standard_normal(cube.shape) + 1j * rng.standard_normal(cube.shape)) / math.sqrt(2)
    return cube.astype(np.complex64)


def reference_rd(cube):
    """Plain numpy: Hann (periodic, unit sum) windows, FFT over samples then chirps, fftshift
    over Doppler, mean |.| over antennas, transposed to (range, Doppler)."""
    c, nv, s = cube.shape
    ws = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(s) / s)
    wc = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(c) / c)
    ws, wc = ws / ws.sum(), wc / wc.sum()
    x = cube.astype(np.complex128) * ws[None, None, :] * wc[:, None, None]
    spec = np.fft.fftshift(np.fft.fft(np.fft.fft(x, axis=2), axis=0), axes=0)
    return np.abs(spec).mean(axis=1).T


def test_window_is_unit_sum_periodic_hann():
    w = window("hann", 256)
    assert w.dtype == np.float32 and abs(w.sum() - 1) < 1e-6
    ref = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(256) / 256)
    np.testing.assert_allclose(w, ref / ref.sum(), rtol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rd_matches_numpy_reference(backend):
    rng = np.random.default_rng(1)
    cube = (rng.standard_normal(CFG.cube_shape) + 1j * rng.standard_normal(CFG.cube_shape)).astype(np.complex64)
    cube += point_cube(CFG, [(3.0, 1.0, 0.3, 5.0)])
    rd = range_doppler_map(cube, CFG, backend=backend)
    assert rd.shape == (256, 128) and rd.dtype == np.float32
    ref = reference_rd(cube)
    np.testing.assert_allclose(rd, ref, rtol=2e-4, atol=2e-5 * ref.max())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("r,v", [(1.0, 0.0), (2.5, 1.2), (7.3, -3.0), (12.0, 4.0), (0.6, -0.5)])
def test_point_target_lands_on_its_bins(r, v, backend):
    cube = point_cube(CFG, [(r, v, 0.2, 10.0)], noise=0.1)
    rd = range_doppler_map(cube, CFG, backend=backend)
    k, d = np.unravel_index(np.argmax(rd), rd.shape)
    assert k == round(r / CFG.range_resolution_m)
    assert d == CFG.num_chirps // 2 + round(v / CFG.velocity_resolution_mps)
    assert abs(CFG.doppler_bins_mps[d] - v) <= CFG.velocity_resolution_mps
    # unit coherent gain: a tone of amplitude 10 on a bin centre gives ~10
    on_bin = point_cube(CFG, [(40 * CFG.range_resolution_m, 0.0, 0.0, 10.0)])
    assert abs(range_doppler_map(on_bin, CFG, backend=backend)[40, 64] - 10.0) < 1e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_batched_equals_single_and_shared_path(backend):
    rng = np.random.default_rng(2)
    batch = (rng.standard_normal((3, *CFG.cube_shape)) + 1j * rng.standard_normal((3, *CFG.cube_shape))).astype(np.complex64)
    rd_b = range_doppler_map(batch, CFG, backend=backend)
    assert rd_b.shape == (3, 256, 128)
    for i in range(3):
        np.testing.assert_allclose(rd_b[i], range_doppler_map(batch[i], CFG, backend=backend),
                                   rtol=1e-6)
    rd_s, ra_s = range_doppler_azimuth_maps(batch, CFG, backend=backend)
    np.testing.assert_allclose(rd_s, rd_b, rtol=1e-4, atol=1e-6 * rd_b.max())
    assert ra_s.shape == (3, 256, 128) and ra_s.dtype == np.float32


@pytest.mark.parametrize("backend", BACKENDS)
def test_range_fft_layout_and_scale(backend):
    cube = point_cube(CFG, [(30 * CFG.range_resolution_m, 0.0, 0.0, 2.0)])
    y = range_fft(cube, CFG, backend=backend)
    assert y.flags.c_contiguous
    assert y.shape == (256, 8, 128) and y.dtype == np.complex64
    np.testing.assert_allclose(np.abs(y[30]), 2.0, rtol=1e-4)
    np.testing.assert_allclose(y[:, 3, 5], np.fft.fft(cube[5, 3] * window("hann", 256)), rtol=1e-4,
                               atol=1e-5)
