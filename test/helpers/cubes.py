"""Independent references for the DSP tests: point-target cubes and the plain-numpy RD map.

(Copied from ``test_dsp_range_doppler.py``, whose DSP tests import them from here.)
"""

from __future__ import annotations

import math

import numpy as np


def point_cube(cfg, targets, noise=0.0, seed=0):
    """Independent synthesis: A exp(j(2 pi fb t + 2 pi fD t_chirp - pi v sin(theta))).

    ``targets`` is a list of ``(range m, radial velocity m/s, azimuth rad, amplitude)``;
    ``noise`` the std of complex white noise.  Returns (C, V, S) complex64."""
    c, nv, s = cfg.cube_shape
    t = np.arange(s) / cfg.sample_rate_hz
    tx = np.arange(nv) // cfg.num_rx
    m = np.arange(c)
    t_slow = (m[:, None] * cfg.num_tx + tx[None, :]) * (cfg.idle_time_s + cfg.ramp_end_time_s)
    cube = np.zeros((c, nv, s), complex)
    for r, v, th, a in targets:
        fb = 2 * cfg.slope_hz_per_s * r / 299_792_458.0
        fd = 2 * v / cfg.wavelength_m
        slow = np.exp(
            1j * (2 * np.pi * fd * t_slow - np.pi * np.arange(nv)[None, :] * math.sin(th))
        )
        cube += a * slow[:, :, None] * np.exp(2j * np.pi * fb * t)[None, None, :]
    if noise:
        rng = np.random.default_rng(seed)
        cube += (
            noise
            * (rng.standard_normal(cube.shape) + 1j * rng.standard_normal(cube.shape))
            / math.sqrt(2)
        )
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
