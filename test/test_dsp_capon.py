"""Capon RA map: agreement with OpenRadar's aoa_capon, angle placement, options."""
import math

import numpy as np
import pytest

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import (capon_from_range_fft, estimate_tx_doppler_phase,
                                range_azimuth_map, range_fft, steering_matrix)
from test_dsp_range_doppler import point_cube

CFG = RadarConfig()
BACKENDS = ["numpy", "torch"]
# OpenRadar's aoa_capon builds np.matrix objects: numpy warns on each; not ours, ignore only that.
OPENRADAR_MATRIX = pytest.mark.filterwarnings(
    "ignore:the matrix subclass is not the recommended way:PendingDeprecationWarning")


@pytest.fixture
def openradar(monkeypatch):
    """OpenRadar with the np.complex shim (removed in numpy 1.24), for this test only."""
    monkeypatch.setattr(np, "complex", complex, raising=False)
    ae = pytest.importorskip("mmwave.dsp.angle_estimation")
    # OpenRadar grid: -90 deg + k * 180/128 deg, k = 0..128; its first 128 angles are ours
    # ((j - 64) * pi / 128), and its steering exp(-1j*pi*v*sin(theta)) is our convention.
    _, steer = ae.gen_steering_vec(90, 180.0 / CFG.num_angle_bins, CFG.num_virtual)
    steer = steer[:CFG.num_angle_bins]
    grid = np.deg2rad(-90 + np.arange(CFG.num_angle_bins) * 180.0 / CFG.num_angle_bins)
    np.testing.assert_allclose(grid, CFG.angle_bins_rad, atol=1e-12)
    np.testing.assert_allclose(steer, steering_matrix(CFG), atol=1e-6)

    def capon(y):  # y: our range FFT (S, V, C); OpenRadar wants (V, chirps) per range bin
        return np.stack([ae.aoa_capon(y[k].astype(np.complex128), steer.astype(np.complex128),
                                      magnitude=True)[0] for k in range(y.shape[0])])
    return capon


def _scenes():
    rng = np.random.default_rng(5)
    yield "random", (rng.standard_normal(CFG.cube_shape) + 1j * rng.standard_normal(CFG.cube_shape)).astype(np.complex64)
    yield "points", point_cube(CFG, [(2.0, 0.0, 0.4, 30.0), (5.0, 1.0, -0.7, 10.0),
                                     (5.0, -2.0, 0.1, 8.0), (9.0, 0.5, 1.2, 20.0)], noise=1.0, seed=1)
    yield "strong", point_cube(CFG, [(3.0, 0.3, -0.2, 300.0), (3.3, 0.0, 0.5, 100.0)], noise=0.5, seed=2)


@OPENRADAR_MATRIX
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name,cube", list(_scenes()), ids=lambda v: v if isinstance(v, str) else "")
def test_matches_openradar_aoa_capon(openradar, name, cube, backend):
    ours = range_azimuth_map(cube, CFG, forward_backward=True, diagonal_loading=0.0,
                             backend=backend)
    # OpenRadar gets the same backend's range FFT (its input): this compares the Capon stages
    # alone; MKL vs pocketfft rounding can flip the argmax of near-tied angles (loading 0).
    ref = openradar(range_fft(cube, CFG, backend=backend))
    assert ours.shape == ref.shape == (256, 128)
    rel = np.abs(ours - ref) / np.abs(ref)
    assert rel.max() < 1e-3, f"{name}: max relative error {rel.max():.2e}"
    np.testing.assert_array_equal(np.argmax(ours, axis=1), np.argmax(ref, axis=1))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("theta", [-1.2, -0.6, -0.2, 0.0, 0.35, 0.8, 1.3])
