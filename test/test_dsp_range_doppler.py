"""RD map: plain-numpy reference, point-target placement, batching, shared path, on every
engine (the float64 reference and the fused float32 engine with each FFT backend)."""

import numpy as np
import pytest
from helpers.cubes import point_cube, reference_rd
from helpers.dsp_engines import ENGINE_KINDS, make_dsp

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import range_doppler_map, range_fft, window

CFG = RadarConfig()


def test_window_is_unit_sum_periodic_hann():
    w = window("hann", 256)
    assert w.dtype == np.float32 and abs(w.sum() - 1) < 1e-6
    ref = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(256) / 256)
    np.testing.assert_allclose(w, ref / ref.sum(), rtol=1e-5)


@pytest.mark.parametrize("kind", ENGINE_KINDS)
def test_rd_matches_plain_numpy(kind):
    rng = np.random.default_rng(1)
    shape = CFG.cube_shape
    cube = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64)
    cube += point_cube(CFG, [(3.0, 1.0, 0.3, 5.0)])
    rd = make_dsp(kind, CFG).rd(cube)
    assert rd.shape == (256, 128) and rd.dtype == np.float32
    ref = reference_rd(cube)
    # the reference computes in float64 from float32 windows: float32 rounding of the map;
    # the fused engine adds float32 arithmetic
    tol = 1e-6 if kind == "reference" else 2e-4
    np.testing.assert_allclose(rd, ref, rtol=tol, atol=tol * 0.1 * ref.max())


def test_module_function_is_the_reference():
    cube = point_cube(CFG, [(2.0, -1.0, 0.1, 3.0)], noise=0.05)
    np.testing.assert_array_equal(
        range_doppler_map(cube, CFG), make_dsp("reference", CFG).rd(cube)
    )


@pytest.mark.parametrize("kind", ENGINE_KINDS)
@pytest.mark.parametrize("r,v", [(1.0, 0.0), (2.5, 1.2), (7.3, -3.0), (12.0, 4.0), (0.6, -0.5)])
def test_point_target_lands_on_its_bins(r, v, kind):
    dsp = make_dsp(kind, CFG)
    cube = point_cube(CFG, [(r, v, 0.2, 10.0)], noise=0.1)
    rd = dsp.rd(cube)
    k, d = np.unravel_index(np.argmax(rd), rd.shape)
    assert k == round(r / CFG.range_resolution_m)
    assert d == CFG.num_chirps // 2 + round(v / CFG.velocity_resolution_mps)
    assert abs(CFG.doppler_bins_mps[d] - v) <= CFG.velocity_resolution_mps
    # unit coherent gain: a tone of amplitude 10 on a bin centre gives ~10
    on_bin = point_cube(CFG, [(40 * CFG.range_resolution_m, 0.0, 0.0, 10.0)])
    assert abs(dsp.rd(on_bin)[40, 64] - 10.0) < 1e-3


@pytest.mark.parametrize("kind", ENGINE_KINDS)
def test_batched_equals_single_and_shared_path(kind):
    dsp = make_dsp(kind, CFG)
    rng = np.random.default_rng(2)
    shape = (3, *CFG.cube_shape)
    batch = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64)
    rd_b = dsp.rd(batch)
    assert rd_b.shape == (3, 256, 128)
    for i in range(3):
        np.testing.assert_array_equal(rd_b[i], dsp.rd(batch[i]))
    rd_s, ra_s = dsp.maps(batch)
    np.testing.assert_array_equal(rd_s, rd_b)  # the RD of maps() is the RD of rd()
    assert ra_s.shape == (3, 256, 128) and ra_s.dtype == np.float32


def test_range_fft_layout_and_scale():
    cube = point_cube(CFG, [(30 * CFG.range_resolution_m, 0.0, 0.0, 2.0)])
    y = range_fft(cube, CFG)
    assert y.flags.c_contiguous
    assert y.shape == (256, 8, 128) and y.dtype == np.complex128
    np.testing.assert_allclose(np.abs(y[30]), 2.0, rtol=1e-5)
    np.testing.assert_allclose(
        y[:, 3, 5],
        np.fft.fft(cube[5, 3].astype(np.complex128) * window("hann", 256, np.float64)),
        rtol=1e-12,
        atol=1e-12,
    )