def test_static_target_angle_bin(theta, backend):
    r = 4.0
    cube = point_cube(CFG, [(r, 0.0, theta, 10.0)], noise=0.5, seed=3)
    ra = range_azimuth_map(cube, CFG, backend=backend)
    k = int(np.argmax(ra.max(axis=1)))
    assert k == round(r / CFG.range_resolution_m)
    j = int(np.argmax(ra[k]))
    expect = int(np.argmin(np.abs(CFG.angle_bins_rad - theta)))
    assert abs(j - expect) <= 1


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("v,theta", [(2.0, 0.3), (-3.0, -0.5), (3.5, 0.0), (1.0, -1.0)])
def test_moving_target_needs_doppler_compensation(v, theta, backend):
    r = 6.0
    cube = point_cube(CFG, [(r, v, theta, 10.0)], noise=0.3, seed=4)
    k = round(r / CFG.range_resolution_m)
    expect = int(np.argmin(np.abs(CFG.angle_bins_rad - theta)))
    ra = range_azimuth_map(cube, CFG, doppler_compensation=True, backend=backend)
    assert abs(int(np.argmax(ra[k])) - expect) <= 1
    # the estimated phase step is 2 pi f_D T_same
    phi = estimate_tx_doppler_phase(range_fft(cube, CFG))[k]
    want = 2 * np.pi * (2 * v / CFG.wavelength_m) * CFG.same_tx_period_s
    assert abs(np.angle(np.exp(1j * (phi - want)))) < 0.05


@pytest.mark.parametrize("backend", BACKENDS)
def test_clutter_removal_and_batch(backend):
    static = point_cube(CFG, [(3.0, 0.0, 0.5, 50.0)])
    mover = point_cube(CFG, [(3.0, 1.5, -0.4, 5.0)], noise=0.2, seed=6)
    cube = static + mover
    k = round(3.0 / CFG.range_resolution_m)
    plain = range_azimuth_map(cube, CFG, backend=backend)
    clean = range_azimuth_map(cube, CFG, clutter_removal=True, doppler_compensation=True,
                              backend=backend)
    near = lambda th: int(np.argmin(np.abs(CFG.angle_bins_rad - th)))
    assert abs(int(np.argmax(plain[k])) - near(0.5)) <= 1
    assert abs(int(np.argmax(clean[k])) - near(-0.4)) <= 1
    batch = np.stack([cube, static + 0.1])
    out = range_azimuth_map(batch, CFG, backend=backend)
    np.testing.assert_allclose(out[0], plain, rtol=1e-5)
    # the same options from a (batched) range FFT
    y = range_fft(batch, CFG, backend=backend)
    both = capon_from_range_fft(y, CFG, clutter_removal=True, doppler_compensation=True,
                                backend=backend)
    np.testing.assert_allclose(both[0], clean, rtol=1e-4)


@pytest.mark.parametrize("backend", BACKENDS)
def test_loading_and_empty_bins(backend):
    cube = point_cube(CFG, [(2.0, 0.0, 0.0, 10.0)])  # noise-free: rank-1 covariances
    ra = range_azimuth_map(cube, CFG, diagonal_loading=1e-2, backend=backend)
    assert np.all(np.isfinite(ra)) and ra.dtype == np.float32
    zero = np.zeros(CFG.cube_shape, np.complex64)
    assert np.all(range_azimuth_map(zero, CFG, backend=backend) == 0)
    with pytest.raises(ValueError):
        capon_from_range_fft(range_fft(cube, CFG), CFG, diagonal_loading=-1.0, backend=backend)
    with pytest.raises(ValueError, match="diagonal_loading"):
        range_azimuth_map(cube, CFG, diagonal_loading=float("nan"), backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("fb", [False, True])
def test_matches_plain_numpy_capon(fb, backend):
    """Both covariance paths (complex, and the real unitary-transformed FB one) against a
    direct per-bin numpy Capon with loading."""
    cube = point_cube(CFG, [(3.0, 0.5, 0.3, 20.0), (8.0, -1.0, -0.9, 5.0)], noise=1.0, seed=9)
    y = range_fft(cube, CFG).astype(np.complex128)
    a = steering_matrix(CFG, np.complex128)
    ref = np.empty((256, 128))
    for k in range(256):
        r = y[k] @ y[k].conj().T / y.shape[-1]
        if fb:
            r = 0.5 * (r + r[::-1, ::-1].conj())
        r = r + 0.05 * np.trace(r).real / 8 * np.eye(8)
        ri = np.linalg.inv(r)
        ref[k] = 1 / np.einsum("jv,vw,jw->j", a.conj(), ri, a).real
    ours = range_azimuth_map(cube, CFG, forward_backward=fb, diagonal_loading=0.05,
                             backend=backend)
    np.testing.assert_allclose(ours, ref, rtol=1e-4)
    # and from the range FFT (the (K, V, C) entry point)
    from_y = capon_from_range_fft(range_fft(cube, CFG, backend=backend), CFG, forward_backward=fb,
                                  diagonal_loading=0.05, backend=backend)
    np.testing.assert_allclose(from_y, ref, rtol=1e-4)
